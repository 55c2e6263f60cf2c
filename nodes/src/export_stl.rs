//! `export_stl`: a mesh as binary STL in millimetres (paper §2.5: "the
//! procedure allows the user to produce a STL file, ready to be manufactured
//! with reverse prototyping techniques or CNC milling machines").
//!
//! Binary STL: an 80-byte header, a little-endian `u32` triangle count, then
//! 50 bytes per triangle (unit normal, three vertices, all `f32`, and a zero
//! attribute word). The header reads `rilievo <hex> mm`, where `<hex>` is the
//! node's content key ([`EvalCtx::content_key`]): a hash of the whole graph
//! upstream of the file (parameters, input files, preview scale), the same key
//! the run report lists, so a milled relief can be traced to the graph that
//! made it. The records are written in parallel chunks straight into the
//! output buffer; the engine then writes it through a rename.

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{EvalCtx, Inputs, Node, NodeError, Outputs, ParamSpec, Params, PortSpec, Role};
use crate::value::{FileBlob, Mesh, PortType, Stat, Value};

/// Bytes of one triangle record.
pub const RECORD: usize = 50;

/// The STL header for a content key: `rilievo <64 hex digits> mm`, or
/// `rilievo (no graph key) mm` outside the engine.
pub fn header(key: Option<[u8; 32]>) -> String {
    match key {
        Some(k) => {
            let hex: String = k.iter().map(|b| format!("{b:02x}")).collect();
            format!("rilievo {hex} mm")
        }
        None => "rilievo (no graph key) mm".to_string(),
    }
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

/// Encodes `mesh` as binary STL; `header` is truncated or zero-padded to 80
/// bytes. `max_bytes` guards the allocation.
pub fn encode_stl(mesh: &Mesh, header: &[u8], max_bytes: u64) -> Result<Vec<u8>, NodeError> {
    let n = mesh.triangles.len();
    let count = u32::try_from(n).map_err(|_| {
        NodeError::TooLarge(format!(
            "{n} triangles do not fit a binary STL (at most {})",
            u32::MAX
        ))
    })?;
    let bytes = 84 + RECORD as u64 * n as u64;
    if bytes > max_bytes {
        return Err(NodeError::TooLarge(format!(
            "the STL of {n} triangles would take {} MiB, over the memory limit of {} MiB: use \
             the mesh node's adaptive mode or a lower max_triangles",
            bytes >> 20,
            max_bytes >> 20
        )));
    }
    let nv = mesh.vertices.len();
    if let Some(t) = mesh
        .triangles
        .par_iter()
        .find_any(|t| t.iter().any(|&i| i as usize >= nv))
    {
        return Err(NodeError::Input {
            port: "mesh".into(),
            message: format!("has a triangle {t:?} that indexes past its {nv} vertices"),
        });
    }
    // Zeroed memory comes fresh from the system; the parallel pass below is
    // the first to touch its pages, so page faults are spread over threads.
    let mut out = vec![0u8; bytes as usize];
    let h = header.len().min(80);
    out[..h].copy_from_slice(&header[..h]);
    out[80..84].copy_from_slice(&count.to_le_bytes());
    const CHUNK: usize = 16 * 1024;
    out[84..]
        .par_chunks_mut(RECORD * CHUNK)
        .zip(mesh.triangles.par_chunks(CHUNK))
        .for_each(|(buf, tris)| {
            for (rec, t) in buf.chunks_exact_mut(RECORD).zip(tris) {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
                let n = triangle_normal(a, b, c);
                for (k, v) in [n, a, b, c].iter().enumerate() {
                    for (j, x) in v.iter().enumerate() {
                        let o = 12 * k + 4 * j;
                        rec[o..o + 4].copy_from_slice(&x.to_le_bytes());
                    }
                }
            }
        });
    Ok(out)
}

/// The `export_stl` node.
pub struct ExportStl;

const INPUTS: &[PortSpec] = &[PortSpec::new(
    "mesh",
    PortType::Mesh,
    "the closed solid in mm",
)];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "file",
    PortType::File,
    "binary STL in mm; the header carries the graph's content key",
)];
const PARAMS: &[ParamSpec] = &[];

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
        "Writes a mesh as binary STL in millimetres; the 80-byte header reads `rilievo <key> mm`, \
         the content key of the graph upstream, so a relief can be traced to the graph that made it."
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
        _params: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let mesh = inputs.mesh("mesh")?;
        let head = header(ctx.content_key());
        let bytes = encode_stl(mesh, head.as_bytes(), ctx.limits.max_alloc_bytes)?;
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for v in &mesh.vertices {
            for i in 0..3 {
                lo[i] = lo[i].min(v[i]);
                hi[i] = hi[i].max(v[i]);
            }
        }
        let size = [0, 1, 2].map(|i| if hi[i] >= lo[i] { hi[i] - lo[i] } else { 0.0 });
        let blob = FileBlob {
            summary: format!(
                "binary STL, {} triangles, {:.1} x {:.1} x {:.1} mm, {}",
                mesh.triangles.len(),
                size[0],
                size[1],
                size[2],
                &head[..head.len().min(20)]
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
    use crate::mesh::{MeshMode, MeshOptions, build_mesh, validate};
    use crate::node::{CancelToken, Limits};
    use crate::raster::Raster;

    fn solid() -> Mesh {
        let h = Raster::from_fn(9, 7, |x, y| ((x * y) % 5) as f32 * 0.7);
        let o = MeshOptions {
            mode: MeshMode::Adaptive,
            max_error_mm: 0.01,
            max_triangles: u64::MAX,
            base_mm: 2.0,
        };
        build_mesh(&h, 2.5, &o, &Limits::default(), &|_| Ok(()))
            .unwrap()
            .mesh
    }

    #[test]
    fn stl_round_trips_through_stl_io() {
        let m = solid();
        validate(&m).unwrap();
        let bytes = encode_stl(&m, header(Some([0xab; 32])).as_bytes(), u64::MAX).unwrap();
        assert_eq!(bytes.len(), 84 + 50 * m.triangles.len());
        let head = std::str::from_utf8(&bytes[..75]).unwrap();
        assert_eq!(head, format!("rilievo {} mm", "ab".repeat(32)));
        assert!(bytes[75..80].iter().all(|&b| b == 0));
        let back = stl_io::read_stl(&mut std::io::Cursor::new(&bytes)).unwrap();
        assert_eq!(back.faces.len(), m.triangles.len());
        // stl_io merges equal positions: the same vertex count, the same solid.
        assert_eq!(back.vertices.len(), m.vertices.len());
        back.validate().unwrap();
        for (f, t) in back.faces.iter().zip(&m.triangles) {
            let want = triangle_normal(
                m.vertices[t[0] as usize],
                m.vertices[t[1] as usize],
                m.vertices[t[2] as usize],
            );
            for i in 0..3 {
                assert_eq!(back.vertices[f.vertices[i]].0, m.vertices[t[i] as usize]);
                assert!((f.normal.0[i] - want[i]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn the_header_carries_the_content_key() {
        let cancel = CancelToken::new();
        let progress = |_: f32| {};
        let ctx =
            EvalCtx::new(1.0, Limits::default(), &cancel, &progress).with_content_key([0x5c; 32]);
        let values = vec![Some(Value::Mesh(Arc::new(solid())))];
        let files = Default::default();
        let out = ExportStl
            .eval(
                &Inputs::new(INPUTS, &values),
                &Params::new(PARAMS, &[], &files),
                &ctx,
            )
            .unwrap();
        let Value::File(f) = &out.values[0] else {
            panic!()
        };
        assert!(
            f.bytes
                .starts_with(format!("rilievo {}", "5c".repeat(32)).as_bytes())
        );
        assert_eq!(f.extension, "stl");
    }

    #[test]
    fn bad_meshes_and_budgets_are_errors() {
        let mut m = solid();
        assert!(matches!(
            encode_stl(&m, b"", 1000),
            Err(NodeError::TooLarge(msg)) if msg.contains("memory limit")
        ));
        m.triangles[0][1] = 10_000;
        let e = encode_stl(&m, b"", u64::MAX).unwrap_err();
        assert!(e.to_string().contains("indexes past"), "{e}");
    }
}
