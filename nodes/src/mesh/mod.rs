//! `mesh`: the closed solid a museum mills or prints (paper §2.5: "the
//! procedure allows the user to produce a STL file, ready to be manufactured
//! with reverse prototyping techniques or CNC milling machines").
//!
//! Input: a height map in mm at a known pitch (the `relief` node's outputs).
//! Output: a closed, 2-manifold, outward-oriented triangle mesh in mm — the top
//! surface, vertical side walls and a flat bottom at z = 0, the background
//! (height 0) lying `base_mm` above the bottom. Every top vertex sits exactly
//! on a height sample. Two ways to make the top:
//!
//! - `grid`: one vertex per sample, two triangles per cell (exact, large).
//! - `adaptive`: greedy insertion (Garland & Heckbert 1995) over a Delaunay
//!   triangulation, inserting the sample of largest vertical error until every
//!   sample lies within `max_error_mm` of the surface or the solid would
//!   exceed `max_triangles` ([`adaptive`], [`greedy`]); tiles in parallel with
//!   shared, pre-simplified borders, the same result for any thread count.
//!
//! [`validate()`](validate::validate) checks any mesh independently of these builders.

pub mod adaptive;
pub mod greedy;
pub mod solid;
pub mod validate;

use std::sync::Arc;

use crate::node::{
    EvalCtx, Inputs, Limits, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
    param_error,
};
use crate::raster::Raster;
use crate::value::{Mesh, PortType, Stat, Value};

pub use validate::{MeshReport, max_deviation, validate};

/// How the top surface is triangulated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshMode {
    /// One vertex per sample.
    Grid,
    /// Greedy insertion to a maximum height error.
    Adaptive,
}

/// The `mesh` node's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshOptions {
    /// Grid or adaptive.
    pub mode: MeshMode,
    /// Largest vertical distance between the top surface and any sample (adaptive), mm.
    pub max_error_mm: f64,
    /// Largest solid: an error in grid mode, a stopping rule in adaptive mode.
    pub max_triangles: u64,
    /// Thickness under the background (height 0), mm.
    pub base_mm: f64,
}

/// A solid and what it cost.
#[derive(Clone, Debug)]
pub struct BuiltMesh {
    /// The closed solid in mm.
    pub mesh: Mesh,
    /// Largest vertical distance of the top surface from the samples, mm.
    pub max_error_mm: f64,
    /// Triangles on the top surface.
    pub top_triangles: usize,
    /// Tiles the adaptive surface was computed in (1 for the grid).
    pub tiles: usize,
}

/// Builds the solid over `height_mm` (samples `pitch_mm` apart).
pub fn build_mesh(
    height_mm: &Raster<f32>,
    pitch_mm: f64,
    opts: &MeshOptions,
    limits: &Limits,
    progress: &(dyn Fn(f32) -> Result<(), NodeError> + Sync),
) -> Result<BuiltMesh, NodeError> {
    let (w, h) = height_mm.size();
    if !(pitch_mm.is_finite() && pitch_mm > 0.0) {
        return Err(NodeError::Input {
            port: "pitch_mm".into(),
            message: format!(
                "is {pitch_mm}, expected a positive sample spacing in mm (connect a relief node's \
                 `pitch_mm` output)"
            ),
        });
    }
    if w < 2 || h < 2 {
        return Err(NodeError::Input {
            port: "height".into(),
            message: format!("is {w}x{h} samples, a solid needs at least 2x2"),
        });
    }
    let bad = height_mm.data().iter().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        return Err(NodeError::Input {
            port: "height".into(),
            message: format!("has {bad} samples that are not finite numbers"),
        });
    }
    let lowest = height_mm
        .data()
        .iter()
        .copied()
        .fold(f32::INFINITY, f32::min);
    if f64::from(lowest) <= -opts.base_mm {
        return Err(param_error(
            "base_mm",
            format!(
                "is {} mm, but the lowest height is {lowest} mm: the top would reach the \
                 bottom; raise base_mm above {}",
                opts.base_mm, -lowest
            ),
        ));
    }
    if !(opts.max_error_mm.is_finite() && opts.max_error_mm > 0.0) {
        return Err(param_error(
            "max_error_mm",
            format!("is {}, expected a positive number of mm", opts.max_error_mm),
        ));
    }
    match opts.mode {
        MeshMode::Grid => {
            let tris = solid::grid_triangles(w, h);
            if tris > opts.max_triangles {
                return Err(NodeError::TooLarge(format!(
                    "parameter `max_triangles` is {}, but the grid solid of a {w}x{h} map has \
                     {tris} triangles: use mode \"adaptive\", a coarser pitch, or raise the limit",
                    opts.max_triangles
                )));
            }
            let bytes = 12 * (w as u64 * h as u64 + 2 * (w + h) as u64) + 12 * tris;
            if bytes > limits.max_alloc_bytes {
                return Err(NodeError::TooLarge(format!(
                    "the grid solid of a {w}x{h} map needs {} MiB, over the memory limit of {} \
                     MiB: use mode \"adaptive\" or a coarser pitch",
                    bytes >> 20,
                    limits.max_alloc_bytes >> 20
                )));
            }
            progress(0.1)?;
            let mesh = solid::grid_solid(height_mm, pitch_mm, opts.base_mm);
            Ok(BuiltMesh {
                top_triangles: 2 * (w - 1) * (h - 1),
                mesh,
                max_error_mm: 0.0,
                tiles: 1,
            })
        }
        MeshMode::Adaptive => {
            let s = adaptive::adaptive_surface(
                height_mm,
                opts.max_error_mm,
                opts.max_triangles,
                adaptive::TILE_SAMPLES,
                progress,
            )?;
            let mesh = solid::surface_solid(&s, height_mm, pitch_mm, opts.base_mm);
            Ok(BuiltMesh {
                top_triangles: s.triangles.len(),
                mesh,
                max_error_mm: s.max_error,
                tiles: s.tiles,
            })
        }
    }
}

