//! Tests of the livewire and of outline snapping, including the accuracy on
//! synthetic rooms: coarse polygons of 8–12 vertices, perturbed by up to
//! 5 px, snap back to the true outlines.

use super::*;
use crate::node::{CancelToken, Limits, ParamValue, SourceFile};
use crate::value::RgbImage;
use std::collections::BTreeMap;

fn ctx_run<T>(f: impl FnOnce(&EvalCtx<'_>) -> T) -> T {
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(1.0, Limits::default(), &cancel, &|_| {});
    f(&ctx)
}

/// A dark image with a bright axis-aligned rectangle `[x0, x1) × [y0, y1)`.
fn square(w: usize, h: usize, r: [usize; 4]) -> Raster<f32> {
    Raster::from_fn(w, h, |x, y| {
        if (r[0]..r[1]).contains(&x) && (r[2]..r[3]).contains(&y) {
            0.8
        } else {
            0.2
        }
    })
}

const PX: SnapParams = SnapParams {
    corridor_px: 10.0,
    snap_radius_px: 6.0,
    sigma_px: 1.0,
};

#[test]
fn livewire_follows_an_edge_instead_of_the_straight_line() {
    // Edge between rows 19 and 20; the end points are off the edge by 3 px
    // in opposite directions, so the straight line crosses it.
    let g = square(60, 40, [0, 60, 20, 40]);
    let path = livewire(&g, [5, 16], [55, 23], 8.0, 1.0);
    assert_eq!(path.first(), Some(&[5, 16]));
    assert_eq!(path.last(), Some(&[55, 23]));
    // 8-connected and inside the corridor.
    for w in path.windows(2) {
        let (dx, dy) = (w[0][0].abs_diff(w[1][0]), w[0][1].abs_diff(w[1][1]));
        assert!(dx <= 1 && dy <= 1 && (dx, dy) != (0, 0));
    }
    let on_edge = path
        .iter()
        .filter(|p| (15..=45).contains(&p[0]))
        .all(|p| p[1] == 19 || p[1] == 20);
    assert!(on_edge, "{path:?}");
}

#[test]
fn livewire_is_deterministic_and_handles_degenerate_ends() {
    let g = square(30, 30, [5, 25, 5, 25]);
    let a = livewire(&g, [3, 3], [27, 26], 6.0, 1.0);
    assert_eq!(a, livewire(&g, [3, 3], [27, 26], 6.0, 1.0));
    assert_eq!(livewire(&g, [4, 4], [4, 4], 6.0, 1.0), vec![[4, 4]]);
    // Out-of-image ends are clamped.
    let b = livewire(&g, [100, 0], [0, 100], 3.0, 1.0);
    assert_eq!((b[0], *b.last().unwrap()), ([29, 0], [0, 29]));
}

#[test]
fn a_rough_polygon_snaps_onto_a_rectangle() {
    let g = square(80, 60, [20, 60, 15, 45]);
    // Corners off by up to 4 px, and extra vertices.
    let poly = [
        [17.0, 13.0],
        [40.0, 18.0],
        [63.0, 12.0],
        [57.0, 30.0],
        [61.0, 48.0],
        [38.0, 42.0],
        [18.0, 47.0],
        [23.0, 29.0],
    ];
    let out = snap_polygon(&g, &poly, &[], &PX);
    // Every snapped point lies on the rectangle's boundary pixels.
    for p in &out {
        let (x, y) = (p[0] - 0.5, p[1] - 0.5);
        let dx = (x - 19.5).abs().min((x - 59.5).abs());
        let dy = (y - 14.5).abs().min((y - 44.5).abs());
        assert!(dx.min(dy) <= 0.5 + 1e-9, "{p:?} is off the edge");
    }
    let l = crate::svg_labels::paint_shapes(
        [(1, &polygons_path(&[out]).unwrap(), FillRule::Winding)],
        (80, 60),
        (1.0, 1.0),
    );
    let area = l.data().iter().filter(|&&v| v == 1).count() as f64;
    assert!((area - 1200.0).abs() < 0.1 * 1200.0, "area {area}");
}

#[test]
fn kept_edges_stay_straight_and_their_vertices_stay_put() {
    let g = square(40, 40, [10, 30, 10, 30]);
    let poly = [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [12.0, 33.0]];
    let keep = [true, true, false, false];
    let out = snap_polygon(&g, &poly, &keep, &PX);
    assert_eq!(&out[..3], &[[0.0, 0.0], [40.0, 0.0], [40.0, 40.0]]);
    assert!(out.len() > 4);
}

#[test]
fn simplify_keeps_the_shape_within_tolerance() {
    // A staircase approximating a diagonal, closed into a triangle.
    let mut pts: Vec<[f64; 2]> = (0..20)
        .flat_map(|i| [[i as f64, i as f64], [i as f64 + 1.0, i as f64]])
        .collect();
    pts.push([20.0, 20.0]);
    pts.push([0.0, 20.0]);
    let s = simplify_closed(&pts, 1.0);
    assert!(s.len() <= 5, "{s:?}");
    for p in &pts {
        // Distance to the simplified ring stays under the tolerance.
        let n = s.len();
        let best = (0..n)
            .map(|i| {
                let (a, b) = (s[i], s[(i + 1) % n]);
                livewire_test_dist(*p, a, b)
            })
            .fold(f64::INFINITY, f64::min);
        assert!(best <= 1.0 + 1e-9, "{p:?} {best}");
    }
}

fn livewire_test_dist(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((a[0] + t * dx - p[0]).powi(2) + (a[1] + t * dy - p[1]).powi(2)).sqrt()
}

/// Midpoints of the pixel sides between segment `label` and anything else.
fn cracks(labels: &Raster<u32>, label: u32) -> Vec<[f64; 2]> {
    let (w, h) = labels.size();
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let a = *labels.at(x, y) == label;
            if x + 1 < w && a != (*labels.at(x + 1, y) == label) {
                out.push([x as f64 + 1.0, y as f64 + 0.5]);
            }
            if y + 1 < h && a != (*labels.at(x, y + 1) == label) {
                out.push([x as f64 + 0.5, y as f64 + 1.0]);
            }
        }
    }
    out
}

