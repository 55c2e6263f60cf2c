//! `load_image`: decodes the photograph of a painting (PNG, JPEG, TIFF; 8 or
//! 16 bits per channel) into an `Rgb` value (SPEC §5.1, paper §2.1).
//!
//! Decoding is guarded: the header is read first and an image over the
//! pixel limit is refused before any pixel buffer is allocated; the decoder
//! also gets an allocation limit, and corrupt data is an error, never a
//! panic. JPEG is decoded in strict mode ([`decode_jpeg_strict`]): a file
//! cut short or damaged in its compressed data is refused, where a lenient
//! decoder would fill the missing blocks with gray and a relief would be
//! milled from them. Gray images are expanded to RGB, alpha is dropped, and
//! at a preview scale below 1 the image is box-filtered down.

use std::io::Cursor;
use std::sync::Arc;

use image::metadata::Orientation;
use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader};
use zune_core::bytestream::ZCursor;
use zune_core::colorspace::ColorSpace;
use zune_core::options::DecoderOptions;

use crate::node::{
    EvalCtx, Inputs, Limits, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
    Role, SourceFile,
};
use crate::raster::Raster;
use crate::resample::{downsample_box, scaled_size};
use crate::value::{PortType, RgbImage, Stat, Value, WARNING_STAT};

/// Decodes `file` under `limits`, turned upright by its EXIF orientation.
pub fn decode_image(file: &SourceFile, limits: &Limits) -> Result<RgbImage, NodeError> {
    decode(file, limits).map(|d| d.image)
}

/// A decoded painting and what the node reports about the file.
pub struct Decoded {
    /// The pixels, upright.
    pub image: RgbImage,
    /// The EXIF orientation that was applied.
    pub orientation: Orientation,
    /// Share of the pixels with an alpha below 1 (0 without alpha).
    pub transparent: f64,
    /// The description of the embedded ICC colour profile, if any.
    pub profile: Option<String>,
}

/// [`decode_image`] with the orientation applied and the transparency found.
pub fn decode(file: &SourceFile, limits: &Limits) -> Result<Decoded, NodeError> {
    let err = |message: String| NodeError::File {
        path: file.path.clone(),
        message,
    };
    let reader = || {
        ImageReader::new(Cursor::new(&file.bytes[..]))
            .with_guessed_format()
            .map_err(|e| err(format!("cannot read the image header ({e})")))
    };
    let probe = reader()?;
    let probe_format = probe.format();
    check_format(
        probe_format,
        &[ImageFormat::Png, ImageFormat::Jpeg, ImageFormat::Tiff],
    )
    .map_err(err)?;
    // The header's decoder gives the size, the orientation and the profile.
    let mut header = probe
        .into_decoder()
        .map_err(|e| err(format!("has a corrupt or unsupported header ({e})")))?;
    let (w, h) = header.dimensions();
    // A camera's photograph may be stored on its side with an EXIF tag
    // saying how to turn it; every viewer (and the editor an SVG is drawn
    // in) shows it turned, so the painting is turned the same way. A damaged
    // EXIF block is ignored, as most viewers do.
    let orientation = header.orientation().unwrap_or(Orientation::NoTransforms);
    let icc = header.icc_profile().ok().flatten();
    drop(header);
    let pixels = u64::from(w) * u64::from(h);
    if pixels > limits.max_pixels {
        return Err(err(format!(
            "is {w}x{h} = {:.1} MP, over the limit of {:.1} MP (raise it with --max-megapixels)",
            pixels as f64 / 1e6,
            limits.max_pixels as f64 / 1e6
        )));
    }
    if pixels == 0 {
        return Err(err("has no pixels".to_string()));
    }
    let (image, transparent) = if probe_format == Some(ImageFormat::Jpeg) {
        // The decoder's output buffer, 3 bytes per pixel, is its largest.
        if pixels * 3 > limits.max_alloc_bytes {
            return Err(err(format!(
                "needs {:.1} GB to decode, over the allocation limit of {:.1} GB",
                (pixels * 3) as f64 / 1e9,
                limits.max_alloc_bytes as f64 / 1e9
            )));
        }
        let img = decode_jpeg_strict(&file.bytes, (w, h))
            .map_err(|e| err(format!("cannot be decoded: {e}")))?;
        (img, 0.0)
    } else {
        let mut reader = reader()?;
        let mut l = image::Limits::default();
        l.max_image_width = Some(w);
        l.max_image_height = Some(h);
        l.max_alloc = Some(limits.max_alloc_bytes);
        reader.limits(l);
        let img = reader
            .decode()
            .map_err(|e| err(format!("cannot be decoded: {e}")))?;
        let transparent = transparent_share(&img);
        (to_rgb(img), transparent)
    };
    Ok(Decoded {
        image: orient(image, orientation),
        orientation,
        transparent,
        profile: icc.map(|p| icc_description(&p).unwrap_or_else(|| "unnamed".to_string())),
    })
}

