//! The contract every node implements: ports and parameters as data, a role,
//! a version, and a pure `eval`.
//!
//! Nothing here knows about graphs, files of graphs, petgraph or egui. The
//! engine (in the `rilievo` crate) resolves parameters against the specs,
//! reads source files into [`SourceFile`]s, and calls [`Node::eval`].

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::raster::Raster;
use crate::scene::Scene;
use crate::value::{FileBlob, Labels, Mesh, PortType, RgbImage, Stats, Value};

/// What a node does to the world (SPEC §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Reads a file: its cache key includes the file's bytes.
    Source,
    /// Pure: the key is kind, version, parameters and input keys.
    Transform,
    /// Produces a file's bytes; runs only when an output asks for it.
    Export,
}

impl Role {
    /// Lower-case name for docs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Role::Source => "source",
            Role::Transform => "transform",
            Role::Export => "export",
        }
    }
}

/// A port: name, type and one line of documentation.
#[derive(Clone, Copy, Debug)]
pub struct PortSpec {
    /// snake_case name, unique among the node's inputs (or outputs).
    pub name: &'static str,
    /// The value type it carries.
    pub ty: PortType,
    /// What it means.
    pub doc: &'static str,
    /// An input that may stay unconnected.
    pub optional: bool,
}

impl PortSpec {
    /// A required port.
    pub const fn new(name: &'static str, ty: PortType, doc: &'static str) -> Self {
        Self {
            name,
            ty,
            doc,
            optional: false,
        }
    }

    /// An input that may stay unconnected.
    pub const fn optional(name: &'static str, ty: PortType, doc: &'static str) -> Self {
        Self {
            name,
            ty,
            doc,
            optional: true,
        }
    }
}

/// The kind, default and accepted range of a parameter.
#[derive(Clone, Copy, Debug)]
pub enum ParamKind {
    /// A real number in `[min, max]`, with its unit ("frac of diagonal", "mm", "").
    Float {
        /// Default value.
        default: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
        /// Unit, for people.
        unit: &'static str,
    },
    /// An integer in `[min, max]`.
    Int {
        /// Default value.
        default: i64,
        /// Smallest accepted value.
        min: i64,
        /// Largest accepted value.
        max: i64,
        /// Unit, for people.
        unit: &'static str,
    },
    /// A switch.
    Bool {
        /// Default value.
        default: bool,
    },
    /// One of a fixed set of names.
    Choice {
        /// Default choice (one of `choices`).
        default: &'static str,
        /// Accepted names.
        choices: &'static [&'static str],
    },
    /// Free text.
    Text {
        /// Default text.
        default: &'static str,
    },
    /// A file to read: a graph input's name or a path relative to the graph file.
    Path,
    /// A point in painting pixels (`x` right, `y` down) at full resolution.
    Point {
        /// Default point.
        default: [f64; 2],
    },
    /// A list of points in painting pixels at full resolution (a polygon, a
    /// stroke); empty by default. Written `[(x, y), ...]` in graph files.
    Points,
    /// Three components (e.g. a light vector).
    Vec3 {
        /// Default value.
        default: [f64; 3],
    },
    /// Per-segment annotations: segment name (or label) → value of `value`'s kind.
    Map {
        /// The kind of every value in the map.
        value: &'static ParamKind,
    },
}

impl ParamKind {
    /// The default value.
    pub fn default_value(&self) -> ParamValue {
        match *self {
            ParamKind::Float { default, .. } => ParamValue::Float(default),
            ParamKind::Int { default, .. } => ParamValue::Int(default),
            ParamKind::Bool { default } => ParamValue::Bool(default),
            ParamKind::Choice { default, .. } => ParamValue::Text(default.to_string()),
            ParamKind::Text { default } => ParamValue::Text(default.to_string()),
            ParamKind::Path => ParamValue::Text(String::new()),
            ParamKind::Point { default } => ParamValue::Point(default),
            ParamKind::Points => ParamValue::Points(Vec::new()),
            ParamKind::Vec3 { default } => ParamValue::Vec3(default),
            ParamKind::Map { .. } => ParamValue::Map(BTreeMap::new()),
        }
    }

