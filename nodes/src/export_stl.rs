//! `export_stl`: a closed solid from a height map, as binary STL in
//! millimetres (paper §2.5: "the procedure allows the user to produce a STL
//! file, ready to be manufactured").
//!
//! The solid has a top surface with one vertex per pixel (two triangles per
//! pixel cell), four side walls down to a flat bottom at z = 0, and a bottom
//! fanned from its centre so that its edges meet the walls' exactly: every
//! edge is shared by two triangles with opposite orientation, so the mesh is
//! watertight by construction. Heights are mapped so that 0 sits at the base
//! thickness and the highest point at base + depth.

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec, Role,
    param_error,
};
use crate::raster::Raster;
use crate::value::{FileBlob, Mesh, PortType, Stat, Value};

/// Physical size of a solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidSize {
    /// Width along x in mm (the image's width).
    pub width_mm: f64,
    /// Relief depth in mm: the highest point rises this much above the base.
    pub depth_mm: f64,
    /// Base thickness in mm under the lowest (height 0) point.
    pub base_mm: f64,
}

/// A closed grid solid of `h` (at least 2×2 pixels).
pub fn grid_solid(h: &Raster<f32>, size: SolidSize) -> Result<Mesh, NodeError> {
    let (w, ht) = h.size();
    if w < 2 || ht < 2 {
        return Err(NodeError::Invalid(format!(
            "a solid needs a height map of at least 2x2 pixels, got {w}x{ht}"
        )));
    }
    let max = h
        .data()
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0f32, f32::max);
    let zscale = if max > 0.0 {
        size.depth_mm / f64::from(max)
    } else {
        0.0
    };
    let pitch = size.width_mm / (w - 1) as f64;
    let n_top = w * ht;
    let mut vertices: Vec<[f32; 3]> = vec![[0.0; 3]; n_top];
    vertices
        .par_chunks_mut(w)
        .zip(h.par_rows())
        .for_each(|(out, (y, row))| {
            let py = ((ht - 1 - y) as f64 * pitch) as f32;
            for (x, (v, &z)) in out.iter_mut().zip(row).enumerate() {
                let z = if z.is_finite() { z.max(0.0) } else { 0.0 };
                *v = [
                    (x as f64 * pitch) as f32,
                    py,
                    (size.base_mm + f64::from(z) * zscale) as f32,
                ];
            }
        });
    // Border loop of top vertices, counter-clockwise seen from above
    // (+z): along the bottom image row (y = 0 mm) left to right, up the
    // right column, right to left along the top row, down the left column.
    let idx = |x: usize, y: usize| (y * w + x) as u32;
    let mut border: Vec<u32> = Vec::with_capacity(2 * (w + ht));
    for x in 0..w - 1 {
        border.push(idx(x, ht - 1));
    }
    for y in (1..ht).rev() {
        border.push(idx(w - 1, y));
    }
    for x in (1..w).rev() {
        border.push(idx(x, 0));
    }
    for y in 0..ht - 1 {
        border.push(idx(0, y));
    }
    let base = vertices.len() as u32;
    for &b in &border {
        let [x, y, _] = vertices[b as usize];
        vertices.push([x, y, 0.0]);
    }
    let centre = vertices.len() as u32;
    vertices.push([
        (size.width_mm / 2.0) as f32,
        ((ht - 1) as f64 * pitch / 2.0) as f32,
        0.0,
    ]);

    let mut triangles: Vec<[u32; 3]> =
        Vec::with_capacity(2 * (w - 1) * (ht - 1) + 3 * border.len());
    // Top: image y grows downwards, mesh y upwards, so (x,y) → (x+1,y) → (x,y+1)
    // is clockwise from above; use the reverse order for an upward normal.
    let cells: Vec<[u32; 3]> = (0..ht - 1)
        .into_par_iter()
        .flat_map_iter(|y| {
            (0..w - 1).flat_map(move |x| {
                let (a, b, c, d) = (idx(x, y), idx(x + 1, y), idx(x, y + 1), idx(x + 1, y + 1));
                [[a, c, b], [b, c, d]]
            })
        })
        .collect();
    triangles.extend(cells);
    let n = border.len() as u32;
    for i in 0..n {
        let j = (i + 1) % n;
        let (t0, t1) = (border[i as usize], border[j as usize]);
        let (b0, b1) = (base + i, base + j);
        // Wall quad t0-t1 on top, b0-b1 below, facing outwards.
        triangles.push([t0, b0, b1]);
        triangles.push([t0, b1, t1]);
        // Bottom fan, facing down.
        triangles.push([centre, b1, b0]);
    }
    Ok(Mesh {
        vertices,
        triangles,
    })
}

