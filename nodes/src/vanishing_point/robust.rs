//! The vanishing point of a set of line segments: RANSAC over pairs of
//! segments, scored by how evenly the supporting segments surround the
//! candidate, then least squares over the inliers.
//!
//! A segment supports a candidate point V when the angle between its
//! direction and the direction from its midpoint to V is below a tolerance
//! and V lies beyond the segment's ends (by at least `min_gap`: a corner,
//! where two edges of a frame or a cushion meet, is not a vanishing point
//! of those edges). In single-point perspective the orthogonals converge on V
//! while the horizontals and verticals of the picture do not (they meet V
//! only by accident), so segments within `exclude` of horizontal or vertical
//! are left out before anything else. Hypotheses are intersections of two
//! segments drawn with probability proportional to their length by a
//! fixed-seed generator, so the result is the same on every run.
//!
//! Score: the orthogonals of a perspective surround V (floor and ceiling,
//! left and right walls), while accidental convergences in the figures (the
//! folds of a hanging cloth fanning out from a knot, the strokes of a
//! meander along an arch, two edges meeting at a corner) come from one side.
//! The directions from V to the supporting segments are binned into
//! [`SECTORS`] sectors of 30°; with `S_k` the supporting length in sector k
//! and γ = [`EVENNESS`] the score is `(Σ_k S_k^γ)^(1/γ) / SECTORS^(1/γ − 1)`,
//! which equals the supporting length when it is spread evenly and falls to
//! `SECTORS^(1 − 1/γ)` of it (0.13 for γ = 0.55) when it all lies in one
//! sector. γ = ½ (a sum of square roots) penalised one-sided support so hard
//! that a symmetric arcade seen from below — every orthogonal above V, in two
//! narrow arms — lost to the figures' scattered edges (Perugino's *Pietà*);
//! γ = 0.55 keeps every other test painting's estimate (see
//! `docs/DECISIONS.md` for the sweep).
//!
//! In the ranking each supporter counts with a **context weight**: the share
//! of the length of the detected segments around it (midpoints within r =
//! [`CONTEXT_DIAGONALS`] × the diagonal) that lies within [`AXIS_DEG`] of
//! horizontal or vertical, `(aligned + r/2) / (all + r)` (a prior of one
//! radius of length at even odds, so that a segment with few neighbours is
//! neither rewarded nor punished for them), but at least [`CONTEXT_FLOOR`].
//! The orthogonals of a one-point perspective belong to rectilinear things —
//! pavements, walls, buildings, furniture — whose other edges are the
//! picture's horizontals and verticals; the pencils of edges that converge by
//! accident in the figures (folds, feathers, hair, the streaks of a sky) have
//! few such neighbours. The weight only orders the hypotheses: the refinement
//! and the confidence use the plain lengths, so the confidence means what it
//! meant without it. Where the user has chosen the lines (`lines_in`), the
//! choice takes the place of the weight ([`RobustSettings::context`] off).
//!
//! Candidates outside `bounds` (the picture) count with [`OUTSIDE_WEIGHT`] of
//! their score: V may lie outside, but a painting's clutter converges by
//! chance far more often on the large area around the picture than on the
//! picture itself.
//!
//! The best hypothesis is refined by minimising Σ Lᵢ² (nᵢ·V − cᵢ)² over its
//! inliers (nᵢ the unit normal of segment i, Lᵢ its length), re-selecting the
//! inliers each time. A segment's direction is known to about one pixel over
//! its length, so a short segment is an inlier within `max(tolerance, 1 px / L)`.
//! The refinement weights by the squared length, since short pieces are also
//! biased (near a corner the blurred gradient turns and tilts them towards
//! the other edge), and a dozen of them would otherwise pull V off a long
//! wall edge.
//!
//! Confidence, in [0, 1]: `strength × min(1, spread / FULL_SPREAD) ×
//! significant`, where
//! `strength = 1 − exp(−(score / (STRENGTH_DIAGONALS · diagonal))²)` is
//! near 1 once the evenly-spread support reaches half the image diagonal,
//! and `spread = 1 − |Σ Lᵢ uᵢ| / Σ Lᵢ` (uᵢ the unit direction from V to
//! inlier i) is the circular spread of the support around V: 0 when it all
//! lies in one direction, 1 − 2/π ≈ 0.36 for a fan evenly covering the half
//! plane below V (a floor seen with no walls), 1 when it surrounds V evenly;
//! from [`FULL_SPREAD`] on it no longer lowers the confidence. Many long
//! lines from several sides give a high value; a handful of short edges, or
//! a narrow fan (folds hanging from a knot), a low one.
//!
//! `significant` asks whether the support is more than chance. Strength
//! counts supporting length in diagonals, which grows with the clutter: a
//! crowd of figures gives hundreds of short drapery edges, and whatever point
//! the search picks, a few dozen of them point at it within their tolerance.
//! The null hypothesis keeps every usable segment's midpoint and length and
//! draws its direction uniformly among the usable ones; the supporting length
//! then has a mean μ and a variance σ² (each segment an independent
//! Bernoulli trial, see [`significance`]), and `z = (S − μ) / σ` is how many
//! standard deviations the observed supporting length S lies above chance.
//! The search keeps the best of N hypotheses (N = the pairs tried), and the
//! largest of N standard normal values is about `√(2 ln N)` (4.07 for 4000):
//! a z below that is what chance gives the winner of the search anyway. So
//! `significant = 1 − exp(−(z / √(2 ln N))²)`: 0.63 at that level, 0.22
//! at half of it, and 1 for the many-sigma support of real orthogonals.

