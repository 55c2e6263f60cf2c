//! `vanishing_point` (paper §2.2, SPEC §5.5): the vanishing point V of a
//! single-point perspective, which defines the horizon `l_h` (the horizontal
//! line through V) and the vertical line `l_v` through V.
//!
//! Automatic mode detects straight line segments on the lightness image
//! ([`lines`], an LSD-style detector run on a copy reduced to a diagonal of
//! about [`WORK_DIAGONAL_PX`] pixels, so a 20 MP painting costs what a 2 MP
//! one does) and
//! intersects them robustly ([`robust`]: seeded RANSAC over pairs scored by
//! how evenly the supporting segments surround the candidate, each counted
//! by how many horizontal and vertical edges lie around it, a preference
//! for points inside the picture, then length-weighted least squares),
//! reporting a confidence in [0, 1] (high when long lines from several sides
//! agree, low for a few short edges, a one-sided fan, or a support no larger
//! than randomly directed segments would give the best point of the search;
//! below [`CONFIDENT`]
//! the scene's report asks the user to check V and lists the next best
//! distinct candidates, [`ALTERNATIVES`] at most, in painting pixels, ready
//! for `point`). The inlier tolerance's floor for short segments is one
//! pixel of the painting at full resolution, so a preview whose reduced copy
//! is the full run's gives the full run's estimate; where the preview's copy
//! is smaller, the notes say the full-resolution estimate may differ.
//! Manual mode takes a point in
//! painting pixels; lines mode takes orthogonals the user draws along the
//! painting (two ends each) and puts V where they meet, reporting how far
//! each drawn line misses it.
//! An optional `labels` input lets the user say which segments' lines count
//! (`lines_in`: e.g. the floor and the loggia, not the figures).

pub mod lines;
pub mod robust;

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
    param_error,
};
use crate::raster::Raster;
use crate::scene::{LineRole, Scene, SceneLine};
use crate::value::{Labels, PortType, Stat, Value};
use lines::{LineSegment, detect_segments};
use robust::{
    FULL_SPREAD, RobustSettings, STRENGTH_DIAGONALS, VpEstimate, VpFailure, line_roles,
    robust_candidates,
};

/// Line detection runs on a copy reduced by an integer factor to a diagonal
/// of at most about this many pixels.
pub const WORK_DIAGONAL_PX: f64 = 2000.0;
/// RANSAC hypotheses.
pub const ITERATIONS: usize = 4000;
/// Candidate points farther than this many image diagonals from the centre are
/// rejected: V may lie outside the picture, but a one-point perspective whose
/// orthogonals are parallel has no usable V.
pub const MAX_DISTANCE_DIAGONALS: f64 = 3.0;
/// A segment supports V only when V lies at least this many image diagonals
/// beyond its nearer end.
pub const MIN_GAP_DIAGONALS: f64 = 0.01;

/// Automatic estimates with a confidence below this are flagged in the
/// scene's notes as unreliable. Measured on the paintings of the tests: the
/// perspective paintings whose estimate is right score 0.70 or more, except
/// the plain Perugino (0.17: its support is at chance level) and the *Pietà*
/// (0.15: one-sided), which are right but flagged; the portraits (Mona Lisa,
/// Girl with a Pearl Earring, Lady with an Ermine) 0.36 or less; the one
/// miss (Fra Angelico's Annunciation) 0.13.
pub const CONFIDENT: f64 = 0.45;

/// A flagged estimate's note lists up to this many other candidate points,
/// best first (see [`robust::robust_candidates`]).
pub const ALTERNATIVES: usize = 5;
/// Candidates closer than this many image diagonals to a better one are not
/// listed: they are the same point found again.
pub const SEPARATION_DIAGONALS: f64 = 0.05;

