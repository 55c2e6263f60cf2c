//! Tests of the `vanishing_point` node: manual mode, the `lines_in` filter,
//! bad input, and the automatic estimate on real perspective paintings.

use super::*;
use crate::lab_lightness::lab_lightness;
use crate::load_image::decode_image;
use crate::node::{CancelToken, Limits, SourceFile};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn eval(
    gray: Raster<f32>,
    labels: Option<Labels>,
    params: &[(&str, ParamValue)],
    scale: f64,
) -> Result<Outputs, NodeError> {
    let node = VanishingPoint;
    let inputs = vec![
        Some(Value::Gray(Arc::new(gray))),
        labels.map(|l| Value::Labels(Arc::new(l))),
    ];
    let values: Vec<ParamValue> = node
        .params()
        .iter()
        .map(|p| {
            params
                .iter()
                .find(|(n, _)| *n == p.name)
                .map_or_else(|| p.kind.default_value(), |(_, v)| v.clone())
        })
        .collect();
    for (p, v) in node.params().iter().zip(&values) {
        p.kind.check(v).unwrap();
    }
    let files = BTreeMap::new();
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(scale, Limits::default(), &cancel, &|_| {});
    node.eval(
        &Inputs::new(node.inputs(), &inputs),
        &Params::new(node.params(), &values, &files),
        &ctx,
    )
}

fn scene_of(out: &Outputs) -> Arc<Scene> {
    match &out.values[0] {
        Value::Scene(s) => s.clone(),
        v => panic!("not a scene: {:?}", v.port_type()),
    }
}

/// A gray image of rays converging on `v`, drawn as thin dark lines.
fn rays(w: usize, h: usize, v: [f64; 2], angles: &[f64]) -> Raster<f32> {
    Raster::from_fn(w, h, |x, y| {
        let (px, py) = (x as f64 + 0.5 - v[0], y as f64 + 0.5 - v[1]);
        let r = px.hypot(py);
        let mut val: f64 = 0.8;
        for a in angles {
            let (c, s) = (a.to_radians().cos(), a.to_radians().sin());
            let along = px * c + py * s;
            let d = (px * s - py * c).abs();
            if along > 0.0 && r > 40.0 {
                val = val.min(0.2 + 0.6 * (d - 1.0).clamp(0.0, 1.0));
            }
        }
        val as f32
    })
}

const ANGLES: &[f64] = &[
    20.0, 35.0, 55.0, 70.0, 110.0, 125.0, 145.0, 160.0, 200.0, 340.0,
];

#[test]
fn finds_converging_rays_and_reports_confidence() {
    let v = [230.0, 140.0];
    let out = eval(rays(400, 300, v, ANGLES), None, &[], 1.0).unwrap();
    let s = scene_of(&out);
    let [x, y] = s.vanishing_point;
    assert!((x - v[0]).hypot(y - v[1]) < 0.5, "({x}, {y})");
    assert!(s.confidence > 0.9, "{}", s.confidence);
    assert!(
        matches!(out.stats.get("report"), Some(Stat::Text(t)) if t.contains("vanishing point"))
    );
}

#[test]
fn manual_point_is_scaled_and_may_lie_outside() {
    let out = eval(
        Raster::filled(100, 50, 0.5),
        None,
        &[
            ("mode", ParamValue::Text("manual".into())),
            ("point", ParamValue::Point([120.0, -40.0])),
        ],
        0.5,
    )
    .unwrap();
    let s = scene_of(&out);
    assert_eq!(s.vanishing_point, [60.0, -20.0]);
    assert_eq!(s.confidence, 1.0);
    assert_eq!((s.horizon_y(), s.vertical_x()), (-20.0, 60.0));
    assert!(s.notes.iter().any(|n| n.contains("outside the picture")));
    assert!(s.report().contains("V outside the picture"));
}

#[test]
fn a_featureless_image_asks_for_a_manual_point() {
    let out = eval(Raster::filled(100, 80, 0.5), None, &[], 1.0).unwrap();
    let s = scene_of(&out);
    assert_eq!((s.vanishing_point, s.confidence), ([50.0, 40.0], 0.0));
    let r = s.report();
    assert!(
        r.contains("found 0 usable") && r.contains("manual") && r.contains("confidence 0"),
        "{r}"
    );
}

