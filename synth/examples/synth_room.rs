//! Writes a synthetic room and its ground truth as PNGs, and times a render.
//!
//! `cargo run --release -p rilievo-synth --example synth_room -- SEED WIDTH HEIGHT OUT_DIR`

use std::path::PathBuf;
use std::time::Instant;

use rilievo_synth::{
    Layers, RoomConfig, RoomScene, write_png_height16, write_png_labels, write_png_rgb8,
};

fn main() -> std::io::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: &str| args.get(i).cloned().unwrap_or_else(|| d.to_string());
    let seed: u64 = arg(1, "1").parse().unwrap_or(1);
    let w: usize = arg(2, "1200").parse().unwrap_or(1200);
    let h: usize = arg(3, "800").parse().unwrap_or(800);
    let out = PathBuf::from(arg(4, "synth-out"));
    std::fs::create_dir_all(&out)?;

    let scene = RoomScene::generate(&RoomConfig::new(seed), w, h);
    let t = Instant::now();
    let img = scene.render_layers(Layers::IMAGE);
    let t_img = t.elapsed();
    let t = Instant::now();
    let p = scene.render();
    let t_all = t.elapsed();
    println!("{w}x{h}: image+labels {t_img:.2?}, all layers {t_all:.2?}");
    assert_eq!(img.rgb, p.rgb);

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
