//! Conjugate gradients preconditioned by a geometric multigrid V-cycle for a
//! weighted graph Laplacian on a (masked) grid — the linear system of the
//! heights-from-normals least squares (Eq. 16), `Aᵀ A z = Aᵀ q`.
//!
//! **Operator.** Every cell has an edge to its right and one to its lower
//! neighbour, each with a weight (0: no edge); `(A z)ᵢ = Σⱼ wᵢⱼ (zᵢ − zⱼ)`.
//! The fine level's weights are 1 on the edges of the domain and 0
//! elsewhere, so it is stored as one byte per cell ([`Fine`]: which of its
//! four edges exist; the diagonal is their count) — a sixteenth of the bytes
//! of four `f32` weight planes, which matters because every pass over a
//! 20 MP grid is bound by memory bandwidth. The system is singular (one
//! constant per connected component, [`NullSpace`]).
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
//! preconditioner. The coarsest level (≤ [`COARSEST_CELLS`]) is solved
//! exactly by a banded Cholesky factorisation built with the hierarchy
//! ([`super::coarsest`]; a fixed symmetric map, so the preconditioner stays
//! symmetric); a fine level that small is itself the coarsest and gets
//! `2(w + h) + 8` symmetric Gauss–Seidel sweeps instead.
//!
//! **Passes saved** (exact identities of red-black Gauss–Seidel, not
//! approximations): a V-cycle starts from 0, so its first red half-sweep
//! reads no neighbours and nothing is zeroed; right after the black
//! half-sweep the black residual is 0 (up to rounding), so only the red
//! residual is computed, summed straight into the coarse right-hand side
//! (each 2×2 block holds two red cells); the black half-sweep after the
//! coarse correction overwrites every black value, so the correction is
//! prolonged to the red cells only. Conjugate gradients fuse their vector
//! updates with the dot products and the per-component sums of the
//! null-space projection.
//!
//! Everything runs in the checkerboard layout of [`super::split`], parallel
//! over rows within one colour. Each update reads only the other colour, and
//! every reduction is summed per row and combined in row order, so results
//! are bit-identical whatever the number of threads.

use rayon::prelude::*;

use super::coarsest::Coarsest;
use super::split::{Split, rows_per_task, shift};

/// Stop coarsening below this many cells.
pub const COARSEST_CELLS: usize = 256;

/// Factor applied to the coarse edge weights (see the module doc).
const COARSE_SCALE: f32 = 0.5;

/// Fine-cell edge bit: the edge to the right neighbour exists.
pub const RIGHT: u8 = 1;
/// Fine-cell edge bit: the edge to the lower neighbour exists.
pub const DOWN: u8 = 2;
/// Fine-cell edge bit: the edge to the left neighbour exists.
pub const LEFT: u8 = 4;
/// Fine-cell edge bit: the edge to the upper neighbour exists.
pub const UP: u8 = 8;

/// Rows per block of the fused reductions (partials are per row anyway;
/// this only sets the task size).
const BLOCK_ROWS: usize = 8;

/// `v` where `code` has `bit`, else 0.
#[inline(always)]
fn sel(code: u8, bit: u8, v: f32) -> f32 {
    if code & bit != 0 { v } else { 0.0 }
}

