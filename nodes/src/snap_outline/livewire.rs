//! The livewire (intelligent scissors) core of Mortensen & Barrett (1995):
//! the least-cost 8-connected pixel path between two points through an
//! edge-cost map, inside a corridor around the straight segment joining them.
//!
//! The cost of a step `p → q` is `len(p, q) · (w_Z f_Z(q) + w_G f_G(q)) +
//! w_D f_D(p, q)` with the paper's weights (0.43, 0.43, 0.14):
//! `f_G = 1 − min(G / G_ref, 1)` from the gradient magnitude `G` of the
//! Gaussian-smoothed lightness (`G_ref` its 95th percentile inside the
//! corridor, so the cost adapts to the local contrast); `f_Z = 0` on zero
//! crossings of the Laplacian (the edge's centre line), 1 elsewhere; `f_D`
//! penalises steps that cut across the local edge direction (the sum of the
//! angles between the step and the edge tangents at both ends, over π·3/2).
//!
//! Everything is computed on the corridor's bounding box only, so a path on a
//! 20 MP painting costs what its corridor costs, not what the image does;
//! the editor calls [`livewire`] on every mouse move. Dijkstra pops ties in
//! pixel order, so paths are deterministic.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::filter::gaussian_blur;
use crate::raster::Raster;

const W_Z: f32 = 0.43;
const W_G: f32 = 0.43;
const W_D: f32 = 0.14;
const NEIGHBOURS: [(i32, i32); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

/// Edge features of a rectangle of the image: gradient of the smoothed
/// lightness and the Laplacian's zero crossings.
pub struct EdgeFeatures {
    /// Left column of the rectangle in the image.
    pub x0: i64,
    /// Top row of the rectangle in the image.
    pub y0: i64,
    /// Width of the rectangle.
    pub w: usize,
    /// Height of the rectangle.
    pub h: usize,
    /// Gradient `(gx, gy)` of the smoothed image at each pixel.
    pub grad: Vec<[f32; 2]>,
    /// Whether each pixel lies on a zero crossing of the Laplacian.
    pub zero: Vec<bool>,
}

impl EdgeFeatures {
    /// Features of the rectangle `[x0, x0+w) × [y0, y0+h)` of `gray` (which
    /// may stick out of the image: borders are replicated), smoothing with
    /// a Gaussian of `sigma` px.
    pub fn compute(gray: &Raster<f32>, x0: i64, y0: i64, w: usize, h: usize, sigma: f64) -> Self {
        let (gw, gh) = gray.size();
        let m = (3.0 * sigma).ceil() as i64 + 2;
        let (pw, ph) = (w + 2 * m as usize, h + 2 * m as usize);
        let patch = Raster::from_fn(pw, ph, |x, y| {
            let gx = (x0 - m + x as i64).clamp(0, gw as i64 - 1) as usize;
            let gy = (y0 - m + y as i64).clamp(0, gh as i64 - 1) as usize;
            [*gray.at(gx, gy)]
        });
        let s = gaussian_blur(&patch, sigma);
        let at = |x: usize, y: usize| s.at(x, y)[0];
        let mut grad = Vec::with_capacity(w * h);
        let mut lap = Vec::with_capacity((w + 2) * (h + 2));
        for y in 0..h + 2 {
            for x in 0..w + 2 {
                let (px, py) = (x + m as usize - 1, y + m as usize - 1);
                lap.push(
                    at(px + 1, py) + at(px - 1, py) + at(px, py + 1) + at(px, py - 1)
                        - 4.0 * at(px, py),
                );
            }
        }
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x + m as usize, y + m as usize);
                grad.push([
                    0.5 * (at(px + 1, py) - at(px - 1, py)),
                    0.5 * (at(px, py + 1) - at(px, py - 1)),
                ]);
            }
        }
        let lw = w + 2;
        let mut zero = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                let c = lap[(y + 1) * lw + x + 1];
                zero[y * w + x] = [(1, 0), (0, 1), (2, 1), (1, 2)].iter().any(|&(dx, dy)| {
                    let n = lap[(y + dy) * lw + x + dx];
                    (c > 0.0) != (n > 0.0) && c.abs() <= n.abs()
                });
            }
        }
        Self {
            x0,
            y0,
            w,
            h,
            grad,
            zero,
        }
    }

    /// Gradient magnitude at local index `i`.
    pub fn magnitude(&self, i: usize) -> f32 {
        let [gx, gy] = self.grad[i];
        (gx * gx + gy * gy).sqrt()
    }
}

/// Squared distance from `p` to the segment `a`–`b`.
fn dist2_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (a[0] + t * dx - p[0], a[1] + t * dy - p[1]);
    ex * ex + ey * ey
}

