//! `classify_planes` (paper §2.2, SPEC §5.6): the class of every segment's
//! plane. Frontal and oblique planes are the user's choice (`classes`); every
//! other segment is classified from where it meets the horizon `l_h` and the
//! vertical line `l_v` through V:
//!
//! - a segment with pixels on the horizon row is **vertical** (a horizontal
//!   plane can only meet the horizon at eye level, where it degenerates into
//!   the line itself), left or right by the side of V most of those pixels
//!   lie on;
//! - else one with pixels on the column of `l_v` is **horizontal**, upper
//!   above V, lower below;
//! - else the user must choose, and the report says so.
//!
//! One horizontal plane is the main plane, the root of the touching-plane
//! tree: `main_plane`, or by default the largest lower horizontal plane (the
//! floor). Oblique planes carry their vanishing point V′ (`oblique_vp`; type C
//! defaults to V, since a plane rotated about the view axis keeps it) and the
//! direction of their ramp (`oblique_direction_deg`).

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
    param_error,
};
use crate::plane_geometry::segment_geometry;
use crate::scene::{Oblique, ObliqueType, Plane, PlaneClass, Scene};
use crate::segments::find_segment;
use crate::value::{Labels, PortType, Stat, Value};

/// The user's annotations for [`classify_planes`], resolved to labels and in
/// pixels at the evaluated scale.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClassifyInput {
    /// Classes chosen by the user.
    pub classes: BTreeMap<u32, PlaneClass>,
    /// The main plane, if the user chose it.
    pub main_plane: Option<u32>,
    /// V′ of oblique planes.
    pub oblique_vp: BTreeMap<u32, [f64; 2]>,
    /// Ramp direction of oblique planes, degrees.
    pub oblique_direction_deg: BTreeMap<u32, f64>,
}

