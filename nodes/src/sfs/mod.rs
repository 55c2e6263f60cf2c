//! `sfs` → Z_main (paper §2.3.3, Eqs. 9–16): shape from shading per segment.
//!
//! For every selected segment (domain D) the normals minimise the paper's
//! functional, `E = Σ_D (Yᵢ − Nᵢ·L)² + λ Σ_(i,j) |Nᵢ − Nⱼ|²` (Eq. 11), under
//! its constraints: `N = (0, 0, 1)` outside D (Eq. 13), the silhouette
//! boundary condition on the outline (normals perpendicular to the view,
//! outward for a convex segment, inward for a concave one), `N = L` on white
//! pixels (Eq. 14) and the morphological boundary conditions around white
//! regions the user marks as a local maximum or minimum ([`problem`]). The
//! heights Z_main then come from the normals by the osculating-arc least
//! squares of Eq. 16 ([`heights`]), constant fixed so the outline averages 0.
//! Everything starts from Z_rough (the `inflate` node), as in the paper.
//!
//! Two modes:
//! * `coupled` (default, [`coupled`]): unit normals with the Eq. 16 term as
//!   a coupling, alternating normal sweeps and height solves on one energy,
//!   coarse to fine. It stays accurate at convergence under oblique light.
//! * `paper` ([`paper`]): the literal unnormalised quadratic, normalised at
//!   the end, then Eq. 16 — exact under frontal light, biased when the light
//!   is oblique. Its linear system is solved by multigrid-preconditioned CG
//!   with the paper's per-pixel update as the red-black smoother (a few
//!   dozen iterations where SOR needs thousands of sweeps).
//!
//! **λ is scale-free.** `|Nᵢ − Nⱼ|²` of a smooth surface scales with the
//! square of the pixel size, so the same shape at half the resolution needs
//! a quarter of the per-pair weight. The parameter `lambda` is the per-pair
//! weight of a segment whose inscribed radius is 100 px; a segment of radius
//! `r` px uses `λ_px = lambda·(r/100)²`, which gives the same shape at every
//! preview scale and for every segment size.
//!
//! **Output.** `z_main` is normalised per segment like Z_rough, so that the
//! blend weights mean the same thing: a convex segment is divided by its
//! largest height (outline mean 0, peak 1, clamped to [0, 1]); a concave one
//! by its deepest point (clamped to [−1, 0]). The raw range in pixels is in
//! the stats. `normals` are the solved unit normals (paper frame), `(0, 0, 1)`
//! outside the solved segments. Segments that touch the image border are
//! solved too: their border pixels are not silhouette and stay free.
//!
//! **Bad input** (each tested): a light that is not finite or has `lz ≤ 0`
//! and `λ ≤ 0` are errors naming the port or parameter. A job whose label has
//! no pixel is skipped (Z_main 0, no entry in the report). A one-pixel
//! segment is its own outline: Z_main 0 there. An all-white segment is
//! `N = L` inside (Eq. 14) with the silhouette condition on the outline; an
//! all-black one is attached shadow everywhere (only the smoothness and
//! silhouette terms act). Every output is finite and inside its range.
//!
//! **Cost.** The default mode runs to convergence (mean normal change below
//! `tolerance_deg` per outer iteration): a second or two for a 200 px
//! segment, about 1 s (0.96–1.6 s, with the host's load) for the four
//! objects of a 1368×912 preview (2 vCPU); a larger `tolerance_deg` or a
//! smaller `max_iterations` trades accuracy for time.
//! Mode `paper` takes about a tenth of a second on that preview.

pub mod coarsest;
pub mod coupled;
pub mod heights;
pub mod multigrid;
pub mod paper;
pub mod problem;
pub mod split;
pub mod unit;

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
    param_error,
};
use crate::raster::Raster;
use crate::segments;
use crate::value::{Labels, PortType, Stat, Value};
use coupled::{Field, State, Weights};
use heights::{HeightSystem, arcs_of_normal};
use problem::{LevelData, Mark, MarkError, PixelSets, pixel_sets};
use split::Split;

/// Which solver.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Unit normals coupled to the heights (default).
    Coupled,
    /// The literal unnormalised solve.
    Paper,
}

/// Convex or concave silhouette.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// Normals point outward on the outline.
    Convex,
    /// Normals point inward on the outline.
    Concave,
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Coupled or paper.
    pub mode: Mode,
    /// Scale-free smoothness (per-pair weight at an inscribed radius of 100 px).
    pub lambda: f64,
    /// Brightness at and above which a pixel is white (Eq. 14).
    pub white_threshold: f32,
    /// Coupled: outer iterations per pyramid level; paper: SOR sweeps.
    pub max_iterations: usize,
    /// Stop when the mean normal change per iteration is below this (degrees).
    pub tolerance_deg: f64,
    /// Most pyramid levels (coupled mode).
    pub max_levels: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            mode: Mode::Coupled,
            lambda: DEFAULT_LAMBDA,
            white_threshold: 0.999,
            max_iterations: 3000,
            tolerance_deg: 1e-3,
            max_levels: 6,
        }
    }
}

/// Default scale-free λ (λ_px = 2 on a sphere of radius 94 px).
pub const DEFAULT_LAMBDA: f64 = 2.25;

/// A coarser level is used only while its crop's shorter side keeps this many pixels.
const MIN_LEVEL_SIDE: usize = 40;

