//! The unit-norm smoothness solver on a whole image — the energy of the
//! reference peer (`shared/peers/peer_pipeline.py sfs`), kept as a benchmark
//! entry point and as a fast solver of the paper's functional over unit
//! normals without constraints:
//!
//! `E(N) = Σ (Iᵢ − Nᵢ·L)² + λ Σ_(i,j) |Nᵢ − Nⱼ|²`, `|Nᵢ| = 1`, 4-neighbour pairs.
//!
//! **Per-pixel update.** With its neighbours fixed, a pixel's part of `E` is
//! `(N·L)² − 2 N·b + const` with `b = I L + λ Σⱼ Nⱼ` (the `λ dᵢ |N|²` term is
//! constant on the sphere). Its exact minimiser on the sphere is
//! `N ∝ b − L (b·L)/(|L|² + μ)` where `μ > 0` is the root of the secular
//! equation `|b_⊥|²/μ² + (b·L̂)²/(|L|² + μ)² = 1` (the Lagrange condition
//! `(L Lᵀ + μ I) N = b`). The root lies in `[max(|b_⊥|, |b| − |L|²), |b|]`;
//! Newton's method from the left end converges monotonically (the function
//! is convex and decreasing). [`NEWTON`] steps are taken, so the update is the
//! minimiser only up to that convergence: measured in `f64` over 200 k
//! sampled pixels, the direction is within 0.02–0.06° of the exact one on
//! average at λ 0.5 (0.2° at λ 0.1), but up to a few degrees where `b` is
//! short and nearly along `L`; the energy lost is 10⁻⁶–10⁻⁵ per pixel on
//! average (DECISIONS.md). A third step would cost a division per pixel.
//! The peer's projected Jacobi uses the same formula with `μ = λ dᵢ`, which
//! is not the minimiser.
//!
//! **Order.** Red-black Gauss–Seidel in the split layout of
//! [`super::split`], normals stored as three planes, so a colour's update is
//! a contiguous, vectorised loop (AVX2/AVX-512 at run time, bit-identical:
//! the fused multiply-adds are correctly rounded on every target). A sweep
//! updates both colours in one pass over memory, band by band (see
//! [`sweep`]), with the same bits as the colour-by-colour order.
//! With `omega > 1` each pixel over-relaxes towards its minimiser and is
//! renormalised (SOR on the sphere): on the peer's problem ω = 1.7 reaches
//! the peer's 200-Jacobi energy in 13 sweeps instead of 67 (1 MP).

use rayon::prelude::*;

use super::split::{Split, rows_per_task, shift};

/// Newton steps on the secular equation.
pub const NEWTON: usize = 2;

/// A whole-image problem.
pub struct UnitProblem {
    /// Shading `I`, split layout (0 on padding).
    pub i: Split<f32>,
    /// Light (not necessarily unit: the peer's is not).
    pub light: [f32; 3],
    /// Smoothness per pixel pair.
    pub lambda: f32,
    /// Over-relaxation: `N ← normalise(N + ω (N* − N))` with `N*` the exact
    /// minimiser (1: plain Gauss–Seidel, which never raises `E`).
    pub omega: f32,
}

/// Normals as three planes (0 on padding).
#[derive(Clone)]
pub struct UnitState {
    /// `n_x`, `n_y`, `n_z`.
    pub n: [Split<f32>; 3],
}

impl UnitState {
    /// Every normal `(0, 0, 1)` (padding 0).
    pub fn flat(w: usize, h: usize) -> Self {
        let z = Split::from_fn(w, h, 0.0, |_, _| 1.0);
        Self {
            n: [Split::filled(w, h, 0.0), Split::filled(w, h, 0.0), z],
        }
    }
}

/// `a·b` with fused multiply-adds: correctly rounded on every target (a
/// hardware FMA where the clone has one, `fmaf` otherwise), so every clone
/// gives the same bits.
#[inline(always)]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[2].mul_add(b[2], a[1].mul_add(b[1], a[0] * b[0]))
}