/// Classifies every segment of `labels` (see the module doc), replacing any
/// planes `scene` already had. Errors name the segment and the parameter.
pub fn classify_planes(
    scene: &Scene,
    labels: &Labels,
    input: &ClassifyInput,
) -> Result<Scene, NodeError> {
    let mut out = Scene::new(scene.size, scene.vanishing_point, scene.confidence);
    out.notes = scene.notes.clone();
    let (geo, _) = segment_geometry(labels, scene.vanishing_point);
    let [vx, vy] = scene.vanishing_point;
    let (w, h) = scene.size;
    let horizon_in = vy >= 0.0 && vy < h as f64;
    let vertical_in = vx >= 0.0 && vx < w as f64;
    let mut crossing_horizon = 0;
    for (seg, g) in labels.segments.iter().zip(&geo) {
        let (class, reason) = if let Some(&c) = input.classes.get(&seg.label) {
            (c, "set by the user".to_string())
        } else if g.crosses_horizon() {
            crossing_horizon += 1;
            let [l, r] = g.horizon;
            let side = if l >= r { "left" } else { "right" };
            let class = if l >= r {
                PlaneClass::VerticalLeft
            } else {
                PlaneClass::VerticalRight
            };
            let mostly = if l > 0 && r > 0 { "mostly " } else { "" };
            (
                class,
                format!(
                    "meets the horizon (y = {vy:.1}) {mostly}{side} of V ({l} px left, {r} px right)"
                ),
            )
        } else if g.crosses_vertical() {
            let [a, b] = g.vertical;
            if a >= b {
                (
                    PlaneClass::HorizontalUpper,
                    format!("meets the vertical line x = {vx:.1} above V, not the horizon"),
                )
            } else {
                (
                    PlaneClass::HorizontalLower,
                    format!("meets the vertical line x = {vx:.1} below V, not the horizon"),
                )
            }
        } else {
            (
                PlaneClass::Unclassified,
                "meets neither the horizon nor the vertical line through V: choose its class in `classes`"
                    .to_string(),
            )
        };
        let mut plane = Plane::new(seg.label, &seg.name, class, reason);
        plane.area = g.area;
        out.planes.push(plane);
    }
    resolve_obliques(&mut out, input)?;
    // The main plane.
    out.main_plane = match input.main_plane {
        Some(m) => {
            let p = out
                .planes
                .iter()
                .find(|p| p.label == m)
                .ok_or_else(|| param_error("main_plane", "names a segment with no pixels"))?;
            if !p.class.is_horizontal() {
                return Err(param_error(
                    "main_plane",
                    format!(
                        "names \"{}\", which is {} ({}); the main plane must be horizontal: set its class to horizontal_lower in `classes` or choose another segment",
                        p.name,
                        p.class.name(),
                        p.reason
                    ),
                ));
            }
            Some(m)
        }
        None => out
            .planes
            .iter()
            .filter(|p| p.class == PlaneClass::HorizontalLower)
            .max_by_key(|p| (p.area, std::cmp::Reverse(p.label)))
            .map(|p| p.label),
    };
    match out.main_plane {
        Some(m) => {
            if let Some(p) = out.planes.iter_mut().find(|p| p.label == m) {
                p.reason.push_str(if input.main_plane.is_some() {
                    "; the main plane (set by the user)"
                } else {
                    "; the main plane (the largest lower horizontal plane)"
                });
            }
        }
        None => out.notes.push(
            "no lower horizontal plane was found, so there is no main plane: classify the floor \
             as horizontal_lower in `classes` or name it in `main_plane`"
                .to_string(),
        ),
    }
    if !horizon_in {
        out.notes.push(format!(
            "the horizon (y = {vy:.1}) lies outside the picture: no segment crosses it, so none was classified vertical automatically"
        ));
    } else if crossing_horizon == 0 {
        out.notes.push(format!(
            "no segment left to classify crosses the horizon (y = {vy:.1}): none was classified vertical automatically"
        ));
    }
    if !vertical_in {
        out.notes.push(format!(
            "the vertical line through V (x = {vx:.1}) lies outside the picture: no segment crosses it"
        ));
    }
    let pending: Vec<&str> = out
        .planes
        .iter()
        .filter(|p| p.class == PlaneClass::Unclassified)
        .map(|p| p.name.as_str())
        .collect();
    if !pending.is_empty() {
        let note = format!(
            "{} segment(s) need a class from the user (`classes`): {}",
            pending.len(),
            pending.join(", ")
        );
        out.notes.push(note);
    }
    Ok(out)
}

/// Fills `Plane::oblique` from the user's V′ and directions.
fn resolve_obliques(out: &mut Scene, input: &ClassifyInput) -> Result<(), NodeError> {
    let v = out.vanishing_point;
    let mut notes = Vec::new();
    for p in &mut out.planes {
        let PlaneClass::Oblique(t) = p.class else {
            if input.oblique_vp.contains_key(&p.label) {
                notes.push(format!(
                    "`oblique_vp` for {} is ignored: it is {}, not oblique",
                    p.name,
                    p.class.name()
                ));
            }
            if input.oblique_direction_deg.contains_key(&p.label) {
                notes.push(format!(
                    "`oblique_direction_deg` for {} is ignored: it is {}, not oblique",
                    p.name,
                    p.class.name()
                ));
            }
            continue;
        };
        let vp = match (input.oblique_vp.get(&p.label), t) {
            (Some(&q), _) => q,
            (None, ObliqueType::C) => v,
            (None, _) => {
                return Err(param_error(
                    "oblique_vp",
                    format!(
                        "has no entry for \"{}\", which is {}: give its vanishing point V' in painting pixels (only type C defaults to V)",
                        p.name,
                        p.class.name()
                    ),
                ));
            }
        };
        let Some(&direction_deg) = input.oblique_direction_deg.get(&p.label) else {
            return Err(param_error(
                "oblique_direction_deg",
                format!(
                    "has no entry for \"{}\", which is {}: give the direction of its ramp in degrees (0 = along x, 90 = up)",
                    p.name,
                    p.class.name()
                ),
            ));
        };
        p.oblique = Some(Oblique { vp, direction_deg });
    }
    out.notes.extend(notes);
    Ok(())
}

