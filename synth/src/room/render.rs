//! Rendering a [`RoomScene`] by per-pixel ray casting (rayon over rows): the
//! sRGB image and every ground-truth layer ([`Painting`]).
//!
//! Two passes: the first, over the four corner pixels and the objects' image
//! boxes only, finds `Z_near` (the smallest depth of any pixel centre) and each
//! object's lowest visible row; the second casts every pixel and writes the
//! layers, which need `Z_near` and the objects' contact heights, and counts the
//! pixels of each segment.

use rayon::prelude::*;

use super::geometry::{Hit, Surface, dot, hit_room, hit_shape};
use super::painting::{Contact, Ellipse, Layers, Painting, Primitive, SegmentInfo, SegmentKind};
use super::texture::surface_albedo;
use super::{RoomScene, Shape, labels};
use crate::color::encode_srgb8;

/// Per-row statistics of the first pass.
#[derive(Clone)]
struct Stats {
    z_near: f64,
    count: Vec<usize>,
    lowest_row: Vec<Option<usize>>,
}

impl Stats {
    fn new(n: usize) -> Self {
        Self {
            z_near: f64::INFINITY,
            count: vec![0; n],
            lowest_row: vec![None; n],
        }
    }

    fn merge(mut self, o: Stats) -> Stats {
        self.z_near = self.z_near.min(o.z_near);
        for (a, b) in self.count.iter_mut().zip(&o.count) {
            *a += b;
        }
        for (a, b) in self.lowest_row.iter_mut().zip(&o.lowest_row) {
            *a = (*a).max(*b);
        }
        self
    }
}

/// The pixel rows of one band of every requested layer.
struct Row<'a> {
    y: usize,
    rgb: Option<&'a mut [u8]>,
    labels: Option<&'a mut [u32]>,
    relief: Option<&'a mut [f32]>,
    flat: Option<&'a mut [f32]>,
    normals: Option<&'a mut [[f32; 3]]>,
    shading: Option<&'a mut [f32]>,
    albedo: Option<&'a mut [[f32; 3]]>,
}

fn layer<T: Clone>(on: bool, n: usize, zero: T) -> Vec<T> {
    if on { vec![zero; n] } else { Vec::new() }
}

impl RoomScene {
    /// Renders every layer.
    pub fn render(&self) -> Painting {
        self.render_layers(Layers::ALL)
    }

    /// The label of a surface.
    fn label_of(&self, s: Surface) -> u32 {
        match s {
            Surface::Floor => labels::FLOOR,
            Surface::WallLeft => labels::WALL_LEFT,
            Surface::WallRight => labels::WALL_RIGHT,
            Surface::BackWall => labels::BACK_WALL,
            Surface::Ceiling => labels::CEILING,
            Surface::Object(i) => self.objects[i].label,
        }
    }

