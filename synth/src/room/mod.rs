//! One-point-perspective rooms: configuration, the random scene (camera, room
//! box, objects, light) and its rendering with ground truth ([`Painting`]).
//!
//! Scene generation works in *normalised image units* (image width = 1, height =
//! the aspect ratio), so the same seed and aspect ratio give the same scene at
//! every resolution; only the pixel grid that samples it changes.

mod geometry;
mod render;
mod texture;

pub use geometry::{Hit, Surface};
pub use render::{Contact, Ellipse, Layers, Painting, Primitive, SegmentInfo, SegmentKind};

use crate::rng::SplitMix64;
use geometry::dot;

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

/// A camera in normalised image units (width 1).
#[derive(Clone, Copy)]
struct NormCam {
    f: f64,
    cx: f64,
    cy: f64,
    aspect: f64,
}

impl NormCam {
    fn project(&self, p: [f64; 3]) -> [f64; 2] {
        [
            self.cx + self.f * p[0] / p[2],
            self.cy - self.f * p[1] / p[2],
        ]
    }

    /// Image bounding box `[u0, v0, u1, v1]` of a world box in front of the eye.
    fn project_box(&self, (lo, hi): ([f64; 3], [f64; 3])) -> [f64; 4] {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for k in 0..8 {
            let p = [
                if k & 1 == 0 { lo[0] } else { hi[0] },
                if k & 2 == 0 { lo[1] } else { hi[1] },
                if k & 4 == 0 { lo[2] } else { hi[2] },
            ];
            let [u, v] = self.project(p);
            b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
        }
        b
    }
}

fn jitter(rng: &mut SplitMix64, base: [f64; 3], amount: f64) -> [f64; 3] {
    let s = rng.range(1.0 - amount, 1.0 + amount);
    base.map(|c| (c * s * rng.range(1.0 - amount / 2.0, 1.0 + amount / 2.0)).clamp(0.02, 0.95))
}

