//! The scene chain (vanishing_point → classify_planes → plane_tree →
//! plane_gradients) against synthetic rooms with known geometry
//! (`rilievo-synth`): the back wall and the objects are marked frontal, as a
//! user would; everything else is automatic, the vanishing point included.
#![allow(missing_docs, clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::sync::Arc;

use rilievo_nodes::node::{CancelToken, EvalCtx, Limits, Node, Outputs, ParamValue};
use rilievo_nodes::raster::Raster;
use rilievo_nodes::scene::{PlaneClass, Scene};
use rilievo_nodes::value::{Labels, RgbImage, Segment, Stat, Value};
use rilievo_nodes::{classify_planes, lab_lightness, plane_gradients, plane_tree, vanishing_point};
use rilievo_synth::{Painting, RoomConfig, RoomScene, SegmentKind};

fn eval(node: &dyn Node, inputs: Vec<Value>, params: &[(&str, ParamValue)]) -> Outputs {
    let inputs: Vec<Option<Value>> = inputs.into_iter().map(Some).collect();
    rilievo_nodes::testing::eval_with(node, &inputs, params, 1.0, &CancelToken::new())
        .unwrap_or_else(|e| panic!("{} failed: {e}", node.kind()))
}

fn labels_of(p: &Painting) -> Labels {
    Labels {
        raster: Raster::from_vec(p.width, p.height, p.labels.clone()).unwrap(),
        segments: p
            .segments
            .iter()
            .map(|s| Segment {
                label: s.label,
                name: s.name.clone(),
            })
            .collect(),
    }
}

fn gray_of(p: &Painting) -> Raster<f32> {
    let rgb = RgbImage::Srgb8(Raster::from_fn(p.width, p.height, |x, y| {
        let i = 3 * (y * p.width + x);
        [p.rgb[i], p.rgb[i + 1], p.rgb[i + 2]]
    }));
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    lab_lightness::lab_lightness(&rgb, &ctx).unwrap()
}

fn scene_of(o: &Outputs) -> Arc<Scene> {
    match &o.values[0] {
        Value::Scene(s) => s.clone(),
        _ => panic!("not a scene"),
    }
}

/// The whole chain with the frontal segments marked; returns the scene and Z_scene.
fn chain(p: &Painting) -> (Arc<Scene>, Arc<Raster<f32>>, String) {
    let labels = Value::Labels(Arc::new(labels_of(p)));
    let gray = Value::Gray(Arc::new(gray_of(p)));
    let vp = eval(&vanishing_point::VanishingPoint, vec![gray], &[]);
    let mut classes = BTreeMap::new();
    for s in &p.segments {
        if s.kind.plane_class() == "frontal" {
            classes.insert(s.name.clone(), ParamValue::Text("frontal".into()));
        }
    }
    let cl = eval(
        &classify_planes::ClassifyPlanes,
        vec![vp.values[0].clone(), labels.clone()],
        &[("classes", ParamValue::Map(classes))],
    );
    let tree = eval(
        &plane_tree::PlaneTree,
        vec![cl.values[0].clone(), labels.clone()],
        &[],
    );
    let grad = eval(
        &plane_gradients::PlaneGradients,
        vec![tree.values[0].clone(), labels],
        &[],
    );
    let z = match &grad.values[0] {
        Value::Height(z) => z.clone(),
        _ => panic!("not a height"),
    };
    let report = match grad.stats.get("report") {
        Some(Stat::Text(t)) => t.clone(),
        _ => String::new(),
    };
    (scene_of(&tree), z, report)
}

/// Least-squares `y = a + b x`, and R².
fn fit(xs: &[f64], ys: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    let syy: f64 = ys.iter().map(|y| (y - my).powi(2)).sum();
    let b = sxy / sxx;
    (my - b * mx, b, sxy * sxy / (sxx * syy))
}

/// The rooms: varied vanishing points, object counts and (by seed) sizes.
fn rooms(w: usize, h: usize) -> Vec<(u64, Painting)> {
    (0..20u64)
        .map(|seed| {
            let mut cfg = RoomConfig::new(1000 + seed);
            let fx = 0.25 + 0.5 * ((seed * 7) % 20) as f64 / 19.0;
            let fy = 0.25 + 0.5 * ((seed * 11) % 20) as f64 / 19.0;
            cfg.vanishing_point = Some([fx, fy]);
            cfg.object_count = Some(1 + (seed as usize % 6));
            (seed, RoomScene::generate(&cfg, w, h).render())
        })
        .collect()
}

