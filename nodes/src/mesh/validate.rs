//! An independent check of a closed solid, used by the tests of every node
//! that makes a mesh: it shares no code with the mesh builders.
//!
//! [`validate`] accepts a mesh only when it is a closed, 2-manifold,
//! consistently outward-oriented surface of genus 0: every index in range;
//! no degenerate (repeated index or zero area) or duplicate triangle; no two
//! vertices at the same position; every vertex used; every directed edge used
//! once and its reverse once (each edge shared by exactly two triangles with
//! opposite orientation); the triangles around each vertex form a single fan;
//! one connected piece; Euler characteristic V − E + F = 2; positive signed
//! volume (normals point outwards). [`max_deviation`] measures how far a
//! solid's top surface lies from the height samples it was made from.

use std::collections::HashMap;

use crate::raster::Raster;
use crate::value::Mesh;

/// What [`validate`] measured on a valid mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshReport {
    /// Vertices (all used).
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Edges (each shared by two triangles).
    pub edges: usize,
    /// V − E + F (2 for a sphere-like solid).
    pub euler: i64,
    /// Enclosed volume in mm³ (positive: outward normals).
    pub volume_mm3: f64,
    /// Smallest corner of the bounding box, mm.
    pub min: [f32; 3],
    /// Largest corner of the bounding box, mm.
    pub max: [f32; 3],
}

impl MeshReport {
    /// `max − min` per axis.
    pub fn size(&self) -> [f32; 3] {
        [0, 1, 2].map(|i| self.max[i] - self.min[i])
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[parent[x as usize] as usize];
        parent[x as usize] = p;
        x = p;
    }
    x
}

