//! The graph model: node instances with parameters, links between ports,
//! named inputs, outputs and variants. It is the source of truth that the
//! RON files ([`file`]), the engine and (later) the editor share.
//!
//! A [`Graph`] holds only what the user set: parameters left at their
//! default are absent and filled in at evaluation. Every mutation goes
//! through methods that keep it valid enough to evaluate; [`Graph::validate`]
//! checks the rest (types, cycles, dangling inputs) and names the node and
//! port of every problem.

pub mod file;
pub mod params;
mod registry;
mod validate;

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use rilievo_nodes::{Node, ParamValue};

pub use registry::Registry;

pub use validate::topo_order;

/// A port of a node instance, written `node.port`.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct PortRef {
    /// The node id.
    pub node: String,
    /// The port name.
    pub port: String,
}

impl PortRef {
    /// Parses `node.port` (the node id may not contain dots; the port may not).
    pub fn parse(text: &str) -> Option<Self> {
        let (node, port) = text.rsplit_once('.')?;
        (!node.is_empty() && !port.is_empty()).then(|| Self {
            node: node.to_string(),
            port: port.to_string(),
        })
    }
}

impl fmt::Display for PortRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.node, self.port)
    }
}

/// A link from an output port to an input port.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Link {
    /// The output.
    pub from: PortRef,
    /// The input.
    pub to: PortRef,
}

/// One node of a graph.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeInstance {
    /// The node kind (a registry key).
    pub kind: String,
    /// Parameters the user set; the others take their defaults.
    pub params: BTreeMap<String, ParamValue>,
    /// Position in the editor's canvas.
    pub at: [f32; 2],
}

impl NodeInstance {
    /// A node of `kind` with default parameters at the origin.
    pub fn new(kind: &str) -> Self {
        Self {
            kind: kind.to_string(),
            params: BTreeMap::new(),
            at: [0.0, 0.0],
        }
    }
}

/// A graph of node instances.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Graph {
    /// What the graph does.
    pub description: String,
    /// Named inputs → default path (relative to the graph file; empty: must be bound).
    pub inputs: BTreeMap<String, String>,
    /// The size `(w, h)` of the painting, in pixels, that the point parameters
    /// refer to. With it, points follow another copy of the painting (an
    /// enlargement, a master photograph) as they follow the preview scale;
    /// without it they are in the pixels of whatever file the graph runs on.
    pub point_frame: Option<[f64; 2]>,
    /// Node instances by id.
    pub nodes: BTreeMap<String, NodeInstance>,
    /// Links, kept sorted.
    pub links: Vec<Link>,
    /// Output file name (relative to the output folder) → the export port that makes it.
    pub outputs: BTreeMap<String, PortRef>,
    /// Variant name → `node.param` → value.
    pub variants: BTreeMap<String, BTreeMap<String, ParamValue>>,
    /// The folder relative paths are resolved against (the graph file's folder).
    pub base_dir: PathBuf,
    /// The node kinds this graph may use (the standard registry unless a test
    /// or an embedding application adds its own).
    pub registry: Registry,
}

/// A problem with a graph, naming where it is.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct GraphError {
    /// The graph file, when the graph came from one.
    pub file: Option<PathBuf>,
    /// 1-based line and column in that file, when known.
    pub position: Option<(usize, usize)>,
    /// The node involved, when there is one.
    pub node: Option<String>,
    /// What is wrong and what is accepted.
    pub message: String,
}

impl GraphError {
    /// An error about node `node` (or the graph as a whole).
    pub fn new(node: Option<&str>, message: impl Into<String>) -> Self {
        Self {
            file: None,
            position: None,
            node: node.map(str::to_string),
            message: message.into(),
        }
    }
}

impl fmt::Display for GraphError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{}", file.display())?;
            if let Some((l, c)) = self.position {
                write!(f, ":{l}:{c}")?;
            }
            f.write_str(": ")?;
        }
        if let Some(n) = &self.node {
            write!(f, "node `{}`: ", one_line(n))?;
        }
        f.write_str(&one_line(&self.message))
    }
}

/// `s` with its control characters escaped (`\n`, `\t`, `\u{1b}`…): a name
/// read from a file may hold a newline, and an error stays one line.
pub fn one_line(s: &str) -> std::borrow::Cow<'_, str> {
    if s.chars().any(char::is_control) {
        s.chars()
            .map(|c| {
                if c.is_control() {
                    c.escape_default().to_string()
                } else {
                    c.to_string()
                }
            })
            .collect::<String>()
            .into()
    } else {
        s.into()
    }
}

impl Graph {
    /// Adds a node, replacing any node with the same id.
    pub fn add_node(&mut self, id: &str, node: NodeInstance) {
        self.nodes.insert(id.to_string(), node);
    }

