use super::heights::*;
use crate::raster::Raster;

/// A smooth bump surface z(x, y) (pixels) with its gradient.
fn surface(x: f64, y: f64, w: f64, h: f64) -> (f64, f64, f64) {
    let (u, v) = (x / w - 0.5, y / h - 0.5);
    let a = 0.25 * w;
    let z = a * ((3.0 * u).cos() * (2.0 * v).cos() + 0.3 * (5.0 * u + 4.0 * v).sin());
    let zx = a * (-3.0 * (3.0 * u).sin() * (2.0 * v).cos() + 1.5 * (5.0 * u + 4.0 * v).cos()) / w;
    let zy = a * (-2.0 * (3.0 * u).cos() * (2.0 * v).sin() + 1.2 * (5.0 * u + 4.0 * v).cos()) / h;
    (z, zx, zy)
}

fn irregular_mask(w: usize, h: usize) -> Raster<bool> {
    Raster::from_fn(w, h, |x, y| {
        let (u, v) = (x as f64 / w as f64 - 0.5, y as f64 / h as f64 - 0.5);
        let r = (u * u + v * v).sqrt();
        let t = v.atan2(u);
        let inside = r < 0.42 + 0.05 * (5.0 * t).sin();
        let hole = ((u - 0.1).powi(2) + (v + 0.05).powi(2)).sqrt() < 0.06;
        inside && !hole
    })
}