/// The description of an ICC profile (its `desc` tag: ICC v2 text or v4
/// multi-localised Unicode, first record), if it can be read.
pub fn icc_description(icc: &[u8]) -> Option<String> {
    // A big-endian u32 of `b` at `at`.
    fn be32(b: &[u8], at: usize) -> Option<usize> {
        Some(u32::from_be_bytes(b.get(at..at.checked_add(4)?)?.try_into().ok()?) as usize)
    }
    let count = be32(icc, 128)?.min(1000);
    let (off, size) = (0..count).find_map(|i| {
        let e = 132 + 12 * i;
        (icc.get(e..e + 4)? == b"desc").then(|| Some((be32(icc, e + 4)?, be32(icc, e + 8)?)))?
    })?;
    let tag = icc.get(off..off.checked_add(size)?)?;
    let text = match tag.get(0..4)? {
        b"desc" => {
            let n = be32(tag, 8)?;
            let raw = tag.get(12..12 + n.min(tag.len().saturating_sub(12)))?;
            String::from_utf8_lossy(raw.split(|&b| b == 0).next()?).into_owned()
        }
        b"mluc" => {
            let (len, at) = (be32(tag, 20)?, be32(tag, 24)?);
            let units: Vec<u16> = tag
                .get(at..at.checked_add(len)?)?
                .chunks_exact(2)
                .map(|c| u16::from_be_bytes([c[0], c[1]]))
                .collect();
            String::from_utf16_lossy(&units)
        }
        _ => return None,
    };
    let text = text.trim().to_string();
    (!text.is_empty()).then_some(text)
}

/// Whether a profile description names sRGB (the colours rilievo assumes).
fn is_srgb(description: &str) -> bool {
    let d = description.to_ascii_lowercase();
    d.contains("srgb") || d.contains("61966-2")
}

/// Share of the pixels of `img` whose alpha is below full (0 without alpha).
fn transparent_share(img: &DynamicImage) -> f64 {
    if !img.color().has_alpha() {
        return 0.0;
    }
    let n = u64::from(img.width()) * u64::from(img.height());
    let below = match img {
        DynamicImage::ImageLumaA8(b) => b.pixels().filter(|p| p.0[1] < u8::MAX).count(),
        DynamicImage::ImageRgba8(b) => b.pixels().filter(|p| p.0[3] < u8::MAX).count(),
        DynamicImage::ImageLumaA16(b) => b.pixels().filter(|p| p.0[1] < u16::MAX).count(),
        DynamicImage::ImageRgba16(b) => b.pixels().filter(|p| p.0[3] < u16::MAX).count(),
        DynamicImage::ImageRgba32F(b) => b.pixels().filter(|p| p.0[3] < 1.0).count(),
        _ => 0,
    };
    below as f64 / n.max(1) as f64
}

