//! `plane_tree` (paper §2.2, SPEC §5.7): the master/slave tree of touching
//! planes, rooted at the main plane, built with petgraph.
//!
//! Each plane other than the main one gets a master (by default the main
//! plane; `masters` overrides) and a contact point shared with it, whose
//! height it will inherit:
//!
//! - a **frontal** plane touches by its lowest pixel (the centre of its lowest
//!   row; its highest row when the master is a ceiling); `contacts` overrides
//!   it, e.g. for a well that reaches below the floor;
//! - a **vertical** plane touches a horizontal master at the nearest corner of
//!   its bounding trapezoid on that master's side — the near end of the line
//!   through V along which wall and floor meet, found even when objects hide
//!   the wall's foot (paper Fig. 7);
//! - a **horizontal** plane other than the main one (a ceiling) touches, by
//!   default, the vertical plane it shares the longest border with, at the
//!   near corner of its own trapezoid on that wall's side;
//! - every other pair needs a user contact point (`contacts`);
//! - a plane that touches nothing visible gets a user G₀ picked on the main
//!   plane (`g0_points`); oblique planes always need one (or a contact).
//!
//! Bad input is an error naming the segments: a cycle in `masters`, a
//! contact outside both planes, a G₀ and a contact for the same plane, an
//! annotation on the main plane. Planes that stay unreachable from the root
//! (unclassified, or missing their annotation) are listed in the notes.

use std::collections::BTreeMap;
use std::sync::Arc;

use petgraph::graph::{DiGraph, NodeIndex};
use petgraph::visit::Bfs;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
    param_error,
};
use crate::plane_geometry::{Adjacency, SegmentGeometry, segment_geometry};
use crate::scene::{PlaneClass, Scene};
use crate::segments::find_segment;
use crate::value::{Labels, PortType, Stat, Value, WARNING_STAT};

/// The user's annotations for [`plane_tree`], resolved to labels, points in
/// pixels at the evaluated scale.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TreeInput {
    /// Slave → master.
    pub masters: BTreeMap<u32, u32>,
    /// Slave → contact point.
    pub contacts: BTreeMap<u32, [f64; 2]>,
    /// Plane → point on the main plane giving its G₀.
    pub g0_points: BTreeMap<u32, [f64; 2]>,
}

/// How far (pixels) a user contact may lie from the two planes it joins.
pub const CONTACT_SLACK_PX: isize = 2;

/// The bounding trapezoid of a receding plane: `[near_bottom, near_top,
/// far_top, far_bottom]` for vertical planes, `[near_left, near_right,
/// far_right, far_left]` for horizontal ones. `None` for other classes or
/// when the plane has no pixels on its side of V.
pub fn trapezoid(class: PlaneClass, g: &SegmentGeometry, vp: [f64; 2]) -> Option<[[f64; 2]; 4]> {
    let [vx, vy] = vp;
    match class {
        PlaneClass::VerticalLeft | PlaneClass::VerticalRight => {
            let right = class == PlaneClass::VerticalRight;
            let e = g.side_slopes[usize::from(right)];
            if e.is_empty() {
                return None;
            }
            let x = |d: f64| if right { vx + d } else { vx - d };
            let (dn, df) = (e.far_v, e.near_v);
            Some([
                [x(dn), vy + e.max * dn],
                [x(dn), vy + e.min * dn],
                [x(df), vy + e.min * df],
                [x(df), vy + e.max * df],
            ])
        }
        PlaneClass::HorizontalLower | PlaneClass::HorizontalUpper => {
            let lower = class == PlaneClass::HorizontalLower;
            let e = g.level_slopes[usize::from(lower)];
            if e.is_empty() {
                return None;
            }
            let y = |d: f64| if lower { vy + d } else { vy - d };
            let (dn, df) = (e.far_v, e.near_v);
            Some([
                [vx + e.min * dn, y(dn)],
                [vx + e.max * dn, y(dn)],
                [vx + e.max * df, y(df)],
                [vx + e.min * df, y(df)],
            ])
        }
        _ => None,
    }
}

