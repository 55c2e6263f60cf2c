//! Tests of `plane_gradients`: the hand-made room, the three oblique types,
//! and bad input.

use super::*;
use crate::classify_planes::{ClassifyInput, classify_planes};
use crate::plane_tree::{TreeInput, plane_tree};
use crate::scene::{Oblique, ObliqueType};
use crate::scene_fixtures::{V, label::*, room, scene};

fn built(tree: &TreeInput) -> Scene {
    let mut input = ClassifyInput::default();
    input.classes.insert(BACK, PlaneClass::Frontal);
    input.classes.insert(FIGURE, PlaneClass::Frontal);
    let s = classify_planes(&scene(), &room(), &input).unwrap();
    plane_tree(&s, &room(), tree).unwrap()
}

fn at(z: &Raster<f32>, x: usize, y: usize) -> f64 {
    f64::from(*z.at(x, y))
}

#[test]
fn the_room_is_contact_consistent_and_zero_at_the_horizon() {
    let s = built(&TreeInput::default());
    let (z, heights) = plane_gradients(&s, &room(), 1.0).unwrap();
    let r = room();
    // Floor: 1 at its lowest row (29, centre 29.5), linear to 0 at y = 10.
    let floor = |yc: f64| (yc - V[1]) / (29.5 - V[1]);
    assert!((at(&z, 20, 29) - 1.0).abs() < 1e-6);
    assert!((at(&z, 20, 20) - floor(20.5)).abs() < 1e-6);
    // Frontal planes inherit the floor at their lowest row.
    let fig = at(&z, 25, 18);
    assert!((fig - floor(23.5)).abs() < 1e-6, "{fig}");
    assert!((at(&z, 24, 16) - fig).abs() < 1e-9, "constant");
    let back = at(&z, 20, 8);
    assert!((back - floor(13.5)).abs() < 1e-6);
    assert!(fig > back, "the figure stands in front of the back wall");
    // The left wall is linear in the distance to x = 20 and meets the floor's
    // height at its trapezoid's near bottom corner.
    let wall = s.plane(LEFT).unwrap();
    let c = wall.contact.unwrap();
    let k = floor(c[1]) / (V[0] - c[0]);
    for (x, y) in [(0, 10), (5, 3), (10, 12)] {
        assert_eq!(*r.raster.at(x, y), LEFT);
        let want = k * (V[0] - (x as f64 + 0.5));
        assert!((at(&z, x, y) - want).abs() < 1e-6, "({x}, {y})");
    }
    // Along the wall/floor junction the two agree to within one pixel's step.
    for x in 2..12 {
        let foot = (0..30).rev().find(|&y| *r.raster.at(x, y) == LEFT).unwrap();
        if *r.raster.at(x, foot + 1) == FLOOR {
            let (a, b) = (at(&z, x, foot), at(&z, x, foot + 1));
            assert!(
                (a - b).abs() < 1.5 * (1.0 / 19.5),
                "x {x}: wall {a}, floor {b}"
            );
        }
    }
    // The ceiling hangs from a wall and is 0 towards the horizon.
    let ceil = at(&z, 20, 0);
    assert!(ceil > 0.0);
    assert!(at(&z, 20, 5) < ceil);
    // The cloud has no class: 0, reported.
    assert_eq!(at(&z, 3, 1), 0.0);
    let cloud = heights.iter().find(|h| h.label == CLOUD).unwrap();
    assert!(cloud.ramp.is_none() && cloud.how.contains("not in the touching-plane tree"));
    let rep = heights_report(&s, &heights);
    assert!(rep.contains("inherited from segment_1"), "{rep}");
}

#[test]
fn near_height_scales_everything() {
    let s = built(&TreeInput::default());
    let (a, _) = plane_gradients(&s, &room(), 1.0).unwrap();
    let (b, _) = plane_gradients(&s, &room(), 2.5).unwrap();
    for (p, q) in a.data().iter().zip(b.data()) {
        assert!((2.5 * p - q).abs() < 1e-5);
    }
}

/// A 60×40 floor with V at (30, 10) and an oblique patch (label 2, x 10..50,
/// y 15..35) whose G0 is read on the floor at (30, 30).
fn oblique_patch(t: ObliqueType, vp: Option<[f64; 2]>, deg: f64) -> (Raster<f32>, Oblique) {
    let labels = Labels::from_raster(Raster::from_fn(60, 40, |x, y| {
        if (10..50).contains(&x) && (15..35).contains(&y) {
            2
        } else {
            1
        }
    }));
    let mut input = ClassifyInput::default();
    input.classes.insert(1, PlaneClass::HorizontalLower);
    input.classes.insert(2, PlaneClass::Oblique(t));
    if let Some(p) = vp {
        input.oblique_vp.insert(2, p);
    }
    input.oblique_direction_deg.insert(2, deg);
    let s = classify_planes(&Scene::new((60, 40), [30.0, 10.0], 1.0), &labels, &input).unwrap();
    let mut tree = TreeInput::default();
    tree.g0_points.insert(2, [30.0, 30.0]);
    let s = plane_tree(&s, &labels, &tree).unwrap();
    let o = s.plane(2).unwrap().oblique.unwrap();
    let (z, _) = plane_gradients(&s, &labels, 1.0).unwrap();
    (z, o)
}

