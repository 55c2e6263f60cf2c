//! Every graph in `graphs/` loads, is in canonical form (writing it back
//! gives the same text), validates, and evaluates (at a small preview scale).
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use rilievo::engine::{Engine, EngineConfig, Request};
use rilievo::graph::file;

#[test]
fn every_graph_loads_round_trips_validates_and_evaluates() {
    let dir = common::repo().join("graphs");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("ron") {
            continue;
        }
        count += 1;
        let text = std::fs::read_to_string(&path).unwrap();
        let g = file::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            file::to_string(&g),
            text,
            "{} is not in canonical form",
            path.display()
        );
        let again = file::from_str(&file::to_string(&g), None, &g.base_dir).unwrap();
        assert_eq!(again, g);
        g.validate().unwrap();
        let engine = Engine::new(EngineConfig::default());
        let mut req = Request::new(&g);
        req.scale = 0.1;
        let e = engine.evaluate(&req).unwrap();
        assert!(e.ok(), "{}: {:?}", path.display(), e.errors());
        for variant in g.variants.keys() {
            let mut v = g.clone();
            v.apply_variant(variant).unwrap();
            let mut req = Request::new(&v);
            req.scale = 0.1;
            assert!(engine.evaluate(&req).unwrap().ok(), "variant {variant}");
        }
    }
    assert!(count >= 1);
}

#[test]
fn cycles_are_reported_with_their_nodes_and_position() {
    let text = r#"(
    version: 1,
    nodes: {
        "a": (
            kind: "t_sum",
            at: (0, 0),
        ),
        "b": (
            kind: "t_sum",
            at: (0, 0),
        ),
        "c": (
            kind: "t_sum",
            at: (0, 0),
        ),
    },
    links: [
        ("a.out", "b.a"),
        ("b.out", "a.a"),
        ("b.out", "c.a"),
    ],
)
"#;
    let e = file::from_str_with(
        text,
        Some(std::path::Path::new("cycle.ron")),
        std::path::Path::new("."),
        common::test_registry(),
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("cycle.ron:"), "{msg}");
    assert!(msg.contains("cycle through `a`, `b`"), "{msg}");
    assert!(!msg.contains("`c`"), "{msg}");
}
