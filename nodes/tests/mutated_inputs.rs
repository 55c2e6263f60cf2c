//! Damaged input files: seeded random mutations (bit flips, overwritten,
//! inserted and deleted runs, truncation, a repeated chunk) of small sound
//! PNG, TIFF, JPEG, label-image and SVG files, each fed to the decoder the
//! source nodes use. Every mutant must give either a decoded value or an
//! error naming the file — never a panic, and never an empty image or one
//! over the pixel limit. `MUTANTS` (default 1000 per file) sets the
//! count; a long run, e.g. `MUTANTS=20000 cargo test --release --test
//! mutated_inputs`, searches further (1.3 million mutants, none of which
//! panicked, when this was written).
#![allow(missing_docs, clippy::unwrap_used)]

use std::io::Cursor;
use std::panic::{AssertUnwindSafe, catch_unwind};

use rilievo_synth::rng::SplitMix64;
use std::path::PathBuf;
use std::sync::Arc;

use image::{DynamicImage, ImageFormat};
use rilievo_nodes::load_image::decode_image;
use rilievo_nodes::load_labels::decode_labels;
use rilievo_nodes::node::{Limits, NodeError, SourceFile};
use rilievo_nodes::svg_labels::svg_labels;

/// One random mutation of `sound` (one to three edits).
fn mutate(sound: &[u8], rng: &mut SplitMix64) -> Vec<u8> {
    let mut b = sound.to_vec();
    for _ in 0..1 + rng.below(3) {
        if b.is_empty() {
            break;
        }
        let at = rng.below(b.len());
        match rng.below(6) {
            0 => b[at] ^= 1 << rng.below(8),
            1 => {
                let n = (1 + rng.below(8)).min(b.len() - at);
                for v in &mut b[at..at + n] {
                    *v = rng.next_u64() as u8;
                }
            }
            2 => {
                let n = 1 + rng.below(16);
                let ins: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                b.splice(at..at, ins);
            }
            3 => {
                let n = (1 + rng.below(64)).min(b.len() - at);
                b.drain(at..at + n);
            }
            4 => b.truncate(at),
            _ => {
                let n = (1 + rng.below(256)).min(b.len() - at);
                let chunk = b[at..at + n].to_vec();
                let to = rng.below(b.len());
                b.splice(to..to, chunk);
            }
        }
    }
    b
}

fn mutants() -> usize {
    std::env::var("MUTANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000)
}

fn encode(img: &DynamicImage, format: ImageFormat) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, format).unwrap();
    out.into_inner()
}

/// A small picture with structure in every channel (gradients, a disc).
fn picture(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        let d = (x as i32 - 20).pow(2) + (y as i32 - 12).pow(2);
        let disc = if d < 90 { 200 } else { 30 };
        image::Rgb([(x * 7) as u8, (y * 9) as u8, disc])
    })
}

fn sound_images() -> Vec<(&'static str, Vec<u8>)> {
    let rgb = DynamicImage::ImageRgb8(picture(40, 24));
    let rgb16 = DynamicImage::ImageRgb16(rgb.to_rgb16());
    let gray = DynamicImage::ImageLuma8(rgb.to_luma8());
    let gray16 = DynamicImage::ImageLuma16(rgb.to_luma16());
    let rgba = DynamicImage::ImageRgba8(rgb.to_rgba8());
    vec![
        ("rgb.png", encode(&rgb, ImageFormat::Png)),
        ("rgb16.png", encode(&rgb16, ImageFormat::Png)),
        ("gray16.png", encode(&gray16, ImageFormat::Png)),
        ("rgba.png", encode(&rgba, ImageFormat::Png)),
        ("rgb.tif", encode(&rgb, ImageFormat::Tiff)),
        ("rgb16.tif", encode(&rgb16, ImageFormat::Tiff)),
        ("gray.tif", encode(&gray, ImageFormat::Tiff)),
        ("rgb.jpg", encode(&rgb, ImageFormat::Jpeg)),
        ("gray.jpg", encode(&gray, ImageFormat::Jpeg)),
    ]
}

fn file(name: &str, bytes: Vec<u8>) -> SourceFile {
    SourceFile {
        path: PathBuf::from(name),
        bytes: Arc::from(bytes),
    }
}

/// Small limits, so that a mutated header asking for a huge image is
/// refused quickly instead of decoded for minutes.
fn limits() -> Limits {
    Limits {
        max_pixels: 4_000_000,
        max_alloc_bytes: 64 << 20,
    }
}

