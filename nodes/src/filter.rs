//! Small image filters shared by the segmentation nodes: a separable
//! Gaussian blur on multi-channel `f32` rasters, replicated borders.
//!
//! Each output pixel is computed on its own in a fixed order of taps, so the
//! result is bit-identical whatever the number of threads.

use rayon::prelude::*;

use crate::raster::Raster;

/// The normalised taps of a Gaussian of standard deviation `sigma` px,
/// truncated at 3σ (radius at least 1).
pub fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as usize;
    let mut k: Vec<f64> = (0..=2 * r)
        .map(|i| {
            let d = i as f64 - r as f64;
            (-d * d / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k.into_iter().map(|v| v as f32).collect()
}

/// Gaussian blur of every channel with `sigma` px (a copy when `sigma < 0.3`).
pub fn gaussian_blur<const C: usize>(src: &Raster<[f32; C]>, sigma: f64) -> Raster<[f32; C]> {
    let (w, h) = src.size();
    if sigma < 0.3 || w == 0 || h == 0 {
        return src.clone();
    }
    let k = gaussian_kernel(sigma);
    let r = k.len() / 2;
    // Horizontal pass.
    let mut tmp = Raster::filled(w, h, [0f32; C]);
    tmp.par_rows_mut()
        .for_each_init(Vec::new, |padded: &mut Vec<[f32; C]>, (y, dst)| {
            let row = src.row(y);
            padded.clear();
            padded.extend(std::iter::repeat_n(row[0], r));
            padded.extend_from_slice(row);
            padded.extend(std::iter::repeat_n(row[w - 1], r));
            for (x, d) in dst.iter_mut().enumerate() {
                let mut acc = [0f32; C];
                for (kv, p) in k.iter().zip(&padded[x..x + k.len()]) {
                    for c in 0..C {
                        acc[c] += kv * p[c];
                    }
                }
                *d = acc;
            }
        });
    // Vertical pass.
    let mut out = Raster::filled(w, h, [0f32; C]);
    out.par_rows_mut().for_each(|(y, dst)| {
        for (i, &kv) in k.iter().enumerate() {
            let sy = (y + i).saturating_sub(r).min(h - 1);
            for (d, s) in dst.iter_mut().zip(tmp.row(sy)) {
                for c in 0..C {
                    d[c] += kv * s[c];
                }
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_is_normalised_and_symmetric() {
        let k = gaussian_kernel(1.5);
        assert_eq!(k.len(), 11);
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!(k[0], k[10]);
    }

    #[test]
    fn blur_keeps_constants_and_spreads_an_impulse() {
        let flat = Raster::filled(7, 5, [2.0f32, -1.0]);
        let b = gaussian_blur(&flat, 1.0);
        assert!(b.data().iter().all(|p| (p[0] - 2.0).abs() < 1e-5));
        let imp = Raster::from_fn(9, 9, |x, y| [if (x, y) == (4, 4) { 1.0f32 } else { 0.0 }]);
        let b = gaussian_blur(&imp, 1.0);
        let total: f32 = b.data().iter().map(|p| p[0]).sum();
        assert!((total - 1.0).abs() < 1e-5);
        assert!(b.at(4, 4)[0] > b.at(5, 4)[0] && b.at(5, 4)[0] > b.at(6, 4)[0]);
    }
}
