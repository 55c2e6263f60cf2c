//! `primitives` → Z_prim (paper §2.3, first part; SPEC §5.9): segments the
//! user marks as primitive solids get a hemispherical or half-cylindrical
//! height field.
//!
//! Blob analysis of each selected segment gives its area, perimeter,
//! centroid and second central moments (each pixel a unit square), hence
//! the major and minor axes (`4√λ` of the moment matrix's eigenvalues), the
//! orientation and the circularity `4πA/P²`. In `auto` mode a segment whose
//! elongation `√(λ₁/λ₂)` is at most `max_sphere_elongation` is sphere-like
//! (centre = centroid, radius = √(A/π)), otherwise cylinder-like (axis = the
//! major axis through the centroid, radius = √(3λ₂), the half-width of a
//! rectangle with those moments). For partly hidden objects the user gives
//! the geometry instead, in full-resolution painting pixels (`(0, 0)` is the
//! top-left corner of the image, pixel `(i, j)` covers `[i, i+1) × [j, j+1)`):
//! a sphere's centre and a point on its rim (without the rim point the
//! radius reaches the farthest pixel of the segment), or two points on a
//! cylinder's axis (the radius reaches the farthest pixel from the axis).
//!
//! Heights are normalised like Z_rough: a hemisphere of radius r has height
//! `√(1 − (d/r)²)`, 1 on its centre and 0 on its rim (a half-cylinder the
//! same across its axis), so the blend's λ_prim sets the relief depth.
//! Pixels of the segment outside the fitted circle or band are 0; pixels of
//! unselected segments are 0.

use std::collections::BTreeMap;
use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
    param_error,
};
use crate::raster::Raster;
use crate::segments;
use crate::value::{Labels, PortType, Stat, Value};

/// Blob measurements of one segment, in pixels (image frame, `y` down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    /// Pixel count.
    pub area: f64,
    /// Perimeter estimate: crack length × π/4 (unbiased for isotropic outlines).
    pub perimeter: f64,
    /// Centroid `(x, y)` (pixel centres at `i + 0.5`).
    pub centroid: [f64; 2],
    /// Eigenvalues of the second-moment matrix, `λ₁ ≥ λ₂`.
    pub lambda: [f64; 2],
    /// Direction of the major axis (unit vector, image frame).
    pub major_dir: [f64; 2],
}

impl Blob {
    /// Major axis length `4√λ₁`.
    pub fn major(&self) -> f64 {
        4.0 * self.lambda[0].sqrt()
    }
    /// Minor axis length `4√λ₂`.
    pub fn minor(&self) -> f64 {
        4.0 * self.lambda[1].sqrt()
    }
    /// `√(λ₁/λ₂)`: 1 for a disk, the aspect ratio for a rectangle.
    pub fn elongation(&self) -> f64 {
        (self.lambda[0] / self.lambda[1].max(1e-12)).sqrt()
    }
    /// `4πA/P²`: about 1 for a disk.
    pub fn circularity(&self) -> f64 {
        4.0 * std::f64::consts::PI * self.area / (self.perimeter * self.perimeter).max(1e-12)
    }
    /// Orientation of the major axis in degrees, counter-clockwise from `+x` as seen on screen.
    pub fn orientation_deg(&self) -> f64 {
        (-self.major_dir[1]).atan2(self.major_dir[0]).to_degrees()
    }
}

