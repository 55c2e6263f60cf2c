//! Conjugate gradients preconditioned by a geometric multigrid V-cycle for a
//! weighted graph Laplacian on a (masked) grid — the linear system of the
//! heights-from-normals least squares (Eq. 16), `Aᵀ A z = Aᵀ q`.
//!
//! **Operator.** Every cell has an edge to its right and one to its lower
//! neighbour, each with a weight (0: no edge); `(A z)ᵢ = Σⱼ wᵢⱼ (zᵢ − zⱼ)`.
//! The fine level's weights are 1 on the edges of the domain and 0
//! elsewhere. The system is singular (one constant per connected
//! component); its right-hand side is consistent by construction (every edge
//! adds `+q` to one end and `−q` to the other), which conjugate gradients
//! handles without pinning any pixel.
//!
//! **Hierarchy.** A coarse cell is a 2×2 block of fine cells; its edge to the
//! right (below) has half the summed weights of the fine edges crossing from
//! the block to its neighbour block: the piecewise-constant Galerkin operator
//! `PᵀAP` halved, which is the rediscretisation of the Laplacian at twice the
//! spacing and removes the well-known factor-2 over-stiffness of plain
//! aggregation. Restriction sums the four fine residuals (`Pᵀ`), prolongation
//! copies the coarse correction to the four fine cells (`P`). The smoother is
//! red-black Gauss–Seidel (red then black before the coarse correction, black
//! then red after), so the V-cycle is a symmetric positive (semi-)definite
//! preconditioner. The coarsest level (≤ [`COARSEST_CELLS`]) gets many
//! symmetric sweeps.
//!
//! Everything runs in the checkerboard layout of [`super::split`], parallel
//! over rows within one colour. Each update reads only the other colour, and
//! every reduction is summed in fixed chunks combined in order, so results
//! are bit-identical whatever the number of threads.

use rayon::prelude::*;

use super::split::{Split, rows_per_task, shift};

/// Stop coarsening below this many cells.
pub const COARSEST_CELLS: usize = 256;

/// Factor applied to the coarse edge weights (see the module doc).
const COARSE_SCALE: f32 = 0.5;

/// One level of the hierarchy.
#[derive(Clone, Debug)]
pub struct Level {
    /// Weight of the edge from each cell to its right neighbour.
    pub er: Split<f32>,
    /// Weight of the edge from each cell to its lower neighbour.
    pub ed: Split<f32>,
    /// `Σ weights` of each cell.
    pub diag: Split<f32>,
    /// `1 / Σ weights` of each cell, 0 for a cell without edges.
    pub inv_diag: Split<f32>,
    /// The diagonal term of each cell, if any (see [`Level::with_mass`]).
    mass: Option<Split<f32>>,
    zeros: Vec<f32>,
}

/// The rows `y − 1` and `y + 1` of `a`, or `zeros` beyond the grid.
#[inline(always)]
fn up_down<'a>(
    a: &'a [f32],
    hw: usize,
    h: usize,
    y: usize,
    zeros: &'a [f32],
) -> (&'a [f32], &'a [f32]) {
    let up = if y > 0 {
        &a[(y - 1) * hw..y * hw]
    } else {
        zeros
    };
    let down = if y + 1 < h {
        &a[(y + 1) * hw..(y + 2) * hw]
    } else {
        zeros
    };
    (up, down)
}

/// Σ over the 4 neighbours of `w · z` for row `y` of colour `c`, entry by
/// entry, combined with the entry's own value by `f(k, neighbour_sum)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn row_neighbours(lev: &Level, c: usize, y: usize, zo: &[f32], mut f: impl FnMut(usize, f32)) {
    let (hw, h) = (lev.er.hw, lev.er.h);
    let o = 1 - c;
    let t = shift(c, y);
    let zr = &zo[y * hw..(y + 1) * hw];
    let (zu, zd) = up_down(zo, hw, h, y, &lev.zeros);
    let ers = lev.er.row(c, y);
    let ero = lev.er.row(o, y);
    let eds = lev.ed.row(c, y);
    let edu = if y > 0 {
        lev.ed.row(o, y - 1)
    } else {
        &lev.zeros[..]
    };
    let vert = |k: usize| eds[k] * zd[k] + edu[k] * zu[k];
    if hw == 0 {
        return;
    }
    if t == 1 {
        // left = k, right = k + 1
        for k in 0..hw - 1 {
            f(k, ers[k] * zr[k + 1] + ero[k] * zr[k] + vert(k));
        }
        let k = hw - 1;
        f(k, ero[k] * zr[k] + vert(k));
    } else {
        // left = k − 1, right = k
        f(0, ers[0] * zr[0] + vert(0));
        for k in 1..hw {
            f(k, ers[k] * zr[k] + ero[k - 1] * zr[k - 1] + vert(k));
        }
    }
}

