//! The command line end to end, in temporary folders: the default graph
//! writes a 16-bit height PNG in mm, a watertight STL of the requested size
//! and a shaded preview, and every kind of bad
//! input gives one clear sentence, a non-zero exit and no output file.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};

use common::*;

fn default_graph() -> String {
    repo().join("graphs/brightness.ron").display().to_string()
}

fn assert_no_files(dir: &Path) {
    let files = files_in(dir);
    assert!(files.is_empty(), "left behind: {files:?}");
}

/// Runs and expects failure with `code`, a message containing every
/// `needle`, and nothing written to `out`.
fn fails(dir: &Path, args: &[&str], code: i32, needles: &[&str]) -> String {
    let o = rilievo(dir, args);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(code), "stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn default_graph_writes_a_16_bit_height_map_a_watertight_stl_and_a_preview() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("relief");
    let report = tmp.path().join("report.json");
    let o = rilievo(
        tmp.path(),
        &[
            "run",
            &default_graph(),
            "--scale",
            "0.2",
            "--out",
            out.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ],
    );
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stderr}");
    // Per-node timings.
    for id in [
        "painting",
        "lightness",
        "detail",
        "relief",
        "mesh",
        "stl",
        "height_png",
        "preview",
    ] {
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with(id) && l.contains(" ms")),
            "no timing for {id} in:\n{stdout}"
        );
    }
    let png = std::fs::read(out.join("height.png")).unwrap();
    let dec = png::Decoder::new(std::io::Cursor::new(&png))
        .read_info()
        .unwrap();
    assert_eq!(dec.info().bit_depth, png::BitDepth::Sixteen);
    assert_eq!(dec.info().color_type, png::ColorType::Grayscale);
    // 450 mm at a 0.5 mm pitch, 2.5 mm at preview scale 0.2: 181 samples
    // across; the painting is 2112 x 1080, so 230.1 mm (92 steps) down.
    assert_eq!((dec.info().width, dec.info().height), (181, 93));
    let text = |key: &str| {
        dec.info()
            .uncompressed_latin1_text
            .iter()
            .find(|t| t.keyword == key)
            .map(|t| t.text.clone())
    };
    assert_eq!(text("rilievo:height_unit").as_deref(), Some("mm"));
    assert_eq!(text("rilievo:height_max").as_deref(), Some("8"));
    assert_eq!(text("rilievo:pitch_mm").as_deref(), Some("2.5"));
    let stl = std::fs::read(out.join("relief.stl")).unwrap();
    let (tris, lo, hi) = check_watertight_stl(&stl);
    assert!(tris > 1000 && tris < 2 * 180 * 92, "{tris} triangles");
    assert_eq!(lo, [0.0; 3]);
    assert!(
        (hi[0] - 450.0).abs() < 1e-3 && (hi[1] - 230.0).abs() < 1e-3,
        "{hi:?}"
    );
    assert!(
        (hi[2] - 13.0).abs() < 1e-5,
        "base 5 mm + depth 8 mm: {hi:?}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["ok"], true);
    assert_eq!(json["nodes"].as_array().unwrap().len(), 8);
    assert_eq!(json["outputs"].as_array().unwrap().len(), 3);
    // The STL header carries the export node's content key, as in the report.
    let key = json["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["id"] == "stl")
        .and_then(|n| n["key"].as_str())
        .unwrap()
        .to_string();
    assert_eq!(&stl[..75], format!("rilievo {key} mm").as_bytes());
    let preview = std::fs::read(out.join("preview.png")).unwrap();
    let dec = png::Decoder::new(std::io::Cursor::new(&preview))
        .read_info()
        .unwrap();
    assert_eq!((dec.info().width, dec.info().height), (181, 93));
    assert_eq!(dec.info().bit_depth, png::BitDepth::Eight);
    // No temporary files are left next to the outputs.
    let names: Vec<String> = files_in(&out)
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["height.png", "preview.png", "relief.stl"]);
}

