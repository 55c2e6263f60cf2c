//! Tests of the SVG import against expected label maps.

use super::*;
use std::path::PathBuf;

fn svg(w: u32, h: u32, body: &str) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink"
        xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape"
        width="{w}" height="{h}" viewBox="0 0 {w} {h}">{body}</svg>"#
    )
}

fn labels_of(text: &str) -> Labels {
    let doc = parse_svg(text.as_bytes()).unwrap();
    let (size, sxy) = raster_fit(doc.size, None, 1.0, &Limits::default()).unwrap();
    rasterize_doc(&doc, size, sxy).0
}

/// The expected raster: the label of the last predicate that holds at each pixel centre.
fn expect(w: usize, h: usize, shapes: &[&dyn Fn(f64, f64) -> bool]) -> Raster<u32> {
    Raster::from_fn(w, h, |x, y| {
        let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
        shapes
            .iter()
            .enumerate()
            .filter(|(_, f)| f(cx, cy))
            .map(|(i, _)| i as u32 + 1)
            .next_back()
            .unwrap_or(0)
    })
}

#[test]
fn rectangles_polygons_and_paths_match_their_pixel_centres() {
    let l = labels_of(&svg(
        12,
        10,
        r#"<rect id="wall" x="2" y="1" width="4" height="3"/>
           <polygon id="roof" points="6,0 12,0 12,6"/>
           <path id="floor" d="M 0 6 L 8 6 L 8 10 L 0 10 Z"/>"#,
    ));
    let want = expect(
        12,
        10,
        &[
            &|x, y| (2.0..6.0).contains(&x) && (1.0..4.0).contains(&y),
            &|x, y| x >= 6.0 && y < x - 6.0,
            &|x, y| x < 8.0 && y >= 6.0,
        ],
    );
    assert_eq!(l.raster, want);
    let names: Vec<_> = l.segments.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["wall", "roof", "floor"]);
}

#[test]
fn circles_and_ellipses_follow_the_curve() {
    let l = labels_of(&svg(
        20,
        20,
        r#"<circle id="head" cx="7" cy="7" r="5.3"/>
           <ellipse id="body" cx="13" cy="14" rx="6.2" ry="3.7"/>"#,
    ));
    let head = |x: f64, y: f64| (x - 7.0).hypot(y - 7.0) < 5.3;
    let body = |x: f64, y: f64| ((x - 13.0) / 6.2).hypot((y - 14.0) / 3.7) < 1.0;
    let want = expect(20, 20, &[&head, &body]);
    // Curves are flattened: only pixel centres within 0.05 px of the exact
    // outline may disagree.
    let mut off = 0;
    for y in 0..20 {
        for x in 0..20 {
            if l.raster.at(x, y) != want.at(x, y) {
                let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                let dh = ((cx - 7.0).hypot(cy - 7.0) - 5.3).abs();
                let db = (((cx - 13.0) / 6.2).hypot((cy - 14.0) / 3.7) - 1.0).abs() * 3.7;
                assert!(dh.min(db) < 0.05, "pixel ({x}, {y}) differs");
                off += 1;
            }
        }
    }
    assert!(off <= 2, "{off} pixels differ");
    assert_eq!(l.find("head").map(|s| s.label), Some(1));
}

#[test]
fn transformed_groups_are_applied() {
    let l = labels_of(&svg(
        16,
        12,
        r#"<g transform="translate(10,2)"><g transform="scale(2)">
             <rect id="a" width="2" height="1.5"/></g></g>
           <g transform="rotate(90 4 4)"><rect id="b" x="2" y="6" width="4" height="2"/></g>
           <rect id="c" x="1" y="9" width="3" height="2" transform="matrix(1 0 0 1 8 0)"/>"#,
    ));
    // rotate(90) about (4, 4) maps (x, y) to (8 - y, x): the rect [2,6]x[6,8]
    // lands on [0,2]x[2,6].
    let want = expect(
        16,
        12,
        &[
            &|x, y| (10.0..14.0).contains(&x) && (2.0..5.0).contains(&y),
            &|x, y| (0.0..2.0).contains(&x) && (2.0..6.0).contains(&y),
            &|x, y| (9.0..12.0).contains(&x) && (9.0..11.0).contains(&y),
        ],
    );
    assert_eq!(l.raster, want);
}

