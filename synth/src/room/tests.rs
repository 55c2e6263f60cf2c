//! Tests of the room generator against its own geometry.

use super::*;

const W: usize = 240;
const H: usize = 160;

fn paint(seed: u64) -> Painting {
    RoomScene::generate(&RoomConfig::new(seed), W, H).render()
}

/// Least-squares line `y = a + b x` and its R².
fn fit(xs: &[f64], ys: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    let syy: f64 = ys.iter().map(|y| (y - my).powi(2)).sum();
    let b = sxy / sxx;
    let a = my - b * mx;
    (a, b, sxy * sxy / (sxx * syy))
}

#[test]
fn same_seed_same_bytes_whatever_the_threads() {
    let a = paint(11);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(|| paint(11));
    assert_eq!(a.rgb, b.rgb);
    assert_eq!(a.labels, b.labels);
    assert_eq!(a.relief, b.relief);
    assert_eq!(a.flat, b.flat);
    assert_eq!(a.normals, b.normals);
    assert_eq!(a.segments, b.segments);
    let c = paint(12);
    assert_ne!(a.rgb, c.rgb);
}

#[test]
fn the_same_seed_at_two_resolutions_is_the_same_scene_scaled() {
    for seed in [1, 5, 23] {
        let cfg = RoomConfig::new(seed);
        let s = RoomScene::generate(&cfg, 300, 200);
        let l = RoomScene::generate(&cfg, 600, 400);
        assert_eq!(s.room, l.room);
        assert_eq!(s.objects, l.objects);
        assert_eq!(s.light, l.light);
        for k in 0..2 {
            assert!((l.camera.vanishing_point[k] - 2.0 * s.camera.vanishing_point[k]).abs() < 1e-9);
        }
        assert!((l.camera.focal_px - 2.0 * s.camera.focal_px).abs() < 1e-9);
        let (ps, pl) = (
            s.render_layers(Layers::IMAGE),
            l.render_layers(Layers::IMAGE),
        );
        let names = |p: &Painting| {
            p.segments
                .iter()
                .map(|s| (s.name.clone(), s.kind))
                .collect::<Vec<_>>()
        };
        assert_eq!(names(&ps), names(&pl));
        for (a, b) in ps.segments.iter().zip(&pl.segments) {
            let (fa, fb) = (
                a.pixel_count as f64 / 60_000.0,
                b.pixel_count as f64 / 240_000.0,
            );
            assert!(
                (fa - fb).abs() < 0.002 + 0.03 * fa,
                "{}: {fa} vs {fb}",
                a.name
            );
            if let (Some(ca), Some(cb)) = (a.contact, b.contact) {
                let (ra, rb) = (ca.row as f64 + 0.5, cb.row as f64 + 0.5);
                assert!(
                    (rb - 2.0 * ra).abs() <= 2.0,
                    "{}: rows {ra} and {rb}",
                    a.name
                );
            }
        }
        // Labels agree almost everywhere at corresponding points.
        let same = (0..200)
            .flat_map(|y| (0..300).map(move |x| (x, y)))
            .filter(|&(x, y)| ps.labels[y * 300 + x] == pl.labels[(2 * y) * 600 + 2 * x])
            .count();
        assert!(same as f64 > 0.97 * 60_000.0, "seed {seed}: {same} agree");
    }
}

#[test]
fn floor_height_is_linear_in_the_row_and_zero_on_the_horizon() {
    for seed in 0..6 {
        let p = paint(seed);
        let vy = p.vanishing_point()[1];
        let (mut vs, mut hs) = (Vec::new(), Vec::new());
        for (i, (&l, &h)) in p.labels.iter().zip(&p.relief).enumerate() {
            if l == labels::FLOOR {
                let v = (i / W) as f64 + 0.5;
                vs.push(v);
                hs.push(f64::from(h));
                assert!((f64::from(h) - p.floor_height_at(v)).abs() < 1e-5);
                assert_eq!(p.flat[i], h);
            }
        }
        let (a, b, r2) = fit(&vs, &hs);
        assert!(r2 > 0.999_999, "seed {seed}: R² {r2}");
        assert!(b > 0.0);
        assert!(
            (-a / b - vy).abs() < 0.01,
            "seed {seed}: zero at row {} not {vy}",
            -a / b
        );
    }
}