impl Level {
    /// A level of `(A z)ᵢ = mᵢ zᵢ + Σⱼ wᵢⱼ (zᵢ − zⱼ)`: the graph Laplacian plus
    /// a non-negative diagonal `mass` (a screened Poisson operator, or
    /// Dirichlet neighbours eliminated into the diagonal). A cell with
    /// neither edges nor mass is inactive. Coarse levels sum the mass of
    /// their 2×2 blocks (the Galerkin operator of piecewise-constant
    /// prolongation).
    pub fn with_mass(er: Split<f32>, ed: Split<f32>, mass: Split<f32>) -> Self {
        let mut lev = Self::new(er, ed);
        for c in 0..2 {
            lev.diag.c[c]
                .iter_mut()
                .zip(&mut lev.inv_diag.c[c])
                .zip(&mass.c[c])
                .for_each(|((d, inv), &m)| {
                    *d += m;
                    *inv = if *d > 0.0 { 1.0 / *d } else { 0.0 };
                });
        }
        lev.mass = Some(mass);
        lev
    }

    /// A level from its edge weights; the diagonal follows.
    pub fn new(er: Split<f32>, ed: Split<f32>) -> Self {
        let (w, h, hw) = (er.w, er.h, er.hw);
        let mut diag = Split::filled(w, h, 0f32);
        for c in 0..2 {
            let o = 1 - c;
            let (er, ed) = (&er, &ed);
            if hw == 0 {
                continue;
            }
            diag.c[c]
                .par_chunks_mut(hw)
                .enumerate()
                .with_min_len(rows_per_task(hw))
                .for_each(|(y, row)| {
                    let t = shift(c, y);
                    let (ers, eds, ero) = (er.row(c, y), ed.row(c, y), er.row(o, y));
                    for (k, d) in row.iter_mut().enumerate() {
                        let left = if k + t >= 1 { ero[k + t - 1] } else { 0.0 };
                        let up = if y > 0 { ed.row(o, y - 1)[k] } else { 0.0 };
                        *d = ers[k] + eds[k] + left + up;
                    }
                });
        }
        let mut inv_diag = diag.clone();
        for c in 0..2 {
            inv_diag.c[c]
                .iter_mut()
                .for_each(|d| *d = if *d > 0.0 { 1.0 / *d } else { 0.0 });
        }
        Self {
            er,
            ed,
            diag,
            inv_diag,
            mass: None,
            zeros: vec![0.0; hw],
        }
    }

    /// Width and height.
    pub fn size(&self) -> (usize, usize) {
        (self.er.w, self.er.h)
    }

    /// The next coarser level (2×2 blocks).
    pub fn coarsen(&self) -> Level {
        let (w, h, hw) = (self.er.w, self.er.h, self.er.hw);
        let (wc, hc) = (hw, h.div_ceil(2));
        let mut er = Split::filled(wc, hc, 0f32);
        let mut ed = Split::filled(wc, hc, 0f32);
        let _ = w;
        for yc in 0..hc {
            let (y0, y1) = (2 * yc, 2 * yc + 1);
            for xc in 0..wc {
                // Crossing to the right: fine (2X+1, 2Y) black row y0, (2X+1, 2Y+1) red row y1.
                let mut r = self.er.row(1, y0)[xc];
                let mut d = 0.0;
                if y1 < h {
                    r += self.er.row(0, y1)[xc];
                    // Crossing down: fine (2X, 2Y+1) black and (2X+1, 2Y+1) red, row y1.
                    d = self.ed.row(1, y1)[xc] + self.ed.row(0, y1)[xc];
                }
                er.set(xc, yc, COARSE_SCALE * r);
                ed.set(xc, yc, COARSE_SCALE * d);
            }
        }
        match &self.mass {
            None => Level::new(er, ed),
            Some(m) => {
                let mut mc = Split::filled(wc, hc, 0f32);
                restrict(m, &mut mc);
                Level::with_mass(er, ed, mc)
            }
        }
    }

