//! `load_labels`: a segmentation painted as an image (in GIMP, Krita or any
//! tool) becomes a `Labels` map (SPEC §5.3).
//!
//! Each distinct gray value (8/16-bit gray images) or colour (RGB images)
//! is one segment. Segments are numbered 1, 2, … in increasing order of the
//! value, so the numbering does not depend on where colours first appear,
//! and are named after their value (`gray37`, `#ff8000`) so annotations can
//! refer to them. An optional "unlabelled" value maps to label 0. At a
//! preview scale the map is downsampled by nearest neighbour, never blended.
//! When the optional `like` input (the painting) is connected, a label image
//! of another size is a clear error instead of segments that silently cut
//! across the wrong pixels.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::sync::Arc;

use image::metadata::Orientation;
use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader};

use crate::check::same_size;
use crate::load_image::{check_format, orient_raster};
use crate::node::{
    EvalCtx, Inputs, Limits, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
    Role, SourceFile, param_error,
};
use crate::raster::Raster;
use crate::resample::{downsample_nearest, scaled_size};
use crate::value::{Labels, PortType, Segment, Stat, Value, WARNING_STAT};

/// Largest number of distinct segments accepted (a photo passed by mistake
/// would have hundreds of thousands of colours).
pub const MAX_SEGMENTS: usize = 65_535;

/// A colour key: gray images use `[v, v, v]` with `gray = true`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Key([u16; 3]);

/// Parses the `unlabelled` parameter: `""`, a gray value (`"0"`) or `"#rrggbb"`.
fn parse_unlabelled(text: &str, gray: bool, sixteen: bool) -> Result<Option<Key>, String> {
    let t = text.trim();
    if t.is_empty() {
        return Ok(None);
    }
    if let Some(hex) = t.strip_prefix('#') {
        if gray {
            return Err(format!(
                "is the colour \"{t}\" but the label image is gray: give a gray value such as \"0\""
            ));
        }
        if hex.len() != 6 {
            return Err(format!("\"{t}\" is not a colour #rrggbb"));
        }
        let c = |i: usize| u16::from_str_radix(&hex[i..i + 2], 16);
        let (r, g, b) = match (c(0), c(2), c(4)) {
            (Ok(r), Ok(g), Ok(b)) => (r, g, b),
            _ => return Err(format!("\"{t}\" is not a colour #rrggbb")),
        };
        let s = if sixteen { 257 } else { 1 };
        return Ok(Some(Key([r * s, g * s, b * s])));
    }
    let max = if sixteen { 65535 } else { 255 };
    match t.parse::<u32>() {
        Ok(v) if v <= max && gray => Ok(Some(Key([v as u16; 3]))),
        Ok(_) if !gray => Err(format!(
            "is the gray value \"{t}\" but the label image is in colour: give \"#rrggbb\""
        )),
        _ => Err(format!(
            "\"{t}\" is not a gray value in [0, {max}] or a colour #rrggbb"
        )),
    }
}

/// The segments none of whose pixels has all four neighbours in the same
/// segment: strips one or two pixels wide, as the blended colours along the
/// edges of an anti-aliased or resampled label image are. Their count and
/// the first few names.
pub fn strip_segments(labels: &Labels) -> (usize, Vec<String>) {
    let (w, h) = labels.raster.size();
    let r = labels.raster.data();
    let mut interior = vec![false; labels.max_label() as usize + 1];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let l = r[i];
            if r[i - 1] == l && r[i + 1] == l && r[i - w] == l && r[i + w] == l {
                interior[l as usize] = true;
            }
        }
    }
    let strips: Vec<&Segment> = labels
        .segments
        .iter()
        .filter(|s| !interior[s.label as usize])
        .collect();
    let names = strips.iter().take(3).map(|s| s.name.clone()).collect();
    (strips.len(), names)
}

