//! `render_preview`: a shaded picture of the relief under a raking light, for
//! people who look before they mill (SPEC §5.15: "a shaded preview PNG").
//!
//! Lambertian shading, `ambient + (1 − ambient) · max(0, N · L)` (the same
//! model as the paper's Eq. 9 with unit albedo), with cast shadows, of the
//! height field seen from straight above. Normals come from central
//! differences at the true sample spacing when the `pitch_mm` input is
//! connected (heights in mm, as the relief node gives them), so the shading
//! is the object's; without it the heights are relative and the highest
//! point is taken to stand `depth_frac` of the image width above the
//! background. The light comes from `azimuth_deg` (counter-clockwise from
//! the right, so 135° is the upper left) at `elevation_deg` above the
//! relief's plane. Shadows are found in one sweep per row towards the light:
//! a sample is in shadow when the horizon carried from the samples between
//! it and the light (dropping by `tan(elevation)` per unit of distance) lies
//! above it. The picture is sRGB-encoded 8-bit PNG, gray or clay-coloured.

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec, Role,
};
use crate::raster::Raster;
use crate::value::{FileBlob, PortType, Value};

/// The raking light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RakingLight {
    /// Direction the light comes from in the relief's plane, degrees
    /// counter-clockwise from the right (`y` up): 135 is the upper left.
    pub azimuth_deg: f64,
    /// Height of the light above the plane, degrees (90: straight above).
    pub elevation_deg: f64,
    /// Light reaching surfaces that face away or lie in shadow, in [0, 1].
    pub ambient: f64,
    /// Whether the relief casts shadows.
    pub shadows: bool,
}

/// Linear radiance in [0, 1] of `h`, whose samples are `pitch` apart in the
/// unit of the heights.
pub fn shade(h: &Raster<f32>, pitch: f64, light: &RakingLight) -> Raster<f32> {
    let (w, ht) = h.size();
    let (az, el) = (
        light.azimuth_deg.to_radians(),
        light.elevation_deg.to_radians(),
    );
    // Towards the light, in image axes (x right, y down, z up).
    let l = [el.cos() * az.cos(), -el.cos() * az.sin(), el.sin()];
    let lit = if light.shadows && el < 89.9f64.to_radians() {
        Some(shadow_mask(h, pitch, [l[0], l[1]], el.tan()))
    } else {
        None
    };
    let amb = light.ambient.clamp(0.0, 1.0);
    let mut out = Raster::filled(w, ht, 0f32);
    let (ix, iy) = (1.0 / pitch, 1.0 / pitch);
    out.par_rows_mut().for_each(|(y, row)| {
        let (y0, y1) = (y.saturating_sub(1), (y + 1).min(ht - 1));
        let (above, here, below) = (h.row(y0), h.row(y), h.row(y1));
        let sy = if y1 > y0 { iy / (y1 - y0) as f64 } else { 0.0 };
        let mask = lit.as_ref().map(|m| m.row(y));
        for (x, o) in row.iter_mut().enumerate() {
            let (x0, x1) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let sx = if x1 > x0 { ix / (x1 - x0) as f64 } else { 0.0 };
            let gx = (f64::from(here[x1]) - f64::from(here[x0])) * sx;
            let gy = (f64::from(below[x]) - f64::from(above[x])) * sy;
            let len = (gx * gx + gy * gy + 1.0).sqrt();
            let mut d = ((-gx * l[0] - gy * l[1] + l[2]) / len).max(0.0);
            if mask.is_some_and(|m| !m[x]) {
                d = 0.0;
            }
            *o = (amb + (1.0 - amb) * d) as f32;
        }
    });
    out
}

