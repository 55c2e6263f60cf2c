//! The rendered painting and its ground-truth metadata: layers, segments,
//! contacts, image-space primitives.

use super::{Camera, ObjectKind, RoomScene};

/// Which layers to render (the rest stay empty `Vec`s). A 20 MP painting with
/// every layer holds about 860 MB; benches usually want [`Layers::IMAGE`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layers {
    /// The 8-bit sRGB image.
    pub rgb: bool,
    /// The label map.
    pub labels: bool,
    /// The true bas-relief height `Z_near / Z`.
    pub relief: bool,
    /// The flat-layered ground truth.
    pub flat: bool,
    /// The true unit normals.
    pub normals: bool,
    /// The shading term `max(0, N·L)`.
    pub shading: bool,
    /// The linear-RGB albedo.
    pub albedo: bool,
}

impl Layers {
    /// Every layer.
    pub const ALL: Layers = Layers {
        rgb: true,
        labels: true,
        relief: true,
        flat: true,
        normals: true,
        shading: true,
        albedo: true,
    };
    /// The image and the label map only.
    pub const IMAGE: Layers = Layers {
        rgb: true,
        labels: true,
        relief: false,
        flat: false,
        normals: false,
        shading: false,
        albedo: false,
    };
}

/// What a segment is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SegmentKind {
    /// The floor (the main plane).
    Floor,
    /// The left wall.
    WallLeft,
    /// The right wall.
    WallRight,
    /// The back wall (frontal).
    BackWall,
    /// The ceiling.
    Ceiling,
    /// An object standing on the floor (frontal in the flat-layered relief).
    Object(ObjectKind),
}

impl SegmentKind {
    /// The plane class the paper's §2.2 gives it, spelled as in rilievo's
    /// `PlaneClass::name` (`horizontal_lower`, `vertical_left`, `frontal`, …).
    pub fn plane_class(self) -> &'static str {
        match self {
            SegmentKind::Floor => "horizontal_lower",
            SegmentKind::Ceiling => "horizontal_upper",
            SegmentKind::WallLeft => "vertical_left",
            SegmentKind::WallRight => "vertical_right",
            SegmentKind::BackWall | SegmentKind::Object(_) => "frontal",
        }
    }
}

/// Where an object meets the floor in the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// The lowest image row holding a visible pixel of the segment (what the
    /// paper's plane tree uses as the contact of a frontal plane on the floor).
    pub row: usize,
    /// The floor's true height at that row's pixel centres,
    /// `Z_near · (row + 0.5 − vy) / (f · eye_height)`.
    pub height: f32,
    /// The floor's depth at that row.
    pub depth: f64,
    /// The image of the object's nearest point on the floor: the touching point
    /// under a sphere's centre, the front of a cylinder's base or of a figure's
    /// footprint. For cylinders and figures it lies within a row of `row`; a
    /// sphere's outline bulges below it, so its `row` is lower.
    pub foot_px: [f64; 2],
    /// The floor's true height at `foot_px`.
    pub foot_height: f64,
}

/// An ellipse in the image (pixels, `y` down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ellipse {
    /// Centre.
    pub centre: [f64; 2],
    /// Semi-major and semi-minor axes.
    pub semi_axes: [f64; 2],
    /// Angle of the major axis from the image `x` axis, radians (towards `y` down).
    pub angle: f64,
}

/// Image-space geometry of an object, for the primitive tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Primitive {
    /// A sphere.
    Sphere {
        /// Projection of the 3D centre.
        centre_px: [f64; 2],
        /// Radius of the circle of the same area as the silhouette.
        radius_px: f64,
        /// The exact silhouette (an ellipse elongated away from V).
        silhouette: Ellipse,
    },
    /// A vertical cylinder; its axis projects to a vertical image line.
    Cylinder {
        /// Projection of the base centre (on the floor).
        axis_bottom_px: [f64; 2],
        /// Projection of the top centre.
        axis_top_px: [f64; 2],
        /// Half-width of the silhouette at the axis depth, `f · r / D`.
        radius_px: f64,
    },
    /// A figure.
    Figure {
        /// Projection of the head centre.
        head_centre_px: [f64; 2],
        /// Head radius, `f · r / D` at its centre depth.
        head_radius_px: f64,
        /// Projection of the body centre.
        body_centre_px: [f64; 2],
        /// Body radii `[horizontal, vertical]`, `f · r / D`.
        body_radii_px: [f64; 2],
    },
}