fn mean_distance(pts: &[[f64; 2]], cracks: &[[f64; 2]]) -> f64 {
    let sum: f64 = pts
        .iter()
        .map(|p| {
            cracks
                .iter()
                .map(|c| (p[0] - c[0]).hypot(p[1] - c[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    sum / pts.len().max(1) as f64
}

/// Points every pixel along a closed polygon's edges.
fn densify(poly: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = poly.len();
    (0..n)
        .flat_map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let steps = (a[0] - b[0]).hypot(a[1] - b[1]).ceil().max(1.0) as usize;
            (0..steps).map(move |s| {
                let t = s as f64 / steps as f64;
                [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
            })
        })
        .collect()
}

/// A coarse polygon of `n` vertices for a star-shaped mask, as a person
/// would draw it: the mask's outline traced along 720 rays from the centroid,
/// vertices chosen greedily where the polygon is farthest from the outline,
/// each then moved by up to `jitter` px in a random direction.
fn coarse_polygon(
    labels: &Raster<u32>,
    label: u32,
    n: usize,
    jitter: f64,
    seed: u64,
) -> Vec<[f64; 2]> {
    let (w, h) = labels.size();
    let (mut sx, mut sy, mut c) = (0.0, 0.0, 0.0);
    for y in 0..h {
        for x in 0..w {
            if *labels.at(x, y) == label {
                sx += x as f64 + 0.5;
                sy += y as f64 + 0.5;
                c += 1.0;
            }
        }
    }
    let (cx, cy) = (sx / c, sy / c);
    let contour: Vec<[f64; 2]> = (0..720)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 720.0;
            let (dx, dy) = (a.cos(), a.sin());
            let (mut r, mut r_in) = (0.0, 0.0);
            while r < (w + h) as f64 {
                let (x, y) = (cx + r * dx, cy + r * dy);
                match labels.get(x.floor() as isize, y.floor() as isize) {
                    Some(&l) if l == label => r_in = r,
                    Some(_) => {}
                    None => break,
                }
                r += 0.25;
            }
            [cx + r_in * dx, cy + r_in * dy]
        })
        .collect();
    let m = contour.len();
    let far = (0..m)
        .max_by(|&a, &b| {
            let d = |i: usize| (contour[i][0] - contour[0][0]).hypot(contour[i][1] - contour[0][1]);
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let mut chosen = vec![0, far];
    while chosen.len() < n {
        let mut best = (0.0, 0);
        for (k, &a) in chosen.iter().enumerate() {
            let b = chosen[(k + 1) % chosen.len()];
            let span = (b + m - a) % m;
            for t in 1..span {
                let i = (a + t) % m;
                let d = livewire_test_dist(contour[i], contour[a], contour[b]);
                if d > best.0 {
                    best = (d, i);
                }
            }
        }
        chosen.push(best.1);
        chosen.sort_unstable();
    }
    let mut rng = rilievo_synth::rng::SplitMix64::new(seed);
    chosen
        .iter()
        .map(|&i| {
            let (u, v) = (rng.next_f64(), rng.next_f64());
            let (jr, ja) = (jitter * u.sqrt(), std::f64::consts::TAU * v);
            [contour[i][0] + jr * ja.cos(), contour[i][1] + jr * ja.sin()]
        })
        .collect()
}

fn lightness(p: &rilievo_synth::Painting) -> Raster<f32> {
    let rgb: Vec<[u8; 3]> = p.rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let img = RgbImage::Srgb8(Raster::from_vec(p.width, p.height, rgb).unwrap());
    ctx_run(|c| crate::lab_lightness::lab_lightness(&img, c)).unwrap()
}

/// Objects of synthetic rooms, outlined by 8–12-vertex polygons perturbed by
/// up to 5 px, snap to within a mean 1.5 px of their true outlines.
#[test]
fn perturbed_polygons_snap_back_to_true_outlines() {
    let (w, h) = (640, 480);
    let (mut sum_snap, mut sum_coarse, mut count) = (0.0, 0.0, 0);
    let mut report = String::new();
    for seed in 1..=8u64 {
        let p = rilievo_synth::room(seed, w, h);
        let labels = Raster::from_vec(w, h, p.labels.clone()).unwrap();
        let gray = lightness(&p);
        for s in &p.segments {
            let object = !["floor", "wall_left", "wall_right", "back_wall", "ceiling"]
                .contains(&s.name.as_str());
            if !object || s.pixel_count < 2000 {
                continue;
            }
            let n = 8 + (count % 5);
            let truth = cracks(&labels, s.label);
            let coarse = coarse_polygon(&labels, s.label, n, 5.0, seed * 100 + u64::from(s.label));
            let snapped = snap_polygon(&gray, &coarse, &[], &PX);
            let d_snap = mean_distance(&snapped, &truth);
            let d_coarse = mean_distance(&densify(&coarse), &truth);
            report += &format!(
                "seed {seed} {} ({n} vertices): coarse {d_coarse:.2} px, snapped {d_snap:.2} px\n",
                s.name
            );
            sum_snap += d_snap;
            sum_coarse += d_coarse;
            count += 1;
        }
    }
    let (snap, coarse) = (sum_snap / count as f64, sum_coarse / count as f64);
    eprintln!("{report}{count} outlines: coarse {coarse:.2} px, snapped {snap:.2} px");
    assert!(count >= 10, "only {count} objects:\n{report}");
    assert!(snap < 1.5, "mean boundary distance {snap:.2} px:\n{report}");
    assert!(snap < coarse / 2.0, "{report}");
}

fn svg_doc(body: &str) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="80" height="60" viewBox="0 0 80 60">
<title>t</title>
{body}
</svg>"#
    )
}

#[test]
fn snap_svg_rewrites_polygons_and_keeps_everything_else() {
    let g = square(80, 60, [20, 60, 15, 45]);
    let text = svg_doc(
        r##"<rect id="bg" width="80" height="60" fill="#000"/>
<polygon id="box" data-plane="frontal" fill="#f00" points="17,13 40,17 63,12 57,30 62,48 38,43 18,47 23,29"/>
<polygon id="frozen_one" data-snap="false" points="1,1 9,1 9,9"/>"##,
    );
    let (out, report) = ctx_run(|c| snap_svg(&text, &g, &BTreeSet::new(), &PX, 0.5, c)).unwrap();
    assert!(
        out.contains(r##"data-plane="frontal" fill="#f00""##),
        "{out}"
    );
    assert!(out.contains(r#"points="1,1 9,1 9,9""#), "{out}");
    assert!(out.contains("<title>t</title>"));
    assert_eq!(report.unchanged, vec!["bg".to_string()]);
    // The snapped file reads back and its box is the rectangle.
    let doc = parse_svg(out.as_bytes()).unwrap();
    let (l, _) = crate::svg_labels::rasterize_doc(&doc, (80, 60), (1.0, 1.0));
    let b = l.find("box").unwrap().label;
    let inside = l.raster.data().iter().filter(|&&v| v == b).count() as f64;
    assert!((inside - 1200.0).abs() < 60.0, "{inside}");
    assert!(out.len() < text.len() + 400, "not simplified: {out}");
}

#[test]
fn hidden_and_border_edges_are_not_snapped() {
    let g = square(80, 60, [20, 60, 15, 45]);
    // `under` has its right half under `over`; `frame` lies on the border.
    let text = svg_doc(
        r#"<polygon id="frame" points="0,0 80,0 80,60 0,60"/>
<polygon id="under" points="18,13 62,13 62,47 18,47"/>
<polygon id="over" points="40,0 80,0 80,60 40,60"/>"#,
    );
    let doc = parse_svg(text.as_bytes()).unwrap();
    let (snapped, report) = ctx_run(|c| snap_doc(&doc, &g, &BTreeSet::new(), &PX, c)).unwrap();
    // frame: 4 border edges; under: top/right/bottom mostly hidden or not, left visible.
    assert_eq!(
        snapped[0][0],
        vec![[0.0, 0.0], [80.0, 0.0], [80.0, 60.0], [0.0, 60.0]]
    );
    assert_eq!(snapped[2][0][0], [40.0, 0.0]);
    assert!(report.edges_kept >= 4 + 1 + 3, "{report:?}");
    // The visible left edge of `under` moved onto the rectangle's edge (x = 20).
    // (Its two left vertices stay put: their other edges are kept.)
    let left: Vec<_> = snapped[1][0]
        .iter()
        .filter(|p| p[0] < 30.0)
        .skip(2)
        .collect();
    assert!(left.iter().all(|p| (p[0] - 20.0).abs() <= 1.0), "{left:?}");
}

#[test]
fn the_node_snaps_svg_shapes_and_polygon_parameters() {
    let g = Arc::new(square(80, 60, [20, 60, 15, 45]));
    let text = svg_doc(r#"<rect id="bg" width="80" height="60"/>"#);
    let mut files = BTreeMap::new();
    files.insert(
        "path".to_string(),
        SourceFile {
            path: "coarse.svg".into(),
            bytes: text.into_bytes().into(),
        },
    );
    let mut polys = BTreeMap::new();
    polys.insert(
        "box".to_string(),
        ParamValue::Points(vec![[17.0, 13.0], [63.0, 12.0], [62.0, 48.0], [18.0, 47.0]]),
    );
    let values = vec![
        ParamValue::Text("coarse.svg".into()),
        ParamValue::Map(polys),
        ParamValue::Float(0.1),
        ParamValue::Float(0.06),
        ParamValue::Text(String::new()),
    ];
    let inputs = vec![Some(Value::Gray(g))];
    let out = ctx_run(|c| {
        SnapOutline.eval(
            &Inputs::new(INPUTS, &inputs),
            &Params::new(PARAMS, &values, &files),
            c,
        )
    })
    .unwrap();
    let Value::Labels(l) = &out.values[0] else {
        panic!()
    };
    let names: Vec<_> = l.segments.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["bg", "box"]);
    let inside = l.raster.data().iter().filter(|&&v| v == 2).count() as f64;
    assert!((inside - 1200.0).abs() < 60.0, "{inside}");
}

#[test]
fn a_polygon_with_too_few_points_is_a_clear_error() {
    let g = Arc::new(square(20, 20, [5, 15, 5, 15]));
    let mut polys = BTreeMap::new();
    polys.insert(
        "x".to_string(),
        ParamValue::Points(vec![[1.0, 1.0], [5.0, 5.0]]),
    );
    let values = vec![
        ParamValue::Text(String::new()),
        ParamValue::Map(polys),
        ParamValue::Float(0.005),
        ParamValue::Float(0.003),
        ParamValue::Text(String::new()),
    ];
    let inputs = vec![Some(Value::Gray(g))];
    let files = BTreeMap::new();
    let e = ctx_run(|c| {
        SnapOutline.eval(
            &Inputs::new(INPUTS, &inputs),
            &Params::new(PARAMS, &values, &files),
            c,
        )
    })
    .err()
    .unwrap();
    assert!(e.to_string().contains("entry \"x\" has 2 point(s)"), "{e}");
}