    /// The object boxes in pixels, one pixel wider on every side.
    fn object_boxes(&self) -> Vec<[f64; 4]> {
        let floor_y = -self.room.eye_height;
        self.objects
            .iter()
            .map(|o| {
                let (lo, hi) = o.shape.bounds(floor_y);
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
                    let [u, v] = self.camera.project(p);
                    b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
                }
                [b[0] - 1.0, b[1] - 1.0, b[2] + 1.0, b[3] + 1.0]
            })
            .collect()
    }

    /// The first hit of the ray through the centre of pixel `(x, y)`.
    fn cast(&self, boxes: &[[f64; 4]], x: usize, y: usize) -> Hit {
        let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
        let d = self.camera.ray(u, v);
        let mut hit = hit_room(&self.room, d);
        let floor_y = -self.room.eye_height;
        for (i, (o, b)) in self.objects.iter().zip(boxes).enumerate() {
            if u < b[0] || u > b[2] || v < b[1] || v > b[3] {
                continue;
            }
            if let Some((t, n)) = hit_shape(&o.shape, floor_y, d)
                && t < hit.depth
            {
                hit = Hit {
                    depth: t,
                    surface: Surface::Object(i),
                    normal: n,
                };
            }
        }
        hit
    }

    /// Renders the chosen layers.
    pub fn render_layers(&self, layers: Layers) -> Painting {
        let (w, h) = (self.camera.width, self.camera.height);
        let n_labels = self.objects.last().map_or(labels::CEILING, |o| o.label) as usize + 1;
        let boxes = self.object_boxes();
        if w == 0 || h == 0 {
            return self.assemble(Stats::new(n_labels), Vec::new(), Default::default());
        }

        // Pass 1. `Z_near`: on the room box alone `1/Z` is a maximum of functions
        // linear in the image point, so its largest value over the image is at a
        // corner pixel; anything nearer is an object, inside an object's box. So the
        // four corners and the object boxes give the exact minimum over all pixels,
        // and also each object's lowest visible row.
        let mut first = Stats::new(n_labels);
        for (x, y) in [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)] {
            first.z_near = first.z_near.min(self.cast(&boxes, x, y).depth);
        }
        for b in &boxes {
            let x0 = b[0].max(0.0).floor() as usize;
            let x1 = (b[2].max(0.0).ceil() as usize).min(w);
            let y0 = b[1].max(0.0).floor() as usize;
            let y1 = (b[3].max(0.0).ceil() as usize).min(h);
            let s = (y0..y1)
                .into_par_iter()
                .map(|y| {
                    let mut s = Stats::new(n_labels);
                    for x in x0..x1 {
                        let hit = self.cast(&boxes, x, y);
                        s.z_near = s.z_near.min(hit.depth);
                        s.lowest_row[self.label_of(hit.surface) as usize] = Some(y);
                    }
                    s
                })
                .reduce(|| Stats::new(n_labels), Stats::merge);
            first = first.merge(s);
        }

        let z_near = first.z_near;
        let fpx = self.camera.focal_px;
        let floor_h = |row: usize| {
            z_near * (row as f64 + 0.5 - self.camera.vanishing_point[1])
                / (fpx * self.room.eye_height)
        };
        let contact_h: Vec<f32> = self
            .objects
            .iter()
            .map(|o| first.lowest_row[o.label as usize].map_or(0.0, |r| floor_h(r) as f32))
            .collect();

        let n = w * h;
        let mut rgb = layer(layers.rgb, 3 * n, 0u8);
        let mut lab = layer(layers.labels, n, 0u32);
        let mut relief = layer(layers.relief, n, 0f32);
        let mut flat = layer(layers.flat, n, 0f32);
        let mut normals = layer(layers.normals, n, [0f32; 3]);
        let mut shading = layer(layers.shading, n, 0f32);
        let mut albedo = layer(layers.albedo, n, [0f32; 3]);
        let counted;
        {
            let mut it_rgb = rgb.chunks_mut(3 * w);
            let mut it_lab = lab.chunks_mut(w);
            let mut it_rel = relief.chunks_mut(w);
            let mut it_flat = flat.chunks_mut(w);
            let mut it_nor = normals.chunks_mut(w);
            let mut it_sha = shading.chunks_mut(w);
            let mut it_alb = albedo.chunks_mut(w);
            let rows: Vec<Row> = (0..h)
                .map(|y| Row {
                    y,
                    rgb: it_rgb.next(),
                    labels: it_lab.next(),
                    relief: it_rel.next(),
                    flat: it_flat.next(),
                    normals: it_nor.next(),
                    shading: it_sha.next(),
                    albedo: it_alb.next(),
                })
                .collect();
            let mut stats = rows
                .into_par_iter()
                .map(|row| self.render_row(row, &boxes, z_near, &contact_h, n_labels))
                .reduce(|| Stats::new(n_labels), Stats::merge);
            debug_assert_eq!(stats.z_near, z_near);
            stats.lowest_row = first.lowest_row;
            counted = stats;
        }
        let out = Layers2 {
            rgb,
            labels: lab,
            relief,
            flat,
            normals,
            shading,
            albedo,
        };
        let mut p = self.assemble(counted, contact_h, out);
        p.z_near = z_near;
        p
    }

    /// Pass 2 for one row: writes the requested layers, returns the row's pixel
    /// counts per label and its smallest depth.
    fn render_row(
        &self,
        mut row: Row,
        boxes: &[[f64; 4]],
        z_near: f64,
        contact_h: &[f32],
        n_labels: usize,
    ) -> Stats {
        let mut stats = Stats::new(n_labels);
        let y = row.y;
        let l = self.light;
        let amb = self.ambient;
        for x in 0..self.camera.width {
            let hit = self.cast(boxes, x, y);
            let label = self.label_of(hit.surface);
            stats.count[label as usize] += 1;
            stats.z_near = stats.z_near.min(hit.depth);
            let n = [hit.normal[0], hit.normal[1], -hit.normal[2]];
            let s = dot(n, l).max(0.0);
            if let Some(r) = row.labels.as_deref_mut() {
                r[x] = label;
            }
            let h_true = (z_near / hit.depth) as f32;
            if let Some(r) = row.relief.as_deref_mut() {
                r[x] = h_true;
            }
            if let Some(r) = row.flat.as_deref_mut() {
                r[x] = match hit.surface {
                    Surface::Object(i) => contact_h[i],
                    _ => h_true,
                };
            }
            if let Some(r) = row.normals.as_deref_mut() {
                r[x] = n.map(|c| c as f32);
            }
            if let Some(r) = row.shading.as_deref_mut() {
                r[x] = s as f32;
            }
            if row.rgb.is_none() && row.albedo.is_none() {
                continue;
            }
            let a = match hit.surface {
                Surface::Object(i) => self.objects[i].albedo,
                surface => {
                    let d = self.camera.ray(x as f64 + 0.5, y as f64 + 0.5);
                    let p = d.map(|c| c * hit.depth);
                    surface_albedo(&self.palette, &self.room, surface, p, self.camera.focal_px)
                }
            };
            if let Some(r) = row.albedo.as_deref_mut() {
                r[x] = a.map(|c| c as f32);
            }
            if let Some(r) = row.rgb.as_deref_mut() {
                let k = amb + (1.0 - amb) * s;
                for c in 0..3 {
                    r[3 * x + c] = encode_srgb8((a[c] * k) as f32);
                }
            }
        }
        stats
    }

    fn assemble(&self, stats: Stats, contact_h: Vec<f32>, out: Layers2) -> Painting {
        let fpx = self.camera.focal_px;
        let z_near = stats.z_near;
        let mut segments = Vec::new();
        let room_segments = [
            (labels::FLOOR, "floor", SegmentKind::Floor),
            (labels::WALL_LEFT, "wall_left", SegmentKind::WallLeft),
            (labels::WALL_RIGHT, "wall_right", SegmentKind::WallRight),
            (labels::BACK_WALL, "back_wall", SegmentKind::BackWall),
            (labels::CEILING, "ceiling", SegmentKind::Ceiling),
        ];
        for (label, name, kind) in room_segments {
            if kind == SegmentKind::Ceiling && self.room.ceiling.is_none() {
                continue;
            }
            let count = stats.count.get(label as usize).copied().unwrap_or(0);
            if count == 0 {
                continue;
            }
            segments.push(SegmentInfo {
                label,
                name: name.to_string(),
                kind,
                pixel_count: count,
                contact: None,
                flat_height: (kind == SegmentKind::BackWall)
                    .then_some((z_near / self.room.back) as f32),
                primitive: None,
            });
        }
        for (i, o) in self.objects.iter().enumerate() {
            let count = stats.count.get(o.label as usize).copied().unwrap_or(0);
            if count == 0 {
                continue;
            }
            let contact = stats.lowest_row[o.label as usize].map(|row| {
                let dv = row as f64 + 0.5 - self.camera.vanishing_point[1];
                let foot_px = self.camera.project(o.shape.foot());
                let foot_dv = foot_px[1] - self.camera.vanishing_point[1];
                Contact {
                    row,
                    height: contact_h.get(i).copied().unwrap_or(0.0),
                    depth: fpx * self.room.eye_height / dv,
                    foot_px,
                    foot_height: z_near * foot_dv / (fpx * self.room.eye_height),
                }
            });
            segments.push(SegmentInfo {
                label: o.label,
                name: o.name.clone(),
                kind: SegmentKind::Object(o.kind),
                pixel_count: count,
                flat_height: contact.map(|c| c.height),
                contact,
                primitive: Some(self.primitive(&o.shape)),
            });
        }
        Painting {
            width: self.camera.width,
            height: self.camera.height,
            rgb: out.rgb,
            labels: out.labels,
            relief: out.relief,
            flat: out.flat,
            normals: out.normals,
            shading: out.shading,
            albedo: out.albedo,
            segments,
            z_near,
            scene: self.clone(),
        }
    }

    /// Image-space geometry of a shape.
    fn primitive(&self, shape: &Shape) -> Primitive {
        let cam = &self.camera;
        let f = cam.focal_px;
        match *shape {
            Shape::Sphere { centre, radius } => {
                let silhouette = sphere_silhouette(cam.vanishing_point, f, centre, radius);
                Primitive::Sphere {
                    centre_px: cam.project(centre),
                    radius_px: (silhouette.semi_axes[0] * silhouette.semi_axes[1]).sqrt(),
                    silhouette,
                }
            }
            Shape::Cylinder {
                base,
                radius,
                height,
            } => Primitive::Cylinder {
                axis_bottom_px: cam.project(base),
                axis_top_px: cam.project([base[0], base[1] + height, base[2]]),
                radius_px: f * radius / base[2],
            },
            Shape::Figure {
                body_centre,
                body_radii,
                head_centre,
                head_radius,
            } => Primitive::Figure {
                head_centre_px: cam.project(head_centre),
                head_radius_px: f * head_radius / head_centre[2],
                body_centre_px: cam.project(body_centre),
                body_radii_px: body_radii.map(|r| f * r / body_centre[2]),
            },
        }
    }
}

