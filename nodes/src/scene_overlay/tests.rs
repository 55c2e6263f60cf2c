//! Tests of `scene_overlay`: what is drawn where, V outside the picture,
//! and the node's errors.

use super::*;
use crate::node::{CancelToken, ParamValue};
use crate::scene::{Plane, SceneLine};
use crate::scene_fixtures::{self, label};

/// The hand-made room enlarged ×10 (400×300, V at (200, 100)), its planes
/// classified as the scene nodes would, the cloud left unclassified.
fn room() -> (Raster<f32>, Labels, Scene) {
    let small = scene_fixtures::room();
    let labels = Labels::from_raster(Raster::from_fn(400, 300, |x, y| {
        *small.raster.at(x / 10, y / 10)
    }));
    let gray = Raster::from_fn(400, 300, |x, y| ((x + y) % 50) as f32 / 50.0);
    let mut scene = Scene::new((400, 300), [200.0, 100.0], 0.3);
    for (l, c) in [
        (label::FLOOR, PlaneClass::HorizontalLower),
        (label::LEFT, PlaneClass::VerticalLeft),
        (label::RIGHT, PlaneClass::VerticalRight),
        (label::BACK, PlaneClass::Frontal),
        (label::CEILING, PlaneClass::HorizontalUpper),
        (label::FIGURE, PlaneClass::Frontal),
        (label::CLOUD, PlaneClass::Unclassified),
    ] {
        let mut p = Plane::new(l, &format!("segment_{l}"), c, "test");
        if l == label::FIGURE {
            p.contact = Some([260.0, 239.5]);
        }
        scene.planes.push(p);
    }
    // A floor orthogonal pointing at V, and a short ignored edge.
    scene.lines = vec![
        SceneLine {
            a: [300.0, 250.0],
            b: [260.0, 190.0],
            role: LineRole::Supports,
        },
        SceneLine {
            a: [60.0, 280.0],
            b: [90.0, 280.0],
            role: LineRole::Ignored,
        },
    ];
    scene.candidates = vec![[120.0, 60.0]];
    (gray, labels, scene)
}

fn style(lines: bool) -> OverlayStyle {
    OverlayStyle { tint: 0.35, lines }
}

#[test]
fn draws_the_classes_lines_guides_and_points_where_they_are() {
    let (gray, labels, scene) = room();
    let img = draw_overlay(&gray, &scene, Some(&labels), &style(true));
    assert_eq!(img.size(), (400, 300));
    let at = |x: usize, y: usize| *img.at(x, y);
    // V and its guides.
    assert_eq!(at(200, 100), VP);
    assert_eq!(at(20, 100), GUIDE, "the horizon");
    assert_eq!(at(200, 280), GUIDE, "the vertical line");
    // The supporting line's middle, the ignored edge, the contact point.
    assert_eq!(at(280, 220), SUPPORT);
    assert_eq!(at(75, 280), IGNORED);
    assert_eq!(at(260, 239), POINT);
    // The candidate's ring (radius 6 at this size), not its centre.
    assert_eq!(at(126, 60), CANDIDATE);
    assert_ne!(at(120, 60), CANDIDATE);
    // Its number, 1, up and to the right: a 3×5 glyph of 2 px cells from
    // (129, 41). The stem is the middle column; the second row has the flag
    // on the left (bits 110), not on the right; the foot spans all three.
    assert_eq!(at(131, 42), CANDIDATE, "the top of the 1");
    assert_eq!(at(131, 48), CANDIDATE, "the stem of the 1");
    assert_eq!(at(129, 44), CANDIDATE, "the flag of the 1, on the left");
    assert_ne!(at(133, 44), CANDIDATE, "no flag on the right");
    assert_eq!(at(133, 46), RING, "the outline beside the stem");
    assert_eq!(at(134, 50), CANDIDATE, "the foot's right end");
    // Tints: a floor pixel is greenish, a frontal one bluish, a left wall
    // orange-ish (away from every mark).
    let [r, g, b] = at(150, 270);
    assert!(g > r && g > b, "floor {:?}", at(150, 270));
    let [r, g, b] = at(160, 70);
    assert!(b > r && b > g, "back wall {:?}", at(160, 70));
    let [r, g, b] = at(20, 200);
    assert!(r > g && g > b, "left wall {:?}", at(20, 200));
    // The unclassified cloud is hatched; a classified plane is not.
    let cloud: Vec<Rgb8> = (20..50).map(|x| at(x, 15)).collect();
    assert!(cloud.contains(&HATCH), "{cloud:?}");
    let wall: Vec<Rgb8> = (10..40).map(|x| at(x, 200)).collect();
    assert!(!wall.contains(&HATCH));
    // Without lines or tint: the same guides, no line, the plain dimmed gray.
    let plain = draw_overlay(
        &gray,
        &scene,
        Some(&labels),
        &OverlayStyle {
            tint: 0.0,
            lines: false,
        },
    );
    assert_ne!(*plain.at(280, 220), SUPPORT);
    assert_eq!(*plain.at(20, 100), GUIDE);
    assert_eq!(*plain.at(150, 270), background(*gray.at(150, 270)));
}

