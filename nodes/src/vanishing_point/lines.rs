//! A line-segment detector in the manner of LSD (von Gioi et al., 2010):
//! pixels whose gradient is strong are grown, strongest first, into regions
//! of nearly equal gradient orientation ("line-support regions"); each region
//! that is long, thin and dense enough becomes a segment along its principal
//! axis.
//!
//! What is left out of LSD: the a-contrario validation (NFA) and the
//! rectangle-improvement loop. In their place a region must be at least
//! `min_length` long, at least [`MIN_ASPECT`] times longer than wide, and fill
//! at least [`MIN_DENSITY`] of its rectangle; curved edges (arches, folds)
//! fail the last two. The vanishing-point estimate downstream is robust to
//! the few spurious segments this lets through.
//!
//! Coordinates are continuous image coordinates with the pixel `(i, j)`
//! covering `[i, i+1) × [j, j+1)` (its centre is `(i + ½, j + ½)`), so that
//! scaling a point by a factor maps pixels onto pixels at any resolution.

use rayon::prelude::*;

use crate::raster::Raster;

/// A detected straight segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineSegment {
    /// One end, in continuous pixel coordinates.
    pub a: [f64; 2],
    /// The other end.
    pub b: [f64; 2],
    /// Width of the supporting region, in pixels.
    pub width: f64,
}

impl LineSegment {
    /// Euclidean length.
    pub fn length(&self) -> f64 {
        (self.b[0] - self.a[0]).hypot(self.b[1] - self.a[1])
    }

    /// The midpoint.
    pub fn mid(&self) -> [f64; 2] {
        [(self.a[0] + self.b[0]) / 2.0, (self.a[1] + self.b[1]) / 2.0]
    }

    /// The unit direction from `a` to `b` (zero for a degenerate segment).
    pub fn dir(&self) -> [f64; 2] {
        let l = self.length();
        if l > 0.0 {
            [(self.b[0] - self.a[0]) / l, (self.b[1] - self.a[1]) / l]
        } else {
            [0.0, 0.0]
        }
    }

    /// The segment with both ends multiplied by `s`.
    pub fn scaled(&self, s: f64) -> Self {
        Self {
            a: [self.a[0] * s, self.a[1] * s],
            b: [self.b[0] * s, self.b[1] * s],
            width: self.width * s,
        }
    }
}

/// Orientation tolerance of region growing (LSD's τ = 22.5°).
pub const ANGLE_TOLERANCE: f32 = std::f32::consts::PI / 8.0;
/// Least length / width of an accepted region.
pub const MIN_ASPECT: f64 = 4.0;
/// σ of the blur before the gradient, in pixels.
pub const BLUR_SIGMA: f32 = 0.8;
/// Least fraction of its rectangle a region must fill.
pub const MIN_DENSITY: f64 = 0.6;
/// The gradient threshold adapts to the image: the median gradient
/// magnitude (texture and noise), clamped to
/// [[`MIN_GRADIENT`], [`MAX_GRADIENT`]]. Clean renderings with faint
/// edges (tiles of a few percent) get the low end; paintings, whose brush
/// texture and JPEG noise put the median far higher, get LSD's bound q / sin τ
/// for a quantisation error q of 2 levels in 255.
pub const MAX_GRADIENT: f32 = 2.0 / 255.0 / 0.382_683_43;
/// The lowest gradient threshold (a quarter of LSD's bound).
pub const MIN_GRADIENT: f32 = 0.5 / 255.0 / 0.382_683_43;

/// Detects straight segments in `gray` (values nominally in [0, 1]).
/// Segments shorter than `min_length` pixels are dropped. Deterministic:
/// the gradient is computed in parallel per pixel, the growing is sequential.
pub fn detect_segments(gray: &Raster<f32>, min_length: f64) -> Vec<LineSegment> {
    let (w, h) = gray.size();
    if w < 3 || h < 3 {
        return Vec::new();
    }
    let gray = &gaussian_blur(gray);
    // Gradient on 2×2 blocks, as in LSD: the value at (x, y) belongs to the
    // point (x + 1, y + 1) between four pixel centres.
    let (gw, gh) = (w - 1, h - 1);
    let mut mag = vec![0f32; gw * gh];
    let mut ang = vec![0f32; gw * gh];
    mag.par_chunks_mut(gw)
        .zip(ang.par_chunks_mut(gw))
        .enumerate()
        .for_each(|(y, (mrow, arow))| {
            let r0 = gray.row(y);
            let r1 = gray.row(y + 1);
            for x in 0..gw {
                let (a, b, c, d) = (r0[x], r0[x + 1], r1[x], r1[x + 1]);
                let gx = (b + d - a - c) * 0.5;
                let gy = (c + d - a - b) * 0.5;
                let m = (gx * gx + gy * gy).sqrt();
                if m.is_finite() {
                    mrow[x] = m;
                    arow[x] = gy.atan2(gx);
                }
            }
        });
    let threshold = median_of_sample(&mag).clamp(MIN_GRADIENT, MAX_GRADIENT);
    mag.par_iter_mut().for_each(|m| {
        if *m <= threshold {
            *m = 0.0;
        }
    });
    let order = pseudo_sorted(&mag);
    let mut used = vec![false; gw * gh];
    for (i, &m) in mag.iter().enumerate() {
        if m == 0.0 {
            used[i] = true;
        }
    }
    let mut out = Vec::new();
    let mut region: Vec<u32> = Vec::new();
    for seed in order {
        if used[seed as usize] {
            continue;
        }
        grow(seed, gw, gh, &ang, &mut used, &mut region);
        if (region.len() as f64) < min_length * 0.5 {
            continue;
        }
        if let Some(seg) = fit_rectangle(&region, gw, &mag)
            && seg.length() >= min_length
        {
            out.push(seg);
        }
    }
    out
}