impl RoomScene {
    /// The scene for `config` at `width × height` pixels.
    pub fn generate(config: &RoomConfig, width: usize, height: usize) -> Self {
        let mut rng = SplitMix64::new(config.seed ^ 0x5EED_0FA1_2014);
        let aspect = if width == 0 {
            1.0
        } else {
            height as f64 / width as f64
        };

        // Camera and vanishing point (always drawn, then maybe overridden).
        let f = rng.range(1.0, 1.6);
        let vp_rand = [rng.range(0.2, 0.8), rng.range(0.2, 0.8)];
        let [vx, vy] = config.vanishing_point.unwrap_or(vp_rand);
        let cam = NormCam {
            f,
            cx: vx,
            cy: vy * aspect,
            aspect,
        };

        // Room: the back wall's image rectangle around V, as fractions of the
        // distance from V to each image edge; that fixes the box given the eye height.
        let eye = rng.range(1.2, 1.8);
        let fr = [
            rng.range(0.3, 0.65),
            rng.range(0.3, 0.65),
            rng.range(0.3, 0.6),
            rng.range(0.25, 0.5),
        ];
        let ceiling_rand = rng.next_f64() < 0.5;
        let el = fr[0] * cam.cx.max(0.25);
        let er = fr[1] * (1.0 - cam.cx).max(0.25);
        let et = fr[2] * cam.cy.max(0.25 * aspect);
        let eb = fr[3] * (aspect - cam.cy).max(0.25 * aspect);
        let back = f * eye / eb;
        let room = Room {
            eye_height: eye,
            left: el * back / f,
            right: er * back / f,
            back,
            ceiling: config
                .ceiling
                .unwrap_or(ceiling_rand)
                .then_some(eye + et * back / f),
        };

        // Light and ambient.
        let theta = rng.range(5.0, 45.0).to_radians();
        let phi = rng.range(20.0, 160.0).to_radians();
        let light_rand = [
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        ];
        let light = config.light.map_or(light_rand, |l| {
            let n = dot(l, l).sqrt();
            if n > 0.0 && l[2] > 0.0 {
                l.map(|c| c / n)
            } else {
                light_rand
            }
        });
        let ambient_rand = rng.range(0.08, 0.25);
        let ambient = config.ambient.map_or(ambient_rand, |a| a.clamp(0.0, 0.99));

        // Colours.
        let floor = jitter(&mut rng, [0.45, 0.33, 0.22], 0.25);
        let walls = jitter(&mut rng, [0.62, 0.58, 0.48], 0.2);
        let back_wall = jitter(&mut rng, [0.45, 0.55, 0.68], 0.15);
        let ceiling = jitter(&mut rng, [0.75, 0.73, 0.7], 0.1);
        let tile = [
            eye * rng.range(0.3, 0.6),
            rng.range(0.0, 1.0),
            rng.range(0.0, 1.0),
        ];
        let tile = [tile[0], tile[1] * tile[0], tile[2] * tile[0]];
        let tile_contrast = rng.range(0.04, 0.08);
        let noise_amplitude = rng.range(0.03, 0.06);
        let noise_seed = rng.next_u64();
        let palette = Palette {
            floor,
            walls,
            back_wall,
            ceiling,
            tile,
            tile_contrast: if config.texture { tile_contrast } else { 0.0 },
            noise_amplitude: if config.texture { noise_amplitude } else { 0.0 },
            noise_seed,
        };

        let first_label = if room.ceiling.is_some() {
            labels::CEILING + 1
        } else {
            labels::CEILING
        };
        let objects = place_objects(
            &mut rng,
            config,
            &[floor, walls, back_wall, ceiling],
            &cam,
            &room,
            first_label,
        );

        let camera = Camera {
            width,
            height,
            focal_px: f * width as f64,
            vanishing_point: [cam.cx * width as f64, cam.cy * width as f64],
        };
        Self {
            config: config.clone(),
            camera,
            room,
            objects,
            light,
            ambient,
            palette,
        }
    }
}

/// Random objects that fit in the room without touching each other or the walls,
/// wholly inside the frame, and that do not hide each other's lowest point.
fn place_objects(
    rng: &mut SplitMix64,
    config: &RoomConfig,
    room_colours: &[[f64; 3]],
    cam: &NormCam,
    room: &Room,
    first_label: u32,
) -> Vec<Object> {
    let count = config
        .object_count
        .map_or_else(|| rng.int(1, 6), |n| n.min(12));
    let floor_y = -room.eye_height;
    let e = room.eye_height;
    let margin = 0.02 * e;
    let frame = 0.01;
    // Rows of the floor between the back wall's foot and the image bottom.
    let v_back = cam.cy + cam.f * e / room.back;
    let v_lo = v_back.max(cam.cy + 0.02 * cam.aspect);
    let v_hi = cam.aspect - frame;
    let mut placed: Vec<(Object, [f64; 4])> = Vec::new();
    for i in 0..count {
        let kind = match &config.object_kinds {
            Some(k) if !k.is_empty() => k[i % k.len()],
            _ => [ObjectKind::Sphere, ObjectKind::Cylinder, ObjectKind::Figure][rng.int(0, 2)],
        };
        // A colour that differs from the room's and from the other objects'
        // (at least 0.15 apart in linear RGB), so segmentation has edges to find.
        let mut albedo = [0.5; 3];
        for _ in 0..64 {
            albedo = [
                rng.range(0.15, 0.85),
                rng.range(0.15, 0.85),
                rng.range(0.15, 0.85),
            ];
            let others = room_colours
                .iter()
                .chain(placed.iter().map(|(o, _)| &o.albedo));
            if others
                .into_iter()
                .all(|c| colour_distance(*c, albedo) > 0.15)
            {
                break;
            }
        }
        for _attempt in 0..300 {
            if v_hi <= v_lo {
                break;
            }
            let v = rng.range(v_lo, v_hi);
            let u = rng.range(0.05, 0.95);
            let size = rng.next_f64();
            let shape0 = make_shape(kind, size, e, [0.0, 0.0]);
            let r = shape0.footprint_radius();
            let d = cam.f * e / (v - cam.cy) + r;
            let x = (u - cam.cx) * d / cam.f;
            let shape = make_shape(kind, size, e, [x, d]);
            if d + r > room.back - margin
                || x - r < -room.left + margin
                || x + r > room.right - margin
            {
                continue;
            }
            if room
                .ceiling
                .is_some_and(|c| shape.top(floor_y) > c - e - margin)
            {
                continue;
            }
            let b = cam.project_box(shape.bounds(floor_y));
            if b[0] < frame || b[1] < frame || b[2] > 1.0 - frame || b[3] > cam.aspect - frame {
                continue;
            }
            if b[3] - b[1] < 0.06 * cam.aspect {
                continue;
            }
            let ok = placed.iter().all(|(o, ob)| {
                let [ax, ad] = o.shape.axis();
                let gap = ((ax - x).powi(2) + (ad - d).powi(2)).sqrt();
                gap > r + o.shape.footprint_radius() + margin && !hides_bottom(&b, d, ob, ad)
            });
            if !ok {
                continue;
            }
            let label = first_label + placed.len() as u32;
            let name = format!("{}_{}", kind.name(), i + 1);
            placed.push((
                Object {
                    kind,
                    name,
                    label,
                    shape,
                    albedo,
                },
                b,
            ));
            break;
        }
    }
    placed.into_iter().map(|(o, _)| o).collect()
}

