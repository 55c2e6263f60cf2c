//! `lab_lightness`: sRGB → CIE XYZ (D65) → CIELAB, keeping `L*`/100 as a
//! `Gray` raster (SPEC §5.2, paper §2.1: "the channel L* is extracted").
//!
//! Only `L*` is needed, and `L*` depends only on the luminance `Y`, so the
//! conversion is `Y = 0.2126729 R + 0.7151522 G + 0.0721750 B` on linear
//! channels followed by `L* = 116 f(Y) − 16`. The sRGB transfer curve comes
//! from exact tables (256 entries for 8-bit, 65 536 for 16-bit input), so the
//! only approximation is the cube root, computed branch-free with a bit-trick
//! seed and two Halley steps (relative error < 1e-7, i.e. < 1e-4 L*), in a
//! form the compiler vectorises.

use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use crate::node::{EvalCtx, Inputs, Node, NodeError, Outputs, ParamSpec, Params, PortSpec};
use crate::raster::Raster;
use crate::value::{PortType, RgbImage, Value};

/// Rec. 709 / sRGB luminance weights (the Y row of the sRGB → XYZ D65 matrix).
pub const LUMA: [f64; 3] = [0.212_672_9, 0.715_152_2, 0.072_175_0];

/// The exact sRGB decoding curve.
pub fn srgb_to_linear(v: f64) -> f64 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// The exact CIELAB lightness `L*` (0–100) of relative luminance `y` (white = 1).
pub fn lightness_exact(y: f64) -> f64 {
    const EPS: f64 = 216.0 / 24389.0;
    const KAPPA: f64 = 24389.0 / 27.0;
    if y > EPS {
        116.0 * y.cbrt() - 16.0
    } else {
        KAPPA * y
    }
}

/// The sRGB (D65) → CIE XYZ matrix on linear channels (IEC 61966-2-1).
pub const SRGB_TO_XYZ: [[f64; 3]; 3] = [
    [0.412_456_4, 0.357_576_1, 0.180_437_5],
    LUMA,
    [0.019_333_9, 0.119_192_0, 0.950_304_1],
];

/// The D65 reference white of CIELAB (`Y` = 1).
pub const D65_WHITE: [f64; 3] = [0.950_47, 1.0, 1.088_83];

/// CIELAB's `f(t)`: the cube root above `(6/29)³`, a line below.
fn lab_f(t: f64) -> f64 {
    const EPS: f64 = 216.0 / 24389.0;
    const KAPPA: f64 = 24389.0 / 27.0;
    if t > EPS {
        t.cbrt()
    } else {
        (KAPPA * t + 16.0) / 116.0
    }
}

/// Exact CIELAB `(L*, a*, b*)` (D65) of linear-light RGB in [0, 1].
pub fn linear_to_lab(rgb: [f64; 3]) -> [f64; 3] {
    let m = SRGB_TO_XYZ;
    let xyz = [0, 1, 2].map(|r| m[r][0] * rgb[0] + m[r][1] * rgb[1] + m[r][2] * rgb[2]);
    let f = [0, 1, 2].map(|c| lab_f(xyz[c] / D65_WHITE[c]));
    [
        116.0 * f[1] - 16.0,
        500.0 * (f[0] - f[1]),
        200.0 * (f[1] - f[2]),
    ]
}

/// Exact CIELAB `(L*, a*, b*)` (D65) of sRGB-encoded values in [0, 1].
pub fn srgb_to_lab(rgb: [f64; 3]) -> [f64; 3] {
    linear_to_lab(rgb.map(srgb_to_linear))
}