#[test]
fn walls_are_linear_in_the_column_distance_to_the_vertical_line() {
    for seed in 0..6 {
        let p = paint(seed);
        let vx = p.vanishing_point()[0];
        for wall in [labels::WALL_LEFT, labels::WALL_RIGHT] {
            let (mut us, mut hs) = (Vec::new(), Vec::new());
            for (i, (&l, &h)) in p.labels.iter().zip(&p.relief).enumerate() {
                if l == wall {
                    let u = (i % W) as f64 + 0.5;
                    us.push((u - vx).abs());
                    hs.push(f64::from(h));
                    assert!((f64::from(h) - p.wall_height_at(u)).abs() < 1e-5);
                }
            }
            assert!(
                us.len() > 100,
                "seed {seed}: wall {wall} has {} pixels",
                us.len()
            );
            let (a, b, r2) = fit(&us, &hs);
            assert!(r2 > 0.999_999, "seed {seed}: R² {r2}");
            assert!(a.abs() < 1e-5 && b > 0.0, "seed {seed}: h = {a} + {b} d");
        }
        let back = p.segment("back_wall").unwrap();
        let hb = back.flat_height.unwrap();
        for (&l, &h) in p.labels.iter().zip(&p.relief) {
            if l == labels::BACK_WALL {
                assert!((h - hb).abs() < 1e-6);
            }
        }
    }
}

#[test]
fn heights_normals_and_shading_are_consistent() {
    for seed in 0..4 {
        let p = paint(seed);
        let max = p.relief.iter().copied().fold(0.0f32, f32::max);
        assert_eq!(max, 1.0);
        assert!(p.relief.iter().all(|&h| h > 0.0 && h <= 1.0));
        assert!(p.labels.iter().all(|&l| l != 0));
        let l = p.scene.light;
        let amb = p.scene.ambient;
        for i in 0..W * H {
            let n = p.normals[i];
            let len = n.iter().map(|c| c * c).sum::<f32>().sqrt();
            assert!((len - 1.0).abs() < 1e-5);
            let s =
                (f64::from(n[0]) * l[0] + f64::from(n[1]) * l[1] + f64::from(n[2]) * l[2]).max(0.0);
            assert!((s - f64::from(p.shading[i])).abs() < 1e-5);
            // The image is albedo · (ambient + (1 − ambient) · shading), in sRGB.
            for c in 0..3 {
                let want = f64::from(p.albedo[i][c]) * (amb + (1.0 - amb) * s);
                let got = crate::srgb_to_linear(f64::from(p.rgb[3 * i + c]) / 255.0);
                assert!((want - got).abs() < 0.01, "pixel {i}: {want} vs {got}");
            }
            // Visible normals face the eye (in perspective a few near object
            // outlines off the axis have a slightly negative z).
            let d = p
                .scene
                .camera
                .ray((i % W) as f64 + 0.5, (i / W) as f64 + 0.5);
            let facing = f64::from(n[0]) * d[0] + f64::from(n[1]) * d[1] - f64::from(n[2]) * d[2];
            assert!(facing < 1e-6, "pixel {i}: {n:?}");
        }
    }
}