/// Blob analysis of the pixels of `labels` equal to `label` (`None` if it has none).
pub fn blob(labels: &Raster<u32>, label: u32) -> Option<Blob> {
    let (w, h) = labels.size();
    // Sums per row, combined in row order (deterministic).
    let rows: Vec<[f64; 7]> = labels
        .par_rows()
        .map(|(y, row)| {
            let mut s = [0.0f64; 7];
            for (x, &l) in row.iter().enumerate() {
                if l != label {
                    continue;
                }
                let (fx, fy) = (x as f64 + 0.5, y as f64 + 0.5);
                s[0] += 1.0;
                s[1] += fx;
                s[2] += fy;
                s[3] += fx * fx;
                s[4] += fy * fy;
                s[5] += fx * fy;
                let cracks = [
                    x == 0 || row[x - 1] != label,
                    x + 1 == w || row[x + 1] != label,
                    y == 0 || *labels.at(x, y - 1) != label,
                    y + 1 == h || *labels.at(x, y + 1) != label,
                ];
                s[6] += cracks.iter().filter(|&&c| c).count() as f64;
            }
            s
        })
        .collect();
    let mut s = [0.0f64; 7];
    for r in rows {
        s.iter_mut().zip(r).for_each(|(a, b)| *a += b);
    }
    let n = s[0];
    if n == 0.0 {
        return None;
    }
    let (cx, cy) = (s[1] / n, s[2] / n);
    // Each pixel a unit square: its own variance 1/12 per axis.
    let mxx = s[3] / n - cx * cx + 1.0 / 12.0;
    let myy = s[4] / n - cy * cy + 1.0 / 12.0;
    let mxy = s[5] / n - cx * cy;
    let tr = mxx + myy;
    let disc = (((mxx - myy) / 2.0).powi(2) + mxy * mxy).sqrt();
    let l1 = tr / 2.0 + disc;
    let l2 = (tr / 2.0 - disc).max(0.0);
    let theta = 0.5 * (2.0 * mxy).atan2(mxx - myy);
    Some(Blob {
        area: n,
        perimeter: s[6] * std::f64::consts::FRAC_PI_4,
        centroid: [cx, cy],
        lambda: [l1, l2],
        major_dir: [theta.cos(), theta.sin()],
    })
}

/// The solid given to a segment, in pixels of the raster being processed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Solid {
    /// A hemisphere: centre and radius.
    Sphere {
        /// Centre `(x, y)`.
        centre: [f64; 2],
        /// Radius.
        radius: f64,
    },
    /// A half-cylinder lying along the line through `a` and `b`.
    Cylinder {
        /// A point on the axis.
        a: [f64; 2],
        /// Another point on the axis.
        b: [f64; 2],
        /// Radius.
        radius: f64,
    },
}

/// The normalised height of `solid` at `(x, y)`: `√(1 − (d/r)²)`, 0 outside.
pub fn solid_height(solid: &Solid, x: f64, y: f64) -> f32 {
    let (d, r) = match *solid {
        Solid::Sphere { centre, radius } => ((x - centre[0]).hypot(y - centre[1]), radius),
        Solid::Cylinder { a, b, radius } => {
            let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
            let len = ux.hypot(uy).max(1e-12);
            (((x - a[0]) * uy - (y - a[1]) * ux).abs() / len, radius)
        }
    };
    if r <= 0.0 || d >= r {
        0.0
    } else {
        (1.0 - (d / r).powi(2)).sqrt() as f32
    }
}

/// The farthest distance from a segment pixel's corner-extended centre to
/// `dist(x, y)`: the pixel centre's distance plus half a pixel.
fn farthest(labels: &Raster<u32>, label: u32, dist: impl Fn(f64, f64) -> f64 + Sync) -> f64 {
    labels
        .par_rows()
        .map(|(y, row)| {
            row.iter()
                .enumerate()
                .filter(|(_, l)| **l == label)
                .map(|(x, _)| dist(x as f64 + 0.5, y as f64 + 0.5))
                .fold(0.0f64, f64::max)
        })
        .reduce(|| 0.0, f64::max)
        + 0.5
}

/// What the user asked for one segment.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Request {
    /// "auto", "sphere" or "cylinder".
    pub shape: Option<&'static str>,
    /// Sphere centre (pixels of the raster being processed).
    pub centre: Option<[f64; 2]>,
    /// A point on the sphere's rim.
    pub rim: Option<[f64; 2]>,
    /// Two points on the cylinder's axis.
    pub axis: Option<[[f64; 2]; 2]>,
}