/// `true` where the sample sees the light. `dir` points towards the light
/// in image axes; `slope` is `tan(elevation)`.
fn shadow_mask(h: &Raster<f32>, pitch: f64, dir: [f64; 2], slope: f64) -> Raster<bool> {
    let (w, ht) = h.size();
    // March along rows (y-dominant light) or columns (x-dominant): work on a
    // transposed copy in the second case, so the sweep always goes by rows.
    let transpose = dir[0].abs() > dir[1].abs();
    let (cw, ch, major, minor) = if transpose {
        (ht, w, dir[0], dir[1])
    } else {
        (w, ht, dir[1], dir[0])
    };
    let at = |c: usize, r: usize| if transpose { *h.at(r, c) } else { *h.at(c, r) };
    // One row towards the light is `dx` columns across.
    let dx = if major.abs() > 0.0 {
        minor / major.abs()
    } else {
        0.0
    };
    let drop = slope * pitch * (1.0 + dx * dx).sqrt();
    // Rows nearest the light first.
    let rows: Vec<usize> = if major < 0.0 {
        (0..ch).collect()
    } else {
        (0..ch).rev().collect()
    };
    let mut horizon = vec![f64::NEG_INFINITY; cw];
    let mut next = vec![0f64; cw];
    let mut lit = vec![true; cw * ch];
    for &r in &rows {
        for c in 0..cw {
            let z = f64::from(at(c, r));
            let p = c as f64 + dx;
            let prev = if p < 0.0 || p > (cw - 1) as f64 {
                f64::NEG_INFINITY
            } else {
                let k = (p.floor() as usize).min(cw.saturating_sub(2));
                let t = p - k as f64;
                if cw == 1 {
                    horizon[0]
                } else {
                    horizon[k] * (1.0 - t) + horizon[k + 1] * t
                }
            };
            let carried = prev - drop;
            if carried > z + 1e-9 * (1.0 + z.abs()) {
                lit[r * cw + c] = false;
            }
            next[c] = carried.max(z);
        }
        std::mem::swap(&mut horizon, &mut next);
    }
    let mask = Raster::from_vec(cw, ch, lit).expect("one flag per sample");
    if transpose {
        Raster::from_fn(w, ht, |x, y| *mask.at(y, x))
    } else {
        mask
    }
}

/// Heights without a pitch, scaled so that the highest point stands
/// `depth_frac` of the width above the background (sample spacing 1).
pub fn relative_heights(h: &Raster<f32>, depth_frac: f64) -> Raster<f32> {
    let max = h
        .data()
        .iter()
        .copied()
        .filter(|z| z.is_finite())
        .fold(0f32, f32::max);
    let k = if max > 0.0 {
        (depth_frac * h.width() as f64 / f64::from(max)) as f32
    } else {
        0.0
    };
    h.map(|&v| if v.is_finite() { v * k } else { 0.0 })
}

/// sRGB encoding of a linear value in [0, 1], to 8 bits.
fn srgb8_exact(v: f32) -> u8 {
    let v = v.clamp(0.0, 1.0);
    let e = if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (e * 255.0).round() as u8
}

