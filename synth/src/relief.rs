//! A piecewise-smooth height map for mesh and export benches: a floor ramp,
//! smooth bumps and "figures" — plateaus with steep steps at their outlines.
//! Positions and sizes are fractions of the image, so the field is the same
//! shape at every resolution.

use rayon::prelude::*;

use crate::rng::SplitMix64;

/// A `width × height` height map in [0, 1], row-major (0 far, 1 near): a ramp
/// rising towards the bottom rows (a floor seen in perspective), 4–8 smooth
/// bumps and 2–4 elliptic plateaus whose outline is a sharp step, each plateau
/// domed slightly and set at the ramp's height under its lowest point plus a
/// step of 0.1–0.25.
pub fn relief_field(width: usize, height: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed ^ 0x004E_11EF);
    let (w, h) = (width as f64, height as f64);
    let horizon = rng.range(0.2, 0.45);
    let ramp_top = rng.range(0.3, 0.5);
    let ramp = move |fy: f64| ((fy - horizon) / (1.0 - horizon)).max(0.0) * ramp_top;
    let bumps: Vec<[f64; 4]> = (0..rng.int(4, 8))
        .map(|_| {
            [
                rng.next_f64(),
                rng.range(0.1, 1.0),
                rng.range(0.03, 0.1),
                rng.range(0.03, 0.1),
            ]
        })
        .collect();
    let figures: Vec<[f64; 6]> = (0..rng.int(2, 4))
        .map(|_| {
            let cx = rng.range(0.15, 0.85);
            let cy = rng.range(0.45, 0.8);
            let rx = rng.range(0.04, 0.12);
            let ry = rng.range(0.1, 0.2);
            let base = ramp((cy + ry).min(1.0)) + rng.range(0.1, 0.25);
            [cx, cy, rx, ry, base, rng.range(0.03, 0.08)]
        })
        .collect();
    let mut out = vec![0f32; width * height];
    if width == 0 {
        return out;
    }
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let fy = (y as f64 + 0.5) / h;
        for (x, o) in row.iter_mut().enumerate() {
            let fx = (x as f64 + 0.5) / w;
            let mut z = ramp(fy);
            for &[bx, by, s, a] in &bumps {
                let (dx, dy) = (fx - bx, (fy - by) * h / w);
                let q = (dx * dx + dy * dy) / (2.0 * s * s);
                // Beyond 5 σ a bump adds less than 4e-7: skip the exp.
                if q < 12.5 {
                    z += a * (-q).exp();
                }
            }
            for &[cx, cy, rx, ry, base, dome] in &figures {
                let q = ((fx - cx) / rx).powi(2) + ((fy - cy) / ry).powi(2);
                if q < 1.0 {
                    z = z.max(base + dome * (1.0 - q).sqrt());
                }
            }
            *o = z.clamp(0.0, 1.0) as f32;
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_deterministic_with_steps() {
        let a = relief_field(200, 150, 9);
        assert_eq!(a, relief_field(200, 150, 9));
        assert_ne!(a, relief_field(200, 150, 10));
        assert!(a.iter().all(|z| (0.0..=1.0).contains(z)));
        // Steep steps: some horizontal neighbours differ by more than 0.08.
        let steps = a
            .chunks(200)
            .flat_map(|r| r.windows(2))
            .filter(|p| (p[0] - p[1]).abs() > 0.08)
            .count();
        assert!(steps > 20, "{steps} steps");
        // The ramp: bottom rows on average higher than top rows.
        let mean = |r: &[f32]| r.iter().sum::<f32>() / r.len() as f32;
        assert!(mean(&a[149 * 200..]) > mean(&a[..200]) + 0.1);
    }
}