/// Number of edges of a fine cell.
#[inline(always)]
pub fn degree(code: u8) -> f32 {
    f32::from((code & 1) + ((code >> 1) & 1) + ((code >> 2) & 1) + ((code >> 3) & 1))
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

/// What the smoother and the operator need from a level.
trait Op: Sync {
    /// `(w, h, hw)`.
    fn dims(&self) -> (usize, usize, usize);
    /// `hw` zeros (the rows beyond the grid).
    fn zeros(&self) -> &[f32];
    /// `out[k] = Σ_j w_kj z_j` over the 4 neighbours of entry `k` of row `y`
    /// of colour `c`, given the other colour's rows `y − 1`, `y`, `y + 1`
    /// (zeros beyond the grid).
    fn nsum_rows(&self, c: usize, y: usize, zu: &[f32], zr: &[f32], zd: &[f32], out: &mut [f32]);
    /// `out[k] = Σ_j w_kj` for row `y` of colour `c`.
    fn diag(&self, c: usize, y: usize, out: &mut [f32]);
    /// [`Op::nsum_rows`] reading the other colour's plane `zo`.
    #[inline(always)]
    fn nsum(&self, c: usize, y: usize, zo: &[f32], out: &mut [f32]) {
        let (_, h, hw) = self.dims();
        let (zu, zd) = up_down(zo, hw, h, y, self.zeros());
        self.nsum_rows(c, y, zu, &zo[y * hw..(y + 1) * hw], zd, out);
    }
}

/// The fine level: one byte of edge bits ([`RIGHT`], [`DOWN`], [`LEFT`],
/// [`UP`]) per cell, every edge of weight 1.
#[derive(Clone, Debug)]
pub struct Fine {
    /// Edge bits of every cell (0 for padding and cells without edges).
    pub code: Split<u8>,
    /// The diagonal term of each cell, if any (see [`Fine::with_mass`]).
    mass: Option<Split<f32>>,
    zeros: Vec<f32>,
}

impl Fine {
    /// The fine level of `code`. The bits must be symmetric: a cell has
    /// [`RIGHT`] exactly when its right neighbour has [`LEFT`], and likewise
    /// [`DOWN`]/[`UP`].
    pub fn new(code: Split<u8>) -> Self {
        let hw = code.hw;
        Self {
            code,
            mass: None,
            zeros: vec![0.0; hw],
        }
    }

    /// The fine level of `(A z)ᵢ = mᵢ zᵢ + Σⱼ (zᵢ − zⱼ)`: the graph Laplacian
    /// of `code` plus a non-negative diagonal `mass` (a screened Poisson
    /// operator, or Dirichlet neighbours eliminated into the diagonal). A
    /// cell with neither edges nor mass is inactive. Coarse levels sum the
    /// mass of their 2×2 blocks (the Galerkin operator of piecewise-constant
    /// prolongation, consistent with the halved edge weights).
    pub fn with_mass(code: Split<u8>, mass: Split<f32>) -> Self {
        Self {
            mass: Some(mass),
            ..Self::new(code)
        }
    }

    /// Width and height.
    pub fn size(&self) -> (usize, usize) {
        (self.code.w, self.code.h)
    }

    /// The next coarser level (2×2 blocks).
    fn coarsen(&self) -> Level {
        let code = &self.code;
        let bit = move |c: usize, y: usize, k: usize, b: u8| u16::from(code.row(c, y)[k] & b != 0);
        let coarse = coarsen_with(code.h, code.hw, COARSE_SCALE, |y0, y1, xc| {
            // Crossing to the right: fine (2X+1, 2Y) black row y0, (2X+1, 2Y+1) red row y1.
            // Crossing down: fine (2X, 2Y+1) black and (2X+1, 2Y+1) red, row y1.
            match y1 {
                Some(y1) => (
                    bit(1, y0, xc, RIGHT) + bit(0, y1, xc, RIGHT),
                    bit(1, y1, xc, DOWN) + bit(0, y1, xc, DOWN),
                ),
                None => (bit(1, y0, xc, RIGHT), 0),
            }
        });
        coarse.with_mass(self.mass.as_ref().map(sum_blocks))
    }
}

/// The sums of the 2×2 blocks of `fine` (a plane of the next coarser level).
fn sum_blocks(fine: &Split<f32>) -> Split<f32> {
    let (w, h) = (fine.w, fine.h);
    let mut coarse = Split::filled(w.div_ceil(2), h.div_ceil(2), 0f32);
    for y in 0..h {
        for x in 0..w {
            let v = coarse.get(x / 2, y / 2) + fine.get(x, y);
            coarse.set(x / 2, y / 2, v);
        }
    }
    coarse
}

/// A coarse level of a `h`-row grid with `hw` entries per colour row:
/// `cross(y0, y1, xc)` gives the crossing counts right and down from block
/// `xc` of fine rows `y0`, `y1` (`None` past the grid); one crossing weighs
/// `scale`.
fn coarsen_with(
    h: usize,
    hw: usize,
    scale: f32,
    cross: impl Fn(usize, Option<usize>, usize) -> (u16, u16) + Sync,
) -> Level {
    let (wc, hc) = (hw, h.div_ceil(2));
    let mut er = Split::filled(wc, hc, 0u16);
    let mut ed = Split::filled(wc, hc, 0u16);
    let hwc = er.hw;
    if hwc > 0 {
        let [r0, r1] = &mut er.c;
        let [d0, d1] = &mut ed.c;
        r0.par_chunks_mut(hwc)
            .zip(r1.par_chunks_mut(hwc))
            .zip(d0.par_chunks_mut(hwc).zip(d1.par_chunks_mut(hwc)))
            .enumerate()
            .with_min_len(rows_per_task(wc))
            .for_each(|(yc, ((r0, r1), (d0, d1)))| {
                let (y0, y1) = (2 * yc, 2 * yc + 1);
                let y1 = (y1 < h).then_some(y1);
                for xc in 0..wc {
                    let (r, d) = cross(y0, y1, xc);
                    // Coarse (xc, yc) has colour (xc + yc) & 1 and index xc / 2.
                    let (rr, dd) = if (xc + yc) & 1 == 0 {
                        (&mut *r0, &mut *d0)
                    } else {
                        (&mut *r1, &mut *d1)
                    };
                    rr[xc >> 1] = r;
                    dd[xc >> 1] = d;
                }
            });
    }
    Level::new(er, ed, scale)
}

impl Op for Fine {
    fn dims(&self) -> (usize, usize, usize) {
        (self.code.w, self.code.h, self.code.hw)
    }

    fn zeros(&self) -> &[f32] {
        &self.zeros
    }

    #[inline(always)]
    fn nsum_rows(&self, c: usize, y: usize, zu: &[f32], zr: &[f32], zd: &[f32], out: &mut [f32]) {
        let hw = self.code.hw;
        if hw == 0 {
            return;
        }
        let t = shift(c, y);
        let cr = self.code.row(c, y);
        let (zu, zr, zd, out) = (&zu[..hw], &zr[..hw], &zd[..hw], &mut out[..hw]);
        let vert = |k: usize, cd: u8| sel(cd, DOWN, zd[k]) + sel(cd, UP, zu[k]);
        if t == 1 {
            // left = k, right = k + 1
            for k in 0..hw - 1 {
                let cd = cr[k];
                out[k] = sel(cd, RIGHT, zr[k + 1]) + sel(cd, LEFT, zr[k]) + vert(k, cd);
            }
            let k = hw - 1;
            let cd = cr[k];
            out[k] = sel(cd, LEFT, zr[k]) + vert(k, cd);
        } else {
            // left = k − 1, right = k
            let cd = cr[0];
            out[0] = sel(cd, RIGHT, zr[0]) + vert(0, cd);
            for k in 1..hw {
                let cd = cr[k];
                out[k] = sel(cd, RIGHT, zr[k]) + sel(cd, LEFT, zr[k - 1]) + vert(k, cd);
            }
        }
    }

    #[inline(always)]
    fn diag(&self, c: usize, y: usize, out: &mut [f32]) {
        for (d, &cd) in out.iter_mut().zip(self.code.row(c, y)) {
            *d = degree(cd);
        }
        if let Some(m) = &self.mass {
            out.iter_mut().zip(m.row(c, y)).for_each(|(d, &m)| *d += m);
        }
    }
}

/// A coarse level. Level `l`'s edge weights are `n·2⁻ˡ` with `n` the number
/// of fine edges crossing between the two blocks (at most `2ˡ`), so they
/// are stored as the integers `n` (2 bytes) and the diagonal is summed on
/// the fly (plus the mass, if any): a third of the bytes of `f32` weights
/// and diagonal, the same values bit for bit (sums of small dyadic numbers
/// are exact in `f32`).
#[derive(Clone, Debug)]
pub struct Level {
    /// Crossing count of the edge from each cell to its right neighbour.
    pub er: Split<u16>,
    /// Crossing count of the edge from each cell to its lower neighbour.
    pub ed: Split<u16>,
    /// Weight of one crossing, `2⁻ˡ`.
    pub scale: f32,
    /// The diagonal term of each cell, if any (see [`Fine::with_mass`]).
    mass: Option<Split<f32>>,
    zeros: Vec<f32>,
    zeros16: Vec<u16>,
}

impl Level {
    /// A level from its crossing counts and the weight of one crossing.
    pub fn new(er: Split<u16>, ed: Split<u16>, scale: f32) -> Self {
        let hw = er.hw;
        Self {
            er,
            ed,
            scale,
            mass: None,
            zeros: vec![0.0; hw],
            zeros16: vec![0; hw],
        }
    }

    /// This level with a diagonal term added (`None`: unchanged).
    fn with_mass(mut self, mass: Option<Split<f32>>) -> Self {
        self.mass = mass;
        self
    }

    /// Width and height.
    pub fn size(&self) -> (usize, usize) {
        (self.er.w, self.er.h)
    }

    /// The next coarser level (2×2 blocks).
    fn coarsen(&self) -> Level {
        let (er, ed) = (&self.er, &self.ed);
        coarsen_with(
            er.h,
            er.hw,
            COARSE_SCALE * self.scale,
            |y0, y1, xc| match y1 {
                Some(y1) => (
                    er.row(1, y0)[xc].saturating_add(er.row(0, y1)[xc]),
                    ed.row(1, y1)[xc].saturating_add(ed.row(0, y1)[xc]),
                ),
                None => (er.row(1, y0)[xc], 0),
            },
        )
        .with_mass(self.mass.as_ref().map(sum_blocks))
    }
}

impl Op for Level {
    fn dims(&self) -> (usize, usize, usize) {
        (self.er.w, self.er.h, self.er.hw)
    }

    fn zeros(&self) -> &[f32] {
        &self.zeros
    }

    #[inline(always)]
    fn nsum_rows(&self, c: usize, y: usize, zu: &[f32], zr: &[f32], zd: &[f32], out: &mut [f32]) {
        let hw = self.er.hw;
        if hw == 0 {
            return;
        }
        let o = 1 - c;
        let t = shift(c, y);
        let sc = self.scale;
        let ers = self.er.row(c, y);
        let ero = self.er.row(o, y);
        let eds = self.ed.row(c, y);
        let edu = if y > 0 {
            self.ed.row(o, y - 1)
        } else {
            &self.zeros16[..]
        };
        let (zu, zr, zd, edu, out) = (&zu[..hw], &zr[..hw], &zd[..hw], &edu[..hw], &mut out[..hw]);
        let wt = |n: u16| f32::from(n) * sc;
        let vert = |k: usize| wt(eds[k]) * zd[k] + wt(edu[k]) * zu[k];
        if t == 1 {
            for k in 0..hw - 1 {
                out[k] = wt(ers[k]) * zr[k + 1] + wt(ero[k]) * zr[k] + vert(k);
            }
            let k = hw - 1;
            out[k] = wt(ero[k]) * zr[k] + vert(k);
        } else {
            out[0] = wt(ers[0]) * zr[0] + vert(0);
            for k in 1..hw {
                out[k] = wt(ers[k]) * zr[k] + wt(ero[k - 1]) * zr[k - 1] + vert(k);
            }
        }
    }

    #[inline(always)]
    fn diag(&self, c: usize, y: usize, out: &mut [f32]) {
        let hw = self.er.hw;
        let o = 1 - c;
        let t = shift(c, y);
        let (ers, eds, ero) = (self.er.row(c, y), self.ed.row(c, y), self.er.row(o, y));
        let edu = if y > 0 {
            self.ed.row(o, y - 1)
        } else {
            &self.zeros16[..]
        };
        let out = &mut out[..hw];
        let sum = |a: u16, b: u16, l: u16, u: u16| {
            (u32::from(a) + u32::from(b) + u32::from(l) + u32::from(u)) as f32 * self.scale
        };
        if hw == 0 {
            return;
        }
        if t == 1 {
            for k in 0..hw {
                out[k] = sum(ers[k], eds[k], ero[k], edu[k]);
            }
        } else {
            out[0] = sum(ers[0], eds[0], 0, edu[0]);
            for k in 1..hw {
                out[k] = sum(ers[k], eds[k], ero[k - 1], edu[k]);
            }
        }
        if let Some(m) = &self.mass {
            out.iter_mut().zip(m.row(c, y)).for_each(|(d, &m)| *d += m);
        }
    }
}

std::thread_local! {
    /// Each thread's scratch for the passes' rows, kept from pass to pass:
    /// a fresh one per task (as `for_each_init` gives) was a zeroed
    /// allocation for every block of every pass. Every entry a pass reads
    /// it writes first, so what an earlier pass left does not matter. It
    /// holds three windows of at most 20 rows and four rows of the widest
    /// grid solved on the thread (under 1 MB per thread at 20 MP).
    static SCRATCH: std::cell::RefCell<Bufs> = std::cell::RefCell::new(Bufs::default());
}

/// Runs `f` with this thread's scratch, its row buffers `hw` long. The
/// passes call no parallel code inside `f`, so the scratch is never
/// borrowed twice.
fn with_scratch<R>(hw: usize, f: impl FnOnce(&mut Bufs) -> R) -> R {
    SCRATCH.with_borrow_mut(|bf| {
        bf.rows(hw);
        f(bf)
    })
}

/// One Gauss–Seidel half-sweep over colour `c`: `z = (b + Σ w z_j) / Σ w`
/// (0 for a cell without edges). With `first`, the other colour is taken
/// as 0 (the first half-sweep from 0).
fn smooth<O: Op>(op: &O, z: &mut Split<f32>, b: &Split<f32>, c: usize, first: bool) {
    let (_, _, hw) = op.dims();
    if hw == 0 {
        return;
    }
    let [z0, z1] = &mut z.c;
    let (zm, zo): (&mut Vec<f32>, &Vec<f32>) = if c == 0 { (z0, z1) } else { (z1, z0) };
    zm.par_chunks_mut(hw)
        .enumerate()
        .with_min_len(rows_per_task(hw))
        .for_each(|(y, zrow)| {
            with_scratch(hw, |bf| {
                smooth_row(op, b.row(c, y), zo, c, y, first, &mut bf.s, &mut bf.d, zrow);
            });
        });
}

/// Row `y` of [`smooth`] (scratch `s`, `d`). Vector clones: every pass of
/// the multigrid runs its rows through such a function, so that the
/// operator's inlined loops get the CPU's widest vectors (the same bits:
/// only the width changes, Rust contracts nothing into fused multiply-adds).
#[allow(clippy::too_many_arguments)]
// The first target the CPU has wins (multiversion checks them in order):
// the widest comes first.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn smooth_row<O: Op>(
    op: &O,
    brow: &[f32],
    zo: &[f32],
    c: usize,
    y: usize,
    first: bool,
    s: &mut [f32],
    d: &mut [f32],
    zrow: &mut [f32],
) {
    op.diag(c, y, d);
    if first {
        for ((z, &b), &d) in zrow.iter_mut().zip(brow).zip(d.iter()) {
            *z = if d > 0.0 { b / d } else { 0.0 };
        }
    } else {
        op.nsum(c, y, zo, s);
        for (((z, &b), &d), &s) in zrow.iter_mut().zip(brow).zip(d.iter()).zip(s.iter()) {
            *z = if d > 0.0 { (b + s) / d } else { 0.0 };
        }
    }
}

