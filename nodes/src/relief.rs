//! `relief`: the height map at its physical size (paper §2.5; the Tabitha
//! prototype is about 900 × 400 × 80 mm) — the step from relative heights to
//! millimetres, before meshing and export.
//!
//! The relief is `width_mm` wide (or `height_mm` tall, or fitted inside
//! both), its aspect ratio the image's, and is sampled every `pitch_mm`: the
//! output has one sample per `pitch_mm` in both directions, the first and
//! last samples on the relief's edges, so `(n − 1) · pitch` is its size (the
//! pitch is nudged so that the given dimension comes out exact; the other
//! is rounded to a whole number of samples). The height range `[0, max]`
//! maps onto `[0, depth_mm]` (negative heights are clamped to the
//! background, 0). Resampling is separable: area averaging with exact
//! fractional pixel coverage when shrinking, bilinear when enlarging. An
//! optional frame is a raised rim `frame_mm` wide and `frame_height_mm` high
//! around the picture, inside the outer size.
//!
//! At a preview scale `s` the pitch is `pitch_mm / s`, so a preview has as
//! many samples as the smaller image has pixels and stays fast; the physical
//! size does not change.

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Limits, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
    param_error,
};
use crate::raster::Raster;
use crate::value::{PortType, Stat, Value};

/// The physical layout asked for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReliefSize {
    /// Outer width in mm, frame included (0: follows `height_mm`).
    pub width_mm: f64,
    /// Outer height in mm, frame included (0: follows `width_mm`).
    pub height_mm: f64,
    /// Height of the highest point of the picture, mm.
    pub depth_mm: f64,
    /// Sample spacing, mm.
    pub pitch_mm: f64,
    /// Width of the raised rim around the picture, mm (0: none).
    pub frame_mm: f64,
    /// Height of the rim, mm.
    pub frame_height_mm: f64,
}

/// A height map in mm and its sample spacing.
#[derive(Clone, Debug, PartialEq)]
pub struct Relief {
    /// Heights in mm, one sample every `pitch_mm`.
    pub height_mm: Raster<f32>,
    /// The sample spacing actually used (the given dimension exact).
    pub pitch_mm: f64,
    /// Samples whose source height was negative or not finite (set to 0).
    pub clamped: usize,
}

/// Taps of a 1-D resampling: for each output sample, `(first source index, weights)`.
type Taps = Vec<(usize, Vec<f32>)>;

/// Weights mapping `n_src` source pixels (pixel `k` covering `[k, k+1)`) onto
/// output samples at source positions `pos`: an area average over a box one
/// output step (`step` source pixels) wide when shrinking, bilinear between
/// pixel centres when enlarging.
fn taps(n_src: usize, pos: &[f64], step: f64) -> Taps {
    let n = n_src as f64;
    pos.iter()
        .map(|&u| {
            if step > 1.0 {
                let (a, b) = ((u - step / 2.0).max(0.0), (u + step / 2.0).min(n));
                let k0 = (a.floor() as usize).min(n_src - 1);
                let k1 = (b.ceil() as usize).clamp(k0 + 1, n_src);
                let w: Vec<f64> = (k0..k1)
                    .map(|k| ((k + 1) as f64).min(b) - (k as f64).max(a))
                    .map(|w| w.max(0.0))
                    .collect();
                let sum: f64 = w.iter().sum();
                let w = if sum > 0.0 {
                    w.iter().map(|&x| (x / sum) as f32).collect()
                } else {
                    vec![1.0]
                };
                (k0, w)
            } else {
                let c = (u - 0.5).clamp(0.0, n - 1.0);
                let k0 = (c.floor() as usize).min(n_src.saturating_sub(2));
                let t = (c - k0 as f64).clamp(0.0, 1.0);
                if n_src == 1 {
                    (0, vec![1.0])
                } else {
                    (k0, vec![(1.0 - t) as f32, t as f32])
                }
            }
        })
        .collect()
}

/// Resamples `src` separably with per-column taps `tx` and per-row taps `ty`.
fn resample(src: &Raster<f32>, tx: &Taps, ty: &Taps) -> Raster<f32> {
    let (nx, ny) = (tx.len(), ty.len());
    // Rows first: every source row to the output's columns.
    let mut tmp = Raster::filled(nx, src.height(), 0f32);
    tmp.par_rows_mut().for_each(|(y, out)| {
        let row = src.row(y);
        for (o, (k0, w)) in out.iter_mut().zip(tx) {
            *o = w.iter().zip(&row[*k0..]).map(|(a, b)| a * b).sum();
        }
    });
    let mut out = Raster::filled(nx, ny, 0f32);
    out.par_rows_mut().for_each(|(y, row)| {
        let (k0, w) = &ty[y];
        for (l, &wl) in w.iter().enumerate() {
            for (o, &t) in row.iter_mut().zip(tmp.row(k0 + l)) {
                *o += wl * t;
            }
        }
    });
    out
}