/// Builds the touching-plane tree of a classified `scene` (see the module
/// doc): fills every plane's trapezoid, master, contact or G₀ point, and
/// depth, and notes the planes left unreachable.
pub fn plane_tree(scene: &Scene, labels: &Labels, input: &TreeInput) -> Result<Scene, NodeError> {
    if scene.planes.is_empty() {
        return Err(NodeError::Invalid(
            "the scene has no plane classes: connect classify_planes before plane_tree".into(),
        ));
    }
    let Some(main) = scene.main_plane else {
        return Err(NodeError::Invalid(
            "the scene has no main plane, so the tree has no root: classify the floor as \
             horizontal_lower or name it in classify_planes' `main_plane`"
                .into(),
        ));
    };
    let mut out = scene.clone();
    let vp = scene.vanishing_point;
    let (geo, adj) = segment_geometry(labels, vp);
    let geo_of = |label: u32| {
        labels
            .segments
            .iter()
            .position(|s| s.label == label)
            .map(|i| &geo[i])
    };
    let name = |label: u32| -> String {
        scene
            .plane(label)
            .map_or_else(|| format!("label {label}"), |p| p.name.clone())
    };
    let class_of = |label: u32| scene.plane(label).map(|p| p.class);
    for p in &mut out.planes {
        p.master = None;
        p.contact = None;
        p.depth = None;
        p.g0_point = None;
        p.trapezoid = geo_of(p.label).and_then(|g| trapezoid(p.class, g, vp));
    }
    // Annotations on the main plane or on unknown planes.
    for (what, map) in [
        ("masters", input.masters.keys().copied().collect::<Vec<_>>()),
        ("contacts", input.contacts.keys().copied().collect()),
        ("g0_points", input.g0_points.keys().copied().collect()),
    ] {
        for l in map {
            if l == main {
                return Err(param_error(
                    what,
                    format!(
                        "has an entry for \"{}\", the main plane: it is the root of the tree and touches nothing",
                        name(l)
                    ),
                ));
            }
            if scene.plane(l).is_none() {
                return Err(param_error(
                    what,
                    format!("names label {l}, which is not a plane of the scene"),
                ));
            }
        }
    }
    for (&l, &m) in &input.masters {
        if l == m {
            return Err(param_error(
                "masters",
                format!("makes \"{}\" its own master (a cycle)", name(l)),
            ));
        }
        if input.g0_points.contains_key(&l) {
            return Err(param_error(
                "g0_points",
                format!(
                    "conflicts with `masters` for \"{}\": a plane either touches a master or gets a G0 point, not both",
                    name(l)
                ),
            ));
        }
    }
    for &l in input.contacts.keys() {
        if input.g0_points.contains_key(&l) {
            return Err(param_error(
                "g0_points",
                format!(
                    "conflicts with `contacts` for \"{}\": a plane either touches a master or gets a G0 point, not both",
                    name(l)
                ),
            ));
        }
    }
    // Edges master → slave.
    let mut edges: Vec<(u32, u32)> = Vec::new();
    let mut notes = Vec::new();
    for i in 0..out.planes.len() {
        let (label, class) = (out.planes[i].label, out.planes[i].class);
        if label == main {
            continue;
        }
        if let Some(&g0) = input.g0_points.get(&label) {
            let p = &mut out.planes[i];
            p.master = Some(main);
            p.g0_point = Some(g0);
            p.reason
                .push_str("; G0 picked on the main plane by the user");
            edges.push((main, label));
            continue;
        }
        let user_master = input.masters.get(&label).copied();
        let master = user_master.unwrap_or(main);
        let master_class = class_of(master).unwrap_or(PlaneClass::Unclassified);
        let auto = auto_contact(
            class,
            master,
            master_class,
            user_master.is_some(),
            geo_of(label),
            out.planes[i].trapezoid,
            label,
            &adj,
            scene,
        );
        let (master, contact, how) = match (input.contacts.get(&label), auto) {
            (Some(&c), _) => {
                check_contact(labels, label, master, c, &name)?;
                (master, c, "contact set by the user".to_string())
            }
            (None, Ok((m, c, how))) => (m, c, how),
            (None, Err(why)) => {
                if user_master.is_some() {
                    return Err(param_error(
                        "contacts",
                        format!(
                            "has no entry for \"{}\", whose master is \"{}\": {why}",
                            name(label),
                            name(master)
                        ),
                    ));
                }
                notes.push(format!("{} is not in the tree: {why}", name(label)));
                continue;
            }
        };
        let p = &mut out.planes[i];
        p.master = Some(master);
        p.contact = Some(contact);
        p.reason.push_str("; ");
        p.reason.push_str(&how);
        edges.push((master, label));
    }
    // The tree with petgraph: cycles are errors, depths by breadth-first search.
    let mut graph: DiGraph<u32, ()> = DiGraph::new();
    let index: BTreeMap<u32, NodeIndex> = out
        .planes
        .iter()
        .map(|p| (p.label, graph.add_node(p.label)))
        .collect();
    for &(m, s) in &edges {
        if let (Some(&a), Some(&b)) = (index.get(&m), index.get(&s)) {
            graph.add_edge(a, b, ());
        }
    }
    for scc in petgraph::algo::tarjan_scc(&graph) {
        if scc.len() > 1 {
            let mut names: Vec<String> = scc.iter().map(|&n| name(graph[n])).collect();
            names.sort();
            return Err(param_error(
                "masters",
                format!(
                    "makes a cycle: {} are each other's masters, so none of them reaches the main plane",
                    names.join(", ")
                ),
            ));
        }
    }
    let mut depth: BTreeMap<u32, u32> = BTreeMap::new();
    depth.insert(main, 0);
    let mut bfs = Bfs::new(&graph, index[&main]);
    while let Some(n) = bfs.next(&graph) {
        let l = graph[n];
        let d = depth.get(&l).copied().unwrap_or(0);
        for s in graph.neighbors(n) {
            depth.insert(graph[s], d + 1);
        }
    }
    let mut unreachable = Vec::new();
    for p in &mut out.planes {
        p.depth = depth.get(&p.label).copied();
        if p.depth.is_none() && p.master.is_some() {
            unreachable.push(format!(
                "{} (master {})",
                p.name,
                name(p.master.unwrap_or(0))
            ));
        }
    }
    out.notes.extend(notes);
    if !unreachable.is_empty() {
        out.notes.push(format!(
            "not reachable from the main plane through their masters: {}",
            unreachable.join(", ")
        ));
    }
    Ok(out)
}

