//! The iterated 3×3 mean of one segment with the outline held at 0,
//! literal and coarse-to-fine.
//!
//! Segments are independent (each one's outline is held fixed), so each is
//! smoothed on its own bounding box ([`Crop`]), in parallel over segments.
//! The zero of the outline sits on the *crack* between the segment and its
//! neighbours, not on a pixel centre: in the 3×3 window of a segment pixel,
//! every neighbour outside the segment (or the image) counts as the negated
//! height of its mirror image across the crack — the pixel itself for a
//! 4-neighbour, the inside axis neighbour for a diagonal one (the
//! cell-centred Dirichlet condition, exact for a straight outline). Placing
//! the zero on the crack removes the half-pixel erosion of a pixel-centred
//! outline, which is what makes the shape the same at every preview scale.
//! A pass is the plain 3×3 mean (outside heights are 0) plus a sparse
//! correction on the boundary pixels, clamped at 0 — which only bites on
//! strips one pixel wide: they collapse to 0.
//!
//! Heights decay geometrically under the iteration; since only the shape
//! counts (the node divides every segment by its maximum), each segment is
//! rescaled to a maximum of 1 every [`RENORMALISE_EVERY`] passes, which
//! changes nothing but keeps small segments from underflowing `f32`.
//!
//! **Speed.** A pass is row-local (row `r` needs rows `r − 1..=r + 1` of the
//! previous pass, and its edges only mirror pixels of those rows), so on
//! large crops several passes stream through the rows together, each pass
//! keeping a ring of three rows, in bands of rows computed in parallel
//! ([`band`]); small crops, in cache anyway, run one pass at a time in a
//! padded layout, so that a pass is two vector loops over the whole crop
//! plus its boundary runs, not two per row ([`flat_pass`]: most small crops
//! are a few rows of a floor tile). Both are compiled for AVX2 and
//! AVX-512 too and picked at run time. Every variant does the same
//! operations in the same order on every pixel, so the result is the same
//! bit for bit whatever the split, the thread count or the vector width.

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use crate::node::NodeError;

/// Reports a fraction in [0, 1]; an `Err` (cancellation) stops the work.
pub type Progress<'a> = &'a (dyn Fn(f32) -> Result<(), NodeError> + Sync);

/// Passes between two rescalings of a segment to a maximum of 1.
pub const RENORMALISE_EVERY: usize = 32;

/// Literal passes at each level of [`smooth_fast`] after prolongation.
pub const FINE_ITERATIONS: usize = 24;

/// The fast method only coarsens while a segment's inscribed radius at the
/// coarser level stays at least this many pixels.
pub const MIN_COARSE_RADIUS: f32 = 8.0;

/// Below this many passes the fast method runs them literally.
const DIRECT_BELOW: usize = 2 * FINE_ITERATIONS;

/// Crops with fewer pixels run their passes on one thread.
const PAR_PIXELS: usize = 1 << 16;

/// One segment's bounding box: its heights, and per pixel the count of
/// window pixels outside the segment (`OUTSIDE` for pixels not in it).
#[derive(Clone, Debug)]
pub struct Crop {
    /// Width of the box.
    pub w: usize,
    /// Height of the box.
    pub h: usize,
    /// Heights, row-major; 0 outside the segment.
    pub z: Vec<f32>,
    /// Per pixel: [`OUTSIDE`], or the number (0–8) of its 3×3 neighbours outside the segment.
    pub outside: Vec<u8>,
    /// Runs of pixels with a neighbour outside, row by row (see [`Edge`]).
    edges: Vec<Edge>,
    /// Row `y`'s edges are `edges[edge_rows[y]..edge_rows[y + 1]]`.
    edge_rows: Vec<u32>,
}

/// A run of `len` adjacent pixels of a row, from column `x`, each with the
/// same 3×3 neighbours outside the segment: for each outside neighbour in
/// window order, the pixel whose height mirrors it across the crack
/// ([`SELF`], [`LEFT`], [`RIGHT`], [`UP`] or [`DOWN`] of it). A straight
/// stretch of outline is one run, whose correction is a vector loop.
#[derive(Clone, Copy, Debug)]
struct Edge {
    x: u32,
    len: u16,
    n: u8,
    mirrors: [u8; 8],
}

const SELF: u8 = 0;
const LEFT: u8 = 1;
const RIGHT: u8 = 2;
const UP: u8 = 3;
const DOWN: u8 = 4;
const PAD: u8 = 5;

/// Marks a pixel that does not belong to the crop's segment.
pub const OUTSIDE: u8 = 255;

impl Crop {
    /// A crop from a membership mask and initial heights.
    pub fn new(w: usize, h: usize, inside: &[bool], mut z: Vec<f32>) -> Self {
        let mut outside = vec![OUTSIDE; w * h];
        let rows: Vec<Vec<Edge>> = outside
            .par_chunks_mut(w.max(1))
            .zip(z.par_chunks_mut(w.max(1)))
            .enumerate()
            .with_min_len(64)
            .map(|(y, (orow, zrow))| crop_row(w, h, inside, y, orow, zrow))
            .collect();
        let mut edge_rows = Vec::with_capacity(h + 1);
        edge_rows.push(0u32);
        for r in &rows {
            edge_rows.push(edge_rows[edge_rows.len() - 1] + r.len() as u32);
        }
        Self {
            w,
            h,
            z,
            outside,
            edges: rows.concat(),
            edge_rows,
        }
    }

    #[cfg(test)]
    fn inside(&self) -> Vec<bool> {
        self.outside.iter().map(|&o| o != OUTSIDE).collect()
    }

    /// The largest height (0 for none).
    pub fn max(&self) -> f32 {
        max_of(&self.z)
    }
}

/// Divides by the maximum (when positive).
fn renormalise(z: &mut [f32]) {
    let m = max_of(z);
    if m > 0.0 && m.is_finite() {
        let inv = 1.0 / m;
        z.iter_mut().for_each(|v| *v *= inv);
    }
}

/// The maximum of non-negative values (0 for none), in sixteen lanes so it
/// vectorises (`f32::max` folded one by one does not). Order-independent.
pub fn max_of(values: &[f32]) -> f32 {
    max_with(values, values, |v, _| v)
}

