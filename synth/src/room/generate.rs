//! Drawing a random room from a seed: camera, box, light, colours, and objects
//! placed so that they fit without intersecting and keep their contact visible.

use super::geometry::dot;
use super::{
    Camera, FIGURE_CUT, Object, ObjectKind, Palette, Room, RoomConfig, RoomScene, Shape, labels,
};
use crate::rng::SplitMix64;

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
                body_centre: [x, floor_y + FIGURE_CUT * rv, d],
                body_radii: [rh, rv],
                head_centre: [x, body_top + 0.85 * hr, d],
                head_radius: hr,
            }
        }
    }
}
