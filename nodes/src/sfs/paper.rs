//! Mode `paper`: the literal method of §2.3.3. Unnormalised normals minimise
//! `E = Σ_D (Yᵢ − Nᵢ·L)² + λ Σ_pairs |Nᵢ − Nⱼ|²` (Eq. 11, a quadratic form,
//! Eq. 12); each free pixel's update solves `(L Lᵀ + λ dᵢ I) Nᵢ = Yᵢ L + λ Σⱼ Nⱼ`
//! in closed form (Sherman–Morrison: `N = (b − L (L·b)/(λd + 1)) / (λd)`),
//! over-relaxed (SOR) in red-black order; the constraints of Eqs. 13–15 fix
//! the other pixels. The normals are normalised at the end (`n_z ≥ 0`).
//!
//! Exact when the light is frontal; with oblique light its normalised
//! minimiser is biased (SPEC §5.12: 9–28° on a sphere lit 15–45° off axis),
//! which is why it is not the default.
//!
//! **Multigrid.** SOR alone needs thousands of sweeps at oblique light (the
//! low frequencies of the smoothness term), so the node solves the same
//! system by multigrid ([`solve_multigrid`]). In an orthonormal basis
//! `(L̂, e₂, e₃)` the system decouples (`L Lᵀ` only acts along `L̂`, the
//! smoothness term is rotation invariant): the component along the light
//! solves the screened Poisson equation `(1 + λdᵢ) uᵢ − λ Σⱼ uⱼ = Yᵢ`, the
//! two across it the discrete Laplace equation `dᵢ uᵢ − Σⱼ uⱼ = 0`, all
//! three with the fixed pixels (Eqs. 13–15) as Dirichlet values. Each is a
//! weighted graph Laplacian plus a diagonal, solved by conjugate gradients
//! preconditioned by a multigrid V-cycle ([`super::multigrid`]) whose
//! smoother, red-black Gauss–Seidel, *is* the closed-form per-pixel update
//! above (with `ω = 1`) written in that basis. [`solve`] keeps the literal
//! SOR iteration for comparison (tested to reach the same normals).

use rayon::prelude::*;

use super::coupled::{FREE, Field, IN_D};
use super::multigrid::{DOWN, Fine, LEFT, Multigrid, RIGHT, UP};
use super::split::{Split, shift};
use crate::node::NodeError;

/// Over-relaxation factor.
pub const OMEGA: f32 = 1.9;

/// One SOR sweep (red then black); returns Σ |ΔN| (chord).
pub fn sor_sweep(field: &Field, n: &mut Split<[f32; 3]>, lambda: f32, light: [f32; 3]) -> f64 {
    let (hw, h, w) = (field.y.hw, field.y.h, field.y.w);
    if hw == 0 {
        return 0.0;
    }
    let l = light;
    let mut change = 0.0;
    for c in 0..2 {
        let [n0, n1] = &mut n.c;
        let (nm, no): (&mut Vec<[f32; 3]>, &Vec<[f32; 3]>) =
            if c == 0 { (n0, n1) } else { (n1, n0) };
        let rows: Vec<f64> = nm
            .par_chunks_mut(hw)
            .enumerate()
            .with_min_len(super::split::rows_per_task(hw))
            .map(|(y, row)| {
                let t = shift(c, y);
                let fl = field.flags.row(c, y);
                let yv = field.y.row(c, y);
                let dg = field.degree.row(c, y);
                let nor = &no[y * hw..(y + 1) * hw];
                let mut ch = 0.0f64;
                for k in 0..hw {
                    if fl[k] & FREE == 0 {
                        continue;
                    }
                    let mut s = [0f32; 3];
                    let mut add = |v: [f32; 3]| {
                        s[0] += v[0];
                        s[1] += v[1];
                        s[2] += v[2];
                    };
                    if k + t >= 1 {
                        add(nor[k + t - 1]);
                    }
                    if k + t < hw && 2 * k + t + 1 < w {
                        add(nor[k + t]);
                    }
                    if y > 0 {
                        add(no[(y - 1) * hw + k]);
                    }
                    if y + 1 < h {
                        add(no[(y + 1) * hw + k]);
                    }
                    let ld = lambda * dg[k];
                    let b = [
                        yv[k] * l[0] + lambda * s[0],
                        yv[k] * l[1] + lambda * s[1],
                        yv[k] * l[2] + lambda * s[2],
                    ];
                    let lb = (b[0] * l[0] + b[1] * l[1] + b[2] * l[2]) / (ld + 1.0);
                    let old = row[k];
                    let mut d2 = 0.0;
                    let mut nn = old;
                    for i in 0..3 {
                        let gs = (b[i] - l[i] * lb) / ld;
                        let dn = OMEGA * (gs - old[i]);
                        nn[i] = old[i] + dn;
                        d2 += dn * dn;
                    }
                    row[k] = nn;
                    ch += f64::from(d2.sqrt());
                }
                ch
            })
            .collect();
        change += rows.iter().sum::<f64>();
    }
    change
}

