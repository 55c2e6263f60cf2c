use super::*;
use crate::node::{CancelToken, Limits};

fn ctx_run<T>(f: impl FnOnce(&EvalCtx<'_>) -> T) -> T {
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    f(&ctx)
}

fn no_progress(_: f32) -> Result<(), NodeError> {
    Ok(())
}

fn edt_brute(src: &Raster<bool>) -> Raster<f32> {
    let (w, h) = src.size();
    let pts: Vec<(f64, f64)> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| *src.at(x, y))
        .map(|(x, y)| (x as f64, y as f64))
        .collect();
    Raster::from_fn(w, h, |x, y| {
        pts.iter()
            .map(|&(px, py)| ((px - x as f64).powi(2) + (py - y as f64).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min) as f32
    })
}

#[test]
fn edt_is_exact_on_random_masks() {
    let mut s = 1u32;
    for (w, h, density) in [
        (37, 23, 0.02),
        (300, 5, 0.01),
        (5, 290, 0.05),
        (64, 64, 0.001),
    ] {
        let src = Raster::from_fn(w, h, |_, _| {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            f64::from(s >> 8) / f64::from(1u32 << 24) < density
        });
        let src = if src.data().iter().any(|&b| b) {
            src
        } else {
            Raster::from_fn(w, h, |x, y| x == 3 && y == 2)
        };
        let (fast, slow) = (edt(&src), edt_brute(&src));
        for (a, b) in fast.data().iter().zip(slow.data()) {
            assert!((a - b).abs() < 1e-4, "{w}x{h}: {a} vs {b}");
        }
    }
    assert!(
        edt(&Raster::filled(4, 3, false))
            .data()
            .iter()
            .all(|&d| d == 0.0)
    );
}

#[test]
fn outline_marks_both_sides_the_border_and_unlabelled_pixels() {
    #[rustfmt::skip]
    let lab = Raster::from_vec(6, 5, vec![
        1, 1, 1, 1, 1, 1,
        1, 1, 1, 1, 2, 2,
        1, 1, 1, 1, 2, 2,
        1, 1, 1, 0, 2, 2,
        1, 1, 1, 1, 2, 2,
    ]).unwrap();
    let o = outline_mask(&lab);
    #[rustfmt::skip]
    let want = [
        1, 1, 1, 1, 1, 1,
        1, 0, 0, 1, 1, 1,
        1, 0, 0, 1, 1, 1,
        1, 0, 1, 1, 1, 1,
        1, 1, 1, 1, 1, 1,
    ];
    let got: Vec<u8> = o.data().iter().map(|&b| u8::from(b)).collect();
    assert_eq!(got, want);
}

/// A disk of radius `r` (pixel centres inside) centred in a `n × n` image,
/// surrounded by another segment.
fn disk(n: usize, cx: f64, cy: f64, r: f64) -> Labels {
    Labels::from_raster(Raster::from_fn(n, n, |x, y| {
        let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
        if dx * dx + dy * dy < r * r { 1 } else { 0 }
    }))
}

fn bilinear(z: &Raster<f32>, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (tx, ty) = (x - x0, y - y0);
    let at = |xx: f64, yy: f64| f64::from(*z.at(xx as usize, yy as usize));
    (1.0 - ty) * ((1.0 - tx) * at(x0, y0) + tx * at(x0 + 1.0, y0))
        + ty * ((1.0 - tx) * at(x0, y0 + 1.0) + tx * at(x0 + 1.0, y0 + 1.0))
}

#[test]
fn a_disk_inflates_rotationally_symmetric_and_peaks_at_the_centre() {
    let (n, r) = (201usize, 90.0);
    let c = n as f64 / 2.0;
    let labels = disk(n, c, c, r);
    for method in [Method::Fast, Method::Literal] {
        let z = ctx_run(|ctx| z_rough(&labels, 0.03, method, ctx)).unwrap();
        // Peak: value 1 within one pixel of the centre.
        let (imax, _) = z
            .data()
            .iter()
            .enumerate()
            .fold((0, f32::MIN), |a, (i, &v)| if v > a.1 { (i, v) } else { a });
        let (mx, my) = ((imax % n) as f64 + 0.5, (imax / n) as f64 + 0.5);
        assert!(
            (mx - c).hypot(my - c) <= 1.0,
            "{method:?}: peak at ({mx}, {my})"
        );
        // Symmetry: each pixel against the same point rotated, bilinearly sampled.
        let mut worst = 0f64;
        for angle in [17.0f64, 30.0, 45.0, 90.0, 133.0] {
            let (s, co) = angle.to_radians().sin_cos();
            for y in 0..n {
                for x in 0..n {
                    let (dx, dy) = (x as f64 + 0.5 - c, y as f64 + 0.5 - c);
                    if dx.hypot(dy) > r - 2.0 {
                        continue;
                    }
                    let (rx, ry) = (c + co * dx - s * dy - 0.5, c + s * dx + co * dy - 0.5);
                    let d = (f64::from(*z.at(x, y)) - bilinear(&z, rx, ry)).abs();
                    worst = worst.max(d);
                }
            }
        }
        assert!(
            worst < 0.01,
            "{method:?}: deviation from rotational symmetry {worst}"
        );
    }
}

/// A scene in continuous coordinates (units of the image height), rasterised
/// at any size: a disk, an ellipse, a bar touching the right border, an L
/// whose vertical arm is `arm` wide.
fn scene_with(w: usize, h: usize, arm: f64) -> Labels {
    let s = h as f64;
    Labels::from_raster(Raster::from_fn(w, h, |x, y| {
        let (u, v) = ((x as f64 + 0.5) / s, (y as f64 + 0.5) / s);
        if (u - 0.35).hypot(v - 0.4) < 0.25 {
            1
        } else if ((u - 0.95) / 0.3).hypot((v - 0.55) / 0.15) < 1.0 {
            2
        } else if u > 1.15 && (0.1..0.3).contains(&v) {
            3
        } else if (0.1..0.5).contains(&u) && (0.75..0.95).contains(&v)
            || (0.1..0.1 + arm).contains(&u) && (0.6..0.95).contains(&v)
        {
            4
        } else {
            5
        }
    }))
}

fn scene(w: usize, h: usize) -> Labels {
    scene_with(w, h, 0.2)
}

#[test]
fn preview_and_full_resolution_give_the_same_shape() {
    // Every feature at least 18 preview pixels across: within 2 %.
    preview_vs_full(0.2, 0.02);
    // An arm 14 preview pixels wide: its re-entrant corner is the worst case.
    preview_vs_full(0.12, 0.06);
}

fn preview_vs_full(arm: f64, tol: f64) {
    let (w, h) = (640, 480);
    let full_labels = scene_with(w, h, arm);
    let prev_labels = scene_with(w / 4, h / 4, arm);
    for method in [Method::Literal, Method::Fast] {
        let full = ctx_run(|ctx| z_rough(&full_labels, 0.02, method, ctx)).unwrap();
        let prev = ctx_run(|ctx| z_rough(&prev_labels, 0.02, method, ctx)).unwrap();
        let fixed = outline_mask(&prev_labels.raster);
        let (mut worst, mut sum, mut count) = (0f64, 0f64, 0usize);
        for y in 0..h / 4 {
            for x in 0..w / 4 {
                if *fixed.at(x, y) {
                    continue;
                }
                // The preview pixel's centre in full-resolution pixel coordinates.
                let (fx, fy) = (4.0 * x as f64 + 1.5, 4.0 * y as f64 + 1.5);
                let d = (bilinear(&full, fx, fy) - f64::from(*prev.at(x, y))).abs();
                worst = worst.max(d);
                sum += d;
                count += 1;
            }
        }
        let mean = sum / count as f64;
        eprintln!("arm {arm} {method:?}: preview vs full max {worst}, mean {mean}");
        assert!(
            worst < tol && mean < 0.003,
            "arm {arm} {method:?}: preview vs full max {worst}, mean {mean}"
        );
    }
}

/// The largest and the mean |fast − literal| after `n` passes.
fn fast_vs_literal(labels: &Labels, n: usize) -> (f64, f64) {
    let fast = ctx_run(|ctx| z_rough_iterations(labels, n, Method::Fast, ctx)).unwrap();
    let lit = ctx_run(|ctx| z_rough_iterations(labels, n, Method::Literal, ctx)).unwrap();
    let (mut worst, mut sum) = (0f64, 0f64);
    for (a, b) in fast.data().iter().zip(lit.data()) {
        let d = f64::from((a - b).abs());
        worst = worst.max(d);
        sum += d;
    }
    (worst, sum / fast.len() as f64)
}

#[test]
fn fast_matches_the_literal_iteration() {
    let cases = [
        ("scene", scene(320, 240), &[100usize, 600, 3000][..]),
        (
            "peer scene",
            crate::testing::peer_scene_labels(400, 300),
            &[200, 800, 2000],
        ),
        ("disk", disk(150, 75.0, 75.0, 60.0), &[60, 500, 4000]),
        // The benches' 1 MP case, and the default smoothing at 1/4 preview
        // of 20 MP: narrow floor tiles there coarsen to 8–12 px radii.
        (
            "peer scene 1 MP",
            crate::testing::peer_scene_labels(1024, 1024),
            &[200],
        ),
        (
            "peer scene 1368×912",
            crate::testing::peer_scene_labels(1368, 912),
            &[405],
        ),
    ];
    for (name, labels, ns) in cases {
        for &n in ns {
            let (worst, mean) = fast_vs_literal(&labels, n);
            eprintln!("{name} n={n}: max {worst:.4} mean {mean:.5}");
            assert!(
                worst <= 0.05 && mean <= 0.003,
                "{name} n={n}: max {worst}, mean {mean}"
            );
        }
    }
}

#[test]
fn tiny_thin_and_border_segments_give_finite_documented_results() {
    // 1: a single pixel; 2: a 2-px strip; 3: touches the border; 0: unlabelled.
    let labels = Labels::from_raster(Raster::from_fn(40, 30, |x, y| match (x, y) {
        (10, 10) => 1,
        (20..=21, 5..=25) => 2,
        (0..=5, _) => 0,
        _ => 3,
    }));
    for method in [Method::Fast, Method::Literal] {
        let z = ctx_run(|ctx| z_rough(&labels, 0.05, method, ctx)).unwrap();
        assert!(
            z.data()
                .iter()
                .all(|v| v.is_finite() && (0.0..=1.0).contains(v))
        );
        let at = |x, y| *z.at(x, y);
        assert_eq!(at(10, 10), 0.0, "a one-pixel segment collapses to 0");
        // A strip two pixels wide keeps a shape: highest in the middle of its length.
        assert_eq!(at(20, 15), 1.0);
        assert!(at(20, 5) < at(20, 10) && at(20, 10) < at(20, 15));
        assert!((0..30).all(|y| at(2, y) == 0.0), "unlabelled pixels are 0");
        // Border: the zero lies on the image edge, so the last pixel is low but not 0.
        assert!(at(39, 15) > 0.0 && at(39, 15) < at(38, 15));
        let max3 = labels
            .raster
            .data()
            .iter()
            .zip(z.data())
            .filter(|(l, _)| **l == 3)
            .map(|(_, v)| *v)
            .fold(0f32, f32::max);
        assert_eq!(max3, 1.0);
    }
    // With no smoothing, a one-pixel segment is its distance map: 1.
    let z = ctx_run(|ctx| z_rough(&labels, 0.0, Method::Fast, ctx)).unwrap();
    assert_eq!(*z.at(10, 10), 1.0);
    // An empty image.
    let empty = Labels::from_raster(Raster::filled(0, 0, 0u32));
    assert!(
        ctx_run(|ctx| z_rough(&empty, 0.01, Method::Fast, ctx))
            .unwrap()
            .is_empty()
    );
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let labels = crate::testing::peer_scene_labels(200, 150);
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| ctx_run(|ctx| z_rough(&labels, 0.05, Method::Fast, ctx)).unwrap())
    };
    let (a, b) = (run(1), run(3));
    assert!(
        a.data()
            .iter()
            .zip(b.data())
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
}

