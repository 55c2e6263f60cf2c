//! Tiny inputs of every port type, so that registry-wide tests (here and in
//! the engine) can evaluate any node without knowing it, and [`eval_with`],
//! the one way tests evaluate a node on given inputs and parameters.
//!
//! Source nodes get a tiny file of the kind their `path` parameter expects,
//! chosen by node kind in [`tiny_file`].

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::PathBuf;
use std::sync::Arc;

use crate::node::{
    CancelToken, EvalCtx, Inputs, Limits, Node, NodeError, Outputs, ParamKind, ParamValue, Params,
    SourceFile,
};
use crate::raster::Raster;
use crate::scene::{Plane, PlaneClass, Scene};
use crate::value::{FileBlob, Labels, Mesh, PortType, RgbImage, Value};

/// Side of the tiny rasters.
pub const TINY: usize = 8;

/// A small, non-trivial value of `ty`.
pub fn tiny_value(ty: PortType) -> Value {
    let n = TINY;
    match ty {
        PortType::Rgb => Value::Rgb(Arc::new(RgbImage::Srgb8(Raster::from_fn(n, n, |x, y| {
            [(x * 30) as u8, (y * 30) as u8, 128]
        })))),
        PortType::Gray => Value::Gray(Arc::new(Raster::from_fn(n, n, |x, y| {
            (x + y) as f32 / (2 * n) as f32
        }))),
        PortType::Height => {
            Value::Height(Arc::new(Raster::from_fn(n, n, |x, _| x as f32 / n as f32)))
        }
        PortType::Labels => Value::Labels(Arc::new(tiny_labels())),
        PortType::Mask => Value::Mask(Arc::new(Raster::from_fn(n, n, |x, y| {
            (2..6).contains(&x) && (2..6).contains(&y)
        }))),
        PortType::Normals => Value::Normals(Arc::new(Raster::filled(n, n, [0.0, 0.0, 1.0]))),
        PortType::Scene => Value::Scene(Arc::new(tiny_scene())),
        PortType::Light => Value::Light([0.0, 0.0, 1.0]),
        PortType::Mesh => Value::Mesh(Arc::new(Mesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        })),
        PortType::Scalar => Value::Scalar(0.5),
        PortType::File => Value::File(Arc::new(FileBlob {
            bytes: b"x".to_vec(),
            extension: "txt",
            summary: "tiny".into(),
        })),
    }
}

/// The complete scene of [`tiny_labels`]: V at (4, 2), segment 1 the floor
/// (main plane), segment 2 a frontal square resting on it by its lowest row.
pub fn tiny_scene() -> Scene {
    let mut s = Scene::new((TINY, TINY), [4.0, 2.0], 1.0);
    let mut floor = Plane::new(1, "segment_1", PlaneClass::HorizontalLower, "tiny floor");
    floor.depth = Some(0);
    let mut square = Plane::new(2, "segment_2", PlaneClass::Frontal, "tiny square");
    square.master = Some(1);
    square.contact = Some([4.0, 4.5]);
    square.depth = Some(1);
    s.planes = vec![floor, square];
    s.main_plane = Some(1);
    s
}

/// Two segments: a floor (bottom half) and a square standing on it.
pub fn tiny_labels() -> Labels {
    let n = TINY;
    Labels::from_raster(Raster::from_fn(n, n, |x, y| {
        if (2..6).contains(&x) && (1..5).contains(&y) {
            2
        } else {
            1
        }
    }))
}

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .expect("encoding a tiny PNG in memory cannot fail");
    out.into_inner()
}

/// A tiny file for the `path` parameter of a source node of `kind`.
pub fn tiny_file(kind: &str) -> SourceFile {
    let n = TINY as u32;
    let bytes =
        match kind {
            "load_labels" => png(image::GrayImage::from_fn(n, n, |x, _| {
                image::Luma([if x < 4 { 10 } else { 20 }])
            })
            .into()),
            "svg_labels" => format!(
                r#"<svg xmlns="http://www.w3.org/2000/svg" width="{n}" height="{n}">
                   <rect id="floor" width="{n}" height="{n}"/>
                   <rect id="square" x="2" y="1" width="4" height="4"/></svg>"#
            )
            .into_bytes(),
            _ => png(image::RgbImage::from_fn(n, n, |x, y| {
                image::Rgb([(x * 30) as u8, (y * 30) as u8, 99])
            })
            .into()),
        };
    SourceFile {
        path: PathBuf::from(format!("tiny-{kind}.png")),
        bytes: bytes.into(),
    }
}

