//! Every parameter of the worked example at the edges of its accepted range:
//! each numeric parameter of every node of `graphs/tabitha.ron` set in turn to
//! its smallest and largest accepted value, each choice to every choice, each
//! switch flipped, and the graph evaluated at a small preview scale. A value
//! the range accepts must give outputs or a node error in one sentence —
//! never a panic inside a node (which the engine reports as an internal
//! error) and never a non-finite height. Long (one evaluation per value, the
//! cache sharing what the change does not reach): run with `--ignored`.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use rilievo::engine::{Engine, EngineConfig, Request};
use rilievo::graph::file;
use rilievo::graph::{Graph, PortRef};
use rilievo::nodes::{ParamKind, ParamValue, Value};

/// The values to try for a parameter of `kind` (besides its default);
/// `segment` names a segment of the node's labels, for maps.
fn edge_values(kind: &ParamKind, segment: &str) -> Vec<ParamValue> {
    match kind {
        ParamKind::Map { value } => {
            let mut v: Vec<ParamValue> = edge_values(value, segment)
                .into_iter()
                .map(|x| ParamValue::Map([(segment.to_string(), x)].into()))
                .collect();
            v.push(ParamValue::Map(
                [("no_such_segment".to_string(), value.default_value())].into(),
            ));
            v
        }
        ParamKind::Points => vec![
            ParamValue::Points(vec![[10.0, 10.0], [10.0, 10.0]]),
            ParamValue::Points(vec![[-1e6, 0.0], [1e6, 1.0], [5.0, 1e6]]),
        ],
        ParamKind::Float { min, max, .. } => {
            let mut v = vec![ParamValue::Float(*min), ParamValue::Float(*max)];
            if *min < 0.0 && *max > 0.0 {
                v.push(ParamValue::Float(0.0));
            }
            v
        }
        ParamKind::Int { min, max, .. } => vec![ParamValue::Int(*min), ParamValue::Int(*max)],
        ParamKind::Bool { default } => vec![ParamValue::Bool(!default)],
        ParamKind::Choice { choices, .. } => choices
            .iter()
            .map(|c| ParamValue::Text((*c).to_string()))
            .collect(),
        ParamKind::Vec3 { .. } => vec![
            ParamValue::Vec3([0.0, 0.0, 1.0]),
            ParamValue::Vec3([1.0, 0.0, 0.001]),
            ParamValue::Vec3([-1e6, 1e6, 1.0]),
        ],
        ParamKind::Point { .. } => vec![
            ParamValue::Point([0.0, 0.0]),
            ParamValue::Point([-1e6, 1e6]),
            ParamValue::Point([2047.9, 1023.9]),
        ],
        _ => Vec::new(),
    }
}

fn heights_finite(g: &Graph, e: &rilievo::engine::Evaluation) -> Result<(), String> {
    for (id, inst) in &g.nodes {
        let Some(def) = g.def(id) else { continue };
        for port in def.outputs() {
            let pr = PortRef {
                node: id.clone(),
                port: port.name.to_string(),
            };
            let Some(v) = e.value(g, &pr) else { continue };
            let bad = match v {
                Value::Height(r) | Value::Gray(r) => r.data().iter().any(|x| !x.is_finite()),
                _ => false,
            };
            if bad {
                return Err(format!(
                    "{id}.{} ({}) has non-finite values",
                    port.name, inst.kind
                ));
            }
        }
    }
    Ok(())
}