/// The maximum of `f(a, b)` over pairs (non-negative; 0 for none), as [`max_of`].
#[inline(always)]
fn max_with(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    let mut lanes = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for ((l, &u), &v) in lanes.iter_mut().zip(x).zip(y) {
            let m = f(u, v);
            *l = if m > *l { m } else { *l };
        }
    }
    for ((l, &u), &v) in lanes.iter_mut().zip(ra).zip(rb) {
        let m = f(u, v);
        *l = if m > *l { m } else { *l };
    }
    lanes.iter().copied().fold(0.0, f32::max)
}

/// Row `y` of a crop: fills its outside counts (`orow`, initially all
/// [`OUTSIDE`]), zeroes the heights outside the segment (`zrow`) and returns
/// its boundary pixels with their mirrors. Interior pixels (all 3×3 inside)
/// are found by a vectorisable AND of three rows, then of three columns;
/// only the others take the slow path.
fn crop_row(
    w: usize,
    h: usize,
    inside: &[bool],
    y: usize,
    orow: &mut [u8],
    zrow: &mut [f32],
) -> Vec<Edge> {
    let at = |x: isize, y: isize| {
        x >= 0
            && y >= 0
            && (x as usize) < w
            && (y as usize) < h
            && inside[y as usize * w + x as usize]
    };
    let row = |yy: usize| &inside[yy * w..(yy + 1) * w];
    // Columns whose three rows are all inside (none at the crop's top or bottom).
    let vert: Vec<bool> = if y > 0 && y + 1 < h {
        row(y - 1)
            .iter()
            .zip(row(y))
            .zip(row(y + 1))
            .map(|((&a, &b), &c)| a & b & c)
            .collect()
    } else {
        vec![false; w]
    };
    // A vector pass first: outside pixels and interior ones (all 3×3 inside),
    // whose count is 0; `BOUNDARY` marks the rest, done one by one below.
    const BOUNDARY: u8 = OUTSIDE - 1;
    let mut interior = vec![false; w];
    if w > 2 {
        for (((d, &a), &b), &c) in interior[1..w - 1]
            .iter_mut()
            .zip(&vert[..w - 2])
            .zip(&vert[1..w - 1])
            .zip(&vert[2..])
        {
            *d = a & b & c;
        }
    }
    for ((o, &i), &interior) in orow.iter_mut().zip(row(y)).zip(&interior) {
        *o = if !i {
            OUTSIDE
        } else if interior {
            0
        } else {
            BOUNDARY
        };
    }
    for (z, &i) in zrow.iter_mut().zip(row(y)) {
        *z = if i { *z } else { 0.0 };
    }
    let mut boundary: Vec<Edge> = Vec::new();
    let mut x = 0;
    while x < w {
        // Most pixels are not boundary pixels: skip them 32 at a time.
        if x + 32 <= w
            && orow[x..x + 32]
                .iter()
                .fold(0u8, |a, &o| a | u8::from(o == BOUNDARY))
                == 0
        {
            x += 32;
            continue;
        }
        let o = &mut orow[x];
        if *o != BOUNDARY {
            x += 1;
            continue;
        }
        let (xi, yi) = (x as isize, y as isize);
        let mut c = 0u8;
        let mut mirrors = [PAD; 8];
        for dy in -1..=1isize {
            for dx in -1..=1isize {
                if at(xi + dx, yi + dy) {
                    continue;
                }
                // Reflect across the crack that separates p from q: a
                // diagonal q mirrors onto the axis neighbour that is inside
                // when the other one is outside; otherwise onto p.
                let mirror = if dx != 0 && dy != 0 {
                    match (at(xi + dx, yi), at(xi, yi + dy)) {
                        (false, true) if dy < 0 => UP,
                        (false, true) => DOWN,
                        (true, false) if dx < 0 => LEFT,
                        (true, false) => RIGHT,
                        _ => SELF,
                    }
                } else {
                    SELF
                };
                mirrors[c as usize] = mirror;
                c += 1;
            }
        }
        *o = c;
        match boundary.last_mut() {
            Some(e)
                if e.x as usize + usize::from(e.len) == x
                    && e.n == c
                    && e.mirrors == mirrors
                    && e.len < u16::MAX =>
            {
                e.len += 1;
            }
            _ => boundary.push(Edge {
                x: x as u32,
                len: 1,
                n: c,
                mirrors,
            }),
        }
        x += 1;
    }
    boundary
}

/// One row of a pass: `out` from the rows above, at and below it
/// (`rows`; zeros beyond the crop), the row's outside counts and its edges.
/// `vs`: scratch of at least `w + 2`.
#[inline(always)]
fn pass_row(
    rows: [&[f32]; 3],
    (x0, x1): (usize, usize),
    outside: &[u8],
    edges: &[Edge],
    vs: &mut [f32],
    out: &mut [f32],
) {
    let [up, mid, down] = rows;
    let w = mid.len();
    if x0 >= x1 {
        return;
    }
    // vs[1 + x]: the column sum at x, for x in x0 − 1..=x1 (0 beyond the crop).
    let (lo, hi) = (x0.saturating_sub(1), (x1 + 1).min(w));
    let vs = &mut vs[..w + 2];
    vs[lo] = 0.0;
    vs[hi + 1] = 0.0;
    for (((v, &m), &u), &d) in vs[lo + 1..hi + 1]
        .iter_mut()
        .zip(&mid[lo..hi])
        .zip(&up[lo..hi])
        .zip(&down[lo..hi])
    {
        *v = (m + u) + d;
    }
    let n = x1 - x0;
    let (left, centre, right) = (
        &vs[x0..x0 + n],
        &vs[x0 + 1..x0 + 1 + n],
        &vs[x0 + 2..x0 + 2 + n],
    );
    for ((((d, &l), &m), &r), &o) in out[x0..x1]
        .iter_mut()
        .zip(left)
        .zip(centre)
        .zip(right)
        .zip(&outside[x0..x1])
    {
        let mean = (l + m + r) * (1.0 / 9.0);
        *d = if o == OUTSIDE { 0.0 } else { mean };
    }
    correct_edges([up, mid, down], edges, vs, out);
}