fn positive(name: &str, v: f64) -> Result<(), NodeError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(param_error(
            name,
            format!("is {v} mm, expected a positive length"),
        ))
    }
}

/// The relief of `h` (relative heights, 0 the background) at `size`, at
/// preview `scale` (the samples are `pitch_mm / scale` apart).
pub fn relief(
    h: &Raster<f32>,
    size: &ReliefSize,
    scale: f64,
    limits: &Limits,
) -> Result<Relief, NodeError> {
    let (sw, sh) = h.size();
    if sw == 0 || sh == 0 {
        return Err(NodeError::Input {
            port: "height".into(),
            message: "is empty".into(),
        });
    }
    positive("depth_mm", size.depth_mm)?;
    positive("pitch_mm", size.pitch_mm)?;
    let f = size.frame_mm;
    if !(f.is_finite() && f >= 0.0) {
        return Err(param_error(
            "frame_mm",
            format!("is {f} mm, expected 0 or more"),
        ));
    }
    if f > 0.0 && !(size.frame_height_mm.is_finite() && size.frame_height_mm >= 0.0) {
        return Err(param_error(
            "frame_height_mm",
            format!("is {} mm, expected 0 or more", size.frame_height_mm),
        ));
    }
    let aspect = sh as f64 / sw as f64;
    let (w, ht) = (size.width_mm, size.height_mm);
    if !(w.is_finite() && ht.is_finite() && w >= 0.0 && ht >= 0.0) || (w == 0.0 && ht == 0.0) {
        return Err(param_error(
            "width_mm",
            format!(
                "is {w} mm and height_mm {ht} mm: give the width, the height (the other follows \
                 the image's aspect ratio) or both (the relief fits inside)"
            ),
        ));
    }
    // Picture size inside the frame, from the binding dimension.
    let from_w = (w > 0.0).then_some(w - 2.0 * f);
    let from_h = (ht > 0.0).then(|| (ht - 2.0 * f) / aspect);
    let (pic_w, along_width) = match (from_w, from_h) {
        (Some(a), Some(b)) if b < a => (b, false),
        (Some(a), _) => (a, true),
        (None, Some(b)) => (b, false),
        (None, None) => unreachable!("checked above"),
    };
    if pic_w <= 0.0 {
        return Err(param_error(
            "frame_mm",
            format!("is {f} mm, which leaves no room for the picture inside the relief"),
        ));
    }
    let pic_h = pic_w * aspect;
    let (outer_w, outer_h) = (pic_w + 2.0 * f, pic_h + 2.0 * f);
    let exact = if along_width { outer_w } else { outer_h };
    let other = if along_width { outer_h } else { outer_w };
    let scale = if scale > 0.0 && scale < 1.0 {
        scale
    } else {
        1.0
    };
    let wanted = size.pitch_mm / scale;
    let at_scale = if scale < 1.0 {
        format!(" ({wanted} mm at preview scale {scale})")
    } else {
        String::new()
    };
    let steps = (exact / wanted).round();
    if steps < 1.0 || other < wanted {
        return Err(param_error(
            "pitch_mm",
            format!(
                "is {} mm{at_scale}, larger than the relief ({outer_w:.1} x {outer_h:.1} mm): \
                 choose a pitch below {:.3} mm",
                size.pitch_mm,
                outer_w.min(outer_h) * scale
            ),
        ));
    }
    let pitch = exact / steps;
    let other_steps = (other / pitch).round().max(1.0);
    let (nx, ny) = if along_width {
        (steps + 1.0, other_steps + 1.0)
    } else {
        (other_steps + 1.0, steps + 1.0)
    };
    let samples = nx * ny;
    if samples > limits.max_pixels as f64 || samples * 4.0 > limits.max_alloc_bytes as f64 {
        return Err(NodeError::TooLarge(format!(
            "a {outer_w:.1} x {outer_h:.1} mm relief at a pitch of {} mm{at_scale} needs {nx} x \
             {ny} samples, over the limit of {} samples ({} MiB): choose a coarser pitch_mm",
            size.pitch_mm,
            limits.max_pixels,
            limits.max_alloc_bytes >> 20
        )));
    }
    let (nx, ny) = (nx as usize, ny as usize);
    // Source position of each sample inside the picture ([0, sw] across it).
    let scale_x = sw as f64 / pic_w;
    let scale_y = sh as f64 / pic_h;
    let pos = |n: usize, s: f64, src: usize| -> Vec<f64> {
        (0..n)
            .map(|i| ((i as f64 * pitch - f) * s).clamp(0.0, src as f64))
            .collect()
    };
    let tx = taps(sw, &pos(nx, scale_x, sw), pitch * scale_x);
    let ty = taps(sh, &pos(ny, scale_y, sh), pitch * scale_y);
    let mut clamped = 0usize;
    let clean = h.map(|&z| if z.is_finite() && z > 0.0 { z } else { 0.0 });
    if clean.data() != h.data() {
        clamped = h
            .data()
            .iter()
            .filter(|z| !(z.is_finite() && **z >= 0.0))
            .count();
    }
    let mut out = resample(&clean, &tx, &ty);
    let in_frame = |i: usize, n: usize| {
        let x = i as f64 * pitch;
        f > 0.0 && (x < f - 1e-9 || x > (n - 1) as f64 * pitch - f + 1e-9)
    };
    let max = out
        .par_rows()
        .filter(|(y, _)| !in_frame(*y, ny))
        .map(|(_, r)| {
            r.iter()
                .enumerate()
                .filter(|(x, _)| !in_frame(*x, nx))
                .map(|(_, &v)| v)
                .fold(0f32, f32::max)
        })
        .reduce(|| 0.0, f32::max);
    let k = if max > 0.0 {
        size.depth_mm / f64::from(max)
    } else {
        0.0
    };
    let rim = size.frame_height_mm as f32;
    out.par_rows_mut().for_each(|(y, row)| {
        let frame_row = in_frame(y, ny);
        for (x, v) in row.iter_mut().enumerate() {
            *v = if frame_row || in_frame(x, nx) {
                rim
            } else {
                // Exactly depth_mm at the maximum.
                if *v == max && max > 0.0 {
                    size.depth_mm as f32
                } else {
                    (f64::from(*v) * k) as f32
                }
            };
        }
    });
    Ok(Relief {
        height_mm: out,
        pitch_mm: pitch,
        clamped,
    })
}