/// The `classify_planes` node.
pub struct ClassifyPlanes;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "scene",
        PortType::Scene,
        "the scene with its vanishing point",
    ),
    PortSpec::new("labels", PortType::Labels, "the segments to classify"),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "scene",
    PortType::Scene,
    "the scene with every segment's plane class and the main plane",
)];
const CLASS: ParamKind = ParamKind::Choice {
    default: "frontal",
    choices: PlaneClass::USER_CHOICES,
};
const POINT: ParamKind = ParamKind::Point {
    default: [0.0, 0.0],
};
const DIRECTION: ParamKind = ParamKind::Float {
    default: 0.0,
    min: -360.0,
    max: 360.0,
    unit: "deg",
};
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "classes",
        kind: ParamKind::Map { value: &CLASS },
        doc: "segment → plane class chosen by the user (frontal and oblique planes; any class may be forced)",
    },
    ParamSpec {
        name: "main_plane",
        kind: ParamKind::Text { default: "" },
        doc: "the main (floor) plane, a horizontal segment; empty: the largest lower horizontal plane",
    },
    ParamSpec {
        name: "oblique_vp",
        kind: ParamKind::Map { value: &POINT },
        doc: "oblique segment → its vanishing point V' in painting pixels (type C defaults to V)",
    },
    ParamSpec {
        name: "oblique_direction_deg",
        kind: ParamKind::Map { value: &DIRECTION },
        doc: "oblique segment → direction of its ramp, degrees counter-clockwise from x with y up (0 = along x, 90 = up)",
    },
];

