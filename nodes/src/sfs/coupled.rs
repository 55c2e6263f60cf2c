//! The default mode, `coupled`: unit normals and heights found together by
//! block-coordinate descent on one energy,
//!
//! `E(N, z) = Σ_D ρ(N·L − Y) + λ Σ_pairs |Nᵢ − Nⱼ|² + μ Σ_E16 ((zⱼ − zᵢ) − qᵢⱼ(N))²`,
//!
//! the paper's brightness and smoothness terms (Eq. 11) over *unit* normals
//! plus the Eq. 16 term itself as the coupling (Horn's "height and gradient"
//! idea). `ρ(r) = r²`, one-sided in attached shadow. Each normal is
//! parametrised by its gradient `(p, q)`, `N = (p, q, 1)/√(1 + p² + q²)`, so
//! it is unit with `n_z > 0` by construction and every term is algebraic
//! (no trigonometry: the arc's half-angle tangent is
//! [`super::heights::half_tan`] of the `(sin, cos)` pairs).
//!
//! * **N step**: a red-black sweep; each free pixel takes one damped
//!   Gauss–Newton step on its own `(p, q)` with backtracking, accepting only
//!   a step that does not raise its part of `E` — so a sweep never raises
//!   `E`, and pixels of one colour are independent (parallel, deterministic).
//!   A row's pixels go through it 16 at a time in per-field lane arrays, so
//!   the divisions and roots run as vector instructions; the result is bit
//!   for bit that of one pixel at a time (tested).
//! * **z step**: towards the minimiser over `z`, Eq. 16 for the current
//!   normals: [`Z_STEPS`] iterations of multigrid-preconditioned CG from the
//!   previous `z` (`E` is quadratic in `z`, so a step never raises it).
//! * **Outer iteration**: one N sweep then a z step, from a point
//!   extrapolated along the last iteration's move ([`Momentum`]: Nesterov's
//!   weights, restarted whenever an iteration raises `E`); a level stops when
//!   the mean change of the normals over D in one outer iteration falls below
//!   `tolerance_deg`, or after `max_iterations`.
//!
//! The driver ([`super::solve_segment`]) runs this coarse to fine.

use rayon::prelude::*;

use super::heights::{HeightSystem, Q_MAX, half_tan};
use super::problem::PixelSets;
use super::split::{Split, shift};
use crate::node::NodeError;

/// Largest |p|, |q| (a slope of 88°).
pub const P_MAX: f32 = 28.636_25;

/// Weight of the Eq. 16 coupling (dimensionless: a slope error).
pub const MU: f32 = 0.3;

/// N sweeps per outer iteration (per z step): the outer iterations a level
/// needs hardly depend on it (the N–z coupling sets the pace), so one.
const N_SWEEPS: usize = 1;

/// The z step is this many iterations of the multigrid-preconditioned CG
/// (one V-cycle each), not a solve to a tolerance. With momentum one step
/// takes as many outer iterations as a solve to a relative residual of 1e-4
/// (the preview's pixel-iterations 50.4 M against 49.3 M, energies within
/// 0.04 %, the sphere table within 0.15°) at about half the z step's cost.
/// A CG step never raises `E`, which is quadratic in `z`. (Before momentum
/// an inexact z step lagged behind the normals and stopped the level early:
/// at a residual of 1e-3 the frontal sphere's error rose to 1.3°.) The
/// output's final height solve is to 1e-5. The step is
/// [`HeightSystem::step`], a solve without its set-up passes
/// (DECISIONS.md).
pub const Z_STEPS: usize = 1;

/// The z step's CG stops earlier if the relative residual falls below this.
const Z_TOL: f64 = 1e-4;

/// A trial of the backtracking is accepted if its energy is at most the
/// pixel's current energy plus this many units of `f32` rounding of its
/// terms' magnitudes. With 0, a quarter of the updates on the preview failed
/// the full step by rounding alone and tried every halving (0.05 % with 4);
/// the pixel-iterations rise by a few per cent and the energies end lower
/// or equal (DECISIONS.md).
const ROUNDING_ULPS: f32 = 4.0;

/// Halvings tried by the backtracking.
const HALVINGS: usize = 5;

/// Static per-pixel data of one level, split layout.
pub struct Field {
    /// Brightness.
    pub y: Split<f32>,
    /// Bit 0 free, bit 1 shadow, bit 2 in D.
    pub flags: Split<u8>,
    /// In-image neighbour count.
    pub degree: Split<f32>,
}

/// Flag bits.
pub const FREE: u8 = 1;
/// Flag bits.
pub const SHADOWED: u8 = 2;
/// Flag bits.
pub const IN_D: u8 = 4;

impl Field {
    /// From a level's brightness and pixel sets.
    pub fn new(w: usize, h: usize, y: &[f32], in_d: &[bool], sets: &PixelSets) -> Self {
        Self {
            y: Split::from_fn(w, h, 0.0, |x, yy| y[yy * w + x]),
            flags: Split::from_fn(w, h, 0, |x, yy| {
                let i = yy * w + x;
                (u8::from(sets.free[i]) * FREE)
                    | (u8::from(sets.shadow[i]) * SHADOWED)
                    | (u8::from(in_d[i]) * IN_D)
            }),
            degree: Split::from_fn(w, h, 0.0, |x, yy| f32::from(sets.degree[yy * w + x])),
        }
    }
}

/// The unknowns of one level, split layout: normals, their arcs and heights.
#[derive(Clone)]
pub struct State {
    /// Unit normals (paper frame).
    pub n: Split<[f32; 3]>,
    /// `[sin α, cos α, sin β, cos β]` of each normal.
    pub arc: Split<[f32; 4]>,
    /// Heights in pixels.
    pub z: Split<f32>,
}

