//! `plane_gradients` → Z_scene (paper §2.2, Eqs. 2–7, SPEC §5.8): the
//! flat-layered bas-relief. Every receding plane is a linear ramp in the
//! image distance to its vanishing line — the horizon for horizontal planes,
//! the vertical line through V for vertical ones, the line through V′ across
//! the user's direction for oblique ones — that **decreases** to 0 on that
//! line (the paper prints Eqs. 2 and 7 with "+"; with "+" the horizon would
//! be the nearest point instead of the background). Frontal planes are
//! constant.
//!
//! With `d(p)` the distance of `p` to the plane's vanishing line (positive
//! on the plane's side), a ramp is `G(p) = G_a · d(p) / d(a)` for one anchor
//! `a` of known height `G_a`; this is Eq. 2 with `S_grad = G₀ / |p₀ − V|`
//! rewritten, and Eqs. 4–5 when the anchor is a contact point. Anchors:
//!
//! - the main plane: `near_height` at its nearest pixel (farthest from its
//!   vanishing line);
//! - a slave: its contact point, with the height of its master's ramp there
//!   (Eq. 3 for frontal planes, Eqs. 4–5 for the others);
//! - a plane with a user G₀: the main plane's height at the user's point,
//!   placed at the plane's nearest pixel (Eqs. 6–7 for oblique planes).
//!
//! Planes are processed in tree-depth order, so a master is always done
//! before its slaves. Heights below 0 (pixels beyond a plane's vanishing
//! line) are clamped to 0; planes outside the tree stay at 0 and are listed.

use std::fmt::Write as _;
use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
};
use crate::raster::Raster;
use crate::scene::{Plane, PlaneClass, Scene};
use crate::value::{Labels, PortType, Stat, Value};

/// A plane's height function.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ramp {
    /// A frontal plane.
    Constant(f64),
    /// `max(0, k · (p − q)·n)`: 0 on the line through `q` across the unit `n`.
    Linear {
        /// Unit normal of the vanishing line, pointing to the plane's side.
        n: [f64; 2],
        /// A point of the vanishing line (V or V′).
        q: [f64; 2],
        /// Height per pixel of distance.
        k: f64,
    },
}

impl Ramp {
    /// The height at `p` (pixels), never below 0.
    pub fn at(&self, p: [f64; 2]) -> f64 {
        match *self {
            Ramp::Constant(g) => g.max(0.0),
            Ramp::Linear { n, q, k } => {
                (k * ((p[0] - q[0]) * n[0] + (p[1] - q[1]) * n[1])).max(0.0)
            }
        }
    }
}

/// The vanishing line of a receding plane: a point on it and its unit normal
/// towards the plane's side (before the oblique sign fix), or `None` for
/// frontal and unclassified planes.
pub fn vanishing_line(p: &Plane, v: [f64; 2]) -> Option<([f64; 2], [f64; 2])> {
    Some(match p.class {
        PlaneClass::HorizontalLower => (v, [0.0, 1.0]),
        PlaneClass::HorizontalUpper => (v, [0.0, -1.0]),
        PlaneClass::VerticalLeft => (v, [-1.0, 0.0]),
        PlaneClass::VerticalRight => (v, [1.0, 0.0]),
        PlaneClass::Oblique(_) => {
            let o = p.oblique?;
            let t = o.direction_deg.to_radians();
            // Degrees with y up; the raster's y runs down.
            (o.vp, [t.cos(), -t.sin()])
        }
        PlaneClass::Frontal | PlaneClass::Unclassified => return None,
    })
}

/// What [`plane_gradients`] found for one plane.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaneHeight {
    /// The segment's label.
    pub label: u32,
    /// Its height function, `None` when it could not be anchored.
    pub ramp: Option<Ramp>,
    /// How it was anchored, or why not.
    pub how: String,
}