use super::lines::LineSegment;

/// Number of sectors of directions around V in the score.
pub const SECTORS: usize = 12;
/// The exponent γ of the score's sum over sectors (see the module doc): ½
/// rewards evenly spread support most, 1 not at all.
pub const EVENNESS: f64 = 0.55;
/// Weight of the score of a candidate outside `bounds`.
pub const OUTSIDE_WEIGHT: f64 = 0.5;
/// The score, in image diagonals, at which the strength of the confidence
/// is 1 − 1/e.
pub const STRENGTH_DIAGONALS: f64 = 0.25;
/// The spread at and above which the confidence is the strength alone.
pub const FULL_SPREAD: f64 = 0.5;
/// Radius of the neighbourhood of a segment's context weight, in image
/// diagonals (see the module doc).
pub const CONTEXT_DIAGONALS: f64 = 0.08;
/// A detected segment within this many degrees of horizontal or vertical is
/// rectilinear context.
pub const AXIS_DEG: f64 = 2.0;
/// The smallest context weight.
pub const CONTEXT_FLOOR: f64 = 0.1;

/// How the estimate was obtained.
#[derive(Clone, Debug, PartialEq)]
pub struct VpEstimate {
    /// The vanishing point, in the segments' coordinates.
    pub point: [f64; 2],
    /// `strength × spread × significant` (see the module doc), in [0, 1].
    pub confidence: f64,
    /// The score of the point (evenly-spread supporting length) in image
    /// diagonals.
    pub support: f64,
    /// The circular spread of the support around the point, in [0, 1].
    pub spread: f64,
    /// How far the supporting length exceeds what segments of the same
    /// positions and lengths but random directions would give, in standard
    /// deviations of that chance support (see the module doc).
    pub significance: f64,
    /// The best that chance gives the winner of the search, in the same
    /// standard deviations: `√(2 ln N)`, N the hypotheses tried.
    pub chance_sigma: f64,
    /// Number of segments supporting the point.
    pub inliers: usize,
    /// Number of usable segments (long enough, not horizontal or vertical).
    pub usable: usize,
    /// Length-weighted RMS angle between the inliers and the point, in degrees.
    pub rms_deg: f64,
}

impl VpEstimate {
    /// The confidence's three factors, each in [0, 1]: the strength
    /// `1 − exp(−(support / STRENGTH_DIAGONALS)²)`, the spread's
    /// `min(1, spread / FULL_SPREAD)` and the significance's
    /// `1 − exp(−(z / chance)²)` (see the module doc).
    pub fn factors(&self) -> [f64; 3] {
        [
            1.0 - (-(self.support / STRENGTH_DIAGONALS).powi(2)).exp(),
            (self.spread / FULL_SPREAD).min(1.0),
            1.0 - (-(self.significance.max(0.0) / self.chance_sigma).powi(2)).exp(),
        ]
    }
}

/// Settings of [`robust_vanishing_point`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustSettings {
    /// Angle tolerance of a supporting segment, in degrees.
    pub inlier_deg: f64,
    /// Segments within this many degrees of horizontal or vertical are ignored.
    pub exclude_deg: f64,
    /// Shortest usable segment, in the segments' units.
    pub min_length: f64,
    /// A segment supports V only when V lies at least this far beyond its
    /// nearer end, along it.
    pub min_gap: f64,
    /// Candidates farther than this from `centre` are rejected (V may lie
    /// outside the picture, but not at infinity).
    pub max_distance: f64,
    /// The image centre.
    pub centre: [f64; 2],
    /// The image diagonal (the unit of the confidence's strength).
    pub diagonal: f64,
    /// The picture, `[x0, y0, x1, y1]`: candidates outside it count with
    /// [`OUTSIDE_WEIGHT`] of their score. `None`: no preference.
    pub bounds: Option<[f64; 4]>,
    /// Number of RANSAC hypotheses.
    pub iterations: usize,
    /// A segment's direction is known to about this length (in the
    /// segments' units) over its length: its smallest inlier tolerance.
    pub pixel: f64,
    /// Whether the ranking weighs each segment by its context (see the
    /// module doc); off where the user chose the lines (`lines_in`).
    pub context: bool,
}

impl RobustSettings {
    /// Whether `v` is a finite point within `max_distance` of the centre.
    fn within_reach(&self, v: [f64; 2]) -> bool {
        v[0].is_finite()
            && v[1].is_finite()
            && (v[0] - self.centre[0]).hypot(v[1] - self.centre[1]) <= self.max_distance
    }
}

