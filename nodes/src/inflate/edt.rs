//! The exact Euclidean distance transform of Felzenszwalb & Huttenlocher
//! ("Distance transforms of sampled functions", 2012): a 1-D distance along
//! every column, then along every row the lower envelope of the parabolas
//! `(x − q)² + g(q)²`. Linear time; squared distances are integers and the
//! envelope is computed in `f64`, so the result is exact.

use rayon::prelude::*;

use crate::raster::Raster;

/// Columns per task in the column pass.
const STRIP: usize = 256;

/// Distance from each pixel centre to the nearest `true` pixel centre, in
/// pixels (0 on `true` pixels). Without any `true` pixel every distance is 0.
pub fn edt(sources: &Raster<bool>) -> Raster<f32> {
    let (w, h) = sources.size();
    if w == 0 || h == 0 || !sources.data().iter().any(|&s| s) {
        return Raster::filled(w, h, 0.0);
    }
    // Column pass: g = vertical distance to the nearest source (u32::MAX: none).
    let mut g = Raster::filled(w, h, u32::MAX);
    {
        let mut strips: Vec<Vec<&mut [u32]>> = (0..w.div_ceil(STRIP)).map(|_| Vec::new()).collect();
        for row in g.data_mut().chunks_exact_mut(w) {
            for (s, piece) in row.chunks_mut(STRIP).enumerate() {
                strips[s].push(piece);
            }
        }
        strips
            .into_par_iter()
            .enumerate()
            .for_each(|(s, mut rows)| {
                let x0 = s * STRIP;
                let n = rows[0].len();
                let mut prev = vec![u32::MAX; n];
                for (y, row) in rows.iter_mut().enumerate() {
                    let src = &sources.row(y)[x0..x0 + n];
                    for x in 0..n {
                        let v = if src[x] { 0 } else { prev[x].saturating_add(1) };
                        row[x] = v;
                        prev[x] = v;
                    }
                }
                prev.fill(u32::MAX);
                for row in rows.iter_mut().rev() {
                    for x in 0..n {
                        let v = row[x].min(prev[x].saturating_add(1));
                        row[x] = v;
                        prev[x] = v;
                    }
                }
            });
    }
    // Row pass: lower envelope of parabolas.
    let mut out = Raster::filled(w, h, 0f32);
    out.par_rows_mut().for_each_init(
        || Envelope::new(w),
        |e, (y, dst)| envelope(g.row(y), e, dst, FINE),
    );
    out
}

/// The distance of every pixel of a `w × h` crop to the nearest pixel of
/// `inside` with a 4-neighbour outside it (or outside the crop), as [`edt`]
/// of those pixels. The column pass runs on one thread (it is a small part
/// of the work), the rows in parallel on large crops. The vertical
/// distances are held in the result itself (small integers, exact in `f32`).
pub(super) fn edt_crop(w: usize, h: usize, inside: &[bool]) -> Vec<f32> {
    let mut d = vec![f32::INFINITY; w * h];
    if w == 0 || h == 0 {
        return d;
    }
    let mut prev = vec![f32::INFINITY; w];
    let mut src = vec![false; w];
    for (r, row) in d.chunks_exact_mut(w).enumerate() {
        sources_row(w, h, inside, r, &mut src);
        for ((v, p), &s) in row.iter_mut().zip(prev.iter_mut()).zip(&src) {
            *v = if s { 0.0 } else { *p + 1.0 };
            *p = *v;
        }
    }
    prev.fill(f32::INFINITY);
    for row in d.chunks_exact_mut(w).rev() {
        for (v, p) in row.iter_mut().zip(prev.iter_mut()) {
            *v = v.min(*p + 1.0);
            *p = *v;
        }
    }
    let scratch = || (vec![0u32; w], Envelope::new(w));
    let row = |(g, e): &mut (Vec<u32>, Envelope), d: &mut [f32]| {
        for (g, &c) in g.iter_mut().zip(d.iter()) {
            *g = if c.is_finite() { c as u32 } else { u32::MAX };
        }
        envelope(g, e, d, FINE);
    };
    if w * h >= 1 << 16 {
        d.par_chunks_exact_mut(w)
            .with_min_len(16)
            .for_each_init(scratch, row);
    } else {
        let mut s = scratch();
        for r in d.chunks_exact_mut(w) {
            row(&mut s, r);
        }
    }
    d
}