/// The same as [`srgb8_exact`] without a `powf` per pixel: the code is the
/// number of the 255 thresholds (the smallest linear value of each code
/// from 1 to 255, found by bisection on the exact encoding) at or below `v`.
pub fn srgb8(v: f32) -> u8 {
    static THRESHOLDS: std::sync::OnceLock<[f32; 255]> = std::sync::OnceLock::new();
    let t = THRESHOLDS.get_or_init(|| {
        std::array::from_fn(|k| {
            let code = k as u8 + 1;
            let (mut lo, mut hi) = (0f32, 1f32);
            while f32::from_bits(lo.to_bits() + 1) < hi {
                let mid = f32::from_bits((lo.to_bits() + hi.to_bits()) / 2);
                if srgb8_exact(mid) >= code {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            hi
        })
    });
    let v = if v.is_nan() { 0.0 } else { v };
    t.partition_point(|&th| th <= v) as u8
}

/// Albedo of the clay colour (linear RGB).
const CLAY: [f32; 3] = [0.78, 0.55, 0.40];

/// Encodes shading as an 8-bit PNG, gray or multiplied by the clay colour.
pub fn encode_preview(shading: &Raster<f32>, clay: bool) -> Result<Vec<u8>, NodeError> {
    let (w, h) = shading.size();
    let data: Vec<u8> = if clay {
        shading
            .data()
            .par_iter()
            .flat_map_iter(|&s| CLAY.map(|c| srgb8(s * c)))
            .collect()
    } else {
        shading.data().par_iter().map(|&s| srgb8(s)).collect()
    };
    encode_png8(w, h, clay, &data)
}

/// An 8-bit sRGB PNG of `data` (`w × h` pixels, RGB triples when `rgb`,
/// else gray), quickly deflated: previews are re-made after every edit.
pub fn encode_png8(w: usize, h: usize, rgb: bool, data: &[u8]) -> Result<Vec<u8>, NodeError> {
    let mut out = Vec::new();
    let err = |e: png::EncodingError| NodeError::Invalid(format!("PNG encoding failed: {e}"));
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(if rgb {
            png::ColorType::Rgb
        } else {
            png::ColorType::Grayscale
        });
        enc.set_depth(png::BitDepth::Eight);
        // Fast deflate: 5-10x quicker than the default level for a file
        // about 1.3x larger.
        enc.set_compression(png::Compression::Fast);
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        let mut wr = enc.write_header().map_err(err)?;
        wr.write_image_data(data).map_err(err)?;
        wr.finish().map_err(err)?;
    }
    Ok(out)
}

/// The `render_preview` node.
pub struct RenderPreview;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "height",
        PortType::Height,
        "the relief (mm with pitch_mm, else relative)",
    ),
    PortSpec::optional(
        "pitch_mm",
        PortType::Scalar,
        "sample spacing in mm (a relief node's output), for shading true to the object",
    ),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new("file", PortType::File, "8-bit shaded PNG")];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "azimuth_deg",
        kind: ParamKind::Float {
            default: 135.0,
            min: -360.0,
            max: 360.0,
            unit: "deg",
        },
        doc: "where the light comes from, counter-clockwise from the right (135: upper left)",
    },
    ParamSpec {
        name: "elevation_deg",
        kind: ParamKind::Float {
            default: 25.0,
            min: 1.0,
            max: 90.0,
            unit: "deg",
        },
        doc: "height of the light above the relief's plane (a raking light is 15–30)",
    },
    ParamSpec {
        name: "ambient",
        kind: ParamKind::Float {
            default: 0.15,
            min: 0.0,
            max: 1.0,
            unit: "",
        },
        doc: "light that reaches faces turned away and shadows",
    },
    ParamSpec {
        name: "shadows",
        kind: ParamKind::Bool { default: true },
        doc: "whether the relief casts shadows",
    },
    ParamSpec {
        name: "color",
        kind: ParamKind::Choice {
            default: "gray",
            choices: &["gray", "clay"],
        },
        doc: "gray: a white relief; clay: a warm clay colour",
    },
    ParamSpec {
        name: "depth_frac",
        kind: ParamKind::Float {
            default: 0.02,
            min: 0.0,
            max: 1.0,
            unit: "frac of width",
        },
        doc: "without pitch_mm: height of the highest point as a fraction of the image width",
    },
];