/// Least-squares plane `z = a + b x + c y` over the patch's pixel centres.
fn fit_patch(z: &Raster<f32>) -> [f64; 3] {
    let (mut m, mut r) = ([[0f64; 3]; 3], [0f64; 3]);
    for y in 15..35 {
        for x in 10..50 {
            let f = [1.0, x as f64 + 0.5, y as f64 + 0.5];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] += f[i] * f[j];
                }
                r[i] += f[i] * at(z, x, y);
            }
        }
    }
    // Cramer's rule.
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(m);
    let mut out = [0.0; 3];
    for k in 0..3 {
        let mut mk = m;
        for i in 0..3 {
            mk[i][k] = r[i];
        }
        out[k] = det(mk) / d;
    }
    out
}

fn check_oblique(t: ObliqueType, vp: Option<[f64; 2]>, deg: f64) {
    let (z, o) = oblique_patch(t, vp, deg);
    let [a, b, c] = fit_patch(&z);
    // An exact plane (no pixel clamped), sloping along the direction ...
    let th = deg.to_radians();
    let dir = [th.cos(), -th.sin()];
    let g = b.hypot(c);
    assert!(g > 1e-4, "{t:?}: flat");
    let cross = (b * dir[1] - c * dir[0]).abs() / g;
    assert!(
        cross < 1e-6,
        "{t:?}: gradient ({b}, {c}) not along {deg} deg"
    );
    // ... reaching 0 at V'.
    let at_vp = a + b * o.vp[0] + c * o.vp[1];
    assert!(at_vp.abs() < 1e-6, "{t:?}: {at_vp} at V'");
    // ... and G0 (the floor at (30, 30): 20 / 29.5 of its nearest height) at
    // the patch's pixel farthest from its vanishing line.
    let g0 = (30.0 - 10.0) / (39.5 - 10.0);
    let max = (15..35)
        .flat_map(|y| (10..50).map(move |x| (x, y)))
        .map(|(x, y)| at(&z, x, y))
        .fold(0.0, f64::max);
    assert!((max - g0).abs() < 1e-6, "{t:?}: {max} vs {g0}");
}

#[test]
fn oblique_type_a_ramps_along_its_direction_to_v_prime() {
    check_oblique(ObliqueType::A, Some([-40.0, 20.0]), 10.0);
}

#[test]
fn oblique_type_b_ramps_along_its_direction_to_v_prime() {
    check_oblique(ObliqueType::B, Some([25.0, -30.0]), 80.0);
}

#[test]
fn oblique_type_c_keeps_v_and_ramps_along_its_direction() {
    // A floor tilted about the view axis: its vanishing line passes through
    // V, tilted 10 degrees from the horizon.
    let (_, o) = oblique_patch(ObliqueType::C, None, 80.0);
    assert_eq!(o.vp, [30.0, 10.0]);
    check_oblique(ObliqueType::C, None, 80.0);
    // The opposite direction describes the same line: same heights.
    let (z1, _) = oblique_patch(ObliqueType::C, None, 80.0);
    let (z2, _) = oblique_patch(ObliqueType::C, None, 260.0);
    assert_eq!(z1, z2);
}

#[test]
fn a_scene_without_tree_or_main_plane_is_refused() {
    let mut input = ClassifyInput::default();
    input.classes.insert(BACK, PlaneClass::Frontal);
    let s = classify_planes(&scene(), &room(), &input).unwrap();
    let e = plane_gradients(&s, &room(), 1.0).unwrap_err().to_string();
    assert!(e.contains("plane_tree"), "{e}");
    let mut s = built(&TreeInput::default());
    s.main_plane = None;
    let e = plane_gradients(&s, &room(), 1.0).unwrap_err().to_string();
    assert!(e.contains("no main plane"), "{e}");
}

#[test]
fn a_main_plane_beyond_its_horizon_is_an_error_naming_it() {
    // V below the picture: a "floor" forced lower-horizontal lies above it.
    let labels = Labels::from_raster(Raster::filled(10, 10, 1));
    let mut input = ClassifyInput::default();
    input.classes.insert(1, PlaneClass::HorizontalLower);
    let s = classify_planes(&Scene::new((10, 10), [5.0, 40.0], 1.0), &labels, &input).unwrap();
    let s = plane_tree(&s, &labels, &TreeInput::default()).unwrap();
    let e = plane_gradients(&s, &labels, 1.0).unwrap_err().to_string();
    assert!(
        e.contains("segment_1") && e.contains("no pixel on its side"),
        "{e}"
    );
}

#[test]
fn same_heights_on_one_thread() {
    let s = built(&TreeInput::default());
    let (a, _) = plane_gradients(&s, &room(), 1.0).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (b, _) = pool.install(|| plane_gradients(&s, &room(), 1.0).unwrap());
    assert_eq!(a, b);
}