#[test]
fn later_shapes_cover_earlier_ones_and_names_come_from_labels_and_ids() {
    let l = labels_of(&svg(
        10,
        4,
        r#"<rect id="sky" width="10" height="4"/>
           <rect id="path12" inkscape:label="St Peter" x="1" width="2" height="4"/>
           <rect x="4" width="2" height="4"/>
           <rect id="hidden" x="7" width="1" height="1"/>
           <rect id="path13" inkscape:label="St Peter" x="7" width="3" height="4"/>"#,
    ));
    let names: Vec<_> = l.segments.iter().map(|s| s.name.as_str()).collect();
    // Same label, same segment; the unnamed third shape is shape_3; `hidden`
    // is covered entirely and leaves no segment.
    assert_eq!(names, ["sky", "St Peter", "shape_3"]);
    assert_eq!(l.raster.row(0), &[1, 2, 2, 1, 3, 3, 1, 2, 2, 2]);
}

#[test]
fn even_odd_fill_rule_makes_a_hole() {
    let l = labels_of(&svg(
        8,
        8,
        r#"<path id="ring" fill-rule="evenodd" d="M0 0H8V8H0Z M2 2H6V6H2Z"/>"#,
    ));
    assert_eq!(*l.raster.at(4, 4), 0);
    assert_eq!(*l.raster.at(1, 1), 1);
}

#[test]
fn view_box_and_like_input_scale_onto_the_painting() {
    // Drawn on the painting at full size (40x20) with a viewBox; rendered onto
    // a preview-sized painting of 20x10.
    let text = r#"<svg xmlns="http://www.w3.org/2000/svg" width="400mm" height="200mm"
        viewBox="0 0 40 20"><rect id="r" x="10" y="4" width="20" height="8"/></svg>"#;
    let doc = parse_svg(text.as_bytes()).unwrap();
    let (size, sxy) = raster_fit(doc.size, Some((20, 10)), 0.5, &Limits::default()).unwrap();
    assert_eq!(size, (20, 10));
    let l = rasterize_doc(&doc, size, sxy).0;
    let want = expect(
        20,
        10,
        &[&|x, y| (5.0..15.0).contains(&x) && (2.0..6.0).contains(&y)],
    );
    assert_eq!(l.raster, want);
    // Without `like`, the document's own size at the preview scale.
    let (size, _) = raster_fit((40.0, 20.0), None, 0.25, &Limits::default()).unwrap();
    assert_eq!(size, (10, 5));
}

#[test]
fn a_painting_of_another_shape_is_refused() {
    let e = raster_fit(
        (2112.0, 1080.0),
        Some((1000, 1000)),
        1.0,
        &Limits::default(),
    )
    .unwrap_err();
    assert!(e.contains("2112x1080") && e.contains("1000x1000"), "{e}");
}

#[test]
fn no_closed_shapes_is_an_error() {
    let e = parse_svg(
        svg(
            10,
            10,
            r#"<line x1="0" y1="0" x2="9" y2="9" stroke="black"/>
               <polyline points="0,0 5,5 9,0" fill="none" stroke="black"/>
               <path d="M 1 1 L 8 8" fill="none" stroke="red"/>"#,
        )
        .as_bytes(),
    )
    .unwrap_err();
    assert!(e.contains("no closed shapes"), "{e}");
    let e = parse_svg(svg(10, 10, "").as_bytes()).unwrap_err();
    assert!(e.contains("no closed shapes"), "{e}");
}

