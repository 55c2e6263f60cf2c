//! The docs stay true: the README opens with the two set-up commands that
//! CI runs, and docs/NODES.md is the current node catalogue.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

#[test]
fn readme_has_the_two_commands_and_ci_runs_the_test_command() {
    let readme = std::fs::read_to_string(common::repo().join("README.md")).unwrap();
    let ci = std::fs::read_to_string(common::repo().join(".ci/run")).unwrap();
    let block = readme
        .split("```sh\n")
        .nth(1)
        .unwrap()
        .split("```")
        .next()
        .unwrap();
    let lines: Vec<&str> = block.lines().collect();
    assert_eq!(lines.len(), 2, "{block}");
    assert!(lines[0].starts_with("cargo run --release -- run graphs/tabitha.ron --out "));
    assert!(
        ci.lines().any(|l| l.trim() == lines[1]),
        "CI does not run `{}`",
        lines[1]
    );
}

#[test]
fn nodes_md_is_current() {
    let md = std::fs::read_to_string(common::repo().join("docs/NODES.md")).unwrap();
    assert_eq!(
        md,
        rilievo::catalog::markdown(),
        "regenerate with `cargo run -q -- nodes --markdown > docs/NODES.md`"
    );
}