/// The initial heights of a crop: inside the segment (`inside`), the
/// distance to the crack, which lies half a pixel beyond the nearest outline
/// pixel centre ([`edt_crop`] + ½); 0 outside. With the segment's inscribed
/// radius, the largest of them (0 for an empty crop).
pub(super) fn crack_distance(w: usize, h: usize, inside: &[bool]) -> (Vec<f32>, f32) {
    let mut z = edt_crop(w, h, inside);
    for (z, &i) in z.iter_mut().zip(inside) {
        *z = if i { *z + 0.5 } else { 0.0 };
    }
    let radius = super::smooth::max_of(&z);
    (z, radius)
}

/// Row `r`'s sources (`src`, `w` long): the pixels of `inside` with a
/// 4-neighbour outside it or outside the `w × h` crop.
fn sources_row(w: usize, h: usize, inside: &[bool], r: usize, src: &mut [bool]) {
    let mid = &inside[r * w..(r + 1) * w];
    let row = |rr: usize| &inside[rr * w..(rr + 1) * w];
    // At the crop's edges every pixel inside is a source; elsewhere those
    // whose four neighbours are not all inside.
    src.copy_from_slice(mid);
    if r == 0 || r + 1 == h || w <= 2 {
        return;
    }
    let (up, down) = (row(r - 1), row(r + 1));
    let (l, m, rt) = (&mid[..w - 2], &mid[1..w - 1], &mid[2..]);
    for (((((s, &l), &m), &r), &u), &d) in src[1..w - 1]
        .iter_mut()
        .zip(l)
        .zip(m)
        .zip(rt)
        .zip(&up[1..w - 1])
        .zip(&down[1..w - 1])
    {
        *s = m & !(l & m & r & u & d);
    }
}

/// Where [`envelope`]'s parabolas sit and where it is evaluated: the
/// source column `q` at `step·q`, the output `x` at `a·x + b` (integers).
#[derive(Clone, Copy)]
struct Grid {
    step: i64,
    a: i64,
    b: i64,
}

/// Pixel centres, evaluated at pixel centres.
const FINE: Grid = Grid {
    step: 1,
    a: 1,
    b: 0,
};

/// Pixel centres in doubled coordinates (`2q`), evaluated at the centres of
/// pairs of pixels (`2x + ½`, doubled: `4x + 1`).
const BLOCKS: Grid = Grid {
    step: 2,
    a: 4,
    b: 1,
};

/// The crack distances of [`crack_distance`], taken at the centres of the
/// crop's 2×2 blocks instead of its pixel centres: for block `(cx, cy)`,
/// centred at `(2cx + ½, 2cy + ½)`, the exact distance to the nearest
/// outline pixel centre, + ½; `⌈w/2⌉ × ⌈h/2⌉` values, in fine pixels, for
/// every block (inside the segment or not). This is what the mean of the
/// block's four crack distances approximates (exactly, along a straight
/// outline), at about half the cost of the fine transform, and it follows
/// the fine outline, not a coarse mask's staircase.
pub(super) fn block_crack_distance(w: usize, h: usize, inside: &[bool]) -> Vec<f32> {
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    if w == 0 || h == 0 {
        return Vec::new();
    }
    // Per column, twice the vertical distance from each block row's centre
    // (2cy + ½) to the nearest source: 2·min(up at row 2cy, down at row
    // 2cy + 1) + 1, with `up`/`down` the distance to the nearest source at or
    // above / at or below (u32::MAX: none).
    let mut src = vec![false; w * h];
    for (r, row) in src.chunks_exact_mut(w).enumerate() {
        sources_row(w, h, inside, r, row);
    }
    let advance = |run: &mut [u32], r: usize| {
        for (p, &s) in run.iter_mut().zip(&src[r * w..(r + 1) * w]) {
            *p = if s { 0 } else { p.saturating_add(1) };
        }
    };
    let mut g = vec![u32::MAX; ch * w];
    let mut run = vec![u32::MAX; w];
    for r in 0..h {
        advance(&mut run, r);
        if r % 2 == 0 {
            g[(r / 2) * w..(r / 2 + 1) * w].copy_from_slice(&run);
        }
    }
    run.fill(u32::MAX);
    for r in (0..h).rev() {
        advance(&mut run, r);
        if r % 2 == 1 {
            for (gv, &down) in g[(r / 2) * w..(r / 2 + 1) * w].iter_mut().zip(&run) {
                *gv = (*gv).min(down);
            }
        }
    }
    for gv in &mut g {
        *gv = if *gv == u32::MAX {
            u32::MAX
        } else {
            2 * *gv + 1
        };
    }
    let mut out = vec![0f32; cw * ch];
    let row = |e: &mut Envelope, (gr, dst): (&[u32], &mut [f32])| {
        envelope(gr, e, dst, BLOCKS);
        for d in dst.iter_mut() {
            // Doubled coordinates: half the distance, then the crack's ½.
            *d = *d * 0.5 + 0.5;
        }
    };
    if w * h >= 1 << 16 {
        g.par_chunks_exact(w)
            .zip(out.par_chunks_exact_mut(cw))
            .with_min_len(8)
            .for_each_init(|| Envelope::new(w), row);
    } else {
        let mut e = Envelope::new(w);
        for pair in g.chunks_exact(w).zip(out.chunks_exact_mut(cw)) {
            row(&mut e, pair);
        }
    }
    out
}

