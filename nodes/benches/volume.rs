//! Benchmarks of the volume steps at 1 MP and 20 MP (the paper's camera,
//! 5472×3648): albedo, inflate, detail. The label map is the reference's
//! scene (`shared/peers/peer_pipeline.py`: sky, perspective floor tiles, a
//! cylinder and three spheres). Compare with the peers measured back to back.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::albedo::{normalise, segment_percentiles};
use rilievo_nodes::detail::prewitt_magnitude;
use rilievo_nodes::inflate::{Method, z_rough, z_rough_iterations};
use rilievo_nodes::value::Labels;
use rilievo_nodes::{CancelToken, EvalCtx, Limits, Raster};

const SIZES: &[(&str, usize, usize)] = &[("1MP", 1024, 1024), ("20MP", 5472, 3648)];

/// The reference's scene layout, in units of the image height.
fn peer_labels(w: usize, h: usize) -> Labels {
    let s = h as f64;
    let xc = 0.5 * w as f64 / s;
    Labels::from_raster(Raster::from_fn(w, h, |x, y| {
        let (u, v) = ((x as f64 + 0.5) / s, (y as f64 + 0.5) / s);
        let mut l = if v < 0.42 {
            1
        } else {
            let d = 0.5 / (v - 0.42).max(1e-6);
            let iz = (d / 0.5).floor().clamp(0.0, 15.0) as i64;
            let ix = ((u - xc) * d / 0.5).floor().clamp(-12.0, 11.0) as i64;
            if iz >= 15 {
                2
            } else {
                (3 + iz * 24 + ix + 12) as u32
            }
        };
        if (u - xc - 0.42).abs() < 0.11 && v > 0.22 && v < 0.8 {
            l = 400;
        }
        for (i, (sx, sy, r)) in [
            (-0.40, 0.63, 0.19),
            (-0.12, 0.74, 0.13),
            (0.12, 0.46, 0.085),
        ]
        .iter()
        .enumerate()
        {
            if (u - xc - sx).hypot(v - sy) < *r {
                l = 401 + i as u32;
            }
        }
        l
    }))
}

fn noise_gray(w: usize, h: usize) -> Raster<f32> {
    let mut s = 0x9e37_79b9u32;
    Raster::from_fn(w, h, |x, y| {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        0.3 + 0.4 * ((x + y) % 97) as f32 / 97.0 + 0.1 * (s >> 8) as f32 / (1 << 24) as f32
    })
}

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
