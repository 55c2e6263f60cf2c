//! What the benches share: the binary's allocator and a textured gray (the
//! peers' scene layout is `rilievo_nodes::testing::peer_scene_labels`).
#![allow(dead_code)]

/// The binary's allocator (`src/main.rs`), so that benches measure what
/// the product runs.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use rilievo_nodes::Raster;

/// A deterministic textured gray in [0.3, 0.8]: a diagonal ramp plus noise.
pub fn noise_gray(w: usize, h: usize) -> Raster<f32> {
    let mut s = 0x9e37_79b9u32;
    Raster::from_fn(w, h, |x, y| {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        0.3 + 0.4 * ((x + y) % 97) as f32 / 97.0 + 0.1 * (s >> 8) as f32 / (1 << 24) as f32
    })
}