/// The flat-layered height map of a scene built by `plane_tree` (see the
/// module doc); `near_height` is the main plane's height at its nearest pixel.
pub fn plane_gradients(
    scene: &Scene,
    labels: &Labels,
    near_height: f64,
) -> Result<(Raster<f32>, Vec<PlaneHeight>), NodeError> {
    let Some(main) = scene.main_plane else {
        return Err(NodeError::Invalid(
            "the scene has no main plane: connect classify_planes and plane_tree before plane_gradients"
                .into(),
        ));
    };
    let main_plane = scene.plane(main).ok_or_else(|| {
        NodeError::Invalid(format!(
            "the scene's main plane (label {main}) is not one of its planes"
        ))
    })?;
    if main_plane.depth != Some(0) {
        return Err(NodeError::Invalid(
            "the scene has no touching-plane tree: connect plane_tree before plane_gradients"
                .into(),
        ));
    }
    let v = scene.vanishing_point;
    // Each plane's vanishing line, and the extreme distances of its pixels.
    let lines: Vec<Option<([f64; 2], [f64; 2])>> = labels
        .segments
        .iter()
        .map(|s| scene.plane(s.label).and_then(|p| vanishing_line(p, v)))
        .collect();
    let extremes = distance_extremes(labels, &lines);
    let index_of = |label: u32| {
        labels
            .segments
            .binary_search_by_key(&label, |s| s.label)
            .ok()
    };
    let mut ramps: Vec<Option<Ramp>> = vec![None; labels.segments.len()];
    let mut out: Vec<PlaneHeight> = Vec::new();
    let mut order: Vec<&Plane> = scene.planes.iter().collect();
    order.sort_by_key(|p| (p.depth.unwrap_or(u32::MAX), p.label));
    for p in order {
        let Some(i) = index_of(p.label) else { continue };
        // Oblique planes: the normal points to the side holding more of the
        // plane; the standard classes know their side.
        let (lo, hi) = extremes[i];
        let (line, d_nearest) = match lines[i] {
            Some((q, n)) if matches!(p.class, PlaneClass::Oblique(_)) && -lo > hi => {
                (Some((q, [-n[0], -n[1]])), Some(-lo))
            }
            Some(l) => (Some(l), Some(hi)),
            None => (None, None),
        };
        let result: Result<(Ramp, String), String> = if p.depth.is_none() {
            Err("not in the touching-plane tree (see plane_tree's notes)".into())
        } else if p.label == main {
            match (line, d_nearest) {
                (Some((q, n)), Some(d)) if d > 0.0 => Ok((
                    Ramp::Linear {
                        n,
                        q,
                        k: near_height / d,
                    },
                    format!(
                        "main plane: {near_height:.3} at its nearest pixel, {d:.1} px from its vanishing line"
                    ),
                )),
                (Some(_), _) => {
                    return Err(NodeError::Invalid(format!(
                        "the main plane \"{}\" has no pixel on its side of its vanishing line (it is {} but lies beyond the horizon y = {:.1}); check the vanishing point or the main plane",
                        p.name,
                        p.class.name(),
                        v[1]
                    )));
                }
                (None, _) => {
                    return Err(NodeError::Invalid(format!(
                        "the main plane \"{}\" is {}, not a receding plane",
                        p.name,
                        p.class.name()
                    )));
                }
            }
        } else {
            anchor(p, scene, &ramps, &index_of, line, d_nearest)
        };
        match result {
            Ok((ramp, how)) => {
                ramps[i] = Some(ramp);
                out.push(PlaneHeight {
                    label: p.label,
                    ramp: Some(ramp),
                    how,
                });
            }
            Err(how) => out.push(PlaneHeight {
                label: p.label,
                ramp: None,
                how,
            }),
        }
    }
    out.sort_by_key(|h| h.label);
    let z = render(labels, &ramps);
    Ok((z, out))
}

