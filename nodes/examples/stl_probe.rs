//! Times the phases of writing the 20 MP grid STL: the grid solid, the STL
//! encoding, and writing the bytes to a file (then a rename), one by one:
//! `cargo run --release -p rilievo-nodes --example stl_probe -- 5472 3648 [DIR]`.
#![allow(missing_docs, clippy::unwrap_used)]

use std::time::Instant;

use rilievo_nodes::Limits;
use rilievo_nodes::Raster;
use rilievo_nodes::export_stl::{encode_stl, header};
use rilievo_nodes::mesh::{MeshMode, MeshOptions, build_mesh};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let w: usize = args.first().and_then(|a| a.parse().ok()).unwrap_or(5472);
    let h: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(3648);
    let dir = std::path::PathBuf::from(args.get(2).cloned().unwrap_or_else(|| "/tmp".into()));
    let z = Raster::from_vec(w, h, rilievo_synth::relief_field(w, h, 1))
        .unwrap()
        .map(|v| v * 8.0);
    let o = MeshOptions {
        mode: MeshMode::Grid,
        max_error_mm: 0.05,
        max_triangles: u64::MAX,
        base_mm: 5.0,
    };
    let ok = |_| Ok(());
    for rep in 0..3 {
        let t0 = Instant::now();
        let m = build_mesh(&z, 0.1, &o, &Limits::default(), &ok)
            .unwrap()
            .mesh;
        let t1 = Instant::now();
        let bytes = encode_stl(&m, header(None).as_bytes(), u64::MAX).unwrap();
        let t2 = Instant::now();
        drop(m);
        let t3 = Instant::now();
        let (tmp, out) = (dir.join(".probe.stl.tmp"), dir.join("probe.stl"));
        std::fs::write(&tmp, &bytes).unwrap();
        std::fs::rename(&tmp, &out).unwrap();
        let t4 = Instant::now();
        drop(bytes);
        let t5 = Instant::now();
        println!(
            "rep {rep}: solid {:.3} s, encode {:.3} s, drop mesh {:.3} s, write+rename {:.3} s, drop bytes {:.3} s, total {:.3} s",
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64(),
            (t3 - t2).as_secs_f64(),
            (t4 - t3).as_secs_f64(),
            (t5 - t4).as_secs_f64(),
            (t5 - t0).as_secs_f64()
        );
        std::fs::remove_file(&out).unwrap();
    }
}
