//! `auto_segment`: automatic segmentation of the painting in CIELAB, by the
//! graph-based method of Felzenszwalb & Huttenlocher (IJCV 2004) (SPEC §5.3;
//! the paper's §2.1 leaves the method open and its conclusions ask for an
//! automatic one).
//!
//! The image is converted to `L*a*b*` (exact sRGB curve), smoothed with a
//! small Gaussian, and seen as a graph whose nodes are pixels and whose edges
//! join 8-neighbours with the `ΔE*ab` colour difference as weight. Edges are
//! taken in increasing weight, and two regions merge when the edge is no
//! heavier than either region's internal difference (its largest minimum
//! spanning tree edge) plus `k/|C|`. Then regions under a minimum size merge
//! into a neighbour along their weakest edge, and finally adjacent regions
//! whose mean colours are within `merge_de` ΔE merge, closest pair first
//! (region-adjacency-graph merging), which joins the fragments FH leaves on
//! textured surfaces (floor tiles, brush work) without its chaining across
//! soft edges.
//!
//! Resolution independence: `k = scale × N` (`N` pixels), so the threshold
//! `k/|C| = scale / (|C|/N)` depends on a region's share of the image, not on
//! its pixel count; smoothing is a fraction of the diagonal and the minimum
//! size a fraction of the area, so a preview segments like the full image.
//!
//! Determinism: weights are quantised to 1/256 ΔE and ordered by a stable
//! counting sort (ties in edge-index order); the union-find runs sequentially
//! on that order. Colour conversion, smoothing and weights run in parallel,
//! each pixel on its own, so the labels are identical for any thread count.
//! Regions are numbered in raster order of their first pixel, `region_<n>`.

use std::sync::Arc;

use rayon::prelude::*;

use crate::filter::gaussian_blur;
use crate::lab_lightness::lab_image;
use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
};
use crate::raster::Raster;
use crate::value::{Labels, PortType, RgbImage, Segment, Stat, Value};

/// Parameters of [`auto_segment`], in resolution-independent units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoSegmentParams {
    /// FH's scale as ΔE × area fraction: larger gives fewer, larger regions.
    pub scale: f64,
    /// Gaussian smoothing σ as a fraction of the image diagonal.
    pub smoothing_frac: f64,
    /// Smallest region as a fraction of the image area.
    pub min_region_frac: f64,
    /// Adjacent regions whose mean colours differ by less than this (ΔE) merge.
    pub merge_de: f64,
}

impl Default for AutoSegmentParams {
    fn default() -> Self {
        Self {
            scale: 0.0001,
            smoothing_frac: 0.0005,
            min_region_frac: 0.001,
            merge_de: 4.0,
        }
    }
}

/// Edge weights are stored in 1/`QUANT` ΔE steps.
const QUANT: f32 = 256.0;
/// Marks a missing edge (off the image).
const NO_EDGE: u16 = u16::MAX;
/// Neighbour offsets of the four edges each pixel owns: right, down,
/// down-right, down-left.
const DIRS: [(isize, isize); 4] = [(1, 0), (0, 1), (1, 1), (-1, 1)];

/// Quantised ΔE weight of each pixel's four edges (`NO_EDGE` off the image).
fn edge_weights(lab: &Raster<[f32; 3]>) -> Vec<u16> {
    let (w, h) = lab.size();
    let mut q = vec![NO_EDGE; 4 * w * h];
    q.par_chunks_mut(4 * w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            for x in 0..w {
                let p = lab.at(x, y);
                for (d, &(dx, dy)) in DIRS.iter().enumerate() {
                    let (nx, ny) = (x as isize + dx, y as isize + dy);
                    if let Some(n) = lab.get(nx, ny) {
                        let e =
                            ((p[0] - n[0]).powi(2) + (p[1] - n[1]).powi(2) + (p[2] - n[2]).powi(2))
                                .sqrt();
                        row[4 * x + d] = (e * QUANT).round().min(f32::from(NO_EDGE - 1)) as u16;
                    }
                }
            }
        });
    q
}