/// The ramp of a non-main plane from its G₀ point or its contact.
fn anchor(
    p: &Plane,
    scene: &Scene,
    ramps: &[Option<Ramp>],
    index_of: &dyn Fn(u32) -> Option<usize>,
    line: Option<([f64; 2], [f64; 2])>,
    d_nearest: Option<f64>,
) -> Result<(Ramp, String), String> {
    let master = p.master.ok_or("has no master")?;
    let master_ramp = index_of(master)
        .and_then(|m| ramps[m])
        .ok_or("its master has no height yet")?;
    let master_name = scene.plane(master).map_or("?", |m| m.name.as_str());
    let (g, at, from) = if let Some(g0) = p.g0_point {
        (
            master_ramp.at(g0),
            None,
            format!(
                "G0 {:.3} read on the main plane at ({:.0}, {:.0})",
                master_ramp.at(g0),
                g0[0],
                g0[1]
            ),
        )
    } else {
        let c = p.contact.ok_or("has a master but no contact point")?;
        let g = master_ramp.at(c);
        (
            g,
            Some(c),
            format!(
                "{g:.3} inherited from {master_name} at ({:.0}, {:.0})",
                c[0], c[1]
            ),
        )
    };
    match (line, at) {
        (None, _) if p.class == PlaneClass::Frontal => {
            Ok((Ramp::Constant(g), format!("constant: {from}")))
        }
        (None, _) => Err(format!("is {} and has no vanishing line", p.class.name())),
        (Some((q, n)), Some(c)) => {
            let d = (c[0] - q[0]) * n[0] + (c[1] - q[1]) * n[1];
            if d.abs() < 0.5 {
                return Err(format!(
                    "its contact ({:.0}, {:.0}) lies on its own vanishing line, so it fixes no slope",
                    c[0], c[1]
                ));
            }
            Ok((
                Ramp::Linear { n, q, k: g / d },
                format!("ramp to 0 on its vanishing line: {from}"),
            ))
        }
        (Some((q, n)), None) => match d_nearest {
            Some(d) if d > 0.0 => Ok((
                Ramp::Linear { n, q, k: g / d },
                format!(
                    "ramp to 0 on its vanishing line: {from}, placed at its nearest pixel {d:.1} px from the line"
                ),
            )),
            _ => Err("has no pixel on its side of its vanishing line".into()),
        },
    }
}

/// Per segment, the smallest and largest signed distance of its pixel
/// centres to its vanishing line (`(0, 0)` without a line). Rows in fixed
/// chunks, merged by min/max: independent of the thread count.
fn distance_extremes(labels: &Labels, lines: &[Option<([f64; 2], [f64; 2])>]) -> Vec<(f64, f64)> {
    let r = &labels.raster;
    let (w, h) = r.size();
    let n = labels.segments.len();
    const CHUNK: usize = 64;
    let parts: Vec<Vec<(f64, f64)>> = (0..h.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut ext = vec![(f64::INFINITY, f64::NEG_INFINITY); n];
            for y in c * CHUNK..((c + 1) * CHUNK).min(h) {
                let row = r.row(y);
                let yc = y as f64 + 0.5;
                let mut x0 = 0;
                while x0 < w {
                    let l = row[x0];
                    let mut x1 = x0 + 1;
                    while x1 < w && row[x1] == l {
                        x1 += 1;
                    }
                    if let Ok(i) = labels.segments.binary_search_by_key(&l, |s| s.label)
                        && let Some((q, nn)) = lines[i]
                    {
                        for x in [x0, x1 - 1] {
                            let d = (x as f64 + 0.5 - q[0]) * nn[0] + (yc - q[1]) * nn[1];
                            ext[i].0 = ext[i].0.min(d);
                            ext[i].1 = ext[i].1.max(d);
                        }
                    }
                    x0 = x1;
                }
            }
            ext
        })
        .collect();
    let mut out = vec![(f64::INFINITY, f64::NEG_INFINITY); n];
    for p in parts {
        for (o, e) in out.iter_mut().zip(p) {
            o.0 = o.0.min(e.0);
            o.1 = o.1.max(e.1);
        }
    }
    out.into_iter()
        .map(|(a, b)| if a > b { (0.0, 0.0) } else { (a, b) })
        .collect()
}

