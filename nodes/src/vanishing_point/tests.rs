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
    for (name, v) in params {
        let spec = node.params().iter().find(|p| p.name == *name).unwrap();
        spec.kind.check(v).unwrap();
    }
    let inputs = [
        Some(Value::Gray(Arc::new(gray))),
        labels.map(|l| Value::Labels(Arc::new(l))),
    ];
    crate::testing::eval_with(&node, &inputs, params, scale, &CancelToken::new())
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

/// `lines` mode: ends of drawn lines as consecutive points.
fn drawn(lines: &[[f64; 4]]) -> ParamValue {
    ParamValue::Points(
        lines
            .iter()
            .flat_map(|l| [[l[0], l[1]], [l[2], l[3]]])
            .collect(),
    )
}

fn lines_mode(w: usize, h: usize, lines: &[[f64; 4]], scale: f64) -> Result<Outputs, NodeError> {
    eval(
        Raster::filled(w, h, 0.5),
        None,
        &[
            ("mode", ParamValue::Text("lines".into())),
            ("lines", drawn(lines)),
        ],
        scale,
    )
}

#[test]
fn drawn_lines_meet_at_v_at_any_scale_even_outside() {
    // Four exact orthogonals through V = (260, -30), above the picture.
    let v = [260.0, -30.0];
    let lines: Vec<[f64; 4]> = [(40.0, 180.0), (90.0, 190.0), (330.0, 200.0), (390.0, 150.0)]
        .iter()
        .map(|&(x, y)| {
            let t = 0.6;
            [x, y, x + t * (v[0] - x), y + t * (v[1] - y)]
        })
        .collect();
    for scale in [1.0, 0.25] {
        let out = lines_mode(400, 200, &lines, scale).unwrap();
        let s = scene_of(&out);
        let [x, y] = s.vanishing_point;
        assert!(
            (x - v[0] * scale).abs() < 1e-9 && (y - v[1] * scale).abs() < 1e-9,
            "({x}, {y}) at scale {scale}"
        );
        assert_eq!(s.confidence, 1.0);
        assert!(matches!(out.stats.get("max_miss_px"), Some(Stat::Float(m)) if *m < 1e-9));
        assert!(s.notes.iter().any(|n| n.contains("4 drawn lines meet")));
        // The scene carries the drawn lines at this scale, for the overlay.
        assert_eq!(s.lines.len(), 4);
        let first = s.lines[0];
        assert_eq!(first.role, crate::scene::LineRole::Supports);
        assert!(
            (first.a[0] - 40.0 * scale).abs() < 1e-9 && (first.a[1] - 180.0 * scale).abs() < 1e-9
        );
    }
}

/// The plain Perugino's four painted paving stripes, as a user would draw
/// them (the ends picked in `scripts/vp_reference/pe_plain.json`): V lands at
/// the foot of the temple's door, (380.4, 185.9), 4.7 px from the
/// edge-profile fit of the same stripes, and the report says how far each
/// line misses (4.9 px RMS).
#[test]
fn drawn_paving_stripes_place_the_perugino_v_in_the_door() {
    let lines = [
        [205.0, 243.0, 308.0, 206.0],
        [300.0, 277.0, 370.0, 205.0],
        [445.0, 212.0, 585.0, 257.0],
        [590.0, 218.0, 765.0, 247.0],
    ];
    let out = lines_mode(800, 445, &lines, 1.0).unwrap();
    let s = scene_of(&out);
    let [x, y] = s.vanishing_point;
    // The refined fit of the same four stripes: (384.7, 183.9), se 11 px.
    assert!((x - 384.7).hypot(y - 183.9) < 11.0, "({x:.1}, {y:.1})");
    // The door opening spans x 388–415, y 155–192 (give or take the fit).
    assert!(
        (370.0..=420.0).contains(&x) && (150.0..=200.0).contains(&y),
        "({x:.1}, {y:.1})"
    );
    let Some(Stat::Float(rms)) = out.stats.get("rms_miss_px") else {
        panic!("no rms_miss_px")
    };
    assert!(*rms > 0.0 && *rms < 15.0, "{rms}");
}