    /// One Gauss–Seidel half-sweep over colour `c`: `z = (b + Σ w z_j) / Σ w`.
    pub fn gs(&self, z: &mut Split<f32>, b: &Split<f32>, c: usize) {
        let hw = self.er.hw;
        if hw == 0 {
            return;
        }
        let [z0, z1] = &mut z.c;
        let (zm, zo): (&mut Vec<f32>, &Vec<f32>) = if c == 0 { (z0, z1) } else { (z1, z0) };
        zm.par_chunks_mut(hw)
            .enumerate()
            .with_min_len(rows_per_task(hw))
            .for_each(|(y, zrow)| {
                let brow = b.row(c, y);
                let inv = self.inv_diag.row(c, y);
                row_neighbours(self, c, y, zo, |k, s| {
                    zrow[k] = (brow[k] + s) * inv[k];
                });
            });
    }

    /// `r = b − A z`.
    pub fn residual(&self, z: &Split<f32>, b: &Split<f32>, r: &mut Split<f32>) {
        self.apply_into(z, r, Some(b));
    }

    /// `out = A z` (with `b`: `out = b − A z`).
    pub fn apply_into(&self, z: &Split<f32>, out: &mut Split<f32>, b: Option<&Split<f32>>) {
        let hw = self.er.hw;
        if hw == 0 {
            return;
        }
        for c in 0..2 {
            let zo = &z.c[1 - c];
            let zs = &z.c[c];
            out.c[c]
                .par_chunks_mut(hw)
                .enumerate()
                .with_min_len(rows_per_task(hw))
                .for_each(|(y, orow)| {
                    let d = self.diag.row(c, y);
                    let zrow = &zs[y * hw..(y + 1) * hw];
                    match b {
                        Some(b) => {
                            let brow = b.row(c, y);
                            row_neighbours(self, c, y, zo, |k, s| {
                                orow[k] = brow[k] - (d[k] * zrow[k] - s);
                            });
                        }
                        None => row_neighbours(self, c, y, zo, |k, s| {
                            orow[k] = d[k] * zrow[k] - s;
                        }),
                    }
                });
        }
    }
}

/// Sums the fine residual over 2×2 blocks into the coarse right-hand side.
fn restrict(fine: &Split<f32>, coarse: &mut Split<f32>) {
    let (hf, hwc, wc) = (fine.h, coarse.hw, coarse.w);
    if hwc == 0 {
        return;
    }
    let [c0, c1] = &mut coarse.c;
    c0.par_chunks_mut(hwc)
        .zip(c1.par_chunks_mut(hwc))
        .enumerate()
        .with_min_len(rows_per_task(hwc))
        .for_each(|(yc, (r0, r1))| {
            let (y0, y1) = (2 * yc, 2 * yc + 1);
            let (a, b) = (fine.row(0, y0), fine.row(1, y0));
            let odd = (y1 < hf).then(|| (fine.row(0, y1), fine.row(1, y1)));
            for xc in 0..wc {
                let mut s = a[xc] + b[xc];
                if let Some((c, d)) = odd {
                    s += c[xc] + d[xc];
                }
                if (xc + yc) & 1 == 0 {
                    r0[xc >> 1] = s;
                } else {
                    r1[xc >> 1] = s;
                }
            }
        });
}

/// Adds the coarse correction to the four fine cells of each block (active cells only).
fn prolong_add(coarse: &Split<f32>, fine: &mut Split<f32>, fine_level: &Level) {
    let hw = fine.hw;
    let hf = fine.h;
    for c in 0..2 {
        let inv = &fine_level.inv_diag.c[c];
        fine.c[c]
            .par_chunks_mut(hw)
            .enumerate()
            .with_min_len(rows_per_task(hw))
            .for_each(|(y, row)| {
                let yc = y / 2;
                let _ = hf;
                let invr = &inv[y * hw..(y + 1) * hw];
                for (xc, (v, &d)) in row.iter_mut().zip(invr).enumerate() {
                    if d > 0.0 {
                        *v += coarse.get(xc, yc);
                    }
                }
            });
    }
}

/// Per-level scratch vectors.
#[derive(Clone, Debug)]
struct Work {
    x: Split<f32>,
    b: Split<f32>,
    r: Split<f32>,
}

/// The multigrid hierarchy and its scratch space.
#[derive(Clone, Debug)]
pub struct Multigrid {
    levels: Vec<Level>,
    work: Vec<Work>,
}

/// How a solve went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    /// Conjugate-gradient iterations.
    pub iterations: usize,
    /// `‖b − A z‖ / ‖b‖` at the end (0 when `b = 0`).
    pub relative_residual: f64,
}