/// The normal of gradient `(p, q)`.
#[inline(always)]
pub fn normal_of(p: f32, q: f32) -> [f32; 3] {
    let g = 1.0 / (1.0 + p * p + q * q).sqrt();
    [p * g, q * g, g]
}

/// The arcs of gradient `(p, q)`.
#[inline(always)]
pub fn arc_of(p: f32, q: f32) -> [f32; 4] {
    let (u, v) = (1.0 / (1.0 + p * p).sqrt(), 1.0 / (1.0 + q * q).sqrt());
    [p * u, u, q * v, v]
}

/// The gradient `(p, q)` of arcs `[sin α, cos α, sin β, cos β]` (the inverse
/// of [`arc_of`]).
#[inline(always)]
fn gradient_of(a: [f32; 4]) -> (f32, f32) {
    (a[0] / a[1], a[2] / a[3])
}

/// Energy weights.
#[derive(Clone, Copy, Debug)]
pub struct Weights {
    /// Smoothness weight per pixel pair.
    pub lambda: f32,
    /// Eq. 16 coupling.
    pub mu: f32,
    /// Unit light.
    pub light: [f32; 3],
}

/// One edge of a pixel for the N step: the height difference term and the
/// other end's arc `(s, c)`; `on = 0` when the edge does not exist.
#[derive(Clone, Copy, Default)]
struct Edge {
    on: f32,
    dz: f32,
    s: f32,
    c: f32,
}

/// Everything one pixel's update needs.
#[derive(Clone, Copy, Default)]
struct Local {
    y: f32,
    shadow: bool,
    sum: [f32; 3],
    degree: f32,
    ex: [Edge; 2],
    ey: [Edge; 2],
}

#[inline(always)]
fn edge_term(t_own: f32, own_c: f32, e: &Edge) -> (f32, f32) {
    // Residual r = dz + tan(half-angle); derivative wrt the own gradient.
    let t = half_tan(t_own * own_c, own_c, e.s, e.c);
    let r = e.dz + t;
    let d = if t.abs() < Q_MAX {
        0.5 * (1.0 + t * t) * own_c * own_c
    } else {
        0.0
    };
    (e.on * r, e.on * d)
}

/// The pixel's part of `E` at `(p, q)`, with the normal and the arcs it
/// computed on the way (the update keeps them if it accepts).
#[inline(always)]
fn local_eval(p: f32, q: f32, loc: &Local, wt: &Weights) -> (f32, [f32; 3], [f32; 4]) {
    let n = normal_of(p, q);
    let l = wt.light;
    let nl = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
    let rd = if loc.shadow && nl <= 0.0 {
        0.0
    } else {
        nl - loc.y
    };
    let ns = n[0] * loc.sum[0] + n[1] * loc.sum[1] + n[2] * loc.sum[2];
    let arc = arc_of(p, q);
    let (u, v) = (arc[1], arc[3]);
    let mut ei = 0.0;
    for e in &loc.ex {
        let (r, _) = edge_term(p, u, e);
        ei += r * r;
    }
    for e in &loc.ey {
        let (r, _) = edge_term(q, v, e);
        ei += r * r;
    }
    (rd * rd - 2.0 * wt.lambda * ns + wt.mu * ei, n, arc)
}

/// An accepted update of one pixel: normal, arcs (which give the gradient) and its change.
#[derive(Clone, Copy)]
struct Moved {
    n: [f32; 3],
    arc: [f32; 4],
    /// `|ΔN|` (chord).
    change: f32,
}