/// Why no vanishing point could be found.
#[derive(Clone, Debug, PartialEq)]
pub enum VpFailure {
    /// Fewer than two usable segments.
    TooFewSegments {
        /// How many there were.
        usable: usize,
    },
    /// No pair of usable segments meets within `max_distance`.
    NoIntersection,
}

/// A small deterministic generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (v >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A usable segment: midpoint, unit direction, unit normal, length.
#[derive(Clone, Copy)]
struct Line {
    mid: [f64; 2],
    dir: [f64; 2],
    normal: [f64; 2],
    len: f64,
    /// The smallest inlier tolerance (a sine): [`RobustSettings::pixel`]
    /// over the length.
    floor: f64,
    /// The context weight in the ranking (see the module doc).
    weight: f64,
}

impl Line {
    /// The line of segment `g`, its direction known to `pixel` (units of
    /// `g`) over its length.
    fn of(g: &LineSegment, pixel: f64) -> Self {
        let dir = g.dir();
        let len = g.length();
        Self {
            mid: g.mid(),
            dir,
            normal: [-dir[1], dir[0]],
            len,
            floor: pixel / len,
            weight: 1.0,
        }
    }

    /// Whether its length and midpoint are finite numbers.
    fn is_finite(&self) -> bool {
        self.len.is_finite() && self.mid.iter().all(|c| c.is_finite())
    }
}

/// The usable lines of `segs`, each with its context weight.
fn usable_lines(segs: &[LineSegment], s: &RobustSettings) -> Vec<Line> {
    let ex = s.exclude_deg.to_radians().sin();
    let all: Vec<Line> = segs
        .iter()
        .map(|g| Line::of(g, s.pixel))
        .filter(Line::is_finite)
        .collect();
    // Each usable line with its index in `all` (a segment is not its own
    // neighbour; another with the same midpoint is).
    let (own, mut lines): (Vec<usize>, Vec<Line>) = all
        .iter()
        .enumerate()
        .filter(|(_, l)| usable(l, s, ex))
        .map(|(i, l)| (i, *l))
        .unzip();
    let r = CONTEXT_DIAGONALS * s.diagonal;
    if !s.context || r.is_nan() || r <= 0.0 || lines.is_empty() {
        return lines;
    }
    let axis = AXIS_DEG.to_radians().sin();
    // Midpoints bucketed in cells of side r: a neighbour lies in one of the
    // 3×3 cells around a line's own. Cells are visited in a fixed order, so
    // the sums are the same on every run.
    let (x0, y0) = all
        .iter()
        .fold((f64::INFINITY, f64::INFINITY), |(x, y), l| {
            (x.min(l.mid[0]), y.min(l.mid[1]))
        });
    let cell = |p: [f64; 2]| {
        (
            ((p[0] - x0) / r).floor().max(0.0) as usize,
            ((p[1] - y0) / r).floor().max(0.0) as usize,
        )
    };
    let mut grid: std::collections::BTreeMap<(usize, usize), Vec<usize>> = Default::default();
    for (i, l) in all.iter().enumerate() {
        grid.entry(cell(l.mid)).or_default().push(i);
    }
    for (l, &me) in lines.iter_mut().zip(&own) {
        let (cx, cy) = cell(l.mid);
        let (mut aligned, mut total) = (0.0, 0.0);
        for gy in cy.saturating_sub(1)..=cy.saturating_add(1) {
            for gx in cx.saturating_sub(1)..=cx.saturating_add(1) {
                for &j in grid.get(&(gx, gy)).map_or(&[][..], |v| &v[..]) {
                    let o = &all[j];
                    let d = (o.mid[0] - l.mid[0]).hypot(o.mid[1] - l.mid[1]);
                    if d < r && j != me {
                        total += o.len;
                        if o.dir[1].abs() < axis || o.dir[0].abs() < axis {
                            aligned += o.len;
                        }
                    }
                }
            }
        }
        // A prior of one radius of length at even odds: a segment with few
        // neighbours is neither rewarded nor punished for them.
        let share = (aligned + 0.5 * r) / (total + r);
        l.weight = share.max(CONTEXT_FLOOR);
    }
    lines
}

/// For each of `segs`: whether the search uses it (long enough, not within
/// `exclude_deg` of horizontal or vertical) and whether it then supports `v`.
pub fn line_roles(segs: &[LineSegment], s: &RobustSettings, v: [f64; 2]) -> Vec<(bool, bool)> {
    let ex = s.exclude_deg.to_radians().sin();
    let tol = s.inlier_deg.to_radians().sin();
    segs.iter()
        .map(|g| {
            let l = Line::of(g, s.pixel);
            let usable = usable(&l, s, ex);
            (usable, usable && supports(&l, v, tol, s.min_gap))
        })
        .collect()
}