#[test]
fn drawn_lines_errors_name_the_problem() {
    let cases: &[(&[[f64; 4]], &str)] = &[
        (&[[0.0, 0.0, 10.0, 10.0]], "needs at least 2"),
        (
            &[[0.0, 0.0, 10.0, 10.0], [5.0, 5.0, 5.2, 5.2]],
            "line 2 is shorter than a pixel",
        ),
        (
            &[[0.0, 0.0, 100.0, 10.0], [0.0, 20.0, 100.0, 30.0]],
            "parallel or meet more than",
        ),
    ];
    for (lines, needle) in cases {
        let e = lines_mode(200, 100, lines, 1.0).unwrap_err().to_string();
        assert!(e.contains("`lines`") && e.contains(needle), "{e}");
    }
    let odd = eval(
        Raster::filled(200, 100, 0.5),
        None,
        &[
            ("mode", ParamValue::Text("lines".into())),
            (
                "lines",
                ParamValue::Points(vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),
            ),
        ],
        1.0,
    )
    .unwrap_err()
    .to_string();
    assert!(
        odd.contains("has 3 points") && odd.contains("even number"),
        "{odd}"
    );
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

/// Tolerance of the automatic estimate on the paintings, as a fraction of
/// the image diagonal. Justification: (1) it is at least 2.5 times the
/// uncertainty of every reference below (their standard errors are 0.04–0.80
/// % of the diagonal and their largest leave-one-out shifts 0.05–0.76 %), so
/// a pass or a failure is the estimate's, not the reference's; (2) what the
/// relief takes from V is mainly the horizon row, from which the floor and
/// ceiling ramps grow linearly: a horizon off by δ changes the ramp at a
/// row a distance D from it by δ / D, and 2 % of the diagonal is 2.4–3.5 %
/// of the picture height on these formats, under 8 % of the ramp at the
/// frame (D ≥ 0.45 H on all of them) — less than the rounding of a floor
/// into a few millimetres of relief, and far less than the figures' own
/// heights.
const TOLERANCE_DIAGONALS: f64 = 0.02;

/// Runs the automatic estimate on `file` (under `nodes/`), prints the
/// numbers and returns (error in px, error in diagonals, confidence).
fn auto_vs_reference(name: &str, file: &str, reference: [f64; 2]) -> (f64, f64, f64) {
    let g = painting(file);
    let diag = (g.width() as f64).hypot(g.height() as f64);
    let (s, out) = auto(g);
    let [x, y] = s.vanishing_point;
    let err = (x - reference[0]).hypot(y - reference[1]);
    eprintln!(
        "{name}: auto ({x:.1}, {y:.1}) reference ({:.1}, {:.1}) error {err:.1} px = {:.2} % of \
         the diagonal, confidence {:.3} (support {:?}, spread {:?}, significance {:?})",
        reference[0],
        reference[1],
        100.0 * err / diag,
        s.confidence,
        out.stats.get("support_diag"),
        out.stats.get("spread"),
        out.stats.get("significance_sigma"),
    );
    (err, err / diag, s.confidence)
}

/// The low-confidence note of the automatic estimate on `file`.
fn low_confidence_note(file: &str) -> String {
    let (s, _) = auto(painting(file));
    s.notes
        .iter()
        .find(|n| n.starts_with("low confidence"))
        .cloned()
        .unwrap_or_default()
}

/// A miss (beyond the tolerance) of the automatic estimate must be flagged:
/// its confidence below [`CONFIDENT`].
fn assert_flagged_if_missed(name: &str, file: &str, reference: [f64; 2]) {
    let (_, frac, conf) = auto_vs_reference(name, file, reference);
    if frac >= TOLERANCE_DIAGONALS {
        assert!(
            conf < CONFIDENT,
            "{name}: missed by {frac:.3} diagonals yet confident"
        );
    }
}

/// Asserts the estimate is within [`TOLERANCE_DIAGONALS`] and confident.
fn assert_found(name: &str, file: &str, reference: [f64; 2]) {
    let (err, frac, conf) = auto_vs_reference(name, file, reference);
    assert!(
        frac < TOLERANCE_DIAGONALS,
        "{name}: {err:.1} px = {:.2} % of the diagonal",
        100.0 * frac
    );
    assert!(conf >= CONFIDENT, "{name}: confidence {conf:.3}");
}

// The references below were fitted by hand (the script and the picked lines
// are in `scripts/vp_reference/`): clear orthogonals were picked by eye on
// the full-size copies in /work/shared/data/paintings, each was refined to
// the sub-pixel edge (or thin-line) profile across it, and V is the least-
// squares point of the refined lines. "rms" is the RMS distance of those
// lines from V, "se" the standard error of V from that scatter, "loo" the
// largest shift of V when one line is left out. Coordinates are ours (pixel
// (i, j) covers [i, i+1) × [j, j+1)); for the downscaled test copies they are
// multiplied by the copy's scale.

/// Perugino's *Delivery of the Keys* (800×445): the point where the four
/// orthogonals drawn on the annotated copy meet, fitted to their white
/// pixels (each line's RMS scatter 0.6–0.66 px; the six pairwise
/// intersections lie within 1.1 px of it): (400.1, 164.8) with pixel centres
/// at integers, i.e. (400.6, 165.3) in our coordinates (the edge-profile fit
/// of the script gives (400.5, 165.5), se 0.4 px). It lies in the temple's
/// door. The drawn lines are someone's reading of the painting, not the
/// painting: four painted paving stripes of the plain copy, fitted the same
/// way (`scripts/vp_reference/pe_plain.json`), meet at (384.7, 183.9), rms
/// 6.0 px, se 11.0 px, loo 17.9 px — 24.5 px (2.7 % of the diagonal) lower
/// left, at the foot of the door. We keep the drawn point, which is exact,
/// for the tests.
const PERUGINO_VP: [f64; 2] = [400.6, 165.3];

/// Raphael's *School of Athens* (2560×1986, diagonal 3240 px): 12 lines —
/// the lower edges of the left and right entablatures over the first bay and
/// ten edges of the floor's inlaid pattern — meet at (1318.8, 1026.7): rms
/// 6.8 px, se 5.2 px (0.16 %), loo 2.8 px. Between Plato and Aristotle, as
/// art historians place it. The test copy is downscaled to 1200 px (×0.46875).
const RAPHAEL_VP: [f64; 2] = [1318.8 * 0.468_75, 1026.7 * 0.468_75];

/// Leonardo's *Last Supper* (1996×1125, diagonal 2291 px): the top edges of
/// the four tapestries on each wall (8 lines) meet at (995.9, 587.4): rms 5.9
/// px, se 6.0 px (0.26 %), loo 5.0 px — on Christ's head, as is well known
/// (Leonardo's nail hole is at his right temple).
const LAST_SUPPER_VP: [f64; 2] = [995.9, 587.4];

/// *St Jerome in his study* (1152×829, diagonal 1419 px; the TUM "oil
/// painting"): the central ceiling beam's shadow edge, the desk platform's
/// edge, the left archway's floor junction and step, and the fireplace hood's
/// two side edges (6 lines) meet at (781.4, 513.3): rms 4.8 px, se 6.0 px
/// (0.42 %), loo 10.8 px (0.76 %; the beam is the only line from above).
const ST_JEROME_VP: [f64; 2] = [781.4, 513.3];

/// *Die Oude Kerk in Amsterdam* (2000×1588, diagonal 2554 px): five joints
/// of the floor slabs meet at (771.4, 1129.7): rms 3.7 px, se 4.7 px (0.18 %),
/// loo 5.0 px. The test copy is downscaled to 1200 px (×0.6).
const OUDE_KERK_VP: [f64; 2] = [771.4 * 0.6, 1129.7 * 0.6];

/// Masolino's *Tabitha* (2112×1080, diagonal 2372 px): the left loggia's
/// cornice, plinth and step and the right loggia's architrave, roof and
/// floor edges (8 lines) meet at (1176.7, 423.3): rms 14.1 px, se 13.3 px
/// (0.56 %), loo 13.2 px — a fresco whose painted orthogonals do not meet
/// exactly.
const TABITHA_VP: [f64; 2] = [1176.7, 423.3];

/// Fra Angelico's *Annunciation* in San Marco (1568×1138, diagonal 1937 px):
/// the three tie rods of the left arcade, the one of the right room, the two
/// edges of the loggia floor against the lawn and the carpet's left edge (7
/// lines) meet at (965.3, 373.8), in the little window: rms 3.6 px, se 5.1
/// px (0.26 %), loo 4.1 px.
const FRA_ANGELICO_VP: [f64; 2] = [965.3, 373.8];

/// Perugino's *Pietà* (Uffizi, 2351×2283, diagonal 3277 px): the receding
/// mouldings of the arcade's capitals, six on the left and seven on the
/// right (13 lines, `scripts/vp_reference/pi.json`), meet at (1180.1,
/// 1911.6), on the Virgin's lap and on the arcade's axis of symmetry: rms
/// 30.4 px, se 26.1 px (0.80 %), loo 15.7 px (0.48 %) — the least precise
/// reference, since the mouldings are short (50–150 px) and far from V.
const PIETA_VP: [f64; 2] = [1180.1, 1911.6];

#[test]
fn perugino_with_drawn_orthogonals() {
    assert_found(
        "perugino lines",
        "tests/data/paintings/perugino_delivery_of_the_keys_vp_lines.jpg",
        PERUGINO_VP,
    );
}

#[test]
fn raphael_school_of_athens() {
    assert_found(
        "raphael",
        "tests/data/paintings/raphael_school_of_athens_1200.jpg",
        RAPHAEL_VP,
    );
}

#[test]
fn leonardo_last_supper() {
    assert_found(
        "last supper",
        "tests/data/paintings/leonardo_last_supper.jpg",
        LAST_SUPPER_VP,
    );
}

#[test]
fn st_jerome_in_his_study() {
    assert_found(
        "st jerome",
        "tests/data/paintings/st_jerome_in_study_interior.jpg",
        ST_JEROME_VP,
    );
}

#[test]
fn oude_kerk_interior() {
    assert_found(
        "oude kerk",
        "tests/data/paintings/oude_kerk_amsterdam_interior_1200.jpg",
        OUDE_KERK_VP,
    );
}

#[test]
fn tabitha_fresco() {
    assert_found(
        "tabitha",
        "../assets/paintings/masolino_tabitha.jpeg",
        TABITHA_VP,
    );
}

/// The *Pietà*'s arcade is seen from below: every orthogonal lies above V,
/// in two narrow arms (the capitals left and right), and the floor is
/// hidden by the figures. The estimate finds V (0.7 % of the diagonal off;
/// with the score's γ at ½ it was a confident 13.9 % miss on the figures'
/// edges) but flags it: the support's spread is 0.07, like a drapery's
/// pencil, so the confidence is 0.15.
#[test]
fn perugino_pieta_is_found() {
    let (err, frac, conf) = auto_vs_reference(
        "pieta",
        "tests/data/paintings/perugino_pieta_uffizi.jpg",
        PIETA_VP,
    );
    assert!(
        frac < TOLERANCE_DIAGONALS,
        "pieta: {err:.1} px = {:.2} % of the diagonal",
        100.0 * frac
    );
    assert!(conf < CONFIDENT, "pieta: confidence {conf:.3}");
    // The note says why: one-sided support, not short or chance support.
    let note = low_confidence_note("tests/data/paintings/perugino_pieta_uffizi.jpg");
    assert!(note.contains("from one side of it (spread 0.07"), "{note}");
    assert!(
        !note.contains("short") && !note.contains("chance"),
        "{note}"
    );
}

#[test]
#[ignore = "known limitation: on the Pietà the estimate is right (0.7 % of the diagonal) but its \
            confidence is 0.15, because all its support lies in a narrow fan above V (spread \
            0.08); prints, asserts tolerance and confidence"]
fn perugino_pieta_confident() {
    assert_found(
        "pieta",
        "tests/data/paintings/perugino_pieta_uffizi.jpg",
        PIETA_VP,
    );
}

/// Portraits have no perspective: whatever point the estimate picks, its
/// confidence stays below [`CONFIDENT`], which every correct estimate on the
/// perspective paintings above exceeds.
#[test]
fn portraits_have_low_confidence() {
    for (name, file) in [
        ("mona lisa", "tests/data/paintings/leonardo_mona_lisa.jpg"),
        (
            "pearl earring",
            "tests/data/paintings/vermeer_girl_with_a_pearl_earring.jpg",
        ),
        (
            "ermine",
            "tests/data/paintings/leonardo_lady_with_an_ermine.jpg",
        ),
    ] {
        let (s, out) = auto(painting(file));
        eprintln!(
            "{name}: auto {:?} confidence {:.3} (support {:?}, spread {:?}, significance {:?})",
            s.vanishing_point,
            s.confidence,
            out.stats.get("support_diag"),
            out.stats.get("spread"),
            out.stats.get("significance_sigma"),
        );
        assert!(s.confidence < CONFIDENT, "{name}: {}", s.confidence);
        assert!(s.report().contains("low confidence"), "{}", s.report());
        eprintln!("{name}: {}", low_confidence_note(file));
    }
}

/// The Annunciation's orthogonals are the tie rods (3–4° from horizontal,
/// inside `exclude_deg`) and a few floor edges, so the automatic estimate
/// misses V (376 px, 19 % of the diagonal, at the angel's wing) — but says
/// so: its confidence is far below [`CONFIDENT`].
#[test]
fn fra_angelico_miss_is_flagged() {
    assert_flagged_if_missed(
        "fra angelico",
        "tests/data/paintings/fra_angelico_annunciation_san_marco.jpg",
        FRA_ANGELICO_VP,
    );
    // The robe's folds under the wing: short and one-sided, though not chance.
    let note = low_confidence_note("tests/data/paintings/fra_angelico_annunciation_san_marco.jpg");
    assert!(note.contains("short (0.15 image diagonals"), "{note}");
    assert!(note.contains("from one side of it"), "{note}");
    assert!(!note.contains("chance"), "{note}");
}

#[test]
#[ignore = "known limitation: fully automatic VP on Fra Angelico's Annunciation is 377 px \
            (19.4 % of the diagonal) off, confidence 0.13 (its orthogonals are nearly \
            horizontal); prints, asserts the tolerance"]
fn fra_angelico_within_tolerance() {
    assert_found(
        "fra angelico",
        "tests/data/paintings/fra_angelico_annunciation_san_marco.jpg",
        FRA_ANGELICO_VP,
    );
}

/// The plain painting: its orthogonals are the paving lines of the piazza,
/// about one pixel wide and faint in this 800 px copy, and mostly hidden by
/// the figures, whose draperies give far more straight edges. Unrestricted,
/// the estimate follows the draperies; restricted with `lines_in` to a
/// segment covering the pavement (rows 186–261, as a user would outline it)
/// it lands in the temple's door, which is where the orthogonals meet (the
/// door opening spans x 388–415, y 155–192).
#[test]
fn perugino_painting_with_the_piazza_marked() {
    let g = painting("tests/data/paintings/perugino_delivery_of_the_keys.jpg");
    let (w, h) = g.size();
    let diag = (w as f64).hypot(h as f64);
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
    assert!(
        err < TOLERANCE_DIAGONALS * diag,
        "({x:.1}, {y:.1}) is {err:.1} px off"
    );
    assert!(
        (388.0..=415.0).contains(&x) && (155.0..=192.0).contains(&y),
        "({x:.1}, {y:.1})"
    );
}

/// Unrestricted, the plain Perugino's draperies and near-horizontal sky
/// streaks give more converging straight edges than its faint paving lines.
/// Ranked by length alone they won (79 px, 8.6 % of the diagonal, off, at the
/// figures); with each supporter weighted by its rectilinear context (the
/// pavement's transversal stripes and the buildings' horizontals and
/// verticals around the paving lines, none around the folds and streaks)
/// the estimate is the paving lines' point, (406, 177), 1.4 % of the
/// diagonal from the drawn orthogonals' point and 24 px from the painted
/// stripes' own meeting point. It stays flagged, and says why: its support
/// is about two standard deviations above chance, less than chance gives
/// the best of the search's hypotheses.
#[test]
fn perugino_is_found_but_flagged() {
    let (err, frac, conf) = auto_vs_reference(
        "perugino unrestricted",
        "tests/data/paintings/perugino_delivery_of_the_keys.jpg",
        PERUGINO_VP,
    );
    assert!(
        frac < TOLERANCE_DIAGONALS,
        "perugino: {err:.1} px = {:.2} % of the diagonal",
        100.0 * frac
    );
    assert!(conf < CONFIDENT, "perugino: confidence {conf:.3}");
    // Long and spread enough, but at chance level: only that is named.
    let note = low_confidence_note("tests/data/paintings/perugino_delivery_of_the_keys.jpg");
    assert!(
        note.contains("hardly more than chance (2.0 standard deviations"),
        "{note}"
    );
    assert!(
        !note.contains("short") && !note.contains("one side"),
        "{note}"
    );
}

/// The estimate on the plain Perugino is right but not confident.
#[test]
#[ignore = "known limitation: on the plain Perugino the automatic estimate is right (1.4 % of \
            the diagonal) but its confidence is 0.17, because its support is only 2.0 standard \
            deviations above chance; prints, asserts tolerance and confidence"]