/// Settings of the automatic estimate, lengths in pixels of the input.
#[derive(Clone, Debug, PartialEq)]
pub struct VpSettings {
    /// Shortest segment used, in pixels.
    pub min_length: f64,
    /// Inlier angle tolerance, in degrees.
    pub inlier_deg: f64,
    /// Segments within this many degrees of horizontal or vertical are ignored.
    pub exclude_deg: f64,
    /// One pixel of the painting at full resolution, in pixels of the input
    /// (the evaluation scale): a detected segment's direction counts as known
    /// to one such pixel over its length, its smallest inlier tolerance. In
    /// the painting's pixels, not the input's or the reduced copy's, so that
    /// a preview whose reduced copy is the full run's gives the full run's
    /// estimate (`docs/DECISIONS.md`).
    pub pixel: f64,
}

impl VpSettings {
    /// The node's parameters for an image of diagonal `diag` pixels
    /// evaluated at `scale`.
    pub fn from_params(params: &Params, diag: f64, scale: f64) -> Result<Self, NodeError> {
        Ok(Self {
            pixel: scale,
            min_length: params.float("min_length_frac")? * diag,
            inlier_deg: params.float("inlier_deg")?,
            exclude_deg: params.float("exclude_deg")?,
        })
    }
}

/// The automatic estimate and the segments it was computed from.
#[derive(Clone, Debug)]
pub struct AutoVp {
    /// The estimate, in pixels of the input.
    pub estimate: VpEstimate,
    /// Every segment detected (before the `lines_in` filter and the
    /// horizontal/vertical exclusion), in pixels of the input.
    pub segments: Vec<LineSegment>,
    /// What each of them did for the estimate.
    pub roles: Vec<LineRole>,
    /// How many of them `lines_in` kept.
    pub kept: usize,
    /// The next best distinct candidates, best first (at most
    /// [`ALTERNATIVES`], each at least [`SEPARATION_DIAGONALS`] from the
    /// estimate and from one another).
    pub alternatives: Vec<VpEstimate>,
}

impl AutoVp {
    /// The detected segments with their roles, as the scene carries them.
    pub fn scene_lines(&self) -> Vec<SceneLine> {
        self.segments
            .iter()
            .zip(&self.roles)
            .map(|(g, &role)| SceneLine {
                a: g.a,
                b: g.b,
                role,
            })
            .collect()
    }
}

/// Which segments' lines count: label → true (use) / false (ignore).
pub type LineFilter = std::collections::BTreeMap<u32, bool>;