/// The node kinds the worked example does not use, wired to its nodes:
/// automatic segmentation and its tidying, outline snapping, primitives
/// (into the blend) and a coupled-mode shape from shading on the automatic
/// segments.
fn add_the_other_nodes(g: &mut Graph) {
    use rilievo::graph::NodeInstance;
    for (id, kind) in [
        ("auto2", "auto_segment"),
        ("ops", "segment_ops"),
        ("snap", "snap_outline"),
        ("prim", "primitives"),
        ("albedo2", "albedo"),
        ("inflate2", "inflate"),
        ("sfs2", "sfs"),
    ] {
        g.add_node(id, NodeInstance::new(kind));
    }
    g.set_param("snap", "path", ParamValue::Text("segments".into()))
        .unwrap();
    g.set_param(
        "prim",
        "shapes",
        ParamValue::Map(
            [
                ("tabitha_bed".to_string(), ParamValue::Text("auto".into())),
                ("tabitha".to_string(), ParamValue::Text("cylinder".into())),
                ("cripple".to_string(), ParamValue::Text("sphere".into())),
            ]
            .into(),
        ),
    )
    .unwrap();
    for (from, to) in [
        ("painting.image", "auto2.rgb"),
        ("auto2.labels", "ops.labels"),
        ("lightness.l", "snap.gray"),
        ("labels.labels", "prim.labels"),
        ("prim.z_prim", "blend.z_prim"),
        ("lightness.l", "albedo2.gray"),
        ("ops.labels", "albedo2.labels"),
        ("ops.labels", "inflate2.labels"),
        ("ops.labels", "sfs2.labels"),
        ("albedo2.y", "sfs2.y"),
        ("inflate2.z_rough", "sfs2.z_rough"),
        ("light.light", "sfs2.light"),
    ] {
        g.connect(from, to).unwrap();
    }
    g.validate().unwrap();
}

/// The graph's outputs and the extra nodes' last ports.
fn targets(g: &Graph) -> Vec<PortRef> {
    let mut t: Vec<PortRef> = g.outputs.values().cloned().collect();
    for (node, port) in [("snap", "labels"), ("sfs2", "z_main")] {
        t.push(PortRef {
            node: node.into(),
            port: port.into(),
        });
    }
    t
}

#[test]
#[ignore = "long: one evaluation of the worked example per edge value of every parameter"]
fn every_accepted_parameter_value_gives_outputs_or_one_clear_error() {
    let path = common::repo().join("graphs/tabitha.ron");
    let mut base = file::load(&path).unwrap();
    add_the_other_nodes(&mut base);
    let engine = Engine::new(EngineConfig::default());
    let scale: f64 = std::env::var("EXTREMES_SCALE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.08);
    let only = std::env::var("EXTREMES_NODE").ok();
    let mut req = Request::new(&base);
    req.scale = scale;
    req.targets = targets(&base);
    assert!(engine.evaluate(&req).unwrap().ok());
    let mut problems = Vec::new();
    for (id, inst) in &base.nodes {
        if only.as_deref().is_some_and(|o| o != id) {
            continue;
        }
        let def = base.def(id).unwrap();
        for spec in def.params() {
            let segment = if id.ends_with('2') || id == "ops" {
                "region_1"
            } else {
                "tabitha"
            };
            for value in edge_values(&spec.kind, segment) {
                let mut g = base.clone();
                if g.set_param(id, spec.name, value.clone()).is_err() {
                    continue;
                }
                let mut req = Request::new(&g);
                req.scale = scale;
                req.targets = targets(&g);
                let cancel = req.cancel.clone();
                let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
                let watchdog = {
                    let done = done.clone();
                    std::thread::Builder::new()
                        .name("watchdog".into())
                        .spawn(move || {
                            let t = Instant::now();
                            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                                if t.elapsed() > Duration::from_secs(120) {
                                    cancel.cancel();
                                    return;
                                }
                                std::thread::sleep(Duration::from_millis(50));
                            }
                        })
                        .unwrap()
                };
                let t = Instant::now();
                let e = engine.evaluate(&req);
                done.store(true, std::sync::atomic::Ordering::Relaxed);
                watchdog.join().unwrap();
                let secs = t.elapsed().as_secs_f64();
                let what = format!("{id}.{} = {value:?} ({})", spec.name, inst.kind);
                match e {
                    Err(err) => eprintln!("{what}: graph error: {err}"),
                    Ok(e) => {
                        let errors = e.errors();
                        for err in &errors {
                            let msg = err.error.to_string();
                            eprintln!("{what}: {secs:.1} s: node {} error: {msg}", err.node);
                            if msg.contains("panicked") {
                                problems.push(format!("{what}: {msg}"));
                            }
                        }
                        if errors.is_empty() && !e.ok() {
                            eprintln!("{what}: {secs:.1} s: not ok (cancelled?)");
                            problems.push(format!("{what}: did not finish in 120 s"));
                        }
                        if e.ok() {
                            eprintln!("{what}: {secs:.1} s: ok");
                            if let Err(m) = heights_finite(&g, &e) {
                                problems.push(format!("{what}: {m}"));
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