/// `|a − b|` of two normals.
#[inline(always)]
fn chord(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// The Gauss–Newton step of one pixel at gradient `(p, q)`, whose normal
/// `n` and arcs' cosines `(u, v)` are given: `(Δp, Δq, f0, ok)`, `f0` its
/// part of `E` now, `ok` false when the 2×2 system is not positive definite.
#[inline(always)]
fn newton_step(
    p: f32,
    q: f32,
    n: [f32; 3],
    (u, v): (f32, f32),
    loc: &Local,
    wt: &Weights,
) -> (f32, f32, f32, bool) {
    let l = wt.light;
    let ig = n[2];
    let nl = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
    let active = !(loc.shadow && nl <= 0.0);
    let rd = if active { nl - loc.y } else { 0.0 };
    let jp = (l[0] - nl * n[0]) * ig;
    let jq = (l[1] - nl * n[1]) * ig;
    let ns = n[0] * loc.sum[0] + n[1] * loc.sum[1] + n[2] * loc.sum[2];
    let sp = (loc.sum[0] - ns * n[0]) * ig;
    let sq = (loc.sum[1] - ns * n[1]) * ig;
    let ig2 = ig * ig;
    let lam = wt.lambda;
    let a = if active { 1.0 } else { 0.0 };
    let mut gp = a * rd * jp - lam * sp;
    let mut gq = a * rd * jq - lam * sq;
    let mut hpp = a * jp * jp + lam * loc.degree * (1.0 - n[0] * n[0]) * ig2;
    let hpq = a * jp * jq - lam * loc.degree * n[0] * n[1] * ig2;
    let mut hqq = a * jq * jq + lam * loc.degree * (1.0 - n[1] * n[1]) * ig2;
    let mut ei = 0.0;
    for e in &loc.ex {
        let (r, d) = edge_term(p, u, e);
        gp += wt.mu * r * d;
        hpp += wt.mu * d * d;
        ei += r * r;
    }
    for e in &loc.ey {
        let (r, d) = edge_term(q, v, e);
        gq += wt.mu * r * d;
        hqq += wt.mu * d * d;
        ei += r * r;
    }
    let f0 = rd * rd - 2.0 * lam * ns + wt.mu * ei;
    // Trials are compared with the energy plus its rounding error (near
    // convergence a step changes `E` by less than `f32` resolves).
    let f0 = f0 + ROUNDING_ULPS * f32::EPSILON * (rd * rd + 2.0 * lam * ns.abs() + wt.mu * ei);
    let eps = 1e-9 + 1e-6 * (hpp + hqq);
    let (hpp, hqq) = (hpp + eps, hqq + eps);
    let det = hpp * hqq - hpq * hpq;
    // `det > 0` is false for NaN too.
    let id = 1.0 / det;
    let dp = -(hqq * gp - hpq * gq) * id;
    let dq = -(-hpq * gp + hpp * gq) * id;
    (dp, dq, f0, det > 0.0)
}

/// Damped Gauss–Newton with backtracking on one pixel at gradient `(p, q)`,
/// whose normal `n` and arcs' cosines `(u, v)` are given (they are stored);
/// `None` if no step lowers its part of `E` (or the accepted one leaves the
/// gradient as it was, clamped). One step per visit: a second
/// one changed neither the outer iterations nor the result, and cost a third
/// of the time. The sweep runs it [`LANES`] pixels at a time
/// (`update_lanes`, on the same `newton_step` and `local_eval`); this is
/// its reference for the trial sequence in the tests.
#[cfg(test)]
#[inline(always)]
fn update_pixel(
    p: f32,
    q: f32,
    n: [f32; 3],
    uv: (f32, f32),
    loc: &Local,
    wt: &Weights,
) -> Option<Moved> {
    let (dp, dq, f0, ok) = newton_step(p, q, n, uv, loc, wt);
    if !ok {
        return None;
    }
    let mut t = 1.0;
    for _ in 0..HALVINGS {
        let np = (p + t * dp).clamp(-P_MAX, P_MAX);
        let nq = (q + t * dq).clamp(-P_MAX, P_MAX);
        let (e, nn, arc) = local_eval(np, nq, loc, wt);
        if e <= f0 {
            return (np != p || nq != q).then(|| Moved {
                n: nn,
                arc,
                change: chord(nn, n),
            });
        }
        t *= 0.5;
    }
    None
}

/// Pixels updated together by the sweep: the backtracking's divisions and
/// roots then run in vector registers.
const LANES: usize = 16;

/// The inputs of [`LANES`] pixels' updates, one array per field (so the
/// lanes load as vectors); a lane with `free` false is inert (its values are
/// harmless defaults and it is never accepted).
#[derive(Clone, Copy)]
struct Lanes {
    free: [bool; LANES],
    /// The arcs `[sin α, cos α, sin β, cos β]`: `p = sin α / cos α`.
    arc: [[f32; LANES]; 4],
    n: [[f32; LANES]; 3],
    y: [f32; LANES],
    shadow: [bool; LANES],
    sum: [[f32; LANES]; 3],
    degree: [f32; LANES],
    /// Edges left, right, up, down; fields `on, dz, s, c`.
    edge: [[[f32; LANES]; 4]; 4],
}

/// Lane `l` of one edge's `(on, dz, s, c)` arrays.
#[inline(always)]
fn lane_edge(e: &[[f32; LANES]; 4], l: usize) -> Edge {
    Edge {
        on: e[0][l],
        dz: e[1][l],
        s: e[2][l],
        c: e[3][l],
    }
}

impl Default for Lanes {
    fn default() -> Self {
        Self {
            free: [false; LANES],
            arc: [[0.0; LANES], [1.0; LANES], [0.0; LANES], [1.0; LANES]],
            n: [[0.0; LANES], [0.0; LANES], [1.0; LANES]],
            y: [0.0; LANES],
            shadow: [false; LANES],
            sum: [[0.0; LANES]; 3],
            degree: [0.0; LANES],
            edge: [[[0.0; LANES]; 4]; 4],
        }
    }
}

impl Lanes {
    /// Lane `l`'s pixel: `(p, q, n, (u, v), local data)`.
    #[inline(always)]
    fn pixel(&self, l: usize) -> (f32, f32, [f32; 3], (f32, f32), Local) {
        let e = |k: usize| lane_edge(&self.edge[k], l);
        let arc = [
            self.arc[0][l],
            self.arc[1][l],
            self.arc[2][l],
            self.arc[3][l],
        ];
        let (p, q) = gradient_of(arc);
        (
            p,
            q,
            [self.n[0][l], self.n[1][l], self.n[2][l]],
            (arc[1], arc[3]),
            Local {
                y: self.y[l],
                shadow: self.shadow[l],
                sum: [self.sum[0][l], self.sum[1][l], self.sum[2][l]],
                degree: self.degree[l],
                ex: [e(0), e(1)],
                ey: [e(2), e(3)],
            },
        )
    }

    /// Sets lane `l` to a free pixel of arcs `arc` and normal `n` (the
    /// tests' way in; the sweep writes the lanes in [`fill_lanes`]).
    #[cfg(test)]
    fn set(&mut self, l: usize, arc: [f32; 4], n: [f32; 3], loc: &Local) {
        self.free[l] = true;
        for (c, &a) in arc.iter().enumerate() {
            self.arc[c][l] = a;
        }
        for (c, (&nc, &sc)) in n.iter().zip(&loc.sum).enumerate() {
            self.n[c][l] = nc;
            self.sum[c][l] = sc;
        }
        (self.y[l], self.shadow[l], self.degree[l]) = (loc.y, loc.shadow, loc.degree);
        for (k, e) in [loc.ex[0], loc.ex[1], loc.ey[0], loc.ey[1]]
            .iter()
            .enumerate()
        {
            self.edge[k][0][l] = e.on;
            self.edge[k][1][l] = e.dz;
            self.edge[k][2][l] = e.s;
            self.edge[k][3][l] = e.c;
        }
    }
}

/// `update_pixel` (the tests' reference) for every lane of `x`, bit for bit:
/// the Newton steps, then each trial of the backtracking (the same sequence
/// each pixel takes alone) for all lanes at once, until no lane is left open.
// The first target the CPU has wins (multiversion checks them in order):
// the widest comes first.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn update_lanes(x: &Lanes, wt: &Weights) -> [Option<Moved>; LANES] {
    // Short loops over the lanes, each calling the one-pixel functions, so
    // that the compiler turns each into vector instructions (they have no
    // branches, only selects).
    let mut dp = [0f32; LANES];
    let mut dq = [0f32; LANES];
    let mut f0 = [0f32; LANES];
    let mut live = [false; LANES];
    let mut p = [0f32; LANES];
    let mut q = [0f32; LANES];
    for l in 0..LANES {
        let (pl, ql, n, uv, loc) = x.pixel(l);
        (p[l], q[l]) = (pl, ql);
        let (a, b, f, ok) = newton_step(pl, ql, n, uv, &loc, wt);
        (dp[l], dq[l], f0[l]) = (a, b, f);
        live[l] = ok && x.free[l];
    }
    // The full step, then the halvings, for every lane at once, until no
    // lane is open (with `ROUNDING_ULPS`, 0.05 % of the lanes need a
    // halving). A lane takes the first trial that does not raise its energy
    // beyond rounding, as `update_pixel` does.
    let mut out = [None; LANES];
    let mut open = live;
    let mut t = 1.0f32;
    for _ in 0..HALVINGS {
        let mut np = [0f32; LANES];
        let mut nq = [0f32; LANES];
        let mut nn = [[0f32; LANES]; 3];
        let mut na = [[0f32; LANES]; 4];
        let mut take = [false; LANES];
        let mut change = [0f32; LANES];
        for l in 0..LANES {
            let loc = x.pixel(l).4;
            np[l] = (p[l] + t * dp[l]).clamp(-P_MAX, P_MAX);
            nq[l] = (q[l] + t * dq[l]).clamp(-P_MAX, P_MAX);
            let (e, n, arc) = local_eval(np[l], nq[l], &loc, wt);
            for c in 0..3 {
                nn[c][l] = n[c];
            }
            for c in 0..4 {
                na[c][l] = arc[c];
            }
            take[l] = open[l] && e <= f0[l];
            change[l] = chord(n, [x.n[0][l], x.n[1][l], x.n[2][l]]);
        }
        for l in 0..LANES {
            if take[l] {
                out[l] = (np[l] != p[l] || nq[l] != q[l]).then(|| Moved {
                    n: [nn[0][l], nn[1][l], nn[2][l]],
                    arc: [na[0][l], na[1][l], na[2][l], na[3][l]],
                    change: change[l],
                });
                open[l] = false;
            }
        }
        if !open.iter().any(|&o| o) {
            break;
        }
        t *= 0.5;
    }
    out
}