#[test]
fn scripts_and_external_references_are_ignored_never_fetched() {
    // A real image file on disk that the default usvg resolver would load.
    let dir = std::env::temp_dir().join(format!("rilievo-svg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("secret.png");
    image::RgbImage::from_pixel(4, 4, image::Rgb([255, 0, 0]))
        .save(&png)
        .unwrap();
    let text = svg(
        10,
        10,
        &format!(
            r#"<script>fetch("http://example.com/steal")</script>
               <script xlink:href="http://example.com/evil.js"/>
               <image id="img" href="{}" width="10" height="10"/>
               <use xlink:href="other.svg#shape"/>
               <rect id="only" x="0" y="0" width="5" height="10"/>"#,
            png.display()
        ),
    );
    let doc = parse_svg(text.as_bytes()).unwrap();
    let notes = doc.ignored.join("; ");
    assert!(notes.contains("2 script"), "{notes}");
    assert!(notes.contains("external reference(s)"), "{notes}");
    assert!(
        notes.contains("other.svg") && notes.contains("secret.png"),
        "{notes}"
    );
    let (size, sxy) = raster_fit(doc.size, None, 1.0, &Limits::default()).unwrap();
    let l = rasterize_doc(&doc, size, sxy).0;
    assert_eq!(l.segments.len(), 1);
    assert_eq!(l.raster.data().iter().filter(|&&v| v == 1).count(), 50);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn external_entities_are_not_resolved() {
    let text = r#"<?xml version="1.0"?>
        <!DOCTYPE svg [<!ENTITY ext SYSTEM "file:///etc/hostname">]>
        <svg xmlns="http://www.w3.org/2000/svg" width="4" height="4">
        <rect id="r" width="4" height="4"/><desc>&ext;</desc></svg>"#;
    let e = parse_svg(text.as_bytes()).unwrap_err();
    assert!(e.contains("not well-formed XML"), "{e}");
}

#[test]
fn a_million_vertex_path_is_refused_quickly() {
    let mut d = String::with_capacity(16_000_000);
    d.push_str("M 0 0");
    for i in 0..1_000_000u32 {
        let t = f64::from(i) * 1e-3;
        d.push_str(&format!(
            " L {:.2} {:.2}",
            50.0 + 40.0 * t.cos(),
            50.0 + 40.0 * t.sin()
        ));
    }
    d.push_str(" Z");
    let text = svg(100, 100, &format!(r#"<path id="big" d="{d}"/>"#));
    let start = std::time::Instant::now();
    let e = parse_svg(text.as_bytes()).unwrap_err();
    assert!(e.contains("more than 500000 path vertices"), "{e}");
    // Generous bound: this is about not hanging, not about speed.
    assert!(start.elapsed().as_secs() < 30, "{:?}", start.elapsed());
}

#[test]
fn malformed_and_non_svg_documents_are_explained() {
    let e = parse_svg(b"<svg xmlns=\"http://www.w3.org/2000/svg\"><rect></svg>").unwrap_err();
    assert!(e.contains("not well-formed XML"), "{e}");
    let e = parse_svg(b"<html><body/></html>").unwrap_err();
    assert!(e.contains("root element is <html>"), "{e}");
    let e = parse_svg(&[0xff, 0xfe, 0x00]).unwrap_err();
    assert!(e.contains("not UTF-8"), "{e}");
    let e = parse_svg(&[0x1f, 0x8b, 0x08]).unwrap_err();
    assert!(e.contains("SVGZ"), "{e}");
}

#[test]
fn the_node_takes_the_paintings_size_and_reports_ignored_parts() {
    use crate::node::CancelToken;
    use crate::value::RgbImage;
    let text = svg(
        16,
        8,
        r#"<script>alert(1)</script><rect id="left" width="8" height="8"/>
           <rect id="right" x="8" width="8" height="8"/>"#,
    );
    let mut files = BTreeMap::new();
    files.insert(
        "path".to_string(),
        SourceFile {
            path: PathBuf::from("seg.svg"),
            bytes: text.into_bytes().into(),
        },
    );
    let values = vec![crate::node::ParamValue::Text("seg.svg".into())];
    let painting = Value::Rgb(Arc::new(RgbImage::Srgb8(Raster::filled(8, 4, [0u8; 3]))));
    let inputs = vec![Some(painting)];
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(0.5, Limits::default(), &cancel, &|_| {});
    let out = SvgLabels
        .eval(
            &Inputs::new(INPUTS, &inputs),
            &Params::new(PARAMS, &values, &files),
            &ctx,
        )
        .unwrap();
    let Value::Labels(l) = &out.values[0] else {
        panic!("not labels")
    };
    assert_eq!(l.raster.size(), (8, 4));
    assert_eq!(l.raster.row(0), &[1, 1, 1, 1, 2, 2, 2, 2]);
    assert!(matches!(out.stats.get("ignored"), Some(Stat::Text(t)) if t.contains("script")));
}

/// The shipped Tabitha segmentation (`graphs/tabitha_segments.svg`, snapped
/// with `snap_outline` from `graphs/tabitha_segments_coarse.svg`) renders at
/// the fresco's size with every named segment present and sizeable, and the
/// main plane reaching the bottom edge.
#[test]
fn the_tabitha_segmentation_renders_to_a_sound_label_map() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let (w, h) = image::ImageReader::open(format!("{root}/assets/paintings/masolino_tabitha.jpeg"))
        .unwrap()
        .into_dimensions()
        .unwrap();
    let (w, h) = (w as usize, h as usize);
    assert_eq!((w, h), (2112, 1080));
    let render = |file: &str| {
        let bytes = std::fs::read(format!("{root}/graphs/{file}")).unwrap();
        let doc = parse_svg(&bytes).unwrap();
        assert!(doc.ignored.is_empty(), "{:?}", doc.ignored);
        let (size, sxy) = raster_fit(doc.size, Some((w, h)), 1.0, &Limits::default()).unwrap();
        let (l, hidden) = rasterize_doc(&doc, size, sxy);
        assert!(hidden.is_empty(), "{file}: hidden {hidden:?}");
        l
    };
    let l = render("tabitha_segments.svg");
    let names = [
        "sky",
        "background_buildings",
        "background_buildings_left_side",
        "background_buildings_right_side",
        "piazza",
        "loggia_left_wall",
        "loggia_left_bay_1",
        "loggia_left_bay_2",
        "loggia_left_bay_3",
        "portico_upper_side",
        "portico_upper_front",
        "portico_ceiling",
        "portico_back_wall",
        "portico_door_panel",
        "portico_right_wall",
        "portico_floor",
        "portico_column_back",
        "distant_figures_left",
        "distant_figure_with_child",
        "distant_woman_veiled",
        "mourner_purple_elder",
        "mourner_red_elder",
        "mourner_blue_turban",
        "tabitha_bed",
        "cloth_on_floor",
        "tabitha",
        "mourner_blue_right_edge",
        "young_man_left",
        "young_man_right",
        "st_john_right",
        "st_peter_right",
        "portico_column_front",
        "st_john_left",
        "st_peter_left",
        "cripple",
    ];
    let mut count = vec![0usize; l.segments.len() + 1];
    for &v in l.raster.data() {
        count[v as usize] += 1;
    }
    assert_eq!(count[0], 0, "every pixel belongs to a segment");
    for name in names {
        let s = l
            .find(name)
            .unwrap_or_else(|| panic!("segment {name} is missing"));
        assert!(
            count[s.label as usize] >= 2000,
            "{name}: {} px",
            count[s.label as usize]
        );
    }
    assert_eq!(l.segments.len(), names.len());
    let piazza = l.find("piazza").unwrap().label;
    let bottom = l.raster.row(h - 1);
    assert!(bottom.iter().filter(|&&v| v == piazza).count() > w / 4);
    // Snapping moved outlines, not whole segments: each keeps most of its
    // coarse area (intersection over union with the hand-drawn version).
    let coarse = render("tabitha_segments_coarse.svg");
    for name in names {
        let (a, b) = (
            l.find(name).unwrap().label,
            coarse.find(name).unwrap().label,
        );
        let (mut inter, mut union) = (0usize, 0usize);
        for (&x, &y) in l.raster.data().iter().zip(coarse.raster.data()) {
            inter += usize::from(x == a && y == b);
            union += usize::from(x == a || y == b);
        }
        let iou = inter as f64 / union as f64;
        assert!(iou > 0.85, "{name}: IoU with the coarse outline {iou:.3}");
    }
}