/// The warning for a label image with many strip segments (at least 5, and
/// a tenth of all): most likely anti-aliased or resampled.
fn strips_warning(labels: &Labels) -> Option<String> {
    let (k, names) = strip_segments(labels);
    let n = labels.segments.len();
    (k >= 5 && 10 * k >= n).then(|| {
        format!(
            "{k} of the {n} segments (e.g. {}) are strips one or two pixels wide, as the \
             blended colours along the edges of an anti-aliased or resampled label image \
             are: draw the label image with hard edges, or give such pieces to their \
             neighbours with segment_ops' remove_specks_frac",
            names.join(", ")
        )
    })
}

/// Decodes a label image into labels; `unlabelled` as for the parameter.
pub fn decode_labels(
    file: &SourceFile,
    unlabelled: &str,
    limits: &Limits,
) -> Result<Labels, NodeError> {
    let err = |message: String| NodeError::File {
        path: file.path.clone(),
        message,
    };
    let reader = ImageReader::new(Cursor::new(&file.bytes[..]))
        .with_guessed_format()
        .map_err(|e| err(format!("cannot read the image header ({e})")))?;
    if reader.format() == Some(ImageFormat::Jpeg) {
        return Err(err(
            "is a JPEG, which cannot hold a label image: its compression blurs the segments' \
             edges into new colours, each of which would become a segment; save the label \
             image as PNG or TIFF"
                .to_string(),
        ));
    }
    check_format(reader.format(), &[ImageFormat::Png, ImageFormat::Tiff]).map_err(err)?;
    let mut header = reader
        .into_decoder()
        .map_err(|e| err(format!("is not a readable label image ({e})")))?;
    let (w, h) = header.dimensions();
    let orientation = header.orientation().unwrap_or(Orientation::NoTransforms);
    drop(header);
    if u64::from(w) * u64::from(h) > limits.max_pixels {
        return Err(err(format!(
            "is {w}x{h}, over the pixel limit of {:.1} MP",
            limits.max_pixels as f64 / 1e6
        )));
    }
    let mut reader = ImageReader::new(Cursor::new(&file.bytes[..]))
        .with_guessed_format()
        .map_err(|e| err(format!("cannot read the image header ({e})")))?;
    let mut l = image::Limits::default();
    l.max_alloc = Some(limits.max_alloc_bytes);
    reader.limits(l);
    let img = reader
        .decode()
        .map_err(|e| err(format!("cannot be decoded: {e}")))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (gray, sixteen) = match &img {
        DynamicImage::ImageLuma8(_) | DynamicImage::ImageLumaA8(_) => (true, false),
        DynamicImage::ImageLuma16(_) | DynamicImage::ImageLumaA16(_) => (true, true),
        DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => (false, false),
        _ => (false, true),
    };
    let unl =
        parse_unlabelled(unlabelled, gray, sixteen).map_err(|m| param_error("unlabelled", m))?;
    let keys: Vec<Key> = if sixteen {
        img.into_rgb16()
            .into_raw()
            .as_chunks::<3>()
            .0
            .iter()
            .map(|p| Key(*p))
            .collect()
    } else {
        img.into_rgb8()
            .into_raw()
            .as_chunks::<3>()
            .0
            .iter()
            .map(|p| Key(p.map(u16::from)))
            .collect()
    };
    let mut distinct: BTreeMap<Key, u32> = BTreeMap::new();
    for k in &keys {
        if Some(*k) != unl && !distinct.contains_key(k) {
            if distinct.len() >= MAX_SEGMENTS {
                return Err(err(format!(
                    "has more than {MAX_SEGMENTS} distinct values: it looks like a photograph, \
                     not a label image (a label image has one flat colour per segment; \
                     save it without anti-aliasing)"
                )));
            }
            distinct.insert(*k, 0);
        }
    }
    let mut segments = Vec::with_capacity(distinct.len());
    for (i, (k, label)) in distinct.iter_mut().enumerate() {
        *label = i as u32 + 1;
        let name = if gray {
            format!("gray{}", k.0[0])
        } else if sixteen {
            format!("#{:04x}{:04x}{:04x}", k.0[0], k.0[1], k.0[2])
        } else {
            format!("#{:02x}{:02x}{:02x}", k.0[0], k.0[1], k.0[2])
        };
        segments.push(Segment {
            label: *label,
            name,
        });
    }
    let data: Vec<u32> = keys
        .iter()
        .map(|k| distinct.get(k).copied().unwrap_or(0))
        .collect();
    let raster = Raster::from_vec(w, h, data).expect("one label per pixel");
    // Turned like the painting (`load_image`), so a label image that kept a
    // photograph's EXIF orientation still lies over it.
    let raster = orient_raster(raster, orientation);
    Ok(Labels { raster, segments })
}

