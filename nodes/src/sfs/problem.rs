//! One segment's problem at one pyramid level: its crop, its brightness and
//! Z_rough, and the pixel sets of the constraints (Eqs. 13–14, SBC, MBC).
//!
//! **Crop.** The segment's bounding box grown by a margin of `2^(levels−1)`
//! pixels (clipped to the image), so that at every level each pixel of the
//! domain D has all its in-image 4-neighbours inside the crop. The sides of
//! the crop that lie on the image border are remembered: a pixel there has no
//! neighbour beyond it.
//!
//! **Pixel sets** (rows run down, normals in the paper's frame):
//! * outside D: `N = (0, 0, 1)`, fixed (Eq. 13);
//! * the outline O: pixels of D with a 4-neighbour outside D. Those with a
//!   neighbour outside D *inside the image* are silhouette pixels and get the
//!   silhouette boundary condition `N = (±o, 0)`, `o` the outward direction
//!   (the negated gradient of the mask blurred with σ = 1.5 px, 6 px where
//!   that vanishes; `+` convex, `−` concave). Outline pixels that are only
//!   cut by the image border are not silhouette and stay free, as do the
//!   rare pixels whose outward direction is undefined;
//! * white pixels, `Y ≥ white_threshold` and not on O: `N = L` (Eq. 14);
//! * morphological marks: a user point picks a white region (a 4-connected
//!   component of `Y ≥ white_threshold` in D); the pixels of D around it
//!   (4-adjacent, not white, not silhouette) get `N` tilted from `L` by
//!   `acos(Y)` away from the region for a maximum, towards it for a minimum,
//!   in the plane of `L` and the region's outward direction; `n_z ≥ 0`;
//! * attached shadow, `Y ≤` [`SHADOW`]: the data term is one-sided
//!   (`max(0, N·L)²`), since `N·L = 0` there would be wrong by up to the
//!   light's angle;
//! * everything else in D is free.

use super::split::Split;
use crate::inflate::edt;
use crate::raster::Raster;

/// Brightness at or below which a pixel is in attached shadow.
pub const SHADOW: f32 = 1e-4;

/// A morphological mark: the white region holding a point is a local
/// maximum (`true`) or minimum (`false`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mark {
    /// Point in the level's crop pixels.
    pub x: f64,
    /// Point in the level's crop pixels.
    pub y: f64,
    /// Local maximum (else minimum).
    pub max: bool,
}

/// The raw data of one level of one segment.
#[derive(Clone, Debug)]
pub struct LevelData {
    /// Crop width.
    pub w: usize,
    /// Crop height.
    pub h: usize,
    /// Row-major: pixel in D.
    pub in_d: Vec<bool>,
    /// Row-major brightness (0 outside D).
    pub y: Vec<f32>,
    /// Row-major Z_rough in [0, 1] (0 outside D).
    pub z_rough: Vec<f32>,
    /// Sides of the crop on the image border: left, top, right, bottom.
    pub border: [bool; 4],
    /// Inscribed radius of D in this level's pixels.
    pub radius: f32,
}

impl LevelData {
    /// The next coarser level: 2×2 blocks, a block in D when at least two of
    /// its pixels are; brightness and Z_rough averaged over them.
    pub fn coarsen(&self) -> LevelData {
        let (w, h) = (self.w, self.h);
        let (wc, hc) = (w.div_ceil(2), h.div_ceil(2));
        let mut in_d = vec![false; wc * hc];
        let mut y = vec![0f32; wc * hc];
        let mut zr = vec![0f32; wc * hc];
        for yc in 0..hc {
            for xc in 0..wc {
                let (mut n, mut sy, mut sz) = (0, 0f32, 0f32);
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (x, yy) = (2 * xc + dx, 2 * yc + dy);
                    if x < w && yy < h && self.in_d[yy * w + x] {
                        n += 1;
                        sy += self.y[yy * w + x];
                        sz += self.z_rough[yy * w + x];
                    }
                }
                let i = yc * wc + xc;
                if n >= 2 {
                    in_d[i] = true;
                    y[i] = sy / n as f32;
                    zr[i] = sz / n as f32;
                }
            }
        }
        LevelData {
            w: wc,
            h: hc,
            in_d,
            y,
            z_rough: zr,
            border: self.border,
            radius: self.radius / 2.0,
        }
    }

    /// Pixels in D.
    pub fn count(&self) -> usize {
        self.in_d.iter().filter(|&&b| b).count()
    }
}