fn perugino_confident() {
    assert_found(
        "perugino unrestricted",
        "tests/data/paintings/perugino_delivery_of_the_keys.jpg",
        PERUGINO_VP,
    );
}

/// Debugging aid: writes the detected segments of each painting to
/// `/tmp/vpseg/<name>.csv` (x0,y0,x1,y1,width).
#[test]
#[ignore = "debugging aid, not a check"]
fn dump_segments() {
    std::fs::create_dir_all("/tmp/vpseg").unwrap();
    for (name, file, _) in PAINTINGS {
        let g = painting(file);
        let (w, h) = g.size();
        let diag = (w as f64).hypot(h as f64);
        // The node's defaults.
        let specs = VanishingPoint.params();
        let values: Vec<ParamValue> = specs.iter().map(|p| p.kind.default_value()).collect();
        let files = BTreeMap::new();
        let s = VpSettings::from_params(&Params::new(specs, &values, &files), diag, 1.0).unwrap();
        let found = auto_vanishing_point(&g, None, &s).unwrap();
        let mut csv = format!("# {w} {h} {:?}\n", found.estimate.point);
        for sg in &found.segments {
            csv += &format!(
                "{},{},{},{},{}\n",
                sg.a[0], sg.a[1], sg.b[0], sg.b[1], sg.width
            );
        }
        std::fs::write(format!("/tmp/vpseg/{name}.csv"), csv).unwrap();
    }
}