/// Subtracts from `out` (a row of means that counted outside neighbours as
/// 0) the heights those neighbours mirror, over `9`: the rest of a boundary
/// pixel's mean. `rows` as in [`pass_row`]; `vs` is scratch of at least `w`.
#[inline(always)]
fn correct_edges(rows: [&[f32]; 3], edges: &[Edge], vs: &mut [f32], out: &mut [f32]) {
    let [up, mid, down] = rows;
    // Outside neighbours counted 0 above; they are the mirrored heights, negated.
    // Heights are never negative, so the padding zeros change no sum.
    for e in edges {
        let (x, len) = (e.x as usize, usize::from(e.len));
        if len < RUN_VECTOR {
            for x in x..x + len {
                let left = if x > 0 { mid[x - 1] } else { 0.0 };
                let right = mid.get(x + 1).copied().unwrap_or(0.0);
                let v = [mid[x], left, right, up[x], down[x], 0.0];
                let mut ghosts = v[usize::from(e.mirrors[0])];
                for &m in &e.mirrors[1..usize::from(e.n)] {
                    ghosts += v[usize::from(m)];
                }
                let d = &mut out[x];
                *d = (*d - ghosts * (1.0 / 9.0)).max(0.0);
            }
            continue;
        }
        correct_run(rows, e, vs, out);
    }
}

/// [`correct_edges`] of one run of at least [`RUN_VECTOR`] pixels: the same
/// sums in the same order, a mirror at a time over the run (`vs` is
/// scratch). A run's mirrors are the same for all its pixels, so LEFT
/// never occurs at column 0 nor RIGHT at the last.
#[inline(always)]
fn correct_run(rows: [&[f32]; 3], e: &Edge, vs: &mut [f32], out: &mut [f32]) {
    let [up, mid, down] = rows;
    let (x, len) = (e.x as usize, usize::from(e.len));
    let src = |m: u8| -> &[f32] {
        match m {
            LEFT => &mid[x - 1..x - 1 + len],
            RIGHT => &mid[x + 1..x + 1 + len],
            UP => &up[x..x + len],
            DOWN => &down[x..x + len],
            _ => &mid[x..x + len],
        }
    };
    let ghosts = &mut vs[..len];
    ghosts.copy_from_slice(src(e.mirrors[0]));
    for &m in &e.mirrors[1..usize::from(e.n)] {
        for (g, &v) in ghosts.iter_mut().zip(src(m)) {
            *g += v;
        }
    }
    for (d, &g) in out[x..x + len].iter_mut().zip(ghosts.iter()) {
        *d = (*d - g * (1.0 / 9.0)).max(0.0);
    }
}

/// Runs of edges at least this long take the vector loop of [`pass_row`].
const RUN_VECTOR: usize = 4;

/// Scratch of one band of [`passes`]: per intermediate level three rows
/// (a ring), the row sums, and a row of zeros.
#[derive(Default)]
struct Scratch {
    ring: Vec<f32>,
    vs: Vec<f32>,
    zeros: Vec<f32>,
}

/// `k` passes of the rows `y0..y0 + dst.len()/w` of the crop, from `src`
/// into `dst`. The rows stream through the passes (row `r` of pass `j`
/// as soon as rows `r − 1..=r + 1` of pass `j − 1` exist), each pass
/// keeping three rows in a ring, so the data stay in cache for all `k`.
/// A band also computes the `k − j` rows on either side of it that pass `j`
/// needs, exactly as its neighbour does, so the bands are independent and
/// the result does not depend on how the rows are split. Compiled for AVX2
/// and AVX-512 too and dispatched at run time: only the vector width
/// changes, not the operations, so the results are bit-identical.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn band(crop: &Crop, src: &[f32], k: usize, y0: usize, dst: &mut [f32], s: &mut Scratch) {
    let (w, h) = (crop.w, crop.h);
    let y1 = y0 + dst.len() / w;
    s.ring.resize(3 * w * (k - 1), 0.0);
    s.vs.resize(w + 2, 0.0);
    s.zeros.resize(w, 0.0);
    let Scratch { ring, vs, zeros } = s;
    let lo = |j: usize| y0.saturating_sub(k - j);
    let hi = |j: usize| h.min(y1 + k - j);
    let edges = |r: usize| &crop.edges[crop.edge_rows[r] as usize..crop.edge_rows[r + 1] as usize];
    for t in lo(1) + 1..y1 + k {
        for j in 1..=k {
            let Some(r) = t.checked_sub(j).filter(|r| (lo(j)..hi(j)).contains(r)) else {
                continue;
            };
            let (below, level) = ring.split_at_mut(3 * w * (j - 1));
            // Rows of the previous pass: `src` itself, or that pass's ring.
            let prev = |rr: usize| -> &[f32] {
                if j == 1 {
                    &src[rr * w..(rr + 1) * w]
                } else {
                    let b = 3 * w * (j - 2) + (rr % 3) * w;
                    &below[b..b + w]
                }
            };
            let up = if r > 0 { prev(r - 1) } else { &zeros[..] };
            let down = if r + 1 < h { prev(r + 1) } else { &zeros[..] };
            let rows = [up, prev(r), down];
            let outside = &crop.outside[r * w..(r + 1) * w];
            let out = if j == k {
                &mut dst[(r - y0) * w..(r - y0 + 1) * w]
            } else {
                &mut level[(r % 3) * w..(r % 3 + 1) * w]
            };
            pass_row(rows, (0, w), outside, edges(r), vs, out);
        }
    }
}

/// Rows per band of [`passes`] on large crops. Each band recomputes
/// `k(k − 1)` row-passes of its neighbours' margins for `k` fused passes:
/// 23 % on top of 64 rows × 16 passes, 12 % on top of 128.
const BAND_ROWS: usize = 128;

/// Passes fused per sweep: as many as keep the rings within ~256 KiB.
fn fused(w: usize) -> usize {
    (1 + (1 << 17) / (3 * w.max(1))).clamp(2, 16)
}

/// A small crop in a padded layout, for [`flat_pass`]: each row followed by
/// one zero column (which is also the next row's left neighbour), a zero
/// row above and below and one zero at either end, so that a pass over the
/// whole crop is one pair of vector loops instead of a pair per row.
/// Pixel `(x, y)` is at `s + 1 + y·s + x` with `s = w + 1`.
struct Flat {
    /// The crop's size.
    w: usize,
    h: usize,
    /// The row stride, `w + 1`.
    s: usize,
    /// [`Crop::outside`] in this layout ([`OUTSIDE`] on the padding).
    outside: Vec<u8>,
    /// The runs of at least [`RUN_VECTOR`] pixels, with their rows.
    runs: Vec<(u32, Edge)>,
    /// The pixels of the shorter runs one by one: index in this layout,
    /// mirror count and mirrors as offsets in this layout, window order.
    pixels: Vec<(u32, u8, [i32; 8])>,
}

