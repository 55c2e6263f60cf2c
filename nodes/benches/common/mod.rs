//! Inputs shared by the benches: the peers' scene layout and a textured gray.
#![allow(dead_code)]

/// The binary's allocator (`src/main.rs`), so that benches measure what
/// the product runs.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use rilievo_nodes::Raster;
use rilievo_nodes::value::Labels;

/// The reference's scene layout, in units of the image height.
pub fn peer_labels(w: usize, h: usize) -> Labels {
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

pub fn noise_gray(w: usize, h: usize) -> Raster<f32> {
    let mut s = 0x9e37_79b9u32;
    Raster::from_fn(w, h, |x, y| {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        0.3 + 0.4 * ((x + y) % 97) as f32 / 97.0 + 0.1 * (s >> 8) as f32 / (1 << 24) as f32
    })
}