/// The `mesh` node.
pub struct MeshNode;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "height",
        PortType::Height,
        "heights in mm above the base (a relief node's output)",
    ),
    PortSpec::new(
        "pitch_mm",
        PortType::Scalar,
        "spacing of the samples in mm (a relief node's output)",
    ),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "mesh",
    PortType::Mesh,
    "the closed solid in mm: top surface, side walls, flat bottom at z = 0",
)];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "mode",
        kind: ParamKind::Choice {
            default: "adaptive",
            choices: &["adaptive", "grid"],
        },
        doc: "adaptive: greedy insertion to max_error_mm; grid: one vertex per sample, two \
              triangles per cell",
    },
    ParamSpec {
        name: "max_error_mm",
        kind: ParamKind::Float {
            default: 0.05,
            min: 0.0001,
            max: 100.0,
            unit: "mm",
        },
        doc: "adaptive: largest vertical distance between the surface and any height sample",
    },
    ParamSpec {
        name: "max_triangles",
        kind: ParamKind::Int {
            default: 20_000_000,
            min: 18,
            max: 2_000_000_000,
            unit: "triangles",
        },
        doc: "largest solid: adaptive stops refining there (worst errors first); grid refuses \
              a larger mesh",
    },
    ParamSpec {
        name: "base_mm",
        kind: ParamKind::Float {
            default: 5.0,
            min: 0.1,
            max: 1_000.0,
            unit: "mm",
        },
        doc: "thickness of the solid under the background (height 0)",
    },
];

