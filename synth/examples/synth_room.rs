//! Writes a synthetic room and its ground truth as PNGs, and times a render.
//!
//! `cargo run --release -p rilievo-synth --example synth_room -- SEED WIDTH HEIGHT OUT_DIR`

use std::path::PathBuf;
use std::time::Instant;

use rilievo_synth::{
    Layers, RoomConfig, RoomScene, write_png_height16, write_png_labels, write_png_rgb8,
};

/// CPU seconds used by this process so far (user + system), from /proc.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields 14 and 15 of the file (utime, stime, in 1/100 s) are 11 and 12 after the name.
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn main() -> std::io::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: &str| args.get(i).cloned().unwrap_or_else(|| d.to_string());
    let seed: u64 = arg(1, "1").parse().unwrap_or(1);
    let w: usize = arg(2, "1200").parse().unwrap_or(1200);
    let h: usize = arg(3, "800").parse().unwrap_or(800);
    let out = PathBuf::from(arg(4, "synth-out"));
    std::fs::create_dir_all(&out)?;

    let scene = RoomScene::generate(&RoomConfig::new(seed), w, h);
    let (t, c) = (Instant::now(), cpu_seconds());
    let img = scene.render_layers(Layers::IMAGE);
    let (t_img, c_img) = (t.elapsed(), cpu_seconds() - c);
    drop(img);
    let (t, c) = (Instant::now(), cpu_seconds());
    let p = scene.render();
    let (t_all, c_all) = (t.elapsed(), cpu_seconds() - c);
    println!(
        "{w}x{h}: image+labels {t_img:.2?} wall / {c_img:.2} s CPU, all layers {t_all:.2?} wall / {c_all:.2} s CPU"
    );
    if args.get(5).is_some_and(|a| a == "nowrite") {
        return Ok(());
    }

    write_png_rgb8(out.join("image.png"), w, h, &p.rgb)?;
    write_png_labels(out.join("labels.png"), w, h, &p.labels)?;
    write_png_height16(out.join("relief.png"), w, h, &p.relief)?;
    write_png_height16(out.join("flat.png"), w, h, &p.flat)?;
    write_png_height16(out.join("shading.png"), w, h, &p.shading)?;
    let normals: Vec<u8> = p
        .normals
        .iter()
        .flat_map(|n| n.map(|c| ((c * 0.5 + 0.5) * 255.0).round() as u8))
        .collect();
    write_png_rgb8(out.join("normals.png"), w, h, &normals)?;
    let bust = rilievo_synth::bust(300, 400, p.scene.light, p.scene.ambient);
    write_png_rgb8(out.join("bust.png"), 300, 400, &bust.rgb)?;
    let field = rilievo_synth::relief_field(w, h, seed);
    write_png_height16(out.join("relief_field.png"), w, h, &field)?;
    let vp = p.vanishing_point();
    println!(
        "V = ({:.1}, {:.1}), f = {:.1} px, light {:?}, ambient {:.3}",
        vp[0], vp[1], p.scene.camera.focal_px, p.scene.light, p.scene.ambient
    );
    for s in &p.segments {
        println!(
            "  {:>3} {:<12} {:<17} {:>9} px  contact {:?}",
            s.label,
            s.name,
            s.kind.plane_class(),
            s.pixel_count,
            s.contact
        );
    }
    Ok(())
}
