//! # rilievo-nodes
//!
//! The pipeline steps of Furferi et al., "From 2D to 2.5D i.e. from painting
//! to tactile model" (Graphical Models 76(6), 2014), as nodes, and the value
//! types they exchange. This crate is pure and GUI-free: it knows nothing of
//! graphs, graph files, schedulers or windows, and reads no files (source
//! nodes receive the bytes the engine read and hashed).
//!
//! Module map:
//! - [`node`]: the contract — [`Node`], port and parameter specs as data,
//!   [`ParamValue`], [`EvalCtx`] (preview scale, limits, progress, cancellation),
//!   [`NodeError`].
//! - [`value`]: the closed [`Value`] enum and [`PortType`]; [`raster`]: the
//!   row-major grid every image-like value uses; [`scene`]: the perspective scene.
//! - [`resample`]: preview-scale resampling shared by the source nodes;
//!   [`check`]: input checks shared by nodes (matching sizes);
//!   [`plane_geometry`]: per-segment geometry seen from the vanishing point,
//!   shared by the scene nodes; [`segments`]: dense per-segment numbering
//!   shared by the volume nodes.
//! - One module per node, in pipeline order: [`load_image`],
//!   [`lab_lightness`], [`load_labels`], [`svg_labels`], [`auto_segment`],
//!   [`snap_outline`] (with the livewire core the editor uses),
//!   [`segment_ops`], [`albedo`], [`vanishing_point`], [`classify_planes`],
//!   [`plane_tree`], [`plane_gradients`], [`primitives`], [`inflate`],
//!   [`light`], [`sfs`], [`detail`], [`blend`], [`relief`], [`mesh`] (with its
//!   independent validator, [`mesh::validate()`]), [`export_stl`],
//!   [`export_height`], [`render_preview`], [`scene_overlay`].
//! - Segmentation helpers: [`filter`] (Gaussian blur), [`seg_metrics`]
//!   (boundary recall, under-segmentation error).
//! - [`testing`]: tiny inputs of every port type, for registry-wide tests.
//!
//! Adding a node: write `src/<kind>.rs` (a `//!` paragraph, the pure
//! algorithm as a public function, a unit struct implementing [`Node`], its
//! tests), then add one line to [`ALL`].

pub mod albedo;
pub mod auto_segment;
pub mod blend;
pub mod check;
pub mod classify_planes;
pub mod detail;
pub mod export_height;
pub mod export_stl;
pub mod filter;
pub mod inflate;
pub mod lab_lightness;
pub mod light;
pub mod load_image;
pub mod load_labels;
pub mod mesh;
pub mod node;
pub mod plane_geometry;
pub mod plane_gradients;
pub mod plane_tree;
pub mod primitives;
pub mod raster;
pub mod relief;
pub mod render_preview;
pub mod resample;
pub mod scene;
#[cfg(test)]
mod scene_fixtures;
pub mod scene_overlay;
pub mod seg_metrics;
pub mod segment_ops;
pub mod segments;
pub mod sfs;
pub mod snap_outline;
pub mod svg_labels;
pub mod testing;
pub mod value;
pub mod vanishing_point;

pub use node::{
    CancelToken, EvalCtx, Inputs, Limits, Node, NodeError, Outputs, ParamKind, ParamSpec,
    ParamValue, Params, PortSpec, Role, SourceFile,
};
pub use raster::Raster;
pub use value::{PortType, Value};

/// Every node kind, in pipeline order (also the editor's menu order).
pub const ALL: &[&dyn Node] = &[
    &load_image::LoadImage,
    &lab_lightness::LabLightness,
    &load_labels::LoadLabels,
    &svg_labels::SvgLabels,
    &auto_segment::AutoSegment,
    &snap_outline::SnapOutline,
    &segment_ops::SegmentOpsNode,
    &albedo::Albedo,
    &vanishing_point::VanishingPoint,
    &classify_planes::ClassifyPlanes,
    &plane_tree::PlaneTree,
    &plane_gradients::PlaneGradients,
    &primitives::Primitives,
    &inflate::Inflate,
    &light::Light,
    &sfs::Sfs,
    &detail::Detail,
    &blend::Blend,
    &relief::ReliefNode,
    &mesh::MeshNode,
    &export_stl::ExportStl,
    &export_height::ExportHeight,
    &render_preview::RenderPreview,
    &scene_overlay::SceneOverlay,
];

/// The node of kind `kind`.
pub fn find(kind: &str) -> Option<&'static dyn Node> {
    ALL.iter().copied().find(|n| n.kind() == kind)
}

#[cfg(test)]
mod registry_tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn kinds_are_unique_snake_case() {
        let mut seen = HashSet::new();
        for n in ALL {
            let k = n.kind();
            assert!(seen.insert(k), "duplicate kind {k}");
            assert!(
                !k.is_empty()
                    && k.chars()
                        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
                    && !k.starts_with('_'),
                "kind {k} is not snake_case"
            );
        }
    }

    #[test]
    fn every_node_is_documented() {
        for n in ALL {
            assert!(n.doc().len() > 40, "{}: doc too short", n.kind());
            assert!(!n.label().is_empty() && !n.category().is_empty());
            for p in n.inputs().iter().chain(n.outputs()) {
                assert!(!p.doc.is_empty(), "{}.{} has no doc", n.kind(), p.name);
            }
            for p in n.params() {
                assert!(!p.doc.is_empty(), "{}.{} has no doc", n.kind(), p.name);
            }
        }
    }

    #[test]
    fn port_and_param_names_are_unique() {
        for n in ALL {
            let mut seen = HashSet::new();
            for p in n.inputs() {
                assert!(
                    seen.insert(p.name),
                    "{}: duplicate input {}",
                    n.kind(),
                    p.name
                );
            }
            let mut seen = HashSet::new();
            for p in n.outputs() {
                assert!(
                    seen.insert(p.name),
                    "{}: duplicate output {}",
                    n.kind(),
                    p.name
                );
            }
            let mut seen = HashSet::new();
            for p in n.params() {
                assert!(
                    seen.insert(p.name),
                    "{}: duplicate param {}",
                    n.kind(),
                    p.name
                );
            }
        }
    }

    #[test]
    fn defaults_are_inside_their_ranges() {
        for n in ALL {
            for p in n.params() {
                let d = p.kind.default_value();
                if matches!(p.kind, ParamKind::Path) {
                    continue; // a path has no default: it must be bound
                }
                p.kind
                    .check(&d)
                    .unwrap_or_else(|e| panic!("{}.{} default {e}", n.kind(), p.name));
            }
        }
    }

    #[test]
    fn export_nodes_have_one_file_output_and_others_none() {
        for n in ALL {
            let files = n
                .outputs()
                .iter()
                .filter(|p| p.ty == PortType::File)
                .count();
            if n.role() == Role::Export {
                assert_eq!((files, n.outputs().len()), (1, 1), "{}", n.kind());
            } else {
                assert_eq!(files, 0, "{} is not an export node", n.kind());
            }
        }
    }

    #[test]
    fn every_node_evaluates_on_a_tiny_input() {
        for n in ALL {
            let out = testing::eval_tiny(*n)
                .unwrap_or_else(|e| panic!("{} failed on a tiny input: {e}", n.kind()));
            assert_eq!(out.values.len(), n.outputs().len(), "{}", n.kind());
            for (v, spec) in out.values.iter().zip(n.outputs()) {
                assert_eq!(v.port_type(), spec.ty, "{}.{}", n.kind(), spec.name);
            }
        }
    }
}
