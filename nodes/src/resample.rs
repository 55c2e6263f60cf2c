//! Resampling for the preview scale: source nodes shrink their rasters so
//! that every later node works on the smaller image.
//!
//! Sizes follow one rule everywhere, [`scaled_size`], so that a painting and
//! its label map shrink to the same size.

use crate::raster::Raster;
use rayon::prelude::*;

/// The size of a `width × height` raster at preview `scale` (at least 1×1).
pub fn scaled_size(width: usize, height: usize, scale: f64) -> (usize, usize) {
    if scale >= 1.0 {
        return (width, height);
    }
    let s = |v: usize| ((v as f64 * scale).round() as usize).clamp(1, v.max(1));
    (s(width), s(height))
}

/// Box-filter (area-average) downsampling of a multi-channel raster with
/// integer or float channels, via `f32` accumulation.
pub fn downsample_box<const C: usize, T>(
    src: &Raster<[T; C]>,
    width: usize,
    height: usize,
    to_f32: impl Fn(T) -> f32 + Sync,
    from_f32: impl Fn(f32) -> T + Sync,
) -> Raster<[T; C]>
where
    T: Copy + Send + Sync + Default,
{
    let (sw, sh) = src.size();
    if (sw, sh) == (width, height) {
        return src.clone();
    }
    let fx = sw as f64 / width as f64;
    let fy = sh as f64 / height as f64;
    let mut out = Raster::filled(width, height, [T::default(); C]);
    out.par_rows_mut().for_each(|(y, row)| {
        let y0 = (y as f64 * fy) as usize;
        let y1 = (((y + 1) as f64 * fy).ceil() as usize).clamp(y0 + 1, sh);
        for (x, px) in row.iter_mut().enumerate() {
            let x0 = (x as f64 * fx) as usize;
            let x1 = (((x + 1) as f64 * fx).ceil() as usize).clamp(x0 + 1, sw);
            let mut acc = [0f32; C];
            for yy in y0..y1 {
                for p in &src.row(yy)[x0..x1] {
                    for c in 0..C {
                        acc[c] += to_f32(p[c]);
                    }
                }
            }
            let n = ((y1 - y0) * (x1 - x0)) as f32;
            for c in 0..C {
                px[c] = from_f32(acc[c] / n);
            }
        }
    });
    out
}

/// Nearest-neighbour downsampling (for labels and masks, which must not blend).
pub fn downsample_nearest<T: Copy + Send + Sync>(
    src: &Raster<T>,
    width: usize,
    height: usize,
) -> Raster<T> {
    let (sw, sh) = src.size();
    if (sw, sh) == (width, height) {
        return src.clone();
    }
    let data: Vec<T> = (0..height)
        .into_par_iter()
        .flat_map_iter(|y| {
            let sy = (((y as f64 + 0.5) * sh as f64 / height as f64) as usize).min(sh - 1);
            (0..width).map(move |x| {
                let sx = (((x as f64 + 0.5) * sw as f64 / width as f64) as usize).min(sw - 1);
                *src.at(sx, sy)
            })
        })
        .collect();
    Raster::from_vec(width, height, data).expect("one value per pixel")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_size_rounds_and_never_vanishes() {
        assert_eq!(scaled_size(2112, 1080, 0.25), (528, 270));
        assert_eq!(scaled_size(3, 3, 0.01), (1, 1));
        assert_eq!(scaled_size(10, 10, 1.0), (10, 10));
    }

    #[test]
    fn box_downsample_averages_blocks() {
        let src = Raster::from_fn(4, 2, |x, _| [(x * 10) as u8]);
        let out = downsample_box(&src, 2, 1, f32::from, |v| v.round() as u8);
        assert_eq!(out.data(), &[[5], [25]]);
    }

    #[test]
    fn nearest_downsample_keeps_values() {
        let src = Raster::from_fn(4, 4, |x, y| (x / 2 + 2 * (y / 2)) as u32);
        let out = downsample_nearest(&src, 2, 2);
        assert_eq!(out.data(), &[0, 1, 2, 3]);
    }
}
