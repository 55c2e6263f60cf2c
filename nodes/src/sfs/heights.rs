//! Heights from normals (paper Eq. 16): least squares over the 4-neighbour
//! pairs of the domain, `E₂ = Σ ((zⱼ − zᵢ) − qᵢⱼ)²`, with `qᵢⱼ` the height
//! step of the osculating arc between the two normals.
//!
//! **The arc.** Along `x` a normal has the arc angle `α = atan2(n_x, n_z)`;
//! for `j` the right neighbour of `i`, `qᵢⱼ = −tan((αᵢ + αⱼ)/2)` (for equal
//! angles, the slope `−n_x/n_z`). Along `y` the same with
//! `β = atan2(n_y, n_z)`; pixel rows run down while `y` points up, so for `j`
//! the pixel one row *below*, `qᵢⱼ = +tan((βᵢ + βⱼ)/2)`. The half-angle tangent
//! is computed without trigonometry, `tan((a + b)/2) = (sin a + sin b) /
//! (cos a + cos b)`, from each normal's `(sin, cos)` pair ([`arcs_of_normal`]),
//! and clamped to `±`[`Q_MAX`] (an arc of ±84.3°).
//!
//! **Edges.** Every 4-neighbour pair inside the domain, except pairs whose
//! two normals are both perpendicular to the view (`n_z ≈ 0`, e.g. two
//! silhouette pixels): the arc between two horizontal normals is undefined
//! and its clamped `±10` would be imposed *along* the silhouette. A domain
//! pixel left without edges gets the mean of its neighbours that have some.
//!
//! **Solve.** The normal equations `Aᵀ A z = Aᵀ q` (a graph Laplacian) are
//! solved by conjugate gradients preconditioned by geometric multigrid
//! ([`super::multigrid`]), from 0 or a given start. The constant of each
//! connected component is fixed so that its outline averages 0: the outline
//! is the component's pixels with a 4-neighbour inside the image but outside
//! the domain; a component without any (it fills the image) uses its pixels
//! on the image border.
//!
//! **Tolerance.** [`HeightsOptions`] stops at a relative residual of 1e-4.
//! Measured on the 20 MP bench input (`SFS_BENCH_TIGHT=1` of
//! `benches/sfs.rs`: exact normals of a smooth surface spanning 1170 px on
//! an irregular blob), the error against the exact surface is the
//! discretisation's: RMSE 0.08660 px solved to 1e-7, 0.08664 px at 1e-4
//! (6 iterations), whose heights differ from the tight solve by 2.8e-4 px
//! RMS, 1.1e-3 px at most. 1e-5 costs one more iteration for a difference
//! of 4e-5 px; 1e-3 saves one but moves the heights by up to 0.011 px and
//! the RMSE to 0.0877 px.
//!
//! **Cost.** The build is a few parallel passes: edge bits per pixel, the
//! components from the runs of pixels linked by right edges (union–find
//! over runs, not pixels), the arcs of each normal computed once with the
//! two steps `q` of its right and lower edges. The solve is memory-bound;
//! see [`super::multigrid`] for how its passes were cut.

use rayon::prelude::*;

use super::multigrid::{DOWN, Fine, LEFT, Multigrid, NullSpace, RIGHT, SolveReport, UP};
use super::split::{Split, rows_per_task, shift};
use crate::node::NodeError;
use crate::raster::Raster;

/// Largest height step of one arc (arc angle `atan(10)` = 84.29°).
pub const Q_MAX: f32 = 10.0;

/// A normal's arc representation `[sin α, cos α, sin β, cos β]`, with
/// `α = atan2(n_x, n_z)` and `β = atan2(n_y, n_z)`; `n_z` is taken as ≥ 0.
#[inline(always)]
pub fn arcs_of_normal(n: [f32; 3]) -> [f32; 4] {
    let nz = n[2].max(0.0);
    arcs_from(n, nz, n[0].hypot(nz), n[1].hypot(nz))
}

/// The arcs of `n` given `n_z ≥ 0` and the two hypotenuses `rx = |(n_x, n_z)|`,
/// `ry = |(n_y, n_z)|` (an arc is flat where its hypotenuse is 0).
#[inline(always)]
fn arcs_from(n: [f32; 3], nz: f32, rx: f32, ry: f32) -> [f32; 4] {
    let (sx, cx) = if rx > 0.0 {
        (n[0] / rx, nz / rx)
    } else {
        (0.0, 1.0)
    };
    let (sy, cy) = if ry > 0.0 {
        (n[1] / ry, nz / ry)
    } else {
        (0.0, 1.0)
    };
    [sx, cx, sy, cy]
}