#[test]
fn variants_and_sets_change_the_result() {
    let tmp = tempfile::tempdir().unwrap();
    let graph = default_graph();
    let run = |extra: &[&str], dir: &str| {
        let out = tmp.path().join(dir);
        let out_s = out.to_str().unwrap().to_string();
        let mut args = vec!["run", &graph, "--scale", "0.1", "-q", "--out", &out_s];
        args.extend_from_slice(extra);
        let o = rilievo(tmp.path(), &args);
        assert!(o.status.success(), "{}", text(&o).1);
        std::fs::read(out.join("relief.stl")).unwrap()
    };
    let base = run(&[], "a");
    let deep = run(&["--variant", "deep"], "b");
    let set = run(&["--set", "relief.depth_mm=15"], "c");
    assert_ne!(base, deep);
    assert_eq!(deep, set, "the variant is the same as setting its value");
}

#[test]
fn quiet_prints_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let o = rilievo(
        tmp.path(),
        &[
            "run",
            &default_graph(),
            "--scale",
            "0.1",
            "--quiet",
            "--out",
            "o",
        ],
    );
    assert!(o.status.success());
    assert!(o.stdout.is_empty() && o.stderr.is_empty());
}

/// A file cut short is refused, naming it, and nothing is written: a PNG,
/// and a JPEG, which lenient decoders accept (the missing blocks come back
/// gray).
#[test]
fn truncated_images_are_a_clear_error_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let img = image::RgbImage::from_fn(64, 64, |x, y| image::Rgb([x as u8, y as u8, 0]));
    let full = tmp.path().join("full.png");
    img.save(&full).unwrap();
    let png = std::fs::read(&full).unwrap();
    let jpeg = std::fs::read(repo().join("assets/paintings/masolino_tabitha.jpeg")).unwrap();
    std::fs::write(tmp.path().join("cut.png"), &png[..png.len() / 2]).unwrap();
    std::fs::write(tmp.path().join("cut.jpg"), &jpeg[..jpeg.len() / 3]).unwrap();
    for name in ["cut.png", "cut.jpg"] {
        let out = tmp.path().join("out");
        fails(
            tmp.path(),
            &[
                "run",
                &default_graph(),
                "--input",
                &format!("painting={name}"),
                "--out",
                "out",
            ],
            1,
            &["node `painting` (load_image)", name, "cannot be decoded"],
        );
        assert_no_files(&out);
    }
}

/// An `--out` that cannot be a folder is refused before the evaluation, and
/// the file in the way is left as it was.
#[test]
fn out_that_is_a_file_is_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("taken"), b"keep me").unwrap();
    for (out, needle) in [
        ("taken", "--out taken: is a file, not a folder"),
        (
            "taken/sub",
            "taken is a file, so the folder cannot be created",
        ),
    ] {
        let err = fails(
            tmp.path(),
            &["run", &default_graph(), "--out", out],
            2,
            &[needle],
        );
        // Refused before evaluating: no node ran.
        assert!(!err.contains("computed"), "{err}");
    }
    assert_eq!(std::fs::read(tmp.path().join("taken")).unwrap(), b"keep me");
}

#[test]
fn image_over_the_pixel_limit_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    fails(
        tmp.path(),
        &[
            "run",
            &default_graph(),
            "--max-megapixels",
            "0.5",
            "--out",
            "out",
        ],
        1,
        &[
            "masolino_tabitha.jpeg",
            "2112x1080",
            "over the limit of 0.5 MP",
        ],
    );
    assert_no_files(&tmp.path().join("out"));
}

#[test]
fn missing_input_file_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    fails(
        tmp.path(),
        &[
            "run",
            &default_graph(),
            "--input",
            "painting=nope.jpg",
            "--out",
            "out",
        ],
        1,
        &["nope.jpg", "no such file", "no output was written"],
    );
    assert_no_files(&tmp.path().join("out"));
}

#[test]
fn a_failed_run_does_not_touch_earlier_good_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let o = rilievo(
        tmp.path(),
        &[
            "run",
            &default_graph(),
            "--scale",
            "0.1",
            "-q",
            "--out",
            "out",
        ],
    );
    assert!(o.status.success());
    let before: Vec<Vec<u8>> = files_in(&tmp.path().join("out"))
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    fails(
        tmp.path(),
        &[
            "run",
            &default_graph(),
            "--input",
            "painting=gone.png",
            "--out",
            "out",
        ],
        1,
        &["gone.png"],
    );
    let after: Vec<Vec<u8>> = files_in(&tmp.path().join("out"))
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert_eq!(before, after);
}

