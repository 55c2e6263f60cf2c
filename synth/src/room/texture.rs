//! The mild painted texture: low-contrast floor tiles (their edges along the
//! view axis converge to V) and value noise on walls and ceiling. Texture
//! contrast fades out where a texel gets smaller than a few pixels, so that far
//! surfaces near the horizon do not alias.

use super::geometry::Surface;
use super::{Palette, Room};
use crate::rng::{floor_i64, hash2, value_noise};

/// 0 below `a`, 1 above `b`, smooth between.
fn smoothstep(a: f64, b: f64, x: f64) -> f64 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Contrast kept for a texel of `cell` world units when a pixel covers `footprint`.
fn fade(cell: f64, footprint: f64) -> f64 {
    smoothstep(2.0, 6.0, cell / footprint)
}

/// Two octaves of value noise with footprint fading, in [-1, 1].
fn noise2(seed: u64, a: f64, b: f64, cell: f64, footprint: f64) -> f64 {
    let mut n = 0.0;
    let k1 = fade(cell, footprint);
    if k1 > 0.0 {
        n += 0.7 * k1 * value_noise(seed, a / cell, b / cell);
    }
    let c2 = cell * 0.25;
    let k2 = fade(c2, footprint);
    if k2 > 0.0 {
        n += 0.3 * k2 * value_noise(seed ^ 0xA5A5, a / c2, b / c2);
    }
    n
}

/// The albedo of `surface` at camera-frame point `p` (depth `p[2]`), for a
/// camera of focal length `focal_px`. Objects are not handled here.
pub fn surface_albedo(
    pal: &Palette,
    room: &Room,
    surface: Surface,
    p: [f64; 3],
    focal_px: f64,
) -> [f64; 3] {
    let d = p[2];
    let along = d / focal_px; // footprint across the view axis
    let cell = room.eye_height * 0.8;
    let (base, factor) = match surface {
        Surface::Floor => {
            let [t, ox, od] = pal.tile;
            let i = floor_i64((p[0] - ox) / t);
            let j = floor_i64((d - od) / t);
            let checker = if (i + j) & 1 == 0 { 1.0 } else { -1.0 };
            let footprint = along.max(d * along / room.eye_height);
            let k = pal.tile_contrast * fade(t, footprint);
            (
                pal.floor,
                1.0 + k * (checker + 0.5 * hash2(pal.noise_seed, i, j)),
            )
        }
        Surface::WallLeft | Surface::WallRight => {
            let dist = if surface == Surface::WallLeft {
                room.left
            } else {
                room.right
            };
            let footprint = along.max(d * along / dist);
            let seed = pal.noise_seed ^ if surface == Surface::WallLeft { 1 } else { 2 };
            (
                pal.walls,
                1.0 + pal.noise_amplitude * noise2(seed, d, p[1], cell, footprint),
            )
        }
        Surface::BackWall => (
            pal.back_wall,
            1.0 + pal.noise_amplitude * noise2(pal.noise_seed ^ 3, p[0], p[1], cell, along),
        ),
        Surface::Ceiling => {
            let above = room.ceiling.map_or(1.0, |c| c - room.eye_height);
            let footprint = along.max(d * along / above);
            (
                pal.ceiling,
                1.0 + pal.noise_amplitude * noise2(pal.noise_seed ^ 4, p[0], d, cell, footprint),
            )
        }
        Surface::Object(_) => ([0.5; 3], 1.0),
    };
    base.map(|c| (c * factor).clamp(0.0, 1.0))
}
