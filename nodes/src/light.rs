//! `light` (paper §2.3.3): the unit light vector `L` for shape from shading.
//!
//! The paper lets the user set `L` with three sliders while a sphere shaded
//! with that light is shown next to the painting (Fig. 12). `manual` mode is
//! that: `direction` is normalised, and must point towards the viewer
//! (`lz > 0`, SPEC §2). `estimate` mode reads the light off a segment the
//! user knows to be (roughly) a sphere, `region`: a circle fitted to the
//! segment's outline (algebraic least squares on the crack midpoints, the
//! image border excluded) gives every pixel inside a sphere normal `N`, and
//! least squares `Υ ≈ a + N·(ρL)` over the lit pixels — those the current
//! estimate lights, refined a few times — gives `ρL`, hence `L` and the
//! albedo ρ; `a` absorbs ambient light (the `L_d` of Eq. 10).
//!
//! Frames: pixel rows run down, normals and `L` use the paper's frame
//! (`y` up), converted with [`normal_from_image_frame`].

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec, param_error,
};
use crate::raster::Raster;
use crate::segments;
use crate::value::{Labels, PortType, Stat, Value, normal_from_image_frame};

/// A validated unit light vector from `direction`.
pub fn unit_light(direction: [f64; 3]) -> Result<[f32; 3], String> {
    let [x, y, z] = direction;
    let n = (x * x + y * y + z * z).sqrt();
    if !n.is_finite() || n == 0.0 {
        return Err(format!(
            "is ({x}, {y}, {z}), which has no direction: give a non-zero vector with z > 0"
        ));
    }
    if z <= 0.0 {
        return Err(format!(
            "is ({x}, {y}, {z}), which points away from the viewer: z must be > 0"
        ));
    }
    Ok([(x / n) as f32, (y / n) as f32, (z / n) as f32])
}

/// A circle `(cx, cy, r)` fitted to points by algebraic least squares (Kåsa).
pub fn fit_circle(points: &[[f64; 2]]) -> Option<(f64, f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    // Centre the data for conditioning.
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0] / n, a.1 + p[1] / n));
    let mut m = [[0.0; 3]; 3];
    let mut rhs = [0.0; 3];
    for p in points {
        let (x, y) = (p[0] - mx, p[1] - my);
        let row = [x, y, 1.0];
        let t = -(x * x + y * y);
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += row[i] * row[j];
            }
            rhs[i] += row[i] * t;
        }
    }
    let [d, e, f] = solve::<3>(m, rhs)?;
    let (cx, cy) = (-d / 2.0, -e / 2.0);
    let r2 = cx * cx + cy * cy - f;
    (r2 > 0.0).then(|| (cx + mx, cy + my, r2.sqrt()))
}