/// Estimates the vanishing point of `gray` (see the module doc). With
/// `filter`, only lines lying in (or along the outline of) segments marked
/// true count, and lines lying only in segments marked false are dropped.
pub fn auto_vanishing_point(
    gray: &Raster<f32>,
    labels: Option<(&Labels, &LineFilter)>,
    s: &VpSettings,
) -> Result<AutoVp, NodeError> {
    let (w, h) = gray.size();
    let diag = (w as f64).hypot(h as f64);
    let factor = work_factor(diag);
    let work = box_reduce(gray, factor);
    let f = factor as f64;
    let segments: Vec<LineSegment> = detect_segments(&work, s.min_length / f)
        .iter()
        .map(|g| g.scaled(f))
        .collect();
    // With the user's choice of lines, the search weighs none by its context.
    let chosen = matches!(labels, Some((_, filter)) if !filter.is_empty());
    let allowed: Vec<bool> = match labels {
        Some((l, filter)) if chosen => segments
            .iter()
            .map(|g| line_allowed(g, l, filter))
            .collect(),
        _ => vec![true; segments.len()],
    };
    let kept: Vec<LineSegment> = segments
        .iter()
        .zip(&allowed)
        .filter(|(_, a)| **a)
        .map(|(g, _)| *g)
        .collect();
    let settings = RobustSettings {
        inlier_deg: s.inlier_deg,
        exclude_deg: s.exclude_deg,
        min_length: s.min_length,
        min_gap: MIN_GAP_DIAGONALS * diag,
        max_distance: MAX_DISTANCE_DIAGONALS * diag,
        centre: [w as f64 / 2.0, h as f64 / 2.0],
        diagonal: diag,
        bounds: Some([0.0, 0.0, w as f64, h as f64]),
        iterations: ITERATIONS,
        pixel: s.pixel,
        context: !chosen,
    };
    let mut found = robust_candidates(
        &kept,
        &settings,
        1 + ALTERNATIVES,
        SEPARATION_DIAGONALS * diag,
    )
    .map_err(|e| match e {
        VpFailure::TooFewSegments { usable } => NodeError::Invalid(format!(
            "found {usable} usable straight line segment(s) ({} detected, {} kept by \
             `lines_in`, those within `exclude_deg` of horizontal or vertical or shorter \
             than `min_length_frac` do not count); at least 2 are needed: set `mode` to \
             \"manual\" and give `point`, or lower `min_length_frac`",
            segments.len(),
            kept.len()
        )),
        VpFailure::NoIntersection => NodeError::Invalid(format!(
            "the {} usable line segments do not converge within {MAX_DISTANCE_DIAGONALS} \
             image diagonals of the centre; set `mode` to \"manual\" and give `point`",
            kept.len()
        )),
    })?;
    let estimate = found.remove(0);
    let roles = line_roles(&segments, &settings, estimate.point)
        .into_iter()
        .zip(&allowed)
        .map(
            |((usable, supports), &allowed)| match (allowed && usable, supports) {
                (true, true) => LineRole::Supports,
                (true, false) => LineRole::Usable,
                (false, _) => LineRole::Ignored,
            },
        )
        .collect();
    Ok(AutoVp {
        estimate,
        kept: kept.len(),
        segments,
        roles,
        alternatives: found,
    })
}

/// The integer factor by which an image of diagonal `diag` pixels is
/// reduced for line detection (to a diagonal of at most about
/// [`WORK_DIAGONAL_PX`]).
pub fn work_factor(diag: f64) -> usize {
    (diag / WORK_DIAGONAL_PX).ceil().max(1.0) as usize
}

/// The diagonal of the reduced copy lines are detected on, for an image of
/// diagonal `diag` pixels.
fn work_diagonal(diag: f64) -> f64 {
    diag / work_factor(diag) as f64
}

/// Whether segment `g` passes the `lines_in` filter: at least half of nine
/// samples along it must be allowed, a sample being allowed when one of the
/// labels at it and 2 px to either side is marked true (or none is marked
/// true at all) and not all of them are marked false.
fn line_allowed(g: &LineSegment, labels: &Labels, filter: &LineFilter) -> bool {
    let any_true = filter.values().any(|&v| v);
    let [nx, ny] = {
        let d = g.dir();
        [-d[1], d[0]]
    };
    let mut allowed = 0;
    const N: usize = 9;
    for k in 0..N {
        let t = (k as f64 + 0.5) / N as f64;
        let p = [
            g.a[0] + t * (g.b[0] - g.a[0]),
            g.a[1] + t * (g.b[1] - g.a[1]),
        ];
        let mut yes = false;
        let mut all_no = true;
        for off in [-2.0, 0.0, 2.0] {
            let (x, y) = (p[0] + off * nx, p[1] + off * ny);
            let l = labels
                .raster
                .get(x.floor() as isize, y.floor() as isize)
                .copied()
                .unwrap_or(0);
            match filter.get(&l) {
                Some(true) => {
                    yes = true;
                    all_no = false;
                }
                Some(false) => {}
                None => all_no = false,
            }
        }
        if (yes || !any_true) && !all_no {
            allowed += 1;
        }
    }
    2 * allowed >= N
}

