//! Benchmarks of the volume steps at 1 MP and 20 MP (the paper's camera,
//! 5472×3648): albedo, inflate, detail. The label map is the reference's
//! scene (`shared/peers/peer_pipeline.py`: sky, perspective floor tiles, a
//! cylinder and three spheres). Compare with the peers measured back to back.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use common::noise_gray;
use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::albedo::{normalise, segment_percentiles};
use rilievo_nodes::detail::prewitt_magnitude;
use rilievo_nodes::inflate::{Method, z_rough, z_rough_iterations};
use rilievo_nodes::testing::peer_scene_labels as peer_labels;
use rilievo_nodes::{CancelToken, EvalCtx, Limits};

const SIZES: &[(&str, usize, usize)] = &[("1MP", 1024, 1024), ("20MP", 5472, 3648)];

fn bench_albedo(c: &mut Criterion) {
    let mut g = c.benchmark_group("albedo");
    g.sample_size(10);
    for &(name, w, h) in SIZES {
        let labels = peer_labels(w, h);
        let gray = noise_gray(w, h);
        g.bench_function(format!("p95/{name}"), |b| {
            b.iter(|| {
                let p = segment_percentiles(&gray, &labels, 95.0);
                let rho: Vec<f64> = p.iter().map(|v| v.unwrap_or(1.0)).collect();
                normalise(&gray, &labels, &rho)
            })
        });
        // The two halves apart, to see where the time goes.
        g.bench_function(format!("percentiles_only/{name}"), |b| {
            b.iter(|| segment_percentiles(&gray, &labels, 95.0))
        });
        let rho: Vec<f64> = segment_percentiles(&gray, &labels, 95.0)
            .iter()
            .map(|v| v.unwrap_or(1.0))
            .collect();
        g.bench_function(format!("normalise_only/{name}"), |b| {
            b.iter(|| normalise(&gray, &labels, &rho))
        });
    }
    g.finish();
}

fn bench_inflate(c: &mut Criterion) {
    let mut g = c.benchmark_group("inflate");
    g.sample_size(10);
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    for &(name, w, h) in SIZES {
        let labels = peer_labels(w, h);
        // The reference's 200 passes at this size.
        g.bench_function(format!("fast_200/{name}"), |b| {
            b.iter(|| z_rough_iterations(&labels, 200, Method::Fast, &ctx).unwrap())
        });
        g.bench_function(format!("literal_200/{name}"), |b| {
            b.iter(|| z_rough_iterations(&labels, 200, Method::Literal, &ctx).unwrap())
        });
        g.bench_function(format!("fast_default/{name}"), |b| {
            b.iter(|| z_rough(&labels, 0.01, Method::Fast, &ctx).unwrap())
        });
    }
    g.finish();
}

fn bench_detail(c: &mut Criterion) {
    let mut g = c.benchmark_group("detail");
    g.sample_size(10);
    for &(name, w, h) in SIZES {
        let gray = noise_gray(w, h);
        g.bench_function(format!("prewitt/{name}"), |b| {
            b.iter(|| prewitt_magnitude(&gray))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_albedo, bench_inflate, bench_detail);
criterion_main!(benches);
