//! The scene chain (vanishing_point → classify_planes → plane_tree →
//! plane_gradients) on a synthetic room at 1 MP and 20 MP (5472×3648), from
//! the lightness image and the labels; the automatic vanishing point
//! included. Target: under 2 s at 20 MP. Also each step alone at 20 MP, and
//! the scene overlay (drawing and PNG).
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::classify_planes::{ClassifyInput, classify_planes};
use rilievo_nodes::lab_lightness::lab_lightness;
use rilievo_nodes::plane_gradients::plane_gradients;
use rilievo_nodes::plane_tree::{TreeInput, plane_tree};
use rilievo_nodes::scene::{PlaneClass, Scene};
use rilievo_nodes::scene_overlay::{OverlayStyle, draw_overlay, encode_rgb8};
use rilievo_nodes::value::{Labels, RgbImage, Segment};
use rilievo_nodes::vanishing_point::{VpSettings, auto_vanishing_point};
use rilievo_nodes::{CancelToken, EvalCtx, Limits, Raster};
use rilievo_synth::{Layers, RoomConfig, RoomScene};

const SIZES: &[(&str, usize, usize)] = &[("1MP", 1224, 816), ("20MP", 5472, 3648)];

struct Input {
    gray: Raster<f32>,
    labels: Labels,
    classes: ClassifyInput,
}

fn input(w: usize, h: usize) -> Input {
    let mut cfg = RoomConfig::new(7);
    cfg.object_count = Some(6);
    let p = RoomScene::generate(&cfg, w, h).render_layers(Layers::IMAGE);
    let rgb = RgbImage::Srgb8(Raster::from_fn(w, h, |x, y| {
        let i = 3 * (y * w + x);
        [p.rgb[i], p.rgb[i + 1], p.rgb[i + 2]]
    }));
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    let gray = lab_lightness(&rgb, &ctx).unwrap();
    let labels = Labels {
        raster: Raster::from_vec(w, h, p.labels.clone()).unwrap(),
        segments: p
            .segments
            .iter()
            .map(|s| Segment {
                label: s.label,
                name: s.name.clone(),
            })
            .collect(),
    };
    let mut classes = ClassifyInput::default();
    for s in &p.segments {
        if s.kind.plane_class() == "frontal" {
            classes.classes.insert(s.label, PlaneClass::Frontal);
        }
    }
    Input {
        gray,
        labels,
        classes,
    }
}

fn chain(i: &Input) -> Raster<f32> {
    let (w, h) = i.gray.size();
    let diag = (w as f64).hypot(h as f64);
    let s = VpSettings {
        min_length: 0.015 * diag,
        inlier_deg: 1.5,
        exclude_deg: 4.0,
        pixel: 1.0,
    };
    let vp = auto_vanishing_point(&i.gray, None, &s).unwrap();
    let scene = Scene::new((w, h), vp.estimate.point, vp.estimate.confidence);
    let scene = classify_planes(&scene, &i.labels, &i.classes).unwrap();
    let scene = plane_tree(&scene, &i.labels, &TreeInput::default()).unwrap();
    plane_gradients(&scene, &i.labels, 1.0).unwrap().0
}

fn bench_scene(c: &mut Criterion) {
    let mut g = c.benchmark_group("scene_chain");
    g.sample_size(10);
    for &(name, w, h) in SIZES {
        let i = input(w, h);
        g.bench_function(name, |b| b.iter(|| chain(&i)));
    }
    g.finish();
    let mut g = c.benchmark_group("scene_steps_20MP");
    g.sample_size(10);
    let (w, h) = (5472, 3648);
    let i = input(w, h);
    let diag = (w as f64).hypot(h as f64);
    let s = VpSettings {
        min_length: 0.015 * diag,
        inlier_deg: 1.5,
        exclude_deg: 4.0,
        pixel: 1.0,
    };
    g.bench_function("vanishing_point", |b| {
        b.iter(|| auto_vanishing_point(&i.gray, None, &s).unwrap())
    });
    let vp = auto_vanishing_point(&i.gray, None, &s).unwrap();
    let scene = Scene::new((w, h), vp.estimate.point, vp.estimate.confidence);
    g.bench_function("classify_planes", |b| {
        b.iter(|| classify_planes(&scene, &i.labels, &i.classes).unwrap())
    });
    let scene = classify_planes(&scene, &i.labels, &i.classes).unwrap();
    g.bench_function("plane_tree", |b| {
        b.iter(|| plane_tree(&scene, &i.labels, &TreeInput::default()).unwrap())
    });
    let scene = plane_tree(&scene, &i.labels, &TreeInput::default()).unwrap();
    g.bench_function("plane_gradients", |b| {
        b.iter(|| plane_gradients(&scene, &i.labels, 1.0).unwrap())
    });
    // The overlay of the finished scene with the estimate's lines, PNG included.
    let mut scene = scene;
    scene.lines = vp.scene_lines();
    let style = OverlayStyle {
        tint: 0.35,
        lines: true,
    };
    g.bench_function("scene_overlay", |b| {
        b.iter(|| encode_rgb8(&draw_overlay(&i.gray, &scene, Some(&i.labels), &style)).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench_scene);
criterion_main!(benches);
