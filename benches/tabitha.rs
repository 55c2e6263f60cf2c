//! The worked example, `graphs/tabitha.ron`, at the fresco's own resolution
//! (2112×1080): cold to every output including the mesh (target < 20 s),
//! cold up to the blended height map (target < 5 s), and re-evaluation after
//! one blend weight changes, blend and downstream with the mesh excluded
//! (target < 100 ms): the relief height map alone, and with the height PNG
//! and the shaded preview.
//!
//! Group `tabitha_3x_quarter`: the preview case on a real painting.
//! The fresco enlarged 3× (6336×3240, 20.5 MP, made by the bench in a
//! temporary folder) and evaluated at scale 0.25 (1584×810), then `sfs`
//! alone re-run after a change of λ or of the light (alternating two values,
//! so no run is a cache hit), in the default `coupled` mode and in the
//! graph's `paper` mode. Target (issue 6): under 1 s.
//! `TABITHA_BENCH_GROUP=3x` runs only this group, `=1x` only the other.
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

/// Which groups run (`TABITHA_BENCH_GROUP`, default both).
fn group_on(name: &str) -> bool {
    std::env::var("TABITHA_BENCH_GROUP").map_or(true, |g| g == name)
}

fn bench_tabitha(c: &mut Criterion) {
    if !group_on("1x") {
        return;
    }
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

/// The sfs re-run on the 3× copy at a quarter scale (see the module doc).
fn bench_tabitha_3x_quarter(c: &mut Criterion) {
    if !group_on("3x") {
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut g = file::load(&root.join("graphs/tabitha.ron")).unwrap();
    let fresco = image::open(root.join("assets/paintings/masolino_tabitha.jpeg"))
        .unwrap()
        .to_rgb8();
    let (w, h) = fresco.dimensions();
    let big = image::imageops::resize(
        &fresco,
        3 * w,
        3 * h,
        image::imageops::FilterType::CatmullRom,
    );
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("tabitha_3x.png");
    big.save(&copy).unwrap();
    drop(big);
    let engine = Engine::new(EngineConfig::default());
    let run = |g: &rilievo::graph::Graph, engine: &Engine| {
        let mut req = Request::new(g);
        req.scale = 0.25;
        req.bindings.insert("painting".into(), copy.clone());
        req.targets = ports(&["sfs.z_main"]);
        let e = engine.evaluate(&req).unwrap();
        assert!(e.ok() && e.computed().contains(&"sfs"));
    };
    let mut group = c.benchmark_group("tabitha_3x_quarter");
    group.sample_size(10);
    // The graph's light.
    let Some(ParamValue::Vec3(light)) = g.param("light", "direction") else {
        panic!("the Tabitha graph's light has a direction");
    };
    // The k-th run's value: the two alternate, each nudged by k so that no
    // run is a cache hit (the engine keeps every result it computed).
    let value = |change: &str, k: usize| -> ParamValue {
        let nudge = k as f64 * 1e-7;
        if change == "lambda" {
            ParamValue::Float(if k.is_multiple_of(2) { 2.25 } else { 4.0 } + nudge)
        } else {
            // The light turned about the view axis: 0° or 10° (a drag of the light widget).
            let a = if k.is_multiple_of(2) {
                10f64.to_radians()
            } else {
                0.0
            } + nudge;
            let (s, c) = a.sin_cos();
            ParamValue::Vec3([
                c * light[0] - s * light[1],
                s * light[0] + c * light[1],
                light[2],
            ])
        }
    };
    for mode in ["coupled", "paper"] {
        g.set_param("sfs", "mode", ParamValue::Text(mode.into()))
            .unwrap();
        for change in ["lambda", "light"] {
            let (node, param) = if change == "lambda" {
                ("sfs", "lambda")
            } else {
                ("light", "direction")
            };
            let own = g.param(node, param).unwrap();
            // The first evaluation (everything upstream) outside the timing.
            let mut k = 1;
            g.set_param(node, param, value(change, k)).unwrap();
            run(&g, &engine);
            group.bench_function(format!("sfs_{mode}_{change}_change"), |b| {
                b.iter(|| {
                    k += 1;
                    g.set_param(node, param, value(change, k)).unwrap();
                    run(&g, &engine);
                })
            });
            // Back to the graph's own value for the next bench.
            g.set_param(node, param, own).unwrap();
        }
    }
    group.finish();
}

criterion_group!(benches, bench_tabitha, bench_tabitha_3x_quarter);
criterion_main!(benches);