/// Decides the solid of segment `label`, with a sentence saying why.
pub fn classify(
    labels: &Raster<u32>,
    label: u32,
    req: &Request,
    max_sphere_elongation: f64,
) -> Option<(Solid, String)> {
    let b = blob(labels, label)?;
    let facts = format!(
        "area {:.0} px, centroid ({:.1}, {:.1}), axes {:.1} × {:.1} px, orientation {:.1}°, \
         elongation {:.2}, circularity {:.2}",
        b.area,
        b.centroid[0],
        b.centroid[1],
        b.major(),
        b.minor(),
        b.orientation_deg(),
        b.elongation(),
        b.circularity()
    );
    if let Some(centre) = req.centre {
        let radius = match req.rim {
            Some(r) => (r[0] - centre[0]).hypot(r[1] - centre[1]),
            None => farthest(labels, label, |x, y| (x - centre[0]).hypot(y - centre[1])),
        };
        let how = if req.rim.is_some() {
            "centre and rim point given"
        } else {
            "centre given, radius to the farthest pixel"
        };
        return Some((
            Solid::Sphere { centre, radius },
            format!("sphere ({how}; radius {radius:.1} px; {facts})"),
        ));
    }
    if let Some([a, bb]) = req.axis {
        let (ux, uy) = (bb[0] - a[0], bb[1] - a[1]);
        let len = ux.hypot(uy).max(1e-12);
        let radius = farthest(labels, label, |x, y| {
            ((x - a[0]) * uy - (y - a[1]) * ux).abs() / len
        });
        return Some((
            Solid::Cylinder { a, b: bb, radius },
            format!("cylinder (axis given, radius to the farthest pixel {radius:.1} px; {facts})"),
        ));
    }
    let sphere = match req.shape.unwrap_or("auto") {
        "sphere" => true,
        "cylinder" => false,
        _ => b.elongation() <= max_sphere_elongation,
    };
    let why = match req.shape.unwrap_or("auto") {
        "auto" if sphere => format!(
            "auto: elongation {:.2} ≤ {max_sphere_elongation}",
            b.elongation()
        ),
        "auto" => format!(
            "auto: elongation {:.2} > {max_sphere_elongation}",
            b.elongation()
        ),
        s => format!("{s} as asked"),
    };
    let c = b.centroid;
    Some(if sphere {
        let radius = (b.area / std::f64::consts::PI).sqrt();
        (
            Solid::Sphere { centre: c, radius },
            format!("sphere ({why}; centre = centroid, radius √(A/π) = {radius:.1} px; {facts})"),
        )
    } else {
        let radius = (3.0 * b.lambda[1]).sqrt();
        let d = b.major_dir;
        (
            Solid::Cylinder {
                a: c,
                b: [c[0] + d[0], c[1] + d[1]],
                radius,
            },
            format!(
                "cylinder ({why}; axis = major axis through the centroid, radius √(3λ₂) = {radius:.1} px; {facts})"
            ),
        )
    })
}

/// Z_prim: every `(label, solid)` written on its segment's pixels; 0 elsewhere.
pub fn z_prim(labels: &Raster<u32>, solids: &[(u32, Solid)]) -> Raster<f32> {
    let (w, h) = labels.size();
    let mut out = Raster::filled(w, h, 0f32);
    if solids.is_empty() {
        return out;
    }
    let mut sorted: Vec<(u32, Solid)> = solids.to_vec();
    sorted.sort_by_key(|s| s.0);
    out.par_rows_mut().for_each(|(y, row)| {
        for (x, (o, &l)) in row.iter_mut().zip(labels.row(y)).enumerate() {
            if let Ok(i) = sorted.binary_search_by_key(&l, |s| s.0) {
                *o = solid_height(&sorted[i].1, x as f64 + 0.5, y as f64 + 0.5);
            }
        }
    });
    out
}

/// The `primitives` node.
pub struct Primitives;

