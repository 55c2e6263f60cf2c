//! The closed set of values that flow along wires, and their port types.
//!
//! `Value` is an enum with `Arc` payloads (SPEC §2, STYLE 4): a cache hit is
//! a pointer copy, and the engine can check a link's type without knowing
//! any node. Conventions: rasters are row-major with `y` down; heights are
//! `f32` with 0 the farthest plane and larger nearer the viewer; normals are
//! unit vectors in the paper's frame (`x` right, `y` **up**, `z` towards the
//! viewer) — [`normal_from_image_frame`] is the one place that converts.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::raster::Raster;
use crate::scene::Scene;

/// The type of a port. Links are only allowed between equal types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PortType {
    /// A colour image (8/16-bit sRGB as decoded, or linear `f32`).
    Rgb,
    /// One `f32` channel, nominally in [0, 1] (lightness, brightness, shading).
    Gray,
    /// A segmentation: one `u32` per pixel, 0 unlabelled, each other value a segment.
    Labels,
    /// A binary mask (`true` inside).
    Mask,
    /// A height map (`f32`, 0 the background plane, larger nearer the viewer).
    Height,
    /// Unit surface normals in the paper's frame (`y` up).
    Normals,
    /// The perspective scene: vanishing point, plane classes, the plane tree.
    Scene,
    /// A unit light vector pointing from the surface to the light, `lz > 0`.
    Light,
    /// A closed triangle mesh in millimetres.
    Mesh,
    /// A single number.
    Scalar,
    /// The bytes of a file an export node produced; the engine writes it.
    File,
}

impl PortType {
    /// Every port type, in a stable order.
    pub const ALL: &'static [PortType] = &[
        PortType::Rgb,
        PortType::Gray,
        PortType::Labels,
        PortType::Mask,
        PortType::Height,
        PortType::Normals,
        PortType::Scene,
        PortType::Light,
        PortType::Mesh,
        PortType::Scalar,
        PortType::File,
    ];

    /// The name used in docs, errors and the JSON node list.
    pub fn name(self) -> &'static str {
        match self {
            PortType::Rgb => "Rgb",
            PortType::Gray => "Gray",
            PortType::Labels => "Labels",
            PortType::Mask => "Mask",
            PortType::Height => "Height",
            PortType::Normals => "Normals",
            PortType::Scene => "Scene",
            PortType::Light => "Light",
            PortType::Mesh => "Mesh",
            PortType::Scalar => "Scalar",
            PortType::File => "File",
        }
    }
}

impl std::fmt::Display for PortType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A decoded colour image, kept in its source precision so that 8- and 16-bit
/// inputs can use exact transfer-curve tables.
#[derive(Clone, Debug, PartialEq)]
pub enum RgbImage {
    /// 8-bit sRGB-encoded.
    Srgb8(Raster<[u8; 3]>),
    /// 16-bit sRGB-encoded.
    Srgb16(Raster<[u16; 3]>),
    /// Linear-light RGB in [0, 1].
    Linear(Raster<[f32; 3]>),
}

impl RgbImage {
    /// `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        match self {
            RgbImage::Srgb8(r) => r.size(),
            RgbImage::Srgb16(r) => r.size(),
            RgbImage::Linear(r) => r.size(),
        }
    }

    /// Bytes of payload.
    pub fn byte_size(&self) -> usize {
        match self {
            RgbImage::Srgb8(r) => r.byte_size(),
            RgbImage::Srgb16(r) => r.byte_size(),
            RgbImage::Linear(r) => r.byte_size(),
        }
    }
}

/// One segment of a [`Labels`] map.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Segment {
    /// The label value in the raster (never 0).
    pub label: u32,
    /// A readable name (an SVG id, or `segment_<label>`), used by annotations.
    pub name: String,
}

/// A segmentation: a label per pixel and the named segments.
///
/// Label 0 means "unlabelled" (no segment); every other value that occurs is
/// a segment listed in `segments`, sorted by label.
#[derive(Clone, Debug, PartialEq)]
pub struct Labels {
    /// The label of each pixel.
    pub raster: Raster<u32>,
    /// The segments, sorted by label; each label in the raster except 0 appears once.
    pub segments: Vec<Segment>,
}

