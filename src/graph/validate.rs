//! Checks that a graph can be evaluated: known kinds and parameters, links
//! between existing ports of equal type, every required input connected,
//! outputs that name export ports, variants that name real parameters, and
//! no cycles. Each error names the node and port or parameter.

use std::collections::{BTreeMap, HashMap};

use petgraph::algo::{tarjan_scc, toposort};
use petgraph::graph::{DiGraph, NodeIndex};
use rilievo_nodes::{PortType, Role};

use super::{Graph, GraphError, is_safe_output_name, split_target, unknown_kind, unknown_param};

impl Graph {
    /// Checks the whole graph; the first problem found (in a stable order) is returned.
    pub fn validate(&self) -> Result<(), GraphError> {
        for (id, inst) in &self.nodes {
            if id.is_empty() || id.contains('.') {
                return Err(GraphError::new(
                    Some(id),
                    "node ids must be non-empty and contain no dot",
                ));
            }
            let def = self
                .registry
                .find(&inst.kind)
                .ok_or_else(|| GraphError::new(Some(id), unknown_kind(&inst.kind)))?;
            for (name, value) in &inst.params {
                let spec = def
                    .params()
                    .iter()
                    .find(|p| p.name == name)
                    .ok_or_else(|| GraphError::new(Some(id), unknown_param(def, name)))?;
                spec.kind
                    .check(value)
                    .map_err(|m| GraphError::new(Some(id), format!("parameter `{name}` {m}")))?;
            }
        }
        let mut fed: HashMap<(&str, &str), &super::Link> = HashMap::new();
        for link in &self.links {
            let from_ty = self.port_type(&link.from.node, &link.from.port, false)?;
            let to_ty = self.port_type(&link.to.node, &link.to.port, true)?;
            if from_ty != to_ty {
                return Err(GraphError::new(
                    Some(&link.to.node),
                    format!(
                        "cannot link `{}` ({from_ty}) to `{}` ({to_ty}): the port types differ",
                        link.from, link.to
                    ),
                ));
            }
            if let Some(other) = fed.insert((&link.to.node, &link.to.port), link) {
                return Err(GraphError::new(
                    Some(&link.to.node),
                    format!(
                        "input `{}` is linked twice (from `{}` and `{}`)",
                        link.to, other.from, link.from
                    ),
                ));
            }
        }
        for id in self.nodes.keys() {
            let def = self.def(id).expect("kinds were checked above");
            for p in def.inputs() {
                if !p.optional && !fed.contains_key(&(id.as_str(), p.name)) {
                    return Err(GraphError::new(
                        Some(id),
                        format!("required input `{}` ({}) is not connected", p.name, p.ty),
                    ));
                }
            }
        }
        for (name, port) in &self.outputs {
            if !is_safe_output_name(name) {
                return Err(GraphError::new(
                    None,
                    format!(
                        "output `{name}` must be a relative file name inside the output folder"
                    ),
                ));
            }
            let ty = self.port_type(&port.node, &port.port, false)?;
            let role = self.def(&port.node).map(|d| d.role());
            if ty != PortType::File || role != Some(Role::Export) {
                return Err(GraphError::new(
                    Some(&port.node),
                    format!(
                        "output `{name}` must name the `file` port of an export node \
                         (such as export_height or export_stl), not `{port}` ({ty})"
                    ),
                ));
            }
        }
        for (variant, sets) in &self.variants {
            for (target, value) in sets {
                let ctx = |m: String| GraphError::new(None, format!("variant `{variant}`: {m}"));
                let (node, param) = split_target(target).map_err(|e| ctx(e.message))?;
                let def = self
                    .def(node)
                    .ok_or_else(|| ctx(format!("`{target}` names no node `{node}`")))?;
                let spec = def
                    .params()
                    .iter()
                    .find(|p| p.name == param)
                    .ok_or_else(|| ctx(unknown_param(def, param)))?;
                spec.kind
                    .check(value)
                    .map_err(|m| ctx(format!("`{target}` {m}")))?;
            }
        }
        topo_order(self).map(|_| ())
    }

    /// The type of port `port` of `node` (an input when `input`).
    pub fn port_type(&self, node: &str, port: &str, input: bool) -> Result<PortType, GraphError> {
        let inst = self.nodes.get(node).ok_or_else(|| {
            GraphError::new(None, format!("a link or output names no node `{node}`"))
        })?;
        let def = self
            .registry
            .find(&inst.kind)
            .ok_or_else(|| GraphError::new(Some(node), unknown_kind(&inst.kind)))?;
        let ports = if input { def.inputs() } else { def.outputs() };
        ports
            .iter()
            .find(|p| p.name == port)
            .map(|p| p.ty)
            .ok_or_else(|| {
                let names: Vec<&str> = ports.iter().map(|p| p.name).collect();
                GraphError::new(
                    Some(node),
                    format!(
                        "`{}` has no {} port `{port}` ({} ports: {})",
                        def.kind(),
                        if input { "input" } else { "output" },
                        if input { "input" } else { "output" },
                        if names.is_empty() {
                            "none".to_string()
                        } else {
                            names.join(", ")
                        }
                    ),
                )
            })
    }
}

/// Node ids in an evaluation order (dependencies first; ties by id), or the
/// nodes of a cycle.
pub fn topo_order(graph: &Graph) -> Result<Vec<String>, GraphError> {
    let mut g: DiGraph<&str, ()> = DiGraph::new();
    let mut index: BTreeMap<&str, NodeIndex> = BTreeMap::new();
    for id in graph.nodes.keys() {
        index.insert(id, g.add_node(id));
    }
    for l in &graph.links {
        if let (Some(&a), Some(&b)) = (
            index.get(l.from.node.as_str()),
            index.get(l.to.node.as_str()),
        ) {
            g.add_edge(a, b, ());
        }
    }
    match toposort(&g, None) {
        Ok(order) => Ok(order.into_iter().map(|i| g[i].to_string()).collect()),
        Err(cycle) => {
            let culprit = cycle.node_id();
            let mut members: Vec<&str> = tarjan_scc(&g)
                .into_iter()
                .find(|scc| scc.contains(&culprit))
                .unwrap_or_default()
                .into_iter()
                .map(|i| g[i])
                .collect();
            members.sort_unstable();
            if members.is_empty() {
                members.push(g[culprit]);
            }
            Err(GraphError::new(
                Some(g[culprit]),
                format!(
                    "the graph has a cycle through {}: links must not loop back",
                    members
                        .iter()
                        .map(|m| format!("`{m}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ))
        }
    }
}
