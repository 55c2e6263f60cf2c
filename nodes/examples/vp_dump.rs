//! Prints the automatic vanishing point of each image given on the command
//! line (its error against the hand-fitted references of
//! `scripts/vp_reference/` when the file name is known, its confidence,
//! support and spread); the word `rooms` runs 20 synthetic rooms instead.
//! Writes the detected segments to `/tmp/vp/segs/<name>.csv` for plotting.
//!
//! `cargo run --release -p rilievo-nodes --example vp_dump -- rooms nodes/tests/data/paintings/*.jpg`
#![allow(missing_docs, clippy::unwrap_used)]
use rilievo_nodes::lab_lightness::lab_lightness;
use rilievo_nodes::load_image::decode_image;
use rilievo_nodes::node::SourceFile;
use rilievo_nodes::raster::Raster;
use rilievo_nodes::value::RgbImage;
use rilievo_nodes::vanishing_point::lines::detect_segments;
use rilievo_nodes::vanishing_point::{VpSettings, auto_vanishing_point, box_reduce, work_factor};
use rilievo_nodes::{CancelToken, EvalCtx, Limits};
use rilievo_synth::{RoomConfig, RoomScene};

fn run(name: &str, g: &Raster<f32>, truth: Option<[f64; 2]>) {
    let diag = (g.width() as f64).hypot(g.height() as f64);
    let factor = work_factor(diag);
    let work = box_reduce(g, factor);
    let segs = detect_segments(&work, 0.015 * diag / factor as f64);
    let mut s = format!(
        "# {} {} {}\n",
        g.width(),
        g.height(),
        truth.map_or(String::new(), |t| format!("{} {}", t[0], t[1]))
    );
    for g in &segs {
        let g = g.scaled(factor as f64);
        s += &format!("{},{},{},{},{}\n", g.a[0], g.a[1], g.b[0], g.b[1], g.width);
    }
    std::fs::write(format!("/tmp/vp/segs/{name}.csv"), s).unwrap();
    let st = VpSettings {
        min_length: 0.015 * diag,
        inlier_deg: 1.5,
        exclude_deg: 4.0,
        pixel: 1.0,
    };
    let t = std::time::Instant::now();
    match auto_vanishing_point(g, None, &st) {
        Ok(a) => {
            let e = &a.estimate;
            let err = truth.map_or(f64::NAN, |t| (e.point[0] - t[0]).hypot(e.point[1] - t[1]));
            println!(
                "{name:28.28} V ({:7.1}, {:7.1}) err {err:6.1} px {:5.2} % conf {:.3} sup {:.3} spr {:.2} inl {}/{} rms {:.2} [{:?}]",
                e.point[0],
                e.point[1],
                100.0 * err / diag,
                e.confidence,
                e.support,
                e.spread,
                e.inliers,
                e.usable,
                e.rms_deg,
                t.elapsed()
            )
        }
        Err(e) => println!("{name}: {e}"),
    }
}

const REFS: &[(&str, [f64; 2])] = &[
    ("perugino_delivery_of_the_keys", [400.6, 165.3]),
    ("perugino_delivery_of_the_keys_vp_lines", [400.6, 165.3]),
    ("raphael_school_of_athens", [1318.8, 1026.7]),
    ("leonardo_last_supper", [995.9, 587.4]),
    ("st_jerome_in_study_interior", [781.4, 513.3]),
    ("oude_kerk_amsterdam_interior", [771.4, 1129.7]),
    ("fra_angelico_annunciation_san_marco", [965.3, 373.8]),
    ("masolino_healing_cripple_raising_tabitha", [1176.7, 423.3]),
    ("masolino_tabitha", [1176.7, 423.3]),
    (
        "raphael_school_of_athens_1200",
        [1318.8 * 0.46875, 1026.7 * 0.46875],
    ),
    (
        "oude_kerk_amsterdam_interior_1200",
        [771.4 * 0.6, 1129.7 * 0.6],
    ),
];

fn main() {
    std::fs::create_dir_all("/tmp/vp/segs").unwrap();
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    for path in std::env::args().skip(1) {
        if path == "rooms" {
            for seed in 0..20u64 {
                let mut cfg = RoomConfig::new(1000 + seed);
                let fx = 0.25 + 0.5 * ((seed * 7) % 20) as f64 / 19.0;
                let fy = 0.25 + 0.5 * ((seed * 11) % 20) as f64 / 19.0;
                cfg.vanishing_point = Some([fx, fy]);
                cfg.object_count = Some(1 + (seed as usize % 6));
                let (w, h) = (960, 640);
                let p = RoomScene::generate(&cfg, w, h).render();
                let rgb = RgbImage::Srgb8(Raster::from_fn(w, h, |x, y| {
                    let i = 3 * (y * w + x);
                    [p.rgb[i], p.rgb[i + 1], p.rgb[i + 2]]
                }));
                let g = lab_lightness(&rgb, &ctx).unwrap();
                run(&format!("room{seed:02}"), &g, Some(p.vanishing_point()));
            }
            continue;
        }
        let bytes = std::fs::read(&path).unwrap();
        let file = SourceFile {
            path: path.clone().into(),
            bytes: bytes.into(),
        };
        let img = decode_image(&file, &Limits::default()).unwrap();
        let g = lab_lightness(&img, &ctx).unwrap();
        let name = std::path::Path::new(&path)
            .file_stem()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let truth = REFS.iter().find(|(n, _)| *n == name).map(|(_, v)| *v);
        run(&name, &g, truth);
    }
}
