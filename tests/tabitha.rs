//! The paper's worked example, `graphs/tabitha.ron`, at a preview scale: the
//! solid is closed and has the prototype's size, and the flat-layered scene
//! puts the figures where the fresco's perspective does (nearer figures
//! higher, the distant ones and the buildings low, the sky at 0).
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use rilievo::engine::{Engine, EngineConfig, Request};
use rilievo::graph::{PortRef, file};
use rilievo_nodes::value::{Labels, Value};

fn port(s: &str) -> PortRef {
    PortRef::parse(s).unwrap()
}

/// Median of `z` over the pixels of segment `name`.
fn median_in(z: &rilievo_nodes::raster::Raster<f32>, labels: &Labels, name: &str) -> f32 {
    let seg = labels
        .find(name)
        .unwrap_or_else(|| panic!("no segment {name}"));
    let mut v: Vec<f32> = labels
        .raster
        .data()
        .iter()
        .zip(z.data())
        .filter(|(l, _)| **l == seg.label)
        .map(|(_, z)| *z)
        .collect();
    assert!(!v.is_empty(), "{name} has no pixels at this scale");
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

#[test]
fn tabitha_relief_is_a_closed_solid_with_the_scene_in_depth_order() {
    let path = common::repo().join("graphs/tabitha.ron");
    let g = file::load(&path).unwrap();
    let engine = Engine::new(EngineConfig::default());
    let mut req = Request::new(&g);
    req.scale = 0.25;
    req.targets = vec![
        port("stl.file"),
        port("z_scene.z_scene"),
        port("blend.height"),
        port("labels.labels"),
        port("mesh.mesh"),
        port("overlay.file"),
    ];
    let e = engine.evaluate(&req).unwrap();
    assert!(e.ok(), "{:?}", e.errors());

    // The solid: closed, outward, the paper's 900 mm width, 80 mm of relief
    // over the 5 mm base.
    let Some(Value::Mesh(mesh)) = e.value(&g, &port("mesh.mesh")) else {
        panic!("no mesh")
    };
    let report = rilievo_nodes::mesh::validate(mesh).unwrap();
    assert_eq!(report.euler, 2);
    let size = report.size();
    assert!((size[0] - 900.0).abs() < 1e-3, "{size:?}");
    assert!((size[2] - 85.0).abs() < 1e-3, "{size:?}");

    let Some(Value::Labels(labels)) = e.value(&g, &port("labels.labels")) else {
        panic!("no labels")
    };
    let Some(Value::Height(scene)) = e.value(&g, &port("z_scene.z_scene")) else {
        panic!("no z_scene")
    };
    let m = |name: &str| median_in(scene, labels, name);
    // The sky is the farthest layer; the façades stand on the far edge of
    // the piazza; the figures in front are nearer the nearer they stand.
    assert_eq!(m("sky"), 0.0);
    assert!(m("background_buildings") > 0.0);
    for (far, near) in [
        ("background_buildings", "distant_woman_veiled"),
        ("distant_woman_veiled", "young_man_left"),
        ("young_man_left", "st_john_left"),
        ("st_john_left", "st_peter_left"),
        ("st_peter_left", "cripple"),
        ("portico_back_wall", "mourner_blue_turban"),
        ("mourner_blue_turban", "tabitha_bed"),
    ] {
        assert!(m(far) < m(near), "{far} {} vs {near} {}", m(far), m(near));
    }
    // Tabitha sits on her bier: the same layer.
    assert_eq!(m("tabitha"), m("tabitha_bed"));

    // The blend adds volume to the figures only, within the scene's depth.
    let Some(Value::Height(blend)) = e.value(&g, &port("blend.height")) else {
        panic!("no blend")
    };
    let b = |name: &str| median_in(blend, labels, name);
    assert!(b("st_peter_left") > m("st_peter_left"));
    assert_eq!(b("sky"), 0.0);
    let max_scene = scene.data().iter().copied().fold(0f32, f32::max);
    let max_blend = blend.data().iter().copied().fold(0f32, f32::max);
    assert!(max_blend < 1.5 * max_scene, "{max_blend} vs {max_scene}");

    // The scene overlay: the painting's size at this scale, V marked at the
    // pinned point, the piazza tinted as a floor.
    let Some(Value::File(png)) = e.value(&g, &port("overlay.file")) else {
        panic!("no overlay")
    };
    let img = image::load_from_memory(&png.bytes).unwrap().to_rgb8();
    let (lw, lh) = labels.raster.size();
    assert_eq!(img.dimensions(), (lw as u32, lh as u32));
    use rilievo_nodes::scene_overlay::VP;
    assert_eq!(img.get_pixel(291, 109).0, VP);
    let (mut n, mut green) = (0, 0);
    for (x, y, p) in img.enumerate_pixels() {
        if labels.raster.at(x as usize, y as usize) == &labels_named(labels, "piazza") {
            n += 1;
            let [r, g, b] = p.0;
            green += usize::from(g > r && g > b);
        }
    }
    assert!(
        n > 0 && green * 10 > n * 9,
        "{green} of {n} piazza pixels greenish"
    );
}

/// The label of the segment called `name`.
fn labels_named(labels: &Labels, name: &str) -> u32 {
    labels
        .segments
        .iter()
        .find(|s| s.name == name)
        .map(|s| s.label)
        .unwrap()
}

/// Without its user contacts the portico floor and the cloth fall out of the
/// touching-plane tree: the run still succeeds, and says so on stderr.
#[test]
fn planes_left_out_of_the_tree_are_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let graph = common::repo().join("graphs/tabitha.ron");
    let o = common::rilievo(
        tmp.path(),
        &[
            "run",
            graph.to_str().unwrap(),
            "--scale",
            "0.1",
            "--set",
            "tree.masters={}",
            "--set",
            "tree.contacts={}",
            "--out",
            "o",
            "--quiet",
        ],
    );
    let (_, err) = common::text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("warning: node `tree` (plane_tree)")
            && err.contains("portico_floor is not in the tree")
            && err.contains("cloth_on_floor"),
        "{err}"
    );
    // The graph as shipped leaves nothing out.
    let o = common::rilievo(
        tmp.path(),
        &[
            "run",
            graph.to_str().unwrap(),
            "--scale",
            "0.1",
            "--out",
            "p",
            "--quiet",
        ],
    );
    assert!(
        o.status.success() && o.stderr.is_empty(),
        "{}",
        common::text(&o).1
    );
}