/// The automatic master and contact of a plane, or why there is none.
#[allow(clippy::too_many_arguments)]
fn auto_contact(
    class: PlaneClass,
    master: u32,
    master_class: PlaneClass,
    user_master: bool,
    g: Option<&SegmentGeometry>,
    trap: Option<[[f64; 2]; 4]>,
    label: u32,
    adj: &Adjacency,
    scene: &Scene,
) -> Result<(u32, [f64; 2], String), String> {
    let g = g.ok_or("it has no pixels")?;
    match class {
        PlaneClass::Frontal => {
            if master_class == PlaneClass::HorizontalUpper {
                let x = (g.bbox[0] + g.bbox[2]) as f64 / 2.0 + 0.5;
                Ok((
                    master,
                    [x, g.bbox[1] as f64 + 0.5],
                    "hangs by its highest pixel".into(),
                ))
            } else {
                Ok((
                    master,
                    g.lowest_point(),
                    "rests on it by its lowest pixel".into(),
                ))
            }
        }
        PlaneClass::VerticalLeft | PlaneClass::VerticalRight => {
            let t = trap.ok_or("it has no pixels on its side of V, so no bounding trapezoid")?;
            match master_class {
                PlaneClass::HorizontalLower => Ok((
                    master,
                    t[0],
                    "meets it at the near bottom corner of its bounding trapezoid".into(),
                )),
                PlaneClass::HorizontalUpper => Ok((
                    master,
                    t[1],
                    "meets it at the near top corner of its bounding trapezoid".into(),
                )),
                _ => Err(
                    "a vertical plane whose master is not horizontal needs a contact point".into(),
                ),
            }
        }
        PlaneClass::HorizontalLower | PlaneClass::HorizontalUpper => {
            let t = trap
                .ok_or("it has no pixels on its side of the horizon, so no bounding trapezoid")?;
            let wall = if user_master {
                Some(master).filter(|_| master_class.is_vertical())
            } else {
                // The vertical plane it shares the longest border with.
                scene
                    .planes
                    .iter()
                    .filter(|p| p.class.is_vertical() && p.label != label)
                    .filter_map(|p| {
                        let key = if p.label < label {
                            (p.label, label)
                        } else {
                            (label, p.label)
                        };
                        adj.get(&key)
                            .map(|&n| (n, std::cmp::Reverse(p.label), p.label))
                    })
                    .max()
                    .map(|(_, _, l)| l)
            };
            let Some(wall) = wall else {
                return Err(if user_master {
                    "a horizontal plane whose master is not vertical needs a contact point".into()
                } else {
                    "it borders no vertical plane: give it a master and a contact point, or a G0 point".into()
                });
            };
            let left = scene.plane(wall).map(|p| p.class) == Some(PlaneClass::VerticalLeft);
            Ok((
                wall,
                if left { t[0] } else { t[1] },
                format!(
                    "meets the {} wall at the near {} corner of its bounding trapezoid",
                    if left { "left" } else { "right" },
                    if left { "left" } else { "right" }
                ),
            ))
        }
        PlaneClass::Oblique(_) => {
            Err("an oblique plane needs a G0 point (`g0_points`) or a contact point".into())
        }
        PlaneClass::Unclassified => Err("it has no class yet (classify_planes' `classes`)".into()),
    }
}

