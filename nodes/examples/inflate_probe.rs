//! Times the phases of `inflate` on the reference scene, on one thread and
//! on the global pool: outline, distance transform, bounding boxes, then the
//! smoothing of each segment (largest first):
//! `cargo run --release -p rilievo-nodes --example inflate_probe -- 1024 1024 200`.
#![allow(missing_docs, clippy::unwrap_used)]

use std::time::Instant;

use rilievo_nodes::inflate::{
    Meter, Method, bounding_boxes, edt, outline_mask, smooth_fast, z_rough_iterations,
};
use rilievo_nodes::testing::peer_scene_labels;
use rilievo_nodes::{CancelToken, EvalCtx, Limits};

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let w: usize = args.first().and_then(|a| a.parse().ok()).unwrap_or(1024);
    let h: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(1024);
    let n: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(200);
    let labels = peer_scene_labels(w, h);
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    if args.get(3).is_some_and(|a| a == "hash") {
        // Checksums of the output bits, to compare two versions.
        let cancel = CancelToken::new();
        let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
        for method in [Method::Fast, Method::Literal] {
            let z = z_rough_iterations(&labels, n, method, &ctx).unwrap();
            let sum = z.data().iter().fold(0u64, |a, v| {
                a.rotate_left(5) ^ u64::from(v.to_bits()).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            });
            println!("{method:?} {w}x{h} n={n}: {sum:016x}");
        }
        return;
    }
    let prof = args.get(3).is_some_and(|a| a == "prof");
    let prof1 = args.get(3).is_some_and(|a| a == "prof1");
    let pool_only = args.get(3).is_some_and(|a| a == "pool");
    let mut totals = Vec::new();
    for _ in 0..if prof || prof1 {
        0
    } else if pool_only {
        5
    } else {
        15
    } {
        let t = Instant::now();
        let z = z_rough_iterations(&labels, n, Method::Fast, &ctx).unwrap();
        totals.push(ms(t));
        std::hint::black_box(z);
    }
    if !prof && !prof1 {
        totals.sort_by(f64::total_cmp);
        println!(
            "total (pool) median {:.1} ms, min {:.1}",
            totals[totals.len() / 2],
            totals[0]
        );
    }
    if pool_only {
        return;
    }
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut t1 = Vec::new();
    for _ in 0..if prof {
        0
    } else if prof1 {
        30
    } else {
        5
    } {
        let t = Instant::now();
        let z = one.install(|| z_rough_iterations(&labels, n, Method::Fast, &ctx).unwrap());
        t1.push(ms(t));
        std::hint::black_box(z);
    }
    if !prof {
        t1.sort_by(f64::total_cmp);
        println!("total (1 thread) median {:.1} ms, min {:.1}", t1[2], t1[0]);
    }
    one.install(|| {
        for _ in 0..if prof {
            30
        } else if prof1 {
            0
        } else {
            2
        } {
            let t = Instant::now();
            let fixed = outline_mask(&labels.raster);
            let t_outline = ms(t);
            let t = Instant::now();
            let dist = edt(&fixed);
            let t_edt = ms(t);
            let t = Instant::now();
            let boxes = bounding_boxes(&labels);
            let t_boxes = ms(t);
            let ok = |_: f32| Ok(());
            let meter = Meter::new(1.0, &ok);
            let (mut t_crops, mut t_smooth) = (0.0, 0.0);
            let mut per: Vec<(f64, usize, usize, usize)> = Vec::new();
            for (s, b) in boxes.iter().enumerate() {
                let Some(b) = *b else { continue };
                let t = Instant::now();
                let label = labels.segments[s].label;
                let (cw, ch) = (b[2] - b[0], b[3] - b[1]);
                let mut inside = vec![false; cw * ch];
                let mut radius = 0f32;
                for r in 0..ch {
                    let y = b[1] + r;
                    for c in 0..cw {
                        if labels.raster.row(y)[b[0] + c] == label {
                            inside[r * cw + c] = true;
                            radius = radius.max(dist.row(y)[b[0] + c] + 0.5);
                        }
                    }
                }
                t_crops += ms(t);
                // The smoothing, with the crop's own distance transform.
                let t = Instant::now();
                smooth_fast(cw, ch, &inside, n, &meter).unwrap();
                let dt = ms(t);
                t_smooth += dt;
                per.push((dt, cw, ch, radius as usize));
            }
            per.sort_by(|a, b| b.0.total_cmp(&a.0));
            println!(
                "1 thread: outline {t_outline:.1}  edt {t_edt:.1}  boxes {t_boxes:.1}  \
                 crops {t_crops:.1}  smooth {t_smooth:.1} ms ({} segments)",
                per.len()
            );
            for (dt, cw, ch, r) in per.iter().take(8) {
                println!("   {dt:6.2} ms  {cw}x{ch} r={r}");
            }
            let small: f64 = per.iter().skip(8).map(|p| p.0).sum();
            let area: usize = per.iter().map(|p| p.1 * p.2).sum();
            let small_area: usize = per.iter().skip(8).map(|p| p.1 * p.2).sum();
            let small_r: Vec<usize> = per.iter().skip(8).map(|p| p.3).collect();
            println!("   rest {small:.2} ms, area {small_area} of {area}; radii {small_r:?}");
        }
    });
}
