//! One-point-perspective rooms: configuration, the random scene (camera, room
//! box, objects, light) and its rendering with ground truth ([`Painting`]).
//!
//! Scene generation works in *normalised image units* (image width = 1, height =
//! the aspect ratio), so the same seed and aspect ratio give the same scene at
//! every resolution; only the pixel grid that samples it changes.

mod generate;
mod geometry;
mod painting;
mod render;
mod texture;

pub use geometry::{Hit, Surface};
pub use painting::{Contact, Ellipse, Layers, Painting, Primitive, SegmentInfo, SegmentKind};

/// A figure's body ellipsoid is centred this many vertical radii above the floor.
pub(crate) const FIGURE_CUT: f64 = 0.8;

/// The kinds of object a room can hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObjectKind {
    /// A Lambertian sphere resting on the floor.
    Sphere,
    /// A vertical cylinder standing on the floor (side and top cap).
    Cylinder,
    /// A standing figure: an upright ellipsoid body cut by the floor (so its feet
    /// stand on a flat elliptic footprint) and a sphere head.
    Figure,
}

impl ObjectKind {
    /// The prefix of the segment names (`sphere`, `cylinder`, `figure`).
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Sphere => "sphere",
            ObjectKind::Cylinder => "cylinder",
            ObjectKind::Figure => "figure",
        }
    }
}

/// What to randomise and what to force. `RoomConfig::new(seed)` randomises all.
///
/// Every random draw is made whatever is forced, so forcing one item (say the
/// vanishing point) leaves the rest of the scene as the seed made it (except
/// objects, whose placement depends on the room they must fit in).
#[derive(Clone, Debug, PartialEq)]
pub struct RoomConfig {
    /// The seed: the whole scene is a function of it (and of the aspect ratio).
    pub seed: u64,
    /// Force the vanishing point, as fractions `[x / width, y / height]`; values
    /// outside [0, 1] put it outside the image. Default: uniform in the middle 60 %.
    pub vanishing_point: Option<[f64; 2]>,
    /// Force a ceiling (`true`) or an open room whose walls rise out of the frame
    /// (`false`). Default: random, ceiling with probability 1/2.
    pub ceiling: Option<bool>,
    /// Force the number of objects (0 to 12). Default: 1 to 6. Fewer may be placed
    /// if they cannot fit without intersecting; check [`RoomScene::objects`].
    pub object_count: Option<usize>,
    /// Force the kinds of the objects, cycled in order. Default: random.
    pub object_kinds: Option<Vec<ObjectKind>>,
    /// Force the light direction (paper frame, towards the light; normalised;
    /// `z` must be positive). Default: 5–45° off the view axis, from above.
    pub light: Option<[f64; 3]>,
    /// Force the ambient term in [0, 1). Default: 0.08–0.25.
    pub ambient: Option<f64>,
    /// Paint mild texture (floor tiles, wall noise). Default `true`; `false`
    /// gives piecewise-constant albedo.
    pub texture: bool,
}

impl RoomConfig {
    /// Everything random from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            vanishing_point: None,
            ceiling: None,
            object_count: None,
            object_kinds: None,
            light: None,
            ambient: None,
            texture: true,
        }
    }
}

impl Default for RoomConfig {
    fn default() -> Self {
        Self::new(0)
    }
}

/// A pinhole camera looking along the room's axis: the principal point is the
/// vanishing point of every line parallel to the view axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Focal length in pixels.
    pub focal_px: f64,
    /// The vanishing point V = principal point, in pixels (`x` right, `y` down,
    /// pixel `(i, j)` covers `[i, i+1) × [j, j+1)`); may be outside the image.
    pub vanishing_point: [f64; 2],
}

impl Camera {
    /// The ray direction through image point `(u, v)` (pixels), camera frame,
    /// scaled so that its depth component is 1.
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        let [cx, cy] = self.vanishing_point;
        [(u - cx) / self.focal_px, -(v - cy) / self.focal_px, 1.0]
    }

    /// Projects a camera-frame point (`X`, `Y`, `D` with `D > 0`) to pixels.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        let [cx, cy] = self.vanishing_point;
        [
            cx + self.focal_px * p[0] / p[2],
            cy - self.focal_px * p[1] / p[2],
        ]
    }
}

/// The room box in the camera frame (`X` right, `Y` up, `D` depth; eye at the
/// origin). It extends towards the viewer past the picture plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Room {
    /// Height of the eye above the floor (the floor is `Y = −eye_height`).
    pub eye_height: f64,
    /// Distance from the eye to the left wall (`X = −left`).
    pub left: f64,
    /// Distance from the eye to the right wall (`X = +right`).
    pub right: f64,
    /// Depth of the back wall (`D = back`).
    pub back: f64,
    /// Height of the ceiling above the floor, or `None` for an open room.
    pub ceiling: Option<f64>,
}

/// An object's geometry in the camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A sphere; it rests on the floor (`centre.y − radius = −eye_height`).
    Sphere {
        /// Centre.
        centre: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// A vertical cylinder standing on the floor.
    Cylinder {
        /// Centre of the base disc (on the floor).
        base: [f64; 3],
        /// Radius.
        radius: f64,
        /// Height above the floor.
        height: f64,
    },
    /// A standing figure: ellipsoid body cut by the floor plus a sphere head.
    Figure {
        /// Centre of the body ellipsoid, 0.8 of its vertical radius above the floor.
        body_centre: [f64; 3],
        /// Body radii `[horizontal, vertical]`.
        body_radii: [f64; 2],
        /// Centre of the head.
        head_centre: [f64; 3],
        /// Radius of the head.
        head_radius: f64,
    },
}

