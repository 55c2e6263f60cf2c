//! Fabrication benches: the regular grid solid of a height map written as
//! binary STL (0.79 MP and 20 MP = 40M triangles; peer: numpy-stl,
//! `peer_pipeline.py stl`, which also builds the solid and writes the file),
//! and the adaptive mesh on the synthetic relief field (floor ramp, smooth
//! bumps, plateau figures with steep steps) at 2 MP and 20 MP for maximum
//! errors of 0.02 %, 0.1 % and 1 % of the height range (anchor: hmm, the
//! issue's numbers). Run back to back with the peer: `scripts/bench-peers.sh stl`.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::export_stl::{encode_stl, header};
use rilievo_nodes::mesh::{MeshMode, MeshOptions, build_mesh};
use rilievo_nodes::{Limits, Raster};

fn field_mm(w: usize, h: usize) -> Raster<f32> {
    Raster::from_vec(w, h, rilievo_synth::relief_field(w, h, 1))
        .unwrap()
        .map(|z| z * 8.0)
}

fn opts(mode: MeshMode, max_error_mm: f64) -> MeshOptions {
    MeshOptions {
        mode,
        max_error_mm,
        max_triangles: u64::MAX,
        base_mm: 5.0,
    }
}

fn bench_stl(c: &mut Criterion) {
    let mut g = c.benchmark_group("stl");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    let dir = std::env::temp_dir().join("rilievo-bench-stl");
    std::fs::create_dir_all(&dir).unwrap();
    let ok = |_| Ok(());
    let head = header(Some([7; 32]));
    // The peer's sizes: 1024x768 (0.79 MP) and the 20 MP camera frame.
    for (name, w, h) in [("0.79MP", 1024, 768), ("20MP", 5472, 3648)] {
        let z = field_mm(w, h);
        let grid = opts(MeshMode::Grid, 0.05);
        let lim = Limits::default();
        g.bench_function(format!("grid_solid/{name}"), |b| {
            b.iter(|| build_mesh(&z, 0.1, &grid, &lim, &ok).unwrap())
        });
        let mesh = build_mesh(&z, 0.1, &grid, &lim, &ok).unwrap().mesh;
        g.bench_function(format!("encode/{name}"), |b| {
            b.iter(|| encode_stl(&mesh, head.as_bytes(), u64::MAX).unwrap())
        });
        drop(mesh);
        // What the graph does: mesh node, export node, then the engine's
        // write through a temporary file and a rename in the output folder.
        // `write_new`: no earlier output (removed first, inside the timing, as
        // the peer truncates its file); `write_replace`: renamed over the
        // previous run's file, so the page cache holds both until the rename.
        let (tmp, out) = (dir.join(".relief.stl.tmp"), dir.join("relief.stl"));
        for replace in [false, true] {
            let label = if replace {
                "write_replace"
            } else {
                "write_new"
            };
            g.bench_function(format!("solid+encode+{label}/{name}"), |b| {
                b.iter(|| {
                    if !replace {
                        let _ = std::fs::remove_file(&out);
                    }
                    let m = build_mesh(&z, 0.1, &grid, &lim, &ok).unwrap().mesh;
                    let bytes = encode_stl(&m, head.as_bytes(), u64::MAX).unwrap();
                    drop(m);
                    std::fs::write(&tmp, &bytes).unwrap();
                    std::fs::rename(&tmp, &out).unwrap();
                })
            });
        }
        let _ = std::fs::remove_file(&out);
    }
    g.finish();
}

fn bench_adaptive(c: &mut Criterion) {
    let mut g = c.benchmark_group("adaptive_mesh");
    g.sample_size(10).measurement_time(Duration::from_secs(15));
    let ok = |_| Ok(());
    for (name, w, h) in [("2MP", 1732, 1155), ("20MP", 5472, 3648)] {
        let z = field_mm(w, h);
        let (lo, hi) = z
            .data()
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let range = f64::from(hi - lo);
        for (label, frac) in [("0.02%", 0.0002), ("0.1%", 0.001), ("1%", 0.01)] {
            let o = opts(MeshMode::Adaptive, frac * range);
            let m = build_mesh(&z, 0.1, &o, &Limits::default(), &ok).unwrap();
            eprintln!(
                "adaptive {name} {label}: {} top triangles ({:.3} % of the grid), {} in the solid, {} tiles",
                m.top_triangles,
                100.0 * m.top_triangles as f64 / (2.0 * (w - 1) as f64 * (h - 1) as f64),
                m.mesh.triangles.len(),
                m.tiles
            );
            g.bench_function(format!("{name}/{label}"), |b| {
                b.iter(|| build_mesh(&z, 0.1, &o, &Limits::default(), &ok).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_stl, bench_adaptive);
criterion_main!(benches);