/// CIELAB `(L*, a*, b*)` of every pixel, in the units of the definition
/// (`L*` 0–100), computed in `f64` from exact transfer-curve tables.
pub fn lab_image(img: &RgbImage, ctx: &EvalCtx<'_>) -> Result<Raster<[f32; 3]>, NodeError> {
    fn run<P: Sync>(
        src: &Raster<P>,
        linear: impl Fn(&P) -> [f64; 3] + Sync,
        ctx: &EvalCtx<'_>,
    ) -> Result<Raster<[f32; 3]>, NodeError> {
        let (w, h) = src.size();
        let mut out = vec![[0f32; 3]; w * h];
        let cancelled = std::sync::atomic::AtomicBool::new(false);
        out.par_chunks_mut(CHUNK)
            .zip(src.data().par_chunks(CHUNK))
            .for_each(|(dst, s)| {
                if ctx.check_cancelled().is_err() {
                    cancelled.store(true, std::sync::atomic::Ordering::Relaxed);
                    return;
                }
                for (d, p) in dst.iter_mut().zip(s) {
                    *d = linear_to_lab(linear(p)).map(|v| v as f32);
                }
            });
        if cancelled.into_inner() {
            return Err(NodeError::Cancelled);
        }
        Ok(Raster::from_vec(w, h, out).expect("one value per pixel"))
    }
    match img {
        RgbImage::Srgb8(r) => {
            let t = table8_linear();
            run(r, |p| p.map(|c| t[c as usize]), ctx)
        }
        RgbImage::Srgb16(r) => {
            let t = table16();
            run(r, |p| p.map(|c| f64::from(t[c as usize])), ctx)
        }
        RgbImage::Linear(r) => run(r, |p| p.map(|c| f64::from(c.clamp(0.0, 1.0))), ctx),
    }
}

/// The linear value of every 8-bit code, in `f64`.
fn table8_linear() -> &'static [f64; 256] {
    static T: OnceLock<[f64; 256]> = OnceLock::new();
    T.get_or_init(|| std::array::from_fn(|v| srgb_to_linear(v as f64 / 255.0)))
}

/// `L*/100` from luminance, branch-free so it vectorises.
///
/// The cube root is `x · r²` with `r ≈ x^(-1/3)` refined by three Newton
/// steps `r ← r (4 − x r³) / 3`, which need only multiplications; the seed
/// comes from the float's bit pattern (exponent divided by three), with the
/// magic constant tuned for the smallest worst-case seed error (3.4 %) on
/// [216/24389, 1]. Worst relative error after three steps: 4.3e-7.
#[inline(always)]
fn lightness_fast(y: f32) -> f32 {
    const EPS: f32 = 216.0 / 24389.0;
    const KAPPA: f32 = 24389.0 / 27.0 / 100.0;
    let x = y.max(EPS);
    let mut r = f32::from_bits(0x54a2_32a3u32.wrapping_sub(x.to_bits() / 3));
    for _ in 0..3 {
        let r3 = r * r * r;
        r = r * (4.0 - x * r3) * (1.0 / 3.0);
    }
    let high = 1.16 * (x * r * r) - 0.16;
    let low = KAPPA * y.max(0.0);
    if y > EPS { high } else { low }
}

/// Converts luminances to `L*/100` in place; compiled for AVX2/FMA and
/// AVX-512 too and dispatched at run time (the results are bit-identical:
/// only the vector width changes, not the operations).
// The first target the CPU has wins (multiversion checks them in order):
// the widest comes first.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn lightness_in_place(values: &mut [f32]) {
    for v in values.iter_mut() {
        *v = lightness_fast(*v);
    }
}

/// Per-channel tables of `weight × linear(value)` for 8-bit input.
fn table8() -> &'static [[f32; 256]; 3] {
    static T: OnceLock<[[f32; 256]; 3]> = OnceLock::new();
    T.get_or_init(|| {
        let mut t = [[0f32; 256]; 3];
        for (c, row) in t.iter_mut().enumerate() {
            for (v, e) in row.iter_mut().enumerate() {
                *e = (LUMA[c] * srgb_to_linear(v as f64 / 255.0)) as f32;
            }
        }
        t
    })
}