impl Node for RenderPreview {
    fn kind(&self) -> &'static str {
        "render_preview"
    }
    fn label(&self) -> &'static str {
        "Render preview"
    }
    fn category(&self) -> &'static str {
        "Output"
    }
    fn doc(&self) -> &'static str {
        "Renders the relief as a shaded PNG under a raking light (Lambertian with cast shadows), \
         at its true proportions when the relief's pitch is connected, so it can be judged \
         before it is milled."
    }
    fn role(&self) -> Role {
        Role::Export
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
        let h = inputs.height("height")?;
        let (w, ht) = h.size();
        if w == 0 || ht == 0 {
            return Err(NodeError::Input {
                port: "height".into(),
                message: "is empty".into(),
            });
        }
        let light = RakingLight {
            azimuth_deg: params.float("azimuth_deg")?,
            elevation_deg: params.float("elevation_deg")?,
            ambient: params.float("ambient")?,
            shadows: params.bool("shadows")?,
        };
        let clean = h.map(|&z| if z.is_finite() { z } else { 0.0 });
        let (z, pitch, how) = match inputs.scalar_opt("pitch_mm")?.copied() {
            Some(p) if p.is_finite() && p > 0.0 => (clean, p, format!("{p} mm pitch")),
            Some(p) => {
                return Err(NodeError::Input {
                    port: "pitch_mm".into(),
                    message: format!("is {p}, expected a positive sample spacing in mm"),
                });
            }
            None => (
                relative_heights(&clean, params.float("depth_frac")?),
                1.0,
                "relative heights".to_string(),
            ),
        };
        ctx.progress(0.2)?;
        let s = shade(&z, pitch, &light);
        ctx.progress(0.7)?;
        let clay = params.text("color")? == "clay";
        let blob = FileBlob {
            bytes: encode_preview(&s, clay)?,
            extension: "png",
            summary: format!(
                "shaded preview {w}x{ht}, light from {}° at {}° ({how})",
                light.azimuth_deg, light.elevation_deg
            ),
        };
        Ok(Outputs::new(vec![Value::File(Arc::new(blob))]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn light(az: f64, el: f64, shadows: bool) -> RakingLight {
        RakingLight {
            azimuth_deg: az,
            elevation_deg: el,
            ambient: 0.1,
            shadows,
        }
    }

    #[test]
    fn a_flat_relief_is_lit_by_sin_elevation() {
        let h = Raster::filled(5, 4, 3.0f32);
        let s = shade(&h, 0.5, &light(135.0, 30.0, true));
        for &v in s.data() {
            assert!((v - (0.1 + 0.9 * 0.5)).abs() < 1e-6, "{v}");
        }
    }

    #[test]
    fn slopes_facing_the_light_are_brighter() {
        // A ramp rising to the right (x): a light from the right (azimuth 0)
        // sees the face turned away, a light from the left the lit face.
        let h = Raster::from_fn(20, 10, |x, _| x as f32 * 0.3);
        let from_left = shade(&h, 1.0, &light(180.0, 30.0, false));
        let from_right = shade(&h, 1.0, &light(0.0, 30.0, false));
        assert!(from_left.at(10, 5) > from_right.at(10, 5));
        // The exact Lambert value: n = (-0.3, 0, 1)/|.|, l = (-cos30, 0, sin30).
        let n = [-0.3f64, 0.0, 1.0];
        let len = (0.09f64 + 1.0).sqrt();
        let d = (n[0] * -(30f64.to_radians().cos()) + n[2] * 0.5) / len;
        assert!((f64::from(*from_left.at(10, 5)) - (0.1 + 0.9 * d)).abs() < 1e-6);
        // Upper light (azimuth 90) on a ramp rising towards the top rows (y down):
        let up = Raster::from_fn(10, 20, |_, y| (20 - y) as f32 * 0.3);
        let a = shade(&up, 1.0, &light(90.0, 30.0, false));
        let b = shade(&up, 1.0, &light(270.0, 30.0, false));
        assert!(
            a.at(5, 10) < b.at(5, 10),
            "a face rising to the top faces down"
        );
    }

    #[test]
    fn a_wall_casts_a_shadow_of_the_right_length() {
        // A 10-high wall at column 10, light from the left (azimuth 180) at
        // 45°: the shadow falls to the right... of the light side? The light
        // comes from the left, so the shadow lies to the right of the wall, 10 long.
        let h = Raster::from_fn(40, 3, |x, _| if x == 10 { 10.0 } else { 0.0 });
        let s = shade(&h, 1.0, &light(180.0, 45.0, true));
        let lit = |x: usize| *s.at(x, 1) > 0.2;
        assert!(lit(5) && !lit(12) && !lit(19) && lit(22), "{:?}", s.row(1));
        // From above (90° elevation) nothing is in shadow.
        let s = shade(&h, 1.0, &light(180.0, 90.0, true));
        assert!(*s.at(15, 1) > 0.99);
        // The same wall turned by 90° and a light from the top: same shadow.
        let v = Raster::from_fn(3, 40, |_, y| if y == 10 { 10.0 } else { 0.0 });
        let s = shade(&v, 1.0, &light(90.0, 45.0, true));
        assert!(*s.at(1, 5) > 0.2 && *s.at(1, 15) < 0.2 && *s.at(1, 22) > 0.2);
    }

    #[test]
    fn srgb_thresholds_give_the_exact_encoding() {
        let mut v = 0f32;
        while v <= 1.0 {
            assert_eq!(srgb8(v), srgb8_exact(v), "{v}");
            v += 1.0 / 65536.0;
        }
        for v in [-1.0, 0.0, 1.0, 2.0, f32::INFINITY] {
            assert_eq!(srgb8(v), srgb8_exact(v), "{v}");
        }
    }

    #[test]
    fn preview_png_decodes() {
        let h = Raster::from_fn(16, 9, |x, y| ((x * y) % 7) as f32);
        let s = shade(&h, 1.0, &light(135.0, 25.0, true));
        for clay in [false, true] {
            let bytes = encode_preview(&s, clay).unwrap();
            let r = png::Decoder::new(std::io::Cursor::new(&bytes))
                .read_info()
                .unwrap();
            assert_eq!((r.info().width, r.info().height), (16, 9));
            assert_eq!(r.info().bit_depth, png::BitDepth::Eight);
        }
        assert_eq!((srgb8(0.0), srgb8(1.0), srgb8(0.2159)), (0, 255, 128));
    }
}