/// [`arcs_of_normal`] with `√(a² + b²)` for the hypotenuse (several times
/// faster than `hypot`; the same to rounding for unit normals, and without
/// NaN for any finite input), `[0, 1, 0, 1]` for a non-finite normal.
#[inline(always)]
fn arcs_fast(n: [f32; 3]) -> [f32; 4] {
    if !(n[0].is_finite() && n[1].is_finite() && n[2].is_finite()) {
        return [0.0, 1.0, 0.0, 1.0];
    }
    let nz = n[2].max(0.0);
    arcs_from(
        n,
        nz,
        (n[0] * n[0] + nz * nz).sqrt(),
        (n[1] * n[1] + nz * nz).sqrt(),
    )
}

/// `tan((a + b)/2)` from the `(sin, cos)` of `a` and `b`, clamped to `±Q_MAX`.
#[inline(always)]
pub fn half_tan(sa: f32, ca: f32, sb: f32, cb: f32) -> f32 {
    let (num, den) = (sa + sb, ca + cb);
    // Both results are computed and one is selected (no branch), so the
    // coupled sweep's lanes vectorise; the division's result is discarded
    // where it would saturate (or be 0/0).
    let ratio = num / den;
    let saturated = if num == 0.0 { 0.0 } else { Q_MAX.copysign(num) };
    if num.abs() >= Q_MAX * den {
        saturated
    } else {
        ratio
    }
}

/// One row of [`HeightSystem::steps_into`] (shift `t`, edge bits `cr`; the
/// arcs of the row, of the other colour's same row and of its next row).
/// Vector clones, as the multigrid's rows.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn steps_row(
    t: usize,
    cr: &[u8],
    me: &[[f32; 4]],
    right: &[[f32; 4]],
    down: &[[f32; 4]],
    xrow: &mut [f32],
    yrow: &mut [f32],
) {
    const L: usize = 8;
    let hw = me.len();
    // One entry's steps (the right neighbour's index clamped: the last
    // entry of a row with t = 1 has no right neighbour, nor a right edge).
    let one = |k: usize| {
        let (a, n, d) = (me[k], right[(k + t).min(hw - 1)], down[k]);
        (
            -half_tan(a[0], a[1], n[0], n[1]),
            half_tan(a[2], a[3], d[2], d[3]),
        )
    };
    // Whole chunks whose right neighbours all exist: the records are
    // copied into per-field lanes, then the steps run as vector
    // instructions (the same operations, so the same bits).
    let full = hw.saturating_sub(t) / L * L;
    for k0 in (0..full).step_by(L) {
        let mut f = [[0f32; L]; 8];
        for l in 0..L {
            let (a, n, d) = (me[k0 + l], right[k0 + l + t], down[k0 + l]);
            [f[0][l], f[1][l], f[2][l], f[3][l]] = a;
            [f[4][l], f[5][l]] = [n[0], n[1]];
            [f[6][l], f[7][l]] = [d[2], d[3]];
        }
        let cd: [u8; L] = cr[k0..k0 + L].try_into().expect("a chunk");
        let (mut xs, mut ys) = ([0f32; L], [0f32; L]);
        for l in 0..L {
            let sx = -half_tan(f[0][l], f[1][l], f[4][l], f[5][l]);
            let sy = half_tan(f[2][l], f[3][l], f[6][l], f[7][l]);
            xs[l] = if cd[l] & RIGHT != 0 { sx } else { 0.0 };
            ys[l] = if cd[l] & DOWN != 0 { sy } else { 0.0 };
        }
        xrow[k0..k0 + L].copy_from_slice(&xs);
        yrow[k0..k0 + L].copy_from_slice(&ys);
    }
    for k in full..hw {
        let (sx, sy) = one(k);
        let cd = cr[k];
        xrow[k] = if cd & RIGHT != 0 { sx } else { 0.0 };
        yrow[k] = if cd & DOWN != 0 { sy } else { 0.0 };
    }
}