    /// What values are accepted, for error messages and docs.
    pub fn accepted(&self) -> String {
        match self {
            ParamKind::Float { min, max, unit, .. } => {
                let unit = if unit.is_empty() {
                    String::new()
                } else {
                    format!(" {unit}")
                };
                format!("a number in [{min}, {max}]{unit}")
            }
            ParamKind::Int { min, max, .. } => format!("an integer in [{min}, {max}]"),
            ParamKind::Bool { .. } => "true or false".to_string(),
            ParamKind::Choice { choices, .. } => format!("one of {}", quoted_list(choices)),
            ParamKind::Text { .. } => "a string".to_string(),
            ParamKind::Path => "a graph input name or a file path (a string)".to_string(),
            ParamKind::Point { .. } => "a point (x, y) in painting pixels".to_string(),
            ParamKind::Points => "a list of points [(x, y), ...] in painting pixels".to_string(),
            ParamKind::Vec3 { .. } => "a triple (x, y, z)".to_string(),
            ParamKind::Map { value } => {
                format!("a map from segment names to {}", value.accepted())
            }
        }
    }

    /// Checks that `value` has this kind and lies in range; the error says what is accepted.
    pub fn check(&self, value: &ParamValue) -> Result<(), String> {
        let bad = || Err(format!("expects {}, got {}", self.accepted(), value));
        match (self, value) {
            (ParamKind::Float { min, max, .. }, ParamValue::Float(v)) => {
                if v.is_finite() && *v >= *min && *v <= *max {
                    Ok(())
                } else {
                    bad()
                }
            }
            (ParamKind::Int { min, max, .. }, ParamValue::Int(v)) => {
                if v >= min && v <= max {
                    Ok(())
                } else {
                    bad()
                }
            }
            (ParamKind::Bool { .. }, ParamValue::Bool(_)) => Ok(()),
            (ParamKind::Choice { choices, .. }, ParamValue::Text(t)) => {
                if choices.contains(&t.as_str()) {
                    Ok(())
                } else {
                    bad()
                }
            }
            (ParamKind::Text { .. } | ParamKind::Path, ParamValue::Text(_)) => Ok(()),
            (ParamKind::Point { .. }, ParamValue::Point(p)) => {
                if p.iter().all(|c| c.is_finite()) {
                    Ok(())
                } else {
                    bad()
                }
            }
            (ParamKind::Points, ParamValue::Points(p)) => {
                if p.iter().flatten().all(|c| c.is_finite()) {
                    Ok(())
                } else {
                    bad()
                }
            }
            (ParamKind::Vec3 { .. }, ParamValue::Vec3(p)) => {
                if p.iter().all(|c| c.is_finite()) {
                    Ok(())
                } else {
                    bad()
                }
            }
            (ParamKind::Map { value: kind }, ParamValue::Map(m)) => {
                for (k, v) in m {
                    kind.check(v).map_err(|e| format!("entry `{k}` {e}"))?;
                }
                Ok(())
            }
            _ => bad(),
        }
    }

    /// A short name of the kind for docs ("float", "map of choice").
    pub fn kind_name(&self) -> String {
        match self {
            ParamKind::Float { .. } => "float".into(),
            ParamKind::Int { .. } => "int".into(),
            ParamKind::Bool { .. } => "bool".into(),
            ParamKind::Choice { .. } => "choice".into(),
            ParamKind::Text { .. } => "text".into(),
            ParamKind::Path => "path".into(),
            ParamKind::Point { .. } => "point".into(),
            ParamKind::Points => "points".into(),
            ParamKind::Vec3 { .. } => "vec3".into(),
            ParamKind::Map { value } => format!("map of {}", value.kind_name()),
        }
    }

    /// The unit, if the kind has one.
    pub fn unit(&self) -> &'static str {
        match self {
            ParamKind::Float { unit, .. } | ParamKind::Int { unit, .. } => unit,
            ParamKind::Point { .. } | ParamKind::Points => "px",
            _ => "",
        }
    }
}

fn quoted_list(items: &[&str]) -> String {
    items
        .iter()
        .map(|c| format!("\"{c}\""))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A parameter: name (with its unit in the name where it has one), kind, doc.
#[derive(Clone, Copy, Debug)]
pub struct ParamSpec {
    /// snake_case name with a unit suffix where it has one (`depth_mm`, `smoothing_frac`).
    pub name: &'static str,
    /// Kind, default and range.
    pub kind: ParamKind,
    /// What it does.
    pub doc: &'static str,
}

/// A parameter's value. Numbers are `f64` as written in graph files.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// A number.
    Float(f64),
    /// An integer.
    Int(i64),
    /// A switch.
    Bool(bool),
    /// A choice, text or path.
    Text(String),
    /// A point `(x, y)`.
    Point([f64; 2]),
    /// A triple.
    Vec3([f64; 3]),
    /// A list of points `(x, y)`.
    Points(Vec<[f64; 2]>),
    /// Segment name → value.
    Map(BTreeMap<String, ParamValue>),
}