/// The linear value of every 16-bit code.
fn table16() -> &'static [f32] {
    static T: OnceLock<Vec<f32>> = OnceLock::new();
    T.get_or_init(|| {
        (0..=u16::MAX)
            .map(|v| srgb_to_linear(f64::from(v) / 65535.0) as f32)
            .collect()
    })
}

const CHUNK: usize = 4096;

fn convert<P: Sync>(
    src: &Raster<P>,
    luminance: impl Fn(&P) -> f32 + Sync,
    ctx: &EvalCtx<'_>,
) -> Result<Raster<f32>, NodeError> {
    let (w, h) = src.size();
    let mut out = vec![0f32; w * h];
    let cancelled = std::sync::atomic::AtomicBool::new(false);
    out.par_chunks_mut(CHUNK)
        .zip(src.data().par_chunks(CHUNK))
        .for_each(|(dst, s)| {
            if ctx.check_cancelled().is_err() {
                cancelled.store(true, std::sync::atomic::Ordering::Relaxed);
                return;
            }
            for (d, p) in dst.iter_mut().zip(s) {
                *d = luminance(p);
            }
            lightness_in_place(dst);
        });
    if cancelled.into_inner() {
        return Err(NodeError::Cancelled);
    }
    Ok(Raster::from_vec(w, h, out).expect("one value per pixel"))
}

/// `L*/100` of every pixel.
pub fn lab_lightness(img: &RgbImage, ctx: &EvalCtx<'_>) -> Result<Raster<f32>, NodeError> {
    match img {
        RgbImage::Srgb8(r) => {
            let t = table8();
            convert(
                r,
                |p| t[0][p[0] as usize] + t[1][p[1] as usize] + t[2][p[2] as usize],
                ctx,
            )
        }
        RgbImage::Srgb16(r) => {
            let t = table16();
            let w = LUMA.map(|v| v as f32);
            convert(
                r,
                |p| w[0] * t[p[0] as usize] + w[1] * t[p[1] as usize] + w[2] * t[p[2] as usize],
                ctx,
            )
        }
        RgbImage::Linear(r) => {
            let w = LUMA.map(|v| v as f32);
            convert(r, |p| w[0] * p[0] + w[1] * p[1] + w[2] * p[2], ctx)
        }
    }
}

/// The `lab_lightness` node.
pub struct LabLightness;

const INPUTS: &[PortSpec] = &[PortSpec::new("rgb", PortType::Rgb, "the painting")];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "l",
    PortType::Gray,
    "CIELAB lightness L*/100 in [0, 1]",
)];