/// Σ a·b in fixed chunks, in f64.
fn dot(a: &Split<f32>, b: &Split<f32>) -> f64 {
    const CHUNK: usize = 1 << 14;
    let mut total = 0.0;
    for c in 0..2 {
        let parts: Vec<f64> = a.c[c]
            .par_chunks(CHUNK)
            .zip(b.c[c].par_chunks(CHUNK))
            .map(|(x, y)| {
                x.iter()
                    .zip(y)
                    .map(|(&u, &v)| f64::from(u) * f64::from(v))
                    .sum::<f64>()
            })
            .collect();
        total += parts.iter().sum::<f64>();
    }
    total
}

/// `y = a·x + y` over both colours.
fn axpy(a: f32, x: &Split<f32>, y: &mut Split<f32>) {
    for c in 0..2 {
        y.c[c]
            .par_chunks_mut(1 << 14)
            .zip(x.c[c].par_chunks(1 << 14))
            .for_each(|(yy, xx)| yy.iter_mut().zip(xx).for_each(|(v, &u)| *v += a * u));
    }
}

impl Multigrid {
    /// The hierarchy over `fine`.
    pub fn new(fine: Level) -> Self {
        let mut levels = vec![fine];
        loop {
            let (w, h) = levels[levels.len() - 1].size();
            if w * h <= COARSEST_CELLS || (w <= 2 && h <= 2) {
                break;
            }
            let next = levels[levels.len() - 1].coarsen();
            levels.push(next);
        }
        let work = levels
            .iter()
            .map(|l| {
                let (w, h) = l.size();
                Work {
                    x: Split::filled(w, h, 0.0),
                    b: Split::filled(w, h, 0.0),
                    r: Split::filled(w, h, 0.0),
                }
            })
            .collect();
        Self { levels, work }
    }

    /// The finest level.
    pub fn fine(&self) -> &Level {
        &self.levels[0]
    }

    /// Number of levels.
    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// `x ≈ A⁻¹ b` by one V-cycle from 0, level `l` (the input is `work[l].b`,
    /// the output `work[l].x`).
    fn vcycle(&mut self, l: usize) {
        let last = self.levels.len() - 1;
        let (lev, rest) = self.levels[l..].split_first().expect("level exists");
        let (wk, wrest) = self.work[l..].split_first_mut().expect("work exists");
        wk.x.c
            .iter_mut()
            .for_each(|v| v.iter_mut().for_each(|x| *x = 0.0));
        if l == last {
            let (w, h) = lev.size();
            let sweeps = 2 * (w + h) + 8;
            for _ in 0..sweeps {
                lev.gs(&mut wk.x, &wk.b, 0);
                lev.gs(&mut wk.x, &wk.b, 1);
            }
            for _ in 0..sweeps {
                lev.gs(&mut wk.x, &wk.b, 1);
                lev.gs(&mut wk.x, &wk.b, 0);
            }
            return;
        }
        lev.gs(&mut wk.x, &wk.b, 0);
        lev.gs(&mut wk.x, &wk.b, 1);
        lev.residual(&wk.x, &wk.b, &mut wk.r);
        restrict(&wk.r, &mut wrest[0].b);
        let _ = rest;
        self.vcycle(l + 1);
        let (lo, hi) = self.work.split_at_mut(l + 1);
        prolong_add(&hi[0].x, &mut lo[l].x, &self.levels[l]);
        let lev = &self.levels[l];
        let wk = &mut self.work[l];
        lev.gs(&mut wk.x, &wk.b, 1);
        lev.gs(&mut wk.x, &wk.b, 0);
    }

    /// `out = M⁻¹ r` (one V-cycle).
    fn precondition(&mut self, r: &Split<f32>, out: &mut Split<f32>) {
        for c in 0..2 {
            self.work[0].b.c[c].copy_from_slice(&r.c[c]);
        }
        self.vcycle(0);
        for c in 0..2 {
            out.c[c].copy_from_slice(&self.work[0].x.c[c]);
        }
    }

    /// Solves `A z = b` from the initial `z` until `‖b − A z‖ ≤ tol·‖b‖` or
    /// `max_iterations`; `check` runs between iterations and may stop the
    /// solve (cancellation).
    pub fn solve<E>(
        &mut self,
        b: &Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
        check: impl FnMut(usize) -> Result<(), E>,
    ) -> Result<SolveReport, E> {
        self.solve_projected(b, z, tol, max_iterations, check, |_| {})
    }

