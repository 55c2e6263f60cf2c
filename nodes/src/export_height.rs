//! `export_height`: writes a height map as a 16-bit gray PNG (what CAM
//! software that reads bitmaps wants) or a 32-bit float TIFF (exact values)
//! (SPEC §5.15: "height maps also export as 16-bit PNG/TIFF for CAM software
//! that reads bitmaps").
//!
//! A 16-bit PNG stores 0–65535, so the node records the value range it
//! mapped onto that scale in the PNG's text chunks (`rilievo:height_min`,
//! `rilievo:height_max`, `rilievo:height_unit`); [`decode_height_png`] reads
//! them back. The TIFF keeps the floats and states the range in its
//! ImageDescription tag. With the `pitch_mm` input connected (a relief
//! node's output) the heights are millimetres: the unit says `mm`, and the
//! sample spacing is recorded too — as `rilievo:pitch_mm` and the PNG's
//! physical pixel size (pHYs), or the TIFF's resolution tags — so a CAM
//! program that reads it gets the relief's true size.

use std::io::Cursor;
use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec, Role,
};
use crate::raster::Raster;
use crate::value::{FileBlob, PortType, Value};

/// The range a height map is written with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightRange {
    /// Height stored as 0.
    pub min: f32,
    /// Height stored as 65535.
    pub max: f32,
}

/// The finite min and max of `h` (0, 0 when there are none).
pub fn height_range(h: &Raster<f32>) -> HeightRange {
    let (mut min, mut max) = (f32::INFINITY, f32::NEG_INFINITY);
    for &v in h.data() {
        if v.is_finite() {
            min = min.min(v);
            max = max.max(v);
        }
    }
    if min > max {
        (min, max) = (0.0, 0.0);
    }
    HeightRange { min, max }
}

/// Encodes `h` as a 16-bit gray PNG mapping `range` onto 0–65535; with a
/// pitch, records it (text chunk and physical pixel size).
pub fn encode_height_png(
    h: &Raster<f32>,
    range: HeightRange,
    unit: &str,
    pitch_mm: Option<f64>,
) -> Result<Vec<u8>, NodeError> {
    let (w, ht) = h.size();
    let span = range.max - range.min;
    let inv = if span > 0.0 { 65535.0 / span } else { 0.0 };
    let mut data = vec![0u8; w * ht * 2];
    data.par_chunks_mut(2 * w.max(1))
        .zip(h.data().par_chunks(w.max(1)))
        .for_each(|(dst, src)| {
            for (d, &v) in dst.chunks_exact_mut(2).zip(src) {
                let q = if v.is_finite() {
                    ((v - range.min) * inv).round().clamp(0.0, 65535.0) as u16
                } else {
                    0
                };
                d.copy_from_slice(&q.to_be_bytes());
            }
        });
    let mut out = Vec::new();
    let enc_err = |e: png::EncodingError| NodeError::Invalid(format!("PNG encoding failed: {e}"));
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, ht as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        enc.set_compression(png::Compression::Fast);
        enc.add_text_chunk("rilievo:height_min".into(), format!("{}", range.min))
            .map_err(enc_err)?;
        enc.add_text_chunk("rilievo:height_max".into(), format!("{}", range.max))
            .map_err(enc_err)?;
        enc.add_text_chunk("rilievo:height_unit".into(), unit.to_string())
            .map_err(enc_err)?;
        if let Some(p) = pitch_mm {
            enc.add_text_chunk("rilievo:pitch_mm".into(), format!("{p}"))
                .map_err(enc_err)?;
            let ppm = (1000.0 / p).round().clamp(1.0, f64::from(u32::MAX)) as u32;
            enc.set_pixel_dims(Some(png::PixelDimensions {
                xppu: ppm,
                yppu: ppm,
                unit: png::Unit::Meter,
            }));
        }
        let mut writer = enc.write_header().map_err(enc_err)?;
        writer.write_image_data(&data).map_err(enc_err)?;
        writer.finish().map_err(enc_err)?;
    }
    Ok(out)
}