/// Mean over `f × f` blocks (partial blocks at the right and bottom edges
/// average what they have). Non-finite pixels count as 0.
pub fn box_reduce(src: &Raster<f32>, f: usize) -> Raster<f32> {
    if f <= 1 {
        return src.clone();
    }
    let (w, h) = src.size();
    let (ow, oh) = (w.div_ceil(f), h.div_ceil(f));
    let mut out = Raster::filled(ow, oh, 0f32);
    out.par_rows_mut().for_each(|(oy, row)| {
        let mut acc = vec![0f32; ow];
        let y1 = ((oy + 1) * f).min(h);
        for y in oy * f..y1 {
            for (x, &v) in src.row(y).iter().enumerate() {
                acc[x / f] += if v.is_finite() { v } else { 0.0 };
            }
        }
        let rows = (y1 - oy * f) as f32;
        for (ox, (o, a)) in row.iter_mut().zip(&acc).enumerate() {
            let cols = (((ox + 1) * f).min(w) - ox * f) as f32;
            *o = a / (rows * cols);
        }
    });
    out
}

/// The `vanishing_point` node.
pub struct VanishingPoint;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "gray",
        PortType::Gray,
        "lightness L*/100 of the painting (lines are detected on it)",
    ),
    PortSpec::optional(
        "labels",
        PortType::Labels,
        "segments, for `lines_in` (which segments' lines count) and the scene's size check",
    ),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "scene",
    PortType::Scene,
    "the vanishing point with its confidence (horizon and vertical line through it)",
)];
const BOOL: ParamKind = ParamKind::Bool { default: true };
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "mode",
        kind: ParamKind::Choice {
            default: "auto",
            choices: &["auto", "manual", "lines"],
        },
        doc: "auto: from straight line segments (RANSAC); manual: `point`; lines: where the \
              orthogonals drawn in `lines` meet",
    },
    ParamSpec {
        name: "point",
        kind: ParamKind::Point {
            default: [0.0, 0.0],
        },
        doc: "the vanishing point in manual mode, in painting pixels (may lie outside the picture)",
    },
    ParamSpec {
        name: "lines",
        kind: ParamKind::Points,
        doc: "lines mode: the two ends of each orthogonal drawn along the painting, in painting \
              pixels, `[(x0, y0), (x1, y1), (x2, y2), (x3, y3), ...]` (at least two lines)",
    },
    ParamSpec {
        name: "min_length_frac",
        kind: ParamKind::Float {
            default: 0.015,
            min: 0.001,
            max: 0.5,
            unit: "frac of diagonal",
        },
        doc: "shortest line segment used by the automatic estimate",
    },
    ParamSpec {
        name: "inlier_deg",
        kind: ParamKind::Float {
            default: 1.5,
            min: 0.05,
            max: 10.0,
            unit: "deg",
        },
        doc: "a segment supports V when it points at V within this angle",
    },
    ParamSpec {
        name: "exclude_deg",
        kind: ParamKind::Float {
            default: 4.0,
            min: 0.0,
            max: 30.0,
            unit: "deg",
        },
        doc: "segments this close to horizontal or vertical are ignored (in one-point perspective they do not converge on V)",
    },
    ParamSpec {
        name: "lines_in",
        kind: ParamKind::Map { value: &BOOL },
        doc: "segment → true: only lines in or along the segments marked true count; false: lines lying only in that segment are ignored (needs `labels`; the search then weighs no line by the edges around it)",
    },
];