#[test]
fn lines_in_keeps_only_lines_of_the_marked_segments() {
    // Rays converging on `v` on the left half, rays converging on `u` on the
    // right half; the labels split the halves.
    let (v, u) = ([100.0, 100.0], [300.0, 60.0]);
    let a = rays(400, 300, v, &[30.0, 60.0, 80.0, 100.0, 130.0]);
    let b = rays(400, 300, u, &[40.0, 60.0, 75.0, 105.0, 120.0, 140.0]);
    let gray = Raster::from_fn(
        400,
        300,
        |x, y| if x < 200 { *a.at(x, y) } else { *b.at(x, y) },
    );
    let labels = Labels::from_raster(Raster::from_fn(
        400,
        300,
        |x, _| if x < 200 { 1 } else { 2 },
    ));
    for (name, keep, want) in [
        ("segment_1", true, v),
        ("2", false, v),
        ("segment_2", true, u),
    ] {
        let mut m = BTreeMap::new();
        m.insert(name.to_string(), ParamValue::Bool(keep));
        let out = eval(
            gray.clone(),
            Some(labels.clone()),
            &[("lines_in", ParamValue::Map(m))],
            1.0,
        )
        .unwrap();
        let [x, y] = scene_of(&out).vanishing_point;
        assert!((x - want[0]).hypot(y - want[1]) < 2.0, "{name}: ({x}, {y})");
    }
}

#[test]
fn lines_in_errors_name_the_problem() {
    let gray = rays(100, 100, [50.0, 50.0], ANGLES);
    let mut m = BTreeMap::new();
    m.insert("floor".to_string(), ParamValue::Bool(true));
    let p = [("lines_in", ParamValue::Map(m))];
    let e = eval(gray.clone(), None, &p, 1.0).unwrap_err().to_string();
    assert!(e.contains("lines_in") && e.contains("labels"), "{e}");
    let labels = Labels::from_raster(Raster::filled(100, 100, 3));
    let e = eval(gray.clone(), Some(labels), &p, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"floor\"") && e.contains("segment_3"), "{e}");
    let small = Labels::from_raster(Raster::filled(10, 10, 3));
    let e = eval(gray, Some(small), &[], 1.0).unwrap_err().to_string();
    assert!(e.contains("labels") && e.contains("10x10"), "{e}");
}

#[test]
fn box_reduce_averages_blocks() {
    let r = Raster::from_fn(5, 3, |x, y| (x + 10 * y) as f32);
    let o = box_reduce(&r, 2);
    assert_eq!(o.size(), (3, 2));
    assert_eq!(*o.at(0, 0), (0.0 + 1.0 + 10.0 + 11.0) / 4.0);
    assert_eq!(*o.at(2, 0), (4.0 + 14.0) / 2.0);
    assert_eq!(*o.at(2, 1), 24.0);
}

// ---- real paintings -------------------------------------------------------

fn painting(path: &str) -> Raster<f32> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path);
    let bytes = std::fs::read(&path).unwrap();
    let file = SourceFile {
        path,
        bytes: bytes.into(),
    };
    let img = decode_image(&file, &Limits::default()).unwrap();
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    lab_lightness(&img, &ctx).unwrap()
}

fn auto(gray: Raster<f32>) -> (Arc<Scene>, Outputs) {
    let out = eval(gray, None, &[], 1.0).unwrap();
    (scene_of(&out), out)
}

/// The reference for Perugino's *Delivery of the Keys* (800×445): the point
/// where the four orthogonals drawn on the annotated copy meet, fitted to
/// their white pixels (each line's RMS scatter 0.6–0.66 px; the six pairwise
/// intersections lie within 1.1 px of it): (400.1, 164.8) with pixel centres
/// at integers, i.e. (400.6, 165.3) in our coordinates.
const PERUGINO_VP: [f64; 2] = [400.6, 165.3];

#[test]
fn perugino_with_drawn_orthogonals() {
    let (s, out) = auto(painting(
        "tests/data/paintings/perugino_delivery_of_the_keys_vp_lines.jpg",
    ));
    let [x, y] = s.vanishing_point;
    let err = (x - PERUGINO_VP[0]).hypot(y - PERUGINO_VP[1]);
    eprintln!(
        "perugino lines: ({x:.1}, {y:.1}) err {err:.1} px, {:?}",
        out.stats
    );
    // The drawn lines are exact: 0.5 % of the 915 px diagonal.
    assert!(err < 4.6, "({x:.1}, {y:.1}) is {err:.1} px off");
}