/// `out = b − A z` (or `A z` without `b`) for colour `c`, row `y` (vector
/// clones, see [`smooth_row`]).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn residual_row<O: Op>(
    op: &O,
    z: &Split<f32>,
    b: Option<&Split<f32>>,
    c: usize,
    y: usize,
    s: &mut [f32],
    d: &mut [f32],
    out: &mut [f32],
) {
    let hw = z.hw;
    op.nsum(c, y, &z.c[1 - c], s);
    op.diag(c, y, d);
    let zrow = &z.c[c][y * hw..(y + 1) * hw];
    match b {
        Some(b) => {
            for ((((o, &b), &d), &s), &z) in out
                .iter_mut()
                .zip(b.row(c, y))
                .zip(d.iter())
                .zip(s.iter())
                .zip(zrow)
            {
                *o = b - (d * z - s);
            }
        }
        None => {
            for (((o, &d), &s), &z) in out.iter_mut().zip(d.iter()).zip(s.iter()).zip(zrow) {
                *o = d * z - s;
            }
        }
    }
}

/// `out = A z` (with `b`: `out = b − A z`).
fn apply_into<O: Op>(op: &O, z: &Split<f32>, out: &mut Split<f32>, b: Option<&Split<f32>>) {
    let (_, _, hw) = op.dims();
    if hw == 0 {
        return;
    }
    for c in 0..2 {
        out.c[c]
            .par_chunks_mut(hw)
            .enumerate()
            .with_min_len(rows_per_task(hw))
            .for_each(|(y, orow)| {
                with_scratch(hw, |bf| {
                    residual_row(op, z, b, c, y, &mut bf.s, &mut bf.d, orow);
                });
            });
    }
}

/// Σ a·b of one row in `f64`.
#[inline(always)]
fn row_dot(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f64; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..LANES {
            acc[l] += f64::from(x[l]) * f64::from(y[l]);
        }
    }
    for (l, (&x, &y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += f64::from(x) * f64::from(y);
    }
    lanes_sum(acc)
}

/// Σ a of one row in `f64` (see [`row_dot`]).
#[inline(always)]
fn row_sum(a: &[f32]) -> f64 {
    let mut acc = [0f64; LANES];
    let ca = a.chunks_exact(LANES);
    let ra = ca.remainder();
    for x in ca {
        for l in 0..LANES {
            acc[l] += f64::from(x[l]);
        }
    }
    for (l, &x) in ra.iter().enumerate() {
        acc[l] += f64::from(x);
    }
    lanes_sum(acc)
}

/// Independent accumulators of the row reductions: a single `f64` sum is
/// bound by the latency of one addition per entry (≈ 27 ms per 20 MP
/// plane); entry `k` goes to lane `k mod LANES`, lanes are combined in a
/// fixed order, so the result does not depend on threads.
const LANES: usize = 8;

#[inline(always)]
fn lanes_sum(a: [f64; LANES]) -> f64 {
    ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]))
}

/// The constant vectors of the connected components of the edge graph: per
/// row, the runs `[x0, x1)` of consecutive cells of one component.
#[derive(Clone, Debug, Default)]
pub struct NullSpace {
    /// Number of components.
    pub count: usize,
    /// Runs of row `y`: `runs[row_start[y]..row_start[y + 1]]`.
    row_start: Vec<usize>,
    /// `(x0, x1, component)`.
    runs: Vec<(u32, u32, u32)>,
    /// Cells of each component.
    cells: Vec<u64>,
}

impl NullSpace {
    /// From the runs of every row (`row_runs[y]`, sorted by `x0`, not
    /// overlapping) and the number of components.
    pub fn new(row_runs: Vec<Vec<(u32, u32, u32)>>, count: usize) -> Self {
        let mut row_start = Vec::with_capacity(row_runs.len() + 1);
        let mut runs = Vec::new();
        let mut cells = vec![0u64; count];
        row_start.push(0);
        for r in row_runs {
            for &(x0, x1, id) in &r {
                cells[id as usize] += u64::from(x1 - x0);
            }
            runs.extend(r);
            row_start.push(runs.len());
        }
        Self {
            count,
            row_start,
            runs,
            cells,
        }
    }

    /// The runs of row `y`.
    #[inline(always)]
    pub fn row(&self, y: usize) -> &[(u32, u32, u32)] {
        &self.runs[self.row_start[y]..self.row_start[y + 1]]
    }

    /// The component of `(x, y)`, if it has edges.
    pub fn at(&self, x: usize, y: usize) -> Option<u32> {
        let r = self.row(y);
        let i = r.partition_point(|&(x0, _, _)| x0 as usize <= x);
        (i > 0 && x < r[i - 1].1 as usize).then(|| r[i - 1].2)
    }