#[test]
fn set_on_a_missing_node_or_param_is_a_usage_error() {
    let tmp = tempfile::tempdir().unwrap();
    fails(
        tmp.path(),
        &["run", &default_graph(), "--set", "nonode.x=1"],
        2,
        &["--set `nonode.x=1`", "there is no node `nonode`", "detail"],
    );
    fails(
        tmp.path(),
        &["run", &default_graph(), "--set", "relief.depth=1"],
        2,
        &["has no parameter `depth`", "depth_mm"],
    );
    fails(
        tmp.path(),
        &["run", &default_graph(), "--set", "relief.depth_mm=-3"],
        2,
        &["parameter `depth_mm`", "[0, 1000] mm", "-3"],
    );
    fails(
        tmp.path(),
        &["run", &default_graph(), "--variant", "shallow"],
        2,
        &["no variant `shallow`", "deep"],
    );
    assert_no_files(&tmp.path().join("out"));
}

const GOOD: &str = r#"(
    version: 1,
    inputs: {
        "painting": "img.png",
    },
    nodes: {
        "detail": (
            kind: "detail",
            at: (0, 0),
        ),
        "lightness": (
            kind: "lab_lightness",
            at: (0, 0),
        ),
        "painting": (
            kind: "load_image",
            params: {
                "path": "painting",
            },
            at: (0, 0),
        ),
        "save": (
            kind: "export_height",
            at: (0, 0),
        ),
    },
    links: [
        ("detail.z_detail", "save.height"),
        ("lightness.l", "detail.gray"),
        ("painting.image", "lightness.rgb"),
    ],
    outputs: {
        "h.png": "save.file",
    },
)
"#;

fn bad_graph(dir: &Path, from: &str, to: &str) -> String {
    let text = GOOD.replacen(from, to, 1);
    assert_ne!(text, GOOD, "replacement `{from}` not found");
    write(dir, "bad.ron", &text).display().to_string()
}

#[test]
fn the_good_graph_runs() {
    let tmp = tempfile::tempdir().unwrap();
    image::RgbImage::from_fn(8, 6, |x, _| image::Rgb([x as u8 * 30, 0, 0]))
        .save(tmp.path().join("img.png"))
        .unwrap();
    let g = write(tmp.path(), "good.ron", GOOD);
    let o = rilievo(
        tmp.path(),
        &["run", g.to_str().unwrap(), "-q", "--out", "o"],
    );
    assert!(o.status.success(), "{}", text(&o).1);
    assert!(tmp.path().join("o/h.png").exists());
    let o = rilievo(tmp.path(), &["validate", g.to_str().unwrap()]);
    assert!(text(&o).0.contains("valid (4 nodes, 3 links, 1 outputs"));
}