/// A PNG of `img` carrying EXIF orientation `o` (1–8) in an eXIf chunk.
pub fn png_with_orientation(img: &image::RgbImage, o: u8) -> Vec<u8> {
    use image::ImageEncoder;
    // A big-endian TIFF header and one IFD entry: tag 0x0112, SHORT, count 1.
    let mut exif = b"MM\x00\x2a\x00\x00\x00\x08\x00\x01\x01\x12\x00\x03".to_vec();
    exif.extend_from_slice(&[0, 0, 0, 1, 0, o, 0, 0, 0, 0, 0, 0]);
    let mut out = Vec::new();
    let mut enc = image::codecs::png::PngEncoder::new(&mut out);
    enc.set_exif_metadata(exif)
        .expect("the PNG encoder writes eXIf");
    enc.write_image(
        img.as_raw(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgb8,
    )
    .expect("encoding to memory");
    out
}

/// Evaluates `node` on `inputs` (one per input port, `None` where an optional
/// one is unconnected) with its default parameters overridden by `params`
/// (not checked: a test may pass a value the node must refuse), at preview
/// `scale`, cancellable through `cancel`.
pub fn eval_with(
    node: &dyn Node,
    inputs: &[Option<Value>],
    params: &[(&str, ParamValue)],
    scale: f64,
    cancel: &CancelToken,
) -> Result<Outputs, NodeError> {
    eval_with_files(node, inputs, params, &BTreeMap::new(), scale, cancel)
}

/// [`eval_with`] with the files the node's path parameters read.
fn eval_with_files(
    node: &dyn Node,
    inputs: &[Option<Value>],
    params: &[(&str, ParamValue)],
    files: &BTreeMap<String, SourceFile>,
    scale: f64,
    cancel: &CancelToken,
) -> Result<Outputs, NodeError> {
    let values: Vec<ParamValue> = node
        .params()
        .iter()
        .map(|p| {
            params
                .iter()
                .find(|(n, _)| *n == p.name)
                .map_or_else(|| p.kind.default_value(), |(_, v)| v.clone())
        })
        .collect();
    let ctx = EvalCtx::new(scale, Limits::default(), cancel, &|_| {});
    node.eval(
        &Inputs::new(node.inputs(), inputs),
        &Params::new(node.params(), &values, files),
        &ctx,
    )
}

/// Evaluates `node` with tiny inputs on every port and default parameters.
pub fn eval_tiny(node: &dyn Node) -> Result<Outputs, NodeError> {
    let inputs: Vec<Option<Value>> = node
        .inputs()
        .iter()
        .map(|p| Some(tiny_value(p.ty)))
        .collect();
    let mut files = BTreeMap::new();
    for p in node.params() {
        if matches!(p.kind, ParamKind::Path) {
            files.insert(p.name.to_string(), tiny_file(node.kind()));
        }
    }
    eval_with_files(node, &inputs, &[], &files, 1.0, &CancelToken::new())
}

/// The label map of the peers' synthetic scene (`shared/peers/peer_pipeline.py`), in units
/// of the image height: sky, perspective floor tiles, a cylinder and three overlapping
/// spheres (about 150 segments); the input of the per-segment benches and of tests that
/// compare with the peers.
pub fn peer_scene_labels(w: usize, h: usize) -> Labels {
    let s = h as f64;
    let xc = 0.5 * w as f64 / s;
    Labels::from_raster(Raster::from_fn(w, h, |x, y| {
        let (u, v) = ((x as f64 + 0.5) / s, (y as f64 + 0.5) / s);
        let mut l = if v < 0.42 {
            1
        } else {
            let d = 0.5 / (v - 0.42).max(1e-6);
            let iz = (d / 0.5).floor().clamp(0.0, 15.0) as i64;
            let ix = ((u - xc) * d / 0.5).floor().clamp(-12.0, 11.0) as i64;
            if iz >= 15 {
                2
            } else {
                (3 + iz * 24 + ix + 12) as u32
            }
        };
        if (u - xc - 0.42).abs() < 0.11 && v > 0.22 && v < 0.8 {
            l = 400;
        }
        for (i, (sx, sy, r)) in [
            (-0.40, 0.63, 0.19),
            (-0.12, 0.74, 0.13),
            (0.12, 0.46, 0.085),
        ]
        .iter()
        .enumerate()
        {
            if (u - xc - sx).hypot(v - sy) < *r {
                l = 401 + i as u32;
            }
        }
        l
    }))
}