/// Whether the search uses `l` (`ex` the sine of `exclude_deg`).
fn usable(l: &Line, s: &RobustSettings, ex: f64) -> bool {
    // |sin| of the angle to the x axis and to the y axis.
    let near_h = l.dir[1].abs() < ex;
    let near_v = l.dir[0].abs() < ex;
    l.len >= s.min_length && !near_h && !near_v && l.is_finite()
}

/// Whether `l` supports `v` at base tolerance `tol` (a sine) with V at
/// least `gap` beyond its ends.
fn supports(l: &Line, v: [f64; 2], tol: f64, gap: f64) -> bool {
    let along = (v[0] - l.mid[0]) * l.dir[0] + (v[1] - l.mid[1]) * l.dir[1];
    along.abs() >= 0.5 * l.len + gap && sin_to(l, v) < tol.max(l.floor)
}

/// |sin| of the angle between `l` and the direction from its midpoint to `v`.
fn sin_to(l: &Line, v: [f64; 2]) -> f64 {
    let (dx, dy) = (v[0] - l.mid[0], v[1] - l.mid[1]);
    let d = dx.hypot(dy);
    if d < 1e-9 {
        return 0.0;
    }
    (l.dir[0] * dy - l.dir[1] * dx).abs() / d
}

fn intersect(a: &Line, b: &Line) -> Option<[f64; 2]> {
    // a.normal · p = a.normal · a.mid, same for b.
    let (ca, cb) = (dot(a.normal, a.mid), dot(b.normal, b.mid));
    let det = a.normal[0] * b.normal[1] - a.normal[1] * b.normal[0];
    if det.abs() < 1e-9 {
        return None;
    }
    Some([
        (ca * b.normal[1] - cb * a.normal[1]) / det,
        (a.normal[0] * cb - b.normal[0] * ca) / det,
    ])
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// The sector (of [`SECTORS`]) of the direction from `v` to `l`'s midpoint.
fn sector(l: &Line, v: [f64; 2]) -> usize {
    let a = (l.mid[1] - v[1]).atan2(l.mid[0] - v[0]) + std::f64::consts::PI;
    ((a / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1)
}

/// `(Σ_k S_k^γ)^(1/γ) / SECTORS^(1/γ − 1)` over the inliers of `v` (see the
/// module doc), each inlier's length times its context weight when
/// `weighted` (the ranking), else plain (the confidence).
fn score(lines: &[Line], v: [f64; 2], tol: f64, gap: f64, weighted: bool) -> f64 {
    let mut acc = [0f64; SECTORS];
    for l in lines.iter().filter(|l| supports(l, v, tol, gap)) {
        acc[sector(l, v)] += if weighted { l.len * l.weight } else { l.len };
    }
    let r: f64 = acc.iter().map(|a| a.powf(EVENNESS)).sum();
    r.powf(1.0 / EVENNESS) / (SECTORS as f64).powf(1.0 / EVENNESS - 1.0)
}

/// The significance of the support of `v`: `(S − μ) / σ`, with `S` the
/// inliers' length (`observed`) and `μ`, `σ²` the mean and variance of the supporting
/// length when every usable segment keeps its midpoint and length but takes a
/// uniformly random usable direction (not within `exclude` of horizontal or
/// vertical): segment i then supports `v` with probability
/// `pᵢ = 2 asin(tolᵢ) / (π − 4 exclude)` if `v` lies far enough from it and the
/// direction to `v` is itself usable, else 0 (`tolᵢ = max(tol, 1 / Lᵢ)`, as in
/// [`supports`]), so `μ = Σ Lᵢ pᵢ` and `σ² = Σ Lᵢ² pᵢ (1 − pᵢ)`.
fn significance(
    lines: &[Line],
    v: [f64; 2],
    observed: f64,
    tol: f64,
    gap: f64,
    exclude: f64,
) -> f64 {
    let ex = exclude.sin();
    let range = (std::f64::consts::PI - 4.0 * exclude).max(1e-6);
    let (mut mean, mut var) = (0.0, 0.0);
    for l in lines {
        let (dx, dy) = (v[0] - l.mid[0], v[1] - l.mid[1]);
        let d = dx.hypot(dy);
        if d < 0.5 * l.len + gap || (dy / d).abs() < ex || (dx / d).abs() < ex {
            continue;
        }
        let p = (2.0 * tol.max(l.floor).min(1.0).asin() / range).min(1.0);
        mean += l.len * p;
        var += l.len * l.len * p * (1.0 - p);
    }
    if var > 0.0 {
        (observed - mean) / var.sqrt()
    } else if observed > mean {
        f64::MAX
    } else {
        0.0
    }
}

/// Squared-length-weighted least-squares intersection of `lines`; `None` when they
/// are (nearly) parallel.
fn least_squares(lines: &[&Line]) -> Option<[f64; 2]> {
    let (mut a, mut b, mut c, mut r0, mut r1) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for l in lines {
        let [nx, ny] = l.normal;
        let k = dot(l.normal, l.mid);
        let w = l.len * l.len;
        a += w * nx * nx;
        b += w * nx * ny;
        c += w * ny * ny;
        r0 += w * nx * k;
        r1 += w * ny * k;
    }
    let det = a * c - b * b;
    let scale = (a + c) * (a + c);
    if det.is_nan() || det <= 1e-10 * scale {
        return None;
    }
    Some([(c * r0 - b * r1) / det, (a * r1 - b * r0) / det])
}

/// Where hand-drawn segments meet: their least-squares intersection
/// (weighted by squared length, as the automatic estimate's refinement),
/// with each segment's perpendicular miss of it, in the segments' units.
/// `None` when they are (nearly) parallel or a segment has no length.
pub fn meeting_point(segs: &[LineSegment]) -> Option<([f64; 2], Vec<f64>)> {
    let lines: Vec<Line> = segs.iter().map(|g| Line::of(g, 1.0)).collect();
    if lines.iter().any(|l| l.len.is_nan() || l.len <= 0.0) {
        return None;
    }
    let refs: Vec<&Line> = lines.iter().collect();
    let v = least_squares(&refs)?;
    let miss = lines
        .iter()
        .map(|l| dot(l.normal, [v[0] - l.mid[0], v[1] - l.mid[1]]).abs())
        .collect();
    Some((v, miss))
}

/// The vanishing point of `segs` (see the module doc).
pub fn robust_vanishing_point(
    segs: &[LineSegment],
    s: &RobustSettings,
) -> Result<VpEstimate, VpFailure> {
    Ok(robust_candidates(segs, s, 1, 0.0)?.remove(0))
}

/// The `count` best distinct vanishing points of `segs`, best first: the
/// first is [`robust_vanishing_point`]'s estimate; each next one is the
/// best-scoring hypothesis of the search lying farther than `separation`
/// from every candidate already taken (before and after its refinement),
/// refined and measured the same way. Fewer when the search has no more.
pub fn robust_candidates(
    segs: &[LineSegment],
    s: &RobustSettings,
    count: usize,
    separation: f64,
) -> Result<Vec<VpEstimate>, VpFailure> {
    let lines = usable_lines(segs, s);
    if lines.len() < 2 {
        return Err(VpFailure::TooFewSegments {
            usable: lines.len(),
        });
    }
    let pairs = lines.len() * (lines.len() - 1) / 2;
    let mut hyps = hypotheses(&lines, s);
    if hyps.is_empty() {
        return Err(VpFailure::NoIntersection);
    }
    // Best first; among equal scores the earlier hypothesis (the search's
    // own tie rule: a later one must score strictly higher).
    hyps.sort_by(|x, y| y.2.total_cmp(&x.2).then(x.0.cmp(&y.0)));
    let mut taken: Vec<[f64; 2]> = Vec::new();
    let mut out = Vec::new();
    let far = |p: [f64; 2], taken: &[[f64; 2]]| {
        taken
            .iter()
            .all(|t| (t[0] - p[0]).hypot(t[1] - p[1]) > separation)
    };
    for &(_, v, _) in &hyps {
        if out.len() >= count {
            break;
        }
        if !out.is_empty() && !far(v, &taken) {
            continue;
        }
        let r = refine(&lines, v, s);
        if !out.is_empty() && !far(r, &taken) {
            continue;
        }
        taken.push(v);
        taken.push(r);
        out.push(measure(&lines, r, s, pairs));
    }
    Ok(out)
}

/// Every hypothesis of the search within `max_distance` of the centre:
/// `(order, point, score)`. All pairs when there are at most
/// `iterations` of them, else `iterations` pairs drawn with probability
/// proportional to their lengths by a fixed-seed generator.
fn hypotheses(lines: &[Line], s: &RobustSettings) -> Vec<(usize, [f64; 2], f64)> {
    let tol = s.inlier_deg.to_radians().sin();
    let gap = s.min_gap;
    let mut cumulative = Vec::with_capacity(lines.len());
    let mut acc = 0.0;
    for l in lines {
        acc += l.len;
        cumulative.push(acc);
    }
    let pick = |rng: &mut Rng| {
        let t = rng.next_f64() * acc;
        cumulative.partition_point(|&c| c <= t).min(lines.len() - 1)
    };
    let weight = |v: [f64; 2]| match s.bounds {
        Some([x0, y0, x1, y1]) if !(x0..=x1).contains(&v[0]) || !(y0..=y1).contains(&v[1]) => {
            OUTSIDE_WEIGHT
        }
        _ => 1.0,
    };
    let mut out = Vec::new();
    let mut consider = |v: [f64; 2]| {
        if s.within_reach(v) {
            let n = out.len();
            out.push((n, v, score(lines, v, tol, gap, true) * weight(v)));
        }
    };
    let pairs = lines.len() * (lines.len() - 1) / 2;
    if pairs <= s.iterations {
        for i in 0..lines.len() {
            for j in i + 1..lines.len() {
                if let Some(v) = intersect(&lines[i], &lines[j]) {
                    consider(v);
                }
            }
        }
    } else {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for _ in 0..s.iterations {
            let (i, j) = (pick(&mut rng), pick(&mut rng));
            if i == j {
                continue;
            }
            if let Some(v) = intersect(&lines[i], &lines[j]) {
                consider(v);
            }
        }
    }
    out
}

/// `v` moved to the least-squares point of its inliers, re-selected each
/// round (at most 10 rounds; stops where the inliers do not pin a point).
fn refine(lines: &[Line], mut v: [f64; 2], s: &RobustSettings) -> [f64; 2] {
    let tol = s.inlier_deg.to_radians().sin();
    for _ in 0..10 {
        let inl: Vec<&Line> = lines
            .iter()
            .filter(|l| supports(l, v, tol, s.min_gap))
            .collect();
        match least_squares(&inl) {
            Some(nv) if s.within_reach(nv) => {
                let moved = (nv[0] - v[0]).hypot(nv[1] - v[1]);
                v = nv;
                if moved < 1e-6 * s.max_distance {
                    break;
                }
            }
            _ => break,
        }
    }
    v
}

/// The estimate at `v`: its support, spread, significance and confidence
/// (see the module doc), `pairs` the pairs the search could try.
fn measure(lines: &[Line], v: [f64; 2], s: &RobustSettings, pairs: usize) -> VpEstimate {
    let tol = s.inlier_deg.to_radians().sin();
    let gap = s.min_gap;
    let inl: Vec<&Line> = lines.iter().filter(|l| supports(l, v, tol, gap)).collect();
    let inlier_len: f64 = inl.iter().map(|l| l.len).sum();
    let sq: f64 = inl
        .iter()
        .map(|l| l.len * sin_to(l, v).asin().powi(2))
        .sum();
    let (mut rx, mut ry) = (0.0, 0.0);
    for l in &inl {
        let (dx, dy) = (l.mid[0] - v[0], l.mid[1] - v[1]);
        let d = dx.hypot(dy).max(1e-12);
        rx += l.len * dx / d;
        ry += l.len * dy / d;
    }
    let spread = if inlier_len > 0.0 {
        (1.0 - rx.hypot(ry) / inlier_len).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let support = score(lines, v, tol, gap, false) / s.diagonal.max(1e-9);
    let sigmas = significance(lines, v, inlier_len, tol, gap, s.exclude_deg.to_radians());
    let chance_max = (2.0 * (pairs.min(s.iterations).max(2) as f64).ln()).sqrt();
    let mut e = VpEstimate {
        point: v,
        confidence: 0.0,
        support,
        spread,
        significance: sigmas.min(1e6),
        chance_sigma: chance_max,
        inliers: inl.len(),
        usable: lines.len(),
        rms_deg: if inlier_len > 0.0 {
            (sq / inlier_len).sqrt().to_degrees()
        } else {
            0.0
        },
    };
    let [strength, spread, significant] = e.factors();
    e.confidence = (strength * spread * significant).clamp(0.0, 1.0);
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> RobustSettings {
        RobustSettings {
            inlier_deg: 1.0,
            exclude_deg: 3.0,
            min_length: 5.0,
            min_gap: 5.0,
            max_distance: 2000.0,
            centre: [500.0, 400.0],
            diagonal: 1280.0,
            bounds: None,
            iterations: 500,
            pixel: 1.0,
            context: true,
        }
    }

    /// A segment on the ray from `v` at `deg`, from distance `r0` to `r1`.
    fn ray(v: [f64; 2], deg: f64, r0: f64, r1: f64) -> LineSegment {
        let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
        LineSegment {
            a: [v[0] + r0 * c, v[1] + r0 * s],
            b: [v[0] + r1 * c, v[1] + r1 * s],
            width: 2.0,
        }
    }

    #[test]
    fn finds_the_point_of_converging_rays_among_clutter() {
        let v = [530.0, 310.0];
        let mut segs: Vec<_> = (0..24)
            .map(|k| ray(v, 15.0 * k as f64 + 7.0, 60.0 + k as f64 * 5.0, 260.0))
            .collect();
        // Clutter: segments that do not pass near v, and exact horizontals
        // and verticals (excluded).
        for k in 0..12 {
            let x = 40.0 + 70.0 * k as f64;
            segs.push(LineSegment {
                a: [x, 700.0],
                b: [x + 60.0, 640.0 + 4.0 * k as f64],
                width: 2.0,
            });
            segs.push(LineSegment {
                a: [x, 100.0],
                b: [x + 150.0, 100.0],
                width: 2.0,
            });
            segs.push(LineSegment {
                a: [x, 50.0],
                b: [x, 300.0],
                width: 2.0,
            });
        }
        let e = robust_vanishing_point(&segs, &settings()).unwrap();
        // One clutter segment happens to point at v within the tolerance and
        // pulls the least-squares point slightly.
        assert!((e.point[0] - v[0]).hypot(e.point[1] - v[1]) < 0.2, "{e:?}");
        assert!((24..=25).contains(&e.inliers), "{e:?}");
        // 24 of 36 usable segments (the clutter's horizontals/verticals are
        // excluded), surrounding v: a long support (over two diagonals)
        // spread all round, so full confidence.
        assert_eq!(e.usable, 36);
        assert!(e.support > 2.0 && e.spread > 0.8, "{e:?}");
        assert!(e.confidence > 0.99, "{e:?}");
        // With only the clutter, the confidence is low.
        let clutter: Vec<_> = segs[24..].to_vec();
        let c = robust_vanishing_point(&clutter, &settings()).unwrap();
        assert!(c.confidence < 0.3, "{c:?}");
    }

    #[test]
    fn the_significance_tells_a_pencil_from_random_directions() {
        // 400 segments of 15–40 px on a grid, with directions from a fixed
        // generator: the best point of the search gathers some of them by
        // chance, about as many as chance gives the best of its hypotheses
        // (√(2 ln N) standard deviations; here 3.97 against 3.53).
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let clutter: Vec<_> = (0..400)
            .map(|k| {
                let c = [40.0 + 46.0 * (k % 20) as f64, 30.0 + 36.0 * (k / 20) as f64];
                let a = rng.next_f64() * std::f64::consts::PI;
                let l = 15.0 + 25.0 * rng.next_f64();
                let d = [0.5 * l * a.cos(), 0.5 * l * a.sin()];
                LineSegment {
                    a: [c[0] - d[0], c[1] - d[1]],
                    b: [c[0] + d[0], c[1] + d[1]],
                    width: 2.0,
                }
            })
            .collect();
        let s = settings();
        let chance = (2.0 * (s.iterations as f64).ln()).sqrt();
        let e = robust_vanishing_point(&clutter, &s).unwrap();
        assert!(e.significance < 1.25 * chance, "{e:?}");
        // The same clutter with a pencil of 16 rays from all sides: many
        // standard deviations above chance, and a confident estimate.
        let v = [480.0, 420.0];
        let mut segs: Vec<_> = (0..16)
            .map(|k| ray(v, 22.5 * k as f64 + 10.0, 80.0, 260.0))
            .collect();
        segs.extend(clutter);
        let e = robust_vanishing_point(&segs, &s).unwrap();
        assert!((e.point[0] - v[0]).hypot(e.point[1] - v[1]) < 1.0, "{e:?}");
        assert!(e.significance > 3.0 * chance, "{e:?}");
        assert!(e.confidence > 0.9, "{e:?}");
    }

    #[test]
    fn a_point_outside_the_picture_is_found() {
        let v = [500.0, -350.0];
        let segs: Vec<_> = [60.0, 75.0, 85.0, 100.0, 115.0, 130.0]
            .iter()
            .map(|&d| ray(v, d, 400.0, 900.0))
            .collect();
        let e = robust_vanishing_point(&segs, &settings()).unwrap();
        assert!((e.point[0] - v[0]).hypot(e.point[1] - v[1]) < 1e-6, "{e:?}");
        // All six come from one side (70° of directions): a long, exact
        // support but a small spread.
        assert_eq!(e.inliers, 6);
        assert!(e.spread < 0.2 && e.confidence < 0.4, "{e:?}");
        // Inside a picture that excludes V the same pencil is still found
        // (nothing else competes).
        let s = RobustSettings {
            bounds: Some([0.0, 0.0, 1000.0, 800.0]),
            ..settings()
        };
        let e = robust_vanishing_point(&segs, &s).unwrap();
        assert!((e.point[0] - v[0]).hypot(e.point[1] - v[1]) < 1e-6, "{e:?}");
    }

    /// Two pencils of rays, the stronger first: the candidates are the
    /// estimate, then the other pencil's point, and no near copy of either.
    #[test]
    fn candidates_list_distinct_points_best_first() {
        let (a, b) = ([300.0, 200.0], [700.0, 450.0]);
        let mut segs: Vec<LineSegment> = [10.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0]
            .iter()
            .map(|&d| ray(a, d, 40.0, 200.0))
            .collect();
        segs.extend(
            [20.0, 110.0, 200.0, 290.0]
                .iter()
                .map(|&d| ray(b, d, 40.0, 150.0)),
        );
        let s = settings();
        let c = robust_candidates(&segs, &s, 3, 50.0).unwrap();
        assert_eq!(c[0], robust_vanishing_point(&segs, &s).unwrap());
        let near = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < 1.0;
        assert!(near(c[0].point, a), "{:?}", c[0]);
        assert!(c.len() >= 2 && near(c[1].point, b), "{c:?}");
        for (i, x) in c.iter().enumerate() {
            for y in &c[i + 1..] {
                let d = (x.point[0] - y.point[0]).hypot(x.point[1] - y.point[1]);
                assert!(d > 50.0, "{c:?}");
            }
        }
        assert_eq!(robust_candidates(&segs, &s, 1, 50.0).unwrap().len(), 1);
    }

    /// Two pencils of rays: one among horizontal and vertical edges (a
    /// room's), the other a denser fan of longer rays with nothing else
    /// around them (a fold's).
    /// By length the fan wins; weighted by their context the room's rays
    /// do, and the estimate's measures are those of the plain lengths.
    #[test]
    fn the_ranking_prefers_rays_among_horizontals_and_verticals() {
        let (room, fan) = ([300.0, 250.0], [800.0, 450.0]);
        let angles = [30.0, 75.0, 120.0, 165.0, 210.0, 255.0, 300.0, 345.0];
        let mut segs: Vec<LineSegment> =
            angles.iter().map(|&d| ray(room, d, 40.0, 200.0)).collect();
        // A horizontal and a vertical edge beside each of the room's rays.
        let edge = |a: [f64; 2], b: [f64; 2]| LineSegment { a, b, width: 2.0 };
        for &d in &angles {
            let (s, c) = d.to_radians().sin_cos();
            let m = [room[0] + 120.0 * c + 20.0, room[1] + 120.0 * s + 20.0];
            segs.push(edge([m[0] - 40.0, m[1]], [m[0] + 40.0, m[1]]));
            segs.push(edge([m[0], m[1] - 40.0], [m[0], m[1] + 40.0]));
        }
        // The fan: a dozen rays, close together, twice the room's rays'
        // total length.
        segs.extend((0..12).map(|k| ray(fan, 5.0 + 30.0 * k as f64, 40.0, 253.0)));
        let near = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < 1.0;
        let plain = RobustSettings {
            context: false,
            ..settings()
        };
        let by_length = robust_vanishing_point(&segs, &plain).unwrap();
        assert!(near(by_length.point, fan), "{by_length:?}");
        let e = robust_vanishing_point(&segs, &settings()).unwrap();
        assert!(near(e.point, room), "{e:?}");
        // The plain measures at the room's point: the same with and without
        // the context.
        let c = robust_candidates(&segs, &plain, 2, 50.0).unwrap();
        let at_room = c.iter().find(|c| near(c.point, room)).unwrap();
        assert_eq!(at_room.confidence, e.confidence);
        assert_eq!(at_room.support, e.support);
        assert!(
            at_room.support < by_length.support,
            "{at_room:?} {by_length:?}"
        );
    }

    /// A coordinate: mostly in and around a picture, sometimes far away or
    /// not finite.
    fn coordinate() -> impl proptest::strategy::Strategy<Value = f64> {
        proptest::prop_oneof![
            6 => -2000.0f64..3000.0,
            1 => proptest::sample::select(vec![1e12, -1e12, 1e300, -1e300, f64::NAN, f64::INFINITY]),
            1 => 1e11f64..1e13,
        ]
    }

    proptest::proptest! {
        /// Whatever the segments (far outside the picture, degenerate,
        /// duplicated, not finite), the search returns finite points with
        /// confidences in [0, 1], or a failure; never a panic; and the same
        /// input gives the same answer, with the context weight on or off.
        #[test]
        fn any_segments_give_finite_candidates_or_a_failure(
            raw in proptest::collection::vec(
                (coordinate(), coordinate(), coordinate(), coordinate(), proptest::bool::ANY),
                0..60,
            ),
            context in proptest::bool::ANY,
        ) {
            let mut segs: Vec<LineSegment> = Vec::new();
            for &(x0, y0, x1, y1, again) in &raw {
                // Some segments are the previous one again (the same midpoint).
                let g = match segs.last() {
                    Some(&last) if again => last,
                    _ => LineSegment { a: [x0, y0], b: [x1, y1], width: 2.0 },
                };
                segs.push(g);
            }
            let s = RobustSettings { context, ..settings() };
            let first = robust_candidates(&segs, &s, 4, 50.0);
            proptest::prop_assert_eq!(&first, &robust_candidates(&segs, &s, 4, 50.0));
            if let Ok(c) = first {
                proptest::prop_assert!(!c.is_empty() && c.len() <= 4);
                for e in &c {
                    proptest::prop_assert!(e.point.iter().all(|v| v.is_finite()), "{:?}", e);
                    proptest::prop_assert!((0.0..=1.0).contains(&e.confidence), "{:?}", e);
                }
            }
        }
    }

    #[test]
    fn too_few_or_parallel_segments_fail_clearly() {
        let one = [ray([0.0, 0.0], 30.0, 10.0, 100.0)];
        assert_eq!(
            robust_vanishing_point(&one, &settings()),
            Err(VpFailure::TooFewSegments { usable: 1 })
        );
        let horizontals: Vec<_> = (0..5)
            .map(|k| ray([0.0, k as f64 * 10.0], 0.0, 0.0, 50.0))
            .collect();
        assert_eq!(
            robust_vanishing_point(&horizontals, &settings()),
            Err(VpFailure::TooFewSegments { usable: 0 })
        );
        let parallel: Vec<_> = (0..5)
            .map(|k| ray([k as f64 * 30.0, 0.0], 40.0, 0.0, 80.0))
            .collect();
        assert_eq!(
            robust_vanishing_point(&parallel, &settings()),
            Err(VpFailure::NoIntersection)
        );
    }
}