/// Shrinks labels to preview `scale`, dropping segments that vanish.
pub fn scale_labels(labels: Labels, scale: f64) -> Labels {
    let (w, h) = labels.raster.size();
    let (nw, nh) = scaled_size(w, h, scale);
    if (nw, nh) == (w, h) {
        return labels;
    }
    let raster = downsample_nearest(&labels.raster, nw, nh);
    let mut present = vec![false; labels.max_label() as usize + 1];
    for &l in raster.data() {
        present[l as usize] = true;
    }
    let segments = labels
        .segments
        .into_iter()
        .filter(|s| present[s.label as usize])
        .collect();
    Labels { raster, segments }
}

/// The `load_labels` node.
pub struct LoadLabels;

const INPUTS: &[PortSpec] = &[PortSpec::optional(
    "like",
    PortType::Rgb,
    "the painting, to check that the label image has its size",
)];

const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "labels",
    PortType::Labels,
    "one segment per distinct value",
)];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "path",
        kind: ParamKind::Path,
        doc: "the label image (8/16-bit gray or RGB; PNG or TIFF, lossless)",
    },
    ParamSpec {
        name: "unlabelled",
        kind: ParamKind::Text { default: "" },
        doc: "the value meaning \"no segment\": a gray value (\"0\"), a colour (\"#000000\"), \
              or empty for none",
    },
];