/// A user contact must lie in (or within [`CONTACT_SLACK_PX`] of) the slave
/// or its master.
fn check_contact(
    labels: &Labels,
    slave: u32,
    master: u32,
    c: [f64; 2],
    name: &dyn Fn(u32) -> String,
) -> Result<(), NodeError> {
    let (x, y) = (c[0].floor() as isize, c[1].floor() as isize);
    let s = CONTACT_SLACK_PX;
    for dy in -s..=s {
        for dx in -s..=s {
            if let Some(&l) = labels.raster.get(x + dx, y + dy)
                && (l == slave || l == master)
            {
                return Ok(());
            }
        }
    }
    let at = labels.raster.get(x, y).map_or_else(
        || "outside the picture".to_string(),
        |&l| format!("in {}", name(l)),
    );
    Err(param_error(
        "contacts",
        format!(
            "puts the contact of \"{}\" at ({:.0}, {:.0}), {at}, which is in neither \"{}\" nor its master \"{}\"",
            name(slave),
            c[0],
            c[1],
            name(slave),
            name(master)
        ),
    ))
}

/// The `plane_tree` node.
pub struct PlaneTree;

const INPUTS: &[PortSpec] = &[
    PortSpec::new("scene", PortType::Scene, "the classified scene"),
    PortSpec::new("labels", PortType::Labels, "the segments"),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "scene",
    PortType::Scene,
    "the scene with masters, contact points, G0 points and tree depths",
)];
const TEXT: ParamKind = ParamKind::Text { default: "" };
const POINT: ParamKind = ParamKind::Point {
    default: [0.0, 0.0],
};
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "masters",
        kind: ParamKind::Map { value: &TEXT },
        doc: "segment → the segment it touches (its master); default: the main plane",
    },
    ParamSpec {
        name: "contacts",
        kind: ParamKind::Map { value: &POINT },
        doc: "segment → the point it shares with its master, in painting pixels (overrides the automatic contact)",
    },
    ParamSpec {
        name: "g0_points",
        kind: ParamKind::Map { value: &POINT },
        doc: "segment touching nothing visible → a point on the main plane at its supposed depth (its G0), in painting pixels",
    },
];

impl Node for PlaneTree {
    fn kind(&self) -> &'static str {
        "plane_tree"
    }
    fn label(&self) -> &'static str {
        "Plane tree"
    }
    fn category(&self) -> &'static str {
        "Scene"
    }
    fn doc(&self) -> &'static str {
        "The master/slave tree of touching planes rooted at the main plane (paper §2.2): \
         frontal planes touch by their lowest pixel, vertical planes by the nearest corner of \
         their bounding trapezoid, other pairs by a user contact point; planes touching \
         nothing get a G0 picked on the main plane. Cycles and unreachable planes are reported."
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
        let mut input = TreeInput::default();
        for (name, v) in params.map("masters")? {
            let seg = find_segment(labels, "masters", name)?;
            let ParamValue::Text(m) = v else { continue };
            let m = find_segment(labels, "masters", m)?;
            input.masters.insert(seg.label, m.label);
        }
        let points = |param: &str| -> Result<BTreeMap<u32, [f64; 2]>, NodeError> {
            let mut out = BTreeMap::new();
            for (name, v) in params.map(param)? {
                let seg = find_segment(labels, param, name)?;
                if let ParamValue::Point([x, y]) = v {
                    let k = ctx.point_scale(labels.raster.size(), param)?;
                    out.insert(seg.label, [x * k, y * k]);
                }
            }
            Ok(out)
        };
        input.contacts = points("contacts")?;
        input.g0_points = points("g0_points")?;
        let out = plane_tree(scene, labels, &input)?;
        let in_tree = out.planes.iter().filter(|p| p.depth.is_some()).count() as i64;
        let outside = out.planes.len() as i64 - in_tree;
        let deepest = out.planes.iter().filter_map(|p| p.depth).max().unwrap_or(0);
        let report = out.report();
        let left_out: Vec<&str> = out
            .notes
            .iter()
            .filter(|n| n.contains("is not in the tree") || n.contains("not reachable"))
            .map(String::as_str)
            .collect();
        let warning = (!left_out.is_empty()).then(|| {
            format!(
                "{outside} plane(s) outside the touching-plane tree stay at height 0 ({}); \
                 give them `masters`, `contacts` or `g0_points`",
                left_out.join("; ")
            )
        });
        let outputs = Outputs::new(vec![Value::Scene(Arc::new(out))]);
        let outputs = match warning {
            Some(w) => outputs.with_stat(WARNING_STAT, Stat::Text(w)),
            None => outputs,
        };
        Ok(outputs
            .with_stat("in_tree", Stat::Int(in_tree))
            .with_stat("unreachable", Stat::Int(outside))
            .with_stat("depth", Stat::Int(i64::from(deepest)))
            .with_stat("report", Stat::Text(report)))
    }
}

#[cfg(test)]
mod tests;
