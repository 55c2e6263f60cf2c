//! Snaps the outlines of an SVG segmentation onto a painting's edges and
//! writes the snapped SVG, optionally with a false-colour picture of the
//! result over the painting (how `graphs/tabitha_segments.svg` and
//! `docs/tabitha_segments.jpg` were made).
//!
//! `cargo run --release -p rilievo-nodes --example snap_svg -- COARSE.svg PAINTING OUT.svg
//! [--overlay OUT.png|OUT.jpg] [--overlay-scale 0.5] [--corridor-frac 0.005] [--snap-radius-frac 0.003]
//! [--frozen a,b,c] [--no-snap]`

use std::collections::BTreeSet;
use std::path::PathBuf;

use rilievo_nodes::lab_lightness::lab_lightness;
use rilievo_nodes::load_image::decode_image;
use rilievo_nodes::snap_outline::{SnapParams, snap_svg};
use rilievo_nodes::svg_labels::{parse_svg, rasterize_doc};
use rilievo_nodes::value::RgbImage;
use rilievo_nodes::{CancelToken, EvalCtx, Limits, SourceFile};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let pos: Vec<&String> = args
        .iter()
        .enumerate()
        .filter(|(i, a)| !a.starts_with("--") && (*i == 0 || !args[i - 1].starts_with("--")))
        .map(|(_, a)| a)
        .collect();
    let [coarse, painting, out] = pos[..] else {
        return Err("usage: snap_svg COARSE.svg PAINTING OUT.svg [--overlay OUT.png]".into());
    };
    let num = |name: &str, d: f64| flag(name).and_then(|v| v.parse().ok()).unwrap_or(d);
    let text = std::fs::read_to_string(coarse)?;
    let file = SourceFile {
        path: PathBuf::from(painting),
        bytes: std::fs::read(painting)?.into(),
    };
    let img = decode_image(&file, &Limits::default())?;
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    let gray = lab_lightness(&img, &ctx)?;
    let (w, h) = gray.size();
    let diag = ((w * w + h * h) as f64).sqrt();
    let p = SnapParams {
        corridor_px: num("--corridor-frac", 0.005) * diag,
        snap_radius_px: num("--snap-radius-frac", 0.003) * diag,
        sigma_px: 1.0,
    };
    let frozen: BTreeSet<String> = flag("--frozen")
        .unwrap_or_default()
        .split(',')
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect();
    if args.iter().any(|a| a == "--no-snap") {
        // Only the picture of the input, for comparison.
        if let Some(png) = flag("--overlay") {
            overlay(&text, &img, num("--overlay-scale", 0.5), &png)?;
        }
        return Ok(());
    }
    let t = std::time::Instant::now();
    let (snapped, report) = snap_svg(&text, &gray, &frozen, &p, 0.5, &ctx)?;
    eprintln!(
        "snapped {} polygons in {:.2?}: {} edges snapped, {} kept straight; unchanged: {:?}",
        report.polygons,
        t.elapsed(),
        report.edges_snapped,
        report.edges_kept,
        report.unchanged
    );
    std::fs::write(out, &snapped)?;
    if let Some(png) = flag("--overlay") {
        let s = num("--overlay-scale", 0.5);
        overlay(&snapped, &img, s, &png)?;
    }
    Ok(())
}

/// False colours at 50 % over the painting, outlines dark, at `scale`.
fn overlay(
    svg: &str,
    img: &RgbImage,
    scale: f64,
    png: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let RgbImage::Srgb8(r) = img else {
        return Err("expects an 8-bit painting".into());
    };
    let doc = parse_svg(svg.as_bytes())?;
    let (w, h) = r.size();
    let (ow, oh) = (
        (w as f64 * scale).round() as usize,
        (h as f64 * scale).round() as usize,
    );
    let (labels, _) = rasterize_doc(
        &doc,
        (ow, oh),
        (ow as f64 / doc.size.0, oh as f64 / doc.size.1),
    );
    let colour = |l: u32| {
        // Evenly spread hues (golden angle), fixed saturation and value.
        let hue = (f64::from(l) * 137.508).rem_euclid(360.0) / 60.0;
        let x = 1.0 - (hue % 2.0 - 1.0).abs();
        let (r, g, b) = match hue as u32 {
            0 => (1.0, x, 0.0),
            1 => (x, 1.0, 0.0),
            2 => (0.0, 1.0, x),
            3 => (0.0, x, 1.0),
            4 => (x, 0.0, 1.0),
            _ => (1.0, 0.0, x),
        };
        [r, g, b].map(|c: f64| (40.0 + 200.0 * c) as u8)
    };
    let mut out = image::RgbImage::new(ow as u32, oh as u32);
    for y in 0..oh {
        for x in 0..ow {
            let sx = ((x as f64 + 0.5) / scale) as usize;
            let sy = ((y as f64 + 0.5) / scale) as usize;
            let o = r.at(sx.min(w - 1), sy.min(h - 1));
            let l = *labels.raster.at(x, y);
            let edge = (x + 1 < ow && *labels.raster.at(x + 1, y) != l)
                || (y + 1 < oh && *labels.raster.at(x, y + 1) != l);
            let c = colour(l);
            let px = if edge {
                [20, 20, 20]
            } else {
                [0, 1, 2].map(|i| ((u16::from(c[i]) * 11 + u16::from(o[i]) * 9) / 20) as u8)
            };
            out.put_pixel(x as u32, y as u32, image::Rgb(px));
        }
    }
    if png.ends_with(".jpg") || png.ends_with(".jpeg") {
        // A photograph underneath: JPEG keeps the picture small for the docs.
        let mut f = std::io::BufWriter::new(std::fs::File::create(png)?);
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut f, 88).encode_image(&out)?;
    } else {
        out.save(png)?;
    }
    Ok(())
}