#[test]
fn objects_stand_on_the_floor_at_their_contact_height() {
    let mut seen = [0usize; 3];
    for seed in 0..20 {
        let p = paint(seed);
        let objects = &p.scene.objects;
        assert!(
            (1..=6).contains(&objects.len()),
            "seed {seed}: {} objects",
            objects.len()
        );
        for (k, kind) in [ObjectKind::Sphere, ObjectKind::Cylinder, ObjectKind::Figure]
            .iter()
            .enumerate()
        {
            seen[k] += objects.iter().filter(|o| o.kind == *kind).count();
        }
        // No two objects intersect, none crosses a wall.
        let room = p.scene.room;
        for (i, a) in objects.iter().enumerate() {
            let [x, d] = a.shape.axis();
            let r = a.shape.footprint_radius();
            assert!(x - r > -room.left && x + r < room.right && d + r < room.back);
            for b in &objects[i + 1..] {
                let [x2, d2] = b.shape.axis();
                assert!(
                    ((x - x2).powi(2) + (d - d2).powi(2)).sqrt() > r + b.shape.footprint_radius()
                );
            }
        }
        for seg in p
            .segments
            .iter()
            .filter(|s| matches!(s.kind, SegmentKind::Object(_)))
        {
            let c = seg.contact.unwrap();
            assert!((f64::from(c.height) - p.floor_height_at(c.row as f64 + 0.5)).abs() < 1e-6);
            assert_eq!(seg.flat_height, Some(c.height));
            let mut lowest = Vec::new();
            for (i, &l) in p.labels.iter().enumerate() {
                if l == seg.label {
                    assert_eq!(p.flat[i], c.height);
                    assert!(i / W <= c.row);
                    if i / W == c.row {
                        lowest.push(p.relief[i]);
                    }
                }
            }
            // The object's own height at its lowest pixels is the floor's there,
            // within the bulge of a sphere's silhouette below its contact point.
            // Allowed: one row of floor slope (the pixel centre is inside the
            // outline, above the floor) plus the outward bulge of a round body.
            let bulge = if seg.kind == SegmentKind::Object(ObjectKind::Sphere) {
                0.08
            } else {
                0.02
            };
            let one_row = p.floor_height_at(c.row as f64 + 1.5) - f64::from(c.height);
            for h in lowest {
                let dh = f64::from(h - c.height);
                let ok = dh > -1e-6 && dh < one_row + bulge * f64::from(c.height);
                assert!(ok, "seed {seed} {}: {h} vs {}", seg.name, c.height);
            }
            // The true foot point: on the floor, above the next row's pixel
            // centres (row `r` holds the centres at `r + 0.5`), and for
            // cylinders and figures below this row's: a sphere bulges below it.
            let fv = c.foot_px[1];
            assert!((c.foot_height - p.floor_height_at(fv)).abs() < 1e-9);
            assert!(
                fv < c.row as f64 + 1.5,
                "seed {seed} {}: foot {fv} row {}",
                seg.name,
                c.row
            );
            if seg.kind != SegmentKind::Object(ObjectKind::Sphere) {
                assert!(
                    fv > c.row as f64 + 0.4,
                    "seed {seed} {}: foot {fv} row {}",
                    seg.name,
                    c.row
                );
            }
            // The floor just below the contact continues the same ramp.
            let below = p.floor_height_at(c.row as f64 + 1.5);
            assert!(below > f64::from(c.height));
        }
    }
    assert!(seen.iter().all(|&n| n > 3), "kinds seen {seen:?}");
}

#[test]
fn sphere_silhouette_and_primitives_match_the_pixels() {
    for seed in 0..6 {
        let mut cfg = RoomConfig::new(seed);
        cfg.object_count = Some(1);
        cfg.object_kinds = Some(vec![ObjectKind::Sphere]);
        let p = RoomScene::generate(&cfg, 480, 320).render_layers(Layers::IMAGE);
        let seg = p.segment("sphere_1").unwrap();
        let Some(Primitive::Sphere {
            silhouette,
            radius_px,
            ..
        }) = seg.primitive
        else {
            panic!("no sphere primitive")
        };
        let area = std::f64::consts::PI * silhouette.semi_axes[0] * silhouette.semi_axes[1];
        let n = seg.pixel_count as f64;
        assert!(
            (n - area).abs() < 0.02 * area + 3.0 * radius_px,
            "seed {seed}: {n} px vs {area}"
        );
        let (mut sx, mut sy) = (0.0, 0.0);
        for (i, &l) in p.labels.iter().enumerate() {
            if l == seg.label {
                sx += (i % 480) as f64 + 0.5;
                sy += (i / 480) as f64 + 0.5;
            }
        }
        let c = silhouette.centre;
        assert!(
            (sx / n - c[0]).abs() < 0.3 && (sy / n - c[1]).abs() < 0.3,
            "seed {seed}: centroid vs {c:?}"
        );
    }
    let mut cfg = RoomConfig::new(3);
    cfg.object_count = Some(2);
    cfg.object_kinds = Some(vec![ObjectKind::Cylinder, ObjectKind::Figure]);
    let p = RoomScene::generate(&cfg, 480, 320).render_layers(Layers::IMAGE);
    for o in &p.scene.objects {
        assert!(p.segment(&o.name).is_some(), "{} missing", o.name);
    }
    if let Some(Primitive::Cylinder {
        axis_bottom_px,
        axis_top_px,
        ..
    }) = p.segment("cylinder_1").and_then(|s| s.primitive)
    {
        assert!((axis_bottom_px[0] - axis_top_px[0]).abs() < 1e-9);
        assert!(axis_bottom_px[1] > axis_top_px[1]);
    } else {
        panic!("no cylinder primitive");
    }
}