/// One segment to solve.
#[derive(Clone, Debug, PartialEq)]
pub struct Job {
    /// Its label.
    pub label: u32,
    /// Convex or concave.
    pub shape: Shape,
    /// Morphological marks, `(x, y, max)` in pixels of the working resolution.
    pub marks: Vec<(f64, f64, bool)>,
}

/// What one level did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LevelStats {
    /// Side lengths of the crop.
    pub size: (usize, usize),
    /// Outer iterations (coupled) or sweeps (paper).
    pub iterations: usize,
    /// CG iterations of the height solves.
    pub cg: usize,
    /// Mean normal change in the last iteration, degrees.
    pub last_change_deg: f64,
    /// Energy at the end of the level.
    pub energy: f64,
}

/// The result of one segment.
#[derive(Clone, Debug)]
pub struct SegmentResult {
    /// Crop origin and size in the image.
    pub crop: [usize; 4],
    /// Row-major crop: in D.
    pub in_d: Vec<bool>,
    /// Row-major heights in pixels (outline mean 0).
    pub z: Vec<f32>,
    /// Row-major unit normals.
    pub n: Vec<[f32; 3]>,
    /// Per level, coarsest first.
    pub levels: Vec<LevelStats>,
    /// Final energy terms `(data, smoothness, Eq. 16)`.
    pub terms: [f64; 3],
    /// Final total energy.
    pub energy: f64,
    /// λ per pixel pair at the finest level.
    pub lambda_px: f64,
    /// Inscribed radius, px.
    pub radius: f32,
    /// Pixel-set counts of the finest level (see [`PixelSets::counts`]).
    pub counts: [usize; 6],
    /// Relative residual of the last height solve.
    pub residual: f64,
}

/// Initial gradients from heights: the inverse of the osculating-arc rule
/// (each in-D edge has the arc angle `−atan(Δz)`; a pixel's angle is the mean
/// over its edges), row-major `(p, q)`.
pub fn gradients_from_heights(w: usize, h: usize, in_d: &[bool], z: &[f32]) -> Vec<(f32, f32)> {
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            if !in_d[i] {
                return (0.0, 0.0);
            }
            let (x, y) = (i % w, i / w);
            let (mut a, mut na, mut b, mut nb) = (0f32, 0f32, 0f32, 0f32);
            if x + 1 < w && in_d[i + 1] {
                a += -(z[i + 1] - z[i]).atan();
                na += 1.0;
            }
            if x > 0 && in_d[i - 1] {
                a += -(z[i] - z[i - 1]).atan();
                na += 1.0;
            }
            // +y is the row above.
            if y > 0 && in_d[i - w] {
                b += -(z[i - w] - z[i]).atan();
                nb += 1.0;
            }
            if y + 1 < h && in_d[i + w] {
                b += -(z[i] - z[i + w]).atan();
                nb += 1.0;
            }
            let p = if na > 0.0 { (a / na).tan() } else { 0.0 };
            let q = if nb > 0.0 { (b / nb).tan() } else { 0.0 };
            (
                p.clamp(-coupled::P_MAX, coupled::P_MAX),
                q.clamp(-coupled::P_MAX, coupled::P_MAX),
            )
        })
        .collect()
}

/// Bilinear upsampling of a coarse field to the next finer level (pixel
/// centres: fine `x` sits at coarse `(x + ½)/2 − ½`); values outside the
/// coarse domain are first filled from the nearest domain pixel.
fn upsample(wc: usize, hc: usize, in_d: &[bool], v: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut f = v.to_vec();
    let mut known: Vec<bool> = in_d.to_vec();
    if !known.iter().any(|&k| k) {
        return vec![0.0; w * h];
    }
    // Breadth-first fill: each pass extends the known set by one ring.
    let mut frontier: Vec<usize> = (0..wc * hc).filter(|&i| known[i]).collect();
    while !frontier.is_empty() {
        let mut next = Vec::new();
        for &i in &frontier {
            let (x, y) = (i % wc, i / wc);
            for j in [
                (x > 0).then(|| i - 1),
                (y > 0).then(|| i - wc),
                (x + 1 < wc).then(|| i + 1),
                (y + 1 < hc).then(|| i + wc),
            ]
            .into_iter()
            .flatten()
            {
                if !known[j] {
                    known[j] = true;
                    f[j] = f[i];
                    next.push(j);
                }
            }
        }
        frontier = next;
    }
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let cx = ((x as f32 + 0.5) / 2.0 - 0.5).clamp(0.0, (wc - 1) as f32);
            let cy = ((y as f32 + 0.5) / 2.0 - 0.5).clamp(0.0, (hc - 1) as f32);
            let (x0, y0) = (cx.floor() as usize, cy.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(wc - 1), (y0 + 1).min(hc - 1));
            let (fx, fy) = (cx - x0 as f32, cy - y0 as f32);
            let g = |xx: usize, yy: usize| f[yy * wc + xx];
            (1.0 - fy) * ((1.0 - fx) * g(x0, y0) + fx * g(x1, y0))
                + fy * ((1.0 - fx) * g(x0, y1) + fx * g(x1, y1))
        })
        .collect()
}

/// The per-level objects of the coupled solver.
struct Prepared {
    sets: PixelSets,
    field: Field,
    sys: HeightSystem,
    edges: coupled::Edges,
}