/// One row's part of [`HeightSystem::energy_steps`] (shift `t`, edge bits
/// `cr`; the row's heights, the other colour's in the same row and the
/// next, the steps right and down), summed one entry after the other.
/// Vector clones, as the multigrid's rows (the rows cut to one length, so
/// that their loads lose their bounds checks).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn energy_steps_row(t: usize, cr: &[u8], [zs, zo, zd, xs, ys]: [&[f32]; 5]) -> f64 {
    let hw = cr.len();
    let (zs, zo, zd, xs, ys) = (&zs[..hw], &zo[..hw], &zd[..hw], &xs[..hw], &ys[..hw]);
    let t = t.min(1);
    let mut e = 0f64;
    for (k, &cd) in cr.iter().enumerate() {
        if cd & RIGHT != 0 && k + t < hw {
            let r = zo[k + t] - zs[k] - xs[k];
            e += f64::from(r * r);
        }
        if cd & DOWN != 0 {
            let r = zd[k] - zs[k] - ys[k];
            e += f64::from(r * r);
        }
    }
    e
}

/// The Eq. 16 system of one domain, built once and solved for many
/// right-hand sides.
#[derive(Clone, Debug)]
pub struct HeightSystem {
    w: usize,
    h: usize,
    mg: Multigrid,
    /// The connected components of the edge graph, as runs per row.
    ns: NullSpace,
    /// Row-major indices of the anchor pixels that have edges.
    anchors: Vec<u32>,
    /// Row-major indices of the domain pixels without edges.
    isolated: Vec<u32>,
}

/// Union–find root with path halving.
fn find(p: &mut [u32], mut i: u32) -> u32 {
    while p[i as usize] != i {
        let g = p[p[i as usize] as usize];
        p[i as usize] = g;
        i = g;
    }
    i
}