/// The `relief` node.
pub struct ReliefNode;

const INPUTS: &[PortSpec] = &[PortSpec::new(
    "height",
    PortType::Height,
    "relative heights (0 the background, larger nearer)",
)];
const OUTPUTS: &[PortSpec] = &[
    PortSpec::new(
        "height",
        PortType::Height,
        "heights in mm, one sample every pitch_mm",
    ),
    PortSpec::new("pitch_mm", PortType::Scalar, "the sample spacing in mm"),
];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "width_mm",
        kind: ParamKind::Float {
            default: 450.0,
            min: 0.0,
            max: 10_000.0,
            unit: "mm",
        },
        doc: "outer width of the relief, frame included (0: follows height_mm and the image's \
              aspect ratio)",
    },
    ParamSpec {
        name: "height_mm",
        kind: ParamKind::Float {
            default: 0.0,
            min: 0.0,
            max: 10_000.0,
            unit: "mm",
        },
        doc: "outer height of the relief (0: follows width_mm); with both given the relief fits \
              inside",
    },
    ParamSpec {
        name: "depth_mm",
        kind: ParamKind::Float {
            default: 8.0,
            min: 0.0,
            max: 1_000.0,
            unit: "mm",
        },
        doc: "depth budget: the highest point of the picture rises this much above the \
              background (must be more than 0)",
    },
    ParamSpec {
        name: "pitch_mm",
        kind: ParamKind::Float {
            default: 0.5,
            min: 0.001,
            max: 1_000.0,
            unit: "mm",
        },
        doc: "distance between samples (at a preview scale s, pitch_mm / s)",
    },
    ParamSpec {
        name: "frame_mm",
        kind: ParamKind::Float {
            default: 0.0,
            min: 0.0,
            max: 1_000.0,
            unit: "mm",
        },
        doc: "width of a raised rim around the picture, inside the outer size (0: no frame)",
    },
    ParamSpec {
        name: "frame_height_mm",
        kind: ParamKind::Float {
            default: 8.0,
            min: 0.0,
            max: 1_000.0,
            unit: "mm",
        },
        doc: "height of the rim above the background",
    },
];