impl Flat {
    fn new(crop: &Crop) -> Self {
        let s = crop.w + 1;
        let mut flat = Self {
            w: crop.w,
            h: crop.h,
            s,
            outside: Vec::new(),
            runs: Vec::new(),
            pixels: Vec::new(),
        };
        flat.outside = vec![OUTSIDE; flat.len()];
        for (y, row) in crop.outside.chunks_exact(crop.w).enumerate() {
            let at = flat.at(0, y);
            flat.outside[at..at + crop.w].copy_from_slice(row);
        }
        // A mirror's offset: the padding holds the zeros that `pass_row`
        // takes beyond the crop.
        let si = s as i32;
        let offset = |m: u8| [0, -1, 1, -si, si, 0][usize::from(m)];
        for y in 0..crop.h {
            for e in &crop.edges[crop.edge_rows[y] as usize..crop.edge_rows[y + 1] as usize] {
                if usize::from(e.len) >= RUN_VECTOR {
                    flat.runs.push((y as u32, *e));
                    continue;
                }
                let offsets = e.mirrors.map(offset);
                for x in e.x as usize..e.x as usize + usize::from(e.len) {
                    flat.pixels.push((flat.at(x, y) as u32, e.n, offsets));
                }
            }
        }
        flat
    }

    fn len(&self) -> usize {
        (self.h + 2) * self.s + 2
    }

    fn at(&self, x: usize, y: usize) -> usize {
        self.s + 1 + y * self.s + x
    }

    /// `z` (row-major, `w` wide) in this layout.
    fn pad(&self, z: &[f32]) -> Vec<f32> {
        let w = self.w;
        let mut out = vec![0f32; self.len()];
        for (y, row) in z.chunks_exact(w).enumerate() {
            let at = self.at(0, y);
            out[at..at + w].copy_from_slice(row);
        }
        out
    }

    /// The inverse of [`Flat::pad`].
    fn unpad(&self, padded: &[f32], z: &mut [f32]) {
        let w = self.w;
        for (y, row) in z.chunks_exact_mut(w).enumerate() {
            let at = self.at(0, y);
            row.copy_from_slice(&padded[at..at + w]);
        }
    }
}

/// One pass of a small crop (in cache anyway) from `src` into `dst`, both in
/// `flat`'s layout: the sums of [`pass_row`] in the same order, so the same
/// bits, with the column sums and means of all rows in one loop each.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn flat_pass(flat: &Flat, src: &[f32], dst: &mut [f32], vs: &mut Vec<f32>) {
    let (w, h, s) = (flat.w, flat.h, flat.s);
    let (first, n) = (flat.at(0, 0), h * s);
    // vs[j]: the column sum at `first − 1 + j` (0 on the padding columns).
    vs.resize(n + 2, 0.0);
    let lo = first - 1;
    for (((v, &m), &u), &d) in vs
        .iter_mut()
        .zip(&src[lo..])
        .zip(&src[lo - s..])
        .zip(&src[lo + s..])
    {
        *v = (m + u) + d;
    }
    for ((((d, &l), &m), &r), &o) in dst[first..first + n]
        .iter_mut()
        .zip(&vs[..])
        .zip(&vs[1..])
        .zip(&vs[2..])
        .zip(&flat.outside[first..first + n])
    {
        let mean = (l + m + r) * (1.0 / 9.0);
        *d = if o == OUTSIDE { 0.0 } else { mean };
    }
    // The boundary corrections of `correct_edges`, the same sums in the
    // same order: the long runs a vector at a time, the rest one by one.
    for (y, e) in &flat.runs {
        let at = flat.at(0, *y as usize);
        let rows = [
            &src[at - s..at - s + w],
            &src[at..at + w],
            &src[at + s..at + s + w],
        ];
        correct_run(rows, e, vs, &mut dst[at..at + w]);
    }
    for &(p, n, offsets) in &flat.pixels {
        let p = p as usize;
        let at = |k: usize| src[p.wrapping_add_signed(offsets[k] as isize)];
        let mut ghosts = at(0);
        for k in 1..usize::from(n) {
            ghosts += at(k);
        }
        let d = &mut dst[p];
        *d = (*d - ghosts * (1.0 / 9.0)).max(0.0);
    }
}

/// Crops with fewer pixels run one pass at a time ([`flat_pass`]).
const SMALL_PIXELS: usize = 1 << 15;

/// `k` passes from `src` into `dst`, in parallel bands on large crops.
fn passes(crop: &Crop, src: &[f32], k: usize, dst: &mut [f32]) {
    let w = crop.w;
    if crop.w * crop.h >= PAR_PIXELS {
        let rows = BAND_ROWS.max(4 * k);
        dst.par_chunks_mut(rows * w)
            .enumerate()
            .for_each_init(Scratch::default, |s, (b, d)| {
                band(crop, src, k, b * rows, d, s);
            });
    } else {
        band(crop, src, k, 0, dst, &mut Scratch::default());
    }
}

/// Counts pixel-passes done, for progress reports across parallel segments.
pub struct Meter<'a> {
    done: AtomicU64,
    total: f64,
    progress: Progress<'a>,
}

impl<'a> Meter<'a> {
    /// A meter expecting `total` pixel-passes.
    pub fn new(total: f64, progress: Progress<'a>) -> Self {
        Self {
            done: AtomicU64::new(0),
            total: total.max(1.0),
            progress,
        }
    }

    fn add(&self, pixel_passes: u64) -> Result<(), NodeError> {
        let d = self.done.fetch_add(pixel_passes, Ordering::Relaxed) + pixel_passes;
        (self.progress)((d as f64 / self.total).min(1.0) as f32)
    }
}