/// Unit normal of a triangle (zero for a degenerate one).
pub fn triangle_normal(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> [f32; 3] {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 0.0 {
        n.map(|c| c / len)
    } else {
        [0.0; 3]
    }
}

/// Encodes `mesh` as binary STL with `header` (truncated or zero-padded to 80 bytes).
pub fn encode_stl(mesh: &Mesh, header: &[u8]) -> Result<Vec<u8>, NodeError> {
    let tris: Vec<stl_io::Triangle> = mesh
        .triangles
        .par_iter()
        .map(|t| {
            let v = t.map(|i| mesh.vertices[i as usize]);
            stl_io::Triangle {
                normal: stl_io::Vector::new(triangle_normal(v[0], v[1], v[2])),
                vertices: v.map(stl_io::Vector::new),
            }
        })
        .collect();
    let mut out = Vec::with_capacity(84 + 50 * tris.len());
    stl_io::write_stl(&mut out, tris.iter())
        .map_err(|e| NodeError::Invalid(format!("STL encoding failed: {e}")))?;
    let n = header.len().min(80);
    out[..n].copy_from_slice(&header[..n]);
    Ok(out)
}

/// The `export_stl` node.
pub struct ExportStl;

const INPUTS: &[PortSpec] = &[PortSpec::new("height", PortType::Height, "the relief")];
const OUTPUTS: &[PortSpec] = &[PortSpec::new("file", PortType::File, "binary STL in mm")];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "width_mm",
        kind: ParamKind::Float {
            default: 300.0,
            min: 1.0,
            max: 10_000.0,
            unit: "mm",
        },
        doc: "the solid's width; its height follows the image's aspect ratio",
    },
    ParamSpec {
        name: "depth_mm",
        kind: ParamKind::Float {
            default: 20.0,
            min: 0.0,
            max: 1_000.0,
            unit: "mm",
        },
        doc: "how far the highest point rises above the base",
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
    ParamSpec {
        name: "max_triangles",
        kind: ParamKind::Int {
            default: 50_000_000,
            min: 12,
            max: 2_000_000_000,
            unit: "triangles",
        },
        doc: "refuse to build a larger mesh (memory guard)",
    },
];

impl Node for ExportStl {
    fn kind(&self) -> &'static str {
        "export_stl"
    }
    fn label(&self) -> &'static str {
        "Export STL"
    }
    fn category(&self) -> &'static str {
        "Output"
    }
    fn doc(&self) -> &'static str {
        "Builds a closed, watertight solid from the height map — a top surface with one vertex \
         per pixel, side walls and a flat bottom — and writes it as binary STL in millimetres."
    }
    fn role(&self) -> Role {
        Role::Export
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
        let (w, ht) = h.size();
        let tris = 2 * (w.saturating_sub(1)) * (ht.saturating_sub(1)) + 6 * (w + ht);
        let max = params.int("max_triangles")?;
        if tris as i64 > max {
            return Err(param_error(
                "max_triangles",
                format!(
                    "is {max}, but a {w}x{ht} grid solid needs {tris} triangles: lower the \
                     resolution or raise the limit"
                ),
            ));
        }
        let size = SolidSize {
            width_mm: params.float("width_mm")?,
            depth_mm: params.float("depth_mm")?,
            base_mm: params.float("base_mm")?,
        };
        let mesh = grid_solid(h, size)?;
        ctx.progress(0.5)?;
        let bytes = encode_stl(&mesh, b"rilievo binary STL, millimetres")?;
        let blob = FileBlob {
            summary: format!(
                "binary STL, {} triangles, {:.1} x {:.1} mm",
                mesh.triangles.len(),
                size.width_mm,
                size.width_mm / (w - 1) as f64 * (ht - 1) as f64
            ),
            bytes,
            extension: "stl",
        };
        let n = mesh.triangles.len() as i64;
        Ok(Outputs::new(vec![Value::File(Arc::new(blob))]).with_stat("triangles", Stat::Int(n)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// Every directed edge appears once and its reverse once.
    fn assert_closed(mesh: &Mesh) {
        let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1, "edge {a}->{b} used {n} times");
            assert_eq!(edges.get(&(b, a)), Some(&1), "edge {a}->{b} has no twin");
        }
    }

    fn signed_volume(mesh: &Mesh) -> f64 {
        mesh.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize].map(f64::from));
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum()
    }

    #[test]
    fn grid_solid_is_closed_and_outward() {
        let h = Raster::from_fn(6, 4, |x, y| (x + y) as f32);
        let size = SolidSize {
            width_mm: 50.0,
            depth_mm: 10.0,
            base_mm: 2.0,
        };
        let m = grid_solid(&h, size).unwrap();
        assert_closed(&m);
        // Euler characteristic of a sphere: V - E + F = 2.
        let e = m.triangles.len() * 3 / 2;
        assert_eq!(
            m.vertices.len() as i64 - e as i64 + m.triangles.len() as i64,
            2
        );
        assert!(signed_volume(&m) > 0.0, "normals point inwards");
    }

    #[test]
    fn flat_map_volume_is_a_box() {
        let h = Raster::filled(11, 6, 0.0f32);
        let size = SolidSize {
            width_mm: 100.0,
            depth_mm: 10.0,
            base_mm: 3.0,
        };
        let m = grid_solid(&h, size).unwrap();
        assert!((signed_volume(&m) - 100.0 * 50.0 * 3.0).abs() < 1e-3);
    }

    #[test]
    fn stl_round_trips_through_stl_io() {
        let h = Raster::from_fn(5, 5, |x, _| x as f32);
        let size = SolidSize {
            width_mm: 40.0,
            depth_mm: 8.0,
            base_mm: 2.0,
        };
        let m = grid_solid(&h, size).unwrap();
        let bytes = encode_stl(&m, b"hdr").unwrap();
        assert_eq!(bytes.len(), 84 + 50 * m.triangles.len());
        assert_eq!(&bytes[..3], b"hdr");
        let back = stl_io::read_stl(&mut std::io::Cursor::new(bytes)).unwrap();
        assert_eq!(back.faces.len(), m.triangles.len());
        let zmax = back.vertices.iter().map(|v| v[2]).fold(0f32, f32::max);
        assert!((zmax - 10.0).abs() < 1e-4);
    }

    #[test]
    fn tiny_maps_are_refused() {
        let h = Raster::filled(1, 5, 0.0f32);
        let size = SolidSize {
            width_mm: 1.0,
            depth_mm: 1.0,
            base_mm: 1.0,
        };
        assert!(grid_solid(&h, size).is_err());
    }
}