/// The Eq. 16 edge flags of a level: right and down, split layout.
pub struct Edges {
    /// Edge to the right exists.
    pub r: Split<bool>,
    /// Edge down exists.
    pub d: Split<bool>,
}

/// One red-black N sweep; returns Σ |ΔN| over the level (radians, chord).
pub fn n_sweep(field: &Field, edges: &Edges, st: &mut State, wt: &Weights) -> f64 {
    let (hw, h) = (field.y.hw, field.y.h);
    if hw == 0 {
        return 0.0;
    }
    let mut change = 0.0;
    for c in 0..2 {
        let o = 1 - c;
        let [n0, n1] = &mut st.n.c;
        let (nm, no): (&mut Vec<[f32; 3]>, &Vec<[f32; 3]>) =
            if c == 0 { (n0, n1) } else { (n1, n0) };
        let [a0, a1] = &mut st.arc.c;
        let (am, ao): (&mut Vec<[f32; 4]>, &Vec<[f32; 4]>) =
            if c == 0 { (a0, a1) } else { (a1, a0) };
        let z = &st.z;
        let rows: Vec<f64> = nm
            .par_chunks_mut(hw)
            .zip(am.par_chunks_mut(hw))
            .enumerate()
            .with_min_len(super::split::rows_per_task(hw))
            .map(|(y, (nrow, arow))| {
                let t = shift(c, y);
                let fl = field.flags.row(c, y);
                let yv = field.y.row(c, y);
                let dg = field.degree.row(c, y);
                let zs = z.row(c, y);
                let zo = z.row(o, y);
                let nor = &no[y * hw..(y + 1) * hw];
                let aor = &ao[y * hw..(y + 1) * hw];
                let er_s = edges.r.row(c, y);
                let er_o = edges.r.row(o, y);
                let ed_s = edges.d.row(c, y);
                // The other colour's rows above and below: heights, normals,
                // arcs (and, above, its down edges).
                let rows = |y: usize| {
                    let r = y * hw..(y + 1) * hw;
                    (z.row(o, y), &no[r.clone()], &ao[r])
                };
                let up = (y > 0).then(|| (rows(y - 1), edges.d.row(o, y - 1)));
                let down = (y + 1 < h).then(|| rows(y + 1));
                let row = RowInputs {
                    t,
                    w: field.y.w,
                    fl,
                    yv,
                    dg,
                    zs,
                    zo,
                    nor,
                    aor,
                    er_s,
                    er_o,
                    ed_s,
                    up,
                    down,
                };
                let mut ch = 0.0f64;
                // One set of lanes per row: each chunk clears `free` and
                // writes every field of its free lanes; the other lanes keep
                // stale (finite) values, which are computed and discarded.
                let mut x = Lanes::default();
                let mut k0 = 0;
                while k0 < hw {
                    let m = (hw - k0).min(LANES);
                    fill_lanes(&mut x, &row, k0..k0 + m, arow, nrow);
                    if x.free.iter().any(|&f| f) {
                        let moved = update_lanes(&x, wt);
                        for (l, k) in (k0..k0 + m).enumerate() {
                            if let Some(mv) = moved[l] {
                                ch += f64::from(mv.change);
                                nrow[k] = mv.n;
                                arow[k] = mv.arc;
                            }
                        }
                    }
                    k0 += m;
                }
                ch
            })
            .collect();
        change += rows.iter().sum::<f64>();
    }
    change
}