/// One colour's row: every pixel's unit minimiser (to [`NEWTON`] steps).
#[allow(clippy::too_many_arguments)]
// The first target the CPU has wins (multiversion checks them in order):
// the widest comes first.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn row_update(
    out: [&mut [f32]; 3],
    same: [&[f32]; 3],
    up: [&[f32]; 3],
    down: [&[f32]; 3],
    ival: &[f32],
    t: usize,
    light: [f32; 3],
    lambda: f32,
    omega: f32,
    tmp: &mut Vec<f32>,
) {
    let hw = ival.len();
    let [ox, oy, oz] = out;
    let s2 = light[0] * light[0] + light[1] * light[1] + light[2] * light[2];
    let sl = s2.sqrt();
    let inv_s = 1.0 / sl;
    let lh = light.map(|c| c * inv_s);
    // The minimiser's direction, unnormalised: `(|L|² + μ) b − (b·L) L` with
    // the last Newton step folded in (below), so a pixel takes one division
    // for the Newton steps, none for the projection.
    let pixel = |ix: f32, s: [f32; 3]| -> [f32; 3] {
        let b = [
            ix.mul_add(light[0], lambda * s[0]),
            ix.mul_add(light[1], lambda * s[1]),
            ix.mul_add(light[2], lambda * s[2]),
        ];
        let bb = dot(b, b);
        let c = dot(b, lh);
        let c2 = c * c;
        let a2 = (-c).mul_add(c, bb).max(0.0);
        let mut mu = (bb.sqrt() - s2).max(a2.sqrt()).max(1e-12);
        // φ = a²/μ² + c²/m² − 1 and φ' = −2(a²/μ³ + c²/m³), m = |L|² + μ:
        // the step is −φ/φ' = num/den with both multiplied by μ³m³.
        let step = |mu: f32| -> (f32, f32) {
            let m = s2 + mu;
            let (mu2, m2) = (mu * mu, m * m);
            let (p, q, mm) = (a2 * m2, c2 * mu2, mu * m);
            // num = μm (a²m² + c²μ² − μ²m²), den = 2 (a²m³ + c²μ³).
            let num = mm * (-mm).mul_add(mm, p + q);
            let den = 2.0 * p.mul_add(m, q * mu);
            (num, den.max(1e-30))
        };
        for _ in 1..NEWTON {
            let (num, den) = step(mu);
            mu += num / den;
        }
        // The last step, μ' = μ + num/den, enters the direction only: times
        // `den > 0` it is `(den (|L|² + μ) + num) b − den (b·L) L`.
        let (num, den) = step(mu);
        let bl = c * sl;
        let (kb, kl) = (den.mul_add(s2 + mu, num), den * bl);
        [
            kb.mul_add(b[0], -(kl * light[0])),
            kb.mul_add(b[1], -(kl * light[1])),
            kb.mul_add(b[2], -(kl * light[2])),
        ]
    };
    // Normalise the direction `v`, over-relaxed from `old` when ω ≠ 1:
    // `normalise((1 − ω)|v| old + ω v)`, i.e. `old + ω (v/|v| − old)` up to
    // the positive factor |v|, so one division (and the zero vector stays 0).
    let relax = |v: [f32; 3], old: [f32; 3]| -> [f32; 3] {
        let n2 = dot(v, v);
        let (u, u2) = if omega == 1.0 {
            (v, n2)
        } else {
            let t = (1.0 - omega) * n2.sqrt();
            let u = [
                t.mul_add(old[0], omega * v[0]),
                t.mul_add(old[1], omega * v[1]),
                t.mul_add(old[2], omega * v[2]),
            ];
            let u2 = dot(u, u);
            if u2 > 1e-12 * n2 { (u, u2) } else { (v, n2) }
        };
        let r = if u2 > 0.0 { 1.0 / u2.sqrt() } else { 0.0 };
        [u[0] * r, u[1] * r, u[2] * r]
    };
    let sum = |k: usize, l: Option<usize>, r: Option<usize>| -> [f32; 3] {
        let mut s = [0f32; 3];
        for d in 0..3 {
            let mut v = up[d][k] + down[d][k];
            if let Some(l) = l {
                v += same[d][l];
            }
            if let Some(r) = r {
                v += same[d][r];
            }
            s[d] = v;
        }
        s
    };
    if hw == 0 {
        return;
    }
    // Interior entries have both horizontal neighbours: left = k + t − 1, right = k + t.
    let (lo, hi) = (1 - t, hw - t);
    if t == 0 {
        let n = relax(pixel(ival[0], sum(0, None, Some(0))), [ox[0], oy[0], oz[0]]);
        ox[0] = n[0];
        oy[0] = n[1];
        oz[0] = n[2];
    }
    {
        let len = hi - lo;
        let (sl, sr) = (lo + t - 1, lo + t);
        let (xl, xr) = (&same[0][sl..sl + len], &same[0][sr..sr + len]);
        let (yl, yr) = (&same[1][sl..sl + len], &same[1][sr..sr + len]);
        let (zl, zr) = (&same[2][sl..sl + len], &same[2][sr..sr + len]);
        let (xu, yu, zu) = (&up[0][lo..hi], &up[1][lo..hi], &up[2][lo..hi]);
        let (xd, yd, zd) = (&down[0][lo..hi], &down[1][lo..hi], &down[2][lo..hi]);
        let iv = &ival[lo..hi];
        let (ox, oy, oz) = (&mut ox[lo..hi], &mut oy[lo..hi], &mut oz[lo..hi]);
        // Two passes over the row: the minimisers' directions, then the
        // relaxation. Measured: 200 sweeps at 1 MP ≈ 8 % faster than one
        // loop (and 25 % on 2026-12-23); why is not established (shorter
        // dependency chains was the guess; the roots and divisions are not
        // the bound, DECISIONS.md). Same arithmetic per pixel, so
        // the same bits. The scratch rows are the caller's, reused from row
        // to row (clearing them was 5 % of a sweep at 1 MP), and 64 bytes
        // apart so they fall on different cache sets.
        if tmp.len() < 3 * len + 32 {
            tmp.resize(3 * len + 32, 0.0);
        }
        let (vx, rest) = tmp.split_at_mut(len + 16);
        let (vy, vz) = rest.split_at_mut(len + 16);
        let (vx, vy, vz) = (&mut vx[..len], &mut vy[..len], &mut vz[..len]);
        for k in 0..len {
            let s = [
                (xl[k] + xr[k]) + (xu[k] + xd[k]),
                (yl[k] + yr[k]) + (yu[k] + yd[k]),
                (zl[k] + zr[k]) + (zu[k] + zd[k]),
            ];
            let v = pixel(iv[k], s);
            vx[k] = v[0];
            vy[k] = v[1];
            vz[k] = v[2];
        }
        for k in 0..len {
            let n = relax([vx[k], vy[k], vz[k]], [ox[k], oy[k], oz[k]]);
            ox[k] = n[0];
            oy[k] = n[1];
            oz[k] = n[2];
        }
    }
    if t == 1 {
        let k = hw - 1;
        let n = relax(pixel(ival[k], sum(k, Some(k), None)), [ox[k], oy[k], oz[k]]);
        ox[k] = n[0];
        oy[k] = n[1];
        oz[k] = n[2];
    }
}