#[test]
fn iterations_scale_with_the_square_of_the_resolution() {
    assert_eq!(iterations_for(0.0, 100, 100), 0);
    // 200 iterations at 1024×768 is σ = √(400/3) px: smoothing_frac ≈ 0.00902.
    let frac = (400.0f64 / 3.0).sqrt() / 1280.0;
    assert_eq!(iterations_for(frac, 1024, 768), 200);
    assert_eq!(iterations_for(frac, 256, 192), 13);
    let _ = no_progress;
}

#[test]
fn the_distance_on_each_crop_is_the_distance_to_the_whole_outline() {
    for labels in [
        crate::testing::peer_scene_labels(300, 200),
        scene_with(160, 120, 0.12),
        disk(40, 20.0, 20.0, 25.0),
    ] {
        let dist = edt(&outline_mask(&labels.raster));
        for (s, b) in bounding_boxes(&labels).into_iter().enumerate() {
            let Some(b) = b else { continue };
            let (crop, radius) = crop_of(&labels, s, b);
            let label = labels.segments[s].label;
            let mut max = 0f32;
            for y in b[1]..b[3] {
                for x in b[0]..b[2] {
                    let z = crop.z[(y - b[1]) * crop.w + x - b[0]];
                    if *labels.raster.at(x, y) == label {
                        assert_eq!(z, *dist.at(x, y) + 0.5, "segment {label} at ({x}, {y})");
                        max = max.max(z);
                    } else {
                        assert_eq!(z, 0.0);
                    }
                }
            }
            assert_eq!(radius, max);
        }
    }
}