/// Fra Angelico with the two figures outlined in an SVG segmentation (read
/// by `svg_labels`' rasteriser), as a user marks them for the scene (they
/// are its frontal planes) and as the low-confidence note advises:
/// `lines_in` set to false on both, so the robe's folds and the
/// wing's feathers, which outvote the loggia unrestricted (19 % off), no
/// longer count. The outlines are rough polygons (about ten corners each,
/// drawn on a 1024 px wide view); grown or shrunk by 10–20 % about their
/// centres they give the same point, so the result does not hang on how
/// closely the user draws. (Their bounding boxes do not do: they also hide
/// the central column and the door, and the estimate then fails.) The
/// support that is left is short, so the estimate stays below the
/// confidence bar: right, but flagged, as on the *Pietà*.
#[test]
fn fra_angelico_with_the_figures_marked() {
    let g = painting("tests/data/paintings/fra_angelico_annunciation_san_marco.jpg");
    let (w, h) = g.size();
    let diag = (w as f64).hypot(h as f64);
    let k = w as f64 / 1024.0;
    let angel: &[(f64, f64)] = &[
        (120.0, 380.0),
        (300.0, 250.0),
        (405.0, 238.0),
        (500.0, 238.0),
        (500.0, 335.0),
        (470.0, 400.0),
        (495.0, 665.0),
        (235.0, 665.0),
        (300.0, 500.0),
        (320.0, 400.0),
    ];
    let mary: &[(f64, f64)] = &[
        (545.0, 585.0),
        (600.0, 450.0),
        (655.0, 300.0),
        (665.0, 205.0),
        (775.0, 205.0),
        (785.0, 290.0),
        (865.0, 460.0),
        (855.0, 615.0),
        (700.0, 645.0),
        (600.0, 610.0),
    ];
    for grow in [0.9, 1.0, 1.2] {
        // The outline grown by `grow` about its mean corner, in painting pixels.
        let outline = |poly: &[(f64, f64)]| -> Vec<(f64, f64)> {
            let n = poly.len() as f64;
            let cx = poly.iter().map(|p| p.0).sum::<f64>() / n;
            let cy = poly.iter().map(|p| p.1).sum::<f64>() / n;
            poly.iter()
                .map(|p| ((cx + grow * (p.0 - cx)) * k, (cy + grow * (p.1 - cy)) * k))
                .collect()
        };
        let polygon = |id: &str, poly: &[(f64, f64)]| {
            let pts: Vec<String> = outline(poly)
                .iter()
                .map(|(x, y)| format!("{x},{y}"))
                .collect();
            format!("<polygon id=\"{id}\" points=\"{}\"/>", pts.join(" "))
        };
        let svg = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" \
             viewBox=\"0 0 {w} {h}\">{}{}</svg>",
            polygon("angel", angel),
            polygon("mary", mary)
        );
        let doc = crate::svg_labels::parse_svg(svg.as_bytes()).unwrap();
        let (labels, hidden) = crate::svg_labels::rasterize_doc(&doc, (w, h), (1.0, 1.0));
        assert!(hidden.is_empty(), "{hidden:?}");
        let mut marks = BTreeMap::new();
        marks.insert("angel".to_string(), ParamValue::Bool(false));
        marks.insert("mary".to_string(), ParamValue::Bool(false));
        let out = eval(
            g.clone(),
            Some(labels),
            &[("lines_in", ParamValue::Map(marks))],
            1.0,
        )
        .unwrap();
        let s = scene_of(&out);
        let [x, y] = s.vanishing_point;
        let err = (x - FRA_ANGELICO_VP[0]).hypot(y - FRA_ANGELICO_VP[1]);
        eprintln!(
            "fra angelico, figures marked (outlines ×{grow}): ({x:.1}, {y:.1}) err {err:.1} px \
             = {:.2} % of the diagonal, confidence {:.2}",
            100.0 * err / diag,
            s.confidence
        );
        assert!(
            err < TOLERANCE_DIAGONALS * diag,
            "outlines ×{grow}: ({x:.1}, {y:.1}) is {err:.1} px off"
        );
    }
}