impl Node for VanishingPoint {
    fn kind(&self) -> &'static str {
        "vanishing_point"
    }
    fn label(&self) -> &'static str {
        "Vanishing point"
    }
    fn category(&self) -> &'static str {
        "Scene"
    }
    fn doc(&self) -> &'static str {
        "The vanishing point V of the single-point perspective (paper §2.2), defining the \
         horizon and the vertical line through V: estimated from straight line segments \
         (LSD-style detector, seeded RANSAC scored by the spread of the supporting lines \
         around V, each weighted by the share of horizontal and vertical edges around it, \
         weighted least squares) with a confidence in [0, 1] = strength of the \
         support × its spread around V × its significance over chance (stats \
         `support_diag`, `spread`, `significance_sigma`); a flagged estimate's notes list the \
         next best distinct candidates; or given by hand, as a point or as orthogonals drawn \
         along the painting (V where they meet, with each line's miss)."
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
        let gray = inputs.gray("gray")?;
        let labels = inputs.labels_opt("labels")?;
        let size = gray.size();
        if let Some(l) = labels
            && l.raster.size() != size
        {
            return Err(NodeError::Input {
                port: "labels".into(),
                message: format!(
                    "is {}x{} but `gray` is {}x{}; both must come from the same painting",
                    l.raster.width(),
                    l.raster.height(),
                    size.0,
                    size.1
                ),
            });
        }
        let filter = resolve_filter(params.map("lines_in")?, labels)?;
        let diag = (size.0 as f64).hypot(size.1 as f64);
        let mut stats = Vec::new();
        let mode = params.text("mode")?;
        let scene = if mode == "lines" {
            let k = ctx.point_scale(size, "lines")?;
            let painting = (size.0 as f64 / k, size.1 as f64 / k);
            let (v, miss) = drawn_meeting_point(params.points("lines")?, painting)?;
            let rms = (miss.iter().map(|m| m * m).sum::<f64>() / miss.len() as f64).sqrt();
            let (worst, max) = miss
                .iter()
                .enumerate()
                .fold((0, 0.0), |b, (i, &m)| if m > b.1 { (i, m) } else { b });
            stats.push(("drawn_lines", Stat::Int(miss.len() as i64)));
            stats.push(("rms_miss_px", Stat::Float(rms)));
            stats.push(("max_miss_px", Stat::Float(max)));
            let mut scene = Scene::new(size, [v[0] * k, v[1] * k], 1.0);
            // The drawn lines, at this scale, for the overlay.
            scene.lines = params
                .points("lines")?
                .chunks_exact(2)
                .map(|p| SceneLine {
                    a: [p[0][0] * k, p[0][1] * k],
                    b: [p[1][0] * k, p[1][1] * k],
                    role: LineRole::Supports,
                })
                .collect();
            scene.notes.push(format!(
                "vanishing point where {} drawn lines meet, at ({:.1}, {:.1}) painting px: they \
                 miss it by {rms:.1} px RMS, line {} most ({max:.1} px)",
                miss.len(),
                v[0],
                v[1],
                worst + 1
            ));
            scene
        } else if mode == "manual" {
            let [x, y] = params.point("point")?;
            let k = ctx.point_scale(size, "point")?;
            let mut scene = Scene::new(size, [x * k, y * k], 1.0);
            scene.notes.push(format!(
                "vanishing point set by hand at ({x}, {y}) painting px"
            ));
            scene
        } else {
            ctx.progress(0.0)?;
            let s = VpSettings::from_params(params, diag, ctx.scale)?;
            match auto_vanishing_point(gray, labels.map(|l| (l.as_ref(), &filter)), &s) {
                Ok(found) => {
                    let e = &found.estimate;
                    stats.push(("segments", Stat::Int(found.segments.len() as i64)));
                    stats.push(("usable", Stat::Int(e.usable as i64)));
                    stats.push(("inliers", Stat::Int(e.inliers as i64)));
                    stats.push(("rms_deg", Stat::Float(e.rms_deg)));
                    stats.push(("support_diag", Stat::Float(e.support)));
                    stats.push(("spread", Stat::Float(e.spread)));
                    stats.push(("significance_sigma", Stat::Float(e.significance)));
                    let mut scene = Scene::new(size, e.point, e.confidence);
                    scene.lines = found.scene_lines();
                    scene.notes.push(format!(
                        "vanishing point estimated from {} of {} usable line segments ({} \
                         detected), RMS angle {:.2} deg",
                        e.inliers,
                        e.usable,
                        found.segments.len(),
                        e.rms_deg
                    ));
                    // A preview whose reduced copy is smaller than the full
                    // run's sees less of the painting's lines.
                    let (here, full) = (work_diagonal(diag), work_diagonal(diag / ctx.scale));
                    if here < 0.99 * full {
                        scene.notes.push(format!(
                            "at this scale the lines were detected on a {here:.0} px (diagonal) \
                             copy, where the full resolution uses {full:.0} px: the full-resolution \
                             estimate may differ; `rilievo pin` writes that estimate into the \
                             graph as a manual point, so that every scale uses it"
                        ));
                    }
                    if e.confidence < CONFIDENT {
                        scene.candidates = found.alternatives.iter().map(|a| a.point).collect();
                        scene.notes.push(low_confidence_note(e));
                        if !found.alternatives.is_empty() {
                            // In painting pixels, as `point` takes them.
                            let k = ctx.point_scale(size, "point").unwrap_or(ctx.scale);
                            scene
                                .notes
                                .push(alternatives_note(&found.alternatives, 1.0 / k));
                        }
                    }
                    scene
                }
                // No estimate: the centre with confidence 0, so the graph still
                // evaluates and the report says what to do.
                Err(NodeError::Invalid(why)) => {
                    let mut scene =
                        Scene::new(size, [size.0 as f64 / 2.0, size.1 as f64 / 2.0], 0.0);
                    scene.notes.push(format!(
                        "no vanishing point could be estimated, so V is the image centre \
                         (confidence 0): {why}"
                    ));
                    scene
                }
                Err(e) => return Err(e),
            }
        };
        let mut scene = scene;
        let [vx, vy] = scene.vanishing_point;
        if vx < 0.0 || vy < 0.0 || vx > size.0 as f64 || vy > size.1 as f64 {
            scene.notes.push(
                "the vanishing point lies outside the picture (legal: the horizon or the \
                 vertical line may miss the image)"
                    .to_string(),
            );
        }
        Ok(finish(scene, stats))
    }
}