    /// The entry range of run `(x0, x1)` in row `y` of colour `c`.
    #[inline(always)]
    fn range(c: usize, y: usize, x0: u32, x1: u32) -> std::ops::Range<usize> {
        let t = shift(c, y);
        (x0 as usize + 1 - t) / 2..(x1 as usize + 1 - t) / 2
    }

    /// Appends Σ v over each run of row `y` of colour `c` to `out`.
    #[inline(always)]
    fn row_sums(&self, c: usize, y: usize, v: &[f32], out: &mut Vec<f64>) {
        for &(x0, x1, _) in self.row(y) {
            out.push(row_sum(&v[Self::range(c, y, x0, x1)]));
        }
    }

    /// Subtracts `mean[component]` from the cells of row `y` of colour `c`.
    #[inline(always)]
    fn row_subtract(&self, c: usize, y: usize, v: &mut [f32], mean: &[f32]) {
        for &(x0, x1, id) in self.row(y) {
            let m = mean[id as usize];
            v[Self::range(c, y, x0, x1)]
                .iter_mut()
                .for_each(|a| *a -= m);
        }
    }

    /// Per component sums from per-row run sums (`parts[c][y]`), in row order.
    fn combine(&self, parts: &[Vec<Vec<f64>>; 2]) -> Vec<f64> {
        let mut s = vec![0f64; self.count];
        for p in parts {
            for (y, rs) in p.iter().enumerate() {
                for (&(_, _, id), &v) in self.row(y).iter().zip(rs) {
                    s[id as usize] += v;
                }
            }
        }
        s
    }

    /// Means from per-component sums.
    fn means(&self, sums: &[f64]) -> Vec<f32> {
        sums.iter()
            .zip(&self.cells)
            .map(|(s, &n)| if n > 0 { (s / n as f64) as f32 } else { 0.0 })
            .collect()
    }

    /// Per component sums of `v`.
    fn sums(&self, v: &Split<f32>) -> Vec<f64> {
        let hw = v.hw.max(1);
        let parts = [0, 1].map(|c| {
            v.c[c]
                .par_chunks(hw)
                .enumerate()
                .with_min_len(BLOCK_ROWS)
                .map(|(y, row)| {
                    let mut o = Vec::new();
                    run_sums(self, c, y, row, &mut o);
                    o
                })
                .collect::<Vec<_>>()
        });
        self.combine(&parts)
    }

    /// Subtracts `mean` per component.
    fn subtract(&self, v: &mut Split<f32>, mean: &[f32]) {
        if mean.iter().all(|m| *m == 0.0) {
            return;
        }
        let hw = v.hw.max(1);
        for c in 0..2 {
            v.c[c]
                .par_chunks_mut(hw)
                .enumerate()
                .with_min_len(BLOCK_ROWS)
                .for_each(|(y, row)| run_subtract(self, c, y, row, mean));
        }
    }

    /// Subtracts from `v` its mean over each component (sums in `f64`, per
    /// row, combined in row order: independent of the thread count).
    pub fn remove_means(&self, v: &mut Split<f32>) {
        if self.count == 0 || v.hw == 0 {
            return;
        }
        let m = self.means(&self.sums(v));
        self.subtract(v, &m);
    }
}

/// [`NullSpace::row_sums`] as a function of its own (vector clones, see
/// [`smooth_row`]).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn run_sums(ns: &NullSpace, c: usize, y: usize, v: &[f32], out: &mut Vec<f64>) {
    ns.row_sums(c, y, v, out);
}

/// [`NullSpace::row_subtract`] as a function of its own (vector clones, see
/// [`smooth_row`]).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn run_subtract(ns: &NullSpace, c: usize, y: usize, v: &mut [f32], mean: &[f32]) {
    ns.row_subtract(c, y, v, mean);
}

/// Fine rows per block of the fused passes (even: a block holds whole
/// coarse rows of the restriction).
const FUSED_ROWS: usize = 16;

/// A right-hand side read with a mean removed per component (the pending
/// projection of a conjugate-gradient residual), or as it is.
#[derive(Clone, Copy)]
struct Rhs<'a> {
    b: &'a Split<f32>,
    shift: Option<(&'a NullSpace, &'a [f32])>,
}

impl Rhs<'_> {
    /// Row `y` of colour `c` into `out`.
    #[inline(always)]
    fn load(&self, c: usize, y: usize, out: &mut [f32]) {
        out.copy_from_slice(self.b.row(c, y));
        if let Some((ns, m)) = self.shift {
            ns.row_subtract(c, y, out, m);
        }
    }
}

/// Rows `lo..lo + n` of one colour, `hw` entries each (a block's window).
#[derive(Default)]
struct Rows {
    lo: usize,
    hw: usize,
    v: Vec<f32>,
}

impl Rows {
    fn reset(&mut self, lo: usize, hi: usize, hw: usize) {
        self.lo = lo;
        self.hw = hw;
        self.v.resize((hi - lo) * hw, 0.0);
    }

    #[inline(always)]
    fn row(&self, y: usize) -> &[f32] {
        &self.v[(y - self.lo) * self.hw..(y - self.lo + 1) * self.hw]
    }

    #[inline(always)]
    fn row_mut(&mut self, y: usize) -> &mut [f32] {
        &mut self.v[(y - self.lo) * self.hw..(y - self.lo + 1) * self.hw]
    }

    /// Rows `y − 1`, `y + 1` (zeros beyond `0..h`).
    #[inline(always)]
    fn around<'a>(&'a self, y: usize, h: usize, zeros: &'a [f32]) -> (&'a [f32], &'a [f32]) {
        (
            if y > 0 { self.row(y - 1) } else { zeros },
            if y + 1 < h { self.row(y + 1) } else { zeros },
        )
    }
}

/// Scratch of one task of the fused passes.
#[derive(Default)]
struct Bufs {
    a: Rows,
    b: Rows,
    c: Rows,
    d: Vec<f32>,
    s: Vec<f32>,
    t: Vec<f32>,
    u: Vec<f32>,
}

impl Bufs {
    fn rows(&mut self, hw: usize) {
        for v in [&mut self.d, &mut self.s, &mut self.t, &mut self.u] {
            v.resize(hw, 0.0);
        }
    }
}

/// `z = (b + s) / d` (0 where `d = 0`).
#[inline(always)]
fn relax(z: &mut [f32], b: &[f32], s: &[f32], d: &[f32]) {
    for (((z, &b), &s), &d) in z.iter_mut().zip(b).zip(s).zip(d) {
        *z = if d > 0.0 { (b + s) / d } else { 0.0 };
    }
}

/// The smoothing before the coarse correction, in one pass over blocks of
/// fine rows: red from 0 (`b / d`), black, then the red residual summed
/// into the coarse right-hand side. Writes the smoothed red values to `xr`
/// (the black ones are not needed: the black half-sweep after the coarse
/// correction overwrites them). Rows next to a block are recomputed by it
/// (the same values bit for bit), so blocks are independent.
fn pre_pass<O: Op>(op: &O, rhs: Rhs, xr: &mut [f32], coarse: &mut Split<f32>) {
    let (_, h, hw) = op.dims();
    let (hwc, wc) = (coarse.hw, coarse.w);
    if hw == 0 || h == 0 {
        return;
    }
    let [c0, c1] = &mut coarse.c;
    xr.par_chunks_mut(FUSED_ROWS * hw)
        .zip(
            c0.par_chunks_mut(FUSED_ROWS / 2 * hwc)
                .zip(c1.par_chunks_mut(FUSED_ROWS / 2 * hwc)),
        )
        .enumerate()
        .for_each(|(bk, (xr, (o0, o1)))| {
            with_scratch(hw, |bf| pre_block(op, rhs, bf, bk, xr, o0, o1, hwc, wc));
        });
}