/// The candidate points a flagged estimate's note lists, in painting pixels.
fn listed_candidates(note: &str) -> Vec<[f64; 2]> {
    let list = note.split_once("): ").map_or("", |(_, l)| l);
    list.split("; ")
        .enumerate()
        .filter_map(|(k, c)| {
            // "N (x, y) confidence c", numbered from 1.
            let (n, c) = c.split_once(' ')?;
            assert_eq!(n, (k + 1).to_string(), "{note}");
            let inner = c.strip_prefix('(')?.split_once(')')?.0;
            let (x, y) = inner.split_once(", ")?;
            Some([x.parse().ok()?, y.parse().ok()?])
        })
        .collect()
}

/// Flagged misses list the right point among the other candidates, so a
/// user reading the report can pick it with `mode` "manual" (or `rilievo
/// pin --candidate N`): Fra Angelico at full scale (its second listed
/// candidate, 0.5 % of the diagonal off) and the plain Perugino at a
/// preview scale of ½ (a 400 px copy, where the estimate misses and the
/// right point is the first listed, 1.6 % off). The listed points are in
/// painting pixels.
#[test]
fn flagged_misses_list_the_right_point_among_the_candidates() {
    for (name, file, reference, reduce, listed_as) in [
        (
            "fra angelico",
            "tests/data/paintings/fra_angelico_annunciation_san_marco.jpg",
            FRA_ANGELICO_VP,
            1,
            2,
        ),
        (
            "perugino",
            "tests/data/paintings/perugino_delivery_of_the_keys.jpg",
            PERUGINO_VP,
            2,
            1,
        ),
    ] {
        let g = painting(file);
        let diag = (g.width() as f64).hypot(g.height() as f64);
        let off = |p: [f64; 2]| (p[0] - reference[0]).hypot(p[1] - reference[1]);
        let out = eval(box_reduce(&g, reduce), None, &[], 1.0 / reduce as f64).unwrap();
        let s = scene_of(&out);
        // A miss, and flagged.
        let v = s.vanishing_point.map(|c| c * reduce as f64);
        assert!(off(v) >= TOLERANCE_DIAGONALS * diag, "{name}: {v:?}");
        assert!(s.confidence < CONFIDENT, "{name}: {}", s.confidence);
        let note = s
            .notes
            .iter()
            .find(|n| n.starts_with("other candidates"))
            .unwrap_or_else(|| panic!("{name}: no candidates in {:?}", s.notes));
        eprintln!("{name} at 1/{reduce}: {note}");
        let listed = listed_candidates(note);
        // The scene carries them (for the overlay), and the lines with
        // their roles: as many supporters as the estimate's inliers.
        assert_eq!(s.candidates.len(), listed.len());
        let supports = s
            .lines
            .iter()
            .filter(|l| l.role == crate::scene::LineRole::Supports)
            .count();
        assert_eq!(
            out.stats.get("inliers"),
            Some(&Stat::Int(supports as i64)),
            "{name}"
        );
        assert!(
            (2..=ALTERNATIVES).contains(&listed.len()),
            "{name}: {listed:?}"
        );
        let right = listed[listed_as - 1];
        assert!(
            off(right) < TOLERANCE_DIAGONALS * diag,
            "{name} at 1/{reduce}: candidate {listed_as} {right:?} is {:.1} px off",
            off(right)
        );
    }
}