fn prepare(
    lev: &LevelData,
    light: [f32; 3],
    shape: Shape,
    white: f32,
    marks: &[Mark],
) -> Result<Prepared, MarkError> {
    let (w, h) = (lev.w, lev.h);
    let sets = pixel_sets(lev, light, shape == Shape::Convex, white, marks)?;
    let field = Field::new(w, h, &lev.y, &lev.in_d, &sets);
    let sys = HeightSystem::new(w, h, &lev.in_d, &sets.silhouette, &sets.silhouette);
    let edges = coupled::Edges {
        r: sys_edges(&sys, true),
        d: sys_edges(&sys, false),
    };
    Ok(Prepared {
        sets,
        field,
        sys,
        edges,
    })
}

fn sys_edges(sys: &HeightSystem, right: bool) -> Split<bool> {
    let s = if right {
        sys.edge_right()
    } else {
        sys.edge_down()
    };
    Split {
        w: s.w,
        h: s.h,
        hw: s.hw,
        c: [
            s.c[0].iter().map(|&v| v > 0.0).collect(),
            s.c[1].iter().map(|&v| v > 0.0).collect(),
        ],
    }
}

/// A state from gradients (free pixels) and the fixed normals.
fn state_from(lev: &LevelData, sets: &PixelSets, pq: &[(f32, f32)]) -> State {
    let (w, h) = (lev.w, lev.h);
    let n: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            if sets.free[i] {
                coupled::normal_of(pq[i].0, pq[i].1)
            } else {
                sets.fixed[i]
            }
        })
        .collect();
    State {
        n: problem::split_of(w, h, [0.0, 0.0, 1.0], &n),
        arc: Split::from_fn(w, h, [0.0, 1.0, 0.0, 1.0], |x, y| {
            arcs_of_normal(n[y * w + x])
        }),
        z: Split::filled(w, h, 0.0),
    }
}

fn mark_error(m: MarkError, label: u32) -> NodeError {
    let MarkError::NotWhite(i) = m;
    param_error(
        "marks",
        format!(
            "mark {} of segment {label} is not on a white pixel (brightness ≥ white_threshold) of \
             the segment: put each mark inside the white region it names",
            i + 1
        ),
    )
}