/// Writes every pixel's height (0 for label 0 and unanchored planes).
fn render(labels: &Labels, ramps: &[Option<Ramp>]) -> Raster<f32> {
    let r = &labels.raster;
    let (w, h) = r.size();
    let mut z = Raster::filled(w, h, 0f32);
    z.par_rows_mut().for_each(|(y, out)| {
        let row = r.row(y);
        let yc = y as f64 + 0.5;
        let mut x0 = 0;
        while x0 < w {
            let l = row[x0];
            let mut x1 = x0 + 1;
            while x1 < w && row[x1] == l {
                x1 += 1;
            }
            let ramp = labels
                .segments
                .binary_search_by_key(&l, |s| s.label)
                .ok()
                .and_then(|i| ramps[i]);
            match ramp {
                Some(Ramp::Constant(g)) => out[x0..x1].fill(g.max(0.0) as f32),
                Some(Ramp::Linear { n, q, k }) => {
                    let base = k * (yc - q[1]) * n[1];
                    let step = k * n[0];
                    for (x, o) in (x0..x1).zip(&mut out[x0..x1]) {
                        let v = base + step * (x as f64 + 0.5 - q[0]);
                        *o = v.max(0.0) as f32;
                    }
                }
                None => {}
            }
            x0 = x1;
        }
    });
    z
}

/// The per-plane part of the report.
pub fn heights_report(scene: &Scene, heights: &[PlaneHeight]) -> String {
    let mut s = String::from("heights (Z_scene):\n");
    for h in heights {
        let name = scene.plane(h.label).map_or("?", |p| p.name.as_str());
        let _ = writeln!(s, "  {name:<24} {}", h.how);
    }
    s
}

/// The `plane_gradients` node.
pub struct PlaneGradients;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "scene",
        PortType::Scene,
        "the scene with its touching-plane tree",
    ),
    PortSpec::new("labels", PortType::Labels, "the segments"),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "z_scene",
    PortType::Height,
    "Z_scene, the flat-layered bas-relief (0 at the horizon)",
)];
const PARAMS: &[ParamSpec] = &[ParamSpec {
    name: "near_height",
    kind: ParamKind::Float {
        default: 1.0,
        min: 0.001,
        max: 1000.0,
        unit: "",
    },
    doc: "height of the main plane at its nearest pixel (G0 of Eq. 2); every other height follows from it",
}];

impl Node for PlaneGradients {
    fn kind(&self) -> &'static str {
        "plane_gradients"
    }
    fn label(&self) -> &'static str {
        "Plane gradients"
    }
    fn category(&self) -> &'static str {
        "Scene"
    }
    fn doc(&self) -> &'static str {
        "Z_scene, the flat-layered bas-relief (paper §2.2, Eqs. 2-7): receding planes are \
         linear ramps decreasing to 0 on their vanishing line (horizon, vertical line, or V' \
         with a direction), anchored by G0 or by the height inherited from their master at \
         the contact point, master before slave; frontal planes are constant."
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
        let scene = inputs.scene("scene")?;
        let labels = inputs.labels("labels")?;
        scene.check_labels(labels, "labels")?;
        ctx.progress(0.0)?;
        let (z, heights) = plane_gradients(scene, labels, params.float("near_height")?)?;
        let unanchored: Vec<&str> = heights
            .iter()
            .filter(|h| h.ramp.is_none())
            .filter_map(|h| scene.plane(h.label).map(|p| p.name.as_str()))
            .collect();
        let mut report = scene.report();
        report.push_str(&heights_report(scene, &heights));
        if !unanchored.is_empty() {
            let _ = writeln!(
                report,
                "note: {} plane(s) have no height and stay at 0: {}",
                unanchored.len(),
                unanchored.join(", ")
            );
        }
        let max = z.data().iter().copied().fold(0f32, f32::max);
        Ok(Outputs::new(vec![Value::Height(Arc::new(z))])
            .with_stat("unanchored", Stat::Int(unanchored.len() as i64))
            .with_stat("max_height", Stat::Float(f64::from(max)))
            .with_stat("report", Stat::Text(report)))
    }
}

#[cfg(test)]
mod tests;