/// The estimate is a function of the painting, not of the evaluation scale,
/// where the scale does not change what the detector sees: the *Pietà*
/// (3277 px diagonal) is reduced ×2 for line detection, so its half-scale
/// preview is reduced ×1 to the same copy and must give the full run's V
/// and confidence (the inlier tolerance of short segments is counted in
/// the painting's pixels; counted in the input's, the preview had been a
/// confident miss on the figures, 17.8 % off at 0.79). At a third of the
/// scale the copy is smaller than the full run's, and the notes say so.
#[test]
fn a_preview_reduced_to_the_full_runs_copy_gives_the_full_runs_estimate() {
    let g = painting("tests/data/paintings/perugino_pieta_uffizi.jpg");
    let run = |f: usize| {
        let out = eval(box_reduce(&g, f), None, &[], 1.0 / f as f64).unwrap();
        let s = scene_of(&out);
        let [x, y] = s.vanishing_point;
        ([x * f as f64, y * f as f64], s.confidence, s.notes.clone())
    };
    let (full, c_full, n_full) = run(1);
    let (half, c_half, n_half) = run(2);
    eprintln!("pietà: full {full:?} {c_full:.3}, half {half:?} {c_half:.3}");
    assert!(
        (full[0] - half[0]).hypot(full[1] - half[1]) < 1.0,
        "{full:?} against {half:?}"
    );
    assert!((c_full - c_half).abs() < 0.01, "{c_full} against {c_half}");
    let preview_note = |n: &[String]| n.iter().any(|n| n.starts_with("at this scale"));
    assert!(
        !preview_note(&n_full) && !preview_note(&n_half),
        "{n_half:?}"
    );
    let (_, _, n_third) = run(3);
    assert!(preview_note(&n_third), "{n_third:?}");
}

