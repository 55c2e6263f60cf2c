//! Graph files in RON (SPEC §4): versioned, diff-friendly, one canonical
//! text form.
//!
//! Reading goes through a plain serde DTO (unknown fields are errors), then
//! every parameter is converted against its node's spec, so a file that
//! loads is well typed. Errors carry the file and the line and column: RON
//! syntax errors have their own position; for semantic errors (an unknown
//! kind, a bad parameter) the position of the offending key is found in the
//! text. Writing is hand-rolled so the layout is stable: keys sorted, one
//! item per line, floats in shortest round-trip form. [`to_string`] of a file
//! written by [`to_string`] is the same text, and every file in `graphs/`
//! is kept in that form (a test checks it).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::params::{from_ron, string_text, to_text};
use super::{
    Graph, GraphError, Link, NodeInstance, PortRef, Registry, split_target, unknown_kind,
    unknown_param,
};

/// The current graph file version.
pub const VERSION: u32 = 1;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GraphDto {
    version: u32,
    #[serde(default)]
    description: String,
    #[serde(default)]
    inputs: BTreeMap<String, String>,
    /// `(0, 0)` (the default) for none: RON would want `Some(...)` for an `Option`.
    #[serde(default)]
    point_frame: (f64, f64),
    nodes: BTreeMap<String, NodeDto>,
    #[serde(default)]
    links: Vec<(String, String)>,
    #[serde(default)]
    outputs: BTreeMap<String, String>,
    #[serde(default)]
    variants: BTreeMap<String, BTreeMap<String, ron::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NodeDto {
    kind: String,
    #[serde(default)]
    params: BTreeMap<String, ron::Value>,
    #[serde(default)]
    at: (f32, f32),
}

/// Largest |coordinate| of a node's editor position (canvas units): the
/// editor frames every node, so a position must be finite and not absurd.
pub const MAX_POSITION: f32 = 1e6;

/// Finds where keys are in the source text, for error positions.
struct Locator<'a> {
    text: &'a str,
}

impl Locator<'_> {
    /// Byte offset of `"key"` followed by a colon, searching from `from`.
    fn key(&self, key: &str, from: usize) -> Option<usize> {
        let needle = string_text(key);
        let mut start = from;
        while let Some(i) = self.text.get(start..)?.find(&needle) {
            let at = start + i;
            let rest = self.text[at + needle.len()..].trim_start();
            if rest.starts_with(':') {
                return Some(at);
            }
            start = at + needle.len();
        }
        None
    }

    /// Byte offset of the literal string `"s"` anywhere after `from`.
    fn string(&self, s: &str, from: usize) -> Option<usize> {
        self.text
            .get(from..)?
            .find(&string_text(s))
            .map(|i| from + i)
    }

    fn node(&self, id: &str) -> Option<usize> {
        let nodes = self.text.find("nodes").unwrap_or(0);
        self.key(id, nodes)
    }

    fn position(&self, offset: usize) -> (usize, usize) {
        let before = &self.text[..offset.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
        (line, col)
    }
}

/// Parses graph text with the standard registry; `file` names it in
/// errors, `base_dir` resolves relative paths.
pub fn from_str(text: &str, file: Option<&Path>, base_dir: &Path) -> Result<Graph, GraphError> {
    from_str_with(text, file, base_dir, Registry::standard())
}