/// The median of every 7th value (enough for a threshold, and cheap).
fn median_of_sample(v: &[f32]) -> f32 {
    let mut s: Vec<f32> = v.iter().step_by(7).copied().collect();
    if s.is_empty() {
        return 0.0;
    }
    let mid = s.len() / 2;
    *s.select_nth_unstable_by(mid, f32::total_cmp).1
}

/// Separable Gaussian blur with σ = [`BLUR_SIGMA`] (LSD's anti-aliasing
/// before the gradient), borders replicated; non-finite pixels count as 0.
fn gaussian_blur(src: &Raster<f32>) -> Raster<f32> {
    const R: usize = 2;
    let k: Vec<f32> = {
        let raw: Vec<f32> = (0..=2 * R)
            .map(|i| {
                let d = i as f32 - R as f32;
                (-d * d / (2.0 * BLUR_SIGMA * BLUR_SIGMA)).exp()
            })
            .collect();
        let sum: f32 = raw.iter().sum();
        raw.iter().map(|v| v / sum).collect()
    };
    let (w, h) = src.size();
    let clean = |v: f32| if v.is_finite() { v } else { 0.0 };
    let mut tmp = Raster::filled(w, h, 0f32);
    tmp.par_rows_mut().for_each(|(y, row)| {
        let s = src.row(y);
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let xx = (x + i).saturating_sub(R).min(w - 1);
                acc += kv * clean(s[xx]);
            }
            *o = acc;
        }
    });
    let mut out = Raster::filled(w, h, 0f32);
    out.par_rows_mut().for_each(|(y, row)| {
        for (i, kv) in k.iter().enumerate() {
            let yy = (y + i).saturating_sub(R).min(h - 1);
            for (o, v) in row.iter_mut().zip(tmp.row(yy)) {
                *o += kv * v;
            }
        }
    });
    out
}

