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

use rayon::prelude::*;

use super::multigrid::{Level, Multigrid, SolveReport};
use super::split::{Split, shift};
use crate::node::NodeError;
use crate::raster::Raster;

/// Largest height step of one arc (arc angle `atan(10)` = 84.29°).
pub const Q_MAX: f32 = 10.0;

/// A normal's arc representation `[sin α, cos α, sin β, cos β]`, with
/// `α = atan2(n_x, n_z)` and `β = atan2(n_y, n_z)`; `n_z` is taken as ≥ 0.
#[inline(always)]
pub fn arcs_of_normal(n: [f32; 3]) -> [f32; 4] {
    let nz = n[2].max(0.0);
    let (rx, ry) = (n[0].hypot(nz), n[1].hypot(nz));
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

/// `tan((a + b)/2)` from the `(sin, cos)` of `a` and `b`, clamped to `±Q_MAX`.
#[inline(always)]
pub fn half_tan(sa: f32, ca: f32, sb: f32, cb: f32) -> f32 {
    let (num, den) = (sa + sb, ca + cb);
    if num.abs() >= Q_MAX * den {
        if num == 0.0 { 0.0 } else { Q_MAX.copysign(num) }
    } else {
        num / den
    }
}

/// The Eq. 16 system of one domain, built once and solved for many
/// right-hand sides.
#[derive(Clone, Debug)]
pub struct HeightSystem {
    w: usize,
    h: usize,
    mg: Multigrid,
    /// Row-major: in the domain.
    domain: Vec<bool>,
    /// Row-major: the connected component of each pixel with edges (`u32::MAX`: none).
    comp: Vec<u32>,
    /// The same, split layout.
    comp_split: Split<u32>,
    /// Per component: sum of anchor weights is taken over these pixels.
    anchor: Vec<bool>,
    components: usize,
}

impl HeightSystem {
    /// The system on `domain` (row-major `w × h`), without the edges between
    /// two pixels of `no_pair`; `anchor` marks the pixels whose mean height
    /// is 0 in each component (see the module doc for the default).
    pub fn new(w: usize, h: usize, domain: &[bool], no_pair: &[bool], anchor: &[bool]) -> Self {
        let inside = |x: usize, y: usize| domain[y * w + x];
        let keep = |i: usize, j: usize| domain[i] && domain[j] && !(no_pair[i] && no_pair[j]);
        let er = Split::from_fn(w, h, 0f32, |x, y| {
            let i = y * w + x;
            f32::from(u8::from(x + 1 < w && keep(i, i + 1)))
        });
        let ed = Split::from_fn(w, h, 0f32, |x, y| {
            let i = y * w + x;
            f32::from(u8::from(y + 1 < h && keep(i, i + w)))
        });
        // Connected components of the edge graph (union–find, row-major order).
        let n = w * h;
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(p: &mut [u32], mut i: u32) -> u32 {
            while p[i as usize] != i {
                let g = p[p[i as usize] as usize];
                p[i as usize] = g;
                i = g;
            }
            i
        }
        let mut has_edge = vec![false; n];
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut link = |j: usize, parent: &mut Vec<u32>| {
                    has_edge[i] = true;
                    has_edge[j] = true;
                    let (a, b) = (find(parent, i as u32), find(parent, j as u32));
                    if a != b {
                        let (lo, hi) = (a.min(b), a.max(b));
                        parent[hi as usize] = lo;
                    }
                };
                if er.get(x, y) > 0.0 {
                    link(i + 1, &mut parent);
                }
                if ed.get(x, y) > 0.0 {
                    link(i + w, &mut parent);
                }
            }
        }
        let mut comp = vec![u32::MAX; n];
        let mut ids = vec![u32::MAX; n];
        let mut components = 0u32;
        for i in 0..n {
            if has_edge[i] {
                let r = find(&mut parent, i as u32) as usize;
                if ids[r] == u32::MAX {
                    ids[r] = components;
                    components += 1;
                }
                comp[i] = ids[r];
            }
        }
        let _ = inside;
        Self {
            w,
            h,
            mg: Multigrid::new(Level::new(er, ed)),
            domain: domain.to_vec(),
            comp_split: Split::from_fn(w, h, u32::MAX, |x, y| comp[y * w + x]),
            comp,
            anchor: anchor.to_vec(),
            components: components as usize,
        }
    }

    /// The default anchors of `domain`: pixels with a 4-neighbour inside the
    /// image but outside the domain.
    pub fn outline_anchors(w: usize, h: usize, domain: &[bool]) -> Vec<bool> {
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                domain[i]
                    && ((x > 0 && !domain[i - 1])
                        || (x + 1 < w && !domain[i + 1])
                        || (y > 0 && !domain[i - w])
                        || (y + 1 < h && !domain[i + w]))
            })
            .collect()
    }

    /// Weights (1 or 0) of the edges to the right.
    pub fn edge_right(&self) -> &Split<f32> {
        &self.mg.fine().er
    }

    /// Weights (1 or 0) of the edges down.
    pub fn edge_down(&self) -> &Split<f32> {
        &self.mg.fine().ed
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
        self.components
    }

    /// The right-hand side `Aᵀ q` for the arcs of every pixel.
    pub fn rhs_into(&self, arcs: &Split<[f32; 4]>, b: &mut Split<f32>) {
        let lev = self.mg.fine();
        let hw = arcs.hw;
        let h = self.h;
        if hw == 0 {
            return;
        }
        for c in 0..2 {
            let o = 1 - c;
            b.c[c]
                .par_chunks_mut(hw)
                .enumerate()
                .with_min_len(super::split::rows_per_task(hw))
                .for_each(|(y, brow)| {
                    let t = shift(c, y);
                    let me = arcs.row(c, y);
                    let other = arcs.row(o, y);
                    let ers = lev.er.row(c, y);
                    let ero = lev.er.row(o, y);
                    let eds = lev.ed.row(c, y);
                    for k in 0..hw {
                        let a = me[k];
                        let mut s = 0.0;
                        // Own right edge: q = −T_x, contributes −q.
                        if ers[k] > 0.0 {
                            let n = other[k + t];
                            s += half_tan(a[0], a[1], n[0], n[1]);
                        }
                        // Left edge (from the left neighbour): contributes +q = −T_x.
                        if k + t >= 1 && ero[k + t - 1] > 0.0 {
                            let n = other[k + t - 1];
                            s -= half_tan(a[0], a[1], n[0], n[1]);
                        }
                        // Own down edge: q = +T_y, contributes −q.
                        if eds[k] > 0.0 {
                            let n = arcs.row(o, y + 1)[k];
                            s -= half_tan(a[2], a[3], n[2], n[3]);
                        }
                        // Up edge (from the pixel above): contributes +q = +T_y.
                        if y > 0 && lev.ed.row(o, y - 1)[k] > 0.0 {
                            let n = arcs.row(o, y - 1)[k];
                            s += half_tan(a[2], a[3], n[2], n[3]);
                        }
                        let _ = h;
                        brow[k] = s;
                    }
                });
        }
    }

    /// `Σ_e ((zⱼ − zᵢ) − q_e)²` over the edges.
    pub fn energy(&self, z: &Split<f32>, arcs: &Split<[f32; 4]>) -> f64 {
        let lev = self.mg.fine();
        let (w, h) = (self.w, self.h);
        let rows: Vec<f64> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut e = 0.0f64;
                for x in 0..w {
                    let (zi, a) = (z.get(x, y), arcs.get(x, y));
                    if lev.er.get(x, y) > 0.0 {
                        let n = arcs.get(x + 1, y);
                        let r = z.get(x + 1, y) - zi + half_tan(a[0], a[1], n[0], n[1]);
                        e += f64::from(r * r);
                    }
                    if lev.ed.get(x, y) > 0.0 {
                        let n = arcs.get(x, y + 1);
                        let r = z.get(x, y + 1) - zi - half_tan(a[2], a[3], n[2], n[3]);
                        e += f64::from(r * r);
                    }
                }
                e
            })
            .collect();
        rows.iter().sum()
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
        let mut bc = b.clone();
        let (comp, nc) = (&self.comp_split, self.components);
        Self::remove_means(comp, nc, &mut bc);
        Self::remove_means(comp, nc, z);
        let rep = self
            .mg
            .solve_projected(&bc, z, tol, max_iterations, check, |v| {
                Self::remove_means(comp, nc, v)
            })?;
        Self::remove_means(comp, nc, z);
        Ok(rep)
    }

    /// Subtracts from `v` its mean over each component of `comp_split`
    /// (fixed row blocks summed in `f64`, combined in order: independent of
    /// the thread count).
    fn remove_means(comp_split: &Split<u32>, nc: usize, v: &mut Split<f32>) {
        if nc == 0 {
            return;
        }
        const ROWS: usize = 64;
        let (h, hw) = (v.h, v.hw);
        let blocks: Vec<(Vec<f64>, Vec<u64>)> = (0..h.div_ceil(ROWS))
            .into_par_iter()
            .map(|bk| {
                let (mut s, mut n) = (vec![0f64; nc], vec![0u64; nc]);
                for y in bk * ROWS..((bk + 1) * ROWS).min(h) {
                    for c in 0..2 {
                        let (vr, cr) = (v.row(c, y), comp_split.row(c, y));
                        for k in 0..hw {
                            let id = cr[k];
                            if id != u32::MAX {
                                s[id as usize] += f64::from(vr[k]);
                                n[id as usize] += 1;
                            }
                        }
                    }
                }
                (s, n)
            })
            .collect();
        let (mut s, mut n) = (vec![0f64; nc], vec![0u64; nc]);
        for (bs, bn) in &blocks {
            for i in 0..nc {
                s[i] += bs[i];
                n[i] += bn[i];
            }
        }
        let mean: Vec<f32> = s
            .iter()
            .zip(&n)
            .map(|(s, &n)| if n > 0 { (s / n as f64) as f32 } else { 0.0 })
            .collect();
        if mean.iter().all(|m| *m == 0.0) {
            return;
        }
        for c in 0..2 {
            let comp = &comp_split.c[c];
            v.c[c]
                .par_chunks_mut(hw.max(1) * ROWS)
                .zip(comp.par_chunks(hw.max(1) * ROWS))
                .for_each(|(vv, cc)| {
                    for (x, &id) in vv.iter_mut().zip(cc) {
                        if id != u32::MAX {
                            *x -= mean[id as usize];
                        }
                    }
                });
        }
    }

    /// Row-major heights: pixels without edges get the mean of their
    /// neighbours with edges, then each component is shifted so its anchors
    /// average 0. Pixels outside the domain are 0.
    #[allow(clippy::needless_range_loop)] // `i` indexes several row-major arrays at once
    pub fn finish(&self, z: &Split<f32>) -> Vec<f32> {
        let (w, h) = (self.w, self.h);
        let mut out = z.to_row_major();
        let n = w * h;
        // Isolated domain pixels.
        let mut fill = Vec::new();
        for i in 0..n {
            if self.domain[i] && self.comp[i] == u32::MAX {
                let (x, y) = (i % w, i / w);
                let (mut s, mut k) = (0f64, 0u32);
                let mut add = |j: usize| {
                    if self.comp[j] != u32::MAX {
                        s += f64::from(out[j]);
                        k += 1;
                    }
                };
                if x > 0 {
                    add(i - 1);
                }
                if x + 1 < w {
                    add(i + 1);
                }
                if y > 0 {
                    add(i - w);
                }
                if y + 1 < h {
                    add(i + w);
                }
                fill.push((
                    i,
                    if k > 0 {
                        (s / f64::from(k)) as f32
                    } else {
                        0.0
                    },
                ));
            }
        }
        for (i, v) in fill {
            out[i] = v;
        }
        // Constants per component.
        let nc = self.components;
        let mut sum = vec![0f64; nc];
        let mut cnt = vec![0u64; nc];
        let mut bsum = vec![0f64; nc];
        let mut bcnt = vec![0u64; nc];
        for i in 0..n {
            let c = self.comp[i];
            if c == u32::MAX {
                continue;
            }
            let c = c as usize;
            if self.anchor[i] {
                sum[c] += f64::from(out[i]);
                cnt[c] += 1;
            }
            let (x, y) = (i % w, i / w);
            if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
                bsum[c] += f64::from(out[i]);
                bcnt[c] += 1;
            }
        }
        let shift: Vec<f32> = (0..nc)
            .map(|c| {
                if cnt[c] > 0 {
                    (sum[c] / cnt[c] as f64) as f32
                } else if bcnt[c] > 0 {
                    (bsum[c] / bcnt[c] as f64) as f32
                } else {
                    0.0
                }
            })
            .collect();
        // Isolated pixels follow the component of a neighbour.
        for i in 0..n {
            if !self.domain[i] {
                out[i] = 0.0;
                continue;
            }
            let c = self.comp[i];
            if c != u32::MAX {
                out[i] -= shift[c as usize];
            } else {
                let (x, y) = (i % w, i / w);
                let nb = [
                    (x > 0).then(|| i - 1),
                    (x + 1 < w).then(|| i + 1),
                    (y > 0).then(|| i - w),
                    (y + 1 < h).then(|| i + w),
                ];
                if let Some(c) = nb
                    .iter()
                    .flatten()
                    .map(|&j| self.comp[j])
                    .find(|&c| c != u32::MAX)
                {
                    out[i] -= shift[c as usize];
                }
            }
        }
        out
    }
}

/// Settings of [`heights_from_normals`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightsOptions {
    /// Stop when `‖Aᵀq − AᵀA z‖ ≤ tolerance · ‖Aᵀq‖` (default 1e-5: in `f32`
    /// the residual stagnates near 1e-6).
    pub tolerance: f64,
    /// At most this many conjugate-gradient iterations.
    pub max_iterations: usize,
}

impl Default for HeightsOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-5,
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
    let arcs = Split::from_fn(w, h, [0.0, 1.0, 0.0, 1.0], |x, y| {
        let n = nd[y * w + x];
        if n.iter().all(|c| c.is_finite()) {
            arcs_of_normal(n)
        } else {
            [0.0, 1.0, 0.0, 1.0]
        }
    });
    let mut b = Split::filled(w, h, 0f32);
    sys.rhs_into(&arcs, &mut b);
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
    let rep = sys.solve(&b, &mut z, options.tolerance, options.max_iterations, check)?;
    let energy = sys.energy(&z, &arcs);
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