#[test]
fn twenty_rooms_give_a_consistent_flat_layered_relief() {
    let (w, h) = (960, 640);
    let diag = (w as f64).hypot(h as f64);
    let mut worst_vp: f64 = 0.0;
    let mut objects = 0;
    for (seed, p) in rooms(w, h) {
        let (scene, z, report) = chain(&p);
        let truth = p.vanishing_point();
        let [vx, vy] = scene.vanishing_point;
        let vp_err = (vx - truth[0]).hypot(vy - truth[1]);
        worst_vp = worst_vp.max(vp_err / diag);
        eprintln!(
            "seed {seed}: V error {:.2} px = {:.3} % of the diagonal (dx {:.1}, dy {:.1}), confidence {:.2}",
            vp_err,
            100.0 * vp_err / diag,
            vx - truth[0],
            vy - truth[1],
            scene.confidence
        );
        if std::env::var("VP_ONLY").is_ok() {
            continue;
        }
        assert!(
            vp_err < 0.01 * diag,
            "seed {seed}: V ({vx:.1}, {vy:.1}) vs true ({:.1}, {:.1})\n{report}",
            truth[0],
            truth[1]
        );
        let zat = |i: usize| f64::from(z.data()[i]);
        let lab = &p.labels;
        let pixels = |label: u32| (0..lab.len()).filter(move |&i| lab[i] == label);
        // Classes: every automatic class is the true one.
        for s in &p.segments {
            let got = scene.plane(s.label).unwrap().class;
            assert_eq!(
                got.name(),
                s.kind.plane_class(),
                "seed {seed}: {}\n{report}",
                s.name
            );
        }
        // The floor: linear in the row, zero at the true horizon.
        let floor = p.segment("floor").unwrap();
        let (rows, zs): (Vec<f64>, Vec<f64>) = pixels(floor.label)
            .map(|i| ((i / w) as f64 + 0.5, zat(i)))
            .unzip();
        let (a, b, r2) = fit(&rows, &zs);
        assert!(r2 >= 0.999, "seed {seed}: floor R² {r2}");
        let zero = -a / b;
        assert!(
            (zero - truth[1]).abs() < 0.01 * h as f64,
            "seed {seed}: floor reaches 0 at row {zero:.1}, horizon {:.1}",
            truth[1]
        );
        // The floor's scale against the truth, for the walls and objects.
        let rb = h as f64 - 0.5;
        let scale = (a + b * rb) / p.floor_height_at(rb);
        // Walls: linear in the column distance to l_v, zero on it.
        for s in p
            .segments
            .iter()
            .filter(|s| matches!(s.kind, SegmentKind::WallLeft | SegmentKind::WallRight))
        {
            let (cols, zs): (Vec<f64>, Vec<f64>) = pixels(s.label)
                .map(|i| ((i % w) as f64 + 0.5, zat(i)))
                .unzip();
            if cols.len() < 50 {
                continue;
            }
            let (a, b, r2) = fit(&cols, &zs);
            assert!(r2 >= 0.999, "seed {seed}: {} R² {r2}", s.name);
            let zero = -a / b;
            assert!(
                (zero - truth[0]).abs() < 0.01 * w as f64,
                "seed {seed}: {} reaches 0 at column {zero:.1}, l_v at {:.1}",
                s.name,
                truth[0]
            );
            // The wall meets the floor: its slope against the truth's is the floor's.
            let mid = cols.iter().sum::<f64>() / cols.len() as f64;
            let ours = a + b * mid;
            let want = scale * p.wall_height_at(mid);
            assert!(
                (ours / want - 1.0).abs() < 0.03,
                "seed {seed}: {} {ours} vs {want}",
                s.name
            );
        }
        // Standing objects: the floor's height at their contact row.
        let frontal: Vec<_> = p
            .segments
            .iter()
            .filter(|s| s.flat_height.is_some())
            .collect();
        for s in &frontal {
            let ours = zat(pixels(s.label).next().unwrap());
            if let Some(c) = s.contact {
                objects += 1;
                let floor_at = a + b * (c.row as f64 + 0.5);
                assert!(
                    (ours / floor_at - 1.0).abs() < 0.01,
                    "seed {seed}: {} at {ours}, floor at its contact row {floor_at}",
                    s.name
                );
                // Against the truth (scaled by the floor's ratio at the bottom
                // row), the error is that of the estimated horizon over the
                // contact's distance to it.
                let want = scale * f64::from(c.height);
                assert!(
                    (ours / want - 1.0).abs() < 0.03,
                    "seed {seed}: {} {ours} vs truth {want}",
                    s.name
                );
            }
        }
        // Depth order of every pair of frontal segments.
        for s in &frontal {
            for t in &frontal {
                let (hs, ht) = (s.flat_height.unwrap(), t.flat_height.unwrap());
                if hs > ht * 1.001 {
                    let (zs, zt) = (
                        zat(pixels(s.label).next().unwrap()),
                        zat(pixels(t.label).next().unwrap()),
                    );
                    assert!(
                        zs > zt,
                        "seed {seed}: {} ({zs}) should be in front of {} ({zt})",
                        s.name,
                        t.name
                    );
                }
            }
        }
        // The ceiling, if any, hangs from a wall and is 0 at the horizon side.
        if let Some(c) = p.segment("ceiling") {
            let pl = scene.plane(c.label).unwrap();
            assert_eq!(pl.class, PlaneClass::HorizontalUpper);
            assert_eq!(pl.depth, Some(2), "seed {seed}\n{report}");
        }
    }
    assert!(objects >= 40, "only {objects} objects checked");
    eprintln!(
        "worst vanishing-point error: {:.3} % of the diagonal",
        100.0 * worst_vp
    );
}