/// Block `bk` of [`pre_pass`]: its red values into `xr`, its coarse rows
/// into `o0`, `o1` (vector clones, see [`smooth_row`]).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn pre_block<O: Op>(
    op: &O,
    rhs: Rhs,
    bf: &mut Bufs,
    bk: usize,
    xr: &mut [f32],
    o0: &mut [f32],
    o1: &mut [f32],
    hwc: usize,
    wc: usize,
) {
    let (_, h, hw) = op.dims();
    let zeros = op.zeros();
    let Bufs {
        a: br,
        b: red,
        c: black,
        d,
        s,
        t: bb,
        u: acc,
    } = bf;
    let f0 = bk * FUSED_ROWS;
    let f1 = (f0 + FUSED_ROWS).min(h);
    // Red rows f0 − 2 ..= f1 + 1 feed black rows f0 − 1 ..= f1, which
    // feed the red residual of rows f0 .. f1.
    let (lo, hi) = (f0.saturating_sub(2), (f1 + 2).min(h));
    br.reset(lo, hi, hw);
    red.reset(lo, hi, hw);
    for y in lo..hi {
        rhs.load(0, y, br.row_mut(y));
        op.diag(0, y, d);
        for ((x, &b), &d) in red.row_mut(y).iter_mut().zip(br.row(y)).zip(d.iter()) {
            *x = if d > 0.0 { b / d } else { 0.0 };
        }
    }
    let (blo, bhi) = (f0.saturating_sub(1), (f1 + 1).min(h));
    black.reset(blo, bhi, hw);
    for y in blo..bhi {
        rhs.load(1, y, bb);
        op.diag(1, y, d);
        let (zu, zd) = red.around(y, h, zeros);
        op.nsum_rows(1, y, zu, red.row(y), zd, s);
        relax(black.row_mut(y), bb, s, d);
    }
    for yc in f0 / 2..f1.div_ceil(2) {
        for y in [2 * yc, 2 * yc + 1] {
            if y >= h {
                continue;
            }
            op.diag(0, y, d);
            let (zu, zd) = black.around(y, h, zeros);
            op.nsum_rows(0, y, zu, black.row(y), zd, s);
            let it = acc
                .iter_mut()
                .zip(br.row(y))
                .zip(d.iter())
                .zip(s.iter())
                .zip(red.row(y));
            if y == 2 * yc {
                for ((((a, &b), &d), &s), &z) in it {
                    *a = b - (d * z - s);
                }
            } else {
                for ((((a, &b), &d), &s), &z) in it {
                    *a += b - (d * z - s);
                }
            }
        }
        // Coarse (xc, yc) has colour (xc + yc) & 1 and index xc / 2.
        let j = yc - f0 / 2;
        let (r0, r1) = (
            &mut o0[j * hwc..(j + 1) * hwc],
            &mut o1[j * hwc..(j + 1) * hwc],
        );
        let (even, odd) = if yc & 1 == 0 { (r0, r1) } else { (r1, r0) };
        for (i, v) in even.iter_mut().enumerate() {
            if 2 * i < wc {
                *v = acc[2 * i];
            }
        }
        for (i, v) in odd.iter_mut().enumerate() {
            if 2 * i + 1 < wc {
                *v = acc[2 * i + 1];
            }
        }
    }
    for y in f0..f1 {
        xr[(y - f0) * hw..(y - f0 + 1) * hw].copy_from_slice(red.row(y));
    }
}

/// What the fine level's post-smoothing reports for conjugate gradients:
/// `r · s` and the per-row run sums of `s` and of `r` (`[colour][row]`).
struct Stats {
    dot: f64,
    s: [Vec<Vec<f64>>; 2],
    r: [Vec<Vec<f64>>; 2],
}

/// The smoothing after the coarse correction, in one pass over blocks of
/// fine rows: the correction prolonged to the red values `xr`, then black
/// and red half-sweeps, written to `out`. With `stats`, also the numbers of
/// [`Stats`] (`r` being the right-hand side).
fn post_pass<O: Op>(
    op: &O,
    rhs: Rhs,
    xr: &[f32],
    coarse: &Split<f32>,
    out: &mut Split<f32>,
    stats: Option<Option<&NullSpace>>,
) -> Option<Stats> {
    let (_, h, hw) = op.dims();
    if hw == 0 || h == 0 {
        return stats.map(|_| Stats {
            dot: 0.0,
            s: [vec![], vec![]],
            r: [vec![], vec![]],
        });
    }
    let [s0, s1] = &mut out.c;
    let blocks: Vec<Vec<RowStat>> = s0
        .par_chunks_mut(FUSED_ROWS * hw)
        .zip(s1.par_chunks_mut(FUSED_ROWS * hw))
        .enumerate()
        .map(|(bk, (s0, s1))| {
            with_scratch(hw, |bf| {
                post_block(op, rhs, xr, coarse, stats, bf, bk, s0, s1)
            })
        })
        .collect();
    stats.map(|_| {
        let mut out = Stats {
            dot: 0.0,
            s: [Vec::with_capacity(h), Vec::with_capacity(h)],
            r: [Vec::with_capacity(h), Vec::with_capacity(h)],
        };
        for (dot, [s0, s1], [r0, r1]) in blocks.into_iter().flatten() {
            out.dot += dot;
            out.s[0].push(s0);
            out.s[1].push(s1);
            out.r[0].push(r0);
            out.r[1].push(r1);
        }
        out
    })
}

/// One fine row's numbers for [`Stats`]: `r · s` and the run sums of `s`
/// and of `r` per colour.
type RowStat = (f64, [Vec<f64>; 2], [Vec<f64>; 2]);

/// Block `bk` of [`post_pass`]: its rows of `out` (colour planes `s0`,
/// `s1`) and, with `stats`, their [`RowStat`]s (vector clones, see
/// [`smooth_row`]).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn post_block<O: Op>(
    op: &O,
    rhs: Rhs,
    xr: &[f32],
    coarse: &Split<f32>,
    stats: Option<Option<&NullSpace>>,
    bf: &mut Bufs,
    bk: usize,
    s0: &mut [f32],
    s1: &mut [f32],
) -> Vec<RowStat> {
    let (_, h, hw) = op.dims();
    let zeros = op.zeros();
    let Bufs {
        a: cred,
        b: black,
        d,
        s,
        t: bb,
        u: e,
        ..
    } = bf;
    let f0 = bk * FUSED_ROWS;
    let f1 = (f0 + FUSED_ROWS).min(h);
    let (lo, hi) = (f0.saturating_sub(2), (f1 + 2).min(h));
    cred.reset(lo, hi, hw);
    for y in lo..hi {
        op.diag(0, y, d);
        let yc = y / 2;
        // Red entry k of row y is fine x = 2k + t, coarse xc = k.
        let (ce, co) = (coarse.row(yc & 1, yc), coarse.row(1 - (yc & 1), yc));
        for (k, v) in e.iter_mut().enumerate() {
            *v = if k & 1 == 0 { ce[k >> 1] } else { co[k >> 1] };
        }
        let x = &xr[y * hw..(y + 1) * hw];
        for (((v, &x), &d), &e) in cred
            .row_mut(y)
            .iter_mut()
            .zip(x)
            .zip(d.iter())
            .zip(e.iter())
        {
            *v = if d > 0.0 { x + e } else { x };
        }
    }
    let (blo, bhi) = (f0.saturating_sub(1), (f1 + 1).min(h));
    black.reset(blo, bhi, hw);
    for y in blo..bhi {
        rhs.load(1, y, bb);
        op.diag(1, y, d);
        let (zu, zd) = cred.around(y, h, zeros);
        op.nsum_rows(1, y, zu, cred.row(y), zd, s);
        relax(black.row_mut(y), bb, s, d);
    }
    let mut st = Vec::new();
    for y in f0..f1 {
        let j = y - f0;
        rhs.load(0, y, bb);
        op.diag(0, y, d);
        let (zu, zd) = black.around(y, h, zeros);
        op.nsum_rows(0, y, zu, black.row(y), zd, s);
        let (ro, bo) = (&mut s0[j * hw..(j + 1) * hw], &mut s1[j * hw..(j + 1) * hw]);
        relax(ro, bb, s, d);
        bo.copy_from_slice(black.row(y));
        if let Some(ns) = stats {
            let mut dot = row_dot(bb, ro);
            let (mut ss, mut rs) = ([vec![], vec![]], [vec![], vec![]]);
            if let Some(ns) = ns {
                ns.row_sums(0, y, ro, &mut ss[0]);
                ns.row_sums(0, y, bb, &mut rs[0]);
            }
            rhs.load(1, y, bb);
            dot += row_dot(bb, bo);
            if let Some(ns) = ns {
                ns.row_sums(1, y, bo, &mut ss[1]);
                ns.row_sums(1, y, bb, &mut rs[1]);
            }
            st.push((dot, ss, rs));
        }
    }
    st
}

