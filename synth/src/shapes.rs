//! Single Lambertian shapes on a flat background, for shape-from-shading
//! accuracy tests: a sphere, an ellipsoid and a smooth bump field, each with its
//! mask, true normals, true height (in pixels) and shading.
//!
//! Orthographic view: the surface is `z(x, y)` over the image, the background
//! the plane `z = 0` with normal `(0, 0, 1)`. The normal in the paper's frame
//! (`y` up) is `(−∂z/∂x, +∂z/∂y_img, 1)` normalised, since image rows run down.
//! Brightness is `ambient + (1 − ambient)·max(0, N·L)` with albedo 1.

use rayon::prelude::*;

use crate::color::encode_srgb8;
use crate::rng::SplitMix64;

/// A rendered shape with its ground truth; every layer row-major `width × height`.
#[derive(Clone, Debug)]
pub struct ShapeImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Linear brightness `ambient + (1 − ambient)·shading`.
    pub gray: Vec<f32>,
    /// The same as 8-bit sRGB gray, 3 bytes a pixel.
    pub rgb: Vec<u8>,
    /// Pixels of the shape (centre inside its outline).
    pub mask: Vec<bool>,
    /// True unit normals, paper frame; `(0, 0, 1)` outside the mask.
    pub normals: Vec<[f32; 3]>,
    /// True height in pixels above the background; 0 outside.
    pub height_px: Vec<f32>,
    /// `max(0, N·L)`.
    pub shading: Vec<f32>,
    /// The unit light (paper frame).
    pub light: [f64; 3],
    /// The ambient term.
    pub ambient: f64,
}