/// Edge indices sorted by weight, stable (ties in index order).
fn sort_edges(q: &[u16]) -> Vec<u32> {
    const CHUNK: usize = 1 << 20;
    let hist = q
        .par_chunks(CHUNK)
        .map(|c| {
            let mut h = vec![0u32; 1 << 16];
            for &v in c {
                h[v as usize] += 1;
            }
            h
        })
        .reduce(
            || vec![0u32; 1 << 16],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            },
        );
    let mut start = vec![0u32; 1 << 16];
    let mut acc = 0u32;
    for (s, &c) in start.iter_mut().zip(&hist).take(NO_EDGE as usize) {
        *s = acc;
        acc += c;
    }
    let mut order = vec![0u32; acc as usize];
    for (e, &v) in q.iter().enumerate() {
        if v != NO_EDGE {
            let s = &mut start[v as usize];
            order[*s as usize] = e as u32;
            *s += 1;
        }
    }
    order
}

/// Union-find with union by size and path halving.
struct Forest {
    parent: Vec<u32>,
    size: Vec<u32>,
    thresh: Vec<f32>,
}

impl Forest {
    fn new(n: usize, k: f32) -> Self {
        Self {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
            thresh: vec![k; n],
        }
    }

    fn find(&mut self, mut a: u32) -> u32 {
        while self.parent[a as usize] != a {
            let p = self.parent[a as usize];
            let gp = self.parent[p as usize];
            self.parent[a as usize] = gp;
            a = gp;
        }
        a
    }

    /// Joins roots `a` and `b`; returns the new root.
    fn union(&mut self, a: u32, b: u32) -> u32 {
        let (big, small) = if self.size[a as usize] >= self.size[b as usize] {
            (a, b)
        } else {
            (b, a)
        };
        self.parent[small as usize] = big;
        self.size[big as usize] += self.size[small as usize];
        big
    }
}

/// Felzenszwalb–Huttenlocher on a Lab raster: `k` in ΔE × pixels, regions
/// under `min_size` px merged away. Returns one region id per pixel, 1-based,
/// numbered in raster order of first appearance.
pub fn felzenszwalb(
    lab: &Raster<[f32; 3]>,
    k: f64,
    min_size: usize,
    ctx: &EvalCtx<'_>,
) -> Result<Raster<u32>, NodeError> {
    let (w, h) = lab.size();
    let n = w * h;
    if n == 0 {
        return Ok(Raster::filled(w, h, 0));
    }
    if n as u64 * 4 >= u64::from(u32::MAX) {
        return Err(NodeError::TooLarge(format!(
            "auto_segment handles up to 1 073 million pixels; the image has {n}"
        )));
    }
    let q = edge_weights(lab);
    ctx.progress(0.3)?;
    let order = sort_edges(&q);
    ctx.progress(0.45)?;
    let mut f = Forest::new(n, k as f32);
    let ends = |e: u32| -> (u32, u32) {
        let p = (e / 4) as usize;
        let (dx, dy) = DIRS[(e % 4) as usize];
        let nb = (p as isize + dx + dy * w as isize) as usize;
        (p as u32, nb as u32)
    };
    const STEP: usize = 1 << 22;
    for (i, chunk) in order.chunks(STEP).enumerate() {
        ctx.progress(0.45 + 0.35 * (i * STEP) as f32 / order.len() as f32)?;
        for &e in chunk {
            let (a, b) = ends(e);
            let (ra, rb) = (f.find(a), f.find(b));
            if ra == rb {
                continue;
            }
            let wt = f32::from(q[e as usize]) / QUANT;
            if wt <= f.thresh[ra as usize] && wt <= f.thresh[rb as usize] {
                let r = f.union(ra, rb);
                f.thresh[r as usize] = wt + k as f32 / f.size[r as usize] as f32;
            }
        }
    }
    let min_size = min_size.min(n) as u32;
    if min_size > 1 {
        for chunk in order.chunks(STEP) {
            ctx.check_cancelled()?;
            for &e in chunk {
                let (a, b) = ends(e);
                let (ra, rb) = (f.find(a), f.find(b));
                if ra != rb && (f.size[ra as usize] < min_size || f.size[rb as usize] < min_size) {
                    f.union(ra, rb);
                }
            }
        }
    }
    ctx.progress(0.9)?;
    drop(order);
    drop(q);
    let mut id = vec![0u32; n];
    let mut next = 0u32;
    let mut out = vec![0u32; n];
    for (p, o) in out.iter_mut().enumerate() {
        let r = f.find(p as u32) as usize;
        if id[r] == 0 {
            next += 1;
            id[r] = next;
        }
        *o = id[r];
    }
    Ok(Raster::from_vec(w, h, out).expect("one label per pixel"))
}