impl Node for ClassifyPlanes {
    fn kind(&self) -> &'static str {
        "classify_planes"
    }
    fn label(&self) -> &'static str {
        "Classify planes"
    }
    fn category(&self) -> &'static str {
        "Scene"
    }
    fn doc(&self) -> &'static str {
        "Plane classes (paper §2.2): frontal and oblique planes chosen by the user; segments \
         meeting the horizon are vertical (left/right of V), else those meeting the vertical \
         line through V horizontal (upper/lower); the rest are reported for the user. One \
         horizontal plane is the main plane (default: the largest lower one)."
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
        let mut input = ClassifyInput::default();
        for (name, v) in params.map("classes")? {
            let seg = find_segment(labels, "classes", name)?;
            let class = match v {
                ParamValue::Text(t) => PlaneClass::from_name(t),
                _ => None,
            }
            .ok_or_else(|| param_error("classes", format!("entry `{name}` is not a class")))?;
            input.classes.insert(seg.label, class);
        }
        let main = params.text("main_plane")?;
        let names: Vec<&str> = main
            .split([',', ';'])
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .collect();
        match names.as_slice() {
            [] => {}
            [one] => input.main_plane = Some(find_segment(labels, "main_plane", one)?.label),
            many => {
                return Err(param_error(
                    "main_plane",
                    format!(
                        "names {} segments ({}); the touching-plane tree has one root: name one main plane",
                        many.len(),
                        many.join(", ")
                    ),
                ));
            }
        }
        for (name, v) in params.map("oblique_vp")? {
            let seg = find_segment(labels, "oblique_vp", name)?;
            if let ParamValue::Point([x, y]) = v {
                let k = ctx.point_scale(labels.raster.size(), "oblique_vp")?;
                input.oblique_vp.insert(seg.label, [x * k, y * k]);
            }
        }
        for (name, v) in params.map("oblique_direction_deg")? {
            let seg = find_segment(labels, "oblique_direction_deg", name)?;
            if let ParamValue::Float(d) = v {
                input.oblique_direction_deg.insert(seg.label, *d);
            }
        }
        let out = classify_planes(scene, labels, &input)?;
        let count = |f: fn(PlaneClass) -> bool| out.planes.iter().filter(|p| f(p.class)).count();
        let unclassified = count(|c| c == PlaneClass::Unclassified) as i64;
        let vertical = count(PlaneClass::is_vertical) as i64;
        let horizontal = count(PlaneClass::is_horizontal) as i64;
        let report = out.report();
        Ok(Outputs::new(vec![Value::Scene(Arc::new(out))])
            .with_stat("vertical", Stat::Int(vertical))
            .with_stat("horizontal", Stat::Int(horizontal))
            .with_stat("unclassified", Stat::Int(unclassified))
            .with_stat("report", Stat::Text(report)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::scene_fixtures::{room, scene};

    fn class_of(s: &Scene, label: u32) -> PlaneClass {
        s.plane(label).unwrap().class
    }

    #[test]
    fn classifies_by_horizon_and_vertical_line() {
        let mut input = ClassifyInput::default();
        input.classes.insert(4, PlaneClass::Frontal);
        input.classes.insert(6, PlaneClass::Frontal);
        let s = classify_planes(&scene(), &room(), &input).unwrap();
        assert_eq!(class_of(&s, 1), PlaneClass::HorizontalLower);
        assert_eq!(class_of(&s, 2), PlaneClass::VerticalLeft);
        assert_eq!(class_of(&s, 3), PlaneClass::VerticalRight);
        assert_eq!(class_of(&s, 4), PlaneClass::Frontal);
        assert_eq!(class_of(&s, 5), PlaneClass::HorizontalUpper);
        assert_eq!(class_of(&s, 7), PlaneClass::Unclassified);
        assert_eq!(s.main_plane, Some(1));
        let r = s.report();
        assert!(r.contains("main plane: segment_1"), "{r}");
        assert!(r.contains("segment_7") && r.contains("need a class"), "{r}");
        assert!(s.plane(2).unwrap().reason.contains("left of V"));
        assert!(s.plane(4).unwrap().reason.contains("set by the user"));
    }

    #[test]
    fn without_user_classes_the_back_wall_crossing_the_horizon_is_vertical() {
        // The back wall meets the horizon row across V: it is classified
        // vertical by the rule, which is why the user marks it frontal.
        let s = classify_planes(&scene(), &room(), &ClassifyInput::default()).unwrap();
        assert!(class_of(&s, 4).is_vertical());
        assert!(s.plane(4).unwrap().reason.contains("mostly"));
    }

    #[test]
    fn main_plane_errors_are_clear() {
        let mut input = ClassifyInput {
            main_plane: Some(2),
            ..Default::default()
        };
        let e = classify_planes(&scene(), &room(), &input)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("main_plane") && e.contains("segment_2") && e.contains("vertical_left"),
            "{e}"
        );
        input.main_plane = Some(5);
        let s = classify_planes(&scene(), &room(), &input).unwrap();
        assert_eq!(
            s.main_plane,
            Some(5),
            "a ceiling may be chosen as the main plane"
        );
    }

    #[test]
    fn two_main_planes_are_refused_by_the_node() {
        let e = eval_node(&[(
            "main_plane",
            ParamValue::Text("segment_1, segment_5".into()),
        )])
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("main_plane") && e.contains("2 segments") && e.contains("segment_5"),
            "{e}"
        );
        let e = eval_node(&[("main_plane", ParamValue::Text("carpet".into()))])
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"carpet\"") && e.contains("segment_1"), "{e}");
    }

    #[test]
    fn no_segment_crossing_the_horizon_is_reported() {
        // V far above the picture: the horizon misses it; everything meeting
        // the vertical line is a lower horizontal plane, the rest unclassified.
        let s = Scene::new((40, 30), [20.0, -50.0], 1.0);
        let out = classify_planes(&s, &room(), &ClassifyInput::default()).unwrap();
        assert!(out.planes.iter().all(|p| !p.class.is_vertical()));
        assert!(
            out.notes
                .iter()
                .any(|n| n.contains("horizon") && n.contains("outside"))
        );
        assert_eq!(class_of(&out, 4), PlaneClass::HorizontalLower);
        // V inside, but every segment on the horizon row chosen by the user.
        let mut input = ClassifyInput::default();
        for l in 1..=7 {
            if [1, 2, 3, 4].contains(&l) {
                input.classes.insert(l, PlaneClass::Frontal);
            }
        }
        let out = classify_planes(&scene(), &room(), &input).unwrap();
        assert!(
            out.notes
                .iter()
                .any(|n| n.contains("no segment left to classify crosses the horizon")),
            "{:?}",
            out.notes
        );
        assert!(
            out.notes.iter().any(|n| n.contains("no main plane")),
            "{:?}",
            out.notes
        );
    }

    #[test]
    fn obliques_need_their_vanishing_point_and_direction() {
        let mut input = ClassifyInput::default();
        input.classes.insert(7, PlaneClass::Oblique(ObliqueType::A));
        let e = classify_planes(&scene(), &room(), &input)
            .unwrap_err()
            .to_string();
        assert!(e.contains("oblique_vp") && e.contains("segment_7"), "{e}");
        input.oblique_vp.insert(7, [-10.0, 5.0]);
        let e = classify_planes(&scene(), &room(), &input)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("oblique_direction_deg") && e.contains("segment_7"),
            "{e}"
        );
        input.oblique_direction_deg.insert(7, 30.0);
        let s = classify_planes(&scene(), &room(), &input).unwrap();
        assert_eq!(
            s.plane(7).unwrap().oblique,
            Some(Oblique {
                vp: [-10.0, 5.0],
                direction_deg: 30.0
            })
        );
        // Type C keeps V by default.
        let mut input = ClassifyInput::default();
        input.classes.insert(7, PlaneClass::Oblique(ObliqueType::C));
        input.oblique_direction_deg.insert(7, 45.0);
        input.oblique_direction_deg.insert(1, 45.0);
        let s = classify_planes(&scene(), &room(), &input).unwrap();
        assert_eq!(s.plane(7).unwrap().oblique.unwrap().vp, [20.0, 10.0]);
        assert!(
            s.notes
                .iter()
                .any(|n| n.contains("ignored") && n.contains("segment_1"))
        );
        assert!(s.report().contains("V' (20.0, 10.0)"));
    }

    fn eval_node(params: &[(&str, ParamValue)]) -> Result<Outputs, NodeError> {
        let inputs = [
            Some(Value::Scene(Arc::new(scene()))),
            Some(Value::Labels(Arc::new(room()))),
        ];
        let cancel = crate::node::CancelToken::new();
        crate::testing::eval_with(&ClassifyPlanes, &inputs, params, 1.0, &cancel)
    }

    #[test]
    fn the_node_maps_names_and_reports() {
        let mut classes = BTreeMap::new();
        classes.insert("segment_4".to_string(), ParamValue::Text("frontal".into()));
        classes.insert("6".to_string(), ParamValue::Text("frontal".into()));
        let out = eval_node(&[("classes", ParamValue::Map(classes))]).unwrap();
        assert_eq!(out.stats.get("unclassified"), Some(&Stat::Int(1)));
        assert_eq!(out.stats.get("vertical"), Some(&Stat::Int(2)));
        assert!(matches!(out.stats.get("report"), Some(Stat::Text(t)) if t.contains("frontal")));
        let mut bad = BTreeMap::new();
        bad.insert("window".to_string(), ParamValue::Text("frontal".into()));
        let e = eval_node(&[("classes", ParamValue::Map(bad))])
            .unwrap_err()
            .to_string();
        assert!(e.contains("classes") && e.contains("\"window\""), "{e}");
    }
}