/// A confidence factor below this is named in the low-confidence note (the
/// smallest one always is).
const WEAK_FACTOR: f64 = 0.7;

/// The scene note of an estimate below [`CONFIDENT`]: which of the
/// confidence's factors are weak, with their values, and what to do.
fn low_confidence_note(e: &VpEstimate) -> String {
    let [strength, spread, significant] = e.factors();
    let weakest = strength.min(spread).min(significant);
    let mut why = Vec::new();
    if strength < WEAK_FACTOR || strength == weakest {
        why.push(format!(
            "the lines converging on it are short ({:.2} image diagonals of evenly spread \
             support, where {} and more count fully)",
            e.support,
            2.0 * STRENGTH_DIAGONALS
        ));
    }
    if spread < WEAK_FACTOR || spread == weakest {
        why.push(format!(
            "they come from one side of it (spread {:.2}, where 0 is one direction and \
             {FULL_SPREAD} or more counts fully), as a drapery's folds or a wing's feathers do, \
             but also an arcade seen only from below",
            e.spread
        ));
    }
    if significant < WEAK_FACTOR || significant == weakest {
        why.push(format!(
            "they are hardly more than chance ({:.1} standard deviations above segments of \
             random directions, where the best of the search's hypotheses reaches about {:.1} \
             by chance)",
            e.significance, e.chance_sigma
        ));
    }
    format!(
        "low confidence ({:.2} < {CONFIDENT}): {}; check it: restrict `lines_in` to the \
         architecture (or set the figures' segments to false in it), or set `mode` to \
         \"lines\" and draw two or more orthogonals, or to \"manual\"",
        e.confidence,
        why.join("; ")
    )
}