/// The image of a sphere: the section of its tangent cone (half-angle α, axis
/// at angle θ from the view axis) by the image plane. Along the radial
/// direction from V it spans `f·tan(θ ± α)`; its semi-minor axis is
/// `f·sin α / √(cos²θ − sin²α)`.
fn sphere_silhouette(vp: [f64; 2], f: f64, c: [f64; 3], r: f64) -> Ellipse {
    let dist = dot(c, c).sqrt();
    let alpha = (r / dist).asin();
    let theta = (c[2] / dist).acos();
    let rho1 = f * (theta - alpha).tan();
    let rho2 = f * (theta + alpha).tan();
    let minor = f * alpha.sin() / (theta.cos().powi(2) - alpha.sin().powi(2)).sqrt();
    // Radial direction in the image (y down).
    let (dx, dy) = (c[0], -c[1]);
    let len = (dx * dx + dy * dy).sqrt();
    let (ux, uy, angle) = if len > 0.0 {
        (dx / len, dy / len, dy.atan2(dx))
    } else {
        (1.0, 0.0, 0.0)
    };
    let rho = 0.5 * (rho1 + rho2);
    let major = 0.5 * (rho2 - rho1);
    Ellipse {
        centre: [vp[0] + rho * ux, vp[1] + rho * uy],
        semi_axes: [major.max(minor), minor.min(major)],
        angle,
    }
}

/// The rendered layers, moved into the painting.
#[derive(Default)]
struct Layers2 {
    rgb: Vec<u8>,
    labels: Vec<u32>,
    relief: Vec<f32>,
    flat: Vec<f32>,
    normals: Vec<[f32; 3]>,
    shading: Vec<f32>,
    albedo: Vec<[f32; 3]>,
}
