//! `albedo` (paper §2.1, Eq. 1): albedo normalisation, `Υᵢ = Υ_Lᵢ / ρᵢ`.
//!
//! Each segment's lightness is divided by that segment's albedo ρᵢ and the
//! result clamped to [0, 1]. By default ρᵢ is a high percentile (99th) of the
//! segment's own lightness — the brightest, least shaded paint of the
//! segment stands for "fully lit" — and any segment can be given an explicit
//! ρ instead. Unlabelled pixels (label 0) belong to no segment: they are not
//! divided (ρ = 1), only clamped to [0, 1]. Non-finite gray values count as 0.
//!
//! The percentile is exact, with numpy's default ("linear") definition:
//! position `p/100·(n−1)` in the sorted values, interpolated between its two
//! neighbours. It is found without sorting ([`segment_percentiles`]): a
//! histogram of every eighth row brackets each segment's wanted ranks, one
//! pass over all pixels counts the values below the bracket and gathers the
//! few inside it, and a selection (`select_nth_unstable`) there finishes the
//! job; a segment the sample misled is redone from all its values. Labels
//! come in runs along a row, so each run is a vectorised loop with one
//! segment's bounds (the normalisation too). Every reduction is an integer
//! count or a set of values, so the result does not depend on the thread
//! count.

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
};
use crate::raster::Raster;
use crate::segments::{self, Dense};
use crate::value::{Labels, PortType, Stat, Value};

/// The smallest albedo used: a black segment would otherwise divide by zero.
pub const MIN_ALBEDO: f64 = 1e-3;

/// Pixels per parallel work item (fixed, so chunking never depends on threads).
const CHUNK: usize = 1 << 16;

/// Histogram counters shared out among all segments (256 KB of `u32`, cache-resident).
const HIST_BUDGET: usize = 1 << 16;

/// The order-preserving `u32` image of a finite `f32` (−0.0 folded to 0.0).
#[inline(always)]
fn key(v: f32) -> u32 {
    let v = if v.is_finite() { v + 0.0 } else { 0.0 };
    let b = v.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

#[inline(always)]
fn unkey(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 {
        k & 0x7fff_ffff
    } else {
        !k
    })
}

/// The histogram bin of a gray value: `⌊v·bins⌋` clamped to the bins — a
/// monotone map, so the ranks of the sorted values fall in known bins.
#[inline(always)]
fn bin(v: f32, bins: usize) -> usize {
    let v = if v.is_finite() { v } else { 0.0 };
    ((v * bins as f32) as i64).clamp(0, bins as i64 - 1) as usize
}

/// Rows of the sample that brackets the wanted ranks: every `SAMPLE_STRIDE`-th.
const SAMPLE_STRIDE: usize = 8;

/// The histogram of every segment over the sample rows
/// (`y % SAMPLE_STRIDE == 0`), `bins` bins per dense index. Runs of pixels
/// in the same slot are counted in a register (smooth images have long runs).
fn sample_histograms(g: &[f32], dense: &Dense, w: usize, bins: usize) -> Vec<u32> {
    let n = dense.count * bins;
    let stride = SAMPLE_STRIDE;
    let rows = CHUNK.div_ceil(w.max(1)).max(1) * stride;
    g.par_chunks(rows * w.max(1))
        .zip(dense.pixels.par_chunks(rows * w.max(1)))
        .fold(
            || vec![0u32; n],
            |mut h, (gc, lc)| {
                let (mut last, mut run) = (usize::MAX, 0u32);
                for (gr, lr) in gc.chunks(w).zip(lc.chunks(w)).step_by(stride) {
                    for (&v, &l) in gr.iter().zip(lr) {
                        let slot = dense.index(l) * bins + bin(v, bins);
                        if slot == last {
                            run += 1;
                        } else {
                            if last != usize::MAX {
                                h[last] += run;
                            }
                            (last, run) = (slot, 1);
                        }
                    }
                }
                if last != usize::MAX {
                    h[last] += run;
                }
                h
            },
        )
        .reduce_with(|mut a, b| {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
            a
        })
        .unwrap_or_else(|| vec![0; n])
}

/// The first bin at which the running count of `h` exceeds `rank`.
fn bin_of_rank(h: &[u32], rank: u64) -> Option<usize> {
    let mut acc = 0u64;
    h.iter().position(|&c| {
        acc += u64::from(c);
        acc > rank
    })
}

