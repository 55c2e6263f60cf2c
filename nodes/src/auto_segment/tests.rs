//! Accuracy of `auto_segment` on synthetic rooms (`rilievo-synth`), with the
//! measures of [`crate::seg_metrics`]: boundary recall at 2 px and
//! under-segmentation error (Neubert & Protzel 2012), and its determinism.

use super::*;
use crate::node::{CancelToken, Limits};
use crate::seg_metrics::{boundary_recall, undersegmentation_error};

fn ctx_run<T>(f: impl FnOnce(&EvalCtx<'_>) -> T) -> T {
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    f(&ctx)
}

fn room(seed: u64, w: usize, h: usize) -> (RgbImage, Raster<u32>) {
    let p = rilievo_synth::room(seed, w, h);
    let rgb: Vec<[u8; 3]> = p.rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    (
        RgbImage::Srgb8(Raster::from_vec(w, h, rgb).unwrap()),
        Raster::from_vec(w, h, p.labels).unwrap(),
    )
}

#[test]
fn flat_colours_give_one_region_each() {
    let img = RgbImage::Srgb8(Raster::from_fn(40, 30, |x, y| {
        if x < 20 {
            [200, 30, 30]
        } else if y < 15 {
            [30, 200, 30]
        } else {
            [30, 30, 200]
        }
    }));
    let l = ctx_run(|c| auto_segment(&img, &AutoSegmentParams::default(), c)).unwrap();
    assert_eq!(l.segments.len(), 3);
    assert_eq!(*l.raster.at(0, 0), 1);
    assert_eq!(l.find("region_3").map(|s| s.label), Some(3));
    assert_eq!(*l.raster.at(39, 29), 3);
}

/// Boundary recall ≥ 0.9 at 2 px and under-segmentation error ≤ 0.1 on every
/// one of 12 random synthetic rooms (floor, walls, back wall, ceiling and
/// shaded objects, with floor tiles and wall texture).
#[test]
fn synthetic_rooms_meet_recall_and_undersegmentation_targets() {
    let (w, h) = (360, 240);
    let mut report = String::new();
    let (mut sum_br, mut sum_ue) = (0.0, 0.0);
    let seeds = 1..=12u64;
    let n = seeds.clone().count() as f64;
    let mut fails = Vec::new();
    for seed in seeds {
        let (img, truth) = room(seed, w, h);
        let l = ctx_run(|c| auto_segment(&img, &AutoSegmentParams::default(), c)).unwrap();
        let br = boundary_recall(&l.raster, &truth, 2.0);
        let ue = undersegmentation_error(&l.raster, &truth);
        let truth_n = {
            let mut v: Vec<u32> = truth.data().to_vec();
            v.sort_unstable();
            v.dedup();
            v.len()
        };
        report += &format!(
            "seed {seed}: recall {br:.3}, UE {ue:.4}, {} regions for {truth_n} segments\n",
            l.segments.len()
        );
        sum_br += br;
        sum_ue += ue;
        if br < 0.9 || ue > 0.1 {
            fails.push(seed);
        }
        // Not a trivial over-segmentation either.
        assert!(l.segments.len() <= 5 * truth_n, "{report}");
    }
    eprintln!(
        "{report}mean recall {:.3}, mean UE {:.4}",
        sum_br / n,
        sum_ue / n
    );
    assert!(
        fails.is_empty(),
        "scenes {fails:?} miss a target:\n{report}"
    );
}

#[test]
fn result_is_identical_for_one_and_two_threads() {
    let (img, _) = room(7, 200, 150);
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| ctx_run(|c| auto_segment(&img, &AutoSegmentParams::default(), c)))
            .unwrap()
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn a_preview_segments_like_the_full_image() {
    // The same scene at two resolutions gives a similar number of regions.
    let (a, _) = room(5, 480, 320);
    let (b, _) = room(5, 240, 160);
    let p = AutoSegmentParams::default();
    let na = ctx_run(|c| auto_segment(&a, &p, c)).unwrap().segments.len();
    let nb = ctx_run(|c| auto_segment(&b, &p, c)).unwrap().segments.len();
    let ratio = na.max(nb) as f64 / na.min(nb) as f64;
    assert!(ratio < 1.6, "{na} regions at full size, {nb} at half size");
}

#[test]
fn cancellation_is_honoured() {
    let (img, _) = room(2, 64, 48);
    let cancel = CancelToken::new();
    cancel.cancel();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    assert_eq!(
        auto_segment(&img, &AutoSegmentParams::default(), &ctx),
        Err(NodeError::Cancelled)
    );
}