    /// [`Multigrid::solve`] with `project` applied to every preconditioned
    /// residual and residual: for a singular system, the projection onto the
    /// complement of the null space keeps the iteration in the space where
    /// `A` is definite (in `f32` the V-cycle's output drifts along the null
    /// space, and on large grids that drift swamps `p·Ap`).
    pub fn solve_projected<E>(
        &mut self,
        b: &Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
        mut check: impl FnMut(usize) -> Result<(), E>,
        project: impl Fn(&mut Split<f32>),
    ) -> Result<SolveReport, E> {
        let (w, h) = self.levels[0].size();
        let bnorm = dot(b, b).sqrt();
        if bnorm == 0.0 || w * h == 0 {
            return Ok(SolveReport::default());
        }
        let mut r = Split::filled(w, h, 0f32);
        self.levels[0].residual(z, b, &mut r);
        project(&mut r);
        let mut s = Split::filled(w, h, 0f32);
        let mut rnorm = dot(&r, &r).sqrt();
        if rnorm <= tol * bnorm {
            return Ok(SolveReport {
                iterations: 0,
                relative_residual: rnorm / bnorm,
            });
        }
        self.precondition(&r, &mut s);
        project(&mut s);
        let mut p = s.clone();
        let mut ap = Split::filled(w, h, 0f32);
        let mut rs = dot(&r, &s);
        let mut it = 0;
        while it < max_iterations {
            check(it)?;
            self.levels[0].apply_into(&p, &mut ap, None);
            let pap = dot(&p, &ap);
            if pap <= 0.0 || !pap.is_finite() || rs <= 0.0 {
                break;
            }
            let alpha = (rs / pap) as f32;
            axpy(alpha, &p, z);
            axpy(-alpha, &ap, &mut r);
            it += 1;
            rnorm = dot(&r, &r).sqrt();
            if rnorm <= tol * bnorm {
                break;
            }
            project(&mut r);
            self.precondition(&r, &mut s);
            project(&mut s);
            let rs_new = dot(&r, &s);
            let beta = (rs_new / rs) as f32;
            rs = rs_new;
            for c in 0..2 {
                p.c[c]
                    .par_chunks_mut(1 << 14)
                    .zip(s.c[c].par_chunks(1 << 14))
                    .for_each(|(pp, ss)| {
                        pp.iter_mut().zip(ss).for_each(|(v, &u)| *v = u + beta * *v)
                    });
            }
        }
        Ok(SolveReport {
            iterations: it,
            relative_residual: rnorm / bnorm,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_level(w: usize, h: usize, hole: bool) -> Level {
        let inside = |x: usize, y: usize| {
            !(hole && (w / 3..w / 2).contains(&x) && (h / 3..h / 2).contains(&y))
        };
        let er = Split::from_fn(w, h, 0f32, |x, y| {
            f32::from(u8::from(x + 1 < w && inside(x, y) && inside(x + 1, y)))
        });
        let ed = Split::from_fn(w, h, 0f32, |x, y| {
            f32::from(u8::from(y + 1 < h && inside(x, y) && inside(x, y + 1)))
        });
        Level::new(er, ed)
    }

    #[test]
    fn vcycle_contracts_as_a_stationary_iteration() {
        for (w, h, hole) in [(64, 64, false), (101, 77, true)] {
            let mut mg = Multigrid::new(square_level(w, h, hole));
            // A consistent right-hand side: A applied to a smooth field.
            let zt = Split::from_fn(w, h, 0f32, |x, y| {
                ((x as f32) * 0.1).sin() + (y as f32 * 0.07).cos()
            });
            let mut b = Split::filled(w, h, 0f32);
            mg.levels[0].apply_into(&zt, &mut b, None);
            let mut z = Split::filled(w, h, 0f32);
            let mut r = Split::filled(w, h, 0f32);
            let mut e = Split::filled(w, h, 0f32);
            let mut last = dot(&b, &b).sqrt();
            let mut factors = vec![];
            for _ in 0..8 {
                mg.levels[0].residual(&z, &b, &mut r);
                mg.precondition(&r, &mut e);
                axpy(1.0, &e, &mut z);
                mg.levels[0].residual(&z, &b, &mut r);
                let n = dot(&r, &r).sqrt();
                factors.push(n / last);
                last = n;
            }
            eprintln!(
                "{w}x{h} hole {hole}: levels {} factors {factors:.3?}",
                mg.depth()
            );
            assert!(factors[..4].iter().all(|&f| f < 0.4), "{factors:?}");
        }
    }
}