/// `n` literal passes on `crop`, rescaling every [`RENORMALISE_EVERY`].
/// With `converge`, stops once a rescaled state differs from the one
/// [`RENORMALISE_EVERY`] passes earlier by at most `converge` anywhere.
pub fn smooth_literal(
    crop: &mut Crop,
    n: usize,
    converge: Option<f32>,
    meter: &Meter<'_>,
) -> Result<(), NodeError> {
    if n == 0 || crop.z.is_empty() {
        return Ok(());
    }
    let area = (crop.w * crop.h) as u64;
    if crop.w * crop.h < SMALL_PIXELS {
        // One pass at a time over the padded layout.
        let flat = Flat::new(crop);
        let mut z = flat.pad(&crop.z);
        let mut buf = z.clone();
        let mut vs = Vec::new();
        iterate(&mut z, n, converge, area, meter, |z, _| {
            flat_pass(&flat, z, &mut buf, &mut vs);
            std::mem::swap(z, &mut buf);
            1
        })?;
        flat.unpad(&z, &mut crop.z);
    } else {
        let mut z = std::mem::take(&mut crop.z);
        let mut buf = z.clone();
        iterate(&mut z, n, converge, area, meter, |z, k| {
            let k = fused(crop.w).min(k);
            passes(crop, z, k, &mut buf);
            std::mem::swap(z, &mut buf);
            k
        })?;
        crop.z = z;
    }
    Ok(())
}

/// The loop of [`smooth_literal`] over the heights `z` (in whichever layout
/// `run` passes over; zero wherever they are not the segment's): `run(z, k)`
/// runs up to `k` passes in place and returns how many it ran.
fn iterate(
    z: &mut Vec<f32>,
    n: usize,
    converge: Option<f32>,
    area: u64,
    meter: &Meter<'_>,
    mut run: impl FnMut(&mut Vec<f32>, usize) -> usize,
) -> Result<(), NodeError> {
    renormalise(z);
    let mut last = converge.map(|_| z.clone());
    let mut i = 0;
    while i < n {
        let step = RENORMALISE_EVERY.min(n - i);
        let mut done = 0;
        while done < step {
            done += run(z, step - done);
        }
        i += step;
        renormalise(z);
        meter.add(area * step as u64)?;
        if let (Some(tol), Some(prev)) = (converge, last.as_mut()) {
            let change = max_with(prev, z, |a, b| (a - b).abs());
            if change <= tol {
                // Converged over an even number of passes, but a segment
                // two pixels thick is bipartite (each row is computed from
                // the other only), so its heights alternate between two
                // shapes pass by pass: land on the parity of `n`.
                if (n - i) % 2 == 1 {
                    run(z, 1);
                    renormalise(z);
                }
                meter.add(area * (n - i) as u64)?;
                break;
            }
            prev.copy_from_slice(z);
        }
    }
    Ok(())
}

/// Half resolution: a coarse pixel belongs to the segment when most of its
/// fine pixels do (ties: on a checkerboard of coarse pixels, so a boundary
/// through the middle of a row of blocks is neither eroded nor dilated on
/// average); it holds the mean height of its fine pixels in the segment
/// (with `HEIGHTS`; without, 0, for a caller that sets its own).
fn restrict<const HEIGHTS: bool>(crop: &Crop) -> Crop {
    let (w, h) = (crop.w, crop.h);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut inside = vec![false; cw * ch];
    let mut z = vec![0f32; cw * ch];
    inside
        .par_chunks_mut(cw)
        .zip(z.par_chunks_mut(cw))
        .enumerate()
        .with_min_len(32)
        .for_each(|(cy, (irow, zrow))| {
            // Blocks wholly in the crop: the same sums with the pixels
            // outside the segment added as +0 (which changes no sum that
            // starts at +0 and adds non-negative heights).
            let full = if 2 * cy + 1 < h { w / 2 } else { 0 };
            let (r0, r1) = (2 * cy * w, (2 * cy + 1) * w);
            let pairs = |r: usize| crop.outside[r..r + 2 * full].chunks_exact(2);
            let zpairs = |r: usize| crop.z[r..r + 2 * full].chunks_exact(2);
            let blocks = (pairs(r0).zip(pairs(r1))).zip(zpairs(r0).zip(zpairs(r1)));
            for (cx, ((ir, zr), ((o0, o1), (z0, z1)))) in irow[..full]
                .iter_mut()
                .zip(&mut zrow[..full])
                .zip(blocks)
                .enumerate()
            {
                let (mut n_in, mut sum) = (0u32, 0f32);
                for (o, z) in [
                    (o0[0], z0[0]),
                    (o0[1], z0[1]),
                    (o1[0], z1[0]),
                    (o1[1], z1[1]),
                ] {
                    let inside = o != OUTSIDE;
                    n_in += u32::from(inside);
                    sum += if inside { z } else { 0.0 };
                }
                let keep = block_kept(n_in, cx, cy);
                *ir = keep;
                if HEIGHTS {
                    *zr = if keep { sum / n_in as f32 } else { 0.0 };
                }
            }
            for cx in full..cw {
                let (mut n_in, mut sum) = (0u32, 0f32);
                for y in 2 * cy..(2 * cy + 2).min(h) {
                    for x in 2 * cx..(2 * cx + 2).min(w) {
                        if crop.outside[y * w + x] != OUTSIDE {
                            n_in += 1;
                            sum += crop.z[y * w + x];
                        }
                    }
                }
                // Blocks cut by the crop edge count their missing pixels as outside.
                if block_kept(n_in, cx, cy) {
                    irow[cx] = true;
                    if HEIGHTS {
                        zrow[cx] = sum / n_in as f32;
                    }
                }
            }
        });
    Crop::new(cw, ch, &inside, z)
}

/// Whether coarse pixel `(cx, cy)`, with `n_in` of its fine pixels in the
/// segment, is in it: most are, or half are on the checkerboard's even squares.
#[inline(always)]
fn block_kept(n_in: u32, cx: usize, cy: usize) -> bool {
    n_in > 2 || (n_in == 2 && (cx + cy).is_multiple_of(2))
}