impl Labels {
    /// Builds a label map, naming every segment `segment_<label>`.
    pub fn from_raster(raster: Raster<u32>) -> Self {
        let mut seen: Vec<u32> = raster.data().iter().copied().filter(|&l| l != 0).collect();
        seen.sort_unstable();
        seen.dedup();
        let segments = seen
            .into_iter()
            .map(|label| Segment {
                label,
                name: format!("segment_{label}"),
            })
            .collect();
        Self { raster, segments }
    }

    /// The segment called `name`, or whose label is `name` written as a number.
    pub fn find(&self, name: &str) -> Option<&Segment> {
        self.segments.iter().find(|s| s.name == name).or_else(|| {
            let label: u32 = name.parse().ok()?;
            self.segments.iter().find(|s| s.label == label)
        })
    }

    /// The name of the segment with `label`.
    pub fn name_of(&self, label: u32) -> Option<&str> {
        self.segments
            .binary_search_by_key(&label, |s| s.label)
            .ok()
            .map(|i| self.segments[i].name.as_str())
    }

    /// The largest label in use (0 when there are no segments).
    pub fn max_label(&self) -> u32 {
        self.segments.last().map_or(0, |s| s.label)
    }

    /// Bytes of payload.
    pub fn byte_size(&self) -> usize {
        self.raster.byte_size()
            + self
                .segments
                .iter()
                .map(|s| s.name.len() + 8)
                .sum::<usize>()
    }
}

/// An indexed triangle mesh in millimetres, triangles counter-clockwise seen
/// from outside.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions in mm (`x` right, `y` up the relief, `z` out of it).
    pub vertices: Vec<[f32; 3]>,
    /// Vertex indices, three per triangle.
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Bytes of payload.
    pub fn byte_size(&self) -> usize {
        self.vertices.len() * 12 + self.triangles.len() * 12
    }
}

/// The encoded bytes of an output file.
#[derive(Clone, Debug, PartialEq)]
pub struct FileBlob {
    /// The file's bytes.
    pub bytes: Vec<u8>,
    /// The extension the format uses (`"png"`, `"stl"`, …), without a dot.
    pub extension: &'static str,
    /// A one-line description for the report ("16-bit PNG 2112×1080, heights 0–0.93").
    pub summary: String,
}

/// A value on a wire.
#[derive(Clone, Debug)]
pub enum Value {
    /// See [`PortType::Rgb`].
    Rgb(Arc<RgbImage>),
    /// See [`PortType::Gray`].
    Gray(Arc<Raster<f32>>),
    /// See [`PortType::Labels`].
    Labels(Arc<Labels>),
    /// See [`PortType::Mask`].
    Mask(Arc<Raster<bool>>),
    /// See [`PortType::Height`].
    Height(Arc<Raster<f32>>),
    /// See [`PortType::Normals`].
    Normals(Arc<Raster<[f32; 3]>>),
    /// See [`PortType::Scene`].
    Scene(Arc<Scene>),
    /// See [`PortType::Light`].
    Light([f32; 3]),
    /// See [`PortType::Mesh`].
    Mesh(Arc<Mesh>),
    /// See [`PortType::Scalar`].
    Scalar(f64),
    /// See [`PortType::File`].
    File(Arc<FileBlob>),
}

impl Value {
    /// The port type this value travels on.
    pub fn port_type(&self) -> PortType {
        match self {
            Value::Rgb(_) => PortType::Rgb,
            Value::Gray(_) => PortType::Gray,
            Value::Labels(_) => PortType::Labels,
            Value::Mask(_) => PortType::Mask,
            Value::Height(_) => PortType::Height,
            Value::Normals(_) => PortType::Normals,
            Value::Scene(_) => PortType::Scene,
            Value::Light(_) => PortType::Light,
            Value::Mesh(_) => PortType::Mesh,
            Value::Scalar(_) => PortType::Scalar,
            Value::File(_) => PortType::File,
        }
    }

