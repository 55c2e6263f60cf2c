//! `inflate` → Z_rough (paper §2.3.2): the "balloon" shape of every segment.
//!
//! Rough inflating gives each pixel a height proportional to its Euclidean
//! distance from the segment outline (an exact, linear-time distance
//! transform, [`edt`]); successive smoothing then applies a 3×3 mean filter
//! over and over, the outline held fixed, which removes the creases the
//! pixelated outline leaves in the distance map. Each segment is finally
//! divided by its own maximum, so Z_rough lies in [0, 1] per segment.
//!
//! **Outline.** Each segment is smoothed on its own, with its outline held
//! at 0 — but the zero lies on the *crack* between the segment and its
//! neighbours (or the image edge), half a pixel outside its boundary pixels,
//! not on their centres as in the reference implementation (which marks
//! every pixel with a 4-neighbour of another label, on both sides, plus the
//! image border, and holds those pixel centres at 0). So the initial height
//! is the distance to the crack — [`edt`] to that reference outline plus ½ —
//! and a pass mirrors the heights across the crack (`smooth` module). The
//! reference's outline erodes every segment by half a pixel, i.e. by more of
//! the painting at a coarser preview; on the crack the shape is the same at
//! every scale (see the tests). Segments touching the image border go to 0
//! at the image edge; unlabelled pixels are 0; a strip one pixel wide has no
//! stable shape under the mirrored 3×3 mean and collapses to 0; a strip two
//! pixels wide keeps a shape. With no smoothing (`n = 0`) a segment is its
//! distance map, normalised.
//!
//! **Amount of smoothing.** `smoothing_frac` is the standard deviation of
//! the Gaussian that the iterated mean approaches, as a fraction of the image
//! diagonal: one 3×3 mean adds a variance of 2/3 px² per axis, so
//! `n = round(1.5·(smoothing_frac·diagonal)²)` iterations. The shape is then
//! the same at every preview scale. The reference's 200 iterations at
//! 1024×768 are `smoothing_frac ≈ 0.009`; the default 0.01 is that.
//!
//! **Speed.** The literal iteration costs `n` passes, and `n` grows with the
//! square of the resolution (≈ 6 500 at 20 MP for the default). The default
//! `fast` method is coarse-to-fine ([`smooth_fast`]): the same iteration on a
//! 2× coarser grid for a quarter of the iterations (four fine iterations'
//! worth of diffusion each), recursively, then bilinear prolongation and a
//! few literal iterations at the fine level to restore the boundary layer
//! along the true outline. See [`smooth_fast`] for its accuracy. `literal`
//! runs the paper's iteration as written. The distance transform is taken
//! per segment on its bounding box (exact, see `crop_of`), and every segment
//! (distance, smoothing, writing its pixels) is one task, so the segments
//! run in parallel and each large one in parallel bands.

mod edt;
mod smooth;

use std::sync::{Arc, Mutex};

use rayon::prelude::*;

pub use edt::edt;
pub use smooth::{Crop, FINE_ITERATIONS, MIN_COARSE_RADIUS, Meter, smooth_fast, smooth_literal};

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
};
use crate::raster::Raster;
use crate::segments;
use crate::value::{Labels, PortType, Stat, Value};

/// How the smoothing is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Coarse-to-fine, matching the literal iteration within the tolerance of [`smooth_fast`].
    Fast,
    /// `n` literal 3×3 mean passes.
    Literal,
}

/// The outline mask: pixels with a 4-neighbour of another label (both sides),
/// the image border, and unlabelled pixels. These are held at 0.
pub fn outline_mask(labels: &Raster<u32>) -> Raster<bool> {
    let (w, h) = labels.size();
    let mut out = Raster::filled(w, h, false);
    if w == 0 || h == 0 {
        return out;
    }
    out.par_rows_mut().for_each(|(y, row)| {
        let cur = labels.row(y);
        if y == 0 || y + 1 == h {
            row.fill(true);
            return;
        }
        let (up, down) = (labels.row(y - 1), labels.row(y + 1));
        for (((o, &l), &u), &d) in row.iter_mut().zip(cur).zip(up).zip(down) {
            *o = l == 0 || l != u || l != d;
        }
        for x in 1..w {
            let differ = cur[x] != cur[x - 1];
            row[x] |= differ;
            row[x - 1] |= differ;
        }
        row[0] = true;
        row[w - 1] = true;
    });
    out
}

/// The number of 3×3 mean iterations equivalent to `smoothing_frac` of the
/// diagonal of a `w × h` image: `round(1.5·σ²)` with σ in pixels.
pub fn iterations_for(smoothing_frac: f64, w: usize, h: usize) -> usize {
    let diag = ((w * w + h * h) as f64).sqrt();
    let sigma = smoothing_frac.max(0.0) * diag;
    (1.5 * sigma * sigma).round().min(1e9) as usize
}