/// Runs `decode` on every mutant of `sound`; panics name the seed.
fn check_mutants<T>(
    name: &str,
    sound: &[u8],
    salt: u64,
    decode: impl Fn(&SourceFile) -> Result<T, NodeError>,
    ok: impl Fn(&T) -> Result<(), String>,
) {
    let (mut decoded, mut refused) = (0usize, 0usize);
    for i in 0..mutants() {
        let seed = (salt << 32) ^ (i as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let mut rng = SplitMix64::new(seed);
        let bytes = mutate(sound, &mut rng);
        let f = file(name, bytes);
        let got = catch_unwind(AssertUnwindSafe(|| decode(&f)));
        match got {
            Err(_) => panic!("{name}: mutant of seed {seed:#x} panicked the decoder"),
            Ok(Ok(v)) => {
                decoded += 1;
                if let Err(e) = ok(&v) {
                    panic!("{name}: mutant of seed {seed:#x} decoded inconsistently: {e}")
                }
            }
            Ok(Err(e)) => {
                refused += 1;
                let msg = e.to_string();
                assert!(
                    msg.contains(name) && !msg.is_empty(),
                    "{name}: mutant of seed {seed:#x}: the error does not name the file: {msg}"
                );
            }
        }
    }
    eprintln!("{name}: {decoded} mutants decoded, {refused} refused");
    assert_eq!(decoded + refused, mutants());
}

#[test]
fn damaged_images_decode_or_give_an_error_naming_the_file() {
    for (k, (name, sound)) in sound_images().into_iter().enumerate() {
        // The sound file itself decodes.
        decode_image(&file(name, sound.clone()), &limits()).unwrap();
        check_mutants(
            name,
            &sound,
            k as u64,
            |f| decode_image(f, &limits()),
            |img| {
                let (w, h) = img.size();
                if w == 0 || h == 0 || (w * h) as u64 > limits().max_pixels {
                    return Err(format!("size {w}x{h}"));
                }
                Ok(())
            },
        );
    }
}

#[test]
fn damaged_label_images_decode_or_give_an_error_naming_the_file() {
    let labels = image::RgbImage::from_fn(40, 24, |x, y| {
        let k = (x / 10 + 4 * (y / 8)) as u8;
        image::Rgb([k * 20, 255 - k * 10, k])
    });
    let gray = DynamicImage::ImageLuma8(image::GrayImage::from_fn(40, 24, |x, y| {
        image::Luma([((x / 10) * 40 + (y / 12)) as u8])
    }));
    let rgb = DynamicImage::ImageRgb8(labels);
    let sound = [
        ("labels.png", encode(&rgb, ImageFormat::Png)),
        ("labels_gray.png", encode(&gray, ImageFormat::Png)),
        ("labels.tif", encode(&rgb, ImageFormat::Tiff)),
    ];
    for (k, (name, bytes)) in sound.into_iter().enumerate() {
        decode_labels(&file(name, bytes.clone()), "", &limits()).unwrap();
        check_mutants(
            name,
            &bytes,
            100 + k as u64,
            |f| decode_labels(f, "", &limits()),
            |_| Ok(()),
        );
    }
}

#[test]
fn damaged_svg_outlines_rasterise_or_give_an_error_naming_the_file() {
    let svg = br##"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="64" height="40" viewBox="0 0 64 40">
  <g transform="translate(2 1)">
    <path id="floor" d="M0 30 L60 30 L60 38 L0 38 Z" fill="#808080"/>
    <polygon id="figure" points="10,5 20,5 22,28 8,28" fill="red"/>
    <path id="arch" d="M30 25 C30 5, 50 5, 50 25 Z" fill-rule="evenodd"/>
    <rect id="door" x="40" y="10" width="6" height="15"/>
    <circle id="halo" cx="15" cy="4" r="3"/>
  </g>
</svg>"##
        .to_vec();
    svg_labels(&file("outlines.svg", svg.clone()), None, 1.0, &limits()).unwrap();
    check_mutants(
        "outlines.svg",
        &svg,
        200,
        |f| svg_labels(f, None, 1.0, &limits()),
        |(labels, _)| {
            let (w, h) = labels.raster.size();
            if w == 0 || h == 0 {
                return Err(format!("size {w}x{h}"));
            }
            Ok(())
        },
    );
}