#[test]
fn validate_canonical_rewrites_only_a_valid_file_not_in_canonical_form() {
    let tmp = tempfile::tempdir().unwrap();
    // Squeezed onto few lines: valid, but not the canonical layout.
    let squeezed: String = GOOD.lines().map(str::trim).collect::<Vec<_>>().join(" ");
    let g = write(tmp.path(), "good.ron", &squeezed);
    let o = rilievo(
        tmp.path(),
        &["validate", "--canonical", g.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", text(&o).1);
    assert!(text(&o).0.contains("rewritten in canonical form"));
    let canonical = std::fs::read_to_string(&g).unwrap();
    assert_ne!(canonical, squeezed);
    let parsed = rilievo::graph::file::from_str(&canonical, None, tmp.path()).unwrap();
    assert_eq!(rilievo::graph::file::to_string(&parsed), canonical);
    // Already canonical: nothing to say, nothing written.
    let o = rilievo(
        tmp.path(),
        &["validate", "--canonical", g.to_str().unwrap()],
    );
    assert!(!text(&o).0.contains("rewritten"));
    // An invalid file is refused and left as it was.
    let bad = write(
        tmp.path(),
        "bad.ron",
        &squeezed.replace("\"detail\"", "\"detial\""),
    );
    let before = std::fs::read_to_string(&bad).unwrap();
    fails(
        tmp.path(),
        &["validate", "--canonical", bad.to_str().unwrap()],
        2,
        &["detial"],
    );
    assert_eq!(std::fs::read_to_string(&bad).unwrap(), before);
}

#[test]
fn unknown_node_kind_names_file_line_and_node() {
    let tmp = tempfile::tempdir().unwrap();
    let g = bad_graph(tmp.path(), "kind: \"detail\"", "kind: \"detial\"");
    for cmd in ["run", "validate"] {
        fails(
            tmp.path(),
            &[cmd, &g],
            2,
            &["bad.ron:7:9", "node `detail`", "unknown node kind `detial`"],
        );
    }
    assert_no_files(&tmp.path().join("out"));
}

#[test]
fn unknown_and_mistyped_parameters() {
    let tmp = tempfile::tempdir().unwrap();
    let g = bad_graph(
        tmp.path(),
        "kind: \"detail\",",
        "kind: \"detail\",\n            params: { \"mod\": \"gradient\" },",
    );
    fails(
        tmp.path(),
        &["validate", &g],
        2,
        &[
            "bad.ron:9:23",
            "node `detail`",
            "no parameter `mod`",
            "(parameters: mode)",
        ],
    );
    let g = bad_graph(
        tmp.path(),
        "kind: \"detail\",",
        "kind: \"detail\",\n            params: { \"mode\": 3 },",
    );
    fails(
        tmp.path(),
        &["validate", &g],
        2,
        &[
            "bad.ron:9:23",
            "parameter `mode` expects one of \"brightness\", \"gradient\", got 3",
        ],
    );
}

#[test]
fn incompatible_link_names_both_ports() {
    let tmp = tempfile::tempdir().unwrap();
    let g = bad_graph(
        tmp.path(),
        "(\"lightness.l\", \"detail.gray\")",
        "(\"painting.image\", \"detail.gray\")",
    );
    fails(
        tmp.path(),
        &["run", &g],
        2,
        &["cannot link `painting.image` (Rgb) to `detail.gray` (Gray)"],
    );
}

#[test]
fn missing_required_input_and_unknown_port() {
    let tmp = tempfile::tempdir().unwrap();
    let g = bad_graph(
        tmp.path(),
        "        (\"lightness.l\", \"detail.gray\"),\n",
        "",
    );
    fails(
        tmp.path(),
        &["validate", &g],
        2,
        &[
            "node `detail`",
            "required input `gray` (Gray) is not connected",
        ],
    );
    let g = bad_graph(tmp.path(), "\"lightness.l\"", "\"lightness.lum\"");
    fails(
        tmp.path(),
        &["validate", &g],
        2,
        &[
            "`lab_lightness` has no output port `lum`",
            "(output ports: l)",
        ],
    );
}

#[test]
fn syntax_errors_have_a_position() {
    let tmp = tempfile::tempdir().unwrap();
    let g = bad_graph(
        tmp.path(),
        "at: (0, 0),\n        ),\n        \"lightness\"",
        "at: (0, 0),\n        \n        \"lightness\"",
    );
    fails(
        tmp.path(),
        &["validate", &g],
        2,
        &["bad.ron:", "RON syntax"],
    );
}

#[test]
fn editor_positions_must_be_finite() {
    let tmp = tempfile::tempdir().unwrap();
    for bad in ["at: (0, NaN)", "at: (inf, 0)", "at: (0, 1e7)"] {
        let g = bad_graph(tmp.path(), "at: (0, 0)", bad);
        let err = fails(
            tmp.path(),
            &["validate", &g],
            2,
            &[
                "bad.ron:",
                "editor position `at`",
                "expected finite numbers within",
            ],
        );
        let line = GOOD
            .replacen("at: (0, 0)", bad, 1)
            .lines()
            .position(|l| l.contains(bad));
        assert!(
            err.contains(&format!("bad.ron:{}:", line.unwrap() + 1)),
            "{bad}: {err}"
        );
    }
}

#[test]
fn a_name_holding_a_newline_still_gives_one_error_line() {
    let tmp = tempfile::tempdir().unwrap();
    let g = bad_graph(tmp.path(), "\"lightness.l\"", "\"light\\nness.l\"");
    let err = fails(
        tmp.path(),
        &["validate", &g],
        2,
        &["names no node `light\\nness`"],
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn graph_file_that_does_not_exist() {
    let tmp = tempfile::tempdir().unwrap();
    fails(
        tmp.path(),
        &["run", "missing.ron"],
        2,
        &["missing.ron", "cannot read the graph file"],
    );
}

#[test]
fn nodes_lists_every_kind_in_three_formats() {
    let tmp = tempfile::tempdir().unwrap();
    let (txt, _) = text(&rilievo(tmp.path(), &["nodes"]));
    let (md, _) = text(&rilievo(tmp.path(), &["nodes", "--markdown"]));
    let (json, _) = text(&rilievo(tmp.path(), &["nodes", "--json"]));
    let json: serde_json::Value = serde_json::from_str(&json).unwrap();
    for n in rilievo::nodes::ALL {
        assert!(txt.contains(&format!("{} — ", n.kind())));
        assert!(md.contains(&format!("| `{}` |", n.kind())));
        assert!(
            json.as_array()
                .unwrap()
                .iter()
                .any(|j| j["kind"] == n.kind())
        );
    }
}

#[test]
fn impossible_relief_sizes_fail_with_one_sentence_and_no_output() {
    let tmp = tempfile::tempdir().unwrap();
    let graph = default_graph();
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--set", "relief.depth_mm=0"],
            &["node `relief`", "`depth_mm` is 0 mm"],
        ),
        (
            &["--set", "relief.pitch_mm=500"],
            &[
                "node `relief`",
                "`pitch_mm` is 500 mm",
                "larger than the relief",
            ],
        ),
        (
            &[
                "--set",
                "mesh.mode=\"grid\"",
                "--set",
                "mesh.max_triangles=1000",
            ],
            &["node `mesh`", "`max_triangles` is 1000", "adaptive"],
        ),
    ];
    for (extra, needles) in cases {
        let mut args = vec!["run", &graph, "--scale", "0.1", "--out", "out"];
        args.extend_from_slice(extra);
        fails(tmp.path(), &args, 1, needles);
        assert_no_files(&tmp.path().join("out"));
    }
}

#[test]
fn a_point_frame_must_be_a_painting_size() {
    let tmp = tempfile::tempdir().unwrap();
    let g = bad_graph(
        tmp.path(),
        "    nodes: {",
        "    point_frame: (-3, 1080),\n    nodes: {",
    );
    fails(
        tmp.path(),
        &["validate", &g],
        2,
        &["bad.ron:", "point_frame (-3, 1080)", "pixels from 1 to 1e6"],
    );
}

/// A graph estimating Tabitha's vanishing point and drawing it
/// by an overlay; `vp` starts manual at a wrong point.
fn vp_graph(dir: &Path, extra_vp: bool) -> PathBuf {
    let painting = repo().join("assets/paintings/masolino_tabitha.jpeg");
    let (second, link) = if extra_vp {
        (
            "\"vp2\": (kind: \"vanishing_point\"),",
            "(\"lightness.l\", \"vp2.gray\"),",
        )
    } else {
        ("", "")
    };
    write(
        dir,
        "vp.ron",
        &format!(
            r#"(
    version: 1,
    inputs: {{ "painting": "{}" }},
    nodes: {{
        "painting": (kind: "load_image", params: {{ "path": "painting" }}),
        "lightness": (kind: "lab_lightness"),
        "vp": (kind: "vanishing_point", params: {{ "mode": "manual", "point": (10.0, 10.0) }}),
        {second}
        "overlay": (kind: "scene_overlay"),
    }},
    links: [
        ("painting.image", "lightness.rgb"),
        ("lightness.l", "vp.gray"),
        ("lightness.l", "overlay.gray"),
        ("vp.scene", "overlay.scene"),
        {link}
    ],
    outputs: {{ "scene.png": "overlay.file" }},
)"#,
            painting.display()
        ),
    )
}

/// `pin` estimates V at full resolution and writes it into the graph as a
/// manual point (the full-resolution estimate of the fresco, within 1 % of
/// the diagonal of the point the Tabitha graph pins by hand); `--dry-run`
/// leaves the file alone; a preview of the pinned graph draws V at the
/// point scaled; bad requests are one clear sentence and change nothing.
#[test]
fn pin_writes_the_full_resolution_estimate_into_the_graph() {
    let tmp = tempfile::tempdir().unwrap();
    let g = vp_graph(tmp.path(), false);
    let before = std::fs::read_to_string(&g).unwrap();
    let gs = g.to_str().unwrap();
    let o = rilievo(tmp.path(), &["pin", gs, "--dry-run"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("node `vp`: V at ("), "{out}");
    assert_eq!(std::fs::read_to_string(&g).unwrap(), before);

    let o = rilievo(tmp.path(), &["pin", gs]);
    assert!(o.status.success(), "{}", text(&o).1);
    let pinned = rilievo::graph::file::load(&g).unwrap();
    let vp = &pinned.nodes["vp"].params;
    assert_eq!(
        vp.get("mode"),
        Some(&rilievo_nodes::ParamValue::Text("manual".into()))
    );
    let Some(rilievo_nodes::ParamValue::Point([x, y])) = vp.get("point") else {
        panic!("{vp:?}")
    };
    let diag = 2112f64.hypot(1080.0);
    assert!(
        (x - 1164.0).hypot(y - 437.0) < 0.01 * diag,
        "pinned at ({x}, {y})"
    );
    // Everything else is as it was.
    assert_eq!(pinned.nodes.len(), 4);
    assert_eq!(pinned.links.len(), 4);

    // A quarter-scale run draws V at the pinned point, scaled.
    let out_dir = tmp.path().join("out");
    let o = rilievo(
        tmp.path(),
        &[
            "run",
            gs,
            "--scale",
            "0.25",
            "-q",
            "--out",
            out_dir.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", text(&o).1);
    let img = image::open(out_dir.join("scene.png")).unwrap().to_rgb8();
    let (px, py) = ((x * 0.25) as u32, (y * 0.25) as u32);
    assert_eq!(
        img.get_pixel(px, py).0,
        rilievo_nodes::scene_overlay::VP,
        "at ({px}, {py})"
    );

    // Bad requests.
    let after = std::fs::read_to_string(&g).unwrap();
    fails(
        tmp.path(),
        &["pin", gs, "--node", "lightness"],
        2,
        &[
            "node `lightness` is a `lab_lightness`",
            "only vanishing_point",
        ],
    );
    fails(
        tmp.path(),
        &["pin", gs, "--node", "nope"],
        2,
        &["no node `nope`"],
    );
    assert_eq!(std::fs::read_to_string(&g).unwrap(), after);
    // A featureless painting has no lines: an error, the file unchanged.
    let flat = tmp.path().join("flat.png");
    image::GrayImage::from_pixel(300, 200, image::Luma([128u8]))
        .save(&flat)
        .unwrap();
    fails(
        tmp.path(),
        &[
            "pin",
            gs,
            "--input",
            &format!("painting={}", flat.display()),
        ],
        1,
        &[
            "no vanishing point could be estimated",
            "nothing was pinned",
        ],
    );
    assert_eq!(std::fs::read_to_string(&g).unwrap(), after);
    let two = vp_graph(tmp.path(), true);
    let e = fails(
        tmp.path(),
        &["pin", two.to_str().unwrap()],
        2,
        &["choose one with --node"],
    );
    assert!(e.contains("vp, vp2"), "{e}");
}

/// `pin --candidate N` pins one of the other candidates a flagged estimate
/// lists: on Fra Angelico's Annunciation, where the estimate misses (the
/// angel's wing) and the second listed candidate is the window of the
/// loggia. A confident estimate lists none, so there is nothing to choose;
/// either way a bad N changes nothing.
#[test]
fn pin_a_listed_candidate() {
    let tmp = tempfile::tempdir().unwrap();
    let g = vp_graph(tmp.path(), false);
    let gs = g.to_str().unwrap();
    let fa = repo().join("nodes/tests/data/paintings/fra_angelico_annunciation_san_marco.jpg");
    let input = format!("painting={}", fa.display());
    let before = std::fs::read_to_string(&g).unwrap();
    // The graph as saved is the fresco's: a confident estimate, no candidates.
    fails(
        tmp.path(),
        &["pin", gs, "--candidate", "1"],
        2,
        &[
            "--candidate 1: the estimate",
            "lists no other candidates",
            "nothing was pinned",
        ],
    );
    fails(
        tmp.path(),
        &["pin", gs, "--input", &input, "--candidate", "0"],
        2,
        &["--candidate 0: the estimate lists candidates 1 to 5"],
    );
    fails(
        tmp.path(),
        &["pin", gs, "--input", &input, "--candidate", "9"],
        2,
        &[
            "--candidate 9: the estimate lists candidates 1 to 5",
            "nothing was pinned",
        ],
    );
    assert_eq!(std::fs::read_to_string(&g).unwrap(), before);
    let o = rilievo(
        tmp.path(),
        &["pin", gs, "--input", &input, "--candidate", "2"],
    );
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("node `vp`: candidate 2 at ("), "{out}");
    assert!(out.contains("other candidates"), "{out}");
    let pinned = rilievo::graph::file::load(&g).unwrap();
    let Some(rilievo_nodes::ParamValue::Point([x, y])) = pinned.nodes["vp"].params.get("point")
    else {
        panic!("{:?}", pinned.nodes["vp"].params)
    };
    // The reference of the painting tests, (965.3, 373.8), within 2 % of the
    // diagonal of the painting (1568×1138).
    let (w, h) = image::image_dimensions(&fa).unwrap();
    assert_eq!((w, h), (1568, 1138));
    let diag = f64::from(w).hypot(f64::from(h));
    assert!(
        (x - 965.3).hypot(y - 373.8) < 0.02 * diag,
        "pinned at ({x}, {y})"
    );
}

/// `ab` evaluates two versions of the Tabitha graph with one engine: the
/// sheet holds both renders and the difference, the metrics say how much
/// changed, and B recomputes only the nodes its change reaches. The same
/// version twice is identical and recomputes nothing; bad requests are one
/// sentence and write nothing.
#[test]
fn ab_compares_two_versions_and_recomputes_only_what_changed() {
    let tmp = tempfile::tempdir().unwrap();
    let graph = repo().join("graphs/tabitha.ron").display().to_string();
    let run = |extra: &[&str], dir: &str| {
        let out = tmp.path().join(dir);
        let out_s = out.to_str().unwrap().to_string();
        let mut args = vec!["ab", &graph, "--scale", "0.1", "-q", "--out", &out_s];
        args.extend_from_slice(extra);
        let o = rilievo(tmp.path(), &args);
        assert!(o.status.success(), "{}", text(&o).1);
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("ab.json")).unwrap()).unwrap();
        let png = image::open(out.join("ab.png")).unwrap().to_rgb8();
        (json, png)
    };
    let (m, png) = run(&["--a", "flat"], "flat");
    assert_eq!(png.dimensions(), (3 * 181 + 16, 93));
    assert_eq!(m["unit"], "mm");
    assert_eq!(m["port"], "relief.height");
    let d = &m["difference"];
    assert_eq!(d["identical"], false);
    assert!(d["max_abs"].as_f64().unwrap() > 1.0, "{d}");
    let recomputed: Vec<&str> = m["b"]["recomputed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        recomputed,
        ["blend", "relief"],
        "only what the variant reaches"
    );

    let (m, _) = run(
        &[
            "--a",
            "flat",
            "--b",
            "blend.detail=0",
            "--b",
            "blend.rough=0",
        ],
        "same",
    );
    assert_eq!(m["difference"]["identical"], true, "{m}");
    assert_eq!(m["difference"]["rms"], 0.0);
    assert_eq!(m["b"]["recomputed"].as_array().unwrap().len(), 0);

    let none = tmp.path().join("none");
    let n = none.to_str().unwrap();
    fails(
        tmp.path(),
        &["ab", &graph, "--out", n],
        2,
        &["give --a or --b"],
    );
    fails(
        tmp.path(),
        &["ab", &graph, "--a", "nope", "--out", n],
        2,
        &["--a nope", "variant"],
    );
    fails(
        tmp.path(),
        &[
            "ab",
            &graph,
            "--a",
            "flat",
            "--port",
            "lightness.l",
            "--out",
            n,
        ],
        2,
        &["--port lightness.l", "Height"],
    );
    assert!(!none.exists());
}