/// The rows of the inputs one row of the N sweep reads (see [`n_sweep`]):
/// its colour's flags, brightness, degrees and heights; the other colour's
/// heights, normals and arcs in the same row; the right edges of both
/// colours and its own down edges; and the other colour's rows above (with
/// their down edges) and below, where they exist. `t` is the row's shift,
/// `w` the grid's width.
struct RowInputs<'a> {
    t: usize,
    w: usize,
    fl: &'a [u8],
    yv: &'a [f32],
    dg: &'a [f32],
    zs: &'a [f32],
    zo: &'a [f32],
    nor: &'a [[f32; 3]],
    aor: &'a [[f32; 4]],
    er_s: &'a [bool],
    er_o: &'a [bool],
    ed_s: &'a [bool],
    #[allow(clippy::type_complexity)]
    up: Option<((&'a [f32], &'a [[f32; 3]], &'a [[f32; 4]]), &'a [bool])>,
    #[allow(clippy::type_complexity)]
    down: Option<(&'a [f32], &'a [[f32; 3]], &'a [[f32; 4]])>,
}

/// Gathers the free pixels `ks` of a row into the lanes (lane `l` for entry
/// `ks.start + l`): their arcs, normals, data and the four edges to the
/// other colour. Vectorised clones like [`update_lanes`]'s.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn fill_lanes<'a>(
    x: &mut Lanes,
    r: &RowInputs<'a>,
    ks: std::ops::Range<usize>,
    arow: &[[f32; 4]],
    nrow: &[[f32; 3]],
) {
    let hw = r.fl.len();
    // Every row cut to `hw` entries, `k < hw` and `t ≤ 1`, so that the
    // compiler can drop the bounds checks of the loop's ~30 loads.
    let r = &RowInputs {
        t: r.t.min(1),
        w: r.w,
        fl: r.fl,
        yv: &r.yv[..hw],
        dg: &r.dg[..hw],
        zs: &r.zs[..hw],
        zo: &r.zo[..hw],
        nor: &r.nor[..hw],
        aor: &r.aor[..hw],
        er_s: &r.er_s[..hw],
        er_o: &r.er_o[..hw],
        ed_s: &r.ed_s[..hw],
        up: r
            .up
            .map(|((z, n, a), e)| ((&z[..hw], &n[..hw], &a[..hw]), &e[..hw])),
        down: r.down.map(|(z, n, a)| (&z[..hw], &n[..hw], &a[..hw])),
    };
    let (arow, nrow) = (&arow[..hw], &nrow[..hw]);
    x.free = [false; LANES];
    for (l, k) in (ks.start..ks.end.min(hw)).enumerate().take(LANES) {
        if r.fl[k] & FREE == 0 {
            continue;
        }
        // Straight into the lanes (an edge that is off or
        // missing is all zeros, as `Edge::default()`).
        let zi = r.zs[k];
        let mut sum = [0f32; 3];
        let mut add = |v: [f32; 3]| {
            sum[0] += v[0];
            sum[1] += v[1];
            sum[2] += v[2];
        };
        let (kl, kr) = ((k + r.t).checked_sub(1), k + r.t);
        let mut put = |e: usize, on: bool, dz: f32, s: f32, c: f32| {
            let f = |v: f32| if on { v } else { 0.0 };
            x.edge[e][0][l] = f(1.0);
            x.edge[e][1][l] = f(dz);
            x.edge[e][2][l] = f(s);
            x.edge[e][3][l] = f(c);
        };
        match kl {
            Some(kl) => {
                add(r.nor[kl]);
                let a = r.aor[kl];
                put(0, r.er_o[kl], zi - r.zo[kl], a[0], a[1]);
            }
            None => put(0, false, 0.0, 0.0, 0.0),
        }
        if kr < hw && (2 * k + r.t + 1) < r.w {
            add(r.nor[kr]);
            let a = r.aor[kr];
            put(1, r.er_s[k], r.zo[kr] - zi, a[0], a[1]);
        } else {
            put(1, false, 0.0, 0.0, 0.0);
        }
        match r.up {
            Some(((zu, nu, au), eu)) => {
                add(nu[k]);
                let a = au[k];
                put(2, eu[k], zu[k] - zi, a[2], a[3]);
            }
            None => put(2, false, 0.0, 0.0, 0.0),
        }
        match r.down {
            Some((zd, nd, ad)) => {
                add(nd[k]);
                let a = ad[k];
                put(3, r.ed_s[k], zi - zd[k], a[2], a[3]);
            }
            None => put(3, false, 0.0, 0.0, 0.0),
        }
        x.free[l] = true;
        for (plane, v) in x.arc.iter_mut().zip(arow[k]) {
            plane[l] = v;
        }
        for ((plane, sp), (v, sv)) in
            x.n.iter_mut()
                .zip(&mut x.sum)
                .zip(nrow[k].into_iter().zip(sum))
        {
            plane[l] = v;
            sp[l] = sv;
        }
        x.y[l] = r.yv[k];
        x.shadow[l] = r.fl[k] & SHADOWED != 0;
        x.degree[l] = r.dg[k];
    }
}