/// What one pass over all pixels gives for a segment: how many of its
/// values lie in bins below `lo`, and the exact keys of those in `lo..=hi`.
struct Bracketed {
    below: Vec<u32>,
    inside: Vec<u32>,
    counts: Vec<u32>,
    offsets: Vec<usize>,
    /// First and one past the last pixel index of each dense index.
    span: Vec<(usize, usize)>,
}

/// One pass: per dense index, the values in bins `lo[i]..=hi[i]` (as keys)
/// and the number below `lo[i]`; also every segment's pixel count.
fn bracket_pass(g: &[f32], dense: &Dense, bins: usize, lo: &[u32], hi: &[u32]) -> Bracketed {
    let k = dense.count;
    let binsf = bins as f32;
    type Chunk = (Vec<u32>, Vec<u32>, Vec<(usize, usize)>, Vec<(u32, u32)>);
    let per_chunk: Vec<Chunk> = g
        .par_chunks(CHUNK)
        .zip(dense.pixels.par_chunks(CHUNK))
        .enumerate()
        .map(|(c, (gc, lc))| {
            let (mut below, mut count) = (vec![0u32; k], vec![0u32; k]);
            let mut span = vec![(usize::MAX, 0usize); k];
            let mut out = Vec::new();
            let mut start = 0;
            while start < lc.len() {
                let l = lc[start];
                let end = segments::run_end(lc, start);
                let i = dense.index(l);
                // `bin(v) < lo` and `lo ≤ bin(v) ≤ hi` as comparisons of
                // the same product `v·bins` (the clamp becomes ±∞ bounds).
                let bounds = (lo[i], hi[i]);
                let (lo, hi1) = (
                    if bounds.0 == 0 {
                        f32::NEG_INFINITY
                    } else {
                        bounds.0 as f32
                    },
                    if bounds.1 as usize >= bins - 1 {
                        f32::INFINITY
                    } else {
                        (bounds.1 + 1) as f32
                    },
                );
                let scaled = |v: f32| (if v.is_finite() { v } else { 0.0 }) * binsf;
                let run = &gc[start..end];
                // Vectorisable counts per block of 16; the values inside are
                // gathered (branch-free, through a small buffer) only from
                // blocks that have some.
                let mut b = 0u32;
                for block in run.chunks(16) {
                    let (mut under, mut inside) = (0u32, 0u32);
                    for &v in block {
                        let x = scaled(v);
                        under += u32::from(x < lo);
                        inside += u32::from(x >= lo && x < hi1);
                    }
                    b += under;
                    if inside > 0 {
                        let mut buf = [(0u32, 0u32); 16];
                        let mut n = 0;
                        for &v in block {
                            buf[n] = (i as u32, key(v));
                            let x = scaled(v);
                            n += usize::from(x >= lo && x < hi1);
                        }
                        out.extend_from_slice(&buf[..n]);
                    }
                }
                below[i] += b;
                count[i] += run.len() as u32;
                let sp = &mut span[i];
                *sp = (sp.0.min(c * CHUNK + start), c * CHUNK + end);
                start = end;
            }
            (below, count, span, out)
        })
        .collect();
    let mut below = vec![0u32; k];
    let mut counts = vec![0u32; k];
    let mut span = vec![(usize::MAX, 0usize); k];
    let mut sizes = vec![0usize; k];
    for (b, c, sp, out) in &per_chunk {
        for i in 0..k {
            below[i] += b[i];
            counts[i] += c[i];
            span[i] = (span[i].0.min(sp[i].0), span[i].1.max(sp[i].1));
        }
        for &(i, _) in out {
            sizes[i as usize] += 1;
        }
    }
    let mut offsets = vec![0usize; k + 1];
    for i in 0..k {
        offsets[i + 1] = offsets[i] + sizes[i];
    }
    let mut inside = vec![0u32; offsets[k]];
    let mut fill = offsets.clone();
    for (i, v) in per_chunk.into_iter().flat_map(|(_, _, _, out)| out) {
        inside[fill[i as usize]] = v;
        fill[i as usize] += 1;
    }
    Bracketed {
        below,
        inside,
        counts,
        offsets,
        span,
    }
}

