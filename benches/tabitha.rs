//! The worked example, `graphs/tabitha.ron`, at the fresco's own resolution
//! (2112×1080): cold to every output including the mesh (target < 20 s),
//! cold up to the blended height map (target < 5 s), and re-evaluation after
//! one blend weight changes, blend and downstream with the mesh excluded
//! (target < 100 ms): the relief height map alone, and with the height PNG
//! and the shaded preview.
#![allow(missing_docs, clippy::unwrap_used)]

/// The binary's allocator (`src/main.rs`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::sync::atomic::{AtomicU64, Ordering};

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo::engine::{Engine, EngineConfig, Request};
use rilievo::graph::{PortRef, file};
use rilievo::nodes::ParamValue;

fn ports(list: &[&str]) -> Vec<PortRef> {
    list.iter().map(|p| PortRef::parse(p).unwrap()).collect()
}

fn bench_tabitha(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("graphs/tabitha.ron");
    let mut g = file::load(&path).unwrap();
    let mut group = c.benchmark_group("tabitha_2112x1080");
    group.sample_size(10);
    let cold = |targets: Vec<PortRef>| {
        let g = &g;
        move || {
            let engine = Engine::new(EngineConfig::default());
            let mut req = Request::new(g);
            req.targets = targets.clone();
            assert!(engine.evaluate(&req).unwrap().ok());
        }
    };
    let mut all = cold(Vec::new());
    group.bench_function("cold_all_outputs", |b| b.iter(&mut all));
    let mut to_blend = cold(ports(&["blend.height"]));
    group.bench_function("cold_to_blend", |b| b.iter(&mut to_blend));

    let engine = Engine::new(EngineConfig::default());
    assert!(engine.evaluate(&Request::new(&g)).unwrap().ok());
    let counter = AtomicU64::new(1);
    for (name, targets) in [
        (
            "blend_weight_change/relief_height",
            ports(&["relief.height"]),
        ),
        (
            "blend_weight_change/height_png_and_preview",
            ports(&["relief.height", "height_png.file", "preview.file"]),
        ),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                // A new weight each time: a repeated one would be a cache hit.
                let v = 0.12 + counter.fetch_add(1, Ordering::Relaxed) as f64 * 1e-6;
                g.set_param("blend", "rough", ParamValue::Float(v)).unwrap();
                let mut req = Request::new(&g);
                req.targets = targets.clone();
                let e = engine.evaluate(&req).unwrap();
                assert!(e.ok() && e.computed().contains(&"blend"));
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_tabitha);
criterion_main!(benches);