impl Shape {
    /// Axis-aligned bounding box `(min, max)` of the part above the floor.
    pub fn bounds(&self, floor_y: f64) -> ([f64; 3], [f64; 3]) {
        match *self {
            Shape::Sphere {
                centre: c,
                radius: r,
            } => (
                [c[0] - r, c[1] - r, c[2] - r],
                [c[0] + r, c[1] + r, c[2] + r],
            ),
            Shape::Cylinder {
                base: b,
                radius: r,
                height,
            } => (
                [b[0] - r, b[1], b[2] - r],
                [b[0] + r, b[1] + height, b[2] + r],
            ),
            Shape::Figure {
                body_centre: c,
                body_radii: [rh, _],
                head_centre: h,
                head_radius: hr,
            } => {
                let w = rh.max(hr);
                (
                    [c[0] - w, floor_y, c[2] - w],
                    [c[0] + w, h[1] + hr, c[2] + w],
                )
            }
        }
    }

    /// Radius of the vertical cylinder around the object's axis that holds it.
    pub fn footprint_radius(&self) -> f64 {
        match *self {
            Shape::Sphere { radius, .. } | Shape::Cylinder { radius, .. } => radius,
            Shape::Figure {
                body_radii,
                head_radius,
                ..
            } => body_radii[0].max(head_radius),
        }
    }

    /// The object's vertical axis position `(X, D)`.
    pub fn axis(&self) -> [f64; 2] {
        match *self {
            Shape::Sphere { centre: c, .. }
            | Shape::Cylinder { base: c, .. }
            | Shape::Figure { body_centre: c, .. } => [c[0], c[2]],
        }
    }

    /// The object's point on the floor nearest the eye (camera frame).
    pub fn foot(&self) -> [f64; 3] {
        match *self {
            Shape::Sphere { centre: c, radius } => [c[0], c[1] - radius, c[2]],
            Shape::Cylinder {
                base: b, radius, ..
            } => [b[0], b[1], b[2] - radius],
            Shape::Figure {
                body_centre: c,
                body_radii: [rh, rv],
                ..
            } => {
                // The floor cuts the body FIGURE_CUT · rv below its centre; the
                // footprint's radius follows from the ellipse equation.
                let r = rh * (1.0 - FIGURE_CUT * FIGURE_CUT).sqrt();
                [c[0], c[1] - FIGURE_CUT * rv, c[2] - r]
            }
        }
    }

    /// Top of the object (`Y`).
    pub fn top(&self, floor_y: f64) -> f64 {
        self.bounds(floor_y).1[1]
    }
}

/// One object of the room.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    /// Its kind.
    pub kind: ObjectKind,
    /// Its segment name (`sphere_1`, `cylinder_2`, `figure_3`: kind and 1-based index).
    pub name: String,
    /// Its label in the label map.
    pub label: u32,
    /// Its geometry.
    pub shape: Shape,
    /// Its uniform linear-RGB albedo.
    pub albedo: [f64; 3],
}

/// Surface colours and texture parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Palette {
    /// Floor linear-RGB albedo.
    pub floor: [f64; 3],
    /// Side walls linear-RGB albedo.
    pub walls: [f64; 3],
    /// Back wall linear-RGB albedo.
    pub back_wall: [f64; 3],
    /// Ceiling linear-RGB albedo.
    pub ceiling: [f64; 3],
    /// Floor tile size (world units) and offsets of the tile grid in `X` and `D`.
    pub tile: [f64; 3],
    /// Relative contrast of the tile checker (0 without texture).
    pub tile_contrast: f64,
    /// Relative amplitude of the wall noise (0 without texture).
    pub noise_amplitude: f64,
    /// Seed of the texture hashes.
    pub noise_seed: u64,
}

/// The labels of the room surfaces (objects follow, from 5 or 6 on).
pub mod labels {
    /// The floor.
    pub const FLOOR: u32 = 1;
    /// The left wall.
    pub const WALL_LEFT: u32 = 2;
    /// The right wall.
    pub const WALL_RIGHT: u32 = 3;
    /// The back wall.
    pub const BACK_WALL: u32 = 4;
    /// The ceiling, when there is one (objects then start at 6, else at 5).
    pub const CEILING: u32 = 5;
}

/// A random room: camera, box, objects, light and colours.
#[derive(Clone, Debug, PartialEq)]
pub struct RoomScene {
    /// The configuration it came from.
    pub config: RoomConfig,
    /// The camera at the requested resolution.
    pub camera: Camera,
    /// The room box.
    pub room: Room,
    /// The objects, in index order.
    pub objects: Vec<Object>,
    /// Unit light direction, paper frame (`x` right, `y` up, `z` towards the viewer).
    pub light: [f64; 3],
    /// Ambient term: radiance = albedo · (ambient + (1 − ambient) · max(0, N·L)).
    pub ambient: f64,
    /// Colours and texture.
    pub palette: Palette,
}

#[cfg(test)]
mod tests;