impl HeightSystem {
    /// The system on `domain` (row-major `w × h`), without the edges between
    /// two pixels of `no_pair`; `anchor` marks the pixels whose mean height
    /// is 0 in each component (see the module doc for the default).
    pub fn new(w: usize, h: usize, domain: &[bool], no_pair: &[bool], anchor: &[bool]) -> Self {
        let n = w * h;
        assert!(domain.len() == n && no_pair.len() == n && anchor.len() == n);
        let hw = w.div_ceil(2);
        let keep = |i: usize, j: usize| domain[i] && domain[j] && !(no_pair[i] && no_pair[j]);
        // Edge bits and, per row, the chains of cells linked by right edges.
        let mut code = Split::filled(w, h, 0u8);
        let chains: Vec<Vec<(u32, u32)>> = if hw == 0 {
            vec![vec![]; h]
        } else {
            let [c0, c1] = &mut code.c;
            c0.par_chunks_mut(hw)
                .zip(c1.par_chunks_mut(hw))
                .enumerate()
                .with_min_len(rows_per_task(w))
                .map(|(y, (r0, r1))| {
                    let mut chains = Vec::new();
                    let mut start = 0;
                    let mut open = false;
                    for x in 0..w {
                        let i = y * w + x;
                        let right = x + 1 < w && keep(i, i + 1);
                        let left = x > 0 && keep(i - 1, i);
                        let down = y + 1 < h && keep(i, i + w);
                        let up = y > 0 && keep(i - w, i);
                        let cd = (u8::from(right) * RIGHT)
                            | (u8::from(down) * DOWN)
                            | (u8::from(left) * LEFT)
                            | (u8::from(up) * UP);
                        if (x + y) & 1 == 0 {
                            r0[x >> 1] = cd;
                        } else {
                            r1[x >> 1] = cd;
                        }
                        if cd != 0 {
                            if !open {
                                start = x;
                                open = true;
                            }
                            if !right {
                                chains.push((start as u32, x as u32 + 1));
                                open = false;
                            }
                        }
                    }
                    chains
                })
                .collect()
        };
        // Chains linked by down edges (row y to y + 1), in row order.
        let mut offset = Vec::with_capacity(h + 1);
        offset.push(0u32);
        for c in &chains {
            offset.push(offset[offset.len() - 1] + c.len() as u32);
        }
        let links: Vec<Vec<(u32, u32)>> = (0..h.saturating_sub(1))
            .into_par_iter()
            .with_min_len(16)
            .map(|y| {
                let (a, b) = (&chains[y], &chains[y + 1]);
                let mut out = Vec::new();
                let (mut i, mut j) = (0, 0);
                while i < a.len() && j < b.len() {
                    let (lo, hi) = (a[i].0.max(b[j].0), a[i].1.min(b[j].1));
                    if lo < hi && (lo..hi).any(|x| code.get(x as usize, y) & DOWN != 0) {
                        out.push((offset[y] + i as u32, offset[y + 1] + j as u32));
                    }
                    if a[i].1 < b[j].1 {
                        i += 1;
                    } else {
                        j += 1;
                    }
                }
                out
            })
            .collect();
        let total = offset[h] as usize;
        let mut parent: Vec<u32> = (0..total as u32).collect();
        for (a, b) in links.iter().flatten() {
            let (ra, rb) = (find(&mut parent, *a), find(&mut parent, *b));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
        // Component ids in order of first chain (row-major order of first pixel).
        let mut ids = vec![u32::MAX; total];
        let mut components = 0u32;
        let mut row_runs = Vec::with_capacity(h);
        for (y, cs) in chains.iter().enumerate() {
            let mut runs: Vec<(u32, u32, u32)> = Vec::with_capacity(cs.len());
            for (j, &(x0, x1)) in cs.iter().enumerate() {
                let r = find(&mut parent, offset[y] + j as u32) as usize;
                if ids[r] == u32::MAX {
                    ids[r] = components;
                    components += 1;
                }
                let id = ids[r];
                match runs.last_mut() {
                    Some(last) if last.1 == x0 && last.2 == id => last.1 = x1,
                    _ => runs.push((x0, x1, id)),
                }
            }
            row_runs.push(runs);
        }
        let ns = NullSpace::new(row_runs, components as usize);
        // Anchors with edges and domain pixels without, row by row in order.
        let (anchors, isolated): (Vec<Vec<u32>>, Vec<Vec<u32>>) = (0..h)
            .into_par_iter()
            .with_min_len(16)
            .map(|y| {
                let (mut a, mut iso) = (Vec::new(), Vec::new());
                for x in 0..w {
                    let i = y * w + x;
                    let has = code.get(x, y) != 0;
                    if has && anchor[i] {
                        a.push(i as u32);
                    }
                    if !has && domain[i] {
                        iso.push(i as u32);
                    }
                }
                (a, iso)
            })
            .unzip();
        let (anchors, isolated) = (anchors.concat(), isolated.concat());
        Self {
            w,
            h,
            mg: Multigrid::new(Fine::new(code)),
            ns,
            anchors,
            isolated,
        }
    }

    /// The default anchors of `domain`: pixels with a 4-neighbour inside the
    /// image but outside the domain.
    pub fn outline_anchors(w: usize, h: usize, domain: &[bool]) -> Vec<bool> {
        let mut out = vec![false; w * h];
        if w == 0 {
            return out;
        }
        out.par_chunks_mut(w)
            .enumerate()
            .with_min_len(rows_per_task(w))
            .for_each(|(y, row)| {
                for (x, o) in row.iter_mut().enumerate() {
                    let i = y * w + x;
                    *o = domain[i]
                        && ((x > 0 && !domain[i - 1])
                            || (x + 1 < w && !domain[i + 1])
                            || (y > 0 && !domain[i - w])
                            || (y + 1 < h && !domain[i + w]));
                }
            });
        out
    }

    fn code(&self) -> &Split<u8> {
        &self.mg.fine().code
    }

    /// Weights (1 or 0) of the edges to the right.
    pub fn edge_right(&self) -> Split<f32> {
        self.edge_weights(RIGHT)
    }

    /// Weights (1 or 0) of the edges down.
    pub fn edge_down(&self) -> Split<f32> {
        self.edge_weights(DOWN)
    }

    fn edge_weights(&self, bit: u8) -> Split<f32> {
        let code = self.code();
        Split {
            w: code.w,
            h: code.h,
            hw: code.hw,
            c: [0, 1].map(|c| {
                code.c[c]
                    .iter()
                    .map(|&cd| f32::from(u8::from(cd & bit != 0)))
                    .collect()
            }),
        }
    }

    /// Grid size.
    pub fn size(&self) -> (usize, usize) {
        (self.w, self.h)
    }

    /// Multigrid levels.
    pub fn depth(&self) -> usize {
        self.mg.depth()
    }

    /// Number of connected components of the edge graph.
    pub fn components(&self) -> usize {
        self.ns.count
    }

    /// The right-hand side `Aᵀ q` for the arcs of every pixel: the steps of
    /// [`HeightSystem::steps_into`], summed by
    /// [`HeightSystem::rhs_from_steps_into`].
    pub fn rhs_into(&self, arcs: &Split<[f32; 4]>, b: &mut Split<f32>) {
        let (w, h) = (arcs.w, arcs.h);
        let (mut qx, mut qy) = (Split::filled(w, h, 0f32), Split::filled(w, h, 0f32));
        self.steps_into(arcs, &mut qx, &mut qy);
        self.rhs_from_steps_into(&qx, &qy, b);
    }

    /// The arc height steps of every edge from row-major normals: `qx` of
    /// the edge to the right (`−tan((αᵢ + αⱼ)/2)`), `qy` of the edge down
    /// (`+tan((βᵢ + βⱼ)/2)`), 0 where there is no edge. Each normal's arcs
    /// are computed once (rows in blocks, the next row's arcs kept).
    pub fn steps(&self, normals: &[[f32; 3]]) -> (Split<f32>, Split<f32>) {
        const ROWS: usize = 8;
        let (w, h) = (self.w, self.h);
        let hw = w.div_ceil(2);
        let mut qx = Split::filled(w, h, 0f32);
        let mut qy = Split::filled(w, h, 0f32);
        if hw == 0 {
            return (qx, qy);
        }
        let code = self.code();
        let arcs_row = |y: usize, out: &mut Vec<[f32; 4]>| {
            out.clear();
            out.extend(normals[y * w..(y + 1) * w].iter().map(|&n| arcs_fast(n)));
        };
        let [x0, x1] = &mut qx.c;
        let [y0, y1] = &mut qy.c;
        x0.par_chunks_mut(ROWS * hw)
            .zip(x1.par_chunks_mut(ROWS * hw))
            .zip(
                y0.par_chunks_mut(ROWS * hw)
                    .zip(y1.par_chunks_mut(ROWS * hw)),
            )
            .enumerate()
            .for_each(|(bk, ((x0, x1), (y0, y1)))| {
                let (mut cur, mut next) = (Vec::with_capacity(w), Vec::with_capacity(w));
                let (mut rx, mut ry) = (vec![0f32; w], vec![0f32; w]);
                let ys = bk * ROWS..((bk + 1) * ROWS).min(h);
                arcs_row(ys.start, &mut cur);
                for (j, y) in ys.enumerate() {
                    let has_next = y + 1 < h;
                    if has_next {
                        arcs_row(y + 1, &mut next);
                    }
                    for x in 0..w {
                        let (a, cd) = (cur[x], code.get(x, y));
                        rx[x] = if cd & RIGHT != 0 {
                            let n = cur[x + 1];
                            -half_tan(a[0], a[1], n[0], n[1])
                        } else {
                            0.0
                        };
                        ry[x] = if cd & DOWN != 0 {
                            let n = next[x];
                            half_tan(a[2], a[3], n[2], n[3])
                        } else {
                            0.0
                        };
                    }
                    let row = j * hw..(j + 1) * hw;
                    let t = y & 1; // x of entry k of colour 0 is 2k + t
                    let (e, o) = if t == 0 {
                        (&mut x0[row.clone()], &mut x1[row.clone()])
                    } else {
                        (&mut x1[row.clone()], &mut x0[row.clone()])
                    };
                    deinterleave(&rx, e, o);
                    let (e, o) = if t == 0 {
                        (&mut y0[row.clone()], &mut y1[row.clone()])
                    } else {
                        (&mut y1[row.clone()], &mut y0[row])
                    };
                    deinterleave(&ry, e, o);
                    std::mem::swap(&mut cur, &mut next);
                }
            });
        (qx, qy)
    }

    /// The right-hand side `Aᵀ q` from the steps of [`HeightSystem::steps`].
    pub fn rhs_from_steps(&self, qx: &Split<f32>, qy: &Split<f32>) -> Split<f32> {
        let mut b = Split::filled(qx.w, qx.h, 0f32);
        self.rhs_from_steps_into(qx, qy, &mut b);
        b
    }

    /// The steps of every edge from the arcs of each cell (split layout):
    /// `qx` of the edge to the right (`−tan((αᵢ + αⱼ)/2)`), `qy` of the edge
    /// down (`+tan((βᵢ + βⱼ)/2)`), 0 where there is no edge: one half-angle
    /// per edge, which the right-hand side and the Eq. 16 energy of the
    /// coupled mode's every outer iteration share.
    pub fn steps_into(&self, arcs: &Split<[f32; 4]>, qx: &mut Split<f32>, qy: &mut Split<f32>) {
        let code = self.code();
        let (hw, h) = (arcs.hw, arcs.h);
        if hw == 0 {
            return;
        }
        for c in 0..2 {
            let o = 1 - c;
            qx.c[c]
                .par_chunks_mut(hw)
                .zip(qy.c[c].par_chunks_mut(hw))
                .enumerate()
                .with_min_len(rows_per_task(hw))
                .for_each(|(y, (xrow, yrow))| {
                    let right = arcs.row(o, y);
                    let down = if y + 1 < h { arcs.row(o, y + 1) } else { right };
                    let (t, cr, me) = (shift(c, y), code.row(c, y), arcs.row(c, y));
                    steps_row(t, cr, me, right, down, xrow, yrow);
                });
        }
    }

    /// [`HeightSystem::rhs_from_steps`] into `b`.
    pub fn rhs_from_steps_into(&self, qx: &Split<f32>, qy: &Split<f32>, b: &mut Split<f32>) {
        let hw = qx.hw;
        if hw == 0 {
            return;
        }
        let zeros = vec![0f32; hw];
        for c in 0..2 {
            let o = 1 - c;
            b.c[c]
                .par_chunks_mut(hw)
                .enumerate()
                .with_min_len(rows_per_task(hw))
                .for_each(|(y, brow)| {
                    let t = shift(c, y);
                    let (xs, xo, ys) = (qx.row(c, y), qx.row(o, y), qy.row(c, y));
                    let yu = if y > 0 { qy.row(o, y - 1) } else { &zeros[..] };
                    // −q_right + q_left − q_down + q_up (each 0 without its edge).
                    if t == 1 {
                        for k in 0..hw {
                            brow[k] = -xs[k] + xo[k] - ys[k] + yu[k];
                        }
                    } else {
                        brow[0] = -xs[0] - ys[0] + yu[0];
                        for k in 1..hw {
                            brow[k] = -xs[k] + xo[k - 1] - ys[k] + yu[k];
                        }
                    }
                });
        }
    }

    /// `Σ_e ((zⱼ − zᵢ) − q_e)²` from the steps of [`HeightSystem::steps`]
    /// (rows summed in `f64`, combined in order).
    pub fn energy_steps(&self, z: &Split<f32>, qx: &Split<f32>, qy: &Split<f32>) -> f64 {
        let (h, hw) = (z.h, z.hw);
        if hw == 0 {
            return 0.0;
        }
        let code = self.code();
        let mut total = 0.0;
        for c in 0..2 {
            let o = 1 - c;
            let rows: Vec<f64> = (0..h)
                .into_par_iter()
                .with_min_len(rows_per_task(hw))
                .map(|y| {
                    let t = shift(c, y);
                    let (zs, zo, cr) = (z.row(c, y), z.row(o, y), code.row(c, y));
                    let zd = if y + 1 < h { z.row(o, y + 1) } else { zo };
                    let (xs, ys) = (qx.row(c, y), qy.row(c, y));
                    energy_steps_row(t, cr, [zs, zo, zd, xs, ys])
                })
                .collect();
            total += rows.iter().sum::<f64>();
        }
        total
    }

    /// Solves for `z` from its current value (see [`Multigrid::solve`]).
    ///
    /// The system is singular (a constant per component). In `f32` a
    /// right-hand side is consistent only up to rounding, and conjugate
    /// gradients on an inconsistent singular system drift along the null
    /// space; warm-started solve after solve, the drift feeds on itself
    /// (the rounding of `A z` grows with `|z|`). So `b` is made consistent
    /// (its mean removed per component) and `z` is returned with zero mean
    /// per component; [`HeightSystem::finish`] fixes the constants.
    pub fn solve<E>(
        &mut self,
        b: &Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
        check: impl FnMut(usize) -> Result<(), E>,
    ) -> Result<SolveReport, E> {
        let b = self.mg.copy_of(b);
        self.solve_owned(b, z, tol, max_iterations, check)
    }

    /// [`HeightSystem::solve`] for the coupled mode's z steps, with six of
    /// its passes fewer ([`Multigrid::solve_projected`] straight on `b`):
    /// `b` is neither copied nor made consistent first (the residual's mean
    /// is removed, the same in exact arithmetic), and `z` is not centred
    /// first; no cancellation check. It must
    /// come in with zero mean per component, as the last step left it (or a
    /// linear combination of such states, as momentum makes), and it leaves
    /// with zero mean again, so the drift `solve` guards against cannot
    /// build up.
    pub fn step(
        &mut self,
        b: &Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
    ) -> SolveReport {
        let never = |_| Ok::<(), std::convert::Infallible>(());
        let rep = match self
            .mg
            .solve_projected(b, z, tol, max_iterations, never, Some(&self.ns))
        {
            Ok(rep) => rep,
            Err(e) => match e {},
        };
        self.ns.remove_means(z);
        rep
    }

    /// [`HeightSystem::solve`] consuming `b`.
    fn solve_owned<E>(
        &mut self,
        mut b: Split<f32>,
        z: &mut Split<f32>,
        tol: f64,
        max_iterations: usize,
        check: impl FnMut(usize) -> Result<(), E>,
    ) -> Result<SolveReport, E> {
        self.ns.remove_means(&mut b);
        self.ns.remove_means(z);
        let rep =
            self.mg
                .solve_projected_owned(b, z, tol, max_iterations, check, Some(&self.ns))?;
        self.ns.remove_means(z);
        Ok(rep)
    }

    /// Row-major heights: pixels without edges get the mean of their
    /// neighbours with edges, then each component is shifted so its anchors
    /// average 0. Pixels outside the domain are 0.
    pub fn finish(&self, z: &Split<f32>) -> Vec<f32> {
        let (w, h) = (self.w, self.h);
        let n = w * h;
        let has = |x: usize, y: usize| self.code().get(x, y) != 0;
        let neighbours = |i: usize| {
            let (x, y) = (i % w, i / w);
            [
                (x > 0).then(|| (x - 1, y)),
                (x + 1 < w).then(|| (x + 1, y)),
                (y > 0).then(|| (x, y - 1)),
                (y + 1 < h).then(|| (x, y + 1)),
            ]
        };
        // Isolated domain pixels: the mean of their neighbours with edges.
        let fill: Vec<(usize, f32)> = self
            .isolated
            .iter()
            .map(|&i| {
                let (mut s, mut k) = (0f64, 0u32);
                for (x, y) in neighbours(i as usize).into_iter().flatten() {
                    if has(x, y) {
                        s += f64::from(z.get(x, y));
                        k += 1;
                    }
                }
                let v = if k > 0 {
                    (s / f64::from(k)) as f32
                } else {
                    0.0
                };
                (i as usize, v)
            })
            .collect();
        // Constants per component: the mean over its anchors, else over its
        // pixels on the image border.
        let nc = self.ns.count;
        let mut sum = vec![0f64; nc];
        let mut cnt = vec![0u64; nc];
        for &i in &self.anchors {
            let (x, y) = (i as usize % w, i as usize / w);
            if let Some(c) = self.ns.at(x, y) {
                sum[c as usize] += f64::from(z.get(x, y));
                cnt[c as usize] += 1;
            }
        }
        if cnt.contains(&0) {
            let mut bsum = vec![0f64; nc];
            let mut bcnt = vec![0u64; nc];
            for y in 0..h {
                let xs: Vec<usize> = if y == 0 || y + 1 == h {
                    (0..w).collect()
                } else {
                    vec![0, w - 1]
                };
                for x in xs {
                    if let Some(c) = self.ns.at(x, y) {
                        bsum[c as usize] += f64::from(z.get(x, y));
                        bcnt[c as usize] += 1;
                    }
                }
                if w == 1 && !(y == 0 || y + 1 == h) {
                    // x = 0 = w − 1 was counted twice.
                    if let Some(c) = self.ns.at(0, y) {
                        bsum[c as usize] -= f64::from(z.get(0, y));
                        bcnt[c as usize] -= 1;
                    }
                }
            }
            for c in 0..nc {
                if cnt[c] == 0 {
                    (sum[c], cnt[c]) = (bsum[c], bcnt[c]);
                }
            }
        }
        let shift: Vec<f32> = (0..nc)
            .map(|c| {
                if cnt[c] > 0 {
                    (sum[c] / cnt[c] as f64) as f32
                } else {
                    0.0
                }
            })
            .collect();
        let mut out = vec![0f32; n];
        if w > 0 {
            out.par_chunks_mut(w)
                .enumerate()
                .with_min_len(rows_per_task(w))
                .for_each(|(y, row)| {
                    for &(x0, x1, id) in self.ns.row(y) {
                        let s = shift[id as usize];
                        let (x0, x1) = (x0 as usize, x1 as usize);
                        for (x, o) in (x0..x1).zip(&mut row[x0..x1]) {
                            *o = z.get(x, y) - s;
                        }
                    }
                });
        }
        // Isolated pixels follow the component of a neighbour.
        for (i, v) in fill {
            let c = neighbours(i)
                .into_iter()
                .flatten()
                .find_map(|(x, y)| self.ns.at(x, y));
            out[i] = match c {
                Some(c) => v - shift[c as usize],
                None => v,
            };
        }
        out
    }
}

/// Entries `x = 2k` of `row` into `even[k]`, `x = 2k + 1` into `odd[k]`.
#[inline(always)]
fn deinterleave(row: &[f32], even: &mut [f32], odd: &mut [f32]) {
    for (k, e) in even.iter_mut().enumerate() {
        if let Some(&v) = row.get(2 * k) {
            *e = v;
        }
    }
    for (k, o) in odd.iter_mut().enumerate() {
        if let Some(&v) = row.get(2 * k + 1) {
            *o = v;
        }
    }
}

/// Settings of [`heights_from_normals`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightsOptions {
    /// Stop when `‖Aᵀq − AᵀA z‖ ≤ tolerance · ‖Aᵀq‖` (default 1e-4, see
    /// the module doc; in `f32` the residual stagnates near 1e-6–1e-7).
    pub tolerance: f64,
    /// At most this many conjugate-gradient iterations.
    pub max_iterations: usize,
}