    /// Connects `from` (`node.port`) to `to`, replacing any link into `to`.
    pub fn connect(&mut self, from: &str, to: &str) -> Result<(), GraphError> {
        let parse = |t: &str| {
            PortRef::parse(t)
                .ok_or_else(|| GraphError::new(None, format!("`{t}` is not of the form node.port")))
        };
        let link = Link {
            from: parse(from)?,
            to: parse(to)?,
        };
        self.links.retain(|l| l.to != link.to);
        self.links.push(link);
        self.links.sort();
        Ok(())
    }

    /// Sets parameter `param` of node `node`, checking it against the node's spec.
    pub fn set_param(
        &mut self,
        node: &str,
        param: &str,
        value: ParamValue,
    ) -> Result<(), GraphError> {
        let inst = self.nodes.get_mut(node).ok_or_else(|| {
            GraphError::new(None, format!("there is no node `{node}` in the graph"))
        })?;
        let def = self
            .registry
            .find(&inst.kind)
            .ok_or_else(|| GraphError::new(Some(node), unknown_kind(&inst.kind)))?;
        let spec = def
            .params()
            .iter()
            .find(|p| p.name == param)
            .ok_or_else(|| GraphError::new(Some(node), unknown_param(def, param)))?;
        spec.kind
            .check(&value)
            .map_err(|m| GraphError::new(Some(node), format!("parameter `{param}` {m}")))?;
        inst.params.insert(param.to_string(), value);
        Ok(())
    }

    /// The value of `param` of `node`, explicit or default.
    pub fn param(&self, node: &str, param: &str) -> Option<ParamValue> {
        let inst = self.nodes.get(node)?;
        inst.params.get(param).cloned().or_else(|| {
            self.def(node)?
                .params()
                .iter()
                .find(|p| p.name == param)
                .map(|p| p.kind.default_value())
        })
    }

    /// Applies variant `name`'s settings.
    pub fn apply_variant(&mut self, name: &str) -> Result<(), GraphError> {
        let sets = self.variants.get(name).cloned().ok_or_else(|| {
            let known: Vec<&str> = self.variants.keys().map(String::as_str).collect();
            GraphError::new(
                None,
                format!(
                    "there is no variant `{name}` (variants: {})",
                    if known.is_empty() {
                        "none".to_string()
                    } else {
                        known.join(", ")
                    }
                ),
            )
        })?;
        for (target, value) in sets {
            let (node, param) = split_target(&target)?;
            self.set_param(node, param, value)?;
        }
        Ok(())
    }

    /// The definition of node `id`'s kind.
    pub fn def(&self, id: &str) -> Option<&'static dyn Node> {
        self.registry.find(&self.nodes.get(id)?.kind)
    }

    /// The link feeding input `to`, if any.
    pub fn link_into(&self, to: &PortRef) -> Option<&Link> {
        self.links.iter().find(|l| &l.to == to)
    }

    /// Resolves a `Path` parameter's value: a graph input's name (bound by
    /// `bindings` or its default) or a path relative to the graph's folder.
    pub fn resolve_path(
        &self,
        value: &str,
        bindings: &BTreeMap<String, PathBuf>,
    ) -> Result<PathBuf, String> {
        if let Some(bound) = bindings.get(value) {
            return Ok(bound.clone());
        }
        if let Some(default) = self.inputs.get(value) {
            if default.is_empty() {
                return Err(format!(
                    "graph input `{value}` is not bound: pass --input {value}=PATH"
                ));
            }
            return Ok(self.base_dir.join(default));
        }
        if value.is_empty() {
            return Err("has no file: give a graph input's name or a path".to_string());
        }
        Ok(self.base_dir.join(value))
    }
}

/// Splits `node.param` at its last dot.
pub fn split_target(target: &str) -> Result<(&str, &str), GraphError> {
    target
        .rsplit_once('.')
        .filter(|(n, p)| !n.is_empty() && !p.is_empty())
        .ok_or_else(|| GraphError::new(None, format!("`{target}` is not of the form node.param")))
}

/// The message for an unknown parameter, listing the known ones.
pub fn unknown_param(def: &dyn Node, param: &str) -> String {
    let known: Vec<&str> = def.params().iter().map(|p| p.name).collect();
    format!(
        "`{}` has no parameter `{param}` (parameters: {})",
        def.kind(),
        if known.is_empty() {
            "none".to_string()
        } else {
            known.join(", ")
        }
    )
}

/// The message for an unknown kind.
pub fn unknown_kind(kind: &str) -> String {
    format!("unknown node kind `{kind}` (`rilievo nodes` lists the kinds)")
}

/// True when `name` is a safe output file name: relative, no `..`.
pub fn is_safe_output_name(name: &str) -> bool {
    let p = Path::new(name);
    !name.is_empty()
        && p.is_relative()
        && p.components()
            .all(|c| matches!(c, std::path::Component::Normal(_)))
}