/// Solves one segment given its finest level. `check(f)` receives a rough
/// fraction done and may cancel.
pub fn solve_segment(
    fine: LevelData,
    crop: [usize; 4],
    light: [f32; 3],
    job: &Job,
    settings: &Settings,
    check: &(dyn Fn(f32) -> Result<(), NodeError> + Sync),
) -> Result<SegmentResult, NodeError> {
    let to_marks = |scale: f64| -> Vec<Mark> {
        job.marks
            .iter()
            .map(|&(x, y, max)| Mark {
                x: (x - crop[0] as f64) * scale,
                y: (y - crop[1] as f64) * scale,
                max,
            })
            .collect()
    };
    let levels_wanted = if settings.mode == Mode::Paper {
        1
    } else {
        settings.max_levels.max(1)
    };
    let depth = pyramid_depth(fine.w, fine.h, fine.radius, levels_wanted);
    let mut pyramid = vec![fine];
    while pyramid.len() < depth {
        let next = pyramid[pyramid.len() - 1].coarsen();
        if next.count() == 0 {
            break;
        }
        pyramid.push(next);
    }
    let nl = pyramid.len();
    let radius = pyramid[0].radius.max(0.5);
    let lambda_fine = settings.lambda * (f64::from(radius) / 100.0).powi(2);
    let mut stats = Vec::new();
    if settings.mode == Mode::Paper {
        let lev = &pyramid[0];
        let prep = prepare(
            lev,
            light,
            job.shape,
            settings.white_threshold,
            &to_marks(1.0),
        )
        .map_err(|e| mark_error(e, job.label))?;
        let z0: Vec<f32> = lev.z_rough.iter().map(|&v| v * radius).collect();
        let pq = gradients_from_heights(lev.w, lev.h, &lev.in_d, &z0);
        let st = state_from(lev, &prep.sets, &pq);
        let mut n = st.n;
        let in_d = lev.count();
        let lam = lambda_fine as f32;
        let max = settings.max_iterations;
        let mg = paper::solve_multigrid(
            &prep.field,
            &mut n,
            lam,
            light,
            paper::MG_TOLERANCE,
            max,
            in_d,
            // Progress (and cancellation) before every CG iteration.
            |s| check((s as f32 / 30.0).min(0.9)),
        )?;
        let (sweeps, last) = (mg.iterations, mg.change_deg);
        let e_paper = paper::energy(&prep.field, &n, lam, light);
        // Normalise, then Eq. 16 from Z_rough.
        for c in 0..2 {
            n.c[c].iter_mut().for_each(|v| *v = paper::normalise(*v));
        }
        let (w, h) = (lev.w, lev.h);
        let arc = Split {
            w,
            h,
            hw: n.hw,
            c: [
                n.c[0].iter().map(|&v| arcs_of_normal(v)).collect(),
                n.c[1].iter().map(|&v| arcs_of_normal(v)).collect(),
            ],
        };
        let mut sys = prep.sys;
        // The edges' steps once, for the right-hand side and the Eq. 16 energy.
        let (mut qx, mut qy) = (Split::filled(w, h, 0f32), Split::filled(w, h, 0f32));
        sys.steps_into(&arc, &mut qx, &mut qy);
        let mut b = Split::filled(w, h, 0f32);
        sys.rhs_from_steps_into(&qx, &qy, &mut b);
        let mut z = problem::split_of(w, h, 0.0, &z0);
        // The heights stop where `heights_from_normals` does (1e-4, measured in
        // its module doc); 1e-5 here took a quarter more iterations for a
        // height map within one 16-bit step (DECISIONS.md).
        let ho = heights::HeightsOptions::default();
        let rep = sys.solve(&b, &mut z, ho.tolerance, ho.max_iterations, |_| check(0.95))?;
        let e16 = sys.energy_steps(&z, &qx, &qy);
        stats.push(LevelStats {
            size: (w, h),
            iterations: sweeps,
            cg: rep.iterations,
            last_change_deg: last,
            energy: e_paper,
        });
        return Ok(SegmentResult {
            crop,
            in_d: lev.in_d.clone(),
            z: sys.finish(&z),
            n: n.to_row_major(),
            levels: stats,
            terms: [e_paper, 0.0, e16],
            energy: e_paper,
            lambda_px: lambda_fine,
            radius,
            counts: prep.sets.counts,
            residual: rep.relative_residual,
        });
    }
    // Coupled, coarse to fine.
    let mut prev: Option<(State, usize, usize, Vec<bool>)> = None;
    let mut result = None;
    for l in (0..nl).rev() {
        let lev = &pyramid[l];
        let (w, h) = (lev.w, lev.h);
        let scale = 0.5f64.powi(l as i32);
        let marks = to_marks(scale);
        let prep = match prepare(lev, light, job.shape, settings.white_threshold, &marks) {
            Ok(p) => p,
            // A mark's region may vanish at a coarse level: solve that level without it.
            Err(e) if l > 0 => {
                let _ = e;
                prepare(lev, light, job.shape, settings.white_threshold, &[])
                    .map_err(|e| mark_error(e, job.label))?
            }
            Err(e) => return Err(mark_error(e, job.label)),
        };
        let Prepared {
            sets,
            field,
            mut sys,
            edges,
        } = prep;
        let r_l = lev.radius.max(0.5);
        let (pq, z_init) = match &prev {
            None => {
                let z0: Vec<f32> = lev.z_rough.iter().map(|&v| v * r_l).collect();
                (gradients_from_heights(w, h, &lev.in_d, &z0), z0)
            }
            Some((cst, wc, hc, cin)) => {
                let narr = cst.n.to_row_major();
                let zc = cst.z.to_row_major();
                let alpha: Vec<f32> = narr.iter().map(|n| n[0].atan2(n[2].max(1e-6))).collect();
                let beta: Vec<f32> = narr.iter().map(|n| n[1].atan2(n[2].max(1e-6))).collect();
                let a = upsample(*wc, *hc, cin, &alpha, w, h);
                let b = upsample(*wc, *hc, cin, &beta, w, h);
                let z = upsample(*wc, *hc, cin, &zc, w, h);
                let pq = a
                    .iter()
                    .zip(&b)
                    .map(|(&a, &b)| {
                        (
                            a.tan().clamp(-coupled::P_MAX, coupled::P_MAX),
                            b.tan().clamp(-coupled::P_MAX, coupled::P_MAX),
                        )
                    })
                    .collect();
                (pq, z.iter().map(|&v| 2.0 * v).collect())
            }
        };
        let mut st = state_from(lev, &sets, &pq);
        st.z = problem::split_of(w, h, 0.0, &z_init);
        let mut b = Split::filled(w, h, 0f32);
        sys.rhs_into(&st.arc, &mut b);
        let r0 = sys.solve(&b, &mut st.z, 1e-5, 100, |_| Ok::<(), NodeError>(()))?;
        let wt = Weights {
            lambda: (lambda_fine / 4f64.powi(l as i32)) as f32,
            mu: coupled::MU,
            light,
        };
        let base = (nl - 1 - l) as f32 / nl as f32;
        let max = settings.max_iterations;
        let rep = coupled::solve_level(
            &field,
            &edges,
            &mut sys,
            &mut st,
            &wt,
            settings.tolerance_deg,
            max,
            lev.count(),
            // Progress (and cancellation) before every outer iteration.
            |k| check(base + (k as f32 / max as f32) / nl as f32),
        )?;
        stats.push(LevelStats {
            size: (w, h),
            iterations: rep.outer,
            cg: rep.cg + r0.iterations,
            last_change_deg: rep.last_change_deg,
            energy: rep.energy,
        });
        if l == 0 {
            // A final exact height solve for the output.
            sys.rhs_into(&st.arc, &mut b);
            let fin = sys.solve(&b, &mut st.z, 1e-5, 100, |_| Ok::<(), NodeError>(()))?;
            result = Some(SegmentResult {
                crop,
                in_d: lev.in_d.clone(),
                z: sys.finish(&st.z),
                n: st.n.to_row_major(),
                levels: stats.clone(),
                terms: rep.terms,
                energy: rep.energy,
                lambda_px: lambda_fine,
                radius,
                counts: sets.counts,
                residual: fin.relative_residual,
            });
        } else {
            prev = Some((st, w, h, lev.in_d.clone()));
        }
    }
    result.ok_or_else(|| NodeError::Invalid("the pyramid has no level (a bug)".into()))
}

/// How many levels [`solve_segment`]'s pyramid has for a finest level of
/// `w × h` pixels and inscribed radius `radius`, at most `wanted`: each
/// coarser level halves both (rounding the sides up) and is used while the
/// shorter side keeps [`MIN_LEVEL_SIDE`] pixels and the radius 6. (A level
/// whose coarsening would be empty ends the pyramid sooner.)
fn pyramid_depth(mut w: usize, mut h: usize, mut radius: f32, wanted: usize) -> usize {
    let mut n = 1;
    while n < wanted && w.min(h) / 2 >= MIN_LEVEL_SIDE && radius / 2.0 >= 6.0 {
        (w, h, radius) = (w.div_ceil(2), h.div_ceil(2), radius / 2.0);
        n += 1;
    }
    n
}