/// Parses graph text whose kinds come from `registry`.
pub fn from_str_with(
    text: &str,
    file: Option<&Path>,
    base_dir: &Path,
    registry: Registry,
) -> Result<Graph, GraphError> {
    let loc = Locator { text };
    let with_pos = |mut e: GraphError, offset: Option<usize>| {
        e.file = file.map(Path::to_path_buf);
        e.position = offset.map(|o| loc.position(o));
        e
    };
    let dto: GraphDto = ron::from_str(text).map_err(|e| {
        let mut g = GraphError::new(None, format!("{} (RON syntax)", e.code));
        g.file = file.map(Path::to_path_buf);
        g.position = Some((e.span.start.line, e.span.start.col));
        g
    })?;
    if dto.version != VERSION {
        return Err(with_pos(
            GraphError::new(
                None,
                format!(
                    "graph file version {} is not supported (this rilievo reads version {VERSION})",
                    dto.version
                ),
            ),
            loc.key("version", 0).or_else(|| text.find("version")),
        ));
    }
    let (w, h) = dto.point_frame;
    let unset = w == 0.0 && h == 0.0;
    let size = |v: f64| (1.0..=1e6).contains(&v);
    let valid = unset || (size(w) && size(h));
    if !valid {
        return Err(with_pos(
            GraphError::new(
                None,
                format!(
                    "point_frame ({w}, {h}) is not a painting size: width and height must be \
                     pixels from 1 to 1e6 (or both 0 for none)"
                ),
            ),
            text.find("point_frame"),
        ));
    }
    let mut graph = Graph {
        description: dto.description,
        inputs: dto.inputs,
        point_frame: (!unset).then_some([w, h]),
        base_dir: base_dir.to_path_buf(),
        registry,
        ..Graph::default()
    };
    for (id, n) in dto.nodes {
        let at = loc.node(&id);
        let def = graph
            .registry
            .find(&n.kind)
            .ok_or_else(|| with_pos(GraphError::new(Some(&id), unknown_kind(&n.kind)), at))?;
        let mut inst = NodeInstance::new(&n.kind);
        if ![n.at.0, n.at.1].iter().all(|v| v.abs() <= MAX_POSITION) {
            let a_at = at.and_then(|a| loc.text.get(a..)?.find("at:").map(|i| a + i));
            return Err(with_pos(
                GraphError::new(
                    Some(&id),
                    format!(
                        "editor position `at` is ({}, {}); expected finite numbers within \
                         ±{MAX_POSITION}",
                        n.at.0, n.at.1
                    ),
                ),
                a_at,
            ));
        }
        inst.at = [n.at.0, n.at.1];
        for (name, value) in n.params {
            let p_at = at.and_then(|a| loc.key(&name, a));
            let spec = def
                .params()
                .iter()
                .find(|p| p.name == name)
                .ok_or_else(|| {
                    with_pos(GraphError::new(Some(&id), unknown_param(def, &name)), p_at)
                })?;
            let v = from_ron(&spec.kind, &value).map_err(|m| {
                with_pos(
                    GraphError::new(Some(&id), format!("parameter `{name}` {m}")),
                    p_at,
                )
            })?;
            inst.params.insert(name, v);
        }
        graph.nodes.insert(id, inst);
    }
    for (from, to) in dto.links {
        let l_at = loc.string(&from, 0);
        let parse = |t: &str| {
            PortRef::parse(t).ok_or_else(|| {
                with_pos(
                    GraphError::new(None, format!("link end `{t}` is not of the form node.port")),
                    l_at,
                )
            })
        };
        graph.links.push(Link {
            from: parse(&from)?,
            to: parse(&to)?,
        });
    }
    graph.links.sort();
    for (name, port) in dto.outputs {
        let o_at = loc.key(&name, text.find("outputs").unwrap_or(0));
        let p = PortRef::parse(&port).ok_or_else(|| {
            with_pos(
                GraphError::new(
                    None,
                    format!("output `{name}`: `{port}` is not of the form node.port"),
                ),
                o_at,
            )
        })?;
        graph.outputs.insert(name, p);
    }
    for (variant, sets) in dto.variants {
        let v_at = loc.key(&variant, text.find("variants").unwrap_or(0));
        let mut out = BTreeMap::new();
        for (target, value) in sets {
            let t_at = v_at.and_then(|a| loc.key(&target, a));
            let err = |m: String| {
                with_pos(
                    GraphError::new(None, format!("variant `{variant}`: {m}")),
                    t_at,
                )
            };
            let (node, param) = split_target(&target).map_err(|e| err(e.message))?;
            let def = graph
                .def(node)
                .ok_or_else(|| err(format!("`{target}` names no node `{node}`")))?;
            let spec = def
                .params()
                .iter()
                .find(|p| p.name == param)
                .ok_or_else(|| err(unknown_param(def, param)))?;
            let v = from_ron(&spec.kind, &value).map_err(|m| err(format!("`{target}` {m}")))?;
            out.insert(target, v);
        }
        graph.variants.insert(variant, out);
    }
    graph.validate().map_err(|e| {
        let offset = match &e.node {
            Some(n) => loc.node(n),
            None => None,
        };
        with_pos(e, offset)
    })?;
    Ok(graph)
}

/// Reads and parses a graph file.
pub fn load(path: &Path) -> Result<Graph, GraphError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        let mut g = GraphError::new(None, format!("cannot read the graph file ({e})"));
        g.file = Some(path.to_path_buf());
        g
    })?;
    let base = path
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let base = if base.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        base
    };
    from_str(&text, Some(path), &base)
}

fn coord_text(v: f32) -> String {
    if v.fract() == 0.0 && v.abs() < 1e7 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

/// The canonical text of a graph.
pub fn to_string(g: &Graph) -> String {
    let mut s = String::from("(\n");
    let _ = writeln!(s, "    version: {VERSION},");
    if !g.description.is_empty() {
        let _ = writeln!(s, "    description: {},", string_text(&g.description));
    }
    if !g.inputs.is_empty() {
        s.push_str("    inputs: {\n");
        for (k, v) in &g.inputs {
            let _ = writeln!(s, "        {}: {},", string_text(k), string_text(v));
        }
        s.push_str("    },\n");
    }
    if let Some([w, h]) = g.point_frame {
        let _ = writeln!(s, "    point_frame: ({w}, {h}),");
    }
    s.push_str("    nodes: {\n");
    for (id, n) in &g.nodes {
        let _ = writeln!(s, "        {}: (", string_text(id));
        let _ = writeln!(s, "            kind: {},", string_text(&n.kind));
        if !n.params.is_empty() {
            s.push_str("            params: {\n");
            for (k, v) in &n.params {
                let _ = writeln!(s, "                {}: {},", string_text(k), to_text(v));
            }
            s.push_str("            },\n");
        }
        let _ = writeln!(
            s,
            "            at: ({}, {}),",
            coord_text(n.at[0]),
            coord_text(n.at[1])
        );
        s.push_str("        ),\n");
    }
    s.push_str("    },\n");
    if !g.links.is_empty() {
        s.push_str("    links: [\n");
        for l in &g.links {
            let _ = writeln!(
                s,
                "        ({}, {}),",
                string_text(&l.from.to_string()),
                string_text(&l.to.to_string())
            );
        }
        s.push_str("    ],\n");
    }
    if !g.outputs.is_empty() {
        s.push_str("    outputs: {\n");
        for (k, p) in &g.outputs {
            let _ = writeln!(
                s,
                "        {}: {},",
                string_text(k),
                string_text(&p.to_string())
            );
        }
        s.push_str("    },\n");
    }
    if !g.variants.is_empty() {
        s.push_str("    variants: {\n");
        for (name, sets) in &g.variants {
            let _ = writeln!(s, "        {}: {{", string_text(name));
            for (k, v) in sets {
                let _ = writeln!(s, "            {}: {},", string_text(k), to_text(v));
            }
            s.push_str("        },\n");
        }
        s.push_str("    },\n");
    }
    s.push_str(")\n");
    s
}
