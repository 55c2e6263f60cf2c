//! Engine overhead on a 15-node graph: a cold run, a fully cached re-run
//! (target: under 1 ms), and a run after one parameter change.
#![allow(missing_docs, clippy::unwrap_used)]

/// The binary's allocator (`src/main.rs`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo::engine::{Engine, EngineConfig, Request};
use rilievo::graph::{Graph, NodeInstance, PortRef, Registry};
use rilievo::nodes::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
    PortType, Value,
};

/// `b_gain`: multiplies a gray image by a factor (a cheap transform node).
struct Gain;
const IN: &[PortSpec] = &[PortSpec::new("gray", PortType::Gray, "input")];
const OUT: &[PortSpec] = &[PortSpec::new("gray", PortType::Gray, "output")];
const PARAMS: &[ParamSpec] = &[ParamSpec {
    name: "gain",
    kind: ParamKind::Float {
        default: 1.0,
        min: -1e9,
        max: 1e9,
        unit: "",
    },
    doc: "factor",
}];
impl Node for Gain {
    fn kind(&self) -> &'static str {
        "b_gain"
    }
    fn label(&self) -> &'static str {
        "Gain"
    }
    fn category(&self) -> &'static str {
        "Bench"
    }
    fn doc(&self) -> &'static str {
        "bench node"
    }
    fn inputs(&self) -> &'static [PortSpec] {
        IN
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUT
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn eval(&self, i: &Inputs<'_>, p: &Params<'_>, _: &EvalCtx<'_>) -> Result<Outputs, NodeError> {
        let g = p.float("gain")? as f32;
        Ok(Outputs::new(vec![Value::Gray(Arc::new(
            i.gray("gray")?.map(|v| v * g),
        ))]))
    }
}

/// painting → lightness → a tree of 12 gain nodes → detail: 15 nodes.
fn graph(dir: &std::path::Path) -> (Graph, Vec<PortRef>) {
    let img = image::RgbImage::from_fn(1024, 1024, |x, y| {
        image::Rgb([(x % 251) as u8, (y % 241) as u8, ((x * y) % 239) as u8])
    });
    let path = dir.join("painting.png");
    img.save(&path).unwrap();
    let mut g = Graph {
        registry: Registry::with(&[&Gain]),
        base_dir: dir.to_path_buf(),
        ..Graph::default()
    };
    g.add_node("painting", NodeInstance::new("load_image"));
    g.set_param("painting", "path", ParamValue::Text("painting.png".into()))
        .unwrap();
    g.add_node("lightness", NodeInstance::new("lab_lightness"));
    g.connect("painting.image", "lightness.rgb").unwrap();
    let mut targets = Vec::new();
    for i in 0..12 {
        let id = format!("gain{i:02}");
        g.add_node(&id, NodeInstance::new("b_gain"));
        g.set_param(&id, "gain", ParamValue::Float(1.0 + i as f64 * 0.01))
            .unwrap();
        let from = if i < 3 {
            "lightness.l".to_string()
        } else {
            format!("gain{:02}.gray", i / 3 - 1)
        };
        g.connect(&from, &format!("{id}.gray")).unwrap();
        if i >= 3 {
            targets.push(PortRef {
                node: id,
                port: "gray".into(),
            });
        }
    }
    g.add_node("detail", NodeInstance::new("detail"));
    g.connect("gain00.gray", "detail.gray").unwrap();
    targets.push(PortRef {
        node: "detail".into(),
        port: "z_detail".into(),
    });
    g.validate().unwrap();
    assert_eq!(g.nodes.len(), 15);
    (g, targets)
}

fn bench_engine(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let (mut g, targets) = graph(dir.path());
    let mut group = c.benchmark_group("engine_15_nodes");
    group.sample_size(20);
    group.bench_function("cold", |b| {
        b.iter(|| {
            let engine = Engine::new(EngineConfig::default());
            let mut req = Request::new(&g);
            req.targets = targets.clone();
            assert!(engine.evaluate(&req).unwrap().ok());
        })
    });
    let engine = Engine::new(EngineConfig::default());
    {
        let mut req = Request::new(&g);
        req.targets = targets.clone();
        engine.evaluate(&req).unwrap();
    }
    group.sample_size(100);
    group.bench_function("fully_cached", |b| {
        let mut req = Request::new(&g);
        req.targets = targets.clone();
        b.iter(|| {
            let e = engine.evaluate(&req).unwrap();
            debug_assert!(e.computed().is_empty());
            e
        })
    });
    let counter = AtomicU64::new(0);
    group.sample_size(30);
    group.bench_function("one_param_change", |b| {
        b.iter(|| {
            let v = 2.0 + counter.fetch_add(1, Ordering::Relaxed) as f64 * 1e-6;
            g.set_param("gain05", "gain", ParamValue::Float(v)).unwrap();
            let mut req = Request::new(&g);
            req.targets = targets.clone();
            let e = engine.evaluate(&req).unwrap();
            assert_eq!(e.computed(), ["gain05"]);
        })
    });
    group.finish();
}

criterion_group!(benches, bench_engine);
criterion_main!(benches);