impl ParamValue {
    /// Canonical bytes for the cache key: tagged, floats by bits with −0.0 folded to 0.0.
    pub fn canonical_bytes(&self, out: &mut Vec<u8>) {
        fn f(out: &mut Vec<u8>, v: f64) {
            let v = if v == 0.0 { 0.0 } else { v };
            out.extend_from_slice(&v.to_bits().to_le_bytes());
        }
        match self {
            ParamValue::Float(v) => {
                out.push(1);
                f(out, *v);
            }
            ParamValue::Int(v) => {
                out.push(2);
                out.extend_from_slice(&v.to_le_bytes());
            }
            ParamValue::Bool(v) => out.extend_from_slice(&[3, u8::from(*v)]),
            ParamValue::Text(t) => {
                out.push(4);
                out.extend_from_slice(&(t.len() as u64).to_le_bytes());
                out.extend_from_slice(t.as_bytes());
            }
            ParamValue::Point(p) => {
                out.push(5);
                p.iter().for_each(|&c| f(out, c));
            }
            ParamValue::Vec3(p) => {
                out.push(6);
                p.iter().for_each(|&c| f(out, c));
            }
            ParamValue::Points(ps) => {
                out.push(8);
                out.extend_from_slice(&(ps.len() as u64).to_le_bytes());
                ps.iter().flatten().for_each(|&c| f(out, c));
            }
            ParamValue::Map(m) => {
                out.push(7);
                out.extend_from_slice(&(m.len() as u64).to_le_bytes());
                for (k, v) in m {
                    ParamValue::Text(k.clone()).canonical_bytes(out);
                    v.canonical_bytes(out);
                }
            }
        }
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Float(v) => write!(f, "{v}"),
            ParamValue::Int(v) => write!(f, "{v}"),
            ParamValue::Bool(v) => write!(f, "{v}"),
            ParamValue::Text(t) => write!(f, "\"{t}\""),
            ParamValue::Point([x, y]) => write!(f, "({x}, {y})"),
            ParamValue::Vec3([x, y, z]) => write!(f, "({x}, {y}, {z})"),
            ParamValue::Points(ps) => {
                f.write_str("[")?;
                for (i, [x, y]) in ps.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "({x}, {y})")?;
                }
                f.write_str("]")
            }
            ParamValue::Map(m) => {
                f.write_str("{")?;
                for (i, (k, v)) in m.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "\"{k}\": {v}")?;
                }
                f.write_str("}")
            }
        }
    }
}

/// A file a source node reads, with its bytes already loaded by the engine
/// (which hashed the same bytes into the cache key).
#[derive(Clone, Debug)]
pub struct SourceFile {
    /// Where it came from, for messages.
    pub path: PathBuf,
    /// Its content.
    pub bytes: Arc<[u8]>,
}

/// Why a node could not produce its outputs. One sentence each; the engine
/// adds the node id and kind.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NodeError {
    /// An input is missing or unusable.
    #[error("input `{port}` {message}")]
    Input {
        /// The input port.
        port: String,
        /// What is wrong, and what is accepted.
        message: String,
    },
    /// A parameter is unusable.
    #[error("parameter `{param}` {message}")]
    Param {
        /// The parameter.
        param: String,
        /// What is wrong, and what is accepted.
        message: String,
    },
    /// A file could not be read or decoded.
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The data cannot be processed (an empty segment, mismatched sizes…).
    #[error("{0}")]
    Invalid(String),
    /// The result would exceed a configured budget.
    #[error("{0}")]
    TooLarge(String),
    /// The evaluation was cancelled.
    #[error("cancelled")]
    Cancelled,
}

/// Size limits that protect against huge inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Largest image, in pixels, a source node decodes.
    pub max_pixels: u64,
    /// Largest allocation, in bytes, a decoder may make.
    pub max_alloc_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_pixels: 200_000_000,
            max_alloc_bytes: 8 << 30,
        }
    }
}

/// Cooperative cancellation shared by an evaluation and whoever may cancel it.
#[derive(Clone, Debug, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    /// A fresh token.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks every node that checks this token to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
    /// True once [`CancelToken::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// What a node gets besides inputs and parameters.