/// Solves `m · x = rhs` by Gaussian elimination with partial pivoting.
fn solve<const N: usize>(mut m: [[f64; N]; N], mut rhs: [f64; N]) -> Option<[f64; N]> {
    let scale = m.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
    for c in 0..N {
        let p = (c..N).max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))?;
        if m[p][c].abs() <= 1e-12 * scale {
            return None;
        }
        m.swap(c, p);
        rhs.swap(c, p);
        let pivot = m[c];
        for r in c + 1..N {
            let k = m[r][c] / pivot[c];
            for (a, b) in m[r][c..].iter_mut().zip(&pivot[c..]) {
                *a -= k * b;
            }
            rhs[r] -= k * rhs[c];
        }
    }
    let mut x = [0.0; N];
    for r in (0..N).rev() {
        let s: f64 = (r + 1..N).map(|j| m[r][j] * x[j]).sum();
        x[r] = (rhs[r] - s) / m[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The result of [`estimate_light`].
#[derive(Clone, Debug, PartialEq)]
pub struct LightEstimate {
    /// Unit light vector, paper frame.
    pub light: [f32; 3],
    /// Fitted albedo ρ = |ρL|.
    pub albedo: f64,
    /// Fitted ambient term `a`.
    pub ambient: f64,
    /// The fitted circle: centre (pixels) and radius.
    pub circle: (f64, f64, f64),
    /// Pixels in the final fit.
    pub pixels: usize,
    /// RMS residual of the fit.
    pub rms: f64,
}

/// Estimates the light from segment `label` of `labels`, assumed a sphere
/// lit by one distant light (Lambertian) plus ambient light.
pub fn estimate_light(
    gray: &Raster<f32>,
    labels: &Labels,
    label: u32,
) -> Result<LightEstimate, String> {
    let (w, h) = gray.size();
    let lab = &labels.raster;
    let inside = |x: isize, y: isize| {
        x >= 0
            && y >= 0
            && (x as usize) < w
            && (y as usize) < h
            && *lab.at(x as usize, y as usize) == label
    };
    // Crack midpoints between the segment and other labels (not the image border).
    let mut outline = Vec::new();
    for y in 0..h as isize {
        for x in 0..w as isize {
            if !inside(x, y) {
                continue;
            }
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                let in_image = nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h;
                if in_image && !inside(nx, ny) {
                    outline.push([
                        x as f64 + 0.5 + 0.5 * dx as f64,
                        y as f64 + 0.5 + 0.5 * dy as f64,
                    ]);
                }
            }
        }
    }
    let (cx, cy, r) = fit_circle(&outline)
        .ok_or("has no outline a circle can be fitted to (too small, or only the image border)")?;
    // Sphere normals of the pixels well inside the circle.
    let mut samples = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if *lab.at(x, y) != label {
                continue;
            }
            let (u, v) = ((x as f64 + 0.5 - cx) / r, (y as f64 + 0.5 - cy) / r);
            let rr = u * u + v * v;
            if rr >= 0.95 * 0.95 {
                continue;
            }
            let n = normal_from_image_frame([u as f32, v as f32, (1.0 - rr).sqrt() as f32]);
            let g = gray.at(x, y);
            if g.is_finite() {
                samples.push((n.map(f64::from), f64::from(*g)));
            }
        }
    }
    if samples.len() < 20 {
        return Err(format!(
            "has only {} pixels inside its fitted circle (centre ({cx:.1}, {cy:.1}), radius {r:.1}): \
             pick a larger, rounder segment",
            samples.len()
        ));
    }
    // Lit pixels: first the brighter half, then those the estimate lights.
    let mut sorted: Vec<f64> = samples.iter().map(|s| s.1).collect();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let mut lit: Vec<bool> = samples.iter().map(|s| s.1 >= median).collect();
    let mut fit = [0.0; 4];
    for _ in 0..6 {
        let mut m = [[0.0; 4]; 4];
        let mut rhs = [0.0; 4];
        for ((n, g), _) in samples.iter().zip(&lit).filter(|(_, l)| **l) {
            let row = [1.0, n[0], n[1], n[2]];
            for i in 0..4 {
                for j in 0..4 {
                    m[i][j] += row[i] * row[j];
                }
                rhs[i] += row[i] * g;
            }
        }
        fit = solve::<4>(m, rhs)
            .ok_or("gives a degenerate fit (the lit pixels do not span a sphere)")?;
        let b = [fit[1], fit[2], fit[3]];
        let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        let next: Vec<bool> = samples
            .iter()
            .map(|(n, _)| n[0] * b[0] + n[1] * b[1] + n[2] * b[2] > 0.05 * nb)
            .collect();
        if next == lit {
            break;
        }
        lit = next;
    }
    let b = [fit[1], fit[2], fit[3]];
    let rho = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    let light = unit_light(b).map_err(|_| {
        format!(
            "gives a light ({:.3}, {:.3}, {:.3}) pointing away from the viewer: is the segment really \
             a lit sphere?",
            b[0], b[1], b[2]
        )
    })?;
    let (mut sse, mut count) = (0.0, 0usize);
    for ((n, g), _) in samples.iter().zip(&lit).filter(|(_, l)| **l) {
        let e = g - (fit[0] + n[0] * b[0] + n[1] * b[1] + n[2] * b[2]);
        sse += e * e;
        count += 1;
    }
    Ok(LightEstimate {
        light,
        albedo: rho,
        ambient: fit[0],
        circle: (cx, cy, r),
        pixels: count,
        rms: (sse / count.max(1) as f64).sqrt(),
    })
}

/// The `light` node.
pub struct Light;

const INPUTS: &[PortSpec] = &[
    PortSpec::optional("gray", PortType::Gray, "brightness (estimate mode)"),
    PortSpec::optional("labels", PortType::Labels, "the segments (estimate mode)"),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "light",
    PortType::Light,
    "unit vector towards the light, paper frame (y up), lz > 0",
)];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "mode",
        kind: ParamKind::Choice {
            default: "manual",
            choices: &["manual", "estimate"],
        },
        doc: "manual: use `direction`; estimate: fit a lit sphere to segment `region`",
    },
    ParamSpec {
        name: "direction",
        kind: ParamKind::Vec3 {
            default: [0.0, 0.0, 1.0],
        },
        doc: "light direction (x right, y up, z to the viewer), normalised; z must be > 0",
    },
    ParamSpec {
        name: "region",
        kind: ParamKind::Text { default: "" },
        doc: "estimate mode: the segment (name or label) that is a lit sphere",
    },
];