/// The finest level of segment `label`: its bounding box `bbox` cropped
/// with the margin its pyramid needs for up to `levels` levels (one pixel
/// outside the segment at the coarsest). The pyramid is built only as deep
/// as [`pyramid_depth`] allows, so the crop is first taken for `levels` and,
/// if that is deeper than it will be, taken again with the margin of that
/// depth (a smaller crop has no more levels): a small segment's box is
/// otherwise mostly margin, and every iteration pays for the box.
pub fn segment_level(
    y: &Raster<f32>,
    labels: &Labels,
    z_rough: &Raster<f32>,
    label: u32,
    bbox: [usize; 4],
    levels: usize,
) -> (LevelData, [usize; 4]) {
    let (fine, crop) = crop_level(y, labels, z_rough, label, bbox, levels, None);
    let depth = pyramid_depth(fine.w, fine.h, fine.radius, levels);
    if depth < levels {
        // The inscribed radius is the segment's, whatever the margin.
        crop_level(y, labels, z_rough, label, bbox, depth, Some(fine.radius))
    } else {
        (fine, crop)
    }
}

/// [`segment_level`]'s crop with the margin for `levels`; `radius` is the
/// segment's inscribed radius if already known.
fn crop_level(
    y: &Raster<f32>,
    labels: &Labels,
    z_rough: &Raster<f32>,
    label: u32,
    bbox: [usize; 4],
    levels: usize,
    radius: Option<f32>,
) -> (LevelData, [usize; 4]) {
    let (iw, ih) = y.size();
    let margin = 1usize << levels.saturating_sub(1).min(10);
    let x0 = bbox[0].saturating_sub(margin);
    let y0 = bbox[1].saturating_sub(margin);
    let x1 = (bbox[2] + margin).min(iw);
    let y1 = (bbox[3] + margin).min(ih);
    let (w, h) = (x1 - x0, y1 - y0);
    let mut in_d = vec![false; w * h];
    let mut yv = vec![0f32; w * h];
    let mut zr = vec![0f32; w * h];
    for yy in 0..h {
        let lr = &labels.raster.row(y0 + yy)[x0..x1];
        let gr = &y.row(y0 + yy)[x0..x1];
        let zrr = &z_rough.row(y0 + yy)[x0..x1];
        for x in 0..w {
            if lr[x] == label {
                let i = yy * w + x;
                in_d[i] = true;
                let g = gr[x];
                yv[i] = if g.is_finite() {
                    g.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let z = zrr[x];
                zr[i] = if z.is_finite() {
                    z.clamp(0.0, 1.0)
                } else {
                    0.0
                };
            }
        }
    }
    let radius = radius.unwrap_or_else(|| problem::inscribed_radius(w, h, &in_d));
    (
        LevelData {
            w,
            h,
            in_d,
            y: yv,
            z_rough: zr,
            border: [x0 == 0, y0 == 0, x1 == iw, y1 == ih],
            radius,
        },
        [x0, y0, w, h],
    )
}

/// Everything the node reports.
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// Per solved segment.
    pub segments: Vec<(u32, SegmentResult)>,
}

/// The light, checked: finite, `lz > 0`, normalised.
pub fn check_light(l: [f32; 3]) -> Result<[f32; 3], NodeError> {
    let bad = |why: &str| NodeError::Input {
        port: "light".into(),
        message: format!(
            "is ({}, {}, {}), {why}: give a finite vector with lz > 0",
            l[0], l[1], l[2]
        ),
    };
    if !l.iter().all(|c| c.is_finite()) {
        return Err(bad("which is not finite"));
    }
    if l[2].is_nan() || l[2] <= 0.0 {
        return Err(bad("which does not point towards the viewer"));
    }
    let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    Ok(l.map(|c| c / n))
}

/// What [`sfs`] returns: Z_main, the normals and the per-segment results.
pub type SfsOutput = (Raster<f32>, Raster<[f32; 3]>, Report);

