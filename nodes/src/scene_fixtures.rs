//! A hand-made room for the scene nodes' unit tests.

use crate::raster::Raster;
use crate::scene::Scene;
use crate::value::Labels;

/// Labels of the hand-made room.
pub mod label {
    /// The floor.
    pub const FLOOR: u32 = 1;
    /// The left wall.
    pub const LEFT: u32 = 2;
    /// The right wall.
    pub const RIGHT: u32 = 3;
    /// The back wall.
    pub const BACK: u32 = 4;
    /// The ceiling.
    pub const CEILING: u32 = 5;
    /// A figure standing on the floor.
    pub const FIGURE: u32 = 6;
    /// A cloud off both lines.
    pub const CLOUD: u32 = 7;
}

/// The vanishing point of [`room`].
pub const V: [f64; 2] = [20.0, 10.0];

/// A 40×30 room with V at (20, 10): floor below, two walls meeting the
/// horizon, a back wall in the middle, a ceiling strip above, a figure on the
/// floor and a cloud off both lines (see [`label`]).
pub fn room() -> Labels {
    Labels::from_raster(Raster::from_fn(40, 30, |x, y| {
        let (x, y) = (x as i32, y as i32);
        if (24..28).contains(&x) && (16..24).contains(&y) {
            label::FIGURE
        } else if (2..5).contains(&x) && (1..3).contains(&y) {
            label::CLOUD
        } else if (14..26).contains(&x) && (6..14).contains(&y) {
            label::BACK
        } else if y < 6 && (8..32).contains(&x) {
            label::CEILING
        } else if y >= 14 && (x - 20).abs() * 8 <= (y - 10) * 12 + 12 {
            label::FLOOR
        } else if x < 20 {
            label::LEFT
        } else {
            label::RIGHT
        }
    }))
}

/// The scene of [`room`] with only its vanishing point.
pub fn scene() -> Scene {
    Scene::new((40, 30), V, 0.9)
}