#[test]
fn a_vanishing_point_outside_the_picture_is_legal() {
    // V above the top edge: the horizon misses the picture, so the walls
    // cannot be classified automatically and the report says so; the user
    // classifies them and the relief is still consistent.
    let mut cfg = RoomConfig::new(77);
    cfg.vanishing_point = Some([0.5, -0.15]);
    cfg.ceiling = Some(false);
    let p = RoomScene::generate(&cfg, 400, 300).render();
    let labels = Value::Labels(Arc::new(labels_of(&p)));
    let truth = p.vanishing_point();
    let gray = Value::Gray(Arc::new(gray_of(&p)));
    let vp = eval(&vanishing_point::VanishingPoint, vec![gray], &[]);
    let s = scene_of(&vp);
    assert!(s.vanishing_point[1] < 0.0, "{:?}", s.vanishing_point);
    let diag = 500.0;
    let err = (s.vanishing_point[0] - truth[0]).hypot(s.vanishing_point[1] - truth[1]);
    assert!(err < 0.01 * diag, "{:?} vs {truth:?}", s.vanishing_point);
    assert!(s.report().contains("V outside the picture"));
    let cl = eval(
        &classify_planes::ClassifyPlanes,
        vec![vp.values[0].clone(), labels.clone()],
        &[],
    );
    let cs = scene_of(&cl);
    assert!(
        cs.notes
            .iter()
            .any(|n| n.contains("horizon") && n.contains("outside the picture"))
    );
    let mut classes = BTreeMap::new();
    for seg in &p.segments {
        classes.insert(
            seg.name.clone(),
            ParamValue::Text(seg.kind.plane_class().into()),
        );
    }
    let cl = eval(
        &classify_planes::ClassifyPlanes,
        vec![vp.values[0].clone(), labels.clone()],
        &[("classes", ParamValue::Map(classes))],
    );
    let tree = eval(
        &plane_tree::PlaneTree,
        vec![cl.values[0].clone(), labels.clone()],
        &[],
    );
    let grad = eval(
        &plane_gradients::PlaneGradients,
        vec![tree.values[0].clone(), labels],
        &[],
    );
    let Value::Height(z) = &grad.values[0] else {
        panic!()
    };
    let floor = p.segment("floor").unwrap();
    let (rows, zs): (Vec<f64>, Vec<f64>) = (0..p.labels.len())
        .filter(|&i| p.labels[i] == floor.label)
        .map(|i| ((i / p.width) as f64 + 0.5, f64::from(z.data()[i])))
        .unzip();
    let (a, b, r2) = fit(&rows, &zs);
    assert!(r2 > 0.999);
    assert!(
        (-a / b - truth[1]).abs() < 0.01 * 300.0,
        "zero at {}",
        -a / b
    );
}

#[test]
#[ignore = "debugging aid, not a check: writes a room and its segments to /tmp/scene"]
fn dump_room() {
    let seed: u64 = std::env::var("SEED").map_or(2, |s| s.parse().unwrap());
    let (_, p) = rooms(960, 640).into_iter().nth(seed as usize).unwrap();
    rilievo_synth::write_png_rgb8("/tmp/scene/room.png", p.width, p.height, &p.rgb).unwrap();
    let g = gray_of(&p);
    let segs = vanishing_point::lines::detect_segments(&g, 0.015 * 1154.0);
    let mut s = String::new();
    for g in segs {
        s += &format!("{},{},{},{},{}\n", g.a[0], g.a[1], g.b[0], g.b[1], g.width);
    }
    std::fs::write("/tmp/scene/room.csv", s).unwrap();
    eprintln!("truth {:?}", p.vanishing_point());
}