/// `r` turned as `o` says (EXIF: rotations clockwise, flips after them).
pub fn orient_raster<P: Copy>(r: Raster<P>, o: Orientation) -> Raster<P> {
    use Orientation as O;
    let (w, h) = r.size();
    let src = |x: usize, y: usize| *r.at(x, y);
    match o {
        O::NoTransforms => r,
        O::Rotate90 => Raster::from_fn(h, w, |x, y| src(y, h - 1 - x)),
        O::Rotate180 => Raster::from_fn(w, h, |x, y| src(w - 1 - x, h - 1 - y)),
        O::Rotate270 => Raster::from_fn(h, w, |x, y| src(w - 1 - y, x)),
        O::FlipHorizontal => Raster::from_fn(w, h, |x, y| src(w - 1 - x, y)),
        O::FlipVertical => Raster::from_fn(w, h, |x, y| src(x, h - 1 - y)),
        O::Rotate90FlipH => Raster::from_fn(h, w, |x, y| src(y, x)),
        O::Rotate270FlipH => Raster::from_fn(h, w, |x, y| src(w - 1 - y, h - 1 - x)),
    }
}

fn orient(img: RgbImage, o: Orientation) -> RgbImage {
    match img {
        RgbImage::Srgb8(r) => RgbImage::Srgb8(orient_raster(r, o)),
        RgbImage::Srgb16(r) => RgbImage::Srgb16(orient_raster(r, o)),
        RgbImage::Linear(r) => RgbImage::Linear(orient_raster(r, o)),
    }
}

/// How an orientation turned the picture, for people.
fn orientation_text(o: Orientation) -> &'static str {
    use Orientation as O;
    match o {
        O::NoTransforms => "as stored",
        O::Rotate90 => "turned 90° clockwise (EXIF orientation 6)",
        O::Rotate180 => "turned 180° (EXIF orientation 3)",
        O::Rotate270 => "turned 90° counter-clockwise (EXIF orientation 8)",
        O::FlipHorizontal => "mirrored left to right (EXIF orientation 2)",
        O::FlipVertical => "mirrored top to bottom (EXIF orientation 4)",
        O::Rotate90FlipH => "turned 90° clockwise and mirrored (EXIF orientation 5)",
        O::Rotate270FlipH => "turned 90° counter-clockwise and mirrored (EXIF orientation 7)",
    }
}

/// Whether `format` (as guessed from a file's first bytes) is one of
/// `accepted`; else the sentence saying what the file is and what is read.
pub fn check_format(format: Option<ImageFormat>, accepted: &[ImageFormat]) -> Result<(), String> {
    let names: Vec<String> = accepted.iter().map(|&f| format_name(f)).collect();
    let list = match names.as_slice() {
        [] => String::new(),
        [one] => one.clone(),
        [rest @ .., last] => format!("{} or {last}", rest.join(", ")),
    };
    match format {
        Some(f) if accepted.contains(&f) => Ok(()),
        Some(f) => Err(format!(
            "is a {} image, which is not read here: save it as {list}",
            format_name(f)
        )),
        None => Err(format!("is not a {list} image (unrecognised header)")),
    }
}

/// The usual name of an image format ("PNG", "JPEG", "WebP").
fn format_name(f: ImageFormat) -> String {
    match f {
        ImageFormat::Jpeg => "JPEG".to_string(),
        ImageFormat::WebP => "WebP".to_string(),
        other => other
            .extensions_str()
            .first()
            .map_or_else(|| format!("{other:?}"), |e| e.to_uppercase()),
    }
}

/// Decodes a JPEG of `size` (from its header) with zune-jpeg, the decoder
/// the `image` crate uses, in its strict mode: premature end of data, an
/// invalid Huffman code or a marker inside the compressed data are errors.
/// The colour conversion is the `image` crate's (gray stays gray and is
/// expanded here, everything else is converted to RGB by the decoder), so a
/// sound file gives the same pixels either way (tested).
pub fn decode_jpeg_strict(bytes: &[u8], size: (u32, u32)) -> Result<RgbImage, String> {
    let (w, h) = (size.0 as usize, size.1 as usize);
    let options = DecoderOptions::default()
        .set_strict_mode(true)
        .set_max_width(w)
        .set_max_height(h);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), options);
    decoder.decode_headers().map_err(|e| e.to_string())?;
    let gray = matches!(
        decoder.input_colorspace(),
        Some(ColorSpace::Luma | ColorSpace::LumaA)
    );
    let out = if gray {
        ColorSpace::Luma
    } else {
        ColorSpace::RGB
    };
    decoder.set_options(decoder.options().jpeg_set_out_colorspace(out));
    let raw = decoder.decode().map_err(|e| e.to_string())?;
    if decoder.dimensions() != Some((w, h)) || raw.len() != w * h * out.num_components() {
        return Err(format!(
            "the decoder gave {} bytes for a {w}x{h} image",
            raw.len()
        ));
    }
    let px: Vec<[u8; 3]> = if gray {
        raw.iter().map(|&v| [v, v, v]).collect()
    } else {
        raw.as_chunks::<3>().0.to_vec()
    };
    Ok(RgbImage::Srgb8(
        Raster::from_vec(w, h, px).expect("w*h pixels, checked"),
    ))
}