/// The inscribed radius of `in_d` (`w × h`): the largest distance from a
/// pixel of D to the nearest pixel centre outside it (the crop's own border
/// counts as outside), minus the half pixel to the crack.
pub fn inscribed_radius(w: usize, h: usize, in_d: &[bool]) -> f32 {
    let (pw, ph) = (w + 2, h + 2);
    let src = Raster::from_fn(pw, ph, |x, y| {
        x == 0 || y == 0 || x == pw - 1 || y == ph - 1 || !in_d[(y - 1) * w + (x - 1)]
    });
    let d = edt(&src);
    d.data().iter().copied().fold(0f32, f32::max) - 0.5
}

/// The constraints of one level.
#[derive(Clone, Debug)]
pub struct PixelSets {
    /// Row-major: the normal is a free unknown.
    pub free: Vec<bool>,
    /// Row-major: the fixed normal of every pixel that is not free.
    pub fixed: Vec<[f32; 3]>,
    /// Row-major: attached shadow (one-sided data term).
    pub shadow: Vec<bool>,
    /// Row-major: silhouette pixels (their mutual Eq. 16 edges are dropped).
    pub silhouette: Vec<bool>,
    /// Row-major: in-image 4-neighbours of each pixel.
    pub degree: Vec<u8>,
    /// Counts for the stats: silhouette, border-cut outline, white, marked ring, shadow, free.
    pub counts: [usize; 6],
}

/// The mask value at `(x, y)` with reflection across image-border sides and 0
/// beyond the other sides.
fn mask_at(m: &[bool], w: usize, h: usize, border: [bool; 4], x: isize, y: isize) -> bool {
    let reflect = |v: isize, n: usize, lo: bool, hi: bool| -> Option<usize> {
        let n = n as isize;
        if v < 0 {
            lo.then_some((-v - 1).min(n - 1) as usize)
        } else if v >= n {
            hi.then_some((2 * n - v - 1).max(0) as usize)
        } else {
            Some(v as usize)
        }
    };
    match (
        reflect(x, w, border[0], border[2]),
        reflect(y, h, border[1], border[3]),
    ) {
        (Some(x), Some(y)) => m[y * w + x],
        _ => false,
    }
}

/// The outward direction (paper frame, `y` up) at `(x, y)` of the region `m`:
/// the negated gradient of `m` blurred by a Gaussian of `sigma` px, or `None`
/// where it vanishes.
pub fn outward(
    m: &[bool],
    w: usize,
    h: usize,
    border: [bool; 4],
    x: usize,
    y: usize,
    sigma: f32,
) -> Option<[f32; 2]> {
    let r = (3.0 * sigma).ceil() as isize;
    let (mut gx, mut gy, mut mass) = (0f32, 0f32, 0f32);
    let inv = -0.5 / (sigma * sigma);
    for dy in -r..=r {
        for dx in -r..=r {
            let wgt = ((dx * dx + dy * dy) as f32 * inv).exp();
            mass += wgt;
            if mask_at(m, w, h, border, x as isize + dx, y as isize + dy) {
                // Outward = −∇(blurred mask) ∝ Σ m(q)·(p − q)·G.
                gx -= dx as f32 * wgt;
                gy -= dy as f32 * wgt;
            }
        }
    }
    let n = gx.hypot(gy);
    (n > 1e-4 * mass).then(|| [gx / n, -gy / n])
}

/// Outward direction with the wider retry.
fn outward_retry(
    m: &[bool],
    w: usize,
    h: usize,
    border: [bool; 4],
    x: usize,
    y: usize,
) -> Option<[f32; 2]> {
    outward(m, w, h, border, x, y, 1.5).or_else(|| outward(m, w, h, border, x, y, 6.0))
}

/// Why a mark could not be used.
#[derive(Clone, Debug, PartialEq)]
pub enum MarkError {
    /// The point is outside the crop or not on a white pixel of the segment.
    NotWhite(usize),
}