/// Updates colour `c`'s row `y` (`out`) from the other colour's rows above,
/// beside and below it (zeros off the grid); padding entries (x ≥ w) stay 0.
fn update_row(
    p: &UnitProblem,
    c: usize,
    y: usize,
    out: [&mut [f32]; 3],
    [up, same, down]: [[&[f32]; 3]; 3],
    tmp: &mut Vec<f32>,
) {
    let hw = p.i.hw;
    let pad = super::split::x_of(c, y, hw - 1) >= p.i.w;
    let [rx, ry, rz] = out;
    row_update(
        [&mut *rx, &mut *ry, &mut *rz],
        same,
        up,
        down,
        p.i.row(c, y),
        shift(c, y),
        p.light,
        p.lambda,
        p.omega,
        tmp,
    );
    if pad {
        rx[hw - 1] = 0.0;
        ry[hw - 1] = 0.0;
        rz[hw - 1] = 0.0;
    }
}

/// Rows per band of [`sweep`]: enough that a band's two boundary rows, done
/// in a second pass, are a small part of its work.
const BAND_ROWS: usize = 64;

/// One red-black sweep: every red pixel, then every black pixel, each from
/// its four neighbours of the other colour.
///
/// **In one pass over memory.** The grid is cut into bands of rows, one
/// parallel task each. A band updates red row `y` and then black row
/// `y − 1`, whose red neighbours (rows `y − 2 … y`) are then final and whose
/// old value red row `y` has just read; so every row is brought from memory
/// once per sweep instead of once per colour (28 instead of 40 bytes per
/// pixel). A band's first and last black rows have red neighbours in the
/// next bands, so they wait for a second, short pass; until then the next
/// bands read them unchanged (from copies taken before the pass). Every
/// pixel gets the inputs of the colour-by-colour order, so the result is the
/// same bits whatever the bands (tested against [`sweep_by_colour`]).
pub fn sweep(p: &UnitProblem, st: &mut UnitState) {
    let min_rows = BAND_ROWS.max(rows_per_task(p.i.hw));
    let nb = (p.i.h / min_rows).clamp(1, 4 * rayon::current_num_threads());
    sweep_in_bands(p, st, nb);
}

