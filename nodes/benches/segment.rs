//! Benchmarks of the segmentation steps at 1 MP and 20 MP (the paper's
//! camera, 5472×3648) on synthetic rooms: `auto_segment` on the whole image,
//! and `snap_outline` of a 12-vertex polygon around the largest object.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::auto_segment::{AutoSegmentParams, auto_segment};
use rilievo_nodes::lab_lightness::lab_lightness;
use rilievo_nodes::snap_outline::{SnapParams, snap_polygon};
use rilievo_nodes::value::RgbImage;
use rilievo_nodes::{CancelToken, EvalCtx, Limits, Raster};
use rilievo_synth::{Layers, RoomConfig, RoomScene};

const SIZES: &[(&str, usize, usize)] = &[("1MP", 1224, 816), ("20MP", 5472, 3648)];

fn scene(w: usize, h: usize) -> (RgbImage, Raster<u32>) {
    let mut cfg = RoomConfig::new(3);
    cfg.object_count = Some(3);
    let p = RoomScene::generate(&cfg, w, h).render_layers(Layers::IMAGE);
    let rgb = p.rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    (
        RgbImage::Srgb8(Raster::from_vec(w, h, rgb).unwrap()),
        Raster::from_vec(w, h, p.labels).unwrap(),
    )
}

/// 12 vertices on the outline of the largest object (rays from its centroid),
/// moved by up to 5 px at 1 MP (scaled with the image).
fn polygon(labels: &Raster<u32>) -> Vec<[f64; 2]> {
    let (w, h) = labels.size();
    let mut count = std::collections::BTreeMap::<u32, (f64, f64, f64)>::new();
    for y in 0..h {
        for x in 0..w {
            let l = *labels.at(x, y);
            if l > 5 {
                let e = count.entry(l).or_default();
                *e = (e.0 + 1.0, e.1 + x as f64, e.2 + y as f64);
            }
        }
    }
    let (&label, &(n, sx, sy)) = count.iter().max_by(|a, b| a.1.0.total_cmp(&b.1.0)).unwrap();
    let (cx, cy) = (sx / n, sy / n);
    let jitter = 5.0 * w as f64 / 1224.0;
    (0..12)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 12.0;
            let (dx, dy) = (a.cos(), a.sin());
            let mut r = 0.0;
            let mut r_in = 0.0;
            while let Some(&l) = labels.get((cx + r * dx) as isize, (cy + r * dy) as isize) {
                if l == label {
                    r_in = r;
                }
                r += 0.5;
            }
            let j = if k % 2 == 0 { jitter } else { -jitter };
            [cx + r_in * dx + j * dy, cy + r_in * dy - j * dx]
        })
        .collect()
}

fn bench_segment(c: &mut Criterion) {
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    let mut g = c.benchmark_group("auto_segment");
    g.sample_size(10);
    for &(name, w, h) in SIZES {
        let (img, _) = scene(w, h);
        let p = AutoSegmentParams::default();
        g.bench_function(name, |b| b.iter(|| auto_segment(&img, &p, &ctx).unwrap()));
    }
    g.finish();
    let mut g = c.benchmark_group("snap_outline");
    g.sample_size(10);
    for &(name, w, h) in SIZES {
        let (img, labels) = scene(w, h);
        let gray = lab_lightness(&img, &ctx).unwrap();
        let poly = polygon(&labels);
        let diag = ((w * w + h * h) as f64).sqrt();
        let p = SnapParams {
            corridor_px: 0.005 * diag,
            snap_radius_px: 0.003 * diag,
            sigma_px: 1.0,
        };
        g.bench_function(format!("{name}_12_vertices"), |b| {
            b.iter(|| snap_polygon(&gray, &poly, &[], &p))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_segment);
criterion_main!(benches);