/// The percentile (fraction `p`) of `count` values of which `below` are
/// smaller than every key in `slice` and `slice` holds the next ones, or
/// `None` if a wanted rank lies outside `slice`.
fn from_keys(slice: &mut [u32], below: u32, count: u32, p: f64) -> Option<f64> {
    if count == 0 {
        return None;
    }
    let pos = p * f64::from(count - 1);
    let k0 = (pos.floor() as u32).min(count - 1);
    let k1 = (k0 + 1).min(count - 1);
    if k0 < below || (k1 - below) as usize >= slice.len() {
        return None;
    }
    let (j0, j1) = ((k0 - below) as usize, (k1 - below) as usize);
    let (_, &mut v0, rest) = slice.select_nth_unstable(j0);
    let v1 = if j1 == j0 {
        v0
    } else {
        // The next rank is the smallest value above position j0.
        rest.iter().copied().min().unwrap_or(v0)
    };
    let (a, b) = (f64::from(unkey(v0)), f64::from(unkey(v1)));
    Some(a + (b - a) * (pos - f64::from(k0)))
}

/// The percentile of dense index `i` from its bracket (see [`from_keys`]).
fn from_bracket(br: &mut Bracketed, i: usize, p: f64) -> Option<f64> {
    let slice = &mut br.inside[br.offsets[i]..br.offsets[i + 1]];
    from_keys(slice, br.below[i], br.counts[i], p)
}

/// The exact `percentile` (0–100, numpy's linear definition) of the gray
/// values of every segment: entry `i` is for `labels.segments[i]`, `None`
/// for a segment without pixels.
///
/// A histogram of every [`SAMPLE_STRIDE`]-th row brackets, per segment, the
/// bins that should hold the two wanted ranks (their sample ranks ± 4
/// standard deviations of a sample quantile, one bin of margin); one pass
/// over all pixels then counts each segment's values below its bracket and
/// gathers those inside, and a selection there finds the exact values. A
/// segment whose ranks fall outside its bracket (the sample rows were not
/// representative) is redone exactly from all its values, gathered from the
/// pixels between its first and last.
pub fn segment_percentiles(
    gray: &Raster<f32>,
    labels: &Labels,
    percentile: f64,
) -> Vec<Option<f64>> {
    percentiles_counting_misses(gray, labels, percentile).0
}

/// [`segment_percentiles`] and the number of segments its sample missed.
fn percentiles_counting_misses(
    gray: &Raster<f32>,
    labels: &Labels,
    percentile: f64,
) -> (Vec<Option<f64>>, usize) {
    if gray.data().is_empty() {
        return (vec![None; labels.segments.len()], 0);
    }
    let dense = segments::dense(labels);
    let g = gray.data();
    let w = gray.size().0;
    let n_idx = dense.count;
    let bins = (HIST_BUDGET / n_idx).clamp(64, 4096);
    let p = percentile.clamp(0.0, 100.0) / 100.0;

    // The bracket from the sample rows: the whole range if a segment has no
    // sample. Index 0 (unlabelled) gets an empty bracket.
    let bracket = |h: &[u32]| -> (u32, u32) {
        let m: u64 = h.iter().map(|&c| u64::from(c)).sum();
        if m == 0 {
            return (0, bins as u32 - 1);
        }
        let mf = m as f64;
        let d = 4.0 * (p * (1.0 - p) * mf).sqrt() + 2.0;
        let r0 = (p * (mf - 1.0) - d).max(0.0).floor() as u64;
        let r1 = ((p * (mf - 1.0) + d).ceil() as u64 + 1).min(m - 1);
        let b0 = bin_of_rank(h, r0).unwrap_or(0).saturating_sub(1);
        let b1 = (bin_of_rank(h, r1).unwrap_or(bins - 1) + 1).min(bins - 1);
        (b0 as u32, b1 as u32)
    };
    let sample = sample_histograms(g, &dense, w, bins);
    let (lo, hi): (Vec<u32>, Vec<u32>) = (0..n_idx)
        .map(|i| match i {
            0 => (u32::MAX, 0),
            _ => bracket(&sample[i * bins..(i + 1) * bins]),
        })
        .unzip();
    let mut br = bracket_pass(g, &dense, bins, &lo, &hi);
    let mut got: Vec<Option<f64>> = (0..n_idx)
        .map(|i| {
            if i == 0 {
                None
            } else {
                from_bracket(&mut br, i, p)
            }
        })
        .collect();

    // Misses: every value of the segment, from the pixels it spans.
    let missed: Vec<usize> = (1..n_idx)
        .filter(|&i| got[i].is_none() && br.counts[i] > 0)
        .collect();
    let redone: Vec<Option<f64>> = missed
        .par_iter()
        .map(|&i| {
            let (a, b) = br.span[i];
            let mut vals: Vec<u32> = g[a..b]
                .iter()
                .zip(&dense.pixels[a..b])
                .filter(|&(_, &l)| dense.index(l) == i)
                .map(|(&v, _)| key(v))
                .collect();
            let count = vals.len() as u32;
            from_keys(&mut vals, 0, count, p)
        })
        .collect();
    for (&i, v) in missed.iter().zip(redone) {
        got[i] = v;
    }
    let values = (0..labels.segments.len())
        .map(|s| got[Dense::of_segment(s)])
        .collect();
    (values, missed.len())
}

