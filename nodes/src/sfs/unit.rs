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
//! is convex and decreasing); [`NEWTON`] steps suffice because the result is normalised, so
//! an error in `μ` only enters to second order. The peer's projected Jacobi
//! uses the same formula with `μ = λ dᵢ`, which is not the minimiser.
//!
//! **Order.** Red-black Gauss–Seidel in the split layout of
//! [`super::split`], normals stored as three planes, so a colour's update is
//! a contiguous, vectorised loop (AVX2/AVX-512 at run time, bit-identical).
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

/// One colour's row: the exact unit minimiser of every pixel.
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
) {
    let hw = ival.len();
    let [ox, oy, oz] = out;
    let s2 = light[0] * light[0] + light[1] * light[1] + light[2] * light[2];
    let inv_s = 1.0 / s2.sqrt();
    let lh = light.map(|c| c * inv_s);
    // The minimiser's direction, unnormalised: `(|L|² + μ) b − (b·L) L` with
    // the last Newton step folded in (below), so a pixel takes one division
    // for the Newton steps, none for the projection.
    let pixel = |ix: f32, s: [f32; 3]| -> [f32; 3] {
        let b = [
            ix * light[0] + lambda * s[0],
            ix * light[1] + lambda * s[1],
            ix * light[2] + lambda * s[2],
        ];
        let bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2];
        let c = b[0] * lh[0] + b[1] * lh[1] + b[2] * lh[2];
        let c2 = c * c;
        let a2 = (bb - c2).max(0.0);
        let mut mu = (bb.sqrt() - s2).max(a2.sqrt()).max(1e-12);
        // φ = a²/μ² + c²/m² − 1 and φ' = −2(a²/μ³ + c²/m³), m = |L|² + μ:
        // the step is −φ/φ' = num/den with both multiplied by μ³m³.
        let step = |mu: f32| -> (f32, f32) {
            let m = s2 + mu;
            let (mu2, m2) = (mu * mu, m * m);
            let (mu3, m3) = (mu2 * mu, m2 * m);
            let num = a2 * mu * m3 + c2 * mu3 * m - mu3 * m3;
            let den = 2.0 * (a2 * m3 + c2 * mu3);
            (num, den.max(1e-30))
        };
        for _ in 1..NEWTON {
            let (num, den) = step(mu);
            mu += num / den;
        }
        // The last step, μ' = μ + num/den, enters the direction only: times
        // `den > 0` it is `(den (|L|² + μ) + num) b − den (b·L) L`.
        let (num, den) = step(mu);
        let bl = b[0] * light[0] + b[1] * light[1] + b[2] * light[2];
        let (kb, kl) = (den * (s2 + mu) + num, den * bl);
        [
            kb * b[0] - kl * light[0],
            kb * b[1] - kl * light[1],
            kb * b[2] - kl * light[2],
        ]
    };
    // Normalise the direction `v`, over-relaxed from `old` when ω ≠ 1:
    // `normalise((1 − ω)|v| old + ω v)`, i.e. `old + ω (v/|v| − old)` up to
    // the positive factor |v|, so one division (and the zero vector stays 0).
    let relax = |v: [f32; 3], old: [f32; 3]| -> [f32; 3] {
        let n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        let (u, u2) = if omega == 1.0 {
            (v, n2)
        } else {
            let t = (1.0 - omega) * n2.sqrt();
            let u = [
                t * old[0] + omega * v[0],
                t * old[1] + omega * v[1],
                t * old[2] + omega * v[2],
            ];
            let u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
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
        // relaxation. Each loop is a shorter chain of roots and divisions, so
        // more vectors are in flight: 200 sweeps at 1 MP ≈ 8 % faster than
        // one loop (alternated runs; 20 MP unchanged at the memory's pace).
        // Same arithmetic per pixel, so the same bits.
        let mut vx = vec![0f32; len];
        let mut vy = vec![0f32; len];
        let mut vz = vec![0f32; len];
        for k in 0..len {
            let s = [
                xl[k] + xr[k] + xu[k] + xd[k],
                yl[k] + yr[k] + yu[k] + yd[k],
                zl[k] + zr[k] + zu[k] + zd[k],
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

/// One red-black sweep.
pub fn sweep(p: &UnitProblem, st: &mut UnitState) {
    let (w, h, hw) = (p.i.w, p.i.h, p.i.hw);
    if hw == 0 {
        return;
    }
    let zeros = vec![0f32; hw];
    for c in 0..2 {
        let o = 1 - c;
        let [sx, sy, sz] = &mut st.n;
        let (mx, ox) = split_pair(&mut sx.c, c);
        let (my, oy) = split_pair(&mut sy.c, c);
        let (mz, oz) = split_pair(&mut sz.c, c);
        let rpt = rows_per_task(hw);
        mx.par_chunks_mut(hw)
            .zip(my.par_chunks_mut(hw))
            .zip(mz.par_chunks_mut(hw))
            .enumerate()
            .with_min_len(rpt)
            .for_each(|(y, ((rx, ry), rz))| {
                fn row(a: &[f32], yy: usize, hw: usize) -> &[f32] {
                    &a[yy * hw..(yy + 1) * hw]
                }
                let same = [row(ox, y, hw), row(oy, y, hw), row(oz, y, hw)];
                let up = if y > 0 {
                    [row(ox, y - 1, hw), row(oy, y - 1, hw), row(oz, y - 1, hw)]
                } else {
                    [&zeros[..]; 3]
                };
                let down = if y + 1 < h {
                    [row(ox, y + 1, hw), row(oy, y + 1, hw), row(oz, y + 1, hw)]
                } else {
                    [&zeros[..]; 3]
                };
                let t = shift(c, y);
                row_update(
                    [rx, ry, rz],
                    same,
                    up,
                    down,
                    p.i.row(c, y),
                    t,
                    p.light,
                    p.lambda,
                    p.omega,
                );
                // Padding entries (x ≥ w) stay 0.
                if hw > 0 && super::split::x_of(c, y, hw - 1) >= w {
                    rx[hw - 1] = 0.0;
                    ry[hw - 1] = 0.0;
                    rz[hw - 1] = 0.0;
                }
                let _ = o;
            });
    }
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