/// The energy terms `(data, smoothness, Eq. 16)` of a state (unweighted
/// sums), the Eq. 16 term from the steps `(qx, qy)` of the state's arcs
/// ([`HeightSystem::steps_into`]).
pub fn energy_terms(
    field: &Field,
    sys: &HeightSystem,
    st: &State,
    (qx, qy): (&Split<f32>, &Split<f32>),
    light: [f32; 3],
) -> [f64; 3] {
    let (w, h) = (field.y.w, field.y.h);
    // Row by row in the split layout: pixel `k` of colour `c` is `x = 2k + t`,
    // its right neighbour entry `k + t` of the other colour's row, its lower
    // one entry `k` of the other colour's next row.
    let rows: Vec<[f64; 2]> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut acc = [0f64; 2];
            for c in 0..2 {
                let o = 1 - c;
                let row = EnergyRow {
                    t: shift(c, y),
                    w,
                    fl: field.flags.row(c, y),
                    yv: field.y.row(c, y),
                    n: st.n.row(c, y),
                    fr: field.flags.row(o, y),
                    nr: st.n.row(o, y),
                    below: (y + 1 < h).then(|| (field.flags.row(o, y + 1), st.n.row(o, y + 1))),
                };
                acc = energy_row(&row, light, acc);
            }
            acc
        })
        .collect();
    let (ed, es) = rows
        .iter()
        .fold((0.0, 0.0), |a, r| (a.0 + r[0], a.1 + r[1]));
    [ed, es, sys.energy_steps(&st.z, qx, qy)]
}

/// The rows [`energy_row`] reads: its colour's flags, brightness and
/// normals, the other colour's flags and normals in the same row and, if it
/// exists, in the next row.
struct EnergyRow<'a> {
    t: usize,
    w: usize,
    fl: &'a [u8],
    yv: &'a [f32],
    n: &'a [[f32; 3]],
    fr: &'a [u8],
    nr: &'a [[f32; 3]],
    #[allow(clippy::type_complexity)]
    below: Option<(&'a [u8], &'a [[f32; 3]])>,
}

/// Adds one colour's row to the data and smoothness sums `[ed, es]`, one
/// entry after the other. Vector clones, as the multigrid's rows (the sums
/// stay scalar chains; the rows are cut to one length so that their loads
/// lose their bounds checks).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn energy_row(r: &EnergyRow, light: [f32; 3], [mut ed, mut es]: [f64; 2]) -> [f64; 2] {
    let hw = r.fl.len();
    let (t, w) = (r.t.min(1), r.w);
    let (yv, n, fr, nr) = (&r.yv[..hw], &r.n[..hw], &r.fr[..hw], &r.nr[..hw]);
    let below = r.below.map(|(f, n)| (&f[..hw], &n[..hw]));
    let mut pair = |n: [f32; 3], ind: bool, m: [f32; 3], fm: u8| {
        if ind || fm & IN_D != 0 {
            let d = [n[0] - m[0], n[1] - m[1], n[2] - m[2]];
            es += f64::from(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        }
    };
    for (k, &f) in r.fl.iter().enumerate() {
        let x = 2 * k + t;
        if x >= w {
            break;
        }
        let nk = n[k];
        let ind = f & IN_D != 0;
        if ind {
            let nl = nk[0] * light[0] + nk[1] * light[1] + nk[2] * light[2];
            let res = if f & SHADOWED != 0 && nl <= 0.0 {
                0.0
            } else {
                nl - yv[k]
            };
            ed += f64::from(res * res);
        }
        if x + 1 < w && k + t < hw {
            pair(nk, ind, nr[k + t], fr[k + t]);
        }
        if let Some((fb, nb)) = below {
            pair(nk, ind, nb[k], fb[k]);
        }
    }
    [ed, es]
}

/// How a level's solve went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LevelReport {
    /// Outer iterations.
    pub outer: usize,
    /// CG iterations of all z steps.
    pub cg: usize,
    /// Mean normal change (degrees) in the last outer iteration.
    pub last_change_deg: f64,
    /// Final total energy.
    pub energy: f64,
    /// Final `(data, smoothness, Eq. 16)` sums.
    pub terms: [f64; 3],
}

