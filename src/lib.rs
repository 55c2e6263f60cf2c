//! # rilievo
//!
//! The application around [`rilievo_nodes`]: the graph model and its RON
//! files ([`graph`]), the content-keyed parallel evaluator ([`engine`]),
//! output writing and reports ([`output`], [`report`]), A/B comparison
//! sheets ([`ab`]) and the command line ([`cli`]). The binary in `main.rs` only calls [`cli::main`].
//!
//! Data flow: a graph file is parsed and validated into a [`graph::Graph`];
//! variants and `--set` edit it; [`engine::Engine::evaluate`] computes the
//! requested ports, reusing cached outputs whose content key is unchanged;
//! export nodes' file bytes are written atomically into the output folder.

pub mod ab;
pub mod catalog;
pub mod cli;
pub mod engine;
pub mod graph;
pub mod output;
pub mod report;

pub use rilievo_nodes as nodes;
