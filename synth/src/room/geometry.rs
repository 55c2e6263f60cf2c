//! Ray casting against the room box and the objects, in the camera frame
//! (`X` right, `Y` up, `D` depth along the view axis; the eye at the origin).
//!
//! A ray through a pixel is `t · d` with `d = ((u − cx)/f, −(v − cy)/f, 1)`, so
//! the ray parameter `t` *is* the depth `D` of the hit.

use super::{Room, Shape};

/// Which surface a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    /// The floor plane `Y = −eye_height`.
    Floor,
    /// The left wall `X = −left`.
    WallLeft,
    /// The right wall `X = +right`.
    WallRight,
    /// The back wall `D = back`.
    BackWall,
    /// The ceiling `Y = ceiling − eye_height`.
    Ceiling,
    /// Object number `i` (index into [`super::RoomScene::objects`]).
    Object(usize),
}

/// A ray hit: depth, surface and the outward unit normal in the camera frame.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Depth along the view axis (= ray parameter).
    pub depth: f64,
    /// The surface hit.
    pub surface: Surface,
    /// Outward unit normal, camera frame (`X`, `Y`, `D`).
    pub normal: [f64; 3],
}

/// The room box seen from inside: the nearest wall, floor, ceiling or back wall.
pub fn hit_room(room: &Room, d: [f64; 3]) -> Hit {
    let mut best = Hit {
        depth: room.back,
        surface: Surface::BackWall,
        normal: [0.0, 0.0, -1.0],
    };
    let mut consider = |t: f64, surface: Surface, normal: [f64; 3]| {
        if t > 0.0 && t < best.depth {
            best = Hit {
                depth: t,
                surface,
                normal,
            };
        }
    };
    if d[1] < 0.0 {
        consider(-room.eye_height / d[1], Surface::Floor, [0.0, 1.0, 0.0]);
    }
    if let Some(c) = room.ceiling
        && d[1] > 0.0
    {
        consider(
            (c - room.eye_height) / d[1],
            Surface::Ceiling,
            [0.0, -1.0, 0.0],
        );
    }
    if d[0] < 0.0 {
        consider(-room.left / d[0], Surface::WallLeft, [1.0, 0.0, 0.0]);
    }
    if d[0] > 0.0 {
        consider(room.right / d[0], Surface::WallRight, [-1.0, 0.0, 0.0]);
    }
    best
}

/// Smaller root of `a t² − 2 b t + c = 0` when real and positive.
fn near_root(a: f64, b: f64, c: f64) -> Option<f64> {
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (b - disc.sqrt()) / a;
    (t > 0.0).then_some(t)
}

/// First hit of the ray with an axis-aligned ellipsoid of radii
/// `(rh, rv, rh)` around `c`, ignoring hits below `floor_y`.
fn hit_ellipsoid(
    d: [f64; 3],
    c: [f64; 3],
    rh: f64,
    rv: f64,
    floor_y: f64,
) -> Option<(f64, [f64; 3])> {
    let s = [1.0 / rh, 1.0 / rv, 1.0 / rh];
    let ds = [d[0] * s[0], d[1] * s[1], d[2] * s[2]];
    let cs = [c[0] * s[0], c[1] * s[1], c[2] * s[2]];
    let a = dot(ds, ds);
    let b = dot(ds, cs);
    let cc = dot(cs, cs) - 1.0;
    let t = near_root(a, b, cc)?;
    let p = scale(d, t);
    if p[1] < floor_y {
        return None;
    }
    let g = [
        (p[0] - c[0]) * s[0] * s[0],
        (p[1] - c[1]) * s[1] * s[1],
        (p[2] - c[2]) * s[2] * s[2],
    ];
    Some((t, normalize(g)))
}