pub struct EvalCtx<'a> {
    /// Preview scale: 1 is full resolution, 0.25 a quarter of each side.
    pub scale: f64,
    /// Size limits.
    pub limits: Limits,
    cancel: &'a CancelToken,
    progress: &'a (dyn Fn(f32) + Sync),
    content_key: Option<[u8; 32]>,
    point_frame: Option<[f64; 2]>,
}

impl<'a> EvalCtx<'a> {
    /// A context; `progress` receives fractions in [0, 1].
    pub fn new(
        scale: f64,
        limits: Limits,
        cancel: &'a CancelToken,
        progress: &'a (dyn Fn(f32) + Sync),
    ) -> Self {
        Self {
            scale,
            limits,
            cancel,
            progress,
            content_key: None,
            point_frame: None,
        }
    }

    /// The same context with the size of the painting (in pixels) that the
    /// graph's point parameters refer to (the graph's `point_frame`).
    pub fn with_point_frame(mut self, frame: Option<[f64; 2]>) -> Self {
        self.point_frame = frame;
        self
    }

    /// The factor from point parameters (painting pixels) to the pixels of
    /// this evaluation's painting raster of `size`. Without a point frame it is
    /// the preview scale: points are in the pixels of the file itself. With
    /// one, points are in the pixels of a painting of that size, so they
    /// follow another copy of the painting (an enlargement, the museum's
    /// master photograph) as they follow the preview: the factor is the
    /// raster's width over the frame's. A raster of another shape than the
    /// frame (more than 1 % and a pixel apart) is an error naming `param`:
    /// its points would land elsewhere.
    pub fn point_scale(&self, size: (usize, usize), param: &str) -> Result<f64, NodeError> {
        let Some([fw, fh]) = self.point_frame else {
            return Ok(self.scale);
        };
        // The raster's height from its width, if it had the frame's shape:
        // within 1 % and the pixel its rounding may cost.
        let sx = size.0 as f64 / fw;
        let want_h = fh * sx;
        if !sx.is_finite() || sx <= 0.0 || (size.1 as f64 - want_h).abs() > 1.0 + 0.01 * want_h {
            return Err(param_error(
                param,
                format!(
                    "its points refer to a {fw}×{fh} painting (the graph's point_frame), but \
                     this painting is {}×{} at scale {}, another shape: they would land \
                     elsewhere; set point_frame to the size the points were placed on",
                    (size.0 as f64 / self.scale).round(),
                    (size.1 as f64 / self.scale).round(),
                    self.scale
                ),
            ));
        }
        Ok(sx)
    }

    /// The same context carrying the node's own content key (set by the engine).
    pub fn with_content_key(mut self, key: [u8; 32]) -> Self {
        self.content_key = Some(key);
        self
    }

    /// The content key of the node being evaluated: a blake3 hash of its kind,
    /// version, parameters, the preview scale and, Merkle style, the keys of
    /// everything upstream (SPEC §3). Export nodes write it into files (the STL
    /// header) so that a file can be traced to the graph that made it. `None`
    /// outside the engine (tests calling a node directly).
    pub fn content_key(&self) -> Option<[u8; 32]> {
        self.content_key
    }

    /// `Err(Cancelled)` once the evaluation was cancelled.
    pub fn check_cancelled(&self) -> Result<(), NodeError> {
        if self.cancel.is_cancelled() {
            Err(NodeError::Cancelled)
        } else {
            Ok(())
        }
    }

    /// Reports progress and checks for cancellation: call it once per step of long work.
    pub fn progress(&self, fraction: f32) -> Result<(), NodeError> {
        self.check_cancelled()?;
        (self.progress)(fraction.clamp(0.0, 1.0));
        Ok(())
    }
}

/// What `eval` returns: one value per output port, in spec order, and stats.
#[derive(Clone, Debug, Default)]
pub struct Outputs {
    /// One value per output port.
    pub values: Vec<Value>,
    /// Statistics for reports.
    pub stats: Stats,
}

impl Outputs {
    /// Outputs without stats.
    pub fn new(values: Vec<Value>) -> Self {
        Self {
            values,
            stats: Stats::new(),
        }
    }

    /// Adds a statistic.
    pub fn with_stat(mut self, name: &str, stat: crate::value::Stat) -> Self {
        self.stats.insert(name.to_string(), stat);
        self
    }
}

/// The inputs of one evaluation, aligned with [`Node::inputs`].
pub struct Inputs<'a> {
    specs: &'static [PortSpec],
    values: &'a [Option<Value>],
}