/// Shape from shading on every job's segment; returns Z_main (normalised per
/// segment, see the module doc), the normals and the per-segment results.
pub fn sfs(
    y: &Raster<f32>,
    labels: &Labels,
    light: [f32; 3],
    z_rough: &Raster<f32>,
    jobs: &[Job],
    settings: &Settings,
    progress: &(dyn Fn(f32) -> Result<(), NodeError> + Sync),
) -> Result<SfsOutput, NodeError> {
    let light = check_light(light)?;
    if settings.lambda.is_nan() || settings.lambda <= 0.0 || !settings.lambda.is_finite() {
        return Err(param_error(
            "lambda",
            format!(
                "is {}, but the smoothness weight must be > 0",
                settings.lambda
            ),
        ));
    }
    let (w, h) = y.size();
    if labels.raster.size() != (w, h) || z_rough.size() != (w, h) {
        return Err(NodeError::Invalid(format!(
            "inputs `y` ({w}×{h}), `labels` ({}×{}) and `z_rough` ({}×{}) must have the same size",
            labels.raster.width(),
            labels.raster.height(),
            z_rough.width(),
            z_rough.height()
        )));
    }
    let boxes = crate::inflate::bounding_boxes(labels);
    let mut zout = Raster::filled(w, h, 0f32);
    let mut nout = Raster::filled(w, h, [0f32, 0.0, 1.0]);
    let mut report = Report::default();
    let total = jobs.len().max(1) as f32;
    let levels = if settings.mode == Mode::Paper {
        1
    } else {
        settings.max_levels.max(1)
    };
    // Segments are independent: solve them in parallel (each solve is
    // deterministic), write them back in job order. Progress is the mean of
    // the jobs' own fractions.
    let done = std::sync::Mutex::new(vec![0f32; jobs.len()]);
    let job_boxes: Vec<Option<[usize; 4]>> = jobs
        .iter()
        .map(|job| {
            let si = labels.segments.iter().position(|s| s.label == job.label)?;
            boxes[si]
        })
        .collect();
    let solve_job = |ji: usize| -> Result<Option<(&Job, SegmentResult)>, NodeError> {
        let job = &jobs[ji];
        let Some(bbox) = job_boxes[ji] else {
            return Ok(None);
        };
        let (fine, crop) = segment_level(y, labels, z_rough, job.label, bbox, levels);
        let check = |f: f32| {
            let sum = {
                let mut d = done
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                d[ji] = f.clamp(0.0, 1.0);
                d.iter().sum::<f32>()
            };
            progress(sum / total)
        };
        Ok(Some((
            job,
            solve_segment(fine, crop, light, job, settings, &check)?,
        )))
    };
    // Largest box first, each thread taking the next when it is free
    // (a FIFO scope), so that two big segments do not end up on one thread
    // while the other idles; results go back in job order.
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    order.sort_by_key(|&ji| {
        std::cmp::Reverse(job_boxes[ji].map_or(0, |b| (b[2] - b[0]) * (b[3] - b[1])))
    });
    let slots: Vec<std::sync::Mutex<Option<Result<_, NodeError>>>> =
        jobs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    rayon::scope_fifo(|sc| {
        for &ji in &order {
            let (slot, solve_job) = (&slots[ji], &solve_job);
            sc.spawn_fifo(move |_| {
                let r = solve_job(ji);
                *slot
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(r);
            });
        }
    });
    let solved: Vec<Option<(&Job, SegmentResult)>> = slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .unwrap_or(Ok(None))
        })
        .collect::<Result<_, _>>()?;
    for (job, res) in solved.into_iter().flatten() {
        // Normalise and write back.
        let (zmin, zmax) = res
            .z
            .iter()
            .zip(&res.in_d)
            .filter(|(_, d)| **d)
            .fold((0f32, 0f32), |(lo, hi), (&v, _)| (lo.min(v), hi.max(v)));
        let (s, lo, hi) = match job.shape {
            Shape::Convex => (zmax, 0.0, 1.0),
            Shape::Concave => (-zmin, -1.0, 0.0),
        };
        let [x0, y0, cw, ch] = res.crop;
        for yy in 0..ch {
            for x in 0..cw {
                let i = yy * cw + x;
                if !res.in_d[i] {
                    continue;
                }
                let v = if s > 1e-6 {
                    (res.z[i] / s).clamp(lo, hi)
                } else {
                    0.0
                };
                *zout.at_mut(x0 + x, y0 + yy) = if v.is_finite() { v } else { 0.0 };
                let n = res.n[i];
                *nout.at_mut(x0 + x, y0 + yy) = if n.iter().all(|c| c.is_finite()) {
                    n
                } else {
                    [0.0, 0.0, 1.0]
                };
            }
        }
        report.segments.push((job.label, res));
    }
    Ok((zout, nout, report))
}

/// The `sfs` node.
pub struct Sfs;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "y",
        PortType::Gray,
        "albedo-normalised brightness Υ in [0, 1] (the `albedo` node)",
    ),
    PortSpec::new("labels", PortType::Labels, "the segments"),
    PortSpec::new(
        "light",
        PortType::Light,
        "unit light vector, paper frame, lz > 0",
    ),
    PortSpec::optional(
        "z_rough",
        PortType::Height,
        "Z_rough, the initialisation (unconnected: computed by `inflate` at its defaults)",
    ),
];

const OUTPUTS: &[PortSpec] = &[
    PortSpec::new(
        "z_main",
        PortType::Height,
        "Z_main per segment: convex in [0, 1], concave in [−1, 0], outline at 0",
    ),
    PortSpec::new(
        "normals",
        PortType::Normals,
        "the solved unit normals (paper frame)",
    ),
];

const SHAPES: ParamKind = ParamKind::Choice {
    default: "convex",
    choices: &["convex", "concave", "off"],
};
const MARK_KINDS: ParamKind = ParamKind::Choice {
    default: "max",
    choices: &["max", "min"],
};

