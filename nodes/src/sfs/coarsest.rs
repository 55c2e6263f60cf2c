//! The exact solve on the multigrid's coarsest level: a banded Cholesky
//! factorisation, built once per hierarchy.
//!
//! The coarsest level has at most [`super::multigrid::COARSEST_CELLS`]
//! cells. Its operator is a weighted graph Laplacian plus a non-negative
//! diagonal (`A = D − W + M`), singular on every connected component without
//! mass (the constants). Each such component gets one *pinned* cell, held at
//! 0, and the rest is factorised as `L Lᵀ`; cells without edges or mass are
//! inactive (0). The solve `x = E A_rr⁻¹ Eᵀ b` (`E` the embedding of the free
//! cells) is a fixed symmetric positive semi-definite map, as a
//! preconditioner's coarse solve must be, and it solves every consistent
//! system exactly (for a component whose right-hand side sums to 0 the pinned
//! equation holds too).
//!
//! The cells are numbered along the level's shorter side, so the bandwidth is
//! `min(w, h)`: a 16 × 16 level factorises in ~35 k flops and solves in ~8 k,
//! where Gauss–Seidel from 0 took `2(w + h) + 8` symmetric sweeps per V-cycle
//! (~37 k cell updates, and 288 parallel dispatches) for a looser answer.

use super::split::Split;

/// The factorised coarsest level.
#[derive(Clone, Debug)]
pub struct Coarsest {
    w: usize,
    h: usize,
    /// Bandwidth.
    b: usize,
    /// Row `i` of `L`: entries `i − b ..= i` at `i (b + 1) + (j + b − i)`.
    l: Vec<f64>,
    /// Cells solved for (not pinned, not inactive), by number.
    free: Vec<bool>,
}