/// [`sweep`] with `nb` bands (at least 1, at most one per row).
fn sweep_in_bands(p: &UnitProblem, st: &mut UnitState, nb: usize) {
    let (h, hw) = (p.i.h, p.i.hw);
    if hw == 0 || h == 0 {
        return;
    }
    let nb = nb.clamp(1, h);
    let bounds: Vec<usize> = (0..=nb).map(|b| b * h / nb).collect();
    let zeros = vec![0f32; hw];
    let black_row = |st: &UnitState, y: usize| -> [Vec<f32>; 3] {
        [0, 1, 2].map(|d| st.n[d].row(1, y).to_vec())
    };
    // The black rows just outside each band, as they are before the pass.
    let halos: Vec<[Option<[Vec<f32>; 3]>; 2]> = bounds
        .windows(2)
        .map(|b| {
            [
                (b[0] > 0).then(|| black_row(st, b[0] - 1)),
                (b[1] < h).then(|| black_row(st, b[1])),
            ]
        })
        .collect();
    {
        let [sx, sy, sz] = &mut st.n;
        let [rx, bx] = &mut sx.c;
        let [ry, by] = &mut sy.c;
        let [rz, bz] = &mut sz.c;
        let planes = [rx, ry, rz, bx, by, bz].map(|v| split_rows(v, &bounds, hw).into_iter());
        let [mut r0, mut r1, mut r2, mut b0, mut b1, mut b2] = planes;
        let tasks: Vec<Band<'_>> = halos
            .iter()
            .enumerate()
            .filter_map(|(bi, halo)| {
                Some(Band {
                    y0: bounds[bi],
                    y1: bounds[bi + 1],
                    red: [r0.next()?, r1.next()?, r2.next()?],
                    black: [b0.next()?, b1.next()?, b2.next()?],
                    halo,
                })
            })
            .collect();
        tasks.into_par_iter().for_each(|band| band.run(p, &zeros));
    }
    // The bands' first and last black rows, from the final red rows.
    let mut edge = vec![false; h];
    for b in bounds.windows(2) {
        edge[b[0]] = true;
        edge[b[1] - 1] = true;
    }
    colour_pass(p, st, 1, Some(&edge));
}

/// `v` cut at the rows `bounds` (rows of `hw` entries).
fn split_rows<'a>(v: &'a mut [f32], bounds: &[usize], hw: usize) -> Vec<&'a mut [f32]> {
    let mut out = Vec::with_capacity(bounds.len());
    let mut rest = v;
    for b in bounds.windows(2) {
        let (band, r) = rest.split_at_mut((b[1] - b[0]) * hw);
        out.push(band);
        rest = r;
    }
    out
}

/// Row `y` of three planes that start at row `y0`.
fn rows_at<'a>(planes: &'a [&mut [f32]; 3], y0: usize, y: usize, hw: usize) -> [&'a [f32]; 3] {
    let r = (y - y0) * hw..(y - y0 + 1) * hw;
    [&planes[0][r.clone()], &planes[1][r.clone()], &planes[2][r]]
}

/// [`rows_at`], to write.
fn rows_at_mut<'a>(
    planes: &'a mut [&mut [f32]; 3],
    y0: usize,
    y: usize,
    hw: usize,
) -> [&'a mut [f32]; 3] {
    let r = (y - y0) * hw..(y - y0 + 1) * hw;
    let [a, b, c] = planes;
    [&mut a[r.clone()], &mut b[r.clone()], &mut c[r]]
}