const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "mode",
        kind: ParamKind::Choice {
            default: "coupled",
            choices: &["coupled", "paper"],
        },
        doc: "coupled: unit normals coupled to the heights, accurate under oblique light; \
              paper: the literal unnormalised SOR solve, exact only under frontal light",
    },
    ParamSpec {
        name: "lambda",
        kind: ParamKind::Float {
            default: DEFAULT_LAMBDA,
            min: 0.0,
            max: 10_000.0,
            unit: "",
        },
        doc: "smoothness weight λ (Eq. 11), scale-free: the per-pair weight for a segment of \
              inscribed radius 100 px; a segment of radius r px uses λ·(r/100)²; must be > 0",
    },
    ParamSpec {
        name: "segments",
        kind: ParamKind::Map { value: &SHAPES },
        doc: "per segment: convex (default for every segment), concave, or off (not solved, \
              Z_main 0)",
    },
    ParamSpec {
        name: "marks",
        kind: ParamKind::Map { value: &MARK_KINDS },
        doc: "morphological boundary conditions: keys are points \"x,y\" in full-resolution \
              painting pixels inside a white region (Y ≥ white_threshold); max: the region is a \
              local maximum, min: a local minimum",
    },
    ParamSpec {
        name: "white_threshold",
        kind: ParamKind::Float {
            default: 0.999,
            min: 0.5,
            max: 1.0,
            unit: "",
        },
        doc: "brightness at and above which a pixel is white: N = L there (Eq. 14); keep it \
              just below 1 (by the quantisation step)",
    },
    ParamSpec {
        name: "max_iterations",
        kind: ParamKind::Int {
            default: 3000,
            min: 1,
            max: 1_000_000,
            unit: "",
        },
        doc: "most iterations per pyramid level (coupled: outer iterations; paper: CG \
              iterations per normal component)",
    },
    ParamSpec {
        name: "tolerance_deg",
        kind: ParamKind::Float {
            default: 1e-3,
            min: 0.0,
            max: 10.0,
            unit: "deg",
        },
        doc: "coupled: stop when the mean change of the normals over one outer iteration is \
              below this (paper solves to a relative residual of 1e-4)",
    },
];

/// Parses a mark key `"x,y"`.
fn parse_point(key: &str) -> Option<(f64, f64)> {
    let (a, b) = key.split_once(',')?;
    let (x, y) = (a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?);
    (x.is_finite() && y.is_finite()).then_some((x, y))
}

/// The jobs of the node's `segments` and `marks` parameters.
pub fn jobs_from_params(
    labels: &Labels,
    segments_map: &std::collections::BTreeMap<String, ParamValue>,
    marks_map: &std::collections::BTreeMap<String, ParamValue>,
    scale: f64,
) -> Result<Vec<Job>, NodeError> {
    let mut shape: Vec<Option<Shape>> = vec![Some(Shape::Convex); labels.segments.len()];
    for (name, v) in segments_map {
        let seg = segments::find_segment(labels, "segments", name)?;
        let i = labels
            .segments
            .iter()
            .position(|s| s.label == seg.label)
            .expect("found above");
        shape[i] = match v {
            ParamValue::Text(t) if t == "concave" => Some(Shape::Concave),
            ParamValue::Text(t) if t == "off" => None,
            _ => Some(Shape::Convex),
        };
    }
    let mut jobs: Vec<Job> = labels
        .segments
        .iter()
        .zip(&shape)
        .filter_map(|(s, sh)| {
            sh.map(|shape| Job {
                label: s.label,
                shape,
                marks: Vec::new(),
            })
        })
        .collect();
    let (w, h) = labels.raster.size();
    for (key, v) in marks_map {
        let Some((x, y)) = parse_point(key) else {
            return Err(param_error(
                "marks",
                format!("has the key \"{key}\", which is not a point \"x,y\" in painting pixels"),
            ));
        };
        let (sx, sy) = (x * scale, y * scale);
        if sx < 0.0 || sy < 0.0 || sx >= w as f64 || sy >= h as f64 {
            return Err(param_error(
                "marks",
                format!("point ({x}, {y}) lies outside the painting"),
            ));
        }
        let label = *labels.raster.at(sx as usize, sy as usize);
        let max = matches!(v, ParamValue::Text(t) if t == "max");
        match jobs.iter_mut().find(|j| j.label == label) {
            Some(j) => j.marks.push((sx, sy, max)),
            None => {
                return Err(param_error(
                    "marks",
                    format!("point ({x}, {y}) is not in a solved segment"),
                ));
            }
        }
    }
    Ok(jobs)
}

impl Node for Sfs {
    fn kind(&self) -> &'static str {
        "sfs"
    }
    fn label(&self) -> &'static str {
        "Shape from shading (Z_main)"
    }
    fn category(&self) -> &'static str {
        "Volume"
    }
    fn doc(&self) -> &'static str {
        "Z_main (paper §2.3.3, Eqs. 9–16): per segment, normals minimising brightness error plus \
         λ·smoothness with silhouette, white-pixel and morphological constraints, initialised \
         from Z_rough; heights from the normals by the osculating-arc least squares (Eq. 16). \
         Default mode couples unit normals to the heights; `paper` is the literal SOR solve."
    }
    fn inputs(&self) -> &'static [PortSpec] {
        INPUTS
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUTPUTS
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn eval(
        &self,
        inputs: &Inputs<'_>,
        params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let y = inputs.gray("y")?;
        let labels = inputs.labels("labels")?;
        let light = *inputs.light("light")?;
        let light = check_light(light)?;
        crate::check::same_size("y", y.size(), "labels", labels.raster.size())?;
        let settings = Settings {
            mode: if params.text("mode")? == "paper" {
                Mode::Paper
            } else {
                Mode::Coupled
            },
            lambda: params.float("lambda")?,
            white_threshold: params.float("white_threshold")? as f32,
            max_iterations: params.int("max_iterations")?.max(1) as usize,
            tolerance_deg: params.float("tolerance_deg")?,
            max_levels: Settings::default().max_levels,
        };
        if settings.lambda.is_nan() || settings.lambda <= 0.0 {
            return Err(param_error(
                "lambda",
                format!(
                    "is {}, but the smoothness weight must be > 0",
                    settings.lambda
                ),
            ));
        }
        let marks = params.map("marks")?;
        let point_scale = if marks.is_empty() {
            ctx.scale
        } else {
            ctx.point_scale(labels.raster.size(), "marks")?
        };
        let jobs = jobs_from_params(labels, params.map("segments")?, marks, point_scale)?;
        let zr_owned;
        let z_rough: &Raster<f32> = match inputs.height_opt("z_rough")? {
            Some(z) => {
                crate::check::same_size("z_rough", z.size(), "y", y.size())?;
                z
            }
            None => {
                let p = inflate_default_smoothing();
                zr_owned = crate::inflate::z_rough(labels, p, crate::inflate::Method::Fast, ctx)?;
                &zr_owned
            }
        };
        let progress = |f: f32| ctx.progress(f);
        let (z, n, report) = sfs(y, labels, light, z_rough, &jobs, &settings, &progress)?;
        Ok(stats(
            Outputs::new(vec![
                Value::Height(Arc::new(z)),
                Value::Normals(Arc::new(n)),
            ]),
            &report,
            &settings,
        ))
    }
}