#[test]
fn forced_vanishing_point_light_and_edge_cases() {
    let mut cfg = RoomConfig::new(4);
    cfg.vanishing_point = Some([-0.2, 0.5]);
    cfg.light = Some([0.0, 0.0, 2.0]);
    cfg.ceiling = Some(true);
    let p = RoomScene::generate(&cfg, W, H).render();
    assert!((p.vanishing_point()[0] + 0.2 * W as f64).abs() < 1e-9);
    assert_eq!(p.scene.light, [0.0, 0.0, 1.0]);
    assert!(p.segment("wall_left").is_none());
    assert!(p.segment("ceiling").is_some());
    assert!(p.labels.iter().all(|&l| l != 0));

    // Forcing one thing leaves the rest as the seed made it.
    let base = RoomScene::generate(&RoomConfig::new(4), W, H);
    let mut only_light = RoomConfig::new(4);
    only_light.light = Some([0.0, 0.0, 1.0]);
    let lit = RoomScene::generate(&only_light, W, H);
    assert_eq!(base.room, lit.room);
    assert_eq!(base.objects, lit.objects);

    for (w, h) in [(0, 0), (0, 5), (1, 1), (4, 3)] {
        let p = crate::room(9, w, h);
        assert_eq!(p.labels.len(), w * h);
        assert_eq!(p.rgb.len(), 3 * w * h);
    }
    let img = RoomScene::generate(&RoomConfig::new(9), W, H).render_layers(Layers::IMAGE);
    let all = crate::room(9, W, H);
    assert_eq!(img.rgb, all.rgb);
    assert_eq!(img.labels, all.labels);
    assert!(img.relief.is_empty() && img.normals.is_empty());
}

#[test]
fn many_seeds_and_shapes_hold_the_invariants() {
    // Landscape, portrait and square, including V near the image edges.
    for seed in 0..40u64 {
        let (w, h) = [(120, 80), (80, 120), (100, 100)][(seed % 3) as usize];
        let mut cfg = RoomConfig::new(seed);
        if seed % 5 == 0 {
            cfg.vanishing_point = Some([0.05 + 0.9 * (seed % 2) as f64, 0.3]);
        }
        let scene = RoomScene::generate(&cfg, w, h);
        let p = scene.render();
        assert!(!scene.objects.is_empty(), "seed {seed}: no objects");
        assert!(p.labels.iter().all(|&l| l != 0));
        assert!(p.relief.iter().all(|&z| z > 0.0 && z <= 1.0));
        assert!(p.flat.iter().all(|&z| z > 0.0 && z <= 1.0));
        assert_eq!(p.relief.iter().copied().fold(0.0f32, f32::max), 1.0);
        let total: usize = p.segments.iter().map(|s| s.pixel_count).sum();
        assert_eq!(total, w * h);
        // Labels are those of the listed segments, named as documented.
        for s in &p.segments {
            let expect = match s.kind {
                SegmentKind::Floor => "floor".to_string(),
                SegmentKind::WallLeft => "wall_left".to_string(),
                SegmentKind::WallRight => "wall_right".to_string(),
                SegmentKind::BackWall => "back_wall".to_string(),
                SegmentKind::Ceiling => "ceiling".to_string(),
                SegmentKind::Object(k) => {
                    let o = scene.objects.iter().find(|o| o.label == s.label).unwrap();
                    assert_eq!(o.kind, k);
                    o.name.clone()
                }
            };
            assert_eq!(s.name, expect);
            assert_eq!(
                s.pixel_count,
                p.labels.iter().filter(|&&l| l == s.label).count()
            );
        }
        // Nearer objects have larger flat heights: depth order is kept.
        let objs: Vec<_> = p
            .segments
            .iter()
            .filter_map(|s| s.contact.map(|c| (c.depth, c.height)))
            .collect();
        for a in &objs {
            for b in &objs {
                if a.0 < b.0 {
                    assert!(a.1 >= b.1, "seed {seed}: depth order");
                }
            }
        }
    }
}