/// Builds the pixel sets of one level.
pub fn pixel_sets(
    lev: &LevelData,
    light: [f32; 3],
    convex: bool,
    white_threshold: f32,
    marks: &[Mark],
) -> Result<PixelSets, MarkError> {
    let (w, h) = (lev.w, lev.h);
    let n = w * h;
    let d = &lev.in_d;
    let mut free = d.clone();
    let mut fixed = vec![[0f32, 0.0, 1.0]; n];
    let mut silhouette = vec![false; n];
    let mut degree = vec![0u8; n];
    let mut counts = [0usize; 6];
    let sign = if convex { 1.0 } else { -1.0 };
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let nb = [
                (x > 0).then(|| i - 1),
                (y > 0).then(|| i - w),
                (x + 1 < w).then(|| i + 1),
                (y + 1 < h).then(|| i + w),
            ];
            degree[i] = nb.iter().flatten().count() as u8;
            if !d[i] {
                continue;
            }
            let cut = nb.iter().any(|j| j.is_some_and(|j| !d[j]));
            let on_border = nb.iter().any(Option::is_none);
            if cut {
                match outward_retry(d, w, h, lev.border, x, y) {
                    Some(o) => {
                        free[i] = false;
                        silhouette[i] = true;
                        fixed[i] = [sign * o[0], sign * o[1], 0.0];
                        counts[0] += 1;
                    }
                    None => counts[1] += 1,
                }
            } else if on_border {
                counts[1] += 1;
            }
        }
    }
    let outline = |i: usize| {
        let (x, y) = (i % w, i / w);
        x == 0
            || y == 0
            || x + 1 == w
            || y + 1 == h
            || !d[i - 1]
            || !d[i + 1]
            || !d[i - w]
            || !d[i + w]
    };
    let white: Vec<bool> = (0..n)
        .map(|i| d[i] && lev.y[i] >= white_threshold)
        .collect();
    for i in 0..n {
        if white[i] && !outline(i) {
            free[i] = false;
            fixed[i] = light;
            counts[2] += 1;
        }
    }
    for (mi, m) in marks.iter().enumerate() {
        let (px, py) = (m.x.floor(), m.y.floor());
        if px < 0.0 || py < 0.0 || px >= w as f64 || py >= h as f64 {
            return Err(MarkError::NotWhite(mi));
        }
        let seed = py as usize * w + px as usize;
        if !white[seed] {
            return Err(MarkError::NotWhite(mi));
        }
        // Flood-fill the white region.
        let mut region = vec![false; n];
        let mut stack = vec![seed];
        region[seed] = true;
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            for j in [
                (x > 0).then(|| i - 1),
                (y > 0).then(|| i - w),
                (x + 1 < w).then(|| i + 1),
                (y + 1 < h).then(|| i + w),
            ]
            .into_iter()
            .flatten()
            {
                if white[j] && !region[j] {
                    region[j] = true;
                    stack.push(j);
                }
            }
        }
        for i in 0..n {
            if !d[i] || region[i] || white[i] || silhouette[i] {
                continue;
            }
            let (x, y) = (i % w, i / w);
            let adjacent = (x > 0 && region[i - 1])
                || (y > 0 && region[i - w])
                || (x + 1 < w && region[i + 1])
                || (y + 1 < h && region[i + w]);
            if !adjacent {
                continue;
            }
            let Some(o) = outward_retry(&region, w, h, lev.border, x, y) else {
                continue;
            };
            let s = if m.max { 1.0 } else { -1.0 };
            let dir = [s * o[0], s * o[1], 0.0];
            let dl = dir[0] * light[0] + dir[1] * light[1];
            let u = [
                dir[0] - dl * light[0],
                dir[1] - dl * light[1],
                -dl * light[2],
            ];
            let un = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            if un < 1e-6 {
                continue;
            }
            let theta = lev.y[i].clamp(0.0, 1.0).acos();
            let (st, ct) = theta.sin_cos();
            let mut nn = [0f32; 3];
            for k in 0..3 {
                nn[k] = ct * light[k] + st * u[k] / un;
            }
            nn[2] = nn[2].max(0.0);
            let len = (nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]).sqrt();
            if len < 1e-6 {
                continue;
            }
            free[i] = false;
            fixed[i] = nn.map(|c| c / len);
            counts[3] += 1;
        }
    }
    let shadow: Vec<bool> = (0..n).map(|i| d[i] && lev.y[i] <= SHADOW).collect();
    counts[4] = shadow.iter().filter(|&&s| s).count();
    counts[5] = free.iter().filter(|&&f| f).count();
    Ok(PixelSets {
        free,
        fixed,
        shadow,
        silhouette,
        degree,
        counts,
    })
}

/// A row-major field in the split layout.
pub fn split_of<T: Copy>(w: usize, h: usize, pad: T, v: &[T]) -> Split<T> {
    Split::from_fn(w, h, pad, |x, y| v[y * w + x])
}