/// Checks that `mesh` is a closed, 2-manifold, outward-oriented solid of
/// genus 0; the error names the first offending triangle, edge or vertex.
pub fn validate(mesh: &Mesh) -> Result<MeshReport, String> {
    let (vs, ts) = (&mesh.vertices, &mesh.triangles);
    if ts.is_empty() {
        return Err("the mesh has no triangles".into());
    }
    let nv = vs.len();
    let mut used = vec![false; nv];
    for (i, t) in ts.iter().enumerate() {
        if t.iter().any(|&v| v as usize >= nv) {
            return Err(format!("triangle {i} {t:?} indexes past {nv} vertices"));
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(format!("triangle {i} {t:?} repeats a vertex"));
        }
        let [a, b, c] = t.map(|v| vs[v as usize].map(f64::from));
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            u[1] * w[2] - u[2] * w[1],
            u[2] * w[0] - u[0] * w[2],
            u[0] * w[1] - u[1] * w[0],
        ];
        if n.iter().all(|&x| x == 0.0) {
            return Err(format!("triangle {i} {t:?} has zero area"));
        }
        for &v in t {
            used[v as usize] = true;
        }
    }
    if let Some(v) = used.iter().position(|&u| !u) {
        return Err(format!("vertex {v} is used by no triangle"));
    }
    // Positions are distinct (an STL keeps positions only).
    let mut pos: Vec<([u32; 3], u32)> = vs
        .iter()
        .enumerate()
        .map(|(i, p)| (p.map(|c| (c + 0.0).to_bits()), i as u32))
        .collect();
    pos.sort_unstable();
    if let Some(w) = pos.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(format!(
            "vertices {} and {} are at the same position",
            w[0].1, w[1].1
        ));
    }
    // Duplicate triangles (same three vertices in any order).
    let mut sorted: Vec<[u32; 3]> = ts
        .iter()
        .map(|t| {
            let mut s = *t;
            s.sort_unstable();
            s
        })
        .collect();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!("two triangles use the vertices {:?}", w[0]));
    }
    // Directed edges with the triangle's third vertex.
    let mut edges: Vec<(u64, u32)> = Vec::with_capacity(3 * ts.len());
    let key = |a: u32, b: u32| (u64::from(a) << 32) | u64::from(b);
    for t in ts {
        for k in 0..3 {
            edges.push((key(t[k], t[(k + 1) % 3]), t[(k + 2) % 3]));
        }
    }
    edges.sort_unstable();
    if let Some(w) = edges.windows(2).find(|w| w[0].0 == w[1].0) {
        let (a, b) = (w[0].0 >> 32, w[0].0 & 0xffff_ffff);
        return Err(format!(
            "edge {a}->{b} is used twice in the same direction (not manifold or not consistently oriented)"
        ));
    }
    let lookup = |k: u64| edges.binary_search_by_key(&k, |e| e.0).ok();
    for &(k, _) in &edges {
        let (a, b) = ((k >> 32) as u32, k as u32);
        if lookup(key(b, a)).is_none() {
            return Err(format!(
                "edge {a}-{b} belongs to one triangle only (a hole)"
            ));
        }
    }
    // Each vertex's triangles form one fan: following out-edge a→b to the
    // triangle's third vertex c gives the next out-edge a→c.
    let mut start = 0;
    while start < edges.len() {
        let a = (edges[start].0 >> 32) as u32;
        let mut end = start;
        while end < edges.len() && (edges[end].0 >> 32) as u32 == a {
            end += 1;
        }
        let degree = end - start;
        let mut e = start;
        let mut steps = 0;
        loop {
            let c = edges[e].1;
            e = lookup(key(a, c)).ok_or_else(|| format!("vertex {a}: broken fan"))?;
            steps += 1;
            if e == start || steps > degree {
                break;
            }
        }
        if steps != degree {
            return Err(format!(
                "vertex {a} is not manifold: its {degree} triangles form more than one fan"
            ));
        }
        start = end;
    }
    // One connected piece.
    let mut parent: Vec<u32> = (0..nv as u32).collect();
    for t in ts {
        let r0 = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let r = find(&mut parent, v);
            parent[r as usize] = r0;
        }
    }
    let root = find(&mut parent, 0);
    if let Some(v) = (0..nv as u32).find(|&v| find(&mut parent, v) != root) {
        return Err(format!(
            "the mesh has more than one piece (vertex {v} is not connected to vertex 0)"
        ));
    }
    let ne = edges.len() / 2;
    let euler = nv as i64 - ne as i64 + ts.len() as i64;
    if euler != 2 {
        return Err(format!(
            "Euler characteristic V - E + F = {nv} - {ne} + {} = {euler}, not 2 (the solid has handles)",
            ts.len()
        ));
    }
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    for p in vs {
        for i in 0..3 {
            min[i] = min[i].min(p[i]);
            max[i] = max[i].max(p[i]);
        }
    }
    // Signed volume about the box centre (smaller terms, less rounding).
    let o = [0, 1, 2].map(|i| (f64::from(min[i]) + f64::from(max[i])) / 2.0);
    let volume_mm3: f64 = ts
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| {
                let p = vs[v as usize];
                [0, 1, 2].map(|i| f64::from(p[i]) - o[i])
            });
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum();
    if volume_mm3 <= 0.0 {
        return Err(format!(
            "the signed volume is {volume_mm3} mm³: the normals point inwards"
        ));
    }
    Ok(MeshReport {
        vertices: nv,
        triangles: ts.len(),
        edges: ne,
        euler,
        volume_mm3,
        min,
        max,
    })
}

