//! The node catalogue generated from the registry's specs: `rilievo nodes`
//! as text, Markdown (the README's node table) and JSON.

use std::fmt::Write as _;

use rilievo_nodes::{ALL, Node, ParamKind, ParamSpec};
use serde_json::{Value as Json, json};

use crate::graph::params::to_text;

fn default_text(p: &ParamSpec) -> String {
    match p.kind {
        ParamKind::Path => "(required)".to_string(),
        _ => to_text(&p.kind.default_value()),
    }
}

fn range_text(p: &ParamSpec) -> String {
    match p.kind {
        ParamKind::Float { min, max, unit, .. } => {
            format!("[{min}, {max}] {unit}").trim_end().to_string()
        }
        ParamKind::Int { min, max, unit, .. } => {
            format!("[{min}, {max}] {unit}").trim_end().to_string()
        }
        ParamKind::Choice { choices, .. } => choices.join(" | "),
        _ => p.kind.kind_name(),
    }
}

/// Plain text, one block per node.
pub fn text() -> String {
    let mut s = String::new();
    for n in ALL {
        let _ = writeln!(
            s,
            "{} — {} [{}, {}]",
            n.kind(),
            n.label(),
            n.category(),
            n.role().name()
        );
        let _ = writeln!(s, "  {}", n.doc());
        for p in n.inputs() {
            let opt = if p.optional { ", optional" } else { "" };
            let _ = writeln!(s, "  in   {} ({}{opt}): {}", p.name, p.ty, p.doc);
        }
        for p in n.outputs() {
            let _ = writeln!(s, "  out  {} ({}): {}", p.name, p.ty, p.doc);
        }
        for p in n.params() {
            let _ = writeln!(
                s,
                "  param {} = {} ({}): {}",
                p.name,
                default_text(p),
                range_text(p),
                p.doc
            );
        }
        s.push('\n');
    }
    s
}

fn md_escape(t: &str) -> String {
    t.replace('|', "\\|")
}

/// Markdown: a summary table and a section per node.
pub fn markdown() -> String {
    let mut s = String::from(
        "| node | category | inputs | outputs | what it does |\n|---|---|---|---|---|\n",
    );
    let ports = |ps: &[rilievo_nodes::PortSpec]| {
        ps.iter()
            .map(|p| format!("`{}`: {}", p.name, p.ty))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for n in ALL {
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {} | {} |",
            n.kind(),
            n.category(),
            ports(n.inputs()),
            ports(n.outputs()),
            md_escape(n.doc())
        );
    }
    s.push('\n');
    for n in ALL {
        if n.params().is_empty() {
            continue;
        }
        let _ = writeln!(
            s,
            "**`{}` parameters**\n\n| parameter | default | accepted | meaning |\n|---|---|---|---|",
            n.kind()
        );
        for p in n.params() {
            let _ = writeln!(
                s,
                "| `{}` | `{}` | {} | {} |",
                p.name,
                md_escape(&default_text(p)),
                md_escape(&range_text(p)),
                md_escape(p.doc)
            );
        }
        s.push('\n');
    }
    s
}

fn node_json(n: &dyn Node) -> Json {
    let ports = |ps: &[rilievo_nodes::PortSpec]| -> Vec<Json> {
        ps.iter()
            .map(|p| json!({"name": p.name, "type": p.ty.name(), "doc": p.doc, "optional": p.optional}))
            .collect()
    };
    let params: Vec<Json> = n
        .params()
        .iter()
        .map(|p| {
            let mut o = json!({
                "name": p.name,
                "kind": p.kind.kind_name(),
                "default": default_text(p),
                "accepted": p.kind.accepted(),
                "unit": p.kind.unit(),
                "doc": p.doc,
            });
            match p.kind {
                ParamKind::Float { min, max, .. } => {
                    o["min"] = json!(min);
                    o["max"] = json!(max);
                }
                ParamKind::Int { min, max, .. } => {
                    o["min"] = json!(min);
                    o["max"] = json!(max);
                }
                ParamKind::Choice { choices, .. } => o["choices"] = json!(choices),
                _ => {}
            }
            o
        })
        .collect();
    json!({
        "kind": n.kind(),
        "label": n.label(),
        "category": n.category(),
        "role": n.role().name(),
        "version": n.version(),
        "doc": n.doc(),
        "inputs": ports(n.inputs()),
        "outputs": ports(n.outputs()),
        "params": params,
    })
}

/// JSON: an array of node descriptions.
pub fn json() -> Json {
    Json::Array(ALL.iter().map(|n| node_json(*n)).collect())
}