impl Coarsest {
    /// The factorisation of `A = D − W + M` on a `w × h` grid: `right(x, y)`
    /// and `down(x, y)` are the weights of the edges to `(x + 1, y)` and
    /// `(x, y + 1)` (0 at the border), `mass(x, y)` the diagonal term.
    // Band arithmetic: the indices are the algorithm.
    #[allow(clippy::needless_range_loop)]
    pub fn new(
        w: usize,
        h: usize,
        right: impl Fn(usize, usize) -> f64,
        down: impl Fn(usize, usize) -> f64,
        mass: impl Fn(usize, usize) -> f64,
    ) -> Self {
        let n = w * h;
        let b = w.min(h);
        let mut s = Self {
            w,
            h,
            b,
            l: vec![0.0; n * (b + 1)],
            free: vec![false; n],
        };
        // The matrix, band by band (lower part), and the components.
        let mut diag = vec![0.0f64; n];
        let mut has_mass = vec![false; n];
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut edges = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = s.index(x, y);
                let m = mass(x, y);
                diag[i] += m;
                has_mass[i] = m > 0.0;
                for (wt, x2, y2) in [(right(x, y), x + 1, y), (down(x, y), x, y + 1)] {
                    if wt > 0.0 && x2 < w && y2 < h {
                        let j = s.index(x2, y2);
                        diag[i] += wt;
                        diag[j] += wt;
                        edges.push((i.max(j), i.min(j), wt));
                        let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                        parent[ri.max(rj)] = ri.min(rj);
                    }
                }
            }
        }
        // Components with mass are not singular; the others pin their
        // first active cell.
        let mut comp_mass = vec![false; n];
        for i in 0..n {
            let r = root(&mut parent, i);
            comp_mass[r] |= has_mass[i];
        }
        let mut pinned = vec![false; n];
        for i in 0..n {
            let r = root(&mut parent, i);
            if diag[i] > 0.0 && !comp_mass[r] && !pinned[r] {
                pinned[r] = true;
                s.free[i] = false;
                diag[i] = 0.0;
                // Marks the component's pin (the root's flag) and this cell.
                continue;
            }
            s.free[i] = diag[i] > 0.0;
        }
        // `pinned` flags roots; the pinned cells are the active non-free ones.
        let bw = b + 1;
        for i in 0..n {
            if s.free[i] {
                s.l[i * bw + b] = diag[i];
            }
        }
        for (i, j, wt) in edges {
            if s.free[i] && s.free[j] {
                s.l[i * bw + (j + b - i)] -= wt;
            }
        }
        // In place: L Lᵀ = A on the free cells.
        for i in 0..n {
            if !s.free[i] {
                continue;
            }
            let lo = i.saturating_sub(b);
            for j in lo..=i {
                if !s.free[j] {
                    // A dropped pivot's column (the others are 0 already).
                    s.l[i * bw + (j + b - i)] = 0.0;
                    continue;
                }
                let klo = lo.max(j.saturating_sub(b));
                let mut v = s.l[i * bw + (j + b - i)];
                for k in klo..j {
                    v -= s.l[i * bw + (k + b - i)] * s.l[j * bw + (k + b - j)];
                }
                if j == i {
                    // Positive for a positive definite matrix; a rounding
                    // casualty is dropped rather than divided by.
                    if v > 0.0 {
                        s.l[i * bw + b] = v.sqrt();
                    } else {
                        s.free[i] = false;
                        s.l[i * bw..(i + 1) * bw].iter_mut().for_each(|e| *e = 0.0);
                    }
                } else {
                    s.l[i * bw + (j + b - i)] = v / s.l[j * bw + b];
                }
            }
        }
        s
    }

    /// The number of cell `(x, y)`: along the shorter side first.
    fn index(&self, x: usize, y: usize) -> usize {
        if self.w <= self.h {
            y * self.w + x
        } else {
            x * self.h + y
        }
    }

    /// `x = E A_rr⁻¹ Eᵀ b`, with `b(x, y)` the right-hand side.
    #[allow(clippy::needless_range_loop)]
    pub fn solve(&self, b: impl Fn(usize, usize) -> f32, x: &mut Split<f32>) {
        let (w, h, bw) = (self.w, self.h, self.b + 1);
        let n = w * h;
        let mut v = vec![0.0f64; n];
        for y in 0..h {
            for xx in 0..w {
                let i = self.index(xx, y);
                if self.free[i] {
                    v[i] = f64::from(b(xx, y));
                }
            }
        }
        // L y = b, then Lᵀ x = y (non-free entries stay 0 and their
        // columns of L are 0).
        for i in 0..n {
            if !self.free[i] {
                continue;
            }
            let lo = i.saturating_sub(self.b);
            let mut s = v[i];
            for k in lo..i {
                s -= self.l[i * bw + (k + self.b - i)] * v[k];
            }
            v[i] = s / self.l[i * bw + self.b];
        }
        for i in (0..n).rev() {
            if !self.free[i] {
                v[i] = 0.0;
                continue;
            }
            v[i] /= self.l[i * bw + self.b];
            let lo = i.saturating_sub(self.b);
            let vi = v[i];
            for k in lo..i {
                v[k] -= self.l[i * bw + (k + self.b - i)] * vi;
            }
        }
        for y in 0..h {
            for xx in 0..w {
                x.set(xx, y, v[self.index(xx, y)] as f32);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// `A x` for the operator of `Coarsest::new`'s arguments.
    fn apply(
        w: usize,
        h: usize,
        right: &dyn Fn(usize, usize) -> f64,
        down: &dyn Fn(usize, usize) -> f64,
        mass: &dyn Fn(usize, usize) -> f64,
        x: &Split<f32>,
    ) -> Vec<f64> {
        let mut out = vec![0.0; w * h];
        for y in 0..h {
            for xx in 0..w {
                let i = y * w + xx;
                out[i] += mass(xx, y) * f64::from(x.get(xx, y));
                for (wt, x2, y2) in [(right(xx, y), xx + 1, y), (down(xx, y), xx, y + 1)] {
                    if x2 < w && y2 < h {
                        let d = wt * (f64::from(x.get(xx, y)) - f64::from(x.get(x2, y2)));
                        out[i] += d;
                        out[y2 * w + x2] -= d;
                    }
                }
            }
        }
        out
    }

    #[test]
    fn solves_consistent_singular_and_screened_systems_exactly() {
        // Two components (a wall of zero weights at x = 5), irregular
        // weights, an inactive cell; once without mass and once with.
        for (w, h) in [(9, 7), (7, 9), (16, 16), (1, 12)] {
            let right = move |x: usize, y: usize| {
                if x + 1 >= w || x == 4 || (x, y) == (1, 1) {
                    0.0
                } else {
                    0.5 + ((x * 7 + y * 3) % 5) as f64 * 0.25
                }
            };
            let down = move |x: usize, y: usize| {
                if y + 1 >= h || (x, y) == (1, 1) || (x, y + 1) == (1, 1) {
                    0.0
                } else {
                    0.25 + ((x * 5 + y) % 3) as f64 * 0.5
                }
            };
            let right = move |x: usize, y: usize| {
                if (x + 1, y) == (1, 1) {
                    0.0
                } else {
                    right(x, y)
                }
            };
            for screened in [false, true] {
                let mass = move |x: usize, y: usize| {
                    if screened && (x + y).is_multiple_of(4) {
                        0.3
                    } else {
                        0.0
                    }
                };
                let direct = Coarsest::new(w, h, right, down, mass);
                // A consistent right-hand side: A of a known field.
                let truth = Split::from_fn(w, h, 0.0, |x, y| {
                    if (x, y) == (1, 1) {
                        0.0
                    } else {
                        ((x * 3 + y * 5) % 7) as f32 - 3.0
                    }
                });
                let b = apply(w, h, &right, &down, &mass, &truth);
                let mut x = Split::filled(w, h, 0f32);
                direct.solve(|xx, y| b[y * w + xx] as f32, &mut x);
                let ax = apply(w, h, &right, &down, &mass, &x);
                let worst = ax
                    .iter()
                    .zip(&b)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst < 1e-4,
                    "{w}×{h} screened {screened}: residual {worst}"
                );
                if w > 1 {
                    assert_eq!(x.get(1, 1), 0.0, "the inactive cell stays 0");
                }
            }
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn the_solve_is_a_symmetric_map() {
        let (w, h) = (11, 6);
        let right = move |x: usize, _y: usize| if x + 1 < w { 1.0 } else { 0.0 };
        let down = move |x: usize, y: usize| if y + 1 < h { 0.5 + (x % 2) as f64 } else { 0.0 };
        let direct = Coarsest::new(w, h, right, down, |_, _| 0.0);
        let col = |j: usize| {
            let mut x = Split::filled(w, h, 0f32);
            direct.solve(|xx, y| if y * w + xx == j { 1.0 } else { 0.0 }, &mut x);
            x.to_row_major()
        };
        let cols: Vec<Vec<f32>> = (0..w * h).map(col).collect();
        for i in 0..w * h {
            for j in 0..i {
                let (a, b) = (cols[j][i], cols[i][j]);
                assert!(
                    (a - b).abs() <= 1e-4 * (1.0 + a.abs()),
                    "({i}, {j}): {a} vs {b}"
                );
            }
        }
    }
}