/// Scratch of [`envelope`] for rows of `w` pixels.
struct Envelope {
    /// The envelope's parabolas: apex `q` and `g[q]² + q²`.
    v: Vec<(i64, i64)>,
    /// Where each parabola begins, as a fraction `num/den`.
    z: Vec<(i64, i64)>,
    /// The same as `f64` quotients, for the evaluation.
    zf: Vec<f64>,
    /// Squared distances of the row.
    sq: Vec<f64>,
}

impl Envelope {
    fn new(w: usize) -> Self {
        Self {
            v: vec![(0, 0); w],
            z: vec![(0, 1); w + 1],
            zf: Vec::with_capacity(w + 1),
            sq: Vec::with_capacity(w),
        }
    }
}

/// One row of the envelope: `dst[x] = √ min_q ((a·x + b − step·q)² + g[q]²)`
/// (`grid`; `x − q` on [`FINE`]).
///
/// Integer arithmetic throughout: the intersection of two parabolas is the
/// fraction `num/den` (`den > 0`), compared by cross-multiplication (at most
/// ~10¹² for a 20 MP image) while the envelope is built. The evaluation at
/// the grid's integer points compares their coordinate with the `f64`
/// quotient instead, which is as exact: a quotient `num/den` other than an
/// integer `x` is at least `1/den` from it, far more than its rounding
/// (`|num/den|·2⁻⁵³`) while `|num| < 2⁵³`, so rounding never moves it across
/// `x`, and an integer quotient is exact.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn envelope(g: &[u32], s: &mut Envelope, dst: &mut [f32], grid: Grid) {
    let Envelope { v, z, zf, sq } = s;
    // v: the envelope's parabolas (apex q, g[q]² + q²); z: where each begins.
    let mut k = 0usize;
    let mut count = 0usize;
    for (q, &gq) in g.iter().enumerate() {
        if gq == u32::MAX {
            continue;
        }
        let (qi, gi) = (grid.step * q as i64, i64::from(gq));
        let fq = gi * gi + qi * qi;
        if count == 0 {
            v[0] = (qi, fq);
            count = 1;
            continue;
        }
        loop {
            let (p, fp) = v[k];
            let num = fq - fp;
            let den = 2 * (qi - p);
            // z[0] = −∞, so the envelope never pops its first parabola.
            if k > 0 && num * z[k].1 <= z[k].0 * den {
                k -= 1;
                continue;
            }
            k += 1;
            v[k] = (qi, fq);
            z[k] = (num, den);
            count = k + 1;
            break;
        }
    }
    if count == 0 {
        dst.fill(f32::MAX);
        return;
    }
    // Squared distances first (exact in f64), then one vectorisable sqrt loop.
    sq.resize(dst.len(), 0.0);
    zf.clear();
    zf.extend(z[..count].iter().map(|&(num, den)| num as f64 / den as f64));
    let mut k = 0usize;
    for (x, d) in sq.iter_mut().enumerate() {
        let xi = grid.a * x as i64 + grid.b;
        // `num < xi·den`, exactly (see above).
        while k + 1 < count && zf[k + 1] < xi as f64 {
            k += 1;
        }
        // (x − p)² + g[p]² = x² − 2xp + (g[p]² + p²).
        let (p, fp) = v[k];
        *d = (xi * (xi - 2 * p) + fp) as f64;
    }
    for (d, &s) in dst.iter_mut().zip(sq.iter()) {
        *d = s.sqrt() as f32;
    }
}