/// One band of [`sweep`]: its rows `y0..y1` of both colours, and copies of
/// the black rows just above and below it (`None` off the grid).
struct Band<'a> {
    y0: usize,
    y1: usize,
    red: [&'a mut [f32]; 3],
    black: [&'a mut [f32]; 3],
    halo: &'a [Option<[Vec<f32>; 3]>; 2],
}

impl Band<'_> {
    /// Every red row, and every black row but the first and the last.
    fn run(self, p: &UnitProblem, zeros: &[f32]) {
        let Band {
            y0,
            y1,
            mut red,
            mut black,
            halo,
        } = self;
        let hw = p.i.hw;
        let mut tmp = Vec::new();
        let halo_rows = |i: usize| -> [&[f32]; 3] {
            halo[i]
                .as_ref()
                .map_or([zeros; 3], |v| [&v[0][..], &v[1][..], &v[2][..]])
        };
        for y in y0..y1 {
            let up = if y == y0 {
                halo_rows(0)
            } else {
                rows_at(&black, y0, y - 1, hw)
            };
            let down = if y + 1 == y1 {
                halo_rows(1)
            } else {
                rows_at(&black, y0, y + 1, hw)
            };
            let same = rows_at(&black, y0, y, hw);
            let out = rows_at_mut(&mut red, y0, y, hw);
            update_row(p, 0, y, out, [up, same, down], &mut tmp);
            // Black row y − 1, when it is not the band's first row, now that
            // its red neighbours are final and red row y has read it.
            if y >= y0 + 2 {
                let yb = y - 1;
                let inputs = [
                    rows_at(&red, y0, yb - 1, hw),
                    rows_at(&red, y0, yb, hw),
                    rows_at(&red, y0, yb + 1, hw),
                ];
                let out = rows_at_mut(&mut black, y0, yb, hw);
                update_row(p, 1, yb, out, inputs, &mut tmp);
            }
        }
    }
}

/// The reference order: every red row, then every black row.
pub fn sweep_by_colour(p: &UnitProblem, st: &mut UnitState) {
    if p.i.hw == 0 {
        return;
    }
    colour_pass(p, st, 0, None);
    colour_pass(p, st, 1, None);
}

/// Updates colour `c`'s rows (those marked in `only`, or all) in parallel.
fn colour_pass(p: &UnitProblem, st: &mut UnitState, c: usize, only: Option<&[bool]>) {
    let (h, hw) = (p.i.h, p.i.hw);
    let zeros = vec![0f32; hw];
    let [sx, sy, sz] = &mut st.n;
    let (mx, ox) = split_pair(&mut sx.c, c);
    let (my, oy) = split_pair(&mut sy.c, c);
    let (mz, oz) = split_pair(&mut sz.c, c);
    let rpt = if only.is_some() { 1 } else { rows_per_task(hw) };
    mx.par_chunks_mut(hw)
        .zip(my.par_chunks_mut(hw))
        .zip(mz.par_chunks_mut(hw))
        .enumerate()
        .with_min_len(rpt)
        .filter(|(y, _)| only.is_none_or(|o| o[*y]))
        .for_each_init(Vec::new, |tmp, (y, ((rx, ry), rz))| {
            fn row(a: &[f32], yy: usize, hw: usize) -> &[f32] {
                &a[yy * hw..(yy + 1) * hw]
            }
            let other = |yy: Option<usize>| -> [&[f32]; 3] {
                yy.filter(|&yy| yy < h).map_or([&zeros[..]; 3], |yy| {
                    [row(ox, yy, hw), row(oy, yy, hw), row(oz, yy, hw)]
                })
            };
            let inputs = [other(y.checked_sub(1)), other(Some(y)), other(Some(y + 1))];
            update_row(p, c, y, [rx, ry, rz], inputs, tmp);
        });
}

fn split_pair(c: &mut [Vec<f32>; 2], which: usize) -> (&mut Vec<f32>, &Vec<f32>) {
    let [a, b] = c;
    if which == 0 { (a, b) } else { (b, a) }
}