/// Greedy region merging on the region adjacency graph: the adjacent pair
/// whose mean colours are closest merges first, means are updated, and so on
/// until no adjacent pair is closer than `max_de` ΔE. `regions` holds ids
/// 1..=count and is rewritten with ids renumbered in raster order.
pub fn merge_similar_regions(
    regions: &mut Raster<u32>,
    lab: &Raster<[f32; 3]>,
    max_de: f64,
    ctx: &EvalCtx<'_>,
) -> Result<(), NodeError> {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    let (w, h) = regions.size();
    let m = regions.data().iter().copied().max().unwrap_or(0) as usize + 1;
    let mut sum = vec![[0f64; 3]; m];
    let mut count = vec![0u64; m];
    for (&r, p) in regions.data().iter().zip(lab.data()) {
        let s = &mut sum[r as usize];
        for c in 0..3 {
            s[c] += f64::from(p[c]);
        }
        count[r as usize] += 1;
    }
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for y in 0..h {
        let row = regions.row(y);
        for x in 0..w {
            let a = row[x];
            if x + 1 < w && row[x + 1] != a {
                pairs.push((a.min(row[x + 1]), a.max(row[x + 1])));
            }
            if y + 1 < h {
                let b = *regions.at(x, y + 1);
                if b != a {
                    pairs.push((a.min(b), a.max(b)));
                }
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    ctx.check_cancelled()?;
    let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); m];
    for &(a, b) in &pairs {
        nbrs[a as usize].push(b);
        nbrs[b as usize].push(a);
    }
    let de = |sum: &[[f64; 3]], count: &[u64], a: u32, b: u32| -> f32 {
        let (sa, sb) = (sum[a as usize], sum[b as usize]);
        let (na, nb) = (count[a as usize] as f64, count[b as usize] as f64);
        let d2: f64 = (0..3).map(|c| (sa[c] / na - sb[c] / nb).powi(2)).sum();
        d2.sqrt() as f32
    };
    let mut heap: BinaryHeap<Reverse<(u32, u32, u32)>> = pairs
        .iter()
        .map(|&(a, b)| Reverse((de(&sum, &count, a, b).to_bits(), a, b)))
        .collect();
    drop(pairs);
    let mut parent: Vec<u32> = (0..m as u32).collect();
    let find = |parent: &mut Vec<u32>, mut a: u32| {
        while parent[a as usize] != a {
            let g = parent[parent[a as usize] as usize];
            parent[a as usize] = g;
            a = g;
        }
        a
    };
    let limit = (max_de as f32).to_bits();
    while let Some(Reverse((c, a, b))) = heap.pop() {
        if c > limit {
            break;
        }
        // Stale entries: a side was merged since, or its mean changed.
        if parent[a as usize] != a || parent[b as usize] != b {
            continue;
        }
        if de(&sum, &count, a, b).to_bits() != c {
            continue;
        }
        let (r, o) = if count[a as usize] >= count[b as usize] {
            (a, b)
        } else {
            (b, a)
        };
        parent[o as usize] = r;
        count[r as usize] += count[o as usize];
        let so = sum[o as usize];
        for c in 0..3 {
            sum[r as usize][c] += so[c];
        }
        let mut list = std::mem::take(&mut nbrs[r as usize]);
        list.append(&mut nbrs[o as usize]);
        for v in &mut list {
            *v = find(&mut parent, *v);
        }
        list.sort_unstable();
        list.dedup();
        list.retain(|&v| v != r);
        for &v in &list {
            let (x, y) = (r.min(v), r.max(v));
            heap.push(Reverse((de(&sum, &count, x, y).to_bits(), x, y)));
        }
        nbrs[r as usize] = list;
    }
    ctx.check_cancelled()?;
    let mut id = vec![0u32; m];
    let mut next = 0;
    for v in regions.data_mut() {
        let r = find(&mut parent, *v) as usize;
        if id[r] == 0 {
            next += 1;
            id[r] = next;
        }
        *v = id[r];
    }
    Ok(())
}

/// Segments `img` automatically (see the module docs).
pub fn auto_segment(
    img: &RgbImage,
    p: &AutoSegmentParams,
    ctx: &EvalCtx<'_>,
) -> Result<Labels, NodeError> {
    let (w, h) = img.size();
    let lab = lab_image(img, ctx)?;
    ctx.progress(0.1)?;
    let diag = ((w * w + h * h) as f64).sqrt();
    let lab = gaussian_blur(&lab, p.smoothing_frac * diag);
    ctx.progress(0.2)?;
    let n = (w * h) as f64;
    let min_size = (p.min_region_frac * n).round().max(1.0) as usize;
    let mut raster = felzenszwalb(&lab, p.scale * n, min_size, ctx)?;
    if p.merge_de > 0.0 {
        merge_similar_regions(&mut raster, &lab, p.merge_de, ctx)?;
    }
    let count = raster.data().iter().copied().max().unwrap_or(0);
    let segments = (1..=count)
        .map(|label| Segment {
            label,
            name: format!("region_{label}"),
        })
        .collect();
    Ok(Labels { raster, segments })
}

/// The `auto_segment` node.
pub struct AutoSegment;

const INPUTS: &[PortSpec] = &[PortSpec::new("rgb", PortType::Rgb, "the painting")];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "labels",
    PortType::Labels,
    "regions region_1, region_2, … in raster order",
)];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "scale",
        kind: ParamKind::Float {
            default: 0.0001,
            min: 1e-7,
            max: 10.0,
            unit: "ΔE × area fraction",
        },
        doc: "Felzenszwalb–Huttenlocher's scale: a region covering a fraction a of the image \
              absorbs neighbours up to scale/a ΔE beyond its internal variation; larger gives \
              fewer, larger regions",
    },
    ParamSpec {
        name: "smoothing_frac",
        kind: ParamKind::Float {
            default: 0.0005,
            min: 0.0,
            max: 0.01,
            unit: "frac of diagonal",
        },
        doc: "Gaussian smoothing of the Lab image before segmenting (σ), against paint texture \
              and noise",
    },
    ParamSpec {
        name: "min_region_frac",
        kind: ParamKind::Float {
            default: 0.001,
            min: 0.0,
            max: 0.5,
            unit: "frac of area",
        },
        doc: "regions smaller than this share of the image merge into a neighbour along their \
              weakest edge",
    },
    ParamSpec {
        name: "merge_de",
        kind: ParamKind::Float {
            default: 4.0,
            min: 0.0,
            max: 100.0,
            unit: "ΔE",
        },
        doc: "then adjacent regions whose mean Lab colours differ by less than this merge, \
              closest first (0: off); joins the fragments of textured surfaces",
    },
];

impl Node for AutoSegment {
    fn kind(&self) -> &'static str {
        "auto_segment"
    }
    fn label(&self) -> &'static str {
        "Auto segment"
    }
    fn category(&self) -> &'static str {
        "Segmentation"
    }
    fn doc(&self) -> &'static str {
        "Segments the painting automatically in CIELAB with the graph-based method of \
         Felzenszwalb and Huttenlocher (ΔE on 8-neighbour edges, regions merged while the edge \
         is within their internal variation plus scale/area), then merges regions under a \
         minimum size. Parameters are resolution independent; the result is deterministic."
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
        let p = AutoSegmentParams {
            scale: params.float("scale")?,
            smoothing_frac: params.float("smoothing_frac")?,
            min_region_frac: params.float("min_region_frac")?,
            merge_de: params.float("merge_de")?,
        };
        let labels = auto_segment(inputs.rgb("rgb")?, &p, ctx)?;
        let n = labels.segments.len() as i64;
        Ok(Outputs::new(vec![Value::Labels(Arc::new(labels))]).with_stat("regions", Stat::Int(n)))
    }
}

#[cfg(test)]
mod tests;