    /// Approximate bytes held, for the cache's budget.
    pub fn byte_size(&self) -> usize {
        64 + match self {
            Value::Rgb(v) => v.byte_size(),
            Value::Gray(v) | Value::Height(v) => v.byte_size(),
            Value::Labels(v) => v.byte_size(),
            Value::Mask(v) => v.byte_size(),
            Value::Normals(v) => v.byte_size(),
            Value::Scene(v) => v.byte_size(),
            Value::Light(_) | Value::Scalar(_) => 0,
            Value::Mesh(v) => v.byte_size(),
            Value::File(v) => v.bytes.len(),
        }
    }

    /// Bit-exact equality of payloads (NaN equals NaN), for determinism checks.
    pub fn bit_eq(&self, other: &Value) -> bool {
        fn f32s(a: &[f32], b: &[f32]) -> bool {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
        }
        match (self, other) {
            (Value::Gray(a), Value::Gray(b)) | (Value::Height(a), Value::Height(b)) => {
                a.size() == b.size() && f32s(a.data(), b.data())
            }
            (Value::Normals(a), Value::Normals(b)) => {
                a.size() == b.size() && f32s(a.data().as_flattened(), b.data().as_flattened())
            }
            (Value::Light(a), Value::Light(b)) => f32s(a, b),
            (Value::Scalar(a), Value::Scalar(b)) => a.to_bits() == b.to_bits(),
            (Value::Rgb(a), Value::Rgb(b)) => a == b,
            (Value::Labels(a), Value::Labels(b)) => a == b,
            (Value::Mask(a), Value::Mask(b)) => a == b,
            (Value::Scene(a), Value::Scene(b)) => a == b,
            (Value::Mesh(a), Value::Mesh(b)) => a == b,
            (Value::File(a), Value::File(b)) => a.bytes == b.bytes,
            _ => false,
        }
    }
}

/// Statistics a node reports alongside its outputs (iterations, residuals,
/// clamped pixels…); they are cached with the outputs and shown in reports.
pub type Stats = BTreeMap<String, Stat>;

/// The statistic a node sets when it succeeded but its result needs the
/// user's attention (a plane left out of the scene, say): one sentence that
/// the command line prints as a warning and the editor shows on the node.
pub const WARNING_STAT: &str = "warning";

/// One statistic.
#[derive(Clone, Debug, PartialEq)]
pub enum Stat {
    /// A count.
    Int(i64),
    /// A measurement.
    Float(f64),
    /// A note or a multi-line report.
    Text(String),
}

impl std::fmt::Display for Stat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stat::Int(v) => write!(f, "{v}"),
            Stat::Float(v) => write!(f, "{v:.6}"),
            Stat::Text(v) => f.write_str(v),
        }
    }
}

/// Converts a normal written in image axes (`y` down) to the paper's frame
/// (`y` up), and back: the same flip both ways.
pub fn normal_from_image_frame(n: [f32; 3]) -> [f32; 3] {
    [n[0], -n[1], n[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_list_segments_sorted_without_zero() {
        let r = Raster::from_vec(3, 1, vec![5u32, 0, 2]).unwrap();
        let l = Labels::from_raster(r);
        assert_eq!(
            l.segments.iter().map(|s| s.label).collect::<Vec<_>>(),
            vec![2, 5]
        );
        assert_eq!(l.find("segment_5").map(|s| s.label), Some(5));
        assert_eq!(l.find("2").map(|s| s.label), Some(2));
        assert_eq!(l.find("7"), None);
        assert_eq!(l.name_of(2), Some("segment_2"));
        assert_eq!(l.max_label(), 5);
    }

    #[test]
    fn normal_frame_flip_is_an_involution() {
        // A normal tilted towards the top of the image has y < 0 in image
        // axes and y > 0 in the paper's frame.
        let up_in_image = [0.0, -0.6, 0.8];
        let paper = normal_from_image_frame(up_in_image);
        assert_eq!(paper, [0.0, 0.6, 0.8]);
        assert_eq!(normal_from_image_frame(paper), up_in_image);
    }

    #[test]
    fn bit_eq_distinguishes_signed_zero() {
        let a = Value::Scalar(0.0);
        let b = Value::Scalar(-0.0);
        assert!(!a.bit_eq(&b));
        assert!(a.bit_eq(&Value::Scalar(0.0)));
    }
}
