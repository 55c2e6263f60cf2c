//! The vanishing point of a set of line segments: RANSAC over pairs of
//! segments, then least squares over the inliers.
//!
//! A segment supports a candidate point V when the angle between its
//! direction and the direction from its midpoint to V is below a tolerance.
//! In single-point perspective the orthogonals converge on V while the
//! horizontals and verticals of the picture do not (they meet V only by
//! accident), so segments within `exclude` of horizontal or vertical are left
//! out before anything else. Hypotheses are intersections of two segments
//! drawn with probability proportional to their length by a fixed-seed
//! generator, so the result is the same on every run; the best one (largest
//! inlier length) is refined by minimising Σ Lᵢ² (nᵢ·V − cᵢ)² over its inliers
//! (nᵢ the unit normal of segment i, Lᵢ its length), re-selecting the inliers
//! each time. A segment's direction is known to about one pixel over its
//! length, so a short segment is an inlier within `max(tolerance, 1 px / L)`.
//!
//! Weights: hypotheses are scored by inlier length, so that one long
//! spurious edge (a figure's silhouette) cannot outvote a floor full of tile
//! edges; the refinement weights by the squared length, since short pieces
//! are also biased (near a corner the blurred gradient turns and tilts them
//! towards the other edge), and a dozen of them would otherwise pull V off a
//! long wall edge.

use super::lines::LineSegment;

/// How the estimate was obtained.
#[derive(Clone, Debug, PartialEq)]
pub struct VpEstimate {
    /// The vanishing point, in the segments' coordinates.
    pub point: [f64; 2],
    /// Inlier length over the length of all usable segments, in [0, 1].
    pub confidence: f64,
    /// Number of segments supporting the point.
    pub inliers: usize,
    /// Number of usable segments (long enough, not horizontal or vertical).
    pub usable: usize,
    /// Length-weighted RMS angle between the inliers and the point, in degrees.
    pub rms_deg: f64,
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
    /// Candidates farther than this from `centre` are rejected (V may lie
    /// outside the picture, but not at infinity).
    pub max_distance: f64,
    /// The image centre.
    pub centre: [f64; 2],
    /// Number of RANSAC hypotheses.
    pub iterations: usize,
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
}

fn usable_lines(segs: &[LineSegment], s: &RobustSettings) -> Vec<Line> {
    let ex = s.exclude_deg.to_radians().sin();
    segs.iter()
        .filter_map(|g| {
            let len = g.length();
            let dir = g.dir();
            // |sin| of the angle to the x axis and to the y axis.
            let near_h = dir[1].abs() < ex;
            let near_v = dir[0].abs() < ex;
            (len >= s.min_length && !near_h && !near_v && len.is_finite()).then_some(Line {
                mid: g.mid(),
                dir,
                normal: [-dir[1], dir[0]],
                len,
            })
        })
        .collect()
}

/// Whether `l` supports `v` at base tolerance `tol` (a sine).
fn supports(l: &Line, v: [f64; 2], tol: f64) -> bool {
    sin_to(l, v) < tol.max(1.0 / l.len)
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

fn score(lines: &[Line], v: [f64; 2], tol: f64) -> f64 {
    lines
        .iter()
        .filter(|l| supports(l, v, tol))
        .map(|l| l.len)
        .sum()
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

/// The vanishing point of `segs` (see the module doc).
pub fn robust_vanishing_point(
    segs: &[LineSegment],
    s: &RobustSettings,
) -> Result<VpEstimate, VpFailure> {
    let lines = usable_lines(segs, s);
    if lines.len() < 2 {
        return Err(VpFailure::TooFewSegments {
            usable: lines.len(),
        });
    }
    let tol = s.inlier_deg.to_radians().sin();
    let total: f64 = lines.iter().map(|l| l.len).sum();
    let mut cumulative = Vec::with_capacity(lines.len());
    let mut acc = 0.0;
    for l in &lines {
        acc += l.len;
        cumulative.push(acc);
    }
    let pick = |rng: &mut Rng| {
        let t = rng.next_f64() * acc;
        cumulative.partition_point(|&c| c <= t).min(lines.len() - 1)
    };
    let near = |v: [f64; 2]| {
        v[0].is_finite()
            && v[1].is_finite()
            && (v[0] - s.centre[0]).hypot(v[1] - s.centre[1]) <= s.max_distance
    };
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut best: Option<([f64; 2], f64)> = None;
    let pairs = lines.len() * (lines.len() - 1) / 2;
    let consider = |v: [f64; 2], best: &mut Option<([f64; 2], f64)>| {
        if near(v) {
            let sc = score(&lines, v, tol);
            if best.is_none_or(|(_, b)| sc > b) {
                *best = Some((v, sc));
            }
        }
    };
    if pairs <= s.iterations {
        for i in 0..lines.len() {
            for j in i + 1..lines.len() {
                if let Some(v) = intersect(&lines[i], &lines[j]) {
                    consider(v, &mut best);
                }
            }
        }
    } else {
        for _ in 0..s.iterations {
            let (i, j) = (pick(&mut rng), pick(&mut rng));
            if i == j {
                continue;
            }
            if let Some(v) = intersect(&lines[i], &lines[j]) {
                consider(v, &mut best);
            }
        }
    }
    let Some((mut v, _)) = best else {
        return Err(VpFailure::NoIntersection);
    };
    // Refine: least squares over the inliers, re-selected each round.
    for _ in 0..10 {
        let inl: Vec<&Line> = lines.iter().filter(|l| supports(l, v, tol)).collect();
        match least_squares(&inl) {
            Some(nv) if near(nv) => {
                let moved = (nv[0] - v[0]).hypot(nv[1] - v[1]);
                v = nv;
                if moved < 1e-6 * s.max_distance {
                    break;
                }
            }
            _ => break,
        }
    }
    let inl: Vec<&Line> = lines.iter().filter(|l| supports(l, v, tol)).collect();
    let inlier_len: f64 = inl.iter().map(|l| l.len).sum();
    let sq: f64 = inl
        .iter()
        .map(|l| l.len * sin_to(l, v).asin().powi(2))
        .sum();
    Ok(VpEstimate {
        point: v,
        confidence: (inlier_len / total).clamp(0.0, 1.0),
        inliers: inl.len(),
        usable: lines.len(),
        rms_deg: if inlier_len > 0.0 {
            (sq / inlier_len).sqrt().to_degrees()
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> RobustSettings {
        RobustSettings {
            inlier_deg: 1.0,
            exclude_deg: 3.0,
            min_length: 5.0,
            max_distance: 2000.0,
            centre: [500.0, 400.0],
            iterations: 500,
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
        // excluded); the confidence is their share of the length.
        assert_eq!(e.usable, 36);
        assert!(e.confidence > 0.7 && e.confidence < 1.0, "{e:?}");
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
        assert_eq!(e.confidence, 1.0);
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