/// Per segment (in `labels.segments` order): the bounding box
/// `[x0, y0, x1, y1]` (exclusive ends), `None` for a segment without pixels.
pub fn bounding_boxes(labels: &Labels) -> Vec<Option<[usize; 4]>> {
    let dense = segments::dense(labels);
    let w = labels.raster.width().max(1);
    let empty = [usize::MAX, usize::MAX, 0, 0];
    let boxes = dense
        .pixels
        .par_chunks(w)
        .enumerate()
        .fold(
            || vec![empty; dense.count],
            |mut acc, (y, row)| {
                // One update per run of equal labels.
                let mut x = 0;
                while x < row.len() {
                    let l = row[x];
                    let end = segments::run_end(row, x);
                    let b = &mut acc[dense.index(l)];
                    b[0] = b[0].min(x);
                    b[1] = b[1].min(y);
                    b[2] = b[2].max(end);
                    b[3] = b[3].max(y + 1);
                    x = end;
                }
                acc
            },
        )
        .reduce_with(|mut a, b| {
            for (x, y) in a.iter_mut().zip(b) {
                *x = [
                    x[0].min(y[0]),
                    x[1].min(y[1]),
                    x[2].max(y[2]),
                    x[3].max(y[3]),
                ];
            }
            a
        })
        .unwrap_or_else(|| vec![empty; dense.count]);
    boxes[1..]
        .iter()
        .map(|b| (b[2] > b[0]).then_some(*b))
        .collect()
}

/// One segment's crop: membership, initial heights (distance to the crack)
/// and its inscribed radius.
///
/// The distance to the outline is computed on the crop alone: the nearest
/// outline pixel of a pixel `p` of the segment can always be taken among the
/// segment's own outline pixels (those with a 4-neighbour outside it or the
/// image), which lie in its bounding box. For, on a staircase path from `p`
/// to any pixel `q` outside the segment inside the rectangle they span, the
/// last pixel in the segment is such a pixel, and it is no farther from `p`
/// than `q`. So this is [`edt`] of [`outline_mask`], restricted to the segment.
fn crop_of(labels: &Labels, s: usize, b: [usize; 4]) -> (Crop, f32) {
    let inside = mask_of(labels, s, b);
    let (cw, ch) = (b[2] - b[0], b[3] - b[1]);
    let (z, radius) = edt::crack_distance(cw, ch, &inside);
    (Crop::new(cw, ch, &inside, z), radius)
}

/// Segment `s`'s membership on its bounding box `b`, row-major.
fn mask_of(labels: &Labels, s: usize, b: [usize; 4]) -> Vec<bool> {
    let label = labels.segments[s].label;
    let (cw, ch) = (b[2] - b[0], b[3] - b[1]);
    let mut inside = vec![false; cw * ch];
    for (r, irow) in inside.chunks_exact_mut(cw).enumerate() {
        let lr = &labels.raster.row(b[1] + r)[b[0]..b[2]];
        for (i, &l) in irow.iter_mut().zip(lr) {
            *i = l == label;
        }
    }
    inside
}

/// Z_rough with `iterations` 3×3 mean passes (or their fast equivalent).
pub fn z_rough_iterations(
    labels: &Labels,
    iterations: usize,
    method: Method,
    ctx: &EvalCtx<'_>,
) -> Result<Raster<f32>, NodeError> {
    let (w, h) = labels.raster.size();
    let boxes = bounding_boxes(labels);
    ctx.progress(0.02)?;
    let total: f64 = boxes
        .iter()
        .flatten()
        .map(|b| {
            let (cw, ch) = (b[2] - b[0], b[3] - b[1]);
            match method {
                // The radius is not known yet: assume the deepest pyramid.
                Method::Fast => smooth::fast_cost(cw, ch, iterations, f32::MAX),
                Method::Literal => (cw * ch * iterations) as f64,
            }
        })
        .sum();
    let progress = |f: f32| ctx.progress(0.02 + 0.93 * f);
    let meter = Meter::new(total, &progress);
    // Each segment writes its own pixels into the output as soon as it is
    // done (the segments are disjoint, so the order does not matter), which
    // frees its crop at once; the rows are split into bands, each behind a lock.
    let mut out = vec![0f32; w * h];
    {
        let bands: Vec<Mutex<&mut [f32]>> =
            out.chunks_mut(BAND * w.max(1)).map(Mutex::new).collect();
        boxes
            .par_iter()
            .enumerate()
            .filter_map(|(s, b)| b.map(|b| (s, b)))
            .try_for_each(|(s, b)| {
                let crop = match method {
                    Method::Fast => {
                        let (cw, ch) = (b[2] - b[0], b[3] - b[1]);
                        smooth_fast(cw, ch, &mask_of(labels, s, b), iterations, &meter)?
                    }
                    Method::Literal => {
                        let (mut crop, _) = crop_of(labels, s, b);
                        smooth_literal(&mut crop, iterations, None, &meter)?;
                        crop
                    }
                };
                write(&bands, w, b, &crop);
                Ok::<(), NodeError>(())
            })?;
    }
    Ok(Raster::from_vec(w, h, out).expect("the output has w × h pixels"))
}