impl Default for HeightsOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-4,
            max_iterations: 200,
        }
    }
}

/// What [`heights_from_normals`] reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightsReport {
    /// Conjugate-gradient iterations.
    pub iterations: usize,
    /// Final relative residual of the normal equations.
    pub relative_residual: f64,
    /// Final `E₂`.
    pub energy: f64,
    /// Multigrid levels.
    pub levels: usize,
    /// Connected components of the edge graph.
    pub components: usize,
}

/// Heights (in pixels) from unit normals (paper frame) on `domain` by Eq. 16;
/// 0 outside the domain. `start` is an optional initial guess; `check` is
/// called between iterations (progress, cancellation).
pub fn heights_from_normals(
    normals: &Raster<[f32; 3]>,
    domain: &Raster<bool>,
    start: Option<&Raster<f32>>,
    options: &HeightsOptions,
    check: impl FnMut(usize) -> Result<(), NodeError>,
) -> Result<(Raster<f32>, HeightsReport), NodeError> {
    let (w, h) = normals.size();
    if domain.size() != (w, h) || start.is_some_and(|s| s.size() != (w, h)) {
        return Err(NodeError::Invalid(format!(
            "normals ({w}×{h}), domain ({}×{}) and start must have the same size",
            domain.width(),
            domain.height()
        )));
    }
    let d = domain.data();
    let nd = normals.data();
    let horizontal: Vec<bool> = nd
        .par_iter()
        .map(|n| n[2].is_nan() || n[2] <= 1e-6)
        .collect();
    let anchors = HeightSystem::outline_anchors(w, h, d);
    let mut sys = HeightSystem::new(w, h, d, &horizontal, &anchors);
    let (qx, qy) = sys.steps(nd);
    let b = sys.rhs_from_steps(&qx, &qy);
    let mut z = match start {
        Some(s) => Split::from_fn(w, h, 0.0, |x, y| {
            let v = *s.at(x, y);
            if d[y * w + x] && v.is_finite() {
                v
            } else {
                0.0
            }
        }),
        None => Split::filled(w, h, 0f32),
    };
    let rep = sys.solve_owned(b, &mut z, options.tolerance, options.max_iterations, check)?;
    let energy = sys.energy_steps(&z, &qx, &qy);
    let out = sys.finish(&z);
    let report = HeightsReport {
        iterations: rep.iterations,
        relative_residual: rep.relative_residual,
        energy,
        levels: sys.depth(),
        components: sys.components(),
    };
    let raster = Raster::from_vec(w, h, out).expect("w·h values");
    Ok((raster, report))
}