/// The least-cost 8-connected path of pixels from `from` to `to` (both
/// included) through the edge cost of `gray`, restricted to pixels whose
/// centres lie within `corridor` px of the segment joining the two pixels'
/// centres; `sigma` px smooths before the gradient. Pixels are `(x, y)`,
/// clamped into the image.
pub fn livewire(
    gray: &Raster<f32>,
    from: [usize; 2],
    to: [usize; 2],
    corridor: f64,
    sigma: f64,
) -> Vec<[usize; 2]> {
    livewire_refined(gray, from, to, corridor, sigma).0
}

/// Like [`livewire`], also giving each path pixel's edge position to
/// sub-pixel precision (continuous coordinates, pixel centres at `+0.5`):
/// the peak of a parabola through the gradient magnitude at the pixel and
/// its two neighbours across the edge.
pub fn livewire_refined(
    gray: &Raster<f32>,
    from: [usize; 2],
    to: [usize; 2],
    corridor: f64,
    sigma: f64,
) -> (Vec<[usize; 2]>, Vec<[f64; 2]>) {
    let (gw, gh) = gray.size();
    if gw == 0 || gh == 0 {
        return (Vec::new(), Vec::new());
    }
    let clamp = |p: [usize; 2]| [p[0].min(gw - 1), p[1].min(gh - 1)];
    let (from, to) = (clamp(from), clamp(to));
    let centre = |p: [usize; 2]| [p[0] as f64 + 0.5, p[1] as f64 + 0.5];
    if from == to {
        return (vec![from], vec![centre(from)]);
    }
    let c = corridor.max(1.5);
    let ci = c.ceil() as i64;
    let x0 = (from[0].min(to[0]) as i64 - ci).max(0);
    let y0 = (from[1].min(to[1]) as i64 - ci).max(0);
    let x1 = (from[0].max(to[0]) as i64 + ci).min(gw as i64 - 1);
    let y1 = (from[1].max(to[1]) as i64 + ci).min(gh as i64 - 1);
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let f = EdgeFeatures::compute(gray, x0, y0, w, h, sigma);
    let a = [from[0] as f64, from[1] as f64];
    let b = [to[0] as f64, to[1] as f64];
    let inside: Vec<bool> = (0..w * h)
        .map(|i| {
            let p = [(x0 + (i % w) as i64) as f64, (y0 + (i / w) as i64) as f64];
            dist2_to_segment(p, a, b) <= c * c
        })
        .collect();
    // Local contrast reference: the 95th percentile of G in the corridor.
    let mut mags: Vec<f32> = (0..w * h)
        .filter(|&i| inside[i])
        .map(|i| f.magnitude(i))
        .collect();
    let g_ref = if mags.is_empty() {
        0.0
    } else {
        let k = (mags.len() - 1) * 95 / 100;
        *mags.select_nth_unstable_by(k, f32::total_cmp).1
    };
    drop(mags);
    let g_ref = g_ref.max(1e-6);
    let node_cost: Vec<f32> = (0..w * h)
        .map(|i| {
            let fg = 1.0 - (f.magnitude(i) / g_ref).min(1.0);
            let fz = if f.zero[i] { 0.0 } else { 1.0 };
            W_Z * fz + W_G * fg
        })
        .collect();
    // Unit edge tangents (the gradient turned by 90°), zero where flat.
    let tangent: Vec<[f32; 2]> = (0..w * h)
        .map(|i| {
            let [gx, gy] = f.grad[i];
            let m = f.magnitude(i);
            if m > 1e-4 * g_ref {
                [gy / m, -gx / m]
            } else {
                [0.0, 0.0]
            }
        })
        .collect();
    let idx = |p: [usize; 2]| (p[1] - y0 as usize) * w + (p[0] - x0 as usize);
    let (src, dst) = (idx(from), idx(to));
    let mut dist = vec![f32::INFINITY; w * h];
    let mut prev = vec![u32::MAX; w * h];
    let mut done = vec![false; w * h];
    let mut heap = BinaryHeap::new();
    dist[src] = 0.0;
    heap.push(Reverse((0f32.to_bits(), src as u32)));
    while let Some(Reverse((d, i))) = heap.pop() {
        let i = i as usize;
        if done[i] {
            continue;
        }
        done[i] = true;
        if i == dst {
            break;
        }
        let d = f32::from_bits(d);
        let (px, py) = ((i % w) as i32, (i / w) as i32);
        let tp = tangent[i];
        for &(dx, dy) in &NEIGHBOURS {
            let (qx, qy) = (px + dx, py + dy);
            if qx < 0 || qy < 0 || qx >= w as i32 || qy >= h as i32 {
                continue;
            }
            let j = qy as usize * w + qx as usize;
            if !inside[j] || done[j] {
                continue;
            }
            let len = if dx != 0 && dy != 0 {
                std::f32::consts::SQRT_2
            } else {
                1.0
            };
            let tq = tangent[j];
            // f_D: the step L (oriented along the tangent at p) against both tangents.
            let (lx, ly) = (dx as f32 / len, dy as f32 / len);
            let s = if tp[0] * lx + tp[1] * ly >= 0.0 {
                1.0
            } else {
                -1.0
            };
            let dp = (tp[0] * lx + tp[1] * ly) * s;
            let dq = (tq[0] * lx + tq[1] * ly) * s;
            let fd = if tp == [0.0, 0.0] || tq == [0.0, 0.0] {
                1.0
            } else {
                (dp.clamp(-1.0, 1.0).acos() + dq.clamp(-1.0, 1.0).acos())
                    / (1.5 * std::f32::consts::PI)
            };
            let nd = d + len * node_cost[j] + W_D * fd;
            if nd < dist[j] {
                dist[j] = nd;
                prev[j] = i as u32;
                heap.push(Reverse((nd.to_bits(), j as u32)));
            }
        }
    }
    let mut local = Vec::new();
    let mut i = dst;
    if prev[i] == u32::MAX {
        // Unreachable cannot happen inside a convex corridor; fall back to the ends.
        return (vec![from, to], vec![centre(from), centre(to)]);
    }
    loop {
        local.push(i);
        if i == src {
            break;
        }
        i = prev[i] as usize;
    }
    local.reverse();
    let path: Vec<[usize; 2]> = local
        .iter()
        .map(|&i| [x0 as usize + i % w, y0 as usize + i / w])
        .collect();
    let points = local
        .iter()
        .enumerate()
        .map(|(k, &i)| {
            let c = centre(path[k]);
            let off = subpixel_offset(&f, i);
            [c[0] + off[0], c[1] + off[1]]
        })
        .collect();
    (path, points)
}

