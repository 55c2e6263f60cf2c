//! Synthetic "paintings" with ground truth, for rilievo's accuracy tests and
//! benches. Plain data out (sizes and `Vec`s): this crate does not depend on
//! `rilievo-nodes`, which dev-depends on it.
//!
//! # API in one screen
//!
//! ```text
//! RoomConfig::new(seed)            all random; force with pub fields:
//!     .vanishing_point = Some([fx, fy])   fractions of width/height (may be outside [0,1])
//!     .ceiling / .object_count / .object_kinds / .light / .ambient / .texture
//! RoomScene::generate(&cfg, w, h)  → camera (focal_px, vanishing_point), room box,
//!                                    objects (3D shapes, albedo), light, ambient
//! scene.render()                   → Painting with every layer
//! scene.render_layers(Layers::IMAGE)  → only rgb + labels (benches at 20 MP)
//! room(seed, w, h)                 shorthand for RoomScene::generate(&RoomConfig::new(seed), w, h).render()
//!
//! Painting { width, height,
//!     rgb: Vec<u8> (sRGB8, 3/px), labels: Vec<u32>, relief: Vec<f32> (h = Z_near/Z),
//!     flat: Vec<f32> (flat-layered truth), normals: Vec<[f32;3]> (paper frame),
//!     shading: Vec<f32> (max(0, N·L)), albedo: Vec<[f32;3]> (linear RGB),
//!     segments: Vec<SegmentInfo>, z_near, scene }
//!   .segment("floor") .label_of("floor") .vanishing_point() .camera() .light() .ambient()
//!   .floor_height_at(v) .wall_height_at(u)
//!   .write_image_png(path) .write_labels_png(path)
//! SegmentInfo { label, name, kind (plane_class()), pixel_count,
//!     contact: Option<Contact { row, height, depth, foot_px, foot_height }>,
//!     flat_height, primitive: Option<Primitive::{Sphere, Cylinder, Figure}> }
//!
//! sphere(size, radius_px, light, ambient) / ellipsoid(w, h, [ax, ay, az], ..) /
//! bumps(w, h, seed, ..) / bust(w, h, ..)
//!                                  → ShapeImage { gray, rgb, mask, normals, height_px, shading }
//!                                    (orthographic, flat background N = (0,0,1))
//! relief_field(w, h, seed)         → Vec<f32> in [0, 1] (ramp + bumps + stepped plateaus)
//! write_png_rgb8 / write_png_labels / write_png_gray16 / write_png_height16
//! ```
//!
//! # The room
//!
//! **Camera.** A pinhole at the origin looking along the room's axis. Camera
//! frame: `X` right, `Y` up, `D` the depth along the view axis (the paper's frame
//! is `x = X`, `y = Y`, `z = −D`, towards the viewer). Pixel `(i, j)` covers
//! `[i, i+1) × [j, j+1)` with `y` down; rays go through pixel centres
//! `(u, v) = (i + 0.5, j + 0.5)` with direction `((u − vx)/f, −(v − vy)/f, 1)`,
//! where `f` is [`Camera::focal_px`] and `V = (vx, vy)` is
//! [`Camera::vanishing_point`], the principal point: every line parallel to the
//! view axis (floor tile edges, the wall–floor corners) converges to it. The
//! horizon is the row `v = vy`, the vertical line `l_v` the column `u = vx`.
//!
//! **Room.** A box seen from inside: floor `Y = −eye_height`, left wall
//! `X = −left`, right wall `X = right`, back wall `D = back`, optionally a ceiling;
//! it extends towards the viewer past the picture plane, so every pixel hits
//! something. Without a ceiling the walls and back wall rise out of the frame.
//! The box is chosen so that the back wall spans 25–65 % of the distance from V
//! to each image edge (so floor, both walls and back wall are visible when V is
//! inside the image). The focal length is 1.0–1.6 image widths. With V forced
//! outside the image a wall may be out of view; with V below the image there is
//! no visible floor and so no objects.
//!
//! **Objects** (1–6 by default) stand on the floor, do not intersect each other
//! or the walls, are wholly inside the frame, and may occlude each other, but
//! never hide the lowest part of a farther one (so its contact row is its true
//! one): spheres resting on the floor, vertical cylinders (side and top cap), and
//! figures (an upright ellipsoid body cut by the floor, so the feet stand on a
//! flat footprint, with a sphere head).
//!
//! **Light.** Lambertian: radiance = albedo · (ambient + (1 − ambient)·max(0, N·L)),
//! `L` a unit vector in the paper's frame (towards the light, `lz > 0`, by
//! default 5–45° off the view axis and from above). **No cast shadows**; in the
//! attached shadow (`N·L < 0`) a surface shows the ambient term only. The image
//! is that radiance encoded as 8-bit sRGB (no dithering).
//!
//! **Texture.** Low-contrast floor tiles (a checker of ±4–8 % with a little
//! per-tile variation) whose edges along the view axis converge to V, mild value
//! noise (±3–6 %) on walls and ceiling, one uniform albedo colour per object.
//! Texture contrast fades where a texel shrinks below a few pixels (no aliasing
//! near the horizon). `RoomConfig::texture = false` removes it.
//!
//! **Heights.** The true bas-relief height of a pixel is `h = Z_near / Z` with
//! `Z` the depth (along the view axis) of the surface seen at the pixel centre and
//! `Z_near` the smallest such depth in the image; so `h ∈ (0, 1]`, `h = 1` at the
//! nearest pixel and `h → 0` towards the horizon. On the floor
//! `h = Z_near (v − vy) / (f · eye_height)`: linear in the row, 0 on the horizon.
//! On a side wall `h = Z_near |u − vx| / (f · distance)`: linear in the column
//! distance to `l_v`. The back wall is constant `Z_near / back`. The
//! **flat-layered** truth (`Painting::flat`, the paper's §2.2) is the same on the
//! floor, walls, ceiling and back wall, and constant on each object at the floor
//! height of its contact row ([`Contact`]: the lowest visible row of the object,
//! which is what the paper's plane tree uses).
//!
//! **Normals** are the surfaces' true unit normals in the paper's frame. In
//! perspective the eye sees slightly past an object's outline when it is off the
//! axis, so a few outline pixels have `nz` a little below 0 (visible normals
//! always face the eye: `N · ray ≤ 0`); clamp if an algorithm assumes `nz ≥ 0`.
//!
//! **Labels.** One label per segment, never 0 (0 would mean "hit nothing", which
//! a closed room never does): `floor` 1, `wall_left` 2, `wall_right` 3,
//! `back_wall` 4, `ceiling` 5 (if any), then the objects in index order,
//! named by kind and 1-based object index: `sphere_1`, `cylinder_2`, `figure_3`.
//! [`Painting::segments`] lists the segments with at least one visible pixel
//! (a wall can be out of view when V is forced outside the image).
//!
//! **Determinism and scale.** Everything is a function of the seed (own
//! SplitMix64, no `rand`) and of the aspect ratio: the scene is generated in
//! normalised image units (width 1), so the same seed at two resolutions of the
//! same aspect ratio gives the same scene, scaled (V and `f` scale with the
//! width). Rendering is bit-identical whatever the thread count.
//!
//! # Example
//!
//! ```
//! use rilievo_synth::{RoomConfig, RoomScene};
//!
//! let mut cfg = RoomConfig::new(42);
//! cfg.vanishing_point = Some([0.5, 0.4]);
//! let p = RoomScene::generate(&cfg, 240, 160).render();
//! assert_eq!(p.labels.len(), 240 * 160);
//! let floor = p.segment("floor").expect("the floor is visible");
//! assert_eq!(floor.kind.plane_class(), "horizontal_lower");
//! for s in p.segments.iter().filter(|s| s.contact.is_some()) {
//!     let c = s.contact.expect("objects have a contact");
//!     // A standing object's flat-layered height is the floor's height at its feet.
//!     assert!((f64::from(c.height) - p.floor_height_at(c.row as f64 + 0.5)).abs() < 1e-6);
//! }
//! ```
//!
//! # Modules
//!
//! - `room`: configuration, scene generation, ray casting, rendering.
//! - `shapes`: single Lambertian sphere / ellipsoid / bump field / face-like bust images.
//! - `relief`: a piecewise-smooth height field for mesh benches.
//! - `png_io`: PNG writers.
//! - `rng`, `color`: SplitMix64 and value noise; the sRGB curve.

mod color;
mod png_io;
mod relief;
pub mod rng;
mod room;
mod shapes;

pub use color::{encode_srgb8, linear_to_srgb, srgb_to_linear};
pub use png_io::{write_png_gray16, write_png_height16, write_png_labels, write_png_rgb8};
pub use relief::relief_field;
pub use room::{
    Camera, Contact, Ellipse, Hit, Layers, Object, ObjectKind, Painting, Palette, Primitive, Room,
    RoomConfig, RoomScene, SegmentInfo, SegmentKind, Shape, Surface, labels,
};
pub use shapes::{ShapeImage, bumps, bust, ellipsoid, sphere};

/// A random room from `seed` at `width × height`, with every layer: shorthand for
/// `RoomScene::generate(&RoomConfig::new(seed), width, height).render()`.
pub fn room(seed: u64, width: usize, height: usize) -> Painting {
    RoomScene::generate(&RoomConfig::new(seed), width, height).render()
}