/// Every test painting: a short name, the file (under `nodes/`) and the
/// reference V (none for the portraits).
const PAINTINGS: [(&str, &str, Option<[f64; 2]>); 12] = [
    (
        "pe",
        "tests/data/paintings/perugino_delivery_of_the_keys.jpg",
        Some(PERUGINO_VP),
    ),
    (
        "pl",
        "tests/data/paintings/perugino_delivery_of_the_keys_vp_lines.jpg",
        Some(PERUGINO_VP),
    ),
    (
        "ra",
        "tests/data/paintings/raphael_school_of_athens_1200.jpg",
        Some(RAPHAEL_VP),
    ),
    (
        "ls",
        "tests/data/paintings/leonardo_last_supper.jpg",
        Some(LAST_SUPPER_VP),
    ),
    (
        "sj",
        "tests/data/paintings/st_jerome_in_study_interior.jpg",
        Some(ST_JEROME_VP),
    ),
    (
        "ok",
        "tests/data/paintings/oude_kerk_amsterdam_interior_1200.jpg",
        Some(OUDE_KERK_VP),
    ),
    (
        "ta",
        "../assets/paintings/masolino_tabitha.jpeg",
        Some(TABITHA_VP),
    ),
    (
        "fa",
        "tests/data/paintings/fra_angelico_annunciation_san_marco.jpg",
        Some(FRA_ANGELICO_VP),
    ),
    (
        "pi",
        "tests/data/paintings/perugino_pieta_uffizi.jpg",
        Some(PIETA_VP),
    ),
    ("ml", "tests/data/paintings/leonardo_mona_lisa.jpg", None),
    (
        "pe2",
        "tests/data/paintings/vermeer_girl_with_a_pearl_earring.jpg",
        None,
    ),
    (
        "er",
        "tests/data/paintings/leonardo_lady_with_an_ermine.jpg",
        None,
    ),
];