/// The paper's energy (Eq. 11) of unnormalised normals.
pub fn energy(field: &Field, n: &Split<[f32; 3]>, lambda: f32, light: [f32; 3]) -> f64 {
    let (w, h) = (field.y.w, field.y.h);
    let rows: Vec<f64> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut e = 0f64;
            for x in 0..w {
                let ind = field.flags.get(x, y) & IN_D != 0;
                let v = n.get(x, y);
                if ind {
                    let r =
                        field.y.get(x, y) - (v[0] * light[0] + v[1] * light[1] + v[2] * light[2]);
                    e += f64::from(r * r);
                }
                let mut pair = |x2: usize, y2: usize| {
                    if ind || field.flags.get(x2, y2) & IN_D != 0 {
                        let m = n.get(x2, y2);
                        let d = [v[0] - m[0], v[1] - m[1], v[2] - m[2]];
                        e += f64::from(lambda * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]));
                    }
                };
                if x + 1 < w {
                    pair(x + 1, y);
                }
                if y + 1 < h {
                    pair(x, y + 1);
                }
            }
            e
        })
        .collect();
    rows.iter().sum()
}

/// SOR to convergence: stops when the mean change over D in one sweep is
/// below `tol_deg` (degrees, as a chord) or after `max_sweeps`. Returns the
/// sweeps run and the last mean change.
#[allow(clippy::too_many_arguments)]
pub fn solve(
    field: &Field,
    n: &mut Split<[f32; 3]>,
    lambda: f32,
    light: [f32; 3],
    tol_deg: f64,
    max_sweeps: usize,
    in_d: usize,
    mut check: impl FnMut(usize) -> Result<(), NodeError>,
) -> Result<(usize, f64), NodeError> {
    let per = 180.0 / std::f64::consts::PI / in_d.max(1) as f64;
    let mut last = 0.0;
    for s in 0..max_sweeps {
        check(s)?;
        last = sor_sweep(field, n, lambda, light) * per;
        if last < tol_deg {
            return Ok((s + 1, last));
        }
    }
    Ok((max_sweeps, last))
}

/// An orthonormal basis whose first vector is `l` (unit).
fn basis(l: [f32; 3]) -> [[f32; 3]; 3] {
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    // The axis least aligned with l gives a well-conditioned second vector.
    let axis = if l[0].abs() <= l[1].abs() && l[0].abs() <= l[2].abs() {
        [1.0, 0.0, 0.0]
    } else if l[1].abs() <= l[2].abs() {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let e2 = cross(l, axis);
    let n2 = (e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2]).sqrt();
    let e2 = e2.map(|c| c / n2);
    [l, e2, cross(l, e2)]
}

/// How a multigrid solve went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MultigridReport {
    /// Conjugate-gradient iterations, summed over the three components.
    pub iterations: usize,
    /// Largest final relative residual of the three.
    pub relative_residual: f64,
    /// Mean change of the (unnormalised) normals over D from the start, degrees (chord).
    pub change_deg: f64,
}

/// Relative residual (`‖b − A u‖ ≤ tol·‖b‖`) at which a component's solve
/// stops. At 1e-4 the normalised normals are within 0.014° on average and
/// 0.07° at worst of a 1e-8 solve on a 1600 px sphere (0.006° and 0.04° at
/// 1200 px under a 45° light), where the `f32` rounding floor of the
/// comparison is ~0.005° and 0.03°: far below the paper's own bias
/// (degrees) and what a preview's resolution costs. 1e-6 took a third more
/// CG iterations, a quarter more time on a 20 MP painting (DECISIONS.md).
pub const MG_TOLERANCE: f64 = 1e-4;