fn colour_distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Whether one of two objects (image boxes `a`, `b` at axis depths `da`, `db`)
/// may hide the lowest part of the other: the nearer may overlap the farther
/// only on its outer 30 % on one side, so the farther's contact stays visible.
fn hides_bottom(a: &[f64; 4], da: f64, b: &[f64; 4], db: f64) -> bool {
    let (near, far) = if da < db { (a, b) } else { (b, a) };
    let overlap_x = near[2].min(far[2]) - near[0].max(far[0]);
    let overlap_y = near[3].min(far[3]) - near[1].max(far[1]);
    overlap_x > 0.0 && overlap_y > 0.0 && overlap_x > 0.3 * (far[2] - far[0])
}

/// A shape of `kind` whose size is set by `s ∈ [0, 1)`, standing on the floor
/// with its axis at `(X, D) = at`.
fn make_shape(kind: ObjectKind, s: f64, eye: f64, at: [f64; 2]) -> Shape {
    let floor_y = -eye;
    let [x, d] = at;
    match kind {
        ObjectKind::Sphere => {
            let r = eye * (0.15 + 0.3 * s);
            Shape::Sphere {
                centre: [x, floor_y + r, d],
                radius: r,
            }
        }
        ObjectKind::Cylinder => {
            let r = eye * (0.1 + 0.2 * s);
            Shape::Cylinder {
                base: [x, floor_y, d],
                radius: r,
                height: eye * (0.5 + 0.9 * (1.0 - s)) + 2.0 * r,
            }
        }
        ObjectKind::Figure => {
            // Total height 0.8–1.25 eye heights; body ellipsoid centred at 0.8 of its
            // vertical radius above the floor, so its footprint radius is 0.6 rh.
            let t = eye * (0.8 + 0.45 * s);
            let rv = 0.78 * t / 1.8;
            let rh = 0.19 * t;
            let hr = 0.11 * t;
            let body_top = floor_y + 1.8 * rv;
            Shape::Figure {
                body_centre: [x, floor_y + 0.8 * rv, d],
                body_radii: [rh, rv],
                head_centre: [x, body_top + 0.85 * hr, d],
                head_radius: hr,
            }
        }
    }
}

#[cfg(test)]
mod tests;