/// Offset from pixel `i`'s centre to the gradient-magnitude peak across the
/// edge (at most half a step), from a parabola through three samples along
/// the gradient direction rounded to one of the 8 neighbours.
fn subpixel_offset(f: &EdgeFeatures, i: usize) -> [f64; 2] {
    let (x, y) = ((i % f.w) as i64, (i / f.w) as i64);
    let [gx, gy] = f.grad[i];
    let m = (gx * gx + gy * gy).sqrt();
    if m <= 0.0 {
        return [0.0, 0.0];
    }
    let a = f64::from(gy).atan2(f64::from(gx));
    let k = (a / std::f64::consts::FRAC_PI_4).round() as i64;
    let (dx, dy) = NEIGHBOURS[k.rem_euclid(8) as usize];
    let (dx, dy) = (i64::from(dx), i64::from(dy));
    let sample = |x: i64, y: i64| {
        (x >= 0 && y >= 0 && x < f.w as i64 && y < f.h as i64)
            .then(|| f64::from(f.magnitude(y as usize * f.w + x as usize)))
    };
    let (Some(gm), Some(gp)) = (sample(x - dx, y - dy), sample(x + dx, y + dy)) else {
        return [0.0, 0.0];
    };
    let g0 = f64::from(m);
    let den = gm - 2.0 * g0 + gp;
    let t = if den < 0.0 {
        (0.5 * (gm - gp) / den).clamp(-0.5, 0.5)
    } else if gp > gm {
        0.5
    } else if gm > gp {
        -0.5
    } else {
        0.0
    };
    [t * dx as f64, t * dy as f64]
}

/// The pixel within `radius` px of `p` with the strongest smoothed gradient
/// (ties to the nearest), where a vertex placed by hand near an edge belongs.
pub fn snap_point(gray: &Raster<f32>, p: [f64; 2], radius: f64, sigma: f64) -> [usize; 2] {
    let (gw, gh) = gray.size();
    let cx = (p[0].floor() as i64).clamp(0, gw as i64 - 1);
    let cy = (p[1].floor() as i64).clamp(0, gh as i64 - 1);
    let r = radius.max(0.0);
    let ri = r.ceil() as i64;
    let (x0, y0) = ((cx - ri).max(0), (cy - ri).max(0));
    let (x1, y1) = ((cx + ri).min(gw as i64 - 1), (cy + ri).min(gh as i64 - 1));
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let f = EdgeFeatures::compute(gray, x0, y0, w, h, sigma);
    let mut best = (f32::NEG_INFINITY, f64::INFINITY, [cx as usize, cy as usize]);
    for y in 0..h {
        for x in 0..w {
            let (ix, iy) = (x0 + x as i64, y0 + y as i64);
            let d2 = ((ix - cx).pow(2) + (iy - cy).pow(2)) as f64;
            if d2 > r * r {
                continue;
            }
            let g = f.magnitude(y * w + x);
            if g > best.0 || (g == best.0 && d2 < best.1) {
                best = (g, d2, [ix as usize, iy as usize]);
            }
        }
    }
    best.2
}