/// Divides every pixel by its segment's albedo `rho[i]` (for
/// `labels.segments[i]`) and clamps to [0, 1]; unlabelled pixels keep their
/// value (clamped). Returns the image and the number of clamped pixels.
pub fn normalise(gray: &Raster<f32>, labels: &Labels, rho: &[f64]) -> (Raster<f32>, u64) {
    let dense = segments::dense(labels);
    let mut div = vec![1f32; dense.count];
    for (s, &r) in rho.iter().enumerate() {
        div[Dense::of_segment(s)] = r.max(MIN_ALBEDO) as f32;
    }
    let (w, h) = gray.size();
    let mut out = vec![0f32; w * h];
    let clamped: u64 = out
        .par_chunks_mut(CHUNK)
        .zip(gray.data().par_chunks(CHUNK))
        .zip(dense.pixels.par_chunks(CHUNK))
        .map(|((o, gc), lc)| {
            let mut n = 0u64;
            let mut start = 0;
            while start < lc.len() {
                let l = lc[start];
                let end = segments::run_end(lc, start);
                let d = div[dense.index(l)];
                let mut c = 0u32;
                for (o, &v) in o[start..end].iter_mut().zip(&gc[start..end]) {
                    let v = if v.is_finite() { v } else { 0.0 };
                    let y = v / d;
                    c += u32::from(y > 1.0);
                    *o = y.clamp(0.0, 1.0);
                }
                n += u64::from(c);
                start = end;
            }
            n
        })
        .sum();
    (
        Raster::from_vec(w, h, out).expect("one value per pixel"),
        clamped,
    )
}

/// The `albedo` node.
pub struct Albedo;

const INPUTS: &[PortSpec] = &[
    PortSpec::new("gray", PortType::Gray, "lightness Υ_L (L*/100)"),
    PortSpec::new("labels", PortType::Labels, "the segments Cᵢ"),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "y",
    PortType::Gray,
    "albedo-normalised brightness Υ in [0, 1]",
)];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "percentile",
        kind: ParamKind::Float {
            default: 99.0,
            min: 0.0,
            max: 100.0,
            unit: "%",
        },
        doc: "ρᵢ of a segment is this percentile of its lightness (exact, numpy's linear definition)",
    },
    ParamSpec {
        name: "albedo",
        kind: ParamKind::Map {
            value: &ParamKind::Float {
                default: 1.0,
                min: MIN_ALBEDO,
                max: 10.0,
                unit: "",
            },
        },
        doc: "explicit ρ per segment (segment name or label → ρ), instead of the percentile",
    },
];