/// Rows per lock of the output.
const BAND: usize = 64;

/// Writes a segment's crop (box `b`) into the output bands, divided by its maximum.
fn write(bands: &[Mutex<&mut [f32]>], w: usize, b: [usize; 4], crop: &Crop) {
    let m = crop.max();
    if m <= 0.0 || !m.is_finite() {
        return;
    }
    let inv = 1.0 / m;
    for (band, lock) in bands
        .iter()
        .enumerate()
        .take(b[3].div_ceil(BAND))
        .skip(b[1] / BAND)
    {
        let y0 = band * BAND;
        let mut rows = lock.lock().unwrap_or_else(|e| e.into_inner());
        for y in b[1].max(y0)..b[3].min(y0 + BAND) {
            let r = (y - b[1]) * crop.w..(y - b[1] + 1) * crop.w;
            let (src, outside) = (&crop.z[r.clone()], &crop.outside[r]);
            let dst = &mut rows[(y - y0) * w + b[0]..(y - y0) * w + b[2]];
            for ((d, &v), &o) in dst.iter_mut().zip(src).zip(outside) {
                // The maximum itself maps to exactly 1. (A select, not a
                // branch, so that the loop vectorises.)
                let z = if v == m { 1.0 } else { (v * inv).min(1.0) };
                *d = if o != smooth::OUTSIDE { z } else { *d };
            }
        }
    }
}

/// Z_rough: the inflated and smoothed height of every segment, in [0, 1]
/// per segment (the initialisation of shape from shading).
pub fn z_rough(
    labels: &Labels,
    smoothing_frac: f64,
    method: Method,
    ctx: &EvalCtx<'_>,
) -> Result<Raster<f32>, NodeError> {
    let (w, h) = labels.raster.size();
    z_rough_iterations(labels, iterations_for(smoothing_frac, w, h), method, ctx)
}

/// The `inflate` node.
pub struct Inflate;

const INPUTS: &[PortSpec] = &[PortSpec::new("labels", PortType::Labels, "the segments")];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "z_rough",
    PortType::Height,
    "Z_rough, in [0, 1] per segment",
)];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "smoothing_frac",
        kind: ParamKind::Float {
            default: 0.01,
            min: 0.0,
            max: 0.1,
            unit: "frac of diagonal",
        },
        doc: "spread of the smoothing (σ of the equivalent Gaussian) as a fraction of the image \
              diagonal; n = 1.5·(σ in px)² mean passes",
    },
    ParamSpec {
        name: "method",
        kind: ParamKind::Choice {
            default: "fast",
            choices: &["fast", "literal"],
        },
        doc: "fast: coarse-to-fine equivalent of the iteration, within 0.05 of it anywhere and 0.003 on average (per-segment normalised heights); literal: n 3×3 mean passes",
    },
];

impl Node for Inflate {
    fn kind(&self) -> &'static str {
        "inflate"
    }
    fn label(&self) -> &'static str {
        "Inflate (Z_rough)"
    }
    fn category(&self) -> &'static str {
        "Volume"
    }
    fn doc(&self) -> &'static str {
        "Z_rough (paper §2.3.2): height proportional to the exact Euclidean distance to the \
         segment outline, then iterated 3x3 mean smoothing with the outline held at 0, \
         normalised to [0, 1] per segment. Smoothing is a fraction of the image diagonal."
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
        let labels = inputs.labels("labels")?;
        let method = match params.text("method")? {
            "literal" => Method::Literal,
            _ => Method::Fast,
        };
        let (w, h) = labels.raster.size();
        let n = iterations_for(params.float("smoothing_frac")?, w, h);
        let z = z_rough_iterations(labels, n, method, ctx)?;
        Ok(Outputs::new(vec![Value::Height(Arc::new(z))])
            .with_stat("iterations", Stat::Int(n as i64)))
    }
}

#[cfg(test)]
mod tests;