/// The minimiser of Eq. 11 under the fixed pixels of `field`, by multigrid
/// (see the module doc); `n` holds the fixed normals and the start, and
/// receives the solution. Each component stops at the relative residual
/// `tol` ([`MG_TOLERANCE`] in the node) or after `max_iterations` CG
/// iterations; `check` runs before each (progress, cancellation).
#[allow(clippy::too_many_arguments)]
pub fn solve_multigrid(
    field: &Field,
    n: &mut Split<[f32; 3]>,
    lambda: f32,
    light: [f32; 3],
    tol: f64,
    max_iterations: usize,
    in_d_count: usize,
    mut check: impl FnMut(usize) -> Result<(), NodeError>,
) -> Result<MultigridReport, NodeError> {
    let (w, h) = (field.y.w, field.y.h);
    let free = |x: usize, y: usize| field.flags.get(x, y) & FREE != 0;
    // In units of λ: edges 1 between free pixels, the data term 1/λ on the
    // light component, fixed neighbours as Dirichlet values.
    let code = Split::from_fn(w, h, 0u8, |x, y| {
        if !free(x, y) {
            return 0;
        }
        let bit = |ok: bool, b: u8| if ok { b } else { 0 };
        bit(x + 1 < w && free(x + 1, y), RIGHT)
            | bit(y + 1 < h && free(x, y + 1), DOWN)
            | bit(x > 0 && free(x - 1, y), LEFT)
            | bit(y > 0 && free(x, y - 1), UP)
    });
    // Per free pixel: the sum and the number of its fixed 4-neighbours.
    let mut fixed = Split::filled(w, h, ([0f32; 3], 0f32));
    for y in 0..h {
        for x in 0..w {
            if !free(x, y) {
                continue;
            }
            let (mut s, mut k) = ([0f32; 3], 0f32);
            let (xi, yi) = (x as isize, y as isize);
            for (dx, dy) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)] {
                let (x2, y2) = (xi + dx, yi + dy);
                if x2 < 0 || y2 < 0 || x2 as usize >= w || y2 as usize >= h {
                    continue;
                }
                let (x2, y2) = (x2 as usize, y2 as usize);
                if !free(x2, y2) {
                    let v = n.get(x2, y2);
                    (0..3).for_each(|i| s[i] += v[i]);
                    k += 1.0;
                }
            }
            fixed.set(x, y, (s, k));
        }
    }
    let in_d = |x: usize, y: usize| field.flags.get(x, y) & IN_D != 0;
    let inv_lambda = 1.0 / lambda;
    // Along the light the data term adds 1/λ to the diagonal; the two
    // components across it share one operator.
    let mass = |data: f32| {
        Split::from_fn(w, h, 0.0, |x, y| {
            let d = if in_d(x, y) { data } else { 0.0 };
            if free(x, y) {
                fixed.get(x, y).1 + d
            } else {
                0.0
            }
        })
    };
    let mut along = Multigrid::new(Fine::with_mass(code.clone(), mass(inv_lambda)));
    let mut across = Multigrid::new(Fine::with_mass(code, mass(0.0)));
    let e = basis(light);
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let mut u: [Split<f32>; 3] = std::array::from_fn(|_| Split::filled(w, h, 0f32));
    let mut rep = MultigridReport::default();
    for comp in 0..3 {
        let mut b = Split::filled(w, h, 0f32);
        for y in 0..h {
            for x in 0..w {
                if !free(x, y) {
                    continue;
                }
                let y_data = if comp == 0 && in_d(x, y) {
                    field.y.get(x, y) * inv_lambda
                } else {
                    0.0
                };
                b.set(x, y, dot(fixed.get(x, y).0, e[comp]) + y_data);
                u[comp].set(x, y, dot(n.get(x, y), e[comp]));
            }
        }
        let mg = if comp == 0 { &mut along } else { &mut across };
        let r = mg.solve(&b, &mut u[comp], tol, max_iterations, &mut check)?;
        rep.iterations += r.iterations;
        rep.relative_residual = rep.relative_residual.max(r.relative_residual);
    }
    let mut change = 0f64;
    for y in 0..h {
        for x in 0..w {
            if !free(x, y) {
                continue;
            }
            let c = [u[0].get(x, y), u[1].get(x, y), u[2].get(x, y)];
            let v: [f32; 3] =
                std::array::from_fn(|i| c[0] * e[0][i] + c[1] * e[1][i] + c[2] * e[2][i]);
            let o = n.get(x, y);
            let d = [v[0] - o[0], v[1] - o[1], v[2] - o[2]];
            change += f64::from(dot(d, d).sqrt());
            n.set(x, y, v);
        }
    }
    rep.change_deg = change * 180.0 / std::f64::consts::PI / in_d_count.max(1) as f64;
    Ok(rep)
}

/// Normalises with `n_z ≥ 0` (a zero vector becomes `(0, 0, 1)`).
pub fn normalise(n: [f32; 3]) -> [f32; 3] {
    let v = [n[0], n[1], n[2].max(0.0)];
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if len > 1e-12 && len.is_finite() {
        v.map(|c| c / len)
    } else {
        [0.0, 0.0, 1.0]
    }
}