/// Debugging aid: prints every painting's automatic estimate, its error,
/// confidence and candidates' errors, at a preview scale of 1/k with
/// `VP_TABLE_SCALE=k` (the painting box-reduced by k), so that a change to
/// the estimate can be judged on all of them at once; `VP_TABLE_NOTES=1`
/// adds each scene's notes (the candidates' points and confidences).
#[test]
#[ignore = "debugging aid, not a check: prints a table"]
fn every_painting_table() {
    let f: usize = std::env::var("VP_TABLE_SCALE")
        .map(|v| v.parse().unwrap())
        .unwrap_or(1)
        .max(1);
    let notes = std::env::var_os("VP_TABLE_NOTES").is_some();
    let mut rows = String::new();
    for (name, file, r) in PAINTINGS {
        let g = painting(file);
        let diag = (g.width() as f64).hypot(g.height() as f64);
        let out = eval(box_reduce(&g, f), None, &[], 1.0 / f as f64).unwrap();
        let s = scene_of(&out);
        let [x, y] = s.vanishing_point.map(|c| c * f as f64);
        let off = |p: [f64; 2]| r.map(|r| 100.0 * (p[0] - r[0]).hypot(p[1] - r[1]) / diag);
        let pct = |e: Option<f64>| e.map_or("-".to_string(), |e| format!("{e:.2} %"));
        rows += &format!(
            "{name:4} {:>8} confidence {:.2} at ({x:.0}, {y:.0}); candidates",
            pct(off([x, y])),
            s.confidence
        );
        for c in &s.candidates {
            rows += &format!(" {}", pct(off(c.map(|v| v * f as f64))));
        }
        rows += "\n";
        if notes {
            for n in &s.notes {
                rows += &format!("    {n}\n");
            }
        }
    }
    eprintln!("at 1/{f}:\n{rows}");
}