/// Bilinear interpolation of `coarse` at the fine pixel centres of `fine`,
/// using only coarse pixels in the segment (weights renormalised; 0 when none).
///
/// Where all four taps are in the segment the weights sum to exactly 1, so a
/// row's values come from a vector loop over its coarse columns (the same
/// products and sums, in the same order); only pixels with a tap outside
/// take the renormalised sum one by one.
fn prolong(coarse: &Crop, fine: &mut Crop) {
    let (w, cw, ch) = (fine.w, coarse.w, coarse.h);
    // Fine index i sits at coarse coordinate (i + 0.5)/2 − 0.5.
    let taps = |i: usize, n: usize| -> [(usize, f32); 2] {
        let c = i / 2;
        if i.is_multiple_of(2) {
            [(c.saturating_sub(1), 0.25), (c.min(n - 1), 0.75)]
        } else {
            [(c.min(n - 1), 0.75), ((c + 1).min(n - 1), 0.25)]
        }
    };
    let (cz, co) = (&coarse.z, &coarse.outside);
    let one_by_one = |x: usize, ty: &[(usize, f32); 2]| -> f32 {
        let tx = taps(x, cw);
        let (mut acc, mut wsum) = (0f32, 0f32);
        for &(cy, wy) in ty {
            for &(cx, wx) in &tx {
                let j = cy * cw + cx;
                if co[j] != OUTSIDE {
                    acc += wy * wx * cz[j];
                    wsum += wy * wx;
                }
            }
        }
        if wsum > 0.0 { acc / wsum } else { 0.0 }
    };
    // Per task: the two coarse rows padded by their edge values (column c − 1
    // of the padded row is p[c]), their membership, and the even and odd
    // fine columns' values.
    let scratch = || {
        (
            vec![0f32; 2 * (cw + 2)],
            vec![false; 2 * (cw + 2)],
            vec![0f32; 2 * cw],
            vec![false; cw + 1],
        )
    };
    fine.z
        .par_chunks_mut(w)
        .zip(fine.outside.par_chunks(w))
        .enumerate()
        .with_min_len(32)
        .for_each_init(scratch, |(p, inn, v, q), (y, (zrow, orow))| {
            let ty = taps(y, ch);
            for (k, &(cy, _)) in ty.iter().enumerate() {
                let (row, orow) = (&cz[cy * cw..(cy + 1) * cw], &co[cy * cw..(cy + 1) * cw]);
                let (pk, ik) = (
                    &mut p[k * (cw + 2)..(k + 1) * (cw + 2)],
                    &mut inn[k * (cw + 2)..(k + 1) * (cw + 2)],
                );
                pk[1..=cw].copy_from_slice(row);
                (pk[0], pk[cw + 1]) = (row[0], row[cw - 1]);
                for (i, &o) in ik[1..=cw].iter_mut().zip(orow) {
                    *i = o != OUTSIDE;
                }
                (ik[0], ik[cw + 1]) = (ik[1], ik[cw]);
            }
            let (p0, p1) = p.split_at(cw + 2);
            let (wy0, wy1) = (ty[0].1, ty[1].1);
            let (a0, a1, b0, b1) = (wy0 * 0.25, wy0 * 0.75, wy1 * 0.25, wy1 * 0.75);
            let (ev, od) = v.split_at_mut(cw);
            for (c, (e, o)) in ev.iter_mut().zip(od.iter_mut()).enumerate() {
                *e = (((0.0 + a0 * p0[c]) + a1 * p0[c + 1]) + b0 * p1[c]) + b1 * p1[c + 1];
                *o = (((0.0 + a1 * p0[c + 1]) + a0 * p0[c + 2]) + b1 * p1[c + 1]) + b0 * p1[c + 2];
            }
            // q[j]: the four taps of padded columns j, j + 1 all in the
            // segment, which is fine column x's test for j = (x + 1) / 2.
            let (i0, i1) = inn.split_at(cw + 2);
            for (j, qj) in q.iter_mut().enumerate() {
                *qj = i0[j] & i0[j + 1] & i1[j] & i1[j + 1];
            }
            // Every pixel in the segment from the vector values first ...
            for ((zp, op), (&e, &o)) in zrow
                .chunks_mut(2)
                .zip(orow.chunks(2))
                .zip(ev.iter().zip(od.iter()))
            {
                for ((z, &out), v) in zp.iter_mut().zip(op).zip([e, o]) {
                    *z = if out == OUTSIDE { *z } else { v };
                }
            }
            // ... then those with a tap outside, one by one.
            for (j, _) in q.iter().enumerate().filter(|(_, q)| !**q) {
                for x in [(2 * j).wrapping_sub(1), 2 * j] {
                    if x < w && orow[x] != OUTSIDE {
                        zrow[x] = one_by_one(x, &ty);
                    }
                }
            }
        });
}

/// Expected pixel-passes of [`smooth_fast`] on a crop, for progress.
pub fn fast_cost(w: usize, h: usize, n: usize, radius: f32) -> f64 {
    let area = (w * h) as f64;
    if n < DIRECT_BELOW || radius < 2.0 * MIN_COARSE_RADIUS {
        return area * n as f64;
    }
    let coarse_n = (n - FINE_ITERATIONS) / 4;
    area * (n - 4 * coarse_n) as f64
        + fast_cost(w.div_ceil(2), h.div_ceil(2), coarse_n, radius / 2.0)
}