/// Pixel indices with a nonzero magnitude, strongest first, by bucket sort
/// into 1024 bins (LSD's pseudo-ordering); ties keep raster order.
fn pseudo_sorted(mag: &[f32]) -> Vec<u32> {
    const BINS: usize = 1024;
    let max = mag.iter().copied().fold(0f32, f32::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let bin = |m: f32| (((m / max) * (BINS - 1) as f32) as usize).min(BINS - 1);
    let mut counts = vec![0usize; BINS];
    for &m in mag.iter().filter(|&&m| m > 0.0) {
        counts[bin(m)] += 1;
    }
    // Descending: bin BINS-1 first.
    let mut start = vec![0usize; BINS];
    let mut acc = 0;
    for b in (0..BINS).rev() {
        start[b] = acc;
        acc += counts[b];
    }
    let mut out = vec![0u32; acc];
    for (i, &m) in mag.iter().enumerate() {
        if m > 0.0 {
            let b = bin(m);
            out[start[b]] = i as u32;
            start[b] += 1;
        }
    }
    out
}

/// Grows the region of `seed` over 8-neighbours whose orientation is within
/// [`ANGLE_TOLERANCE`] of the region's running mean orientation.
fn grow(seed: u32, w: usize, h: usize, ang: &[f32], used: &mut [bool], region: &mut Vec<u32>) {
    region.clear();
    region.push(seed);
    used[seed as usize] = true;
    let a0 = ang[seed as usize];
    let (mut sx, mut sy) = (a0.cos(), a0.sin());
    let mut mean = a0;
    let mut k = 0;
    while k < region.len() {
        let p = region[k] as usize;
        k += 1;
        let (px, py) = ((p % w) as isize, (p / w) as isize);
        for dy in -1..=1isize {
            for dx in -1..=1isize {
                let (qx, qy) = (px + dx, py + dy);
                if qx < 0 || qy < 0 || qx >= w as isize || qy >= h as isize {
                    continue;
                }
                let q = qy as usize * w + qx as usize;
                if used[q] {
                    continue;
                }
                let mut d = (ang[q] - mean).abs();
                if d > std::f32::consts::PI {
                    d = 2.0 * std::f32::consts::PI - d;
                }
                if d <= ANGLE_TOLERANCE {
                    used[q] = true;
                    region.push(q as u32);
                    sx += ang[q].cos();
                    sy += ang[q].sin();
                    mean = sy.atan2(sx);
                }
            }
        }
    }
}

/// Weighted centroid and unit principal axis of `(x, y, weight)` points.
fn principal_axis(pts: &[(f64, f64, f64)]) -> Option<(f64, f64, f64, f64)> {
    let (mut sw, mut cx, mut cy) = (0f64, 0f64, 0f64);
    for &(x, y, m) in pts {
        sw += m;
        cx += m * x;
        cy += m * y;
    }
    if sw.is_nan() || sw <= 0.0 {
        return None;
    }
    cx /= sw;
    cy /= sw;
    let (mut ixx, mut iyy, mut ixy) = (0f64, 0f64, 0f64);
    for &(x, y, m) in pts {
        let (dx, dy) = (x - cx, y - cy);
        ixx += m * dx * dx;
        iyy += m * dy * dy;
        ixy += m * dx * dy;
    }
    // The eigenvector of the larger eigenvalue.
    let theta = 0.5 * (2.0 * ixy).atan2(ixx - iyy);
    Some((cx, cy, theta.cos(), theta.sin()))
}

/// The segment along the principal axis of a region (weights: gradient
/// magnitude), or `None` when the region is too wide or too sparse.
fn fit_rectangle(region: &[u32], w: usize, mag: &[f32]) -> Option<LineSegment> {
    // Points: the gradient at block (x, y) sits at (x + 1, y + 1).
    let pts: Vec<(f64, f64, f64)> = region
        .iter()
        .map(|&p| {
            let p = p as usize;
            (
                (p % w) as f64 + 1.0,
                (p / w) as f64 + 1.0,
                f64::from(mag[p]),
            )
        })
        .collect();
    let (cx, cy, ux, uy) = principal_axis(&pts)?;
    // Across the axis, the central 90 % of the gradient mass is the line;
    // the tails are texture the growing leaked into (or the start of the
    // other edge at a corner), and are dropped before the axis is refitted.
    let mut across: Vec<(f64, f64)> = pts
        .iter()
        .map(|&(x, y, m)| (-(x - cx) * uy + (y - cy) * ux, m))
        .collect();
    let sw: f64 = across.iter().map(|a| a.1).sum();
    across.sort_by(|a, b| a.0.total_cmp(&b.0));
    let quantile = |q: f64| {
        let mut acc = 0.0;
        for &(t, m) in &across {
            acc += m;
            if acc >= q * sw {
                return t;
            }
        }
        across.last().map_or(0.0, |a| a.0)
    };
    let (t0, t1) = (quantile(0.05) - 1e-9, quantile(0.95) + 1e-9);
    let core: Vec<(f64, f64, f64)> = pts
        .iter()
        .copied()
        .filter(|&(x, y, _)| {
            let t = -(x - cx) * uy + (y - cy) * ux;
            t >= t0 && t <= t1
        })
        .collect();
    let (cx, cy, ux, uy) = principal_axis(&core)?;
    // The direction from the middle 70 % of the length only: the ends are
    // where a region reaches into a corner and leans towards the other edge.
    let along = |&(x, y, _): &(f64, f64, f64)| (x - cx) * ux + (y - cy) * uy;
    let (a0, a1) = core
        .iter()
        .map(along)
        .fold((f64::MAX, f64::MIN), |(lo, hi), l| (lo.min(l), hi.max(l)));
    let (m0, m1) = (a0 + 0.15 * (a1 - a0), a1 - 0.15 * (a1 - a0));
    let middle: Vec<(f64, f64, f64)> = core
        .iter()
        .copied()
        .filter(|p| (m0..=m1).contains(&along(p)))
        .collect();
    let (cx, cy, ux, uy) = principal_axis(&middle).unwrap_or((cx, cy, ux, uy));
    let (mut lmin, mut lmax, mut wmin, mut wmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y, _) in &core {
        let (dx, dy) = (x - cx, y - cy);
        let l = dx * ux + dy * uy;
        let t = -dx * uy + dy * ux;
        lmin = lmin.min(l);
        lmax = lmax.max(l);
        wmin = wmin.min(t);
        wmax = wmax.max(t);
    }
    let length = lmax - lmin + 1.0;
    let width = wmax - wmin + 1.0;
    // Density over the area between the extreme pixel centres across (at
    // least one pixel wide): a thin, ragged edge of a faint line (one or
    // two pixels across) is not penalised for the half pixel each side.
    let density = core.len() as f64 / (length * (width - 1.0).max(1.0));
    if length < MIN_ASPECT * width || density < MIN_DENSITY {
        return None;
    }
    // The ends are the extreme pixel centres along the axis, widened by
    // half a pixel so a segment covers its pixels.
    let (l0, l1) = (lmin - 0.5, lmax + 0.5);
    Some(LineSegment {
        a: [cx + l0 * ux, cy + l0 * uy],
        b: [cx + l1 * ux, cy + l1 * uy],
        width,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dark image with a bright anti-aliased band from `p` to `q`.
    fn draw_line(w: usize, h: usize, p: [f64; 2], q: [f64; 2], half_width: f64) -> Raster<f32> {
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let len = dx.hypot(dy);
        Raster::from_fn(w, h, |x, y| {
            let (cx, cy) = (x as f64 + 0.5 - p[0], y as f64 + 0.5 - p[1]);
            let t = (cx * dx + cy * dy) / len;
            let d = (cx * dy - cy * dx).abs() / len;
            if t < 0.0 || t > len {
                0.1
            } else {
                (0.1 + 0.8 * (half_width + 0.5 - d).clamp(0.0, 1.0)) as f32
            }
        })
    }

    fn dist_to_line(pt: [f64; 2], p: [f64; 2], q: [f64; 2]) -> f64 {
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        ((pt[0] - p[0]) * dy - (pt[1] - p[1]) * dx).abs() / dx.hypot(dy)
    }

    #[test]
    fn a_drawn_line_gives_segments_on_its_edges() {
        let (p, q) = ([20.0, 30.0], [180.0, 110.0]);
        let img = draw_line(200, 150, p, q, 3.0);
        let segs = detect_segments(&img, 20.0);
        // The band has two edges of opposite contrast: two segments, parallel
        // to the band, each about 3 px from its axis and as long as it.
        assert_eq!(segs.len(), 2, "{segs:?}");
        let len = (q[0] - p[0]).hypot(q[1] - p[1]);
        for s in &segs {
            let d = s.dir();
            let cross = (d[0] * (q[1] - p[1]) - d[1] * (q[0] - p[0])).abs() / len;
            assert!(cross < 0.01, "direction off by {cross} rad");
            for e in [s.a, s.b] {
                let off = dist_to_line(e, p, q);
                assert!((off - 3.5).abs() < 1.0, "edge {off} px from the axis");
            }
            assert!((s.length() - len).abs() < 6.0, "{} vs {len}", s.length());
        }
    }

    #[test]
    fn a_circle_gives_only_short_chords() {
        // Region growing follows the outline for at most the arc over which
        // the orientation turns by 2τ (45°): at r = 70 px a chord of at most
        // 2 r sin 22.5° = 54 px, plus the blur's spread. The segment lies
        // between the arc and its chord, so its ends are within the arc's
        // sagitta r (1 − cos 22.5°) = 5.3 px of the circle.
        let img = Raster::from_fn(200, 200, |x, y| {
            let r = (x as f32 + 0.5 - 100.0).hypot(y as f32 + 0.5 - 100.0);
            if r < 70.0 { 0.9 } else { 0.1 }
        });
        let segs = detect_segments(&img, 20.0);
        let chord = 2.0 * 70.0 * (std::f64::consts::PI / 8.0).sin();
        let sagitta = 70.0 * (1.0 - (std::f64::consts::PI / 8.0).cos());
        for s in &segs {
            assert!(s.length() < chord + 4.0, "{s:?}");
            for e in [s.a, s.b] {
                let r = (e[0] - 100.0).hypot(e[1] - 100.0);
                assert!((r - 70.0).abs() < sagitta, "end {e:?} {r} from the centre");
            }
        }
    }

    #[test]
    fn flat_and_tiny_images_give_nothing() {
        assert!(detect_segments(&Raster::filled(50, 50, 0.5), 5.0).is_empty());
        assert!(detect_segments(&Raster::filled(2, 2, 0.5), 1.0).is_empty());
        let nan = Raster::from_fn(30, 30, |x, _| if x < 15 { f32::NAN } else { 0.5 });
        // Non-finite pixels count as 0: the step to 0.5 is an edge, and
        // every coordinate stays finite.
        let segs = detect_segments(&nan, 5.0);
        assert!(!segs.is_empty());
        assert!(
            segs.iter()
                .all(|s| s.a.iter().chain(&s.b).all(|c| c.is_finite()))
        );
    }
}