impl Node for Albedo {
    fn kind(&self) -> &'static str {
        "albedo"
    }
    fn label(&self) -> &'static str {
        "Albedo normalisation"
    }
    fn category(&self) -> &'static str {
        "Image"
    }
    fn doc(&self) -> &'static str {
        "Divides each segment's lightness by its albedo ρᵢ and clamps to [0, 1] (paper §2.1, \
         Eq. 1). ρᵢ is a percentile of the segment's lightness (99th by default) or set per \
         segment; unlabelled pixels are only clamped."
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
        let gray = inputs.gray("gray")?;
        let labels = inputs.labels("labels")?;
        crate::check::same_size("labels", labels.raster.size(), "gray", gray.size())?;
        let percentile = params.float("percentile")?;
        let mut explicit: Vec<Option<f64>> = vec![None; labels.segments.len()];
        for (name, v) in params.map("albedo")? {
            let seg = segments::find_segment(labels, "albedo", name)?;
            let i = labels
                .segments
                .iter()
                .position(|s| s.label == seg.label)
                .expect("find returned one of the segments");
            if let crate::node::ParamValue::Float(r) = v {
                explicit[i] = Some(*r);
            }
        }
        ctx.progress(0.0)?;
        let pct = if explicit.iter().all(Option::is_some) {
            vec![None; labels.segments.len()]
        } else {
            segment_percentiles(gray, labels, percentile)
        };
        ctx.progress(0.7)?;
        let mut report = String::new();
        let mut floored = 0;
        let rho: Vec<f64> = labels
            .segments
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let (r, how) = match (explicit[i], pct[i]) {
                    (Some(r), _) => (r, "set".to_string()),
                    (None, Some(p)) => (p, format!("p{percentile}")),
                    (None, None) => (1.0, "no pixels".to_string()),
                };
                if r < MIN_ALBEDO {
                    floored += 1;
                }
                if i < 200 {
                    report.push_str(&format!(
                        "{}: ρ = {:.4} ({how})\n",
                        s.name,
                        r.max(MIN_ALBEDO)
                    ));
                }
                r
            })
            .collect();
        let (y, clamped) = normalise(gray, labels, &rho);
        Ok(Outputs::new(vec![Value::Gray(Arc::new(y))])
            .with_stat("albedo", Stat::Text(report))
            .with_stat("clamped_pixels", Stat::Int(clamped as i64))
            .with_stat("segments_floored", Stat::Int(floored)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// numpy's default percentile, by sorting.
    fn percentile_sorted(mut v: Vec<f32>, p: f64) -> f64 {
        v.sort_by(f32::total_cmp);
        let pos = p / 100.0 * (v.len() - 1) as f64;
        let k = pos.floor() as usize;
        let k1 = (k + 1).min(v.len() - 1);
        let (a, b) = (f64::from(v[k]), f64::from(v[k1]));
        a + (b - a) * (pos - k as f64)
    }

    /// The percentile of one segment's values, by sorting them.
    fn segment_percentile_sorted(gray: &Raster<f32>, labels: &Labels, label: u32, p: f64) -> f64 {
        let vals: Vec<f32> = gray
            .data()
            .iter()
            .zip(labels.raster.data())
            .filter(|(_, l)| **l == label)
            .map(|(v, _)| *v)
            .collect();
        percentile_sorted(vals, p)
    }

    fn lcg(s: &mut u32) -> f32 {
        *s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (*s >> 8) as f32 / (1u32 << 24) as f32
    }

    #[test]
    fn keys_preserve_order() {
        let vals = [-3.0f32, -1e-30, -0.0, 0.0, 1e-30, 0.5, 1.0, 7.0];
        for w in vals.windows(2) {
            assert!(key(w[0]) <= key(w[1]), "{w:?}");
            assert_eq!(unkey(key(w[1])), w[1] + 0.0);
        }
        assert_eq!(key(f32::NAN), key(0.0));
    }

    #[test]
    fn percentiles_are_exact_for_many_segments_and_distributions() {
        let (w, h) = (157, 93);
        let mut s = 7u32;
        // 40 segments of random shapes and very different distributions,
        // including constant segments, heavy ties and an outlier.
        let lab = Raster::from_fn(w, h, |x, y| ((x / 13 + 7 * (y / 11)) % 40) as u32 + 1);
        let gray = Raster::from_fn(w, h, |x, y| {
            let l = ((x / 13 + 7 * (y / 11)) % 40) as u32;
            let r = lcg(&mut s);
            match l % 5 {
                0 => 0.25,
                1 => (r * 4.0).floor() / 4.0,
                2 => r * r * 1e-3,
                3 => {
                    if x == 13 * (x / 13) && y % 11 == 0 {
                        1e6
                    } else {
                        0.3 + 0.1 * r
                    }
                }
                _ => r,
            }
        });
        let labels = Labels::from_raster(lab);
        for p in [0.0, 37.5, 95.0, 99.0, 100.0] {
            let got = segment_percentiles(&gray, &labels, p);
            for (i, seg) in labels.segments.iter().enumerate() {
                let want = segment_percentile_sorted(&gray, &labels, seg.label, p);
                let g = got[i].unwrap();
                assert!(
                    (g - want).abs() <= 1e-12 * want.abs().max(1.0),
                    "p{p} {}: {g} vs {want}",
                    seg.name
                );
            }
        }
    }

    #[test]
    fn a_misleading_sample_falls_back_to_the_exact_histogram() {
        // The sampled rows (every 8th) are bright, the others dark: the
        // sample's bracket misses the median of every segment, which must
        // still come out exact. Wide rows, several chunks, runs of labels.
        let (w, h) = (700, 240);
        let mut s = 11u32;
        let lab = Raster::from_fn(w, h, |x, y| (x / 100 + 7 * (y / 80)) as u32 + 1);
        let striped = Raster::from_fn(w, h, |_, y| {
            let r = lcg(&mut s);
            if y % SAMPLE_STRIDE == 0 {
                0.9 + 0.1 * r
            } else {
                0.5 * r
            }
        });
        // The same without the stripes: the sample is representative.
        let plain = Raster::from_fn(w, h, |_, _| 0.5 * lcg(&mut s));
        let labels = Labels::from_raster(lab);
        for (gray, p, should_miss) in [(&striped, 50.0, true), (&plain, 99.0, false)] {
            let (got, missed) = percentiles_counting_misses(gray, &labels, p);
            assert_eq!(missed > 0, should_miss, "p{p}: {missed} missed");
            for (i, seg) in labels.segments.iter().enumerate() {
                let want = segment_percentile_sorted(gray, &labels, seg.label, p);
                assert_eq!(got[i], Some(want), "p{p} {}", seg.name);
            }
        }
    }

    #[test]
    fn divides_by_the_percentile_and_clamps() {
        // Segment 1: values 0.1..=0.5, segment 2: constant 0.8, unlabelled: 1.5.
        let gray = Raster::from_vec(7, 1, vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.8, 1.5]).unwrap();
        let labels =
            Labels::from_raster(Raster::from_vec(7, 1, vec![1, 1, 1, 1, 1, 2, 0]).unwrap());
        let p = segment_percentiles(&gray, &labels, 75.0);
        assert!((p[0].unwrap() - 0.4).abs() < 1e-7);
        assert!((p[1].unwrap() - 0.8).abs() < 1e-7);
        let (y, clamped) = normalise(&gray, &labels, &[0.4, 0.8]);
        let want = [0.25, 0.5, 0.75, 1.0, 1.0, 1.0, 1.0];
        for (a, b) in y.data().iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{:?}", y.data());
        }
        assert_eq!(clamped, 2, "0.5/0.4 and the unlabelled 1.5");
    }

    #[test]
    fn explicit_albedo_unknown_segment_and_size_mismatch() {
        use crate::node::{CancelToken, Limits, ParamValue};
        use std::collections::BTreeMap;
        let gray = Value::Gray(Arc::new(
            Raster::from_vec(3, 1, vec![0.2, 0.4, 0.9]).unwrap(),
        ));
        let labels = Value::Labels(Arc::new(Labels::from_raster(
            Raster::from_vec(3, 1, vec![1, 1, 2]).unwrap(),
        )));
        let run = |albedo: BTreeMap<String, ParamValue>, gray: &Value| {
            let inputs = [Some(gray.clone()), Some(labels.clone())];
            let values = [ParamValue::Float(99.0), ParamValue::Map(albedo)];
            let files = BTreeMap::new();
            let cancel = CancelToken::new();
            let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
            Albedo.eval(
                &Inputs::new(INPUTS, &inputs),
                &Params::new(PARAMS, &values, &files),
                &ctx,
            )
        };
        let mut m = BTreeMap::new();
        m.insert("segment_1".to_string(), ParamValue::Float(0.8));
        let out = run(m, &gray).unwrap();
        let Value::Gray(y) = &out.values[0] else {
            panic!()
        };
        assert!((y.data()[0] - 0.25).abs() < 1e-6 && (y.data()[1] - 0.5).abs() < 1e-6);
        assert!((y.data()[2] - 1.0).abs() < 1e-6);

        let mut m = BTreeMap::new();
        m.insert("sky".to_string(), ParamValue::Float(0.8));
        let err = run(m, &gray).unwrap_err().to_string();
        assert!(err.contains("sky") && err.contains("segment_2"), "{err}");

        let small = Value::Gray(Arc::new(Raster::filled(2, 1, 0.5)));
        let err = run(BTreeMap::new(), &small).unwrap_err().to_string();
        assert!(err.contains("same size"), "{err}");
    }

    #[test]
    fn non_finite_gray_counts_as_zero_and_output_is_finite() {
        let gray = Raster::from_vec(4, 1, vec![f32::NAN, f32::INFINITY, 0.5, 1.0]).unwrap();
        let labels = Labels::from_raster(Raster::from_vec(4, 1, vec![1, 1, 1, 1]).unwrap());
        let p = segment_percentiles(&gray, &labels, 50.0)[0].unwrap();
        assert!((p - 0.25).abs() < 1e-7, "{p}");
        let (y, _) = normalise(&gray, &labels, &[p]);
        assert!(
            y.data()
                .iter()
                .all(|v| v.is_finite() && (0.0..=1.0).contains(v))
        );
    }
}