impl Node for MeshNode {
    fn kind(&self) -> &'static str {
        "mesh"
    }
    fn label(&self) -> &'static str {
        "Mesh"
    }
    fn category(&self) -> &'static str {
        "Output"
    }
    fn doc(&self) -> &'static str {
        "Turns a height map in mm into a closed, watertight solid (top surface, side walls, flat \
         bottom), either one vertex per sample or adaptively by greedy insertion (Garland & \
         Heckbert) to a maximum height error in mm and a triangle budget."
    }
    fn inputs(&self) -> &'static [PortSpec] {
        INPUTS
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUTPUTS
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn eval(
        &self,
        inputs: &Inputs<'_>,
        params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let h = inputs.height("height")?;
        let pitch = *inputs.scalar("pitch_mm")?;
        let opts = MeshOptions {
            mode: if params.text("mode")? == "grid" {
                MeshMode::Grid
            } else {
                MeshMode::Adaptive
            },
            max_error_mm: params.float("max_error_mm")?,
            max_triangles: params.int("max_triangles")?.max(0) as u64,
            base_mm: params.float("base_mm")?,
        };
        let progress = |f: f32| ctx.progress(f);
        let built = build_mesh(h, pitch, &opts, &ctx.limits, &progress)?;
        let (w, ht) = h.size();
        let m = &built.mesh;
        let zmax = m.vertices.iter().map(|v| v[2]).fold(0f32, f32::max);
        let (nt, nv) = (m.triangles.len() as i64, m.vertices.len() as i64);
        let size = format!(
            "{:.2} x {:.2} x {:.2}",
            (w - 1) as f64 * pitch,
            (ht - 1) as f64 * pitch,
            zmax
        );
        // Moved, not cloned: a grid solid can be hundreds of MB.
        Ok(Outputs::new(vec![Value::Mesh(Arc::new(built.mesh))])
            .with_stat("triangles", Stat::Int(nt))
            .with_stat("vertices", Stat::Int(nv))
            .with_stat("top_triangles", Stat::Int(built.top_triangles as i64))
            .with_stat("max_error_mm", Stat::Float(built.max_error_mm))
            .with_stat("tiles", Stat::Int(built.tiles as i64))
            .with_stat("size_mm", Stat::Text(size)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(_: f32) -> Result<(), NodeError> {
        Ok(())
    }

    fn opts(mode: MeshMode, max_error_mm: f64) -> MeshOptions {
        MeshOptions {
            mode,
            max_error_mm,
            max_triangles: u64::MAX,
            base_mm: 3.0,
        }
    }

    /// The relief field in mm: 0–8 mm.
    fn field(w: usize, h: usize, seed: u64) -> Raster<f32> {
        Raster::from_vec(w, h, rilievo_synth::relief_field(w, h, seed))
            .unwrap()
            .map(|z| z * 8.0)
    }

    fn check_solid(m: &Mesh, h: &Raster<f32>, pitch: f64, base: f64) -> MeshReport {
        let r = validate(m).unwrap_or_else(|e| panic!("invalid mesh: {e}"));
        let (w, ht) = h.size();
        let zmax = h.data().iter().copied().fold(0f32, f32::max);
        let want = [
            (w - 1) as f64 * pitch,
            (ht - 1) as f64 * pitch,
            base + f64::from(zmax),
        ];
        for i in 0..3 {
            assert!(
                (f64::from(r.size()[i]) - want[i]).abs() < 1e-3,
                "axis {i}: {:?} vs {want:?}",
                r.size()
            );
        }
        assert_eq!(r.min, [0.0; 3]);
        // Top vertices sit exactly on height samples.
        for v in m.vertices.iter().filter(|v| v[2] > 0.0) {
            let x = (f64::from(v[0]) / pitch).round();
            let y = (ht - 1) as f64 - (f64::from(v[1]) / pitch).round();
            assert!(
                (f64::from(v[0]) - x * pitch).abs() < 1e-3,
                "{v:?} is between samples"
            );
            let z = *h.at(x as usize, y as usize);
            assert_eq!(
                v[2],
                (base + f64::from(z)) as f32,
                "{v:?} is off its sample"
            );
        }
        r
    }

    #[test]
    fn grid_solid_is_valid_and_exact() {
        let h = field(40, 30, 1);
        let o = opts(MeshMode::Grid, 0.05);
        let b = build_mesh(&h, 0.5, &o, &Limits::default(), &ok).unwrap();
        check_solid(&b.mesh, &h, 0.5, 3.0);
        assert!(max_deviation(&b.mesh, &h, 0.5, 3.0).unwrap() < 1e-5);
        assert_eq!(b.mesh.triangles.len() as u64, solid::grid_triangles(40, 30));
    }

    #[test]
    fn flat_map_volume_is_a_box() {
        let h = Raster::filled(11, 6, 0.0f32);
        let b = build_mesh(
            &h,
            10.0,
            &opts(MeshMode::Grid, 0.1),
            &Limits::default(),
            &ok,
        )
        .unwrap();
        let r = validate(&b.mesh).unwrap();
        assert!((r.volume_mm3 - 100.0 * 50.0 * 3.0).abs() < 1e-2);
        let a = build_mesh(
            &h,
            10.0,
            &opts(MeshMode::Adaptive, 0.1),
            &Limits::default(),
            &ok,
        )
        .unwrap();
        let r = validate(&a.mesh).unwrap();
        assert!((r.volume_mm3 - 100.0 * 50.0 * 3.0).abs() < 1e-2);
        assert_eq!(a.top_triangles, 2);
    }

    #[test]
    fn adaptive_mesh_keeps_its_bound_and_is_watertight() {
        // Two tiles (the map is larger than one tile) and several bounds.
        let h = field(2400, 1100, 7);
        for e in [0.008, 0.08, 0.5] {
            let b = build_mesh(
                &h,
                0.3,
                &opts(MeshMode::Adaptive, e),
                &Limits::default(),
                &ok,
            )
            .unwrap();
            check_solid(&b.mesh, &h, 0.3, 3.0);
            let d = max_deviation(&b.mesh, &h, 0.3, 3.0).unwrap();
            assert!(d <= e + 1e-5, "error {e}: measured {d}");
            assert!(b.max_error_mm <= e && d <= b.max_error_mm + 1e-5);
            assert!(b.tiles > 1);
            // Far fewer triangles than the grid.
            assert!(
                b.mesh.triangles.len() * 20 < 2 * 2399 * 1099,
                "{}",
                b.mesh.triangles.len()
            );
        }
    }

    #[test]
    fn adaptive_mesh_honours_the_triangle_budget() {
        let h = field(300, 200, 2);
        let mut o = opts(MeshMode::Adaptive, 0.001);
        o.max_triangles = 5000;
        let b = build_mesh(&h, 1.0, &o, &Limits::default(), &ok).unwrap();
        check_solid(&b.mesh, &h, 1.0, 3.0);
        assert!(b.mesh.triangles.len() <= 5000 && b.mesh.triangles.len() > 4900);
        let d = max_deviation(&b.mesh, &h, 1.0, 3.0).unwrap();
        assert!(
            d > 0.001 && (d - b.max_error_mm).abs() < 1e-4,
            "{d} {}",
            b.max_error_mm
        );
    }

    #[test]
    fn a_framed_relief_meshes_into_a_valid_solid_of_the_requested_size() {
        use crate::relief::{ReliefSize, relief};
        let src = Raster::from_vec(300, 160, rilievo_synth::relief_field(300, 160, 5)).unwrap();
        let size = ReliefSize {
            width_mm: 200.0,
            height_mm: 0.0,
            depth_mm: 6.0,
            pitch_mm: 0.4,
            frame_mm: 8.0,
            frame_height_mm: 7.0,
        };
        let r = relief(&src, &size, 1.0, &Limits::default()).unwrap();
        for mode in [MeshMode::Adaptive, MeshMode::Grid] {
            let b = build_mesh(
                &r.height_mm,
                r.pitch_mm,
                &opts(mode, 0.02),
                &Limits::default(),
                &ok,
            )
            .unwrap();
            let rep = check_solid(&b.mesh, &r.height_mm, r.pitch_mm, 3.0);
            assert!((f64::from(rep.size()[0]) - 200.0).abs() < 1e-3);
            assert!(
                (f64::from(rep.max[2]) - 10.0).abs() < 1e-5,
                "the 7 mm rim on a 3 mm base"
            );
            let d = max_deviation(&b.mesh, &r.height_mm, r.pitch_mm, 3.0).unwrap();
            assert!(d <= 0.02 + 1e-5, "{d}");
        }
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let h = field(50, 40, 1);
        let l = Limits::default();
        let e = build_mesh(&h, 0.0, &opts(MeshMode::Grid, 0.1), &l, &ok).unwrap_err();
        assert!(e.to_string().contains("pitch_mm"), "{e}");
        let mut o = opts(MeshMode::Grid, 0.1);
        o.max_triangles = 1000;
        let e = build_mesh(&h, 1.0, &o, &l, &ok).unwrap_err();
        assert!(matches!(e, NodeError::TooLarge(_)));
        assert!(e.to_string().contains("max_triangles") && e.to_string().contains("adaptive"));
        let small = Limits {
            max_alloc_bytes: 10_000,
            ..l
        };
        let e = build_mesh(&h, 1.0, &opts(MeshMode::Grid, 0.1), &small, &ok).unwrap_err();
        assert!(e.to_string().contains("memory limit"), "{e}");
        let mut nan = h.clone();
        *nan.at_mut(3, 3) = f32::NAN;
        let e = build_mesh(&nan, 1.0, &opts(MeshMode::Adaptive, 0.1), &l, &ok).unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
        let deep = h.map(|z| z - 10.0);
        let e = build_mesh(&deep, 1.0, &opts(MeshMode::Adaptive, 0.1), &l, &ok).unwrap_err();
        assert!(e.to_string().contains("base_mm"), "{e}");
        let thin = Raster::filled(1, 10, 1.0f32);
        assert!(build_mesh(&thin, 1.0, &opts(MeshMode::Grid, 0.1), &l, &ok).is_err());
    }

    #[test]
    fn cancellation_stops_the_adaptive_mesh() {
        let h = field(400, 300, 1);
        let stop = |_: f32| Err(NodeError::Cancelled);
        let e = build_mesh(
            &h,
            1.0,
            &opts(MeshMode::Adaptive, 0.0001),
            &Limits::default(),
            &stop,
        )
        .unwrap_err();
        assert_eq!(e, NodeError::Cancelled);
    }
}