/// One segment of the label map.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentInfo {
    /// The label (never 0).
    pub label: u32,
    /// `floor`, `wall_left`, `wall_right`, `back_wall`, `ceiling`, `sphere_1`, …
    pub name: String,
    /// What it is.
    pub kind: SegmentKind,
    /// Visible pixels.
    pub pixel_count: usize,
    /// For objects: where they meet the floor.
    pub contact: Option<Contact>,
    /// For frontal segments (objects, back wall): their constant flat-layered height.
    pub flat_height: Option<f32>,
    /// For objects: their image-space geometry.
    pub primitive: Option<Primitive>,
}

/// A rendered synthetic painting with its ground truth. Every layer is
/// row-major, `width × height`, origin top-left; a layer not requested is empty.
#[derive(Clone, Debug)]
pub struct Painting {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// 8-bit sRGB, 3 bytes a pixel.
    pub rgb: Vec<u8>,
    /// One label a pixel (see [`Painting::segments`]).
    pub labels: Vec<u32>,
    /// True bas-relief height `h = Z_near / Z` ∈ (0, 1].
    pub relief: Vec<f32>,
    /// Flat-layered ground truth: floor, walls and ceiling as `relief`; objects
    /// constant at their contact height; back wall constant `Z_near / back`.
    pub flat: Vec<f32>,
    /// True unit normals, paper frame (`x` right, `y` up, `z` towards the viewer).
    pub normals: Vec<[f32; 3]>,
    /// `max(0, N·L)`, no albedo and no ambient.
    pub shading: Vec<f32>,
    /// Linear-RGB albedo.
    pub albedo: Vec<[f32; 3]>,
    /// Visible segments, sorted by label.
    pub segments: Vec<SegmentInfo>,
    /// The smallest depth of any pixel centre.
    pub z_near: f64,
    /// The scene it shows (camera, room, objects, light, ambient).
    pub scene: RoomScene,
}

impl Painting {
    /// The segment called `name`.
    pub fn segment(&self, name: &str) -> Option<&SegmentInfo> {
        self.segments.iter().find(|s| s.name == name)
    }

    /// The vanishing point in pixels.
    pub fn vanishing_point(&self) -> [f64; 2] {
        self.scene.camera.vanishing_point
    }

    /// The camera (focal length and vanishing point in pixels).
    pub fn camera(&self) -> &Camera {
        &self.scene.camera
    }

    /// The unit light direction, paper frame.
    pub fn light(&self) -> [f64; 3] {
        self.scene.light
    }

    /// The ambient term.
    pub fn ambient(&self) -> f64 {
        self.scene.ambient
    }

    /// The label of the segment called `name`.
    pub fn label_of(&self, name: &str) -> Option<u32> {
        self.segment(name).map(|s| s.label)
    }

    /// The floor's true height at image row coordinate `v` (pixels, `v = y + 0.5`
    /// at pixel centres): `Z_near · (v − vy) / (f · eye_height)`, 0 at the horizon.
    pub fn floor_height_at(&self, v: f64) -> f64 {
        let c = &self.scene.camera;
        self.z_near * (v - c.vanishing_point[1]) / (c.focal_px * self.scene.room.eye_height)
    }

    /// The true height of a side wall at column coordinate `u` (pixels):
    /// `Z_near · |u − vx| / (f · distance to the wall)`, 0 on the vertical line through V.
    pub fn wall_height_at(&self, u: f64) -> f64 {
        let c = &self.scene.camera;
        let dx = u - c.vanishing_point[0];
        let wall = if dx < 0.0 {
            self.scene.room.left
        } else {
            self.scene.room.right
        };
        self.z_near * dx.abs() / (c.focal_px * wall)
    }
}