/// The numbers of [`Stats`] by a plain pass (for a fine level that is also
/// the coarsest).
fn stats_pass(rhs: Rhs, s: &Split<f32>, ns: Option<&NullSpace>) -> Stats {
    let (h, hw) = (s.h, s.hw);
    let mut out = Stats {
        dot: 0.0,
        s: [vec![], vec![]],
        r: [vec![], vec![]],
    };
    let mut b = vec![0f32; hw];
    for y in 0..h {
        for c in 0..2 {
            rhs.load(c, y, &mut b);
            out.dot += row_dot(&b, s.row(c, y));
            let (mut a, mut r) = (vec![], vec![]);
            if let Some(ns) = ns {
                ns.row_sums(c, y, s.row(c, y), &mut a);
                ns.row_sums(c, y, &b, &mut r);
            }
            out.s[c].push(a);
            out.r[c].push(r);
        }
    }
    out
}

/// `p_new = (s + β p_old) − mean_s` (mean per component), `ap = A p_new`,
/// in one pass over blocks of rows; returns `p_new · ap`.
#[allow(clippy::too_many_arguments)]
fn update_p_apply<O: Op>(
    op: &O,
    s: &Split<f32>,
    mean_s: Option<(&NullSpace, &[f32])>,
    beta: f32,
    p_old: &Split<f32>,
    p_new: &mut Split<f32>,
    ap: &mut Split<f32>,
) -> f64 {
    let (_, h, hw) = op.dims();
    if hw == 0 || h == 0 {
        return 0.0;
    }
    let [p0, p1] = &mut p_new.c;
    let [a0, a1] = &mut ap.c;
    let n = FUSED_ROWS * hw;
    let parts: Vec<f64> = p0
        .par_chunks_mut(n)
        .zip(p1.par_chunks_mut(n))
        .zip(a0.par_chunks_mut(n).zip(a1.par_chunks_mut(n)))
        .enumerate()
        .map(|(bk, (p, a))| {
            with_scratch(hw, |bf| {
                p_apply_block(op, s, mean_s, beta, p_old, bf, bk, p, a)
            })
        })
        .collect();
    parts.iter().sum()
}

/// Block `bk` of [`update_p_apply`]: its rows of `p_new` and `ap` (colour
/// planes `p0`, `p1` and `a0`, `a1`); returns their part of `p_new · ap`
/// (vector clones, see [`smooth_row`]).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn p_apply_block<O: Op>(
    op: &O,
    s: &Split<f32>,
    mean_s: Option<(&NullSpace, &[f32])>,
    beta: f32,
    p_old: &Split<f32>,
    bf: &mut Bufs,
    bk: usize,
    (p0, p1): (&mut [f32], &mut [f32]),
    (a0, a1): (&mut [f32], &mut [f32]),
) -> f64 {
    let (_, h, hw) = op.dims();
    let zeros = op.zeros();
    let Bufs {
        a: q0,
        b: q1,
        d,
        s: ns_,
        ..
    } = bf;
    let f0 = bk * FUSED_ROWS;
    let f1 = (f0 + FUSED_ROWS).min(h);
    let (lo, hi) = (f0.saturating_sub(1), (f1 + 1).min(h));
    q0.reset(lo, hi, hw);
    q1.reset(lo, hi, hw);
    for y in lo..hi {
        for (c, q) in [(0, &mut *q0), (1, &mut *q1)] {
            let row = q.row_mut(y);
            for ((v, &u), &p) in row.iter_mut().zip(s.row(c, y)).zip(p_old.row(c, y)) {
                *v = u + beta * p;
            }
            if let Some((ns, m)) = mean_s {
                ns.row_subtract(c, y, row, m);
            }
        }
    }
    let mut dot = 0.0;
    for y in f0..f1 {
        let j = y - f0;
        for c in 0..2 {
            let (me, other) = if c == 0 { (&*q0, &*q1) } else { (&*q1, &*q0) };
            op.diag(c, y, d);
            let (zu, zd) = other.around(y, h, zeros);
            op.nsum_rows(c, y, zu, other.row(y), zd, ns_);
            let (pn, an) = if c == 0 {
                (&mut p0[j * hw..(j + 1) * hw], &mut a0[j * hw..(j + 1) * hw])
            } else {
                (&mut p1[j * hw..(j + 1) * hw], &mut a1[j * hw..(j + 1) * hw])
            };
            let pr = me.row(y);
            for (((a, &d), &s), &z) in an.iter_mut().zip(d.iter()).zip(ns_.iter()).zip(pr) {
                *a = d * z - s;
            }
            pn.copy_from_slice(pr);
            dot += row_dot(pr, an);
        }
    }
    dot
}

/// Per-level scratch vectors of the coarse levels.
#[derive(Clone, Debug)]
struct Work {
    x: Split<f32>,
    b: Split<f32>,
    /// The red values after the pre-smoothing.
    xr: Vec<f32>,
}

/// The multigrid hierarchy and its scratch space.
#[derive(Clone, Debug)]
pub struct Multigrid {
    fine: Fine,
    coarse: Vec<Level>,
    work: Vec<Work>,
    /// The exact solve of the coarsest level (when it is a coarse level).
    coarsest: Option<Coarsest>,
    /// Fine-level buffers kept between solves (a solve uses five; a fresh
    /// one costs the kernel's page clearing every time, and the coupled
    /// mode solves once per outer iteration).
    pool: Vec<Split<f32>>,
}

/// Buffers [`Multigrid`] keeps for its next solve.
const POOL: usize = 5;

/// How a solve went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    /// Conjugate-gradient iterations.
    pub iterations: usize,
    /// `‖b − A z‖ / ‖b‖` at the end (0 when `b = 0`).
    pub relative_residual: f64,
}

/// Σ a·b, per row in `f64`, combined in row order.
fn dot(a: &Split<f32>, b: &Split<f32>) -> f64 {
    let hw = a.hw.max(1);
    let mut total = 0.0;
    for c in 0..2 {
        let parts: Vec<f64> = a.c[c]
            .par_chunks(hw)
            .zip(b.c[c].par_chunks(hw))
            .with_min_len(rows_per_task(hw))
            .map(|(x, y)| dot_row(x, y))
            .collect();
        total += parts.iter().sum::<f64>();
    }
    total
}

/// [`row_dot`] as its own function (vector clones, see [`smooth_row`]).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn dot_row(a: &[f32], b: &[f32]) -> f64 {
    row_dot(a, b)
}

/// `z += α p`, `r = (r − mean_r) − α ap` (the pending projection of `r`
/// applied first); returns `r · r` and, with a null space, the per-row run
/// sums of the new `r`.
fn update_zr(
    alpha: f32,
    p: &Split<f32>,
    ap: &Split<f32>,
    z: &mut Split<f32>,
    r: &mut Split<f32>,
    ns: Option<&NullSpace>,
    mean_r: &[f32],
) -> (f64, [Vec<Vec<f64>>; 2]) {
    let hw = z.hw.max(1);
    let mut rr = 0.0;
    let mut parts: [Vec<Vec<f64>>; 2] = [vec![], vec![]];
    #[allow(clippy::needless_range_loop)] // `c` indexes z, r, p, ap and parts
    for c in 0..2 {
        let res: Vec<(f64, Vec<f64>)> = z.c[c]
            .par_chunks_mut(hw)
            .zip(r.c[c].par_chunks_mut(hw))
            .enumerate()
            .with_min_len(rows_per_task(hw))
            .map(|(y, (zr, rrow))| {
                zr_row(alpha, p.row(c, y), ap.row(c, y), zr, rrow, ns, mean_r, c, y)
            })
            .collect();
        let mut rows = Vec::with_capacity(res.len());
        for (a, o) in res {
            rr += a;
            rows.push(o);
        }
        parts[c] = rows;
    }
    (rr, parts)
}