/// First hit of the ray with the shape, if any, and its outward unit normal.
pub fn hit_shape(shape: &Shape, floor_y: f64, d: [f64; 3]) -> Option<(f64, [f64; 3])> {
    match *shape {
        Shape::Sphere { centre, radius } => {
            hit_ellipsoid(d, centre, radius, radius, f64::NEG_INFINITY)
        }
        Shape::Cylinder {
            base,
            radius,
            height,
        } => {
            let top_y = base[1] + height;
            let mut best: Option<(f64, [f64; 3])> = None;
            // Side: (t dX − Xc)² + (t − Dc)² = r².
            let a = d[0] * d[0] + d[2] * d[2];
            let b = d[0] * base[0] + d[2] * base[2];
            let c = base[0] * base[0] + base[2] * base[2] - radius * radius;
            if let Some(t) = near_root(a, b, c) {
                let y = t * d[1];
                if y >= base[1] && y <= top_y {
                    let n = [
                        (t * d[0] - base[0]) / radius,
                        0.0,
                        (t * d[2] - base[2]) / radius,
                    ];
                    best = Some((t, n));
                }
            }
            // Top cap, seen when the eye is above it.
            if d[1] != 0.0 {
                let t = top_y / d[1];
                let (x, z) = (t * d[0] - base[0], t * d[2] - base[2]);
                if t > 0.0 && x * x + z * z <= radius * radius && best.is_none_or(|(bt, _)| t < bt)
                {
                    best = Some((t, [0.0, 1.0, 0.0]));
                }
            }
            best
        }
        Shape::Figure {
            body_centre,
            body_radii,
            head_centre,
            head_radius,
        } => {
            let body = hit_ellipsoid(d, body_centre, body_radii[0], body_radii[1], floor_y);
            let head = hit_ellipsoid(d, head_centre, head_radius, head_radius, f64::NEG_INFINITY);
            match (body, head) {
                (Some(b), Some(h)) => Some(if h.0 < b.0 { h } else { b }),
                (b, h) => b.or(h),
            }
        }
    }
}

/// Dot product.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// `a / |a|` (`a` must be non-zero).
pub fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    scale(a, 1.0 / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> Room {
        Room {
            eye_height: 1.5,
            left: 2.0,
            right: 3.0,
            back: 10.0,
            ceiling: Some(4.0),
        }
    }

    #[test]
    fn the_room_box_is_closed_and_the_depth_is_the_ray_parameter() {
        let r = room();
        assert_eq!(hit_room(&r, [0.0, 0.0, 1.0]).surface, Surface::BackWall);
        let h = hit_room(&r, [0.0, -0.5, 1.0]);
        assert_eq!(h.surface, Surface::Floor);
        assert!((h.depth - 3.0).abs() < 1e-12);
        let h = hit_room(&r, [-1.0, 0.0, 1.0]);
        assert_eq!(h.surface, Surface::WallLeft);
        assert!((h.depth - 2.0).abs() < 1e-12);
        assert_eq!(hit_room(&r, [1.0, 0.0, 1.0]).surface, Surface::WallRight);
        assert_eq!(hit_room(&r, [0.0, 1.0, 1.0]).surface, Surface::Ceiling);
    }

    #[test]
    fn sphere_cylinder_and_figure_hits() {
        let s = Shape::Sphere {
            centre: [0.0, 0.0, 5.0],
            radius: 1.0,
        };
        let (t, n) = hit_shape(&s, -1.5, [0.0, 0.0, 1.0]).unwrap();
        assert!((t - 4.0).abs() < 1e-12);
        assert!((n[2] + 1.0).abs() < 1e-12);
        assert!(hit_shape(&s, -1.5, [0.3, 0.0, 1.0]).is_none());

        let c = Shape::Cylinder {
            base: [0.0, -1.5, 5.0],
            radius: 0.5,
            height: 1.0,
        };
        let (t, n) = hit_shape(&c, -1.5, [0.0, -1.2 / 4.5, 1.0]).unwrap();
        assert!((t - 4.5).abs() < 1e-12);
        assert!((n[2] + 1.0).abs() < 1e-12);
        // Looking down on the top cap.
        let (_, n) = hit_shape(&c, -1.5, [0.0, -0.5 / 5.0, 1.0]).unwrap();
        assert_eq!(n, [0.0, 1.0, 0.0]);

        let f = Shape::Figure {
            body_centre: [0.0, -1.0, 5.0],
            body_radii: [0.3, 0.7],
            head_centre: [0.0, -0.1, 5.0],
            head_radius: 0.2,
        };
        let (t, _) = hit_shape(&f, -1.5, [0.0, -0.1 / 4.8, 1.0]).unwrap();
        assert!((t - 4.8).abs() < 1e-9, "{t}");
        // Below the floor line the body is cut off.
        assert!(hit_shape(&f, -1.5, [0.0, -1.65 / 5.0, 1.0]).is_none());
    }
}