#[test]
fn two_pixel_thick_segments_end_on_the_parity_of_the_pass_count() {
    // Strips two rows thick, some with a missing pixel: each row's next
    // heights come from the other row only, so they alternate between two
    // shapes pass by pass. The fast method's early stop (which compares
    // states an even number of passes apart) once returned the other
    // parity's shape for an odd count: a pixel at 1 where the literal
    // iteration has 0 (found on the peer scene at 1368×912).
    let labels = Labels::from_raster(Raster::from_fn(40, 12, |x, y| match (x, y) {
        (5..=10, 2..=3) if (x, y) != (5, 3) && (x, y) != (10, 3) && (x, y) != (9, 2) => 1,
        (14..=22, 6..=7) if (x, y) != (14, 7) => 2,
        (26..=31, 9..=10) if (x, y) != (31, 9) => 3,
        _ => 0,
    }));
    for n in [405, 404, 97] {
        let (worst, _) = fast_vs_literal(&labels, n);
        assert!(worst < 1e-4, "n = {n}: fast and literal differ by {worst}");
    }
}

#[test]
fn block_distances_are_the_distances_from_the_block_centres_to_the_outline() {
    // The crop's own outline pixels (those with a 4-neighbour outside the
    // segment or the crop), brute force from each 2×2 block's centre.
    for labels in [
        crate::testing::peer_scene_labels(120, 90),
        scene_with(81, 61, 0.12),
        disk(41, 20.0, 20.0, 25.0),
    ] {
        for (s, b) in bounding_boxes(&labels).into_iter().enumerate() {
            let Some(b) = b else { continue };
            let inside = mask_of(&labels, s, b);
            let (w, h) = (b[2] - b[0], b[3] - b[1]);
            let at = |x: isize, y: isize| {
                x >= 0
                    && y >= 0
                    && (x as usize) < w
                    && (y as usize) < h
                    && inside[y as usize * w + x as usize]
            };
            let outline: Vec<(f64, f64)> = (0..h as isize)
                .flat_map(|y| (0..w as isize).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    at(x, y) && !(at(x - 1, y) && at(x + 1, y) && at(x, y - 1) && at(x, y + 1))
                })
                .map(|(x, y)| (x as f64, y as f64))
                .collect();
            let got = edt::block_crack_distance(w, h, &inside);
            let cw = w.div_ceil(2);
            assert_eq!(got.len(), cw * h.div_ceil(2));
            for (i, &d) in got.iter().enumerate() {
                let (cx, cy) = ((i % cw) as f64 * 2.0 + 0.5, (i / cw) as f64 * 2.0 + 0.5);
                let want = outline
                    .iter()
                    .map(|&(x, y)| (x - cx).hypot(y - cy))
                    .fold(f64::INFINITY, f64::min);
                if want.is_finite() {
                    assert!(
                        (f64::from(d) - (want + 0.5)).abs() < 1e-5,
                        "segment {s} block {i}: {d} against {}",
                        want + 0.5
                    );
                }
            }
        }
    }
}