fn unit_light(light: [f64; 3]) -> [f64; 3] {
    let n = (light[0] * light[0] + light[1] * light[1] + light[2] * light[2]).sqrt();
    if n > 0.0 {
        light.map(|c| c / n)
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// Renders `z(x, y)` given as a function returning `(z, ∂z/∂x, ∂z/∂y)` in image
/// coordinates (pixel centres, `y` down), or `None` outside the shape.
fn render<F>(width: usize, height: usize, light: [f64; 3], ambient: f64, surface: F) -> ShapeImage
where
    F: Fn(f64, f64) -> Option<(f64, f64, f64)> + Sync,
{
    let light = unit_light(light);
    let ambient = ambient.clamp(0.0, 0.99);
    let n = width * height;
    let rows: Vec<Vec<(bool, [f32; 3], f32)>> = (0..height)
        .into_par_iter()
        .map(|y| {
            (0..width)
                .map(|x| match surface(x as f64 + 0.5, y as f64 + 0.5) {
                    Some((z, zx, zy)) => {
                        let v = [-zx, zy, 1.0];
                        let len = (v[0] * v[0] + v[1] * v[1] + 1.0).sqrt();
                        (true, v.map(|c| (c / len) as f32), z as f32)
                    }
                    None => (false, [0.0, 0.0, 1.0], 0.0),
                })
                .collect()
        })
        .collect();
    let mut img = ShapeImage {
        width,
        height,
        gray: Vec::with_capacity(n),
        rgb: Vec::with_capacity(3 * n),
        mask: Vec::with_capacity(n),
        normals: Vec::with_capacity(n),
        height_px: Vec::with_capacity(n),
        shading: Vec::with_capacity(n),
        light,
        ambient,
    };
    for (m, nrm, z) in rows.into_iter().flatten() {
        let s = (f64::from(nrm[0]) * light[0]
            + f64::from(nrm[1]) * light[1]
            + f64::from(nrm[2]) * light[2])
            .max(0.0);
        let g = (ambient + (1.0 - ambient) * s) as f32;
        let code = encode_srgb8(g);
        img.gray.push(g);
        img.rgb.extend_from_slice(&[code; 3]);
        img.mask.push(m);
        img.normals.push(nrm);
        img.height_px.push(z);
        img.shading.push(s as f32);
    }
    img
}

/// A sphere of `radius_px` centred in a `size × size` image.
pub fn sphere(size: usize, radius_px: f64, light: [f64; 3], ambient: f64) -> ShapeImage {
    ellipsoid(size, size, [radius_px; 3], light, ambient)
}

/// An axis-aligned ellipsoid centred in a `width × height` image, with semi-axes
/// `[a_x, a_y, a_z]` in pixels (`a_z` its height above the background).
pub fn ellipsoid(
    width: usize,
    height: usize,
    semi_axes_px: [f64; 3],
    light: [f64; 3],
    ambient: f64,
) -> ShapeImage {
    let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
    let [a, b, c] = semi_axes_px.map(|s| s.max(1e-9));
    render(width, height, light, ambient, |x, y| {
        let (dx, dy) = ((x - cx) / a, (y - cy) / b);
        let q = 1.0 - dx * dx - dy * dy;
        if q <= 0.0 {
            return None;
        }
        let z = c * q.sqrt();
        // ∂z/∂x = −c² (x − cx) / (a² z).
        Some((
            z,
            -c * c * (x - cx) / (a * a * z),
            -c * c * (y - cy) / (b * b * z),
        ))
    })
}

/// A smooth field of Gaussian bumps (and a few dents) covering a
/// `width × height` image; the mask is the whole image. Bump sizes are fractions
/// of the image diagonal, so the field is the same at every resolution.
pub fn bumps(width: usize, height: usize, seed: u64, light: [f64; 3], ambient: f64) -> ShapeImage {
    let diag = ((width * width + height * height) as f64).sqrt();
    let mut rng = SplitMix64::new(seed ^ 0xB0B5);
    let count = rng.int(5, 9);
    let list: Vec<[f64; 4]> = (0..count)
        .map(|_| {
            let sigma = rng.range(0.04, 0.12) * diag;
            let amp = rng.range(0.25, 0.6) * sigma * if rng.next_f64() < 0.2 { -1.0 } else { 1.0 };
            [
                rng.next_f64() * width as f64,
                rng.next_f64() * height as f64,
                sigma,
                amp,
            ]
        })
        .collect();
    render(width, height, light, ambient, |x, y| {
        let (mut z, mut zx, mut zy) = (0.0, 0.0, 0.0);
        for &[bx, by, s, a] in &list {
            let (dx, dy) = (x - bx, y - by);
            let g = a * (-(dx * dx + dy * dy) / (2.0 * s * s)).exp();
            z += g;
            zx -= g * dx / (s * s);
            zy -= g * dy / (s * s);
        }
        Some((z, zx, zy))
    })
}

/// An anisotropic Gaussian feature: centre, standard deviations and amplitude,
/// all in pixels.
#[derive(Clone, Copy)]
struct Gauss {
    c: [f64; 2],
    s: [f64; 2],
    a: f64,
}

impl Gauss {
    /// Value and gradient at `(x, y)`.
    fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (dx, dy) = (x - self.c[0], y - self.c[1]);
        let (sx2, sy2) = (self.s[0] * self.s[0], self.s[1] * self.s[1]);
        let g = self.a * (-(dx * dx / (2.0 * sx2) + dy * dy / (2.0 * sy2))).exp();
        (g, -g * dx / sx2, -g * dy / sy2)
    }
}

/// A face-like bust: an ellipsoid head filling most of a `width × height`
/// image with a nose, brow ridge, cheeks, lips and chin as smooth Gaussian
/// bumps and two eye sockets as dents, all well inside the outline so the
/// surface stays smooth (C∞) inside the mask. Deterministic, no seed.
pub fn bust(width: usize, height: usize, light: [f64; 3], ambient: f64) -> ShapeImage {
    let (w, h) = (width as f64, height as f64);
    let (cx, cy) = (w / 2.0, h / 2.0);
    let (a, b) = (0.36 * w, 0.45 * h);
    let c = 0.5 * a.min(b);
    let u = a.min(b);
    let g = |x: f64, y: f64, sx: f64, sy: f64, amp: f64| Gauss {
        c: [cx + x * a, cy + y * b],
        s: [sx * u, sy * u],
        a: amp * c,
    };
    let features = [
        g(0.0, 0.05, 0.08, 0.16, 0.5),     // nose ridge
        g(0.0, 0.2, 0.1, 0.06, 0.15),      // nose tip
        g(-0.3, -0.12, 0.12, 0.07, -0.25), // left eye socket
        g(0.3, -0.12, 0.12, 0.07, -0.25),  // right eye socket
        g(0.0, -0.3, 0.35, 0.07, 0.12),    // brow ridge
        g(-0.38, 0.2, 0.14, 0.12, 0.1),    // left cheek
        g(0.38, 0.2, 0.14, 0.12, 0.1),     // right cheek
        g(0.0, 0.45, 0.16, 0.04, 0.1),     // lips
        g(0.0, 0.68, 0.14, 0.08, 0.08),    // chin
    ];
    render(width, height, light, ambient, |x, y| {
        let (dx, dy) = ((x - cx) / a, (y - cy) / b);
        let q = 1.0 - dx * dx - dy * dy;
        if q <= 0.0 {
            return None;
        }
        let z0 = c * q.sqrt();
        let (mut z, mut zx, mut zy) = (
            z0,
            -c * c * (x - cx) / (a * a * z0),
            -c * c * (y - cy) / (b * b * z0),
        );
        for f in &features {
            let (v, vx, vy) = f.eval(x, y);
            z += v;
            zx += vx;
            zy += vy;
        }
        Some((z, zx, zy))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn angle(a: [f64; 3], b: [f32; 3]) -> f64 {
        let d = a[0] * f64::from(b[0]) + a[1] * f64::from(b[1]) + a[2] * f64::from(b[2]);
        let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        (d / na).clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Normals from central differences of the height map (paper frame).
    fn fd_normal(img: &ShapeImage, x: usize, y: usize) -> [f64; 3] {
        let w = img.width;
        let z = |x: usize, y: usize| f64::from(img.height_px[y * w + x]);
        let zx = (z(x + 1, y) - z(x - 1, y)) / 2.0;
        let zy = (z(x, y + 1) - z(x, y - 1)) / 2.0;
        [-zx, zy, 1.0]
    }

    #[test]
    fn sphere_normals_reproduce_shading_and_height() {
        let light = [0.4, 0.3, 0.8];
        let img = sphere(129, 50.0, light, 0.1);
        let l = img.light;
        assert!((l[0] * l[0] + l[1] * l[1] + l[2] * l[2] - 1.0).abs() < 1e-12);
        let mut errs = Vec::new();
        for y in 1..128 {
            for x in 1..128 {
                let i = y * 129 + x;
                let n = img.normals[i];
                let len = n.iter().map(|c| c * c).sum::<f32>().sqrt();
                assert!((len - 1.0).abs() < 1e-5);
                let s = (f64::from(n[0]) * l[0] + f64::from(n[1]) * l[1] + f64::from(n[2]) * l[2])
                    .max(0.0);
                assert!((s - f64::from(img.shading[i])).abs() < 1e-6);
                assert!((f64::from(img.gray[i]) - (0.1 + 0.9 * s)).abs() < 1e-6);
                let (dx, dy) = (x as f64 + 0.5 - 64.5, y as f64 + 0.5 - 64.5);
                let q = dx * dx + dy * dy;
                if (q - 2500.0).abs() > 1e-6 {
                    assert_eq!(img.mask[i], q < 2500.0, "pixel ({x}, {y})");
                }
                // Where the neighbours are inside too, finite differences of the
                // height agree with the normals.
                if dx * dx + dy * dy < 45.0 * 45.0 {
                    errs.push(angle(fd_normal(&img, x, y), n));
                }
            }
        }
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        assert!(mean < 0.5, "mean normal error from the height map {mean}°");
        // Upper-left light: the upper-left of the sphere is brighter than the lower-right.
        assert!(img.gray[40 * 129 + 80] > img.gray[88 * 129 + 48]);
        // Normal at the top of the sphere points up (paper frame, y up).
        assert!(img.normals[20 * 129 + 64][1] > 0.5);
    }

    #[test]
    fn ellipsoid_and_bumps_are_consistent() {
        let e = ellipsoid(120, 80, [50.0, 30.0, 20.0], [0.0, 0.5, 1.0], 0.0);
        let b = bumps(120, 80, 3, [0.3, 0.3, 1.0], 0.0);
        let f = bust(120, 160, [0.2, 0.3, 1.0], 0.0);
        for img in [&e, &b, &f] {
            let mut errs = Vec::new();
            for y in 2..img.height - 2 {
                for x in 2..img.width - 2 {
                    let ok = (-1..=1).all(|k: i64| {
                        img.mask[(y as i64 + k) as usize * img.width + x]
                            && img.mask[y * img.width + (x as i64 + k) as usize]
                    });
                    if ok && f64::from(img.normals[y * img.width + x][2]) > 0.5 {
                        errs.push(angle(fd_normal(img, x, y), img.normals[y * img.width + x]));
                    }
                }
            }
            let mean = errs.iter().sum::<f64>() / errs.len() as f64;
            assert!(mean < 0.5, "mean normal error {mean}°");
            assert!(
                img.gray
                    .iter()
                    .zip(&img.shading)
                    .all(|(g, s)| (g - s).abs() < 1e-6)
            );
        }
        assert!(b.mask.iter().all(|&m| m));
        // The bust's nose stands out of the head ellipsoid and the eyes sink in.
        let z = |img: &ShapeImage, x: usize, y: usize| img.height_px[y * img.width + x];
        let plain = ellipsoid(
            120,
            160,
            [0.36 * 120.0, 0.45 * 160.0, 0.5 * 43.2],
            [0.2, 0.3, 1.0],
            0.0,
        );
        assert!(z(&f, 60, 85) > z(&plain, 60, 85) + 5.0);
        assert!(z(&f, 44, 71) < z(&plain, 44, 71) - 2.0);
        assert!(b.height_px.iter().any(|&z| z > 1.0));
    }
}
