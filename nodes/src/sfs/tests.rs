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
        heights_from_normals(&normals, &mask, None, &HeightsOptions::default(), |_| Ok(())).unwrap();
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
    let rmse = (pairs.iter().map(|(a, t)| (a + off - t).powi(2)).sum::<f64>() / n).sqrt();
    let (lo, hi) = pairs.iter().fold((f64::MAX, f64::MIN), |(lo, hi), (_, t)| (lo.min(*t), hi.max(*t)));
    eprintln!("rmse {rmse:.5} range {:.3} rel {:.2e} {rep:?}", hi - lo, rmse / (hi - lo));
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
    [(t.sin() * p.cos()) as f32, (t.sin() * p.sin()) as f32, t.cos() as f32]
}

pub(super) fn sphere_case(size: usize, r: f64, light: [f32; 3]) -> Case {
    let img = rilievo_synth::sphere(size, r, light.map(f64::from), 0.0);
    let y = Raster::from_vec(size, size, img.gray.clone()).unwrap();
    let labels = Labels::from_raster(Raster::from_vec(size, size, img.mask.iter().map(|&m| u32::from(m)).collect()).unwrap());
    Case { y, labels, normals: img.normals, height: img.height_px, mask: img.mask, light }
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
    (lit / nl.max(1) as f64, sh / ns.max(1) as f64, corr(&za, &zb))
}

pub(super) fn run(case: &Case, settings: &Settings) -> (Raster<f32>, Raster<[f32; 3]>, Report) {
    let zr = z_rough_of(&case.labels);
    let jobs = vec![Job { label: 1, shape: Shape::Convex, marks: vec![] }];
    sfs(&case.y, &case.labels, case.light, &zr, &jobs, settings, &|_| Ok(())).unwrap()
}

#[test]
fn probe_sphere() {
    for (t, p) in [(0.0, 0.0), (30.0, 30.0), (45.0, 120.0)] {
        let case = sphere_case(160, 70.0, light_deg(t, p));
        for mode in [Mode::Coupled, Mode::Paper] {
            let s = Settings { mode, ..Settings::default() };
            let t0 = std::time::Instant::now();
            let (z, n, rep) = run(&case, &s);
            let (lit, sh, c) = evaluate(&case, &n, &z);
            let r = &rep.segments[0].1;
            let lv: Vec<_> = r.levels.iter().map(|l| (l.size.0, l.iterations, l.cg)).collect();
            eprintln!("θ {t} {mode:?}: lit {lit:.2} shadow {sh:.2} corr {c:.4} E {:.2} levels {lv:?} {:.2}s", r.energy, t0.elapsed().as_secs_f64());
        }
    }
}

#[test]
#[ignore]
fn probe_caps() {
    for (t, p) in [(0.0, 0.0), (30.0, 30.0), (45.0, 120.0)] {
        let case = sphere_case(160, 70.0, light_deg(t, p));
        for cap in [10, 20, 40, 80, 160, 320, 3000] {
            let s = Settings { max_iterations: cap, ..Settings::default() };
            let t0 = std::time::Instant::now();
            let (z, n, rep) = run(&case, &s);
            let (lit, sh, c) = evaluate(&case, &n, &z);
            let r = &rep.segments[0].1;
            let lv: Vec<_> = r.levels.iter().map(|l| (l.size.0, l.iterations, l.cg)).collect();
            eprintln!("θ {t} cap {cap}: lit {lit:.2} shadow {sh:.2} corr {c:.4} E {:.3} levels {lv:?} {:.3}s", r.energy, t0.elapsed().as_secs_f64());
        }
    }
}