/// The `inflate` node's default `smoothing_frac`.
fn inflate_default_smoothing() -> f64 {
    crate::inflate::Inflate
        .params()
        .iter()
        .find(|p| p.name == "smoothing_frac")
        .and_then(|p| match p.kind {
            ParamKind::Float { default, .. } => Some(default),
            _ => None,
        })
        .unwrap_or(0.01)
}

/// Adds the report's numbers to the outputs.
fn stats(out: Outputs, report: &Report, settings: &Settings) -> Outputs {
    let segs = &report.segments;
    let fine_iters: usize = segs
        .iter()
        .map(|(_, r)| r.levels.last().map_or(0, |l| l.iterations))
        .sum();
    let all_iters: usize = segs
        .iter()
        .flat_map(|(_, r)| r.levels.iter().map(|l| l.iterations))
        .sum();
    let cg: usize = segs
        .iter()
        .flat_map(|(_, r)| r.levels.iter().map(|l| l.cg))
        .sum();
    let energy: f64 = segs.iter().map(|(_, r)| r.energy).sum();
    let terms = segs.iter().fold([0.0; 3], |a, (_, r)| {
        [a[0] + r.terms[0], a[1] + r.terms[1], a[2] + r.terms[2]]
    });
    let change = segs
        .iter()
        .map(|(_, r)| r.levels.last().map_or(0.0, |l| l.last_change_deg))
        .fold(0.0, f64::max);
    let residual = segs.iter().map(|(_, r)| r.residual).fold(0.0, f64::max);
    let (zmin, zmax) = segs
        .iter()
        .flat_map(|(_, r)| {
            r.z.iter()
                .zip(&r.in_d)
                .filter(|(_, d)| **d)
                .map(|(&v, _)| v)
        })
        .fold((0f32, 0f32), |(a, b), v| (a.min(v), b.max(v)));
    let counts = segs.iter().fold([0usize; 6], |mut a, (_, r)| {
        a.iter_mut().zip(r.counts).for_each(|(x, y)| *x += y);
        a
    });
    let mut levels = String::new();
    for (label, r) in segs {
        let l: Vec<String> = r
            .levels
            .iter()
            .map(|l| format!("{}x{}:{}", l.size.0, l.size.1, l.iterations))
            .collect();
        levels.push_str(&format!(
            "segment {label} (λ_px {:.3}, r {:.1} px): {}\n",
            r.lambda_px,
            r.radius,
            l.join(" → ")
        ));
    }
    let note = match settings.mode {
        Mode::Coupled => {
            "coupled: E = data + λ·smoothness + μ·Eq.16 over unit normals and heights; \
                          iterations are outer iterations (a red-black normal sweep and a height solve, \
                          from a point extrapolated with Nesterov momentum)"
        }
        Mode::Paper => {
            "paper: literal unnormalised Eq. 11 (its per-pixel update as the red-black smoother \
                        of multigrid-preconditioned CG), normalised at the end; energy is Eq. 11 \
                        before normalising; iterations are CG iterations (3 components)"
        }
    };
    out.with_stat("iterations", Stat::Int(fine_iters as i64))
        .with_stat("iterations_all_levels", Stat::Int(all_iters as i64))
        .with_stat("cg_iterations", Stat::Int(cg as i64))
        .with_stat("energy", Stat::Float(energy))
        .with_stat("energy_data", Stat::Float(terms[0]))
        .with_stat("energy_smoothness", Stat::Float(terms[1]))
        .with_stat("energy_eq16", Stat::Float(terms[2]))
        .with_stat("last_change_deg", Stat::Float(change))
        .with_stat("height_residual", Stat::Float(residual))
        .with_stat("z_raw_min_px", Stat::Float(f64::from(zmin)))
        .with_stat("z_raw_max_px", Stat::Float(f64::from(zmax)))
        .with_stat("segments_solved", Stat::Int(segs.len() as i64))
        .with_stat("silhouette_px", Stat::Int(counts[0] as i64))
        .with_stat("border_cut_px", Stat::Int(counts[1] as i64))
        .with_stat("white_px", Stat::Int(counts[2] as i64))
        .with_stat("marked_px", Stat::Int(counts[3] as i64))
        .with_stat("shadow_px", Stat::Int(counts[4] as i64))
        .with_stat("free_px", Stat::Int(counts[5] as i64))
        .with_stat("levels", Stat::Text(levels))
        .with_stat("mode", Stat::Text(note.to_string()))
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_mozart;