fn to_rgb(img: DynamicImage) -> RgbImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    match img {
        DynamicImage::ImageLuma8(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageRgb8(_)
        | DynamicImage::ImageRgba8(_) => {
            let raw = img.into_rgb8().into_raw();
            RgbImage::Srgb8(
                Raster::from_vec(w, h, raw.as_chunks::<3>().0.to_vec())
                    .expect("decoder gives w*h pixels"),
            )
        }
        DynamicImage::ImageRgb32F(_) | DynamicImage::ImageRgba32F(_) => {
            let raw = img.into_rgb32f().into_raw();
            RgbImage::Linear(
                Raster::from_vec(w, h, raw.as_chunks::<3>().0.to_vec())
                    .expect("decoder gives w*h pixels"),
            )
        }
        _ => {
            let raw = img.into_rgb16().into_raw();
            RgbImage::Srgb16(
                Raster::from_vec(w, h, raw.as_chunks::<3>().0.to_vec())
                    .expect("decoder gives w*h pixels"),
            )
        }
    }
}

/// Shrinks `img` to preview `scale` (no-op at 1).
pub fn scale_rgb(img: RgbImage, scale: f64) -> RgbImage {
    let (w, h) = img.size();
    let (nw, nh) = scaled_size(w, h, scale);
    if (nw, nh) == (w, h) {
        return img;
    }
    match &img {
        RgbImage::Srgb8(r) => {
            RgbImage::Srgb8(downsample_box(r, nw, nh, f32::from, |v| v.round() as u8))
        }
        RgbImage::Srgb16(r) => {
            RgbImage::Srgb16(downsample_box(r, nw, nh, f32::from, |v| v.round() as u16))
        }
        RgbImage::Linear(r) => RgbImage::Linear(downsample_box(r, nw, nh, |v| v, |v| v)),
    }
}

/// The `load_image` node.
pub struct LoadImage;

const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "image",
    PortType::Rgb,
    "the decoded painting",
)];
const PARAMS: &[ParamSpec] = &[ParamSpec {
    name: "path",
    kind: ParamKind::Path,
    doc: "the image file: a graph input's name or a path relative to the graph file",
}];