/// Row `y` of colour `c` of [`update_zr`]: returns its `r · r` and run
/// sums (vector clones, see [`smooth_row`]).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn zr_row(
    alpha: f32,
    pr: &[f32],
    apr: &[f32],
    zr: &mut [f32],
    rrow: &mut [f32],
    ns: Option<&NullSpace>,
    mean_r: &[f32],
    c: usize,
    y: usize,
) -> (f64, Vec<f64>) {
    if let Some(ns) = ns {
        ns.row_subtract(c, y, rrow, mean_r);
    }
    for (((z, r), &p), &a) in zr.iter_mut().zip(rrow.iter_mut()).zip(pr).zip(apr) {
        *z += alpha * p;
        *r -= alpha * a;
    }
    let acc = row_dot(rrow, rrow);
    let mut o = Vec::new();
    if let Some(ns) = ns {
        ns.row_sums(c, y, rrow, &mut o);
    }
    (acc, o)
}

/// `x ≈ A⁻¹ b` by one V-cycle from 0 on `op` (red values after the
/// pre-smoothing kept in `xr`), with the coarser levels `coarse` and their
/// scratch `work`, and the coarsest level's exact solve `exact` (if the
/// coarsest is a coarse level); with `stats`, the numbers of [`Stats`].
#[allow(clippy::too_many_arguments)]
fn cycle<O: Op>(
    op: &O,
    rhs: Rhs,
    x: &mut Split<f32>,
    xr: &mut [f32],
    coarse: &[Level],
    work: &mut [Work],
    exact: Option<&Coarsest>,
    stats: Option<Option<&NullSpace>>,
) -> Option<Stats> {
    let Some((next, coarser)) = coarse.split_first() else {
        let (w, h, _) = op.dims();
        let shifted;
        let b = match rhs.shift {
            None => rhs.b,
            Some(_) => {
                let mut v = Split::filled(w, h, 0f32);
                for c in 0..2 {
                    for y in 0..h {
                        let hw = v.hw;
                        rhs.load(c, y, &mut v.c[c][y * hw..(y + 1) * hw]);
                    }
                }
                shifted = v;
                &shifted
            }
        };
        if let Some(exact) = exact {
            exact.solve(|xx, y| b.get(xx, y), x);
            return stats.map(|ns| stats_pass(rhs, x, ns));
        }
        // A fine level small enough to be the coarsest: symmetric
        // Gauss–Seidel from 0.
        x.c.iter_mut()
            .for_each(|v| v.iter_mut().for_each(|x| *x = 0.0));
        let sweeps = 2 * (w + h) + 8;
        for _ in 0..sweeps {
            smooth(op, x, b, 0, false);
            smooth(op, x, b, 1, false);
        }
        for _ in 0..sweeps {
            smooth(op, x, b, 1, false);
            smooth(op, x, b, 0, false);
        }
        return stats.map(|ns| stats_pass(rhs, x, ns));
    };
    let (wk, wrest) = work.split_first_mut().expect("one work per coarse level");
    pre_pass(op, rhs, xr, &mut wk.b);
    let Work {
        x: cx,
        b: cb,
        xr: cxr,
    } = wk;
    cycle(
        next,
        Rhs { b: cb, shift: None },
        cx,
        cxr,
        coarser,
        wrest,
        exact,
        None,
    );
    post_pass(op, rhs, xr, cx, x, stats)
}

impl Multigrid {
    /// The hierarchy over `fine`.
    pub fn new(fine: Fine) -> Self {
        let mut coarse: Vec<Level> = Vec::new();
        let small = |(w, h): (usize, usize)| w * h <= COARSEST_CELLS || (w <= 2 && h <= 2);
        if !small(fine.size()) {
            coarse.push(fine.coarsen());
            while !small(coarse[coarse.len() - 1].size()) {
                let next = coarse[coarse.len() - 1].coarsen();
                coarse.push(next);
            }
        }
        let work = coarse
            .iter()
            .map(|l| {
                let (w, h) = l.size();
                Work {
                    x: Split::filled(w, h, 0.0),
                    b: Split::filled(w, h, 0.0),
                    xr: vec![0.0; l.er.hw * h],
                }
            })
            .collect();
        let coarsest = coarse.last().map(|l| {
            let (w, h) = l.size();
            let sc = f64::from(l.scale);
            Coarsest::new(
                w,
                h,
                |x, y| f64::from(l.er.get(x, y)) * sc,
                |x, y| f64::from(l.ed.get(x, y)) * sc,
                |x, y| l.mass.as_ref().map_or(0.0, |m| f64::from(m.get(x, y))),
            )
        });
        Self {
            fine,
            coarse,
            work,
            coarsest,
            pool: Vec::new(),
        }
    }

    /// The finest level.
    pub fn fine(&self) -> &Fine {
        &self.fine
    }

    /// Number of levels.
    pub fn depth(&self) -> usize {
        1 + self.coarse.len()
    }

    /// `out = M⁻¹ r` (one V-cycle), with `r` read through its pending
    /// projection and `xr` (`hw·h` entries) as scratch; with `stats`, the
    /// numbers of [`Stats`].
    fn precondition_rhs(
        &mut self,
        rhs: Rhs,
        out: &mut Split<f32>,
        xr: &mut [f32],
        stats: Option<Option<&NullSpace>>,
    ) -> Option<Stats> {
        cycle(
            &self.fine,
            rhs,
            out,
            xr,
            &self.coarse,
            &mut self.work,
            self.coarsest.as_ref(),
            stats,
        )
    }

    /// `out = M⁻¹ r` (one V-cycle).
    #[cfg(test)]
    fn precondition(&mut self, r: &Split<f32>, out: &mut Split<f32>) {
        let mut xr = vec![0f32; r.hw * r.h];
        self.precondition_rhs(Rhs { b: r, shift: None }, out, &mut xr, None);
    }

    /// `out = A z` on the fine level (with `b`: `out = b − A z`).
    pub fn apply_into(&self, z: &Split<f32>, out: &mut Split<f32>, b: Option<&Split<f32>>) {
        apply_into(&self.fine, z, out, b);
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
        self.solve_projected(b, z, tol, max_iterations, check, None)
    }

    /// [`Multigrid::solve`] with every residual and preconditioned residual
    /// projected off the null space `ns` (their mean removed per
    /// component): for a singular system, the projection keeps the
    /// iteration in the space where `A` is definite (in `f32` the V-cycle's
    /// output drifts along the null space, and on large grids that drift
    /// swamps `p·Ap`). `b` must be consistent (zero mean per component).
    /// The projections ride along other passes: the residual's mean is
    /// summed while the residual is updated and subtracted as it is read,
    /// the preconditioned residual's mean is summed by the V-cycle's last
    /// pass and subtracted in the update of the search direction.
    pub fn solve_projected<E>(
        &mut self,
        b: &Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
        check: impl FnMut(usize) -> Result<(), E>,
        ns: Option<&NullSpace>,
    ) -> Result<SolveReport, E> {
        let (w, h) = self.fine.size();
        let bnorm = dot(b, b).sqrt();
        if bnorm == 0.0 || w * h == 0 {
            return Ok(SolveReport::default());
        }
        // r = b − A z in one pass, into a buffer of the pool (`b` is not
        // copied; the same arithmetic as the in-place residual of
        // `solve_projected_owned`).
        let mut r = self.scratch();
        self.apply_into(z, &mut r, Some(b));
        let ap = self.scratch();
        self.cg(bnorm, r, ap, z, tol, max_iterations, check, ns)
    }

    /// A fine-level buffer for a result that overwrites every entry before
    /// anything reads it: from the pool as it is (finite values of an earlier
    /// solve), or zeros.
    fn scratch(&mut self) -> Split<f32> {
        self.pool.pop().unwrap_or_else(|| {
            let (w, h) = self.fine.size();
            Split::filled(w, h, 0.0)
        })
    }

    /// A fine-level buffer of zeros (from the pool when it has one).
    fn buffer(&mut self) -> Split<f32> {
        let mut v = self.scratch();
        v.c.iter_mut().for_each(|c| c.fill(0.0));
        v
    }