/// The largest vertical distance between the top surface of `mesh` and the
/// samples of `height_mm` raised by `base_mm`, sample `(x, y)` lying at
/// `(x · pitch, (h − 1 − y) · pitch)` mm. The top surface is every triangle
/// whose normal points up. Errors when a sample is covered by no top triangle.
pub fn max_deviation(
    mesh: &Mesh,
    height_mm: &Raster<f32>,
    pitch_mm: f64,
    base_mm: f64,
) -> Result<f64, String> {
    let (w, h) = height_mm.size();
    let mut covered = vec![false; w * h];
    let mut worst = 0f64;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|v| mesh.vertices[v as usize].map(f64::from));
        let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
        if det <= 1e-12 {
            continue; // walls (vertical) and the bottom (facing down)
        }
        // Samples in the bounding box, by barycentric coordinates.
        let to_x = |v: f64| v / pitch_mm;
        let to_y = |v: f64| (h - 1) as f64 - v / pitch_mm;
        let xs = [a[0], b[0], c[0]].map(to_x);
        let ys = [a[1], b[1], c[1]].map(to_y);
        let x0 = xs
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .floor()
            .max(0.0) as usize;
        let x1 = (xs.iter().copied().fold(f64::NEG_INFINITY, f64::max).ceil() as usize).min(w - 1);
        let y0 = ys
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .floor()
            .max(0.0) as usize;
        let y1 = (ys.iter().copied().fold(f64::NEG_INFINITY, f64::max).ceil() as usize).min(h - 1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 * pitch_mm, (h - 1 - y) as f64 * pitch_mm);
                let l1 = ((b[0] - px) * (c[1] - py) - (c[0] - px) * (b[1] - py)) / det;
                let l2 = ((c[0] - px) * (a[1] - py) - (a[0] - px) * (c[1] - py)) / det;
                let l3 = 1.0 - l1 - l2;
                let eps = -1e-7;
                if l1 < eps || l2 < eps || l3 < eps {
                    continue;
                }
                let z = l1 * a[2] + l2 * b[2] + l3 * c[2];
                let d = (z - base_mm - f64::from(*height_mm.at(x, y))).abs();
                worst = worst.max(d);
                covered[y * w + x] = true;
            }
        }
    }
    if let Some(i) = covered.iter().position(|&c| !c) {
        return Err(format!(
            "sample ({}, {}) lies under no top triangle",
            i % w,
            i / w
        ));
    }
    Ok(worst)
}

/// Counts how often each undirected edge is used, for error reports in tests.
pub fn edge_use(mesh: &Mesh) -> HashMap<(u32, u32), usize> {
    let mut m = HashMap::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *m.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> Mesh {
        Mesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        }
    }

    #[test]
    fn a_tetrahedron_is_valid() {
        let r = validate(&tetra()).unwrap();
        assert_eq!((r.vertices, r.edges, r.triangles, r.euler), (4, 6, 4, 2));
        assert!((r.volume_mm3 - 1.0 / 6.0).abs() < 1e-9);
        assert_eq!(r.size(), [1.0, 1.0, 1.0]);
    }

    #[test]
    fn every_defect_is_caught() {
        let mut m = tetra();
        m.triangles.pop();
        assert!(validate(&m).unwrap_err().contains("hole"));

        let mut m = tetra();
        m.triangles[0] = [0, 1, 2];
        assert!(validate(&m).unwrap_err().contains("same direction"));

        let mut m = tetra();
        for t in &mut m.triangles {
            t.swap(1, 2);
        }
        assert!(validate(&m).unwrap_err().contains("inwards"));

        let mut m = tetra();
        m.triangles[0] = [0, 0, 1];
        assert!(validate(&m).unwrap_err().contains("repeats"));

        let mut m = tetra();
        m.vertices[3] = [0.5, 0.5, 0.0];
        assert!(
            validate(&m).unwrap_err().contains("zero area"),
            "{:?}",
            validate(&m)
        );

        let mut m = tetra();
        m.vertices.push([5.0; 3]);
        assert!(validate(&m).unwrap_err().contains("used by no"));

        let mut m = tetra();
        m.triangles.push([0, 1, 2]);
        assert!(validate(&m).unwrap_err().contains("two triangles"));

        // Two tetrahedra: closed and oriented, but two pieces (Euler 4).
        let mut m = tetra();
        let t2 = tetra();
        m.vertices
            .extend(t2.vertices.iter().map(|p| p.map(|c| c + 3.0)));
        m.triangles
            .extend(t2.triangles.iter().map(|t| t.map(|i| i + 4)));
        assert!(validate(&m).unwrap_err().contains("more than one piece"));

        // Two tetrahedra sharing one vertex: edges fine, vertex not manifold.
        let mut m = tetra();
        m.vertices
            .extend([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]);
        m.triangles
            .extend([[0, 4, 5], [0, 6, 4], [0, 5, 6], [4, 6, 5]]);
        assert!(
            validate(&m).unwrap_err().contains("not manifold"),
            "{:?}",
            validate(&m)
        );
    }

    #[test]
    fn coincident_vertices_are_caught() {
        let mut m = tetra();
        m.vertices.push([0.0; 3]);
        m.triangles[0] = [4, 2, 1];
        assert!(
            validate(&m).unwrap_err().contains("same position"),
            "{:?}",
            validate(&m)
        );
    }
}