macro_rules! input_accessor {
    ($(#[$doc:meta])* $fn:ident, $opt:ident, $variant:ident, $ty:ty) => {
        $(#[$doc])*
        pub fn $fn(&self, name: &str) -> Result<&$ty, NodeError> {
            self.$opt(name)?.ok_or_else(|| NodeError::Input {
                port: name.to_string(),
                message: "is not connected".to_string(),
            })
        }

        /// Like the required accessor, `None` when an optional input is unconnected.
        pub fn $opt(&self, name: &str) -> Result<Option<&$ty>, NodeError> {
            match self.get(name)? {
                None => Ok(None),
                Some(Value::$variant(v)) => Ok(Some(v)),
                Some(other) => Err(NodeError::Input {
                    port: name.to_string(),
                    message: format!(
                        "expects {}, got {}",
                        stringify!($variant),
                        other.port_type()
                    ),
                }),
            }
        }
    };
}

impl<'a> Inputs<'a> {
    /// Wraps values aligned with `specs`.
    pub fn new(specs: &'static [PortSpec], values: &'a [Option<Value>]) -> Self {
        Self { specs, values }
    }

    fn get(&self, name: &str) -> Result<Option<&Value>, NodeError> {
        let i = self
            .specs
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| NodeError::Input {
                port: name.to_string(),
                message: "is not a port of this node (a bug in the node)".to_string(),
            })?;
        Ok(self.values.get(i).and_then(Option::as_ref))
    }

    input_accessor!(
        /// A required `Rgb` input.
        rgb, rgb_opt, Rgb, Arc<RgbImage>);
    input_accessor!(
        /// A required `Gray` input.
        gray, gray_opt, Gray, Arc<Raster<f32>>);
    input_accessor!(
        /// A required `Height` input.
        height, height_opt, Height, Arc<Raster<f32>>);
    input_accessor!(
        /// A required `Labels` input.
        labels, labels_opt, Labels, Arc<Labels>);
    input_accessor!(
        /// A required `Mask` input.
        mask, mask_opt, Mask, Arc<Raster<bool>>);
    input_accessor!(
        /// A required `Normals` input.
        normals, normals_opt, Normals, Arc<Raster<[f32; 3]>>);
    input_accessor!(
        /// A required `Scene` input.
        scene, scene_opt, Scene, Arc<Scene>);
    input_accessor!(
        /// A required `Light` input.
        light, light_opt, Light, [f32; 3]);
    input_accessor!(
        /// A required `Mesh` input.
        mesh, mesh_opt, Mesh, Arc<Mesh>);
    input_accessor!(
        /// A required `Scalar` input.
        scalar, scalar_opt, Scalar, f64);
    input_accessor!(
        /// A required `File` input.
        file, file_opt, File, Arc<FileBlob>);
}

/// The resolved parameters of one evaluation, aligned with [`Node::params`]:
/// every value is present (defaults filled in) and was checked against its spec.
pub struct Params<'a> {
    specs: &'static [ParamSpec],
    values: &'a [ParamValue],
    files: &'a BTreeMap<String, SourceFile>,
}

impl<'a> Params<'a> {
    /// Wraps resolved values; `files` maps `Path` parameter names to loaded files.
    pub fn new(
        specs: &'static [ParamSpec],
        values: &'a [ParamValue],
        files: &'a BTreeMap<String, SourceFile>,
    ) -> Self {
        Self {
            specs,
            values,
            files,
        }
    }

    /// The raw value of `name`.
    pub fn value(&self, name: &str) -> Result<&ParamValue, NodeError> {
        self.specs
            .iter()
            .position(|s| s.name == name)
            .and_then(|i| self.values.get(i))
            .ok_or_else(|| NodeError::Param {
                param: name.to_string(),
                message: "is not a parameter of this node (a bug in the node)".to_string(),
            })
    }

    fn wrong(name: &str, want: &str) -> NodeError {
        NodeError::Param {
            param: name.to_string(),
            message: format!("is not {want} (a bug in the node's spec)"),
        }
    }

    /// A `Float` parameter.
    pub fn float(&self, name: &str) -> Result<f64, NodeError> {
        match self.value(name)? {
            ParamValue::Float(v) => Ok(*v),
            _ => Err(Self::wrong(name, "a float")),
        }
    }

    /// An `Int` parameter.
    pub fn int(&self, name: &str) -> Result<i64, NodeError> {
        match self.value(name)? {
            ParamValue::Int(v) => Ok(*v),
            _ => Err(Self::wrong(name, "an int")),
        }
    }