/// The plain painting: its orthogonals are the paving lines of the piazza,
/// about one pixel wide and faint in this 800 px copy, and mostly hidden by
/// the figures, whose draperies give far more straight edges. Unrestricted,
/// the estimate follows the draperies; restricted with `lines_in` to a
/// segment covering the pavement (rows 186–261, as a user would outline it)
/// it lands in the temple's door, which is where the orthogonals meet (the
/// door opening spans x 388–415, y 155–192). Tolerance: 2 % of the diagonal
/// (18 px) from the drawn reference, whose own placement is by eye.
#[test]
fn perugino_painting_with_the_piazza_marked() {
    let g = painting("tests/data/paintings/perugino_delivery_of_the_keys.jpg");
    let (w, h) = g.size();
    let labels = Labels::from_raster(Raster::from_fn(w, h, |_, y| {
        if (186..262).contains(&y) { 1 } else { 2 }
    }));
    let mut m = BTreeMap::new();
    m.insert("segment_1".to_string(), ParamValue::Bool(true));
    let out = eval(g, Some(labels), &[("lines_in", ParamValue::Map(m))], 1.0).unwrap();
    let s = scene_of(&out);
    let [x, y] = s.vanishing_point;
    let err = (x - PERUGINO_VP[0]).hypot(y - PERUGINO_VP[1]);
    eprintln!(
        "perugino piazza: ({x:.1}, {y:.1}) err {err:.1} px, confidence {:.2}",
        s.confidence
    );
    assert!(err < 18.3, "({x:.1}, {y:.1}) is {err:.1} px off");
    assert!(
        (388.0..=415.0).contains(&x) && (155.0..=192.0).contains(&y),
        "({x:.1}, {y:.1})"
    );
}

#[test]
fn tabitha_fresco() {
    let (s, out) = auto(painting("../assets/paintings/masolino_tabitha.jpeg"));
    let [x, y] = s.vanishing_point;
    eprintln!("tabitha: ({x:.1}, {y:.1}), {:?}", out.stats);
    assert!(
        (x - 1170.0).abs() <= 30.0 && (y - 436.0).abs() <= 15.0,
        "({x:.1}, {y:.1})"
    );
}

/// Writes the detected segments of the paintings to /tmp/scene/*.csv for a
/// look (`cargo test ... dump_segments -- --ignored`).
#[test]
#[ignore = "debugging aid, not a check: writes the detected segments to /tmp/scene for plotting"]
fn dump_segments() {
    for (name, path) in [
        (
            "perugino",
            "tests/data/paintings/perugino_delivery_of_the_keys.jpg",
        ),
        (
            "perugino_lines",
            "tests/data/paintings/perugino_delivery_of_the_keys_vp_lines.jpg",
        ),
        ("tabitha", "../assets/paintings/masolino_tabitha.jpeg"),
    ] {
        let g = painting(path);
        let diag = (g.width() as f64).hypot(g.height() as f64);
        let factor = (diag / WORK_DIAGONAL_PX).ceil().max(1.0) as usize;
        let work = box_reduce(&g, factor);
        let segs = detect_segments(&work, 0.02 * diag / factor as f64);
        let mut s = String::new();
        for g in segs {
            let g = g.scaled(factor as f64);
            s += &format!("{},{},{},{},{}\n", g.a[0], g.a[1], g.b[0], g.b[1], g.width);
        }
        std::fs::write(format!("/tmp/scene/{name}.csv"), s).unwrap();
    }
}

/// Prints the unrestricted estimate on the plain Perugino (for the record:
/// the draperies outvote the faint paving lines).
#[test]
#[ignore = "records a known limitation (fully automatic VP on the plain Perugino is 353 px off); prints, asserts nothing"]
fn perugino_unrestricted() {
    let (s, _) = auto(painting(
        "tests/data/paintings/perugino_delivery_of_the_keys.jpg",
    ));
    let [x, y] = s.vanishing_point;
    let err = (x - PERUGINO_VP[0]).hypot(y - PERUGINO_VP[1]);
    eprintln!(
        "perugino unrestricted: ({x:.1}, {y:.1}) err {err:.1} px, confidence {:.2}",
        s.confidence
    );
}