#[test]
fn heights_from_exact_normals_of_a_smooth_surface() {
    let (w, h) = (160, 120);
    let mask = irregular_mask(w, h);
    let truth = Raster::from_fn(w, h, |x, y| surface(x as f64, y as f64, w as f64, h as f64));
    let normals = truth.map(|&(_, zx, zy)| {
        let n = (zx * zx + zy * zy + 1.0).sqrt();
        [(-zx / n) as f32, (zy / n) as f32, (1.0 / n) as f32]
    });
    let (z, rep) =
        heights_from_normals(
            &normals,
            &mask,
            None,
            &HeightsOptions::default(),
            |_| Ok(()),
        )
        .unwrap();
    // Compare up to the constant.
    let m = mask.data();
    let pairs: Vec<(f64, f64)> = z
        .data()
        .iter()
        .zip(truth.data())
        .zip(m)
        .filter(|(_, in_d)| **in_d)
        .map(|((&a, &(t, _, _)), _)| (f64::from(a), t))
        .collect();
    let n = pairs.len() as f64;
    let off = pairs.iter().map(|(a, t)| t - a).sum::<f64>() / n;
    let rmse = (pairs
        .iter()
        .map(|(a, t)| (a + off - t).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let (lo, hi) = pairs.iter().fold((f64::MAX, f64::MIN), |(lo, hi), (_, t)| {
        (lo.min(*t), hi.max(*t))
    });
    eprintln!(
        "rmse {rmse:.5} range {:.3} rel {:.2e} {rep:?}",
        hi - lo,
        rmse / (hi - lo)
    );
    assert!(rmse < 1e-3 * (hi - lo), "rmse {rmse} range {}", hi - lo);
    assert!(rep.iterations < 20, "{rep:?}");
}

use super::*;
use crate::node::CancelToken;
use crate::value::Labels;

pub(super) struct Case {
    pub y: Raster<f32>,
    pub labels: Labels,
    pub normals: Vec<[f32; 3]>,
    pub height: Vec<f32>,
    pub mask: Vec<bool>,
    pub light: [f32; 3],
}

pub(super) fn light_deg(theta: f64, phi: f64) -> [f32; 3] {
    let (t, p) = (theta.to_radians(), phi.to_radians());
    [
        (t.sin() * p.cos()) as f32,
        (t.sin() * p.sin()) as f32,
        t.cos() as f32,
    ]
}

pub(super) fn sphere_case(size: usize, r: f64, light: [f32; 3]) -> Case {
    let img = rilievo_synth::sphere(size, r, light.map(f64::from), 0.0);
    let y = Raster::from_vec(size, size, img.gray.clone()).unwrap();
    let labels = Labels::from_raster(
        Raster::from_vec(size, size, img.mask.iter().map(|&m| u32::from(m)).collect()).unwrap(),
    );
    Case {
        y,
        labels,
        normals: img.normals,
        height: img.height_px,
        mask: img.mask,
        light,
    }
}

pub(super) fn z_rough_of(labels: &Labels) -> Raster<f32> {
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, crate::node::Limits::default(), &cancel, &|_| {});
    crate::inflate::z_rough(labels, 0.01, crate::inflate::Method::Fast, &ctx).unwrap()
}

pub(super) fn angle(a: [f32; 3], b: [f32; 3]) -> f64 {
    let d = f64::from(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]);
    let na = f64::from(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = f64::from(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    (d / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

pub(super) fn corr(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    sab / (saa * sbb).sqrt()
}

/// Mean angular error over lit and shadow pixels, height correlation.
pub(super) fn evaluate(case: &Case, n: &Raster<[f32; 3]>, z: &Raster<f32>) -> (f64, f64, f64) {
    let (mut lit, mut nl, mut sh, mut ns) = (0.0, 0, 0.0, 0);
    let (mut za, mut zb) = (vec![], vec![]);
    for i in 0..case.mask.len() {
        if !case.mask[i] {
            continue;
        }
        let e = angle(n.data()[i], case.normals[i]);
        if case.y.data()[i] > problem::SHADOW {
            lit += e;
            nl += 1;
        } else {
            sh += e;
            ns += 1;
        }
        za.push(f64::from(z.data()[i]));
        zb.push(f64::from(case.height[i]));
    }
    (
        lit / nl.max(1) as f64,
        sh / ns.max(1) as f64,
        corr(&za, &zb),
    )
}

pub(super) fn run(case: &Case, settings: &Settings) -> (Raster<f32>, Raster<[f32; 3]>, Report) {
    let zr = z_rough_of(&case.labels);
    let jobs = vec![Job {
        label: 1,
        shape: Shape::Convex,
        marks: vec![],
    }];
    sfs(
        &case.y,
        &case.labels,
        case.light,
        &zr,
        &jobs,
        settings,
        &|_| Ok(()),
    )
    .unwrap()
}

/// The five lights of the accuracy test: (θ off the view axis, azimuth φ), degrees.
const LIGHTS: [(f64, f64); 5] = [
    (0.0, 0.0),
    (15.0, 200.0),
    (30.0, 30.0),
    (45.0, 120.0),
    (45.0, 75.0),
];

/// One row of the sphere table: lit error, shadow error, height correlation,
/// fine-level iterations.
fn sphere_row(size: usize, theta: f64, phi: f64, mode: Mode) -> (f64, f64, f64, usize, bool) {
    let case = sphere_case(size, size as f64 * 0.44, light_deg(theta, phi));
    let s = Settings {
        mode,
        ..Settings::default()
    };
    let (z, n, rep) = run(&case, &s);
    let (lit, sh, c) = evaluate(&case, &n, &z);
    let r = &rep.segments[0].1;
    let fine = r.levels.last().copied().unwrap_or_default();
    assert!(
        z.data().iter().all(|v| v.is_finite()) && n.data().iter().flatten().all(|v| v.is_finite())
    );
    (
        lit,
        sh,
        c,
        fine.iterations,
        fine.iterations < s.max_iterations,
    )
}

/// The sphere table of both modes; thresholds of the issue on the default.
fn sphere_table(size: usize) {
    for (t, p) in LIGHTS {
        let (lit, sh, c, it, conv) = sphere_row(size, t, p, Mode::Coupled);
        let (plit, psh, pc, pit, _) = sphere_row(size, t, p, Mode::Paper);
        eprintln!(
            "sphere {size}px θ {t:>2} φ {p:>3}: coupled lit {lit:.2}° shadow {sh:.2}° corr {c:.4} \
             ({it} fine iterations) | paper lit {plit:.2}° shadow {psh:.2}° corr {pc:.4} ({pit} sweeps)"
        );
        assert!(conv, "θ {t}: the default mode did not converge");
        let max_err = if t == 0.0 {
            1.0
        } else if t <= 30.0 {
            6.0
        } else {
            10.0
        };
        let min_corr = if t <= 30.0 { 0.98 } else { 0.95 };
        assert!(
            lit <= max_err,
            "θ {t} φ {p}: lit error {lit:.2}° > {max_err}°"
        );
        assert!(
            c >= min_corr,
            "θ {t} φ {p}: height correlation {c:.4} < {min_corr}"
        );
    }
}

#[test]
fn sphere_accuracy_under_five_lights() {
    sphere_table(96);
}

/// Momentum on the outer iteration: the 96 px sphere's finest level takes
/// 94 outer iterations under frontal light and about 110 at 45° (without it
/// 211 and 255–377), and the answer is as accurate as the table asks.
#[test]
fn momentum_converges_the_sphere_in_about_a_hundred_iterations() {
    for (t, p, max_err) in [(0.0, 0.0, 1.0), (45.0, 120.0, 10.0)] {
        let (lit, _, _, it, conv) = sphere_row(96, t, p, Mode::Coupled);
        eprintln!("θ {t}: {it} fine iterations, lit error {lit:.2}°");
        // Measured 94 and 113 (2026-12-23); 288 without momentum.
        assert!(conv && it <= 150, "θ {t}: {it} fine iterations");
        assert!(lit <= max_err, "θ {t}: lit error {lit:.2}°");
    }
}

#[test]
#[ignore = "long: the same table at 160 px (about 20 s in release, run with --release)"]
fn sphere_accuracy_160px() {
    sphere_table(160);
}

#[test]
#[ignore = "probe: accuracy against the iteration cap, printed"]
fn probe_caps() {
    for (t, p) in [(0.0, 0.0), (30.0, 30.0), (45.0, 120.0)] {
        let case = sphere_case(160, 70.0, light_deg(t, p));
        for cap in [10, 20, 40, 80, 160, 320, 3000] {
            let s = Settings {
                max_iterations: cap,
                ..Settings::default()
            };
            let t0 = std::time::Instant::now();
            let (z, n, rep) = run(&case, &s);
            let (lit, sh, c) = evaluate(&case, &n, &z);
            let r = &rep.segments[0].1;
            let lv: Vec<_> = r
                .levels
                .iter()
                .map(|l| (l.size.0, l.iterations, l.cg))
                .collect();
            eprintln!(
                "θ {t} cap {cap}: lit {lit:.2} shadow {sh:.2} corr {c:.4} E {:.3} levels {lv:?} {:.3}s",
                r.energy,
                t0.elapsed().as_secs_f64()
            );
        }
    }
}

// ---- the node, bad input, determinism, cancellation ----

/// Evaluates the node with its defaults overridden by `over`.
fn eval_node(
    y: &Raster<f32>,
    labels: &Labels,
    light: [f32; 3],
    over: &[(&str, ParamValue)],
    cancel: &CancelToken,
) -> Result<Outputs, NodeError> {
    let inputs = [
        Some(Value::Gray(Arc::new(y.clone()))),
        Some(Value::Labels(Arc::new(labels.clone()))),
        Some(Value::Light(light)),
        None,
    ];
    crate::testing::eval_with(&Sfs, &inputs, over, 1.0, cancel)
}

fn outputs_are_finite(out: &Outputs) -> (Raster<f32>, Raster<[f32; 3]>) {
    let (Value::Height(z), Value::Normals(n)) = (&out.values[0], &out.values[1]) else {
        panic!("outputs are not (height, normals)");
    };
    assert!(
        z.data().iter().all(|v| v.is_finite()),
        "Z_main has a non-finite value"
    );
    assert!(
        n.data().iter().flatten().all(|v| v.is_finite()),
        "a normal is not finite"
    );
    ((**z).clone(), (**n).clone())
}

fn small_sphere() -> Case {
    sphere_case(48, 20.0, light_deg(20.0, 40.0))
}

#[test]
fn a_light_away_from_the_viewer_or_not_finite_is_an_error() {
    let c = small_sphere();
    for l in [
        [0.0, 0.0, -1.0],
        [1.0, 0.0, 0.0],
        [0.0, f32::NAN, 1.0],
        [f32::INFINITY, 0.0, 1.0],
    ] {
        let e = eval_node(&c.y, &c.labels, l, &[], &CancelToken::new()).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("light") && msg.contains("lz > 0"), "{msg}");
    }
}

#[test]
fn a_lambda_of_zero_or_less_is_an_error() {
    let c = small_sphere();
    for lam in [0.0, -1.0] {
        let e = eval_node(
            &c.y,
            &c.labels,
            c.light,
            &[("lambda", ParamValue::Float(lam))],
            &CancelToken::new(),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("lambda") && e.to_string().contains("> 0"),
            "{e}"
        );
    }
    // The pure function refuses it too (NaN included).
    let zr = z_rough_of(&c.labels);
    let jobs = vec![Job {
        label: 1,
        shape: Shape::Convex,
        marks: vec![],
    }];
    for lam in [0.0, f64::NAN] {
        let s = Settings {
            lambda: lam,
            ..Settings::default()
        };
        assert!(sfs(&c.y, &c.labels, c.light, &zr, &jobs, &s, &|_| Ok(())).is_err());
    }
}

#[test]
fn an_empty_segment_is_skipped_and_a_one_pixel_segment_is_flat() {
    let c = small_sphere();
    let zr = z_rough_of(&c.labels);
    // Label 7 has no pixel: nothing solved, Z_main 0.
    let jobs = vec![Job {
        label: 7,
        shape: Shape::Convex,
        marks: vec![],
    }];
    let (z, _, rep) = sfs(
        &c.y,
        &c.labels,
        c.light,
        &zr,
        &jobs,
        &Settings::default(),
        &|_| Ok(()),
    )
    .unwrap();
    assert!(rep.segments.is_empty() && z.data().iter().all(|&v| v == 0.0));
    // A one-pixel segment beside the sphere, in both modes: finite, height 0.
    let mut raster = c.labels.raster.clone();
    *raster.at_mut(2, 2) = 9;
    let labels = Labels::from_raster(raster);
    for mode in ["coupled", "paper"] {
        let out = eval_node(
            &c.y,
            &labels,
            c.light,
            &[("mode", ParamValue::Text(mode.into()))],
            &CancelToken::new(),
        )
        .unwrap();
        let (z, _) = outputs_are_finite(&out);
        assert_eq!(*z.at(2, 2), 0.0, "{mode}");
        assert!(
            z.data().iter().any(|&v| v > 0.5),
            "{mode}: the sphere is still solved"
        );
    }
}

#[test]
fn a_segment_cut_by_the_image_border_is_solved_with_a_free_border() {
    // The sphere's centre on the left edge: the left half is cut away.
    let full = sphere_case(64, 26.0, light_deg(20.0, 0.0));
    let (w, h) = (40, 64);
    let crop = |r: &Raster<f32>| Raster::from_fn(w, h, |x, y| *r.at(x + 24, y));
    let y = crop(&full.y);
    let labels = Labels::from_raster(Raster::from_fn(w, h, |x, yy| {
        *full.labels.raster.at(x + 24, yy)
    }));
    for mode in ["coupled", "paper"] {
        let out = eval_node(
            &y,
            &labels,
            full.light,
            &[("mode", ParamValue::Text(mode.into()))],
            &CancelToken::new(),
        )
        .unwrap();
        let (z, n) = outputs_are_finite(&out);
        let border_px = out.stats.get("border_cut_px").cloned();
        assert!(
            matches!(border_px, Some(Stat::Int(k)) if k > 0),
            "{mode}: {border_px:?}"
        );
        // Heights are highest next to the cut (the sphere's centre) and fall towards the outline.
        let mid = h / 2;
        assert!(
            *z.at(0, mid) > *z.at(20, mid) && *z.at(20, mid) > 0.0,
            "{mode}"
        );
        if mode == "coupled" {
            // Normals at the cut point to the viewer, as the truth does there.
            let t = full.normals[mid * 64 + 24 + 1];
            assert!(
                angle(*n.at(1, mid), t) < 15.0,
                "{mode}: {:?} vs {t:?}",
                n.at(1, mid)
            );
        }
    }
}

#[test]
fn an_all_white_or_all_black_segment_gives_a_finite_documented_result() {
    let c = small_sphere();
    for (v, name) in [(1.0f32, "white"), (0.0, "black")] {
        let y = c.y.map(|_| v);
        for mode in ["coupled", "paper"] {
            let out = eval_node(
                &y,
                &c.labels,
                c.light,
                &[("mode", ParamValue::Text(mode.into()))],
                &CancelToken::new(),
            )
            .unwrap();
            let (z, n) = outputs_are_finite(&out);
            // Z_main stays inside its documented range, 0 outside the segment.
            for i in 0..c.mask.len() {
                let zv = z.data()[i];
                assert!((0.0..=1.0).contains(&zv), "{name} {mode}: {zv}");
                if !c.mask[i] {
                    assert_eq!(zv, 0.0);
                }
            }
            if v == 1.0 {
                // All white: every pixel is N = L (Eq. 14), a tilted plane clamped to the outline.
                let white = out.stats.get("white_px").cloned();
                assert!(
                    matches!(white, Some(Stat::Int(k)) if k > 0),
                    "{mode}: {white:?}"
                );
                // The centre pixel (white, not on the outline) keeps N = L.
                assert!(
                    angle(*n.at(24, 24), c.light) < 0.5,
                    "{mode}: {:?}",
                    n.at(24, 24)
                );
            }
        }
    }
}

#[test]
fn the_node_reports_its_stats_and_is_bit_identical_across_thread_counts() {
    let c = small_sphere();
    let run_with = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| eval_node(&c.y, &c.labels, c.light, &[], &CancelToken::new()).unwrap())
    };
    let (a, b) = (run_with(1), run_with(2));
    assert!(a.values[0].bit_eq(&b.values[0]) && a.values[1].bit_eq(&b.values[1]));
    let names: Vec<&str> = a.stats.keys().map(String::as_str).collect();
    for k in [
        "iterations",
        "energy",
        "height_residual",
        "cg_iterations",
        "levels",
    ] {
        assert!(names.contains(&k), "missing stat {k}: {names:?}");
    }
    let it = a.stats.get("iterations").cloned();
    assert!(matches!(it, Some(Stat::Int(k)) if k > 0), "{it:?}");
    let e = a.stats.get("energy").cloned();
    assert!(
        matches!(e, Some(Stat::Float(x)) if x.is_finite() && x > 0.0),
        "{e:?}"
    );
}

#[test]
fn cancellation_stops_the_solve() {
    let c = small_sphere();
    let cancel = CancelToken::new();
    cancel.cancel();
    let e = eval_node(&c.y, &c.labels, c.light, &[], &cancel).unwrap_err();
    assert!(matches!(e, NodeError::Cancelled), "{e:?}");
}

#[test]
#[ignore = "probe: a sphere with ambient light, printed"]
fn probe_ambient() {
    let size: usize = std::env::var("PROBE_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(96);
    let l = [-0.45f32, -0.55, 0.70];
    let nl = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    let mut case = sphere_case(size, size as f64 * 0.44, l.map(|c| c / nl));
    case.y = case.y.map(|&v| 0.06 + 0.94 * v);
    for amb in [false, true] {
        let mut c2 = sphere_case(size, size as f64 * 0.44, l.map(|c| c / nl));
        if amb {
            c2.y = case.y.clone();
        }
        if std::env::var_os("PROBE_FLIP").is_some() {
            // Shading rendered under the light mirrored in y: a model mismatch.
            let f = sphere_case(size, size as f64 * 0.44, [l[0] / nl, -l[1] / nl, l[2] / nl]);
            c2.y = f.y.map(|&v| if amb { 0.06 + 0.94 * v } else { v });
        }
        let t0 = std::time::Instant::now();
        let (z, n, rep) = run(&c2, &Settings::default());
        let (lit, sh, c) = evaluate(&c2, &n, &z);
        let r = &rep.segments[0].1;
        let lv: Vec<_> = r
            .levels
            .iter()
            .map(|l| (l.size.0, l.iterations, l.cg, l.energy))
            .collect();
        eprintln!(
            "ambient {amb}: lit {lit:.2} shadow {sh:.2} corr {c:.4} E {:?} {lv:?} {:.2}s",
            r.terms,
            t0.elapsed().as_secs_f64()
        );
    }
}

#[test]
fn warm_started_height_solves_do_not_drift_on_an_inconsistent_right_hand_side() {
    // Regression: with f32 rounding the singular Eq. 16 system's right-hand
    // side is not exactly consistent; solve after warm-started solve, the
    // null-space drift grew geometrically until z overflowed (seen at the
    // finest level of a 220 px sphere with a mismatched light).
    let (w, h) = (60, 50);
    let mask = irregular_mask(w, h);
    let dom = mask.data().to_vec();
    let mut sys = HeightSystem::new(
        w,
        h,
        &dom,
        &vec![false; w * h],
        &HeightSystem::outline_anchors(w, h, &dom),
    );
    let mut z = split::Split::filled(w, h, 0f32);
    for k in 0..200 {
        // A varying field plus an inconsistent constant part on the domain.
        let b = split::Split::from_fn(w, h, 0f32, |x, y| {
            if dom[y * w + x] {
                ((x * 7 + y * 3 + k) % 11) as f32 - 5.0 + 0.01
            } else {
                0.0
            }
        });
        let rep = sys
            .solve(&b, &mut z, 1e-5, 30, |_| Ok::<(), NodeError>(()))
            .unwrap();
        assert!(rep.relative_residual.is_finite());
        let zmax = z.c.iter().flatten().fold(0f32, |a, v| a.max(v.abs()));
        assert!(zmax.is_finite() && zmax < 1e4, "solve {k}: max |z| {zmax}");
    }
}

#[test]
fn progress_runs_every_iteration_and_cancelling_mid_solve_stops_at_once() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let c = small_sphere();
    let zr = z_rough_of(&c.labels);
    let jobs = vec![Job {
        label: 1,
        shape: Shape::Convex,
        marks: vec![],
    }];
    for mode in [Mode::Coupled, Mode::Paper] {
        let s = Settings {
            mode,
            ..Settings::default()
        };
        let calls = AtomicUsize::new(0);
        let count = |_: f32| {
            calls.fetch_add(1, Ordering::Relaxed);
            Ok(())
        };
        let (_, _, rep) = sfs(&c.y, &c.labels, c.light, &zr, &jobs, &s, &count).unwrap();
        let iterations: usize = rep.segments[0].1.levels.iter().map(|l| l.iterations).sum();
        assert!(
            calls.load(Ordering::Relaxed) >= iterations,
            "{mode:?}: {} calls, {iterations} iterations",
            calls.load(Ordering::Relaxed)
        );
        // Cancel at the 5th call: the solve returns at once.
        let calls = AtomicUsize::new(0);
        let cancel_at_5 = |_: f32| {
            if calls.fetch_add(1, Ordering::Relaxed) + 1 >= 5 {
                Err(NodeError::Cancelled)
            } else {
                Ok(())
            }
        };
        let e = sfs(&c.y, &c.labels, c.light, &zr, &jobs, &s, &cancel_at_5).unwrap_err();
        assert!(matches!(e, NodeError::Cancelled), "{e:?}");
        assert_eq!(calls.load(Ordering::Relaxed), 5, "{mode:?}");
    }
}

/// A sphere's paper-mode system as the node sets it up: the prepared field,
/// the normals of Z_rough to start from, the per-pair λ and the count of D.
struct PaperStart {
    case: Case,
    prep: Prepared,
    start: Split<[f32; 3]>,
    lam: f32,
    in_d: usize,
}

fn paper_start(size: usize, light: [f32; 3]) -> PaperStart {
    let case = sphere_case(size, size as f64 * 0.44, light);
    let zr = z_rough_of(&case.labels);
    let (lev, _) = segment_level(&case.y, &case.labels, &zr, 1, [0, 0, size, size], 1);
    let prep = prepare(&lev, case.light, Shape::Convex, 0.999, &[]).unwrap();
    let radius = lev.radius.max(0.5);
    let z0: Vec<f32> = lev.z_rough.iter().map(|&v| v * radius).collect();
    let pq = gradients_from_heights(lev.w, lev.h, &lev.in_d, &z0);
    let start = state_from(&lev, &prep.sets, &pq).n;
    let lam = (DEFAULT_LAMBDA * (f64::from(radius) / 100.0).powi(2)) as f32;
    let in_d = lev.count();
    PaperStart {
        case,
        prep,
        start,
        lam,
        in_d,
    }
}

impl PaperStart {
    /// The multigrid solve from the start, stopped at `tol`.
    fn multigrid(&self, tol: f64, max: usize) -> (paper::MultigridReport, Split<[f32; 3]>) {
        let mut n = self.start.clone();
        let rep = paper::solve_multigrid(
            &self.prep.field,
            &mut n,
            self.lam,
            self.case.light,
            tol,
            max,
            self.in_d,
            |_| Ok(()),
        )
        .unwrap();
        (rep, n)
    }
}

/// Mean (over `count` pixels) and largest angle between two sets of
/// normals, each normalised first, in degrees.
fn normal_gap(a: &Split<[f32; 3]>, b: &Split<[f32; 3]>, count: usize) -> (f64, f64) {
    let (mut worst, mut sum) = (0f64, 0f64);
    for (a, b) in a.to_row_major().iter().zip(b.to_row_major()) {
        let d = angle(paper::normalise(*a), paper::normalise(b));
        worst = worst.max(d);
        sum += d;
    }
    (sum / count as f64, worst)
}

/// The multigrid solve of mode `paper` and the literal SOR iteration, run to
/// a tight tolerance, reach the same normals (they solve one linear system);
/// multigrid in about a dozen CG iterations, SOR in thousands of sweeps (it
/// runs to its cap of 20 000 here: a mean change of 1e-6° per sweep is about
/// the rounding of its `f32` normals, 6e-6°).
#[test]
fn paper_multigrid_reaches_the_normals_of_converged_sor() {
    let ps = paper_start(64, light_deg(30.0, 30.0));
    let mut sor = ps.start.clone();
    let (sweeps, _) = paper::solve(
        &ps.prep.field,
        &mut sor,
        ps.lam,
        ps.case.light,
        1e-6,
        20_000,
        ps.in_d,
        |_| Ok(()),
    )
    .unwrap();
    let (rep, mg) = ps.multigrid(paper::MG_TOLERANCE, 200);
    let (mean, worst) = normal_gap(&sor, &mg, ps.start.w * ps.start.h);
    eprintln!(
        "paper: SOR {sweeps} sweeps, multigrid {} CG iterations (residual {:.1e}); normals differ \
         by {mean:.4}° on average, {worst:.3}° at most",
        rep.iterations, rep.relative_residual
    );
    assert!(rep.relative_residual <= paper::MG_TOLERANCE, "{rep:?}");
    assert!(
        rep.iterations < 100 && sweeps > 3 * rep.iterations,
        "{rep:?} vs {sweeps}"
    );
    assert!(mean < 0.01 && worst < 0.1, "mean {mean}° worst {worst}°");
}

/// The paper mode's stopping residual ([`paper::MG_TOLERANCE`]) leaves the
/// normalised normals within a tenth of a degree of the exact minimiser on a
/// sphere much larger than the tests' others (400 px, light 45° off axis),
/// in fewer CG iterations than a tight solve.
#[test]
fn the_paper_stop_is_within_a_tenth_of_a_degree_of_the_exact_minimiser() {
    let ps = paper_start(400, light_deg(45.0, 30.0));
    let (rep_exact, exact) = ps.multigrid(1e-8, 400);
    let (rep, n) = ps.multigrid(paper::MG_TOLERANCE, 400);
    for (r, tol) in [(&rep_exact, 1e-8), (&rep, paper::MG_TOLERANCE)] {
        assert!(r.relative_residual <= tol, "{r:?}");
    }
    let (it, it_exact) = (rep.iterations, rep_exact.iterations);
    let (mean, worst) = normal_gap(&exact, &n, ps.in_d);
    eprintln!(
        "paper stop: {it} CG iterations against {it_exact} at 1e-8; normals {mean:.4}° on \
         average, {worst:.3}° at most from the exact minimiser"
    );
    assert!(mean < 0.02 && worst < 0.1, "mean {mean}° worst {worst}°");
    assert!(it < it_exact, "{it} against {it_exact}");
}