/// The equivalent of `n` literal passes, coarse to fine, on the segment
/// `inside` of a `w × h` crop, from its distances to the crack.
///
/// While the segment's inscribed radius (in each level's pixels) stays at
/// least [`MIN_COARSE_RADIUS`] at the next coarser level and `n` is at least
/// twice [`FINE_ITERATIONS`]: restrict to half resolution ([`restrict`]),
/// where one pass spreads as far as four fine ones, run `(n − FINE)/4`
/// passes there by this same method, interpolate back ([`prolong`]), and run
/// the remaining `FINE_ITERATIONS` (+ rounding) passes literally so the
/// boundary layer settles on the true outline. The first coarse level starts
/// from the distances to the fine outline taken at its pixels' centres
/// (`edt::block_crack_distance`), so a segment that coarsens never needs its
/// full-resolution distance transform (the prolongation replaces the fine
/// heights); deeper levels start from the mean of the level above. At the
/// coarsest level the passes run literally, stopping early once 32 more
/// passes change no height by more than 1e-6 of the maximum. A segment too
/// small to coarsen runs literally (with that early stop) at full
/// resolution. Cost: about `1.4·FINE_ITERATIONS` full-resolution passes
/// however large `n` is (for segments large enough to coarsen). Tolerance,
/// after per-segment normalisation, against the literal iteration: at most
/// 0.05 anywhere and 0.003 on average. Tested (`inflate::tests`) on several
/// scenes from 150 px to 1 MP and `n` from 60 to 4 000, observed up to 0.026
/// and 0.003; measured on the peer scene at 2736×1824 (`n` 1622: 0.044,
/// 0.0016) and at 20 MP with the default smoothing (`n` 6488: 0.049,
/// 0.0016). The worst pixels are in narrow segments whose coarsest level is
/// 8–12 px in radius, where the coarse outline cannot follow the fine one to
/// the pixel.
pub fn smooth_fast(
    w: usize,
    h: usize,
    inside: &[bool],
    n: usize,
    meter: &Meter<'_>,
) -> Result<Crop, NodeError> {
    let mut crop = Crop::new(w, h, inside, vec![0.0; w * h]);
    // A box less than 4·MIN_COARSE_RADIUS across holds no radius that coarsens.
    if n >= DIRECT_BELOW && w.min(h) as f32 >= 4.0 * MIN_COARSE_RADIUS {
        // The fine heights are not known yet (and not needed): the coarse
        // ones are the block distances.
        let mut coarse = restrict::<false>(&crop);
        let blocks = super::edt::block_crack_distance(w, h, inside);
        for ((z, &d), &o) in coarse.z.iter_mut().zip(&blocks).zip(&coarse.outside) {
            *z = if o == OUTSIDE { 0.0 } else { d };
        }
        let radius = max_of(&coarse.z);
        if radius >= 2.0 * MIN_COARSE_RADIUS {
            let coarse_n = (n - FINE_ITERATIONS) / 4;
            smooth_level(&mut coarse, coarse_n, radius / 2.0, meter)?;
            prolong(&coarse, &mut crop);
            smooth_literal(&mut crop, n - 4 * coarse_n, None, meter)?;
            return Ok(crop);
        }
    }
    // The crop's heights at full resolution (0 outside, as `Crop::new` leaves them).
    let (z, radius) = super::edt::crack_distance(w, h, inside);
    crop.z = z;
    smooth_level(&mut crop, n, radius, meter)?;
    Ok(crop)
}

