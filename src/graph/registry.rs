//! The set of node kinds a graph may use. The standard registry is
//! `rilievo_nodes::ALL`; tests and embedding applications can add their
//! own kinds without touching the engine.

use std::sync::Arc;

use rilievo_nodes::Node;

/// Node kinds by name, in menu order.
#[derive(Clone)]
pub struct Registry(Arc<[&'static dyn Node]>);

impl Registry {
    /// The standard registry (every node of `rilievo_nodes`).
    pub fn standard() -> Self {
        Self(rilievo_nodes::ALL.into())
    }

    /// The standard registry plus `extra` kinds (which take precedence).
    pub fn with(extra: &[&'static dyn Node]) -> Self {
        let mut all: Vec<&'static dyn Node> = extra.to_vec();
        all.extend(
            rilievo_nodes::ALL
                .iter()
                .filter(|n| !extra.iter().any(|e| e.kind() == n.kind())),
        );
        Self(all.into())
    }

    /// The node of kind `kind`.
    pub fn find(&self, kind: &str) -> Option<&'static dyn Node> {
        self.0.iter().copied().find(|n| n.kind() == kind)
    }

    /// Every kind, in menu order.
    pub fn nodes(&self) -> &[&'static dyn Node] {
        &self.0
    }
}

impl Default for Registry {
    fn default() -> Self {
        Self::standard()
    }
}

impl PartialEq for Registry {
    fn eq(&self, other: &Self) -> bool {
        self.0.len() == other.0.len()
            && self
                .0
                .iter()
                .zip(other.0.iter())
                .all(|(a, b)| a.kind() == b.kind())
    }
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.0.iter().map(|n| n.kind()))
            .finish()
    }
}