/// Runs the outer iterations of one level from `st` (whose `z` should already
/// solve Eq. 16 for its normals).
#[allow(clippy::too_many_arguments)]
pub fn solve_level(
    field: &Field,
    edges: &Edges,
    sys: &mut HeightSystem,
    st: &mut State,
    wt: &Weights,
    tol_deg: f64,
    max_outer: usize,
    in_d: usize,
    mut check: impl FnMut(usize) -> Result<(), NodeError>,
) -> Result<LevelReport, NodeError> {
    let (w, h) = (field.y.w, field.y.h);
    let mut b = Split::filled(w, h, 0f32);
    let (mut qx, mut qy) = (Split::filled(w, h, 0f32), Split::filled(w, h, 0f32));
    let mut rep = LevelReport::default();
    let per = 180.0 / std::f64::consts::PI / in_d.max(1) as f64;
    let mut momentum = Momentum::new(field, st);
    for k in 0..max_outer {
        check(k)?;
        let mut ch = 0.0;
        for _ in 0..N_SWEEPS {
            ch += n_sweep(field, edges, st, wt);
        }
        sys.steps_into(&st.arc, &mut qx, &mut qy);
        sys.rhs_from_steps_into(&qx, &qy, &mut b);
        let r = sys.step(&b, &mut st.z, Z_TOL, Z_STEPS);
        rep.cg += r.iterations;
        rep.outer = k + 1;
        rep.last_change_deg = ch * per;
        // A non-finite change cannot happen with finite inputs; stop rather than loop.
        // At the cap too, the level ends on this iterate, not on an extrapolation.
        if rep.last_change_deg < tol_deg || !rep.last_change_deg.is_finite() || k + 1 == max_outer {
            break;
        }
        // Every iteration: a check every 4th spared a tenth of the time, but
        // an oscillation whose period divides the check's is invisible to it
        // (the parameter-extremes test's `max_iterations` 10⁶ on the worked
        // example then never converged; DECISIONS.md).
        let e = total(energy_terms(field, sys, st, (&qx, &qy), wt.light), wt);
        momentum.extrapolate(field, st, e);
    }
    if rep.outer == 0 {
        sys.steps_into(&st.arc, &mut qx, &mut qy);
    }
    let terms = energy_terms(field, sys, st, (&qx, &qy), wt.light);
    rep.terms = terms;
    rep.energy = total(terms, wt);
    Ok(rep)
}

/// `E` from its terms.
fn total(terms: [f64; 3], wt: &Weights) -> f64 {
    terms[0] + f64::from(wt.lambda) * terms[1] + f64::from(wt.mu) * terms[2]
}

/// Nesterov momentum on the outer iteration, with adaptive restart.
///
/// The outer iteration `T` (an N sweep, then the z step) is a block descent
/// on `E`; the valley along which normals and heights must move together
/// makes its plain iterates `x_(k+1) = T(x_k)` crawl: 500–1800 iterations on
/// every pyramid level of the 20 MP preview's objects. Here each iteration
/// starts from `y_k = x_k + β_t (x_k − x_(k−1))` instead, in the unknowns
/// `(p, q, z)` of the free pixels (the gradients clamped to [`P_MAX`]), with
/// `β_t = (t − 1)/(t + 2)` and `t` the iterations since the last restart;
/// an iteration that raises `E` restarts (`t = 0`: the next starts from its
/// own result). The z step is not over-relaxed: an over-relaxed step
/// makes the iteration oscillate, and momentum then restarts every few
/// iterations. Measured on the preview: 5–11× fewer
/// iterations on the coarse levels, 2–3× on the finest, at equal or lower
/// energies (DECISIONS.md).
struct Momentum {
    /// `(p, q)` of the last iterate (free pixels; others unused).
    pq: Split<(f32, f32)>,
    /// `z` of the last iterate.
    z: Split<f32>,
    /// `E` of the last iterate.
    e: f64,
    /// Iterations since the last restart.
    t: usize,
}

impl Momentum {
    fn new(field: &Field, st: &mut State) -> Self {
        let mut m = Self {
            pq: Split::filled(field.y.w, field.y.h, (0.0, 0.0)),
            z: st.z.clone(),
            e: f64::INFINITY,
            t: 0,
        };
        m.remember(field, st, 0.0);
        m
    }

    /// Takes the new iterate `st` of energy `e`, remembers it, and moves `st`
    /// on to the next starting point.
    fn extrapolate(&mut self, field: &Field, st: &mut State, e: f64) {
        self.t = if e > self.e { 0 } else { self.t + 1 };
        self.e = e;
        let t = self.t as f32;
        self.remember(field, st, (t - 1.0).max(0.0) / (t + 2.0));
    }

    /// Stores the state's gradients and heights as the last iterate and,
    /// when `beta > 0`, moves the state `beta` times its step from the
    /// iterate remembered before (with `beta = 0` the state is left as it is).
    fn remember(&mut self, field: &Field, st: &mut State, beta: f32) {
        let hw = st.arc.hw;
        for c in 0..2 {
            st.n.c[c]
                .par_chunks_mut(hw)
                .zip(st.arc.c[c].par_chunks_mut(hw))
                .zip(self.pq.c[c].par_chunks_mut(hw))
                .zip(field.flags.c[c].par_chunks(hw))
                .for_each(|(((n, arc), pq), flags)| {
                    if beta > 0.0 {
                        extrapolate_row(n, arc, pq, flags, beta);
                    } else {
                        for ((a, pq), f) in arc.iter().zip(pq).zip(flags) {
                            if f & FREE != 0 {
                                *pq = gradient_of(*a);
                            }
                        }
                    }
                });
            st.z.c[c]
                .par_chunks_mut(hw)
                .zip(self.z.c[c].par_chunks_mut(hw))
                .for_each(|(z, z0)| {
                    for (z, z0) in z.iter_mut().zip(z0) {
                        let z1 = *z;
                        if beta > 0.0 {
                            *z = z1 + beta * (z1 - *z0);
                        }
                        *z0 = z1;
                    }
                });
        }
    }
}