impl Node for LoadLabels {
    fn kind(&self) -> &'static str {
        "load_labels"
    }
    fn label(&self) -> &'static str {
        "Load labels"
    }
    fn category(&self) -> &'static str {
        "Segmentation"
    }
    fn doc(&self) -> &'static str {
        "Reads a segmentation painted as an image: each distinct gray value or RGB colour is a \
         segment, numbered in increasing value order and named after it (gray37, #ff8000). \
         An optional unlabelled value maps to no segment."
    }
    fn role(&self) -> Role {
        Role::Source
    }
    fn inputs(&self) -> &'static [PortSpec] {
        INPUTS
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUTPUTS
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn eval(
        &self,
        inputs: &Inputs<'_>,
        params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let labels = decode_labels(
            params.file("path")?,
            params.text("unlabelled")?,
            &ctx.limits,
        )?;
        // At full resolution, before the preview's nearest-neighbour shrink
        // makes small segments thin.
        let warning = strips_warning(&labels);
        let labels = scale_labels(labels, ctx.scale);
        if let Some(like) = inputs.rgb_opt("like")? {
            same_size("labels", labels.raster.size(), "like", like.size())?;
        }
        let n = labels.segments.len() as i64;
        let out =
            Outputs::new(vec![Value::Labels(Arc::new(labels))]).with_stat("segments", Stat::Int(n));
        Ok(match warning {
            Some(w) => out.with_stat(WARNING_STAT, Stat::Text(w)),
            None => out,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn file_of(img: DynamicImage) -> SourceFile {
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).unwrap();
        SourceFile {
            path: PathBuf::from("labels.png"),
            bytes: out.into_inner().into(),
        }
    }

    #[test]
    fn a_jpeg_label_image_is_refused_with_the_reason() {
        // Three flat colours; JPEG turns their edges into hundreds of colours.
        let img = image::RgbImage::from_fn(60, 40, |x, y| match (x / 20, y / 20) {
            (0, _) => image::Rgb([255, 0, 0]),
            (1, 0) => image::Rgb([0, 0, 255]),
            _ => image::Rgb([0, 255, 0]),
        });
        let mut out = Cursor::new(Vec::new());
        DynamicImage::ImageRgb8(img)
            .write_to(&mut out, image::ImageFormat::Jpeg)
            .unwrap();
        let f = SourceFile {
            path: PathBuf::from("segments.jpg"),
            bytes: out.into_inner().into(),
        };
        let e = decode_labels(&f, "", &Limits::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("segments.jpg") && e.contains("is a JPEG"), "{e}");
        assert!(e.contains("save the label image as PNG or TIFF"), "{e}");
        let webp = SourceFile {
            path: PathBuf::from("segments.webp"),
            bytes: b"RIFF\x24\0\0\0WEBPVP8 ".to_vec().into(),
        };
        let e = decode_labels(&webp, "", &Limits::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("is a WebP image") && e.contains("save it as PNG or TIFF"),
            "{e}"
        );
    }

    #[test]
    fn a_label_image_is_turned_by_its_exif_orientation_like_the_painting() {
        let colours = [[255, 0, 0], [0, 255, 0], [0, 0, 255]];
        let img = image::RgbImage::from_fn(3, 2, |x, y| image::Rgb(colours[(x + y) as usize % 3]));
        let f = SourceFile {
            path: PathBuf::from("labels.png"),
            bytes: crate::testing::png_with_orientation(&img, 6).into(),
        };
        let l = decode_labels(&f, "", &Limits::default()).unwrap();
        let upright = decode_labels(&file_of(img.into()), "", &Limits::default()).unwrap();
        assert_eq!(l.raster.size(), (2, 3));
        // Turned 90° clockwise: the stored bottom-left pixel is now top-left.
        assert_eq!(*l.raster.at(0, 0), *upright.raster.at(0, 1));
        assert_eq!(*l.raster.at(1, 0), *upright.raster.at(0, 0));
        assert_eq!(*l.raster.at(1, 2), *upright.raster.at(2, 0));
    }

    #[test]
    fn an_anti_aliased_label_image_is_flagged_and_a_clean_one_is_not() {
        // Two flat regions split by a diagonal; the anti-aliased copy blends
        // the pixels the edge crosses into colours of their own.
        let make = |aa: bool| {
            image::RgbImage::from_fn(64, 48, |x, y| {
                let d = x as f32 - 1.3 * y as f32;
                let t = if aa {
                    (d / 1.5 + 0.5).clamp(0.0, 1.0)
                } else {
                    f32::from(d > 0.0)
                };
                let v = (255.0 * t).round() as u8;
                image::Rgb([v, 0, 255 - v])
            })
        };
        let clean = decode_labels(&file_of(make(false).into()), "", &Limits::default()).unwrap();
        assert_eq!(clean.segments.len(), 2);
        assert_eq!(strip_segments(&clean).0, 0);
        assert!(strips_warning(&clean).is_none());
        let aa = decode_labels(&file_of(make(true).into()), "", &Limits::default()).unwrap();
        let (k, names) = strip_segments(&aa);
        assert!(
            aa.segments.len() > 7 && k >= aa.segments.len() - 2,
            "{k} of {}",
            aa.segments.len()
        );
        assert_eq!(names.len(), 3);
        let w = strips_warning(&aa).unwrap();
        assert!(
            w.contains("anti-aliased") && w.contains("remove_specks_frac"),
            "{w}"
        );
    }

    #[test]
    fn gray_values_become_ordered_segments() {
        let img = image::GrayImage::from_fn(4, 1, |x, _| image::Luma([[9, 3, 0, 9][x as usize]]));
        let l = decode_labels(&file_of(img.into()), "0", &Limits::default()).unwrap();
        assert_eq!(l.raster.data(), &[2, 1, 0, 2]);
        assert_eq!(l.name_of(1), Some("gray3"));
        assert_eq!(l.name_of(2), Some("gray9"));
    }

    #[test]
    fn sixteen_bit_gray_keeps_full_values() {
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(3, 1, |x, _| {
            image::Luma([[1000u16, 40000, 1000][x as usize]])
        });
        let l = decode_labels(
            &file_of(DynamicImage::ImageLuma16(img)),
            "",
            &Limits::default(),
        )
        .unwrap();
        assert_eq!(l.raster.data(), &[1, 2, 1]);
        assert_eq!(l.name_of(2), Some("gray40000"));
    }

    #[test]
    fn rgb_colours_with_unlabelled_colour() {
        let colours = [[255, 0, 0], [0, 0, 0], [0, 128, 255], [255, 0, 0]];
        let img = image::RgbImage::from_fn(4, 1, |x, _| image::Rgb(colours[x as usize]));
        let l = decode_labels(&file_of(img.into()), "#000000", &Limits::default()).unwrap();
        assert_eq!(l.raster.data(), &[2, 0, 1, 2]);
        assert_eq!(l.find("#ff0000").map(|s| s.label), Some(2));
        assert_eq!(l.find("#0080ff").map(|s| s.label), Some(1));
    }

    #[test]
    fn unlabelled_of_the_wrong_kind_is_explained() {
        let img = image::GrayImage::from_fn(2, 1, |_, _| image::Luma([0]));
        let e = decode_labels(&file_of(img.into()), "#000000", &Limits::default()).unwrap_err();
        assert!(e.to_string().contains("label image is gray"), "{e}");
    }

    #[test]
    fn sixteen_bit_rgb_colours_keep_full_values() {
        let colours = [[65535u16, 0, 0], [0, 0, 0], [256, 512, 1024], [65535, 0, 0]];
        let img = image::ImageBuffer::<image::Rgb<u16>, _>::from_fn(4, 1, |x, _| {
            image::Rgb(colours[x as usize])
        });
        let l = decode_labels(
            &file_of(DynamicImage::ImageRgb16(img)),
            "#000000",
            &Limits::default(),
        )
        .unwrap();
        assert_eq!(l.raster.data(), &[2, 0, 1, 2]);
        assert_eq!(l.name_of(1), Some("#010002000400"));
        assert_eq!(l.name_of(2), Some("#ffff00000000"));
    }

    #[test]
    fn a_label_image_of_another_size_than_the_painting_is_refused() {
        use crate::node::{CancelToken, ParamValue};
        use crate::value::RgbImage;
        let img = image::GrayImage::from_fn(4, 4, |x, _| image::Luma([x as u8]));
        let mut files = BTreeMap::new();
        files.insert("path".to_string(), file_of(img.into()));
        let values = vec![
            ParamValue::Text("labels.png".into()),
            ParamValue::Text(String::new()),
        ];
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
        let run = |w: usize, h: usize| {
            let painting = Value::Rgb(Arc::new(RgbImage::Srgb8(Raster::filled(w, h, [0u8; 3]))));
            let inputs = vec![Some(painting)];
            LoadLabels.eval(
                &Inputs::new(INPUTS, &inputs),
                &Params::new(PARAMS, &values, &files),
                &ctx,
            )
        };
        assert!(run(4, 4).is_ok());
        let e = run(8, 6).unwrap_err().to_string();
        assert!(
            e.contains("`labels` is 4x4") && e.contains("`like` is 8x6"),
            "{e}"
        );
    }

    #[test]
    fn preview_scale_drops_vanished_segments() {
        let r = Raster::from_fn(4, 4, |x, y| if (x, y) == (0, 0) { 2 } else { 1 });
        let l = scale_labels(Labels::from_raster(r), 0.5);
        assert_eq!(l.raster.size(), (2, 2));
        assert_eq!(l.segments.len(), 1);
    }
}