/// The pixels of `img` that are `colour`, row by row.
fn pixels_of(img: &Raster<Rgb8>, colour: Rgb8) -> Vec<(usize, usize)> {
    let (w, h) = img.size();
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| *img.at(x, y) == colour)
        .collect()
}

#[test]
fn v_outside_the_picture_is_pointed_at_from_the_border() {
    let (gray, labels, mut scene) = room();
    scene.vanishing_point = [-300.0, 100.0];
    let img = draw_overlay(&gray, &scene, Some(&labels), &style(true));
    let red = pixels_of(&img, VP);
    assert!(!red.is_empty());
    assert!(
        red.iter().all(|&(x, y)| x < 40 && (100..160).contains(&y)),
        "the arrow lies on the left border, where the ray from the centre to V leaves: {:?}",
        &red[..red.len().min(10)]
    );
    assert_eq!(*img.at(300, 100), GUIDE, "the horizon still crosses");
    // Far to the right at the picture's height: the horizon still crosses
    // the whole picture.
    scene.vanishing_point = [1e7, 150.0];
    let img = draw_overlay(&gray, &scene, None, &style(false));
    assert!((0..=350).step_by(50).all(|x| *img.at(x, 150) == GUIDE));
    // Far away, and above the picture: no panic, an arrow on the top border.
    scene.vanishing_point = [1e7, -4e7];
    let img = draw_overlay(&gray, &scene, None, &style(false));
    let top = (0..400).any(|x| (0..40).any(|y| *img.at(x, y) == VP));
    assert!(top);
}

fn eval(
    gray: Raster<f32>,
    scene: Scene,
    labels: Option<Labels>,
    params: &[(&str, ParamValue)],
) -> Result<Outputs, NodeError> {
    let inputs = [
        Some(Value::Gray(Arc::new(gray))),
        Some(Value::Scene(Arc::new(scene))),
        labels.map(|l| Value::Labels(Arc::new(l))),
    ];
    crate::testing::eval_with(&SceneOverlay, &inputs, params, 1.0, &CancelToken::new())
}

#[test]
fn the_node_writes_a_png_of_the_picture_and_names_mismatched_inputs() {
    let (gray, labels, scene) = room();
    let out = eval(gray.clone(), scene.clone(), Some(labels.clone()), &[]).unwrap();
    let Value::File(blob) = &out.values[0] else {
        panic!("not a file")
    };
    assert_eq!(blob.extension, "png");
    let img = image::load_from_memory(&blob.bytes).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (400, 300));
    assert_eq!(img.get_pixel(200, 100).0, VP);
    assert_eq!(img.get_pixel(280, 220).0, SUPPORT);
    // The same inputs give the same bytes.
    let again = eval(gray.clone(), scene.clone(), Some(labels.clone()), &[]).unwrap();
    let Value::File(b2) = &again.values[0] else {
        panic!("not a file")
    };
    assert_eq!(blob.bytes, b2.bytes);

    let small = Raster::filled(200, 150, 0.5f32);
    let e = eval(small, scene.clone(), None, &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("scene") && e.contains("400x300") && e.contains("200x150"),
        "{e}"
    );
    let other = Labels::from_raster(Raster::filled(40, 30, 1u32));
    let e = eval(gray, scene, Some(other), &[]).unwrap_err().to_string();
    assert!(e.contains("labels") && e.contains("40x30"), "{e}");
}

/// A candidate by the top right corner has its number below and to the left
/// of its ring, inside the picture.
#[test]
fn a_candidates_number_stays_in_the_picture() {
    let (gray, labels, mut scene) = room();
    scene.candidates = vec![[395.0, 5.0]];
    let img = draw_overlay(&gray, &scene, Some(&labels), &style(false));
    // The glyph's 2 px cells from (380, 14): the top of the 1's stem.
    assert_eq!(*img.at(382, 14), CANDIDATE);
    assert_eq!(*img.at(382, 20), CANDIDATE, "the stem");
}

/// A candidate outside the picture is a wedge on the border where the ray
/// from the centre towards it leaves, numbered inside the picture.
#[test]
fn a_candidate_outside_is_pointed_at_and_numbered() {
    let (gray, labels, mut scene) = room();
    scene.candidates = vec![[-300.0, 150.0]];
    let img = draw_overlay(&gray, &scene, Some(&labels), &style(false));
    let marked = pixels_of(&img, CANDIDATE);
    assert!(!marked.is_empty());
    assert!(
        marked
            .iter()
            .all(|&(x, y)| x < 60 && (100..200).contains(&y)),
        "{:?}",
        &marked[..marked.len().min(10)]
    );
    // The wedge reaches the left border; the number (a 1, its stem in the
    // glyph's middle column) stands right of the wedge's base.
    assert!(marked.iter().any(|&(x, _)| x < 3));
    assert!(marked.iter().any(|&(x, _)| x > 25));
}
