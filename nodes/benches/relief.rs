//! `blend` (Eq. 8) at 0.79 MP and 20 MP (the peer's sizes; peer: numpy /
//! numexpr `a·Z1 + b·Z2 + c·Z3` in float32, `peer_pipeline.py blend`).
//! `eq8`: Z_scene plus three weighted volume terms per segment, which reads
//! the labels, Z_scene and the three terms and writes the result (6 planes of
//! 4 bytes per pixel: at 20 MP 479 MB, 20 ms at 24 GB/s, 37 ms at 13 GB/s,
//! the bandwidths of shared/peers/results.md); `with_ordering`: the whole
//! node's work, Eq. 8 and then the paper's ordering rule (border statistics of
//! every pair of adjacent segments, then the clamp). The label map is the
//! peers' scene (sky, perspective floor tiles, a cylinder, three spheres).
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use common::noise_gray;
use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::Raster;
use rilievo_nodes::blend::{apply_ordering, blend_heights, weights};
use rilievo_nodes::testing::peer_scene_labels as peer_labels;

fn bench_blend(c: &mut Criterion) {
    let mut g = c.benchmark_group("blend");
    g.sample_size(20);
    for (name, w, h) in [("0.79MP", 1024, 768), ("20MP", 5472, 3648)] {
        let labels = peer_labels(w, h);
        // Floor tiles recede (a ramp in the row), the sky is 0, the objects
        // stand at a constant height.
        let scene = Raster::from_fn(w, h, |x, y| match *labels.raster.at(x, y) {
            1 => 0.0,
            l if l >= 400 => 0.8,
            _ => y as f32 / h as f32,
        });
        let terms: Vec<Raster<f32>> = (0..3)
            .map(|k| noise_gray(w, h).map(|v| v * (k + 1) as f32 / 3.0))
            .collect();
        let none = BTreeMap::new();
        let wt = weights(
            &labels,
            None,
            [0.6, 0.3, 0.1, 0.0],
            [&none, &none, &none, &none],
            &none,
        )
        .unwrap();
        let t = [Some(&terms[0]), Some(&terms[1]), Some(&terms[2]), None];
        g.bench_function(format!("eq8/{name}"), |b| {
            b.iter(|| blend_heights(&labels.raster, &scene, t, &wt))
        });
        let volume = vec![true; labels.max_label() as usize + 1];
        g.bench_function(format!("with_ordering/{name}"), |b| {
            b.iter(|| {
                let mut out = blend_heights(&labels.raster, &scene, t, &wt);
                let clamps = apply_ordering(&mut out, &labels.raster, &scene, &volume);
                (out, clamps)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_blend);
criterion_main!(benches);