/// `E(N)` in `f64`, summed per row and combined in order (as the peer:
/// data over every pixel, smoothness over every vertical and horizontal pair).
pub fn energy(p: &UnitProblem, st: &UnitState) -> f64 {
    let (w, h) = (p.i.w, p.i.h);
    let l = p.light.map(f64::from);
    let rows: Vec<f64> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut e = 0f64;
            let g = |x: usize, yy: usize| -> [f64; 3] {
                [
                    f64::from(st.n[0].get(x, yy)),
                    f64::from(st.n[1].get(x, yy)),
                    f64::from(st.n[2].get(x, yy)),
                ]
            };
            for x in 0..w {
                let n = g(x, y);
                let r = f64::from(p.i.get(x, y)) - (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]);
                let mut s = r * r;
                let mut pair = |m: [f64; 3]| {
                    let d = [n[0] - m[0], n[1] - m[1], n[2] - m[2]];
                    s += f64::from(p.lambda) * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                };
                if x + 1 < w {
                    pair(g(x + 1, y));
                }
                if y + 1 < h {
                    pair(g(x, y + 1));
                }
                e += s;
            }
            e
        })
        .collect();
    rows.iter().sum()
}

/// A problem from a row-major shading image.
pub fn problem(w: usize, h: usize, shading: &[f32], light: [f32; 3], lambda: f32) -> UnitProblem {
    UnitProblem {
        i: Split::from_fn(w, h, 0.0, |x, y| shading[y * w + x]),
        light,
        lambda,
        omega: 1.0,
    }
}