const INPUTS: &[PortSpec] = &[PortSpec::new("labels", PortType::Labels, "the segments")];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "z_prim",
    PortType::Height,
    "Z_prim: hemispheres and half-cylinders, height 1 on the centre or axis",
)];
const POINT: ParamKind = ParamKind::Point {
    default: [0.0, 0.0],
};
const SHAPES: &[&str] = &["auto", "sphere", "cylinder"];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "shapes",
        kind: ParamKind::Map {
            value: &ParamKind::Choice {
                default: "auto",
                choices: SHAPES,
            },
        },
        doc: "the segments that are primitives: segment → auto (blob analysis decides), sphere or cylinder",
    },
    ParamSpec {
        name: "max_sphere_elongation",
        kind: ParamKind::Float {
            default: 1.5,
            min: 1.0,
            max: 10.0,
            unit: "",
        },
        doc: "auto: a segment whose major/minor axis ratio is at most this is a sphere, else a cylinder",
    },
    ParamSpec {
        name: "sphere_centre",
        kind: ParamKind::Map { value: &POINT },
        doc: "segment → sphere centre (full-resolution pixels), for partly hidden spheres",
    },
    ParamSpec {
        name: "sphere_rim",
        kind: ParamKind::Map { value: &POINT },
        doc: "segment → a point on the sphere's rim (an end of a diameter); needs sphere_centre",
    },
    ParamSpec {
        name: "cylinder_axis_a",
        kind: ParamKind::Map { value: &POINT },
        doc: "segment → a point on the cylinder's axis (full-resolution pixels); needs cylinder_axis_b",
    },
    ParamSpec {
        name: "cylinder_axis_b",
        kind: ParamKind::Map { value: &POINT },
        doc: "segment → a second point on the cylinder's axis",
    },
];

/// Resolves the segment names of a map parameter to labels.
fn resolve<'m>(
    labels: &Labels,
    params: &'m Params<'_>,
    name: &str,
) -> Result<BTreeMap<u32, &'m ParamValue>, NodeError> {
    let mut out = BTreeMap::new();
    for (seg, v) in params.map(name)? {
        let s = segments::find_segment(labels, name, seg)?;
        out.insert(s.label, v);
    }
    Ok(out)
}

fn point(v: &ParamValue, scale: f64) -> Option<[f64; 2]> {
    match v {
        ParamValue::Point(p) => Some([p[0] * scale, p[1] * scale]),
        _ => None,
    }
}

