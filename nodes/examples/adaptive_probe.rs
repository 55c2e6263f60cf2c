//! Times the adaptive mesh on the synthetic relief field at the error levels
//! of the hmm anchor (0.02 %, 0.1 %, 1 % of the height range), with 1
//! and 2 threads: `cargo run --release -p rilievo-nodes --example adaptive_probe -- 5472 3648`.
#![allow(missing_docs, clippy::unwrap_used)]

use std::time::Instant;

use rilievo_nodes::Raster;
use rilievo_nodes::mesh::adaptive::{TILE_SAMPLES, adaptive_surface, solid_triangles};

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (w, h) = (
        args.first().copied().unwrap_or(5472),
        args.get(1).copied().unwrap_or(3648),
    );
    let tile = args.get(2).copied().unwrap_or(TILE_SAMPLES);
    let seed = args.get(3).copied().unwrap_or(1) as u64;
    let z = Raster::from_vec(w, h, rilievo_synth::relief_field(w, h, seed)).unwrap();
    let (lo, hi) = z
        .data()
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let range = f64::from(hi - lo);
    let ok = |_| Ok(());
    let fracs: Vec<f64> = match std::env::var("FRACS") {
        Ok(v) => v.split(',').filter_map(|x| x.parse().ok()).collect(),
        Err(_) => vec![0.0002, 0.001, 0.01],
    };
    let threads: Vec<usize> = match std::env::var("THREADS") {
        Ok(v) => v.split(',').filter_map(|x| x.parse().ok()).collect(),
        Err(_) => vec![1, 2],
    };
    for threads in threads.iter().copied() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        for frac in fracs.iter().copied() {
            let t = Instant::now();
            let s =
                pool.install(|| adaptive_surface(&z, frac * range, u64::MAX, tile, &ok).unwrap());
            let dt = t.elapsed().as_secs_f64();
            let solid = solid_triangles(s.points.len() as u64, s.border_count(w, h) as u64);
            println!(
                "{w}x{h} threads {threads} error {:.2}% : {:.3} s, {} top triangles ({:.3}% of grid), {} solid, {} tiles, max err {:.5}",
                frac * 100.0,
                dt,
                s.triangles.len(),
                100.0 * s.triangles.len() as f64 / (2.0 * (w - 1) as f64 * (h - 1) as f64),
                solid,
                s.tiles,
                s.max_error / range
            );
        }
    }
}