/// One row of [`Momentum::remember`] with `beta > 0`: for each free pixel,
/// `pq ← (p, q)` of its arcs and the state moved to
/// `(p, q) + beta ((p, q) − pq_old)`, clamped. Sixteen pixels at a time, so
/// that the divisions and roots run in vector registers.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn extrapolate_row(
    n: &mut [[f32; 3]],
    arc: &mut [[f32; 4]],
    pq: &mut [(f32, f32)],
    flags: &[u8],
    beta: f32,
) {
    for (((n, arc), pq), flags) in n
        .chunks_mut(LANES)
        .zip(arc.chunks_mut(LANES))
        .zip(pq.chunks_mut(LANES))
        .zip(flags.chunks(LANES))
    {
        // Chunks outside the segment (the crop's margin) have nothing to move.
        if flags.iter().all(|f| f & FREE == 0) {
            continue;
        }
        let m = n.len();
        // In planes, over all the lanes (the tail's are inert), so that the
        // loop is vectorised.
        let mut a = [[0f32; LANES], [1.0; LANES], [0.0; LANES], [1.0; LANES]];
        let mut old = [[0f32; LANES]; 2];
        for l in 0..m {
            for c in 0..4 {
                a[c][l] = arc[l][c];
            }
            (old[0][l], old[1][l]) = pq[l];
        }
        let mut nn = [[0f32; LANES]; 3];
        let mut na = [[0f32; LANES]; 4];
        let mut p1 = [[0f32; LANES]; 2];
        for l in 0..LANES {
            let (p, q) = gradient_of([a[0][l], a[1][l], a[2][l], a[3][l]]);
            (p1[0][l], p1[1][l]) = (p, q);
            let p = (p + beta * (p - old[0][l])).clamp(-P_MAX, P_MAX);
            let q = (q + beta * (q - old[1][l])).clamp(-P_MAX, P_MAX);
            let (n, arc) = (normal_of(p, q), arc_of(p, q));
            for c in 0..3 {
                nn[c][l] = n[c];
            }
            for c in 0..4 {
                na[c][l] = arc[c];
            }
        }
        for l in 0..m {
            if flags[l] & FREE != 0 {
                pq[l] = (p1[0][l], p1[1][l]);
                n[l] = [nn[0][l], nn[1][l], nn[2][l]];
                arc[l] = [na[0][l], na[1][l], na[2][l], na[3][l]];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rilievo_synth::rng::SplitMix64;

    /// A random pixel update problem: gradients up to the clamp, shadowed or
    /// not, edges on or off, saturated arcs among them.
    fn random_lanes(rng: &mut SplitMix64) -> Lanes {
        let mut x = Lanes::default();
        let mut r = |lo: f64, hi: f64| rng.range(lo, hi) as f32;
        for l in 0..LANES {
            let big = r(0.0, 1.0) < 0.2;
            let (p, q) = if big {
                (r(-P_MAX as f64, P_MAX as f64), r(-30.0, 30.0))
            } else {
                (r(-2.0, 2.0), r(-2.0, 2.0))
            };
            let arc = arc_of(p, q);
            let edge = |r: &mut dyn FnMut(f64, f64) -> f32| {
                if r(0.0, 1.0) < 0.15 {
                    Edge::default()
                } else {
                    let (pp, qq) = (r(-5.0, 5.0), r(-5.0, 5.0));
                    let a = arc_of(pp, qq);
                    Edge {
                        on: 1.0,
                        dz: r(-4.0, 4.0),
                        s: a[0],
                        c: a[1],
                    }
                }
            };
            let ex = [edge(&mut r), edge(&mut r)];
            let ey = [edge(&mut r), edge(&mut r)];
            let loc = Local {
                y: r(0.0, 1.0),
                shadow: r(0.0, 1.0) < 0.3,
                sum: [r(-2.0, 2.0), r(-2.0, 2.0), r(0.0, 4.0)],
                degree: [2.0, 3.0, 4.0][(r(0.0, 2.999)) as usize],
                ex,
                ey,
            };
            if r(0.0, 1.0) < 0.9 {
                x.set(l, arc, normal_of(p, q), &loc);
            }
        }
        x
    }

    #[test]
    fn lanes_update_bit_for_bit_as_one_pixel() {
        let mut rng = SplitMix64::new(0x5eed);
        let (mut moved, mut refused) = (0, 0);
        for case in 0..4000 {
            let x = random_lanes(&mut rng);
            let light = normal_of(0.4 * (case % 5) as f32 - 0.8, 0.3);
            let wt = Weights {
                lambda: [0.5, 2.25, 4.0][case % 3],
                mu: MU,
                light,
            };
            let got = update_lanes(&x, &wt);
            for (l, &got) in got.iter().enumerate() {
                let (p, q, n, uv, loc) = x.pixel(l);
                let want = x.free[l]
                    .then(|| update_pixel(p, q, n, uv, &loc, &wt))
                    .flatten();
                match (got, want) {
                    (None, None) => refused += usize::from(x.free[l]),
                    (Some(g), Some(w)) => {
                        let bits = |m: Moved| {
                            [
                                m.n[0], m.n[1], m.n[2], m.arc[0], m.arc[1], m.arc[2], m.arc[3],
                                m.change,
                            ]
                            .map(f32::to_bits)
                        };
                        assert_eq!(bits(g), bits(w), "case {case} lane {l}");
                        moved += 1;
                    }
                    (g, w) => panic!(
                        "case {case} lane {l}: lanes {:?}, pixel {:?}",
                        g.map(|m| m.arc),
                        w.map(|m| m.arc)
                    ),
                }
            }
        }
        // The cases exercise acceptance and refusal both.
        assert!(
            moved > 10_000 && refused > 100,
            "{moved} moved, {refused} refused"
        );
    }
}