impl Node for ReliefNode {
    fn kind(&self) -> &'static str {
        "relief"
    }
    fn label(&self) -> &'static str {
        "Relief size"
    }
    fn category(&self) -> &'static str {
        "Output"
    }
    fn doc(&self) -> &'static str {
        "Gives the height map its physical size: resampled to one sample per pitch_mm (area \
         averaging when shrinking, bilinear when enlarging) at the chosen width or height, the \
         height range mapped onto the depth budget in mm, with an optional raised frame."
    }
    fn inputs(&self) -> &'static [PortSpec] {
        INPUTS
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUTPUTS
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn eval(
        &self,
        inputs: &Inputs<'_>,
        params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let h = inputs.height("height")?;
        let size = ReliefSize {
            width_mm: params.float("width_mm")?,
            height_mm: params.float("height_mm")?,
            depth_mm: params.float("depth_mm")?,
            pitch_mm: params.float("pitch_mm")?,
            frame_mm: params.float("frame_mm")?,
            frame_height_mm: params.float("frame_height_mm")?,
        };
        let r = relief(h, &size, ctx.scale, &ctx.limits)?;
        let (nx, ny) = r.height_mm.size();
        let zmax = r.height_mm.data().iter().copied().fold(0f32, f32::max);
        let out = Outputs::new(vec![
            Value::Height(Arc::new(r.height_mm)),
            Value::Scalar(r.pitch_mm),
        ])
        .with_stat("pitch_mm", Stat::Float(r.pitch_mm))
        .with_stat("samples", Stat::Text(format!("{nx} x {ny}")))
        .with_stat(
            "size_mm",
            Stat::Text(format!(
                "{:.2} x {:.2} x {:.2}",
                (nx - 1) as f64 * r.pitch_mm,
                (ny - 1) as f64 * r.pitch_mm,
                zmax
            )),
        )
        .with_stat("clamped_samples", Stat::Int(r.clamped as i64));
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn size(width_mm: f64, pitch_mm: f64) -> ReliefSize {
        ReliefSize {
            width_mm,
            height_mm: 0.0,
            depth_mm: 8.0,
            pitch_mm,
            frame_mm: 0.0,
            frame_height_mm: 5.0,
        }
    }

    fn dims(r: &Relief) -> [f64; 2] {
        let (w, h) = r.height_mm.size();
        [(w - 1) as f64 * r.pitch_mm, (h - 1) as f64 * r.pitch_mm]
    }

    #[test]
    fn size_pitch_and_depth_are_physical() {
        let h = Raster::from_fn(200, 100, |x, y| (x + y) as f32 / 300.0);
        let r = relief(&h, &size(450.0, 0.5), 1.0, &Limits::default()).unwrap();
        assert_eq!(r.height_mm.size(), (901, 451));
        assert_eq!(dims(&r), [450.0, 225.0]);
        let max = r.height_mm.data().iter().copied().fold(0f32, f32::max);
        assert_eq!(max, 8.0);
        // The pitch is nudged so that the width is exact.
        let r = relief(&h, &size(100.0, 0.3), 1.0, &Limits::default()).unwrap();
        assert!((dims(&r)[0] - 100.0).abs() < 1e-9 && (r.pitch_mm - 0.3).abs() < 1e-3);
        // Height given instead: the width follows the aspect ratio.
        let mut s = size(0.0, 1.0);
        s.height_mm = 400.0;
        let r = relief(&h, &s, 1.0, &Limits::default()).unwrap();
        assert_eq!(dims(&r), [800.0, 400.0]);
        // Both: fitted inside (the Tabitha box, 900 x 400, for a 2:1 image).
        s.width_mm = 900.0;
        let r = relief(&h, &s, 1.0, &Limits::default()).unwrap();
        assert_eq!(dims(&r), [800.0, 400.0]);
    }

    #[test]
    fn shrinking_averages_areas() {
        // A 1-pixel checkerboard averages to its mean; a constant stays constant.
        let h = Raster::from_fn(400, 200, |x, y| if (x + y) % 2 == 0 { 1.0 } else { 0.0 });
        let mut s = size(40.0, 1.0); // 41 samples for 400 pixels: ~10 px per sample
        s.depth_mm = 1.0;
        let r = relief(&h, &s, 1.0, &Limits::default()).unwrap();
        let (w, ht) = r.height_mm.size();
        // Inner samples average a 10 x 10 box, half of whose pixels are 1:
        // all equal (point or bilinear sampling would alternate 0 and 1).
        let inner = *r.height_mm.at(1, 1);
        for y in 1..ht - 1 {
            for x in 1..w - 1 {
                let v = *r.height_mm.at(x, y);
                assert!((v - inner).abs() < 1e-5, "{v} at {x},{y}");
            }
        }
        // The box average of a ramp is the ramp at the box centre: sample i
        // sits at source position 1000 i / 99.
        let ramp = Raster::from_fn(1000, 100, |x, _| x as f32 + 0.5);
        let r = relief(&ramp, &size(99.0, 1.0), 1.0, &Limits::default()).unwrap();
        let row = r.height_mm.row(0);
        let at = |i: usize| 1000.0 * i as f64 / 99.0;
        for (i, &v) in row.iter().enumerate().take(98).skip(5) {
            let ratio = f64::from(v) / f64::from(row[50]);
            assert!((ratio - at(i) / at(50)).abs() < 1e-3, "{i}: {ratio}");
        }
    }

    #[test]
    fn enlarging_is_bilinear() {
        let h = Raster::from_fn(4, 2, |x, _| x as f32);
        let mut s = size(8.0, 0.5); // 17 samples across 4 pixels
        s.depth_mm = 3.0;
        let r = relief(&h, &s, 1.0, &Limits::default()).unwrap();
        let row = r.height_mm.row(0);
        // Pixel centres at 0.5, 1.5, 2.5, 3.5 source px ↔ 1, 3, 5, 7 mm ↔ samples 2, 6, 10, 14.
        for (i, want) in [(2, 0.0), (6, 1.0), (10, 2.0), (14, 3.0), (4, 0.5), (8, 1.5)] {
            assert!((row[i] - want).abs() < 1e-5, "sample {i}: {}", row[i]);
        }
        // Clamped outside the outer pixel centres.
        assert_eq!((row[0], row[16]), (0.0, 3.0));
    }

    #[test]
    fn the_frame_is_a_raised_rim_inside_the_outer_size() {
        let h = Raster::filled(50, 50, 1.0f32);
        let mut s = size(60.0, 1.0);
        s.frame_mm = 5.0;
        s.frame_height_mm = 10.0;
        let r = relief(&h, &s, 1.0, &Limits::default()).unwrap();
        assert_eq!(dims(&r), [60.0, 60.0]);
        let z = &r.height_mm;
        assert_eq!(
            (*z.at(0, 30), *z.at(4, 30), *z.at(30, 59)),
            (10.0, 10.0, 10.0)
        );
        assert_eq!((*z.at(5, 30), *z.at(30, 30)), (8.0, 8.0));
    }

    #[test]
    fn negative_and_missing_heights_become_background() {
        let h = Raster::from_fn(10, 10, |x, _| match x {
            0 => -1.0,
            1 => f32::NAN,
            _ => 1.0,
        });
        let r = relief(&h, &size(9.0, 1.0), 1.0, &Limits::default()).unwrap();
        assert_eq!(r.clamped, 20);
        assert!(
            r.height_mm
                .data()
                .iter()
                .all(|v| v.is_finite() && *v >= 0.0)
        );
        assert_eq!(*r.height_mm.at(0, 5), 0.0);
    }

    #[test]
    fn bad_sizes_are_clear_errors() {
        let h = Raster::filled(20, 10, 1.0f32);
        let l = Limits::default();
        let msg = |s: ReliefSize| relief(&h, &s, 1.0, &l).unwrap_err().to_string();
        let mut s = size(100.0, 1.0);
        s.depth_mm = 0.0;
        assert!(msg(s).contains("`depth_mm` is 0 mm"), "{}", msg(s));
        s.depth_mm = -2.0;
        assert!(msg(s).contains("depth_mm"));
        let e = msg(size(100.0, 60.0));
        assert!(
            e.contains("`pitch_mm` is 60 mm, larger than the relief"),
            "{e}"
        );
        let e = relief(&h, &size(100.0, 20.0), 0.25, &l)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("is 20 mm (80 mm at preview scale 0.25), larger"),
            "{e}"
        );
        // At a preview scale the pitch is coarser, the size the same.
        let r = relief(&h, &size(100.0, 1.0), 0.25, &l).unwrap();
        assert_eq!((r.height_mm.width(), r.pitch_mm), (26, 4.0));
        assert!(msg(size(0.0, 1.0)).contains("give the width, the height"));
        let mut s = size(100.0, 1.0);
        s.frame_mm = 50.0;
        assert!(msg(s).contains("no room for the picture"));
        let small = Limits {
            max_pixels: 1000,
            ..l
        };
        let e = relief(&h, &size(100.0, 0.5), 1.0, &small).unwrap_err();
        assert!(matches!(e, NodeError::TooLarge(_)) && e.to_string().contains("coarser pitch_mm"));
    }
}