/// Reads a PNG written by [`encode_height_png`] back into heights (and the unit).
pub fn decode_height_png(bytes: &[u8]) -> Result<(Raster<f32>, HeightRange, String), String> {
    let dec = png::Decoder::new(Cursor::new(bytes));
    let mut reader = dec.read_info().map_err(|e| e.to_string())?;
    let text = |key: &str| {
        reader
            .info()
            .uncompressed_latin1_text
            .iter()
            .find(|t| t.keyword == key)
            .map(|t| t.text.clone())
    };
    let parse = |key: &str| -> Result<f32, String> {
        text(key)
            .ok_or(format!("no {key} text chunk"))?
            .parse()
            .map_err(|e| format!("{key}: {e}"))
    };
    let range = HeightRange {
        min: parse("rilievo:height_min")?,
        max: parse("rilievo:height_max")?,
    };
    let unit = text("rilievo:height_unit").unwrap_or_default();
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    let mut buf = vec![0; reader.output_buffer_size().ok_or("image too large")?];
    reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let step = (range.max - range.min) / 65535.0;
    let data = buf
        .chunks_exact(2)
        .take(w * h)
        .map(|b| range.min + f32::from(u16::from_be_bytes([b[0], b[1]])) * step)
        .collect();
    let r = Raster::from_vec(w, h, data).ok_or("short image data")?;
    Ok((r, range, unit))
}

/// Encodes `h` as a 32-bit float gray TIFF; with a pitch, records it
/// (ImageDescription and the resolution tags, in pixels per centimetre).
pub fn encode_height_tiff(
    h: &Raster<f32>,
    unit: &str,
    pitch_mm: Option<f64>,
) -> Result<Vec<u8>, NodeError> {
    use tiff::encoder::{Rational, TiffEncoder, colortype};
    use tiff::tags::{ResolutionUnit, Tag};
    let r = height_range(h);
    let err = |e: tiff::TiffError| NodeError::Invalid(format!("TIFF encoding failed: {e}"));
    let mut out = Cursor::new(Vec::new());
    {
        let mut enc = TiffEncoder::new(&mut out).map_err(err)?;
        let mut img = enc
            .new_image::<colortype::Gray32Float>(h.width() as u32, h.height() as u32)
            .map_err(err)?;
        let mut desc = format!(
            "rilievo height map; unit {unit}; min {}; max {}",
            r.min, r.max
        );
        if let Some(p) = pitch_mm {
            desc.push_str(&format!("; pitch_mm {p}"));
            // Pixels per cm as a fraction: 10 / pitch, to 1/1000 px.
            let n = (10_000.0 / p).round().clamp(1.0, f64::from(u32::MAX)) as u32;
            img.resolution(ResolutionUnit::Centimeter, Rational { n, d: 1000 });
        }
        img.encoder()
            .write_tag(Tag::ImageDescription, desc.as_str())
            .map_err(err)?;
        img.write_data(h.data()).map_err(err)?;
    }
    Ok(out.into_inner())
}

/// The `export_height` node.
pub struct ExportHeight;

const INPUTS: &[PortSpec] = &[
    PortSpec::new("height", PortType::Height, "the height map"),
    PortSpec::optional(
        "pitch_mm",
        PortType::Scalar,
        "sample spacing in mm (a relief node's output): heights are then mm, and the pixel \
         size is recorded",
    ),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new("file", PortType::File, "the encoded image")];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "format",
        kind: ParamKind::Choice {
            default: "png16",
            choices: &["png16", "tiff32"],
        },
        doc: "png16: 16-bit gray PNG with the range in text chunks; tiff32: 32-bit float TIFF",
    },
    ParamSpec {
        name: "range",
        kind: ParamKind::Choice {
            default: "zero_to_max",
            choices: &["zero_to_max", "min_to_max", "unit"],
        },
        doc: "the heights mapped to 0 and 65535 in a PNG: [0, max], [min, max] or [0, 1]",
    },
];