/// Sweeps from the flat start until `E ≤ target` (checked every
/// `check_every` sweeps) or `max_sweeps`; returns the state, sweeps and energy.
pub fn solve_to(
    p: &UnitProblem,
    target: f64,
    max_sweeps: usize,
    check_every: usize,
) -> (UnitState, usize, f64) {
    let mut st = UnitState::flat(p.i.w, p.i.h);
    let mut e = energy(p, &st);
    let mut s = 0;
    while s < max_sweeps && e > target {
        for _ in 0..check_every.max(1) {
            sweep(p, &mut st);
            s += 1;
        }
        e = energy(p, &st);
    }
    (st, s, e)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force minimiser over a fine grid of the sphere, for one pixel.
    fn brute(b: [f32; 3], l: [f32; 3]) -> f64 {
        let mut best = f64::MAX;
        let n = 400;
        for i in 0..=n {
            let th = std::f64::consts::PI * i as f64 / n as f64;
            for j in 0..2 * n {
                let ph = std::f64::consts::PI * j as f64 / n as f64;
                let v = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
                let nl = v[0] * f64::from(l[0]) + v[1] * f64::from(l[1]) + v[2] * f64::from(l[2]);
                let nb = v[0] * f64::from(b[0]) + v[1] * f64::from(b[1]) + v[2] * f64::from(b[2]);
                best = best.min(nl * nl - 2.0 * nb);
            }
        }
        best
    }

    #[test]
    fn the_update_is_the_minimiser_on_the_sphere() {
        let l = [-0.45f32, -0.55, 0.70];
        for (ival, s) in [
            (0.3f32, [0.5f32, -0.2, 3.6]),
            (0.9, [1.0, 1.0, 1.0]),
            (0.0, [-2.0, 0.4, 0.3]),
            (0.6, [0.0, 0.0, 4.0]),
        ] {
            let lambda = 0.5;
            let (mut ox, mut oy, mut oz) = ([0f32; 1], [0f32; 1], [0f32; 1]);
            let z = [0f32; 1];
            // One pixel whose only neighbour sum is `s`: put it all in `up`.
            let up = [[s[0]], [s[1]], [s[2]]];
            row_update(
                [&mut ox, &mut oy, &mut oz],
                [&z, &z, &z],
                [&up[0], &up[1], &up[2]],
                [&z, &z, &z],
                &[ival],
                0,
                l,
                lambda,
                1.0,
                &mut Vec::new(),
            );
            let b = [
                ival * l[0] + lambda * s[0],
                ival * l[1] + lambda * s[1],
                ival * l[2] + lambda * s[2],
            ];
            let v = [f64::from(ox[0]), f64::from(oy[0]), f64::from(oz[0])];
            let nl = v[0] * f64::from(l[0]) + v[1] * f64::from(l[1]) + v[2] * f64::from(l[2]);
            let nb = v[0] * f64::from(b[0]) + v[1] * f64::from(b[1]) + v[2] * f64::from(b[2]);
            let ours = nl * nl - 2.0 * nb;
            assert!((v[0] * v[0] + v[1] * v[1] + v[2] * v[2] - 1.0).abs() < 1e-5);
            assert!(ours <= brute(b, l) + 1e-4, "{ours} vs {}", brute(b, l));
        }
    }

    /// The state's bits, plane by plane.
    fn bits(st: &UnitState) -> Vec<u32> {
        st.n.iter()
            .flat_map(|s| s.c.iter().flatten().map(|v| v.to_bits()))
            .collect()
    }

    #[test]
    fn the_one_pass_sweep_is_the_colour_by_colour_sweep_bit_for_bit() {
        // Odd and even widths (padding), bands of one row up to the whole grid,
        // over-relaxed and not.
        for (w, h, omega) in [(37, 23, 1.7f32), (36, 17, 1.0), (1, 9, 1.7), (64, 5, 1.3)] {
            let shading: Vec<f32> = (0..w * h)
                .map(|i| 0.5 + 0.4 * ((i % w) as f32 * 0.7).sin() * ((i / w) as f32 * 0.4).cos())
                .collect();
            let mut p = problem(w, h, &shading, [-0.45, -0.55, 0.70], 0.5);
            p.omega = omega;
            let mut reference = UnitState::flat(w, h);
            for _ in 0..6 {
                sweep_by_colour(&p, &mut reference);
            }
            for nb in [1, 2, 3, 7, h] {
                let mut st = UnitState::flat(w, h);
                for _ in 0..6 {
                    sweep_in_bands(&p, &mut st, nb);
                }
                assert!(bits(&st) == bits(&reference), "{w}×{h}, {nb} bands");
            }
            let mut st = UnitState::flat(w, h);
            for _ in 0..6 {
                sweep(&p, &mut st);
            }
            assert!(bits(&st) == bits(&reference), "{w}×{h}, default bands");
        }
    }

    #[test]
    fn sweeps_lower_the_energy_monotonically() {
        let (w, h) = (37, 23);
        let shading: Vec<f32> = (0..w * h)
            .map(|i| 0.5 + 0.4 * ((i % w) as f32 * 0.3).sin() * ((i / w) as f32 * 0.2).cos())
            .collect();
        let p = problem(w, h, &shading, [-0.45, -0.55, 0.70], 0.5);
        let mut st = UnitState::flat(w, h);
        let e0 = energy(&p, &st);
        let mut e = e0;
        for _ in 0..30 {
            sweep(&p, &mut st);
            let e2 = energy(&p, &st);
            // Up to the f32 rounding of the normals.
            assert!(e2 <= e * (1.0 + 1e-4), "{e2} > {e}");
            e = e2;
        }
        assert!(e < 0.2 * e0, "{e} vs {e0}");
    }

    #[test]
    fn over_relaxation_reaches_an_energy_in_fewer_sweeps() {
        // The peer's problem in small: smooth objects, where plain Gauss–Seidel is slow.
        let (w, h) = (128, 96);
        let l = [-0.45f32, -0.55, 0.70];
        let shading: Vec<f32> = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f32 / 40.0 - 1.6, (i / w) as f32 / 40.0 - 1.2);
                let rr = u * u + v * v;
                if rr < 1.0 {
                    let n = [u, v, (1.0 - rr).sqrt()];
                    (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0) / 1.0
                } else {
                    0.3
                }
            })
            .collect();
        let sweeps_to = |omega: f32, target: f64| {
            let mut p = problem(w, h, &shading, l, 0.5);
            p.omega = omega;
            let (st, k, e) = solve_to(&p, target, 200, 1);
            assert!(
                st.n.iter()
                    .all(|c| c.c.iter().flatten().all(|v| v.is_finite()))
            );
            (k, e)
        };
        let p = problem(w, h, &shading, l, 0.5);
        let (_, _, target) = solve_to(&p, 0.0, 40, 40);
        let (plain, _) = sweeps_to(1.0, target);
        let (over, e) = sweeps_to(1.7, target);
        assert!(
            e <= target && 4 * over < 3 * plain,
            "ω 1.7: {over} sweeps, ω 1: {plain}"
        );
    }
}