impl Node for Primitives {
    fn kind(&self) -> &'static str {
        "primitives"
    }
    fn label(&self) -> &'static str {
        "Primitives (Z_prim)"
    }
    fn category(&self) -> &'static str {
        "Volume"
    }
    fn doc(&self) -> &'static str {
        "Z_prim (paper §2.3): blob analysis (area, perimeter, centroid, second moments) classifies \
         the selected segments as sphere- or cylinder-like and writes a hemisphere or \
         half-cylinder of unit height on each; user points override for partly hidden objects."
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
        let labels = inputs.labels("labels")?;
        let shapes = resolve(labels, params, "shapes")?;
        let centres = resolve(labels, params, "sphere_centre")?;
        let rims = resolve(labels, params, "sphere_rim")?;
        let axis_a = resolve(labels, params, "cylinder_axis_a")?;
        let axis_b = resolve(labels, params, "cylinder_axis_b")?;
        // The first point parameter set names the error if the frame does not fit.
        let scale = match [
            ("sphere_centre", &centres),
            ("sphere_rim", &rims),
            ("cylinder_axis_a", &axis_a),
            ("cylinder_axis_b", &axis_b),
        ]
        .into_iter()
        .find(|(_, m)| !m.is_empty())
        {
            Some((param, _)) => ctx.point_scale(labels.raster.size(), param)?,
            None => ctx.scale,
        };
        let name = |l: u32| labels.name_of(l).unwrap_or("?").to_string();
        let mut selected: Vec<u32> = shapes
            .keys()
            .chain(centres.keys())
            .chain(rims.keys())
            .chain(axis_a.keys())
            .chain(axis_b.keys())
            .copied()
            .collect();
        selected.sort_unstable();
        selected.dedup();
        let max_el = params.float("max_sphere_elongation")?;
        let mut solids = Vec::new();
        let mut report = String::new();
        for (i, &l) in selected.iter().enumerate() {
            let shape = shapes.get(&l).and_then(|v| match v {
                ParamValue::Text(t) => SHAPES.iter().copied().find(|s| s == t),
                _ => None,
            });
            let centre = centres.get(&l).and_then(|v| point(v, scale));
            let rim = rims.get(&l).and_then(|v| point(v, scale));
            let a = axis_a.get(&l).and_then(|v| point(v, scale));
            let b = axis_b.get(&l).and_then(|v| point(v, scale));
            let seg = name(l);
            if rim.is_some() && centre.is_none() {
                return Err(param_error(
                    "sphere_centre",
                    format!(
                        "has no entry for \"{seg}\", which has a sphere_rim: give the centre too"
                    ),
                ));
            }
            if a.is_some() != b.is_some() {
                let missing = if a.is_some() {
                    "cylinder_axis_b"
                } else {
                    "cylinder_axis_a"
                };
                return Err(param_error(
                    missing,
                    format!("has no entry for \"{seg}\": a cylinder's axis needs both points"),
                ));
            }
            if centre.is_some() && a.is_some() {
                return Err(param_error(
                    "cylinder_axis_a",
                    format!(
                        "and sphere_centre both have an entry for \"{seg}\": it is a sphere or a cylinder, not both"
                    ),
                ));
            }
            if let (Some(a), Some(b)) = (a, b)
                && (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9
            {
                return Err(param_error(
                    "cylinder_axis_b",
                    format!(
                        "for \"{seg}\" equals cylinder_axis_a: the two axis points must differ"
                    ),
                ));
            }
            let conflict = match (shape, centre.is_some(), a.is_some()) {
                (Some("cylinder"), true, _) => Some(("sphere_centre", "cylinder")),
                (Some("sphere"), _, true) => Some(("cylinder_axis_a", "sphere")),
                _ => None,
            };
            if let Some((p, s)) = conflict {
                return Err(param_error(
                    p,
                    format!("has an entry for \"{seg}\", which `shapes` says is a {s}"),
                ));
            }
            let req = Request {
                shape,
                centre,
                rim,
                axis: a.zip(b).map(|(a, b)| [a, b]),
            };
            match classify(&labels.raster, l, &req, max_el) {
                Some((solid, why)) => {
                    report.push_str(&format!("{seg}: {why}\n"));
                    solids.push((l, solid));
                }
                None => report.push_str(&format!("{seg}: no pixels at this scale, skipped\n")),
            }
            ctx.progress((i + 1) as f32 / selected.len() as f32)?;
        }
        let z = z_prim(&labels.raster, &solids);
        Ok(Outputs::new(vec![Value::Height(Arc::new(z))])
            .with_stat("classification", Stat::Text(report))
            .with_stat("primitives", Stat::Int(solids.len() as i64)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::{CancelToken, Limits};

    fn raster(w: usize, h: usize, f: impl Fn(f64, f64) -> u32) -> Raster<u32> {
        Raster::from_fn(w, h, |x, y| f(x as f64 + 0.5, y as f64 + 0.5))
    }

    /// Worst |z − truth| over the segment's pixels where `keep` holds.
    fn worst(
        lab: &Raster<u32>,
        z: &Raster<f32>,
        label: u32,
        truth: impl Fn(f64, f64) -> f64,
        keep: impl Fn(f64, f64) -> bool,
    ) -> f64 {
        let mut w = 0f64;
        for y in 0..lab.height() {
            for x in 0..lab.width() {
                let (fx, fy) = (x as f64 + 0.5, y as f64 + 0.5);
                if *lab.at(x, y) == label && keep(fx, fy) {
                    w = w.max((f64::from(*z.at(x, y)) - truth(fx, fy)).abs());
                }
            }
        }
        w
    }

    fn hemi(d: f64, r: f64) -> f64 {
        (1.0 - (d / r).powi(2)).max(0.0).sqrt()
    }

    #[test]
    fn a_disk_is_a_sphere_with_the_analytic_hemisphere() {
        let (cx, cy, r) = (70.3, 64.8, 40.0);
        let lab = raster(
            150,
            130,
            |x, y| if (x - cx).hypot(y - cy) < r { 3 } else { 1 },
        );
        let (solid, why) = classify(&lab, 3, &Request::default(), 1.5).unwrap();
        assert!(why.starts_with("sphere (auto"), "{why}");
        let b = blob(&lab, 3).unwrap();
        assert!(
            (b.elongation() - 1.0).abs() < 0.02 && (b.circularity() - 1.0).abs() < 0.1,
            "{b:?}"
        );
        let z = z_prim(&lab, &[(3, solid)]);
        let err = worst(
            &lab,
            &z,
            3,
            |x, y| hemi((x - cx).hypot(y - cy), r),
            |x, y| (x - cx).hypot(y - cy) < 0.9 * r,
        );
        assert!(err < 0.01, "hemisphere error {err}");
        assert!(
            z.data()
                .iter()
                .zip(lab.data())
                .all(|(v, l)| *l == 3 || *v == 0.0)
        );
    }

    #[test]
    fn an_elongated_rectangle_is_a_cylinder_along_its_length() {
        // A tilted bar 160 × 30 px at 30°.
        let (cx, cy, t) = (100.0, 90.0, 30f64.to_radians());
        let (u, v) = ((t.cos(), -t.sin()), (t.sin(), t.cos()));
        let along = |x: f64, y: f64| (x - cx) * u.0 + (y - cy) * u.1;
        let across = |x: f64, y: f64| (x - cx) * v.0 + (y - cy) * v.1;
        let lab = raster(200, 180, |x, y| {
            if along(x, y).abs() < 80.0 && across(x, y).abs() < 15.0 {
                2
            } else {
                1
            }
        });
        let (solid, why) = classify(&lab, 2, &Request::default(), 1.5).unwrap();
        assert!(why.starts_with("cylinder (auto"), "{why}");
        let b = blob(&lab, 2).unwrap();
        assert!(
            (b.orientation_deg() - 30.0).abs() < 0.5,
            "{}",
            b.orientation_deg()
        );
        let z = z_prim(&lab, &[(2, solid)]);
        let err = worst(
            &lab,
            &z,
            2,
            |x, y| hemi(across(x, y), 15.0),
            |x, y| across(x, y).abs() < 0.9 * 15.0,
        );
        assert!(err < 0.02, "half-cylinder error {err}");
    }

    #[test]
    fn a_partly_hidden_sphere_needs_the_user_points() {
        // A disk of radius 50 whose right part is hidden by segment 5.
        let (cx, cy, r) = (90.0, 80.0, 50.0);
        let lab = raster(200, 160, |x, y| {
            if x > 110.0 && x < 190.0 {
                5
            } else if (x - cx).hypot(y - cy) < r {
                4
            } else {
                1
            }
        });
        let truth = |x: f64, y: f64| hemi((x - cx).hypot(y - cy), r);
        let inner = |x: f64, y: f64| (x - cx).hypot(y - cy) < 0.9 * r;
        // Auto: the centroid is off-centre and the heights are wrong.
        let (auto, _) = classify(
            &lab,
            4,
            &Request {
                shape: Some("sphere"),
                ..Request::default()
            },
            1.5,
        )
        .unwrap();
        let auto_err = worst(&lab, &z_prim(&lab, &[(4, auto)]), 4, truth, inner);
        assert!(auto_err > 0.2, "{auto_err}");
        // Centre and rim point given (here at half resolution, as a preview would).
        let labels = Labels::from_raster(lab.clone());
        let half = Labels::from_raster(raster(100, 80, |x, y| {
            *lab.at((2.0 * x) as usize, (2.0 * y) as usize)
        }));
        let mut centre = BTreeMap::new();
        centre.insert("segment_4".to_string(), ParamValue::Point([cx, cy]));
        let mut rim = BTreeMap::new();
        rim.insert("segment_4".to_string(), ParamValue::Point([cx - r, cy]));
        for (lbl, scale) in [(&labels, 1.0), (&half, 0.5)] {
            let values = vec![
                ParamValue::Map(BTreeMap::new()),
                ParamValue::Float(1.5),
                ParamValue::Map(centre.clone()),
                ParamValue::Map(rim.clone()),
                ParamValue::Map(BTreeMap::new()),
                ParamValue::Map(BTreeMap::new()),
            ];
            let out = eval(lbl, values, scale).unwrap();
            let Value::Height(z) = &out.values[0] else {
                panic!()
            };
            let s = scale;
            let err = worst(
                &lbl.raster,
                z,
                4,
                |x, y| truth(x / s, y / s),
                |x, y| inner(x / s, y / s),
            );
            assert!(err < 0.02, "scale {scale}: {err}");
        }
        // Only the centre: the radius reaches the farthest visible pixel.
        let (solid, _) = classify(
            &lab,
            4,
            &Request {
                centre: Some([cx, cy]),
                ..Request::default()
            },
            1.5,
        )
        .unwrap();
        let Solid::Sphere { radius, .. } = solid else {
            panic!()
        };
        assert!((radius - r).abs() < 1.0, "{radius}");
    }

    fn eval(labels: &Labels, values: Vec<ParamValue>, scale: f64) -> Result<Outputs, NodeError> {
        let inputs = [Some(Value::Labels(Arc::new(labels.clone())))];
        let files = BTreeMap::new();
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(scale, Limits::default(), &cancel, &|_| {});
        Primitives.eval(
            &Inputs::new(INPUTS, &inputs),
            &Params::new(PARAMS, &values, &files),
            &ctx,
        )
    }

    #[test]
    fn bad_annotations_are_clear_errors_and_stats_say_why() {
        let labels = Labels::from_raster(raster(60, 40, |x, _| if x < 30.0 { 1 } else { 2 }));
        let map =
            |k: &str, v: ParamValue| ParamValue::Map([(k.to_string(), v)].into_iter().collect());
        let empty = || ParamValue::Map(BTreeMap::new());
        let with = |i: usize, v: ParamValue| {
            let mut vals = vec![
                empty(),
                ParamValue::Float(1.5),
                empty(),
                empty(),
                empty(),
                empty(),
            ];
            vals[i] = v;
            vals
        };
        let text = |s: &str| ParamValue::Text(s.to_string());
        let e = eval(&labels, with(0, map("vase", text("sphere"))), 1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("vase") && e.contains("segment_1"), "{e}");
        let e = eval(
            &labels,
            with(3, map("segment_2", ParamValue::Point([1.0, 1.0]))),
            1.0,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("sphere_centre"), "{e}");
        let e = eval(
            &labels,
            with(4, map("segment_2", ParamValue::Point([1.0, 1.0]))),
            1.0,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("cylinder_axis_b"), "{e}");
        let out = eval(&labels, with(0, map("2", text("auto"))), 1.0).unwrap();
        let Some(Stat::Text(t)) = out.stats.get("classification") else {
            panic!()
        };
        assert!(
            t.starts_with("segment_2: ") && t.contains("elongation"),
            "{t}"
        );
        let Value::Height(z) = &out.values[0] else {
            panic!()
        };
        assert!(
            z.data()
                .iter()
                .all(|v| v.is_finite() && (0.0..=1.0).contains(v))
        );
        assert_eq!(*z.at(5, 20), 0.0, "unselected segments are 0");
    }
}