/// The scene note listing a flagged estimate's other candidates, their
/// points multiplied by `to_painting` (input to painting pixels).
fn alternatives_note(alternatives: &[VpEstimate], to_painting: f64) -> String {
    let list: Vec<String> = alternatives
        .iter()
        .enumerate()
        .map(|(k, a)| {
            format!(
                "{} ({:.0}, {:.0}) confidence {:.2}",
                k + 1,
                a.point[0] * to_painting,
                a.point[1] * to_painting,
                a.confidence
            )
        })
        .collect();
    format!(
        "other candidates, best scored first and numbered as the scene overlay draws them \
         (painting px; to use one, set `mode` to \"manual\" and `point` to it, or run \
         `rilievo pin GRAPH --candidate N`, which numbers the full-resolution list): {}",
        list.join("; ")
    )
}

/// Where the lines drawn as `points` (pairs of ends, painting pixels) meet,
/// and each line's miss, on a painting of `size` pixels.
fn drawn_meeting_point(
    points: &[[f64; 2]],
    size: (f64, f64),
) -> Result<([f64; 2], Vec<f64>), NodeError> {
    if points.len() % 2 == 1 {
        return Err(param_error(
            "lines",
            format!(
                "has {} points; give the two ends of each line (an even number)",
                points.len()
            ),
        ));
    }
    if points.len() < 4 {
        return Err(param_error(
            "lines",
            format!(
                "has {} line(s); mode \"lines\" needs at least 2 drawn orthogonals",
                points.len() / 2
            ),
        ));
    }
    let segs: Vec<LineSegment> = points
        .chunks_exact(2)
        .map(|p| LineSegment {
            a: p[0],
            b: p[1],
            width: 1.0,
        })
        .collect();
    if let Some(i) = segs.iter().position(|g| g.length() < 1.0) {
        return Err(param_error(
            "lines",
            format!(
                "line {} is shorter than a pixel (its ends are ({}, {}) and ({}, {})); draw it \
                 along the orthogonal",
                i + 1,
                segs[i].a[0],
                segs[i].a[1],
                segs[i].b[0],
                segs[i].b[1]
            ),
        ));
    }
    let diag = size.0.hypot(size.1);
    let far = |v: [f64; 2]| {
        (v[0] - size.0 / 2.0).hypot(v[1] - size.1 / 2.0) > MAX_DISTANCE_DIAGONALS * diag
    };
    match robust::meeting_point(&segs) {
        Some((v, miss)) if !far(v) => Ok((v, miss)),
        _ => Err(param_error(
            "lines",
            format!(
                "the {} drawn lines are parallel or meet more than {MAX_DISTANCE_DIAGONALS} \
                 image diagonals away; draw orthogonals (lines that recede towards V)",
                segs.len()
            ),
        )),
    }
}

fn finish(scene: Scene, stats: Vec<(&str, Stat)>) -> Outputs {
    let report = scene.report();
    let confidence = scene.confidence;
    let [vx, vy] = scene.vanishing_point;
    let mut out = Outputs::new(vec![Value::Scene(Arc::new(scene))])
        .with_stat("vp_x", Stat::Float(vx))
        .with_stat("vp_y", Stat::Float(vy))
        .with_stat("confidence", Stat::Float(confidence))
        .with_stat("report", Stat::Text(report));
    for (k, v) in stats {
        out = out.with_stat(k, v);
    }
    out
}

/// Resolves `lines_in` against the labels; an unknown segment or a filter
/// without labels is an error naming it.
fn resolve_filter(
    map: &std::collections::BTreeMap<String, ParamValue>,
    labels: Option<&Arc<Labels>>,
) -> Result<LineFilter, NodeError> {
    let mut out = LineFilter::new();
    if map.is_empty() {
        return Ok(out);
    }
    let Some(labels) = labels else {
        return Err(param_error(
            "lines_in",
            "names segments but the `labels` input is not connected",
        ));
    };
    for (name, v) in map {
        let seg = crate::segments::find_segment(labels, "lines_in", name)?;
        out.insert(seg.label, matches!(v, ParamValue::Bool(true)));
    }
    Ok(out)
}

#[cfg(test)]
mod tests;