    /// A copy of the fine-level `b` in a buffer of the pool.
    pub fn copy_of(&mut self, b: &Split<f32>) -> Split<f32> {
        match self.pool.pop() {
            Some(mut v) => {
                for (v, b) in v.c.iter_mut().zip(&b.c) {
                    v.copy_from_slice(b);
                }
                v
            }
            None => b.clone(),
        }
    }

    /// Returns buffers to the pool.
    fn recycle<const K: usize>(&mut self, bufs: [Split<f32>; K]) {
        let size = self.fine.size();
        for v in bufs {
            if self.pool.len() < POOL && (v.w, v.h) == size {
                self.pool.push(v);
            }
        }
    }

    /// [`Multigrid::solve_projected`] consuming `b` (its storage becomes
    /// the residual's).
    pub fn solve_projected_owned<E>(
        &mut self,
        mut b: Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
        check: impl FnMut(usize) -> Result<(), E>,
        ns: Option<&NullSpace>,
    ) -> Result<SolveReport, E> {
        let (w, h) = self.fine.size();
        let bnorm = dot(&b, &b).sqrt();
        if bnorm == 0.0 || w * h == 0 {
            self.recycle([b]);
            return Ok(SolveReport::default());
        }
        // r = b − A z in place (the same arithmetic as `apply_into` with `b`).
        let mut ap = self.scratch();
        self.apply_into(z, &mut ap, None);
        for c in 0..2 {
            b.c[c]
                .par_chunks_mut(1 << 14)
                .zip(ap.c[c].par_chunks(1 << 14))
                .for_each(|(r, a)| r.iter_mut().zip(a).for_each(|(r, &a)| *r -= a));
        }
        self.cg(bnorm, b, ap, z, tol, max_iterations, check, ns)
    }

    /// The conjugate-gradient iterations from the residual `r` (`ap`:
    /// scratch of the same size).
    #[allow(clippy::too_many_arguments)]
    fn cg<E>(
        &mut self,
        bnorm: f64,
        mut r: Split<f32>,
        mut ap: Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
        mut check: impl FnMut(usize) -> Result<(), E>,
        ns: Option<&NullSpace>,
    ) -> Result<SolveReport, E> {
        if let Some(ns) = ns {
            ns.remove_means(&mut r);
        }
        let mut rnorm = dot(&r, &r).sqrt();
        if rnorm <= tol * bnorm {
            self.recycle([r, ap]);
            return Ok(SolveReport {
                iterations: 0,
                relative_residual: rnorm / bnorm,
            });
        }
        let nc = ns.map_or(0, |n| n.count);
        // The projection of r still to apply, and the mean of s.
        let mut mean_r = vec![0f32; nc];
        let mut s = self.scratch();
        // r·(s − m_s) = r·s − Σ_c m_c Σ_{i∈c} r_i, and the mean m_s.
        let finish = |st: Stats| -> (Vec<f32>, f64) {
            match ns {
                Some(ns) => {
                    let m = ns.means(&ns.combine(&st.s));
                    let rsum = ns.combine(&st.r);
                    let corr: f64 = m.iter().zip(&rsum).map(|(&m, &r)| f64::from(m) * r).sum();
                    (m, st.dot - corr)
                }
                None => (vec![], st.dot),
            }
        };
        // The V-cycle's scratch is `ap`, free between its use in the update
        // of r and its next computation.
        let st = self
            .precondition_rhs(Rhs { b: &r, shift: None }, &mut s, &mut ap.c[0], Some(ns))
            .expect("stats requested");
        let (mut mean_s, mut rs) = finish(st);
        let mut p_old = self.buffer();
        let mut p = self.scratch();
        let mut beta = 0f32;
        let mut it = 0;
        while it < max_iterations {
            check(it)?;
            let shift_s = ns.map(|n| (n, &mean_s[..]));
            let pap = update_p_apply(&self.fine, &s, shift_s, beta, &p_old, &mut p, &mut ap);
            std::mem::swap(&mut p, &mut p_old);
            if pap <= 0.0 || !pap.is_finite() || rs <= 0.0 {
                break;
            }
            let alpha = (rs / pap) as f32;
            let (rr, r_parts) = update_zr(alpha, &p_old, &ap, z, &mut r, ns, &mean_r);
            it += 1;
            rnorm = rr.sqrt();
            // The next direction's V-cycle is wasted after the last iteration.
            if rnorm <= tol * bnorm || it == max_iterations {
                break;
            }
            if let Some(ns) = ns {
                mean_r = ns.means(&ns.combine(&r_parts));
            }
            let rhs = Rhs {
                b: &r,
                shift: ns.map(|n| (n, &mean_r[..])),
            };
            let st = self
                .precondition_rhs(rhs, &mut s, &mut ap.c[0], Some(ns))
                .expect("stats requested");
            let (m, rs_new) = finish(st);
            mean_s = m;
            beta = (rs_new / rs) as f32;
            rs = rs_new;
        }
        self.recycle([r, ap, s, p_old, p]);
        Ok(SolveReport {
            iterations: it,
            relative_residual: rnorm / bnorm,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_fine(w: usize, h: usize, hole: bool) -> Fine {
        let inside = |x: usize, y: usize| {
            !(hole && (w / 3..w / 2).contains(&x) && (h / 3..h / 2).contains(&y))
        };
        let code = Split::from_fn(w, h, 0u8, |x, y| {
            let mut c = 0;
            if x + 1 < w && inside(x, y) && inside(x + 1, y) {
                c |= RIGHT;
            }
            if y + 1 < h && inside(x, y) && inside(x, y + 1) {
                c |= DOWN;
            }
            if x > 0 && inside(x, y) && inside(x - 1, y) {
                c |= LEFT;
            }
            if y > 0 && inside(x, y) && inside(x, y - 1) {
                c |= UP;
            }
            c
        });
        Fine::new(code)
    }

    #[test]
    fn vcycle_contracts_as_a_stationary_iteration() {
        for (w, h, hole) in [(64, 64, false), (101, 77, true)] {
            let mut mg = Multigrid::new(square_fine(w, h, hole));
            // A consistent right-hand side: A applied to a smooth field.
            let zt = Split::from_fn(w, h, 0f32, |x, y| {
                ((x as f32) * 0.1).sin() + (y as f32 * 0.07).cos()
            });
            let mut b = Split::filled(w, h, 0f32);
            mg.apply_into(&zt, &mut b, None);
            let mut z = Split::filled(w, h, 0f32);
            let mut r = Split::filled(w, h, 0f32);
            let mut e = Split::filled(w, h, 0f32);
            let mut last = dot(&b, &b).sqrt();
            let mut factors = vec![];
            for _ in 0..8 {
                mg.apply_into(&z, &mut r, Some(&b));
                mg.precondition(&r, &mut e);
                for c in 0..2 {
                    z.c[c].iter_mut().zip(&e.c[c]).for_each(|(v, &u)| *v += u);
                }
                mg.apply_into(&z, &mut r, Some(&b));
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

    #[test]
    fn the_vcycle_is_symmetric() {
        // PCG needs a symmetric preconditioner: u·M v = v·M u.
        let (w, h) = (45, 38);
        let mut mg = Multigrid::new(square_fine(w, h, true));
        let active = |x: usize, y: usize| mg.fine.code.get(x, y) != 0;
        let u = Split::from_fn(w, h, 0f32, |x, y| {
            if active(x, y) {
                ((x * 13 + y * 7) % 17) as f32 - 8.0
            } else {
                0.0
            }
        });
        let v = Split::from_fn(w, h, 0f32, |x, y| {
            if active(x, y) {
                ((x * 5 + y * 11) % 19) as f32 - 9.0
            } else {
                0.0
            }
        });
        let (mut mu, mut mv) = (Split::filled(w, h, 0f32), Split::filled(w, h, 0f32));
        mg.precondition(&u, &mut mu);
        mg.precondition(&v, &mut mv);
        let (a, b) = (dot(&v, &mu), dot(&u, &mv));
        assert!((a - b).abs() <= 1e-4 * a.abs().max(b.abs()), "{a} vs {b}");
    }
}