impl Node for Light {
    fn kind(&self) -> &'static str {
        "light"
    }
    fn label(&self) -> &'static str {
        "Light direction"
    }
    fn category(&self) -> &'static str {
        "Volume"
    }
    fn doc(&self) -> &'static str {
        "The unit light vector for shape from shading (paper §2.3.3): set by hand (three \
         components, normalised, z > 0), or estimated from a segment that is a lit sphere \
         (circle fit to its outline, then least squares on its shading)."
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
        _ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        if params.text("mode")? != "estimate" {
            let l =
                unit_light(params.vec3("direction")?).map_err(|m| param_error("direction", m))?;
            return Ok(Outputs::new(vec![Value::Light(l)]));
        }
        let need = |port: &str| NodeError::Input {
            port: port.to_string(),
            message: "is not connected, and estimate mode needs it".to_string(),
        };
        let gray = inputs.gray_opt("gray")?.ok_or_else(|| need("gray"))?;
        let labels = inputs.labels_opt("labels")?.ok_or_else(|| need("labels"))?;
        crate::check::same_size("labels", labels.raster.size(), "gray", gray.size())?;
        let region = params.text("region")?;
        if region.trim().is_empty() {
            return Err(param_error(
                "region",
                format!(
                    "is empty, and estimate mode needs the segment that is a lit sphere (its \
                     name or label); known segments: {}",
                    segments::known_names(labels)
                ),
            ));
        }
        let seg = segments::find_segment(labels, "region", region)?;
        let est = estimate_light(gray, labels, seg.label)
            .map_err(|m| param_error("region", format!("\"{}\" {m}", seg.name)))?;
        let (cx, cy, r) = est.circle;
        let [lx, ly, lz] = est.light;
        Ok(Outputs::new(vec![Value::Light(est.light)])
            .with_stat(
                "estimate",
                Stat::Text(format!(
                    "L = ({lx:.4}, {ly:.4}, {lz:.4}) from \"{}\": circle centre ({cx:.1}, {cy:.1}) \
                     radius {r:.1} px, albedo {:.3}, ambient {:.3}, {} lit pixels, rms {:.4}",
                    seg.name, est.albedo, est.ambient, est.pixels, est.rms
                )),
            )
            .with_stat("albedo", Stat::Float(est.albedo))
            .with_stat("rms", Stat::Float(est.rms)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::{CancelToken, Limits, ParamValue};
    use std::collections::BTreeMap;
    use std::sync::Arc;

    fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
        let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        let d: f64 = (0..3).map(|i| f64::from(a[i]) * b[i] / nb).sum();
        d.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// A Lambertian sphere of radius `r` at (cx, cy) with light `l` (paper
    /// frame), albedo `rho`, ambient `amb`, deterministic noise `noise`,
    /// on a background segment; part of it may be cut by the image border.
    fn render(
        w: usize,
        h: usize,
        c: (f64, f64, f64),
        l: [f64; 3],
        rho: f64,
        amb: f64,
        noise: f64,
    ) -> (Raster<f32>, Labels) {
        let nl = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        let l = l.map(|v| v / nl);
        let mut s = 99u32;
        let mut gray = Raster::filled(w, h, 0.3f32);
        let labels = Labels::from_raster(Raster::from_fn(w, h, |x, y| {
            let (u, v) = ((x as f64 + 0.5 - c.0) / c.2, (y as f64 + 0.5 - c.1) / c.2);
            if u * u + v * v >= 1.0 {
                return 1;
            }
            let n = [u, -v, (1.0 - u * u - v * v).sqrt()];
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let e = noise * ((s >> 8) as f64 / (1u32 << 24) as f64 - 0.5);
            let shade = (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0);
            *gray.at_mut(x, y) = (amb + rho * shade + e) as f32;
            2
        }));
        (gray, labels)
    }

    #[test]
    fn manual_direction_is_normalised_and_checked() {
        let l = unit_light([3.0, 0.0, 4.0]).unwrap();
        assert!((l[0] - 0.6).abs() < 1e-6 && (l[2] - 0.8).abs() < 1e-6);
        assert!(
            unit_light([0.0, 0.0, 0.0])
                .unwrap_err()
                .contains("no direction")
        );
        assert!(
            unit_light([1.0, 0.0, -0.1])
                .unwrap_err()
                .contains("away from the viewer")
        );
        assert!(unit_light([1.0, 0.0, 0.0]).is_err());
        assert!(unit_light([f64::NAN, 0.0, 1.0]).is_err());
    }

    #[test]
    fn circle_fit_recovers_a_circle() {
        let pts: Vec<[f64; 2]> = (0..50)
            .map(|i| {
                let t = i as f64 * 0.3;
                [10.0 + 7.0 * t.cos(), -4.0 + 7.0 * t.sin()]
            })
            .collect();
        let (cx, cy, r) = fit_circle(&pts).unwrap();
        assert!((cx - 10.0).abs() < 1e-9 && (cy + 4.0).abs() < 1e-9 && (r - 7.0).abs() < 1e-9);
        assert!(fit_circle(&pts[..2]).is_none());
    }

    #[test]
    fn estimates_the_light_of_a_rendered_sphere_within_two_degrees() {
        type Case = ([f64; 3], f64, f64, (f64, f64, f64));
        let cases: [Case; 4] = [
            ([0.0, 0.0, 1.0], 0.0, 0.0, (80.0, 80.0, 60.0)),
            ([0.5, 0.3, 0.81], 0.05, 0.02, (80.0, 80.0, 60.0)),
            ([-0.6, -0.4, 0.7], 0.1, 0.04, (90.0, 70.0, 45.0)),
            // Cut by the left border: the fit uses only the real outline.
            ([-0.3, 0.6, 0.74], 0.02, 0.02, (30.0, 80.0, 50.0)),
        ];
        for (l, amb, noise, c) in cases {
            let (gray, labels) = render(170, 160, c, l, 0.8, amb, noise);
            let est = estimate_light(&gray, &labels, 2).unwrap();
            let err = angle_deg(est.light, l);
            assert!(err <= 2.0, "light {l:?}: error {err:.3}° ({est:?})");
            assert!((est.circle.2 - c.2).abs() < 1.0, "{est:?}");
            assert!((est.albedo - 0.8).abs() < 0.05, "{est:?}");
        }
    }

    fn run(values: [ParamValue; 3], inputs: [Option<Value>; 2]) -> Result<Outputs, NodeError> {
        let files = BTreeMap::new();
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
        Light.eval(
            &Inputs::new(INPUTS, &inputs),
            &Params::new(PARAMS, &values, &files),
            &ctx,
        )
    }

    #[test]
    fn the_node_reports_bad_parameters_and_missing_inputs() {
        let text = |s: &str| ParamValue::Text(s.to_string());
        let err = run(
            [text("manual"), ParamValue::Vec3([0.0, 1.0, -1.0]), text("")],
            [None, None],
        );
        assert!(err.unwrap_err().to_string().contains("direction"));
        let err = run(
            [
                text("estimate"),
                ParamValue::Vec3([0.0, 0.0, 1.0]),
                text("ball"),
            ],
            [None, None],
        );
        assert!(err.unwrap_err().to_string().contains("`gray`"));
        let (gray, labels) = render(100, 100, (50.0, 50.0, 30.0), [0.3, 0.3, 0.9], 0.9, 0.0, 0.0);
        let inputs = [
            Some(Value::Gray(Arc::new(gray))),
            Some(Value::Labels(Arc::new(labels))),
        ];
        let err = run(
            [
                text("estimate"),
                ParamValue::Vec3([0.0, 0.0, 1.0]),
                text("ball"),
            ],
            inputs.clone(),
        );
        let msg = err.unwrap_err().to_string();
        assert!(msg.contains("ball") && msg.contains("segment_2"), "{msg}");
        let err = run(
            [
                text("estimate"),
                ParamValue::Vec3([0.0, 0.0, 1.0]),
                text(" "),
            ],
            inputs.clone(),
        );
        let msg = err.unwrap_err().to_string();
        assert!(
            msg.contains("`region` is empty") && msg.contains("segment_2"),
            "{msg}"
        );
        let out = run(
            [
                text("estimate"),
                ParamValue::Vec3([0.0, 0.0, 1.0]),
                text("segment_2"),
            ],
            inputs,
        )
        .unwrap();
        let Value::Light(l) = out.values[0] else {
            panic!()
        };
        assert!(angle_deg(l, [0.3, 0.3, 0.9]) < 2.0);
    }
}