impl Node for LabLightness {
    fn kind(&self) -> &'static str {
        "lab_lightness"
    }
    fn label(&self) -> &'static str {
        "Lab lightness"
    }
    fn category(&self) -> &'static str {
        "Image"
    }
    fn doc(&self) -> &'static str {
        "Converts sRGB to CIE XYZ (D65) and CIELAB and keeps L*/100 (paper §2.1): the \
         gray image every later step reads. 8- and 16-bit inputs use the exact sRGB curve."
    }
    fn inputs(&self) -> &'static [PortSpec] {
        INPUTS
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUTPUTS
    }
    fn params(&self) -> &'static [ParamSpec] {
        &[]
    }
    fn eval(
        &self,
        inputs: &Inputs<'_>,
        _params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let l = lab_lightness(inputs.rgb("rgb")?, ctx)?;
        Ok(Outputs::new(vec![Value::Gray(Arc::new(l))]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::{CancelToken, Limits};

    fn run(img: RgbImage) -> Vec<f32> {
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
        lab_lightness(&img, &ctx).unwrap().into_vec()
    }

    fn rgb8(px: &[[u8; 3]]) -> RgbImage {
        RgbImage::Srgb8(Raster::from_vec(px.len(), 1, px.to_vec()).unwrap())
    }

    #[test]
    fn oracle_values_8_bit() {
        let l = run(rgb8(&[
            [255, 0, 0],
            [0, 255, 0],
            [0, 0, 255],
            [255, 255, 255],
            [0, 0, 0],
        ]));
        let want = [53.24, 87.73, 32.30, 100.0, 0.0];
        for (got, want) in l.iter().zip(want) {
            assert!((got * 100.0 - want).abs() <= 0.01, "{got} vs {want}");
        }
    }

    #[test]
    fn oracle_values_16_bit() {
        let m = u16::MAX;
        let img = RgbImage::Srgb16(
            Raster::from_vec(
                5,
                1,
                vec![[m, 0, 0], [0, m, 0], [0, 0, m], [m, m, m], [0, 0, 0]],
            )
            .unwrap(),
        );
        let want = [53.24, 87.73, 32.30, 100.0, 0.0];
        for (got, want) in run(img).iter().zip(want) {
            assert!((got * 100.0 - want).abs() <= 0.01, "{got} vs {want}");
        }
    }

    #[test]
    fn every_16_bit_gray_code_matches_the_exact_formula() {
        let px: Vec<[u16; 3]> = (0..=u16::MAX).map(|v| [v, v, v]).collect();
        let img = RgbImage::Srgb16(Raster::from_vec(px.len(), 1, px).unwrap());
        let mut worst = 0f64;
        for (v, got) in run(img).into_iter().enumerate() {
            let y = srgb_to_linear(v as f64 / 65535.0);
            let exact = lightness_exact(y);
            worst = worst.max((f64::from(got) * 100.0 - exact).abs());
        }
        assert!(worst < 1e-3, "worst error {worst} L*");
    }

    #[test]
    fn random_8_bit_colours_match_the_exact_formula() {
        let mut s = 12345u32;
        let px: Vec<[u8; 3]> = (0..100_000)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                let b = s.to_le_bytes();
                [b[1], b[2], b[3]]
            })
            .collect();
        let got = run(rgb8(&px));
        for (p, g) in px.iter().zip(got) {
            let y: f64 = (0..3)
                .map(|c| LUMA[c] * srgb_to_linear(f64::from(p[c]) / 255.0))
                .sum();
            let exact = lightness_exact(y);
            assert!((f64::from(g) * 100.0 - exact).abs() < 1e-3, "{p:?}");
        }
    }

    #[test]
    fn lab_oracle_values() {
        // Reference values (D65, sRGB; the last one computed independently in Python).
        let cases = [
            ([255u8, 0, 0], [53.24, 80.09, 67.20]),
            ([0, 255, 0], [87.73, -86.18, 83.18]),
            ([0, 0, 255], [32.30, 79.19, -107.86]),
            ([255, 255, 255], [100.0, 0.0, 0.0]),
            ([0, 0, 0], [0.0, 0.0, 0.0]),
            ([128, 64, 200], [41.885, 53.523, -60.358]),
        ];
        let px: Vec<[u8; 3]> = cases.iter().map(|c| c.0).collect();
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
        let lab = lab_image(&rgb8(&px), &ctx).unwrap();
        for ((p, want), got) in cases.iter().zip(lab.data()) {
            for c in 0..3 {
                assert!(
                    (f64::from(got[c]) - want[c]).abs() < 0.02,
                    "{p:?}: {got:?} vs {want:?}"
                );
            }
            let exact = srgb_to_lab(p.map(|v| f64::from(v) / 255.0));
            assert!((exact[0] - f64::from(got[0])).abs() < 1e-3);
        }
        // L* agrees with the lightness node.
        let l = run(rgb8(&px));
        for (g, lab) in l.iter().zip(lab.data()) {
            assert!((g * 100.0 - lab[0]).abs() < 1e-3);
        }
    }

    #[test]
    fn linear_float_input() {
        let img = RgbImage::Linear(Raster::from_vec(2, 1, vec![[0.18; 3], [1.0; 3]]).unwrap());
        let l = run(img);
        assert!((f64::from(l[0]) * 100.0 - lightness_exact(0.18)).abs() < 1e-3);
        assert!((l[1] - 1.0).abs() < 1e-6);
    }
}