impl Node for ExportHeight {
    fn kind(&self) -> &'static str {
        "export_height"
    }
    fn label(&self) -> &'static str {
        "Export height map"
    }
    fn category(&self) -> &'static str {
        "Output"
    }
    fn doc(&self) -> &'static str {
        "Writes a height map as a 16-bit gray PNG (the mapped value range and unit recorded in \
         the file's text chunks) or as a 32-bit float TIFF; with a relief's pitch connected the \
         heights are in mm and the pixel size is recorded."
    }
    fn role(&self) -> Role {
        Role::Export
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
        _ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let h = inputs.height("height")?;
        let pitch = inputs.scalar_opt("pitch_mm")?.copied();
        if let Some(p) = pitch
            && !(p.is_finite() && p > 0.0)
        {
            return Err(NodeError::Input {
                port: "pitch_mm".into(),
                message: format!("is {p}, expected a positive sample spacing in mm"),
            });
        }
        let unit = if pitch.is_some() { "mm" } else { "relative" };
        let at = pitch.map_or(String::new(), |p| format!(", {p} mm per pixel"));
        let (w, ht) = h.size();
        let blob = if params.text("format")? == "tiff32" {
            let r = height_range(h);
            FileBlob {
                bytes: encode_height_tiff(h, unit, pitch)?,
                extension: "tif",
                summary: format!(
                    "32-bit float TIFF {w}x{ht}, heights {}–{} {unit}{at}",
                    r.min, r.max
                ),
            }
        } else {
            let full = height_range(h);
            let range = match params.text("range")? {
                "unit" => HeightRange { min: 0.0, max: 1.0 },
                "min_to_max" => full,
                _ => HeightRange {
                    min: 0.0,
                    max: full.max.max(0.0),
                },
            };
            FileBlob {
                bytes: encode_height_png(h, range, unit, pitch)?,
                extension: "png",
                summary: format!(
                    "16-bit PNG {w}x{ht}, 0–65535 = heights {}–{} {unit}{at}",
                    range.min, range.max
                ),
            }
        };
        Ok(Outputs::new(vec![Value::File(Arc::new(blob))]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_within_one_step() {
        let h = Raster::from_fn(7, 5, |x, y| (x * y) as f32 * 0.1);
        let range = height_range(&h);
        let bytes = encode_height_png(&h, range, "relative", None).unwrap();
        let (back, r2, unit) = decode_height_png(&bytes).unwrap();
        assert_eq!(r2, range);
        assert_eq!(unit, "relative");
        let step = (range.max - range.min) / 65535.0;
        for (a, b) in h.data().iter().zip(back.data()) {
            assert!((a - b).abs() <= step, "{a} {b}");
        }
    }

    #[test]
    fn tiff_keeps_floats_exactly() {
        let h = Raster::from_fn(4, 3, |x, y| x as f32 / 3.0 - y as f32 * 1e-3);
        let bytes = encode_height_tiff(&h, "mm", Some(0.5)).unwrap();
        let mut dec = tiff::decoder::Decoder::new(Cursor::new(bytes)).unwrap();
        let desc = dec
            .get_tag_ascii_string(tiff::tags::Tag::ImageDescription)
            .unwrap();
        assert!(
            desc.contains("unit mm") && desc.contains("pitch_mm 0.5"),
            "{desc}"
        );
        // 0.5 mm per pixel is 20 pixels per cm.
        let res = dec.get_tag(tiff::tags::Tag::XResolution).unwrap();
        let tiff::decoder::ifd::Value::Rational(n, d) = res else {
            panic!("{res:?}")
        };
        assert_eq!(f64::from(n) / f64::from(d), 20.0);
        let tiff::decoder::DecodingResult::F32(data) = dec.read_image().unwrap() else {
            panic!("expected f32 samples")
        };
        assert_eq!(data.as_slice(), h.data());
    }

    #[test]
    fn png_records_millimetres_and_the_pixel_size() {
        let h = Raster::from_fn(6, 4, |x, _| x as f32 * 1.5);
        let bytes = encode_height_png(&h, height_range(&h), "mm", Some(0.25)).unwrap();
        let (back, range, unit) = decode_height_png(&bytes).unwrap();
        assert_eq!((unit.as_str(), range.max), ("mm", 7.5));
        assert!((back.at(5, 0) - 7.5).abs() < 1e-3);
        let r = png::Decoder::new(Cursor::new(&bytes)).read_info().unwrap();
        let d = r.info().pixel_dims.unwrap();
        assert_eq!((d.xppu, d.yppu, d.unit), (4000, 4000, png::Unit::Meter));
        let text = &r.info().uncompressed_latin1_text;
        assert!(
            text.iter()
                .any(|t| t.keyword == "rilievo:pitch_mm" && t.text == "0.25")
        );
    }

    #[test]
    fn flat_map_does_not_divide_by_zero() {
        let h = Raster::filled(3, 3, 0.5f32);
        let bytes = encode_height_png(&h, height_range(&h), "relative", None).unwrap();
        let (back, _, _) = decode_height_png(&bytes).unwrap();
        assert!(back.data().iter().all(|&v| v == 0.5));
    }
}