impl Node for LoadImage {
    fn kind(&self) -> &'static str {
        "load_image"
    }
    fn label(&self) -> &'static str {
        "Load image"
    }
    fn category(&self) -> &'static str {
        "Input"
    }
    fn doc(&self) -> &'static str {
        "Decodes a PNG, JPEG or TIFF photograph of the painting (8 or 16 bits per channel, \
         gray or colour). Images over the pixel limit or with corrupt data are refused with \
         a clear error. At a preview scale below 1 the image is box-filtered down."
    }
    fn role(&self) -> Role {
        Role::Source
    }
    fn inputs(&self) -> &'static [PortSpec] {
        &[]
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUTPUTS
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn eval(
        &self,
        _inputs: &Inputs<'_>,
        params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let file = params.file("path")?;
        let Decoded {
            image: img,
            orientation,
            transparent,
            profile,
        } = decode(file, &ctx.limits)?;
        let (w, h) = img.size();
        let depth = match img {
            RgbImage::Srgb8(_) => 8,
            RgbImage::Srgb16(_) => 16,
            RgbImage::Linear(_) => 32,
        };
        ctx.progress(0.8)?;
        let img = scale_rgb(img, ctx.scale);
        let (sw, sh) = img.size();
        let mut out = Outputs::new(vec![Value::Rgb(Arc::new(img))])
            .with_stat("source_size", Stat::Text(format!("{w}x{h}")))
            .with_stat("size", Stat::Text(format!("{sw}x{sh}")))
            .with_stat("bits_per_channel", Stat::Int(depth))
            .with_stat(
                "orientation",
                Stat::Text(orientation_text(orientation).to_string()),
            );
        let mut warnings = Vec::new();
        if transparent > 0.0 {
            warnings.push(format!(
                "{:.1} % of the pixels are transparent; their colours, hidden under the \
                 transparency, are used as they are: flatten the image onto the intended \
                 background first",
                100.0 * transparent
            ));
        }
        if let Some(p) = &profile {
            out = out.with_stat("colour_profile", Stat::Text(p.clone()));
            if !is_srgb(p) {
                warnings.push(format!(
                    "the image carries the colour profile \"{p}\", but its values are read \
                     as sRGB, so its lightness is somewhat off (most in saturated colours): \
                     convert the image to sRGB first"
                ));
            }
        }
        if !warnings.is_empty() {
            out = out.with_stat(WARNING_STAT, Stat::Text(warnings.join("; ")));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn file(bytes: Vec<u8>) -> SourceFile {
        SourceFile {
            path: PathBuf::from("test.png"),
            bytes: bytes.into(),
        }
    }

    fn png_rgb8(w: u32, h: u32) -> Vec<u8> {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).unwrap();
        out.into_inner()
    }

    #[test]
    fn decodes_8_bit_png() {
        let img = decode_image(&file(png_rgb8(5, 4)), &Limits::default()).unwrap();
        let RgbImage::Srgb8(r) = img else {
            panic!("expected 8-bit")
        };
        assert_eq!(r.size(), (5, 4));
        assert_eq!(*r.at(3, 2), [3, 2, 7]);
    }

    #[test]
    fn decodes_16_bit_gray_as_rgb16() {
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(3, 2, |x, _| {
            image::Luma([x as u16 * 1000])
        });
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).unwrap();
        let RgbImage::Srgb16(r) =
            decode_image(&file(out.into_inner()), &Limits::default()).unwrap()
        else {
            panic!("expected 16-bit")
        };
        assert_eq!(*r.at(2, 1), [2000, 2000, 2000]);
    }

    #[test]
    fn truncated_png_is_an_error() {
        let mut bytes = png_rgb8(64, 64);
        bytes.truncate(bytes.len() / 2);
        let e = decode_image(&file(bytes), &Limits::default()).unwrap_err();
        assert!(e.to_string().contains("cannot be decoded"), "{e}");
    }

    fn jpeg(img: DynamicImage) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, ImageFormat::Jpeg).unwrap();
        out.into_inner()
    }

    /// A photograph-like JPEG: smooth colour gradients with some texture.
    fn photo_jpeg() -> Vec<u8> {
        jpeg(DynamicImage::ImageRgb8(image::RgbImage::from_fn(
            160,
            120,
            |x, y| {
                let t = ((x * 7 + y * 13) % 17) as u8;
                image::Rgb([(x + t as u32) as u8, (y * 2) as u8, 90 + t])
            },
        )))
    }

    #[test]
    fn truncated_jpeg_is_an_error() {
        let mut bytes = photo_jpeg();
        // The lenient decoder of the `image` crate accepts it (gray blocks).
        bytes.truncate(bytes.len() / 2);
        assert!(image::load_from_memory(&bytes).is_ok());
        let e = decode_image(&file(bytes), &Limits::default()).unwrap_err();
        assert!(e.to_string().contains("cannot be decoded"), "{e}");
        assert!(e.to_string().contains("test.png"), "{e}");
    }

    #[test]
    fn damaged_jpeg_data_is_an_error() {
        let mut bytes = photo_jpeg();
        // A byte pair that reads as a reserved marker in the middle of the
        // compressed data (which the lenient decoder skips). Noise without
        // such a pair cannot be told from data: JPEG has no checksum.
        let mid = bytes.len() / 2;
        bytes[mid] = 0xFF;
        bytes[mid + 1] = 0x01;
        let e = decode_image(&file(bytes), &Limits::default()).unwrap_err();
        assert!(e.to_string().contains("cannot be decoded"), "{e}");
    }

    /// The strict decoder gives the pixels of the `image` crate's decoder on
    /// sound files: colour, gray, and the bundled painting.
    #[test]
    fn strict_jpeg_matches_the_lenient_decoder_on_sound_files() {
        let gray = jpeg(DynamicImage::ImageLuma8(image::GrayImage::from_fn(
            33,
            17,
            |x, y| image::Luma([(x * 7 + y * 3) as u8]),
        )));
        let painting = std::fs::read(
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../assets/paintings/masolino_tabitha.jpeg"),
        )
        .unwrap();
        for bytes in [photo_jpeg(), gray, painting] {
            let lenient = image::load_from_memory(&bytes).unwrap().into_rgb8();
            let RgbImage::Srgb8(strict) = decode_image(&file(bytes), &Limits::default()).unwrap()
            else {
                panic!("expected 8-bit")
            };
            assert_eq!(
                strict.size(),
                (lenient.width() as usize, lenient.height() as usize)
            );
            assert!(
                strict
                    .data()
                    .iter()
                    .zip(lenient.pixels())
                    .all(|(a, b)| *a == b.0)
            );
        }
    }

    #[test]
    fn jpeg_over_the_allocation_limit_is_refused() {
        let limits = Limits {
            max_alloc_bytes: 1000,
            ..Limits::default()
        };
        let e = decode_image(&file(photo_jpeg()), &limits).unwrap_err();
        assert!(e.to_string().contains("over the allocation limit"), "{e}");
    }

    #[test]
    fn every_exif_orientation_is_applied_as_the_image_crate_does() {
        let src =
            image::RgbImage::from_fn(5, 3, |x, y| image::Rgb([x as u8 * 40, y as u8 * 90, 7]));
        for o in 1..=8u8 {
            let f = SourceFile {
                path: PathBuf::from("photo.png"),
                bytes: crate::testing::png_with_orientation(&src, o).into(),
            };
            let d = decode(&f, &Limits::default()).unwrap();
            let want = Orientation::from_exif(o).unwrap();
            assert_eq!(d.orientation, want, "orientation {o}");
            let mut expected = DynamicImage::ImageRgb8(src.clone());
            expected.apply_orientation(want);
            let expected = expected.into_rgb8();
            let RgbImage::Srgb8(got) = d.image else {
                panic!("8-bit RGB expected")
            };
            assert_eq!(
                got.size(),
                (expected.width() as usize, expected.height() as usize),
                "orientation {o}"
            );
            let px: Vec<[u8; 3]> = expected.pixels().map(|p| p.0).collect();
            assert_eq!(got.data(), &px[..], "orientation {o}");
        }
    }

    /// A minimal ICC profile whose only tag is `desc` of type `ty`.
    fn icc_with(ty: &[u8; 4], text: &str) -> Vec<u8> {
        let mut tag = ty.to_vec();
        tag.extend_from_slice(&[0; 4]);
        if ty == b"desc" {
            tag.extend_from_slice(&(text.len() as u32 + 1).to_be_bytes());
            tag.extend_from_slice(text.as_bytes());
            tag.push(0);
        } else {
            let utf16: Vec<u8> = text.encode_utf16().flat_map(u16::to_be_bytes).collect();
            for v in [1u32, 12] {
                tag.extend_from_slice(&v.to_be_bytes());
            }
            tag.extend_from_slice(b"enUS");
            tag.extend_from_slice(&(utf16.len() as u32).to_be_bytes());
            tag.extend_from_slice(&28u32.to_be_bytes());
            tag.extend_from_slice(&utf16);
        }
        let mut icc = vec![0u8; 128];
        icc.extend_from_slice(&1u32.to_be_bytes());
        icc.extend_from_slice(b"desc");
        icc.extend_from_slice(&144u32.to_be_bytes());
        icc.extend_from_slice(&(tag.len() as u32).to_be_bytes());
        icc.extend_from_slice(&tag);
        icc
    }

    #[test]
    fn icc_profile_descriptions_are_read_and_srgb_is_recognised() {
        let v2 = icc_with(b"desc", "Adobe RGB (1998)");
        assert_eq!(icc_description(&v2).as_deref(), Some("Adobe RGB (1998)"));
        let v4 = icc_with(b"mluc", "sRGB IEC61966-2.1");
        assert_eq!(icc_description(&v4).as_deref(), Some("sRGB IEC61966-2.1"));
        assert!(is_srgb("sRGB IEC61966-2.1") && !is_srgb("Adobe RGB (1998)"));
        assert!(is_srgb("IEC 61966-2-1 Default RGB colour space"));
        assert_eq!(icc_description(&v2[..140]), None);
        assert_eq!(icc_description(b"short"), None);
        // Carried by a PNG, it reaches the node's decode.
        use image::ImageEncoder;
        let img = image::RgbImage::from_pixel(3, 2, image::Rgb([200, 30, 30]));
        let mut out = Vec::new();
        let mut enc = image::codecs::png::PngEncoder::new(&mut out);
        enc.set_icc_profile(v2).unwrap();
        enc.write_image(img.as_raw(), 3, 2, image::ExtendedColorType::Rgb8)
            .unwrap();
        let d = decode(&file(out), &Limits::default()).unwrap();
        assert_eq!(d.profile.as_deref(), Some("Adobe RGB (1998)"));
    }

    #[test]
    fn transparency_is_measured_for_the_warning() {
        let img = image::RgbaImage::from_fn(4, 2, |x, _| {
            image::Rgba([9, 9, 9, if x == 0 { 0 } else { 255 }])
        });
        let mut out = Cursor::new(Vec::new());
        DynamicImage::ImageRgba8(img)
            .write_to(&mut out, ImageFormat::Png)
            .unwrap();
        let f = SourceFile {
            path: PathBuf::from("cutout.png"),
            bytes: out.into_inner().into(),
        };
        assert_eq!(decode(&f, &Limits::default()).unwrap().transparent, 0.25);
        let opaque = file(png_rgb8(3, 3));
        assert_eq!(
            decode(&opaque, &Limits::default()).unwrap().transparent,
            0.0
        );
    }

    #[test]
    fn other_formats_are_named_and_refused() {
        // Headers of formats this build does not decode.
        let cases: [(&[u8], &str); 3] = [
            (b"RIFF\x24\0\0\0WEBPVP8 ", "is a WebP image"),
            (b"BM\x46\0\0\0\0\0\0\0\x36\0\0\0", "is a BMP image"),
            (b"GIF89a\x04\0\x03\0\0\0\0", "is a GIF image"),
        ];
        for (bytes, needle) in cases {
            let f = SourceFile {
                path: PathBuf::from("scan.img"),
                bytes: bytes.to_vec().into(),
            };
            let e = decode_image(&f, &Limits::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{e}");
            assert!(e.contains("save it as PNG, JPEG or TIFF"), "{e}");
            assert!(e.contains("scan.img"), "{e}");
        }
    }

    #[test]
    fn garbage_is_an_error() {
        let e = decode_image(&file(b"hello".to_vec()), &Limits::default()).unwrap_err();
        assert!(e.to_string().contains("not a PNG, JPEG or TIFF"), "{e}");
    }

    #[test]
    fn pixel_limit_is_checked_before_decoding() {
        let limits = Limits {
            max_pixels: 100,
            ..Limits::default()
        };
        let e = decode_image(&file(png_rgb8(20, 20)), &limits).unwrap_err();
        assert!(e.to_string().contains("over the limit"), "{e}");
    }

    #[test]
    fn preview_scale_shrinks() {
        let img = decode_image(&file(png_rgb8(8, 4)), &Limits::default()).unwrap();
        assert_eq!(scale_rgb(img, 0.5).size(), (4, 2));
    }
}