/// One level of [`smooth_fast`].
fn smooth_level(
    crop: &mut Crop,
    n: usize,
    radius: f32,
    meter: &Meter<'_>,
) -> Result<(), NodeError> {
    if n < DIRECT_BELOW || radius < 2.0 * MIN_COARSE_RADIUS {
        return smooth_literal(crop, n, Some(1e-6), meter);
    }
    let coarse_n = (n - FINE_ITERATIONS) / 4;
    let fine_n = n - 4 * coarse_n;
    let mut coarse = restrict::<true>(crop);
    smooth_level(&mut coarse, coarse_n, radius / 2.0, meter)?;
    prolong(&coarse, crop);
    smooth_literal(crop, fine_n, None, meter)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One pass of a crop from `crop.z` into `dst`, row by row over each row's
    /// span: the reference [`flat_pass`] and [`passes`] are tested against.
    fn single(crop: &Crop, dst: &mut [f32], s: &mut Scratch) {
        let (w, h) = (crop.w, crop.h);
        s.vs.resize(w + 2, 0.0);
        s.zeros.resize(w, 0.0);
        let src = &crop.z;
        for (r, out) in dst.chunks_exact_mut(w).enumerate() {
            let up = if r > 0 {
                &src[(r - 1) * w..r * w]
            } else {
                &s.zeros[..]
            };
            let down = if r + 1 < h {
                &src[(r + 1) * w..(r + 2) * w]
            } else {
                &s.zeros[..]
            };
            let edges = &crop.edges[crop.edge_rows[r] as usize..crop.edge_rows[r + 1] as usize];
            let rows = [up, &src[r * w..(r + 1) * w], down];
            // The columns from the row's first to past its last pixel in the segment.
            let orow = &crop.outside[r * w..(r + 1) * w];
            let x0 = orow.iter().position(|&o| o != OUTSIDE).unwrap_or(0);
            let x1 = orow
                .iter()
                .rposition(|&o| o != OUTSIDE)
                .map_or(0, |x| x + 1)
                .max(x0);
            pass_row(rows, (x0, x1), orow, edges, &mut s.vs, out);
        }
    }

    #[test]
    fn fused_banded_passes_equal_single_passes_bit_for_bit() {
        // Large enough for parallel bands; a wavy outline with holes.
        let (w, h) = (300, 260);
        let inside: Vec<bool> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let r = (x - 150.0).hypot(y - 130.0);
                r < 120.0 + 8.0 * (x * 0.1).sin() && (x - 100.0).hypot(y - 100.0) > 9.0
            })
            .collect();
        let z: Vec<f32> = (0..w * h).map(|i| 1.0 + (i % 37) as f32 * 0.1).collect();
        let crop = Crop::new(w, h, &inside, z);
        assert!(w * h >= PAR_PIXELS);
        for k in [1, 2, 5, 16] {
            let mut want = crop.clone();
            let mut buf = want.z.clone();
            for _ in 0..k {
                single(&want, &mut buf, &mut Scratch::default());
                std::mem::swap(&mut want.z, &mut buf);
            }
            let mut got = vec![0f32; w * h];
            passes(&crop, &crop.z, k, &mut got);
            assert!(
                got.iter()
                    .zip(&want.z)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{k} passes"
            );
        }
    }

    #[test]
    fn padded_passes_equal_row_by_row_passes_bit_for_bit() {
        // Odd and even widths, the segment cut by every crop edge, holes,
        // a one-row crop and a one-column crop ...
        let mut crops = vec![
            wavy_crop(61, 47),
            wavy_crop(64, 40),
            Crop::new(9, 1, &[true; 9], vec![1.0; 9]),
            Crop::new(1, 7, &[true; 7], (0..7).map(|i| i as f32).collect()),
        ];
        // ... and random masks of random sizes, whose isolated pixels, gaps
        // and diagonal contacts give every mirror configuration.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = |m: u64| {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (seed >> 33) % m
        };
        for _ in 0..40 {
            let (w, h) = (1 + next(40) as usize, 1 + next(40) as usize);
            let inside: Vec<bool> = (0..w * h).map(|_| next(10) < 7).collect();
            let z = (0..w * h).map(|_| 0.1 + next(1000) as f32 * 1e-3).collect();
            crops.push(Crop::new(w, h, &inside, z));
        }
        for crop in crops {
            let (w, h) = (crop.w, crop.h);
            let flat = Flat::new(&crop);
            let (mut want, mut buf) = (crop.clone(), crop.z.clone());
            let mut z = flat.pad(&crop.z);
            let (mut zbuf, mut vs) = (z.clone(), Vec::new());
            for pass in 0..5 {
                single(&want, &mut buf, &mut Scratch::default());
                std::mem::swap(&mut want.z, &mut buf);
                flat_pass(&flat, &z, &mut zbuf, &mut vs);
                std::mem::swap(&mut z, &mut zbuf);
                let mut got = vec![f32::NAN; w * h];
                flat.unpad(&z, &mut got);
                assert!(
                    got.iter()
                        .zip(&want.z)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{w}×{h}, pass {pass}"
                );
                // The padding stays zero, as the next pass needs.
                let mut pixel = vec![false; z.len()];
                for y in 0..h {
                    for x in 0..w {
                        pixel[flat.at(x, y)] = true;
                    }
                }
                assert!(
                    z.iter().zip(&pixel).all(|(&v, &p)| p || v == 0.0),
                    "{w}×{h}, pass {pass}: padding"
                );
            }
        }
    }

    #[test]
    fn runs_of_edges_give_the_bits_of_one_edge_at_a_time() {
        // Straight and staircase outlines (long runs, short runs), a hole, the crop edge.
        let (w, h) = (120, 90);
        let inside: Vec<bool> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let band = y > 5 && y < 80 && x + y / 3 > 10 && x < 110;
                let hole = (x as f64 - 60.0).hypot(y as f64 - 40.0) < 12.0;
                (band && !hole) || (y < 3 && x > 40)
            })
            .collect();
        let z: Vec<f32> = (0..w * h).map(|i| 1.0 + (i % 29) as f32 * 0.05).collect();
        let runs = Crop::new(w, h, &inside, z);
        assert!(runs.edges.iter().any(|e| usize::from(e.len) >= RUN_VECTOR));
        let mut single_edges = runs.clone();
        single_edges.edges.clear();
        single_edges.edge_rows = vec![0];
        for r in 0..h {
            let row = &runs.edges[runs.edge_rows[r] as usize..runs.edge_rows[r + 1] as usize];
            for e in row {
                for x in e.x..e.x + u32::from(e.len) {
                    single_edges.edges.push(Edge { x, len: 1, ..*e });
                }
            }
            single_edges.edge_rows.push(single_edges.edges.len() as u32);
        }
        let (mut a, mut b) = (vec![0f32; w * h], vec![0f32; w * h]);
        single(&runs, &mut a, &mut Scratch::default());
        single(&single_edges, &mut b, &mut Scratch::default());
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a.iter().any(|&v| v > 0.0));
    }

    /// A wavy segment with a hole, cut by the crop's edges, and heights
    /// that vary from pixel to pixel.
    fn wavy_crop(w: usize, h: usize) -> Crop {
        let inside: Vec<bool> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let r = (x - 0.45 * w as f64).hypot(y - 0.5 * h as f64);
                r < 0.5 * w as f64 + 4.0 * (x * 0.3).sin()
                    && (x - 0.3 * w as f64).hypot(y - 0.4 * h as f64) > 5.0
            })
            .collect();
        let z = (0..w * h).map(|i| 0.5 + (i % 23) as f32 * 0.07).collect();
        Crop::new(w, h, &inside, z)
    }

    #[test]
    fn restriction_and_prolongation_are_the_per_pixel_formulas_bit_for_bit() {
        // Odd and even sizes: blocks cut by the crop edge, taps clamped at it.
        for (w, h) in [(61, 47), (64, 40)] {
            let fine = wavy_crop(w, h);
            let coarse = restrict::<true>(&fine);
            let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
            for cy in 0..ch {
                for cx in 0..cw {
                    let (mut n_in, mut sum) = (0u32, 0f32);
                    for y in 2 * cy..(2 * cy + 2).min(h) {
                        for x in 2 * cx..(2 * cx + 2).min(w) {
                            if fine.outside[y * w + x] != OUTSIDE {
                                n_in += 1;
                                sum += fine.z[y * w + x];
                            }
                        }
                    }
                    let keep = n_in > 2 || (n_in == 2 && (cx + cy) % 2 == 0);
                    let want = if keep { sum / n_in as f32 } else { 0.0 };
                    let j = cy * cw + cx;
                    assert_eq!(coarse.outside[j] != OUTSIDE, keep, "({cx}, {cy})");
                    assert_eq!(coarse.z[j].to_bits(), want.to_bits(), "({cx}, {cy})");
                }
            }
            let mut up = wavy_crop(w, h);
            prolong(&coarse, &mut up);
            let tap = |i: usize, n: usize| -> [(usize, f32); 2] {
                let c = i / 2;
                if i.is_multiple_of(2) {
                    [(c.saturating_sub(1), 0.25), (c.min(n - 1), 0.75)]
                } else {
                    [(c.min(n - 1), 0.75), ((c + 1).min(n - 1), 0.25)]
                }
            };
            let mut mixed = 0;
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    if up.outside[i] == OUTSIDE {
                        assert_eq!(up.z[i].to_bits(), fine.z[i].to_bits());
                        continue;
                    }
                    let (mut acc, mut wsum, mut n) = (0f32, 0f32, 0);
                    for (cy, wy) in tap(y, ch) {
                        for (cx, wx) in tap(x, cw) {
                            let j = cy * cw + cx;
                            if coarse.outside[j] != OUTSIDE {
                                acc += wy * wx * coarse.z[j];
                                wsum += wy * wx;
                                n += 1;
                            }
                        }
                    }
                    mixed += usize::from(n < 4);
                    let want = if wsum > 0.0 { acc / wsum } else { 0.0 };
                    assert_eq!(up.z[i].to_bits(), want.to_bits(), "({x}, {y})");
                }
            }
            assert!(mixed > 0, "the crop has pixels with a tap outside");
        }
    }

    #[test]
    fn restrict_keeps_an_even_boundary_and_breaks_ties_on_a_checkerboard() {
        // Left 3 columns in: coarse column 0 fully in, column 1 half in (ties).
        let (w, h) = (4, 4);
        let inside: Vec<bool> = (0..16).map(|i| i % 4 < 3).collect();
        let c = restrict::<true>(&Crop::new(w, h, &inside, vec![1.0; 16]));
        let got: Vec<bool> = c.inside();
        assert_eq!(got, vec![true, false, true, true]);
    }
}
