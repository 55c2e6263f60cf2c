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
