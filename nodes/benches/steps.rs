//! Benchmarks of the pipeline steps at 1 MP and 20 MP (the paper's camera,
//! 5472×3648). Compare with the peers in `../shared/peers` measured in the
//! same run (`scripts/bench-peers.sh`).
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::lab_lightness::lab_lightness;
use rilievo_nodes::value::RgbImage;
use rilievo_nodes::{CancelToken, EvalCtx, Limits, Raster};

const SIZES: &[(&str, usize, usize)] = &[("1MP", 1024, 1024), ("20MP", 5472, 3648)];

fn noise_rgb(w: usize, h: usize) -> RgbImage {
    let mut s = 0x9e37_79b9u32;
    RgbImage::Srgb8(Raster::from_fn(w, h, |_, _| {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        let b = s.to_le_bytes();
        [b[0], b[1], b[2]]
    }))
}

fn bench_lab(c: &mut Criterion) {
    let mut g = c.benchmark_group("lab_lightness");
    g.sample_size(10);
    for &(name, w, h) in SIZES {
        let img = noise_rgb(w, h);
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
        g.bench_function(name, |b| b.iter(|| lab_lightness(&img, &ctx).unwrap()));
    }
    g.finish();
}

criterion_group!(benches, bench_lab);
criterion_main!(benches);