/// The graph's points (its V, the plane tree's contacts) are in the pixels of
/// the 2112×1080 copy it was made on (`point_frame`), so on a copy twice that
/// size they land in the same places: the scene is the same as on the
/// original. Without the frame, the V stayed at the same pixel numbers and
/// the plane tree refused a contact that fell in another segment.
#[test]
fn points_follow_another_copy_of_the_painting() {
    let g = file::load(&common::repo().join("graphs/tabitha.ron")).unwrap();
    assert_eq!(g.point_frame, Some([2112.0, 1080.0]));
    let tmp = tempfile::tempdir().unwrap();
    let img = image::open(common::repo().join("assets/paintings/masolino_tabitha.jpeg"))
        .unwrap()
        .to_rgb8();
    let (w, h) = img.dimensions();
    let big = image::imageops::resize(&img, 2 * w, 2 * h, image::imageops::FilterType::Triangle);
    let big_path = tmp.path().join("tabitha_2x.png");
    big.save(&big_path).unwrap();
    let engine = Engine::new(EngineConfig::default());
    let run = |binding: Option<&std::path::Path>, scale: f64| {
        let mut req = Request::new(&g);
        req.scale = scale;
        req.targets = vec![
            port("vp.scene"),
            port("z_scene.z_scene"),
            port("labels.labels"),
        ];
        if let Some(p) = binding {
            req.bindings.insert("painting".into(), p.to_path_buf());
        }
        let e = engine.evaluate(&req).unwrap();
        assert!(e.ok(), "{:?}", e.errors());
        let Some(Value::Scene(s)) = e.value(&g, &port("vp.scene")) else {
            panic!("no scene")
        };
        let Some(Value::Labels(labels)) = e.value(&g, &port("labels.labels")) else {
            panic!("no labels")
        };
        let Some(Value::Height(z)) = e.value(&g, &port("z_scene.z_scene")) else {
            panic!("no z_scene")
        };
        let names = [
            "background_buildings",
            "st_peter_left",
            "portico_floor",
            "tabitha_bed",
        ];
        let medians: Vec<f32> = names.iter().map(|n| median_in(z, labels, n)).collect();
        (s.vanishing_point, z.size(), medians)
    };
    // The same raster size: the original at 0.2, the enlargement at 0.1.
    let (v1, size1, m1) = run(None, 0.2);
    let (v2, size2, m2) = run(Some(&big_path), 0.1);
    assert_eq!(size1, size2);
    assert!(
        (v1[0] - v2[0]).hypot(v1[1] - v2[1]) < 0.5,
        "V {v1:?} on the original, {v2:?} on the enlargement"
    );
    for (a, b) in m1.iter().zip(&m2) {
        assert!((a - b).abs() <= 0.02 * a.abs().max(1.0), "{m1:?} vs {m2:?}");
    }
}