    /// A `Bool` parameter.
    pub fn bool(&self, name: &str) -> Result<bool, NodeError> {
        match self.value(name)? {
            ParamValue::Bool(v) => Ok(*v),
            _ => Err(Self::wrong(name, "a bool")),
        }
    }

    /// A `Choice`, `Text` or `Path` parameter.
    pub fn text(&self, name: &str) -> Result<&str, NodeError> {
        match self.value(name)? {
            ParamValue::Text(v) => Ok(v),
            _ => Err(Self::wrong(name, "text")),
        }
    }

    /// A `Point` parameter.
    pub fn point(&self, name: &str) -> Result<[f64; 2], NodeError> {
        match self.value(name)? {
            ParamValue::Point(v) => Ok(*v),
            _ => Err(Self::wrong(name, "a point")),
        }
    }

    /// A `Vec3` parameter.
    pub fn vec3(&self, name: &str) -> Result<[f64; 3], NodeError> {
        match self.value(name)? {
            ParamValue::Vec3(v) => Ok(*v),
            _ => Err(Self::wrong(name, "a vec3")),
        }
    }

    /// A `Points` parameter.
    pub fn points(&self, name: &str) -> Result<&[[f64; 2]], NodeError> {
        match self.value(name)? {
            ParamValue::Points(v) => Ok(v),
            _ => Err(Self::wrong(name, "a list of points")),
        }
    }

    /// A `Map` parameter.
    pub fn map(&self, name: &str) -> Result<&BTreeMap<String, ParamValue>, NodeError> {
        match self.value(name)? {
            ParamValue::Map(v) => Ok(v),
            _ => Err(Self::wrong(name, "a map")),
        }
    }

    /// The loaded file of a `Path` parameter.
    pub fn file(&self, name: &str) -> Result<&SourceFile, NodeError> {
        self.files.get(name).ok_or_else(|| NodeError::Param {
            param: name.to_string(),
            message: "names no file (bind the graph input or give a path)".to_string(),
        })
    }

    /// The loaded file of an optional `Path` parameter (empty string: none).
    pub fn file_opt(&self, name: &str) -> Result<Option<&SourceFile>, NodeError> {
        if self.text(name)?.is_empty() {
            Ok(None)
        } else {
            self.file(name).map(Some)
        }
    }
}

/// A pipeline step.
pub trait Node: Send + Sync + 'static {
    /// Stable snake_case identifier written in graph files; equals the module name.
    fn kind(&self) -> &'static str;
    /// Title for menus ("Lab lightness").
    fn label(&self) -> &'static str;
    /// Group in the add-node menu ("Input", "Scene", "Volume", "Output"…).
    fn category(&self) -> &'static str;
    /// One paragraph: what it does and which equation of the paper.
    fn doc(&self) -> &'static str;
    /// Source, transform or export.
    fn role(&self) -> Role {
        Role::Transform
    }
    /// Input ports.
    fn inputs(&self) -> &'static [PortSpec];
    /// Output ports.
    fn outputs(&self) -> &'static [PortSpec];
    /// Parameters.
    fn params(&self) -> &'static [ParamSpec];
    /// Bump when the output for identical inputs changes; part of the cache key.
    fn version(&self) -> u32 {
        1
    }
    /// Computes the outputs (one per output port, in order).
    fn eval(
        &self,
        inputs: &Inputs<'_>,
        params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError>;
}

/// Convenience for nodes: the error for a parameter value that is in range
/// but unusable with this data.
pub fn param_error(param: &str, message: impl Into<String>) -> NodeError {
    NodeError::Param {
        param: param.to_string(),
        message: message.into(),
    }
}

#[cfg(test)]
mod point_scale_tests {
    use super::*;

    #[test]
    fn points_scale_by_the_preview_or_by_the_point_frame() {
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(0.25, Limits::default(), &cancel, &|_| {});
        // No frame: the preview scale, whatever the raster.
        assert_eq!(ctx.point_scale((50, 25), "point").unwrap(), 0.25);
        // A frame of 100×50: a 200×100 copy previewed at ¼ is 50×25 pixels.
        let ctx = ctx.with_point_frame(Some([100.0, 50.0]));
        assert_eq!(ctx.point_scale((50, 25), "point").unwrap(), 0.5);
        assert_eq!(ctx.point_scale((25, 12), "point").unwrap(), 0.25);
        // Another shape (a crop): refused, naming the parameter and the sizes.
        let e = ctx
            .point_scale((50, 40), "contacts")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("contacts") && e.contains("100×50") && e.contains("200×160"),
            "{e}"
        );
    }
}
