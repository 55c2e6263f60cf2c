//! Closing a top surface into a solid: side walls straight down from every
//! border vertex of the top to a flat bottom at z = 0, and the bottom fanned
//! from its centre to the same border vertices, so every edge is shared by
//! exactly two triangles (no T-junction anywhere) and the solid is watertight
//! by construction.
//!
//! Mesh frame: `x` right, `y` up the relief (sample row `r` of an `h`-row map
//! lies at `y = (h − 1 − r) · pitch`), `z` out of it; triangles are
//! counter-clockwise seen from outside.

use rayon::prelude::*;

use super::adaptive::Surface;
use crate::raster::Raster;
use crate::value::Mesh;

/// Position along the border loop, counter-clockwise seen from above (+z):
/// the bottom sample row left to right, the right column upwards, the top row
/// right to left, the left column downwards. `None` inside the map.
fn loop_position(p: [u32; 2], w: u32, h: u32) -> Option<u64> {
    let (x, y) = (u64::from(p[0]), u64::from(p[1]));
    let (w1, h1) = (u64::from(w - 1), u64::from(h - 1));
    if y == h1 && x < w1 {
        Some(x)
    } else if x == w1 && y > 0 {
        Some(w1 + (h1 - y))
    } else if y == 0 && x > 0 {
        Some(w1 + h1 + (w1 - x))
    } else if x == 0 && y < h1 {
        Some(2 * w1 + h1 + y)
    } else {
        None
    }
}

/// Adds walls and the bottom under the top vertices `border`, given in loop
/// order (counter-clockwise from above); `centre` is the bottom's centre.
fn close(
    vertices: &mut Vec<[f32; 3]>,
    triangles: &mut Vec<[u32; 3]>,
    border: &[u32],
    centre: [f32; 2],
) {
    let base = vertices.len() as u32;
    for &b in border {
        let [x, y, _] = vertices[b as usize];
        vertices.push([x, y, 0.0]);
    }
    let c = vertices.len() as u32;
    vertices.push([centre[0], centre[1], 0.0]);
    let n = border.len() as u32;
    triangles.reserve(3 * n as usize);
    for i in 0..n {
        let j = (i + 1) % n;
        let (t0, t1) = (border[i as usize], border[j as usize]);
        let (b0, b1) = (base + i, base + j);
        triangles.push([t0, b0, b1]);
        triangles.push([t0, b1, t1]);
        triangles.push([c, b1, b0]);
    }
}

fn top_vertex(x: u32, y: u32, z: f32, h: usize, pitch: f64, base: f64) -> [f32; 3] {
    [
        (f64::from(x) * pitch) as f32,
        ((h - 1 - y as usize) as f64 * pitch) as f32,
        (base + f64::from(z)) as f32,
    ]
}

/// The closed solid over `surface` (vertices on samples of `h`, heights in mm).
pub fn surface_solid(surface: &Surface, h: &Raster<f32>, pitch: f64, base: f64) -> Mesh {
    let (w, ht) = h.size();
    let mut vertices: Vec<[f32; 3]> = surface
        .points
        .iter()
        .map(|&[x, y]| top_vertex(x, y, *h.at(x as usize, y as usize), ht, pitch, base))
        .collect();
    // Sample coordinates have y down, the mesh y up: reverse each triangle.
    let mut triangles: Vec<[u32; 3]> = surface
        .triangles
        .iter()
        .map(|t| [t[0], t[2], t[1]])
        .collect();
    let mut border: Vec<(u64, u32)> = surface
        .points
        .iter()
        .enumerate()
        .filter_map(|(i, &p)| loop_position(p, w as u32, ht as u32).map(|k| (k, i as u32)))
        .collect();
    border.sort_unstable();
    let border: Vec<u32> = border.into_iter().map(|(_, i)| i).collect();
    close(&mut vertices, &mut triangles, &border, centre(w, ht, pitch));
    Mesh {
        vertices,
        triangles,
    }
}

fn centre(w: usize, h: usize, pitch: f64) -> [f32; 2] {
    [
        ((w - 1) as f64 * pitch / 2.0) as f32,
        ((h - 1) as f64 * pitch / 2.0) as f32,
    ]
}

/// Triangles of the grid solid of a `w × h` map: two per cell on top, three
/// per border edge (two wall triangles and one in the bottom fan).
pub fn grid_triangles(w: usize, h: usize) -> u64 {
    let cells = (w as u64 - 1) * (h as u64 - 1);
    2 * cells + 3 * 2 * ((w as u64 - 1) + (h as u64 - 1))
}

/// The regular grid solid: one vertex per sample, two triangles per cell.
pub fn grid_solid(h: &Raster<f32>, pitch: f64, base: f64) -> Mesh {
    let (w, ht) = h.size();
    let n_border = 2 * (w - 1) + 2 * (ht - 1);
    // Filled in place by rows (indexed chunks): each page is written once,
    // by the thread that first touches it.
    let mut vertices = vec![[0f32; 3]; w * ht];
    vertices
        .par_chunks_mut(w)
        .zip(h.par_rows())
        .for_each(|(out, (y, row))| {
            for (x, (v, &z)) in out.iter_mut().zip(row).enumerate() {
                *v = top_vertex(x as u32, y as u32, z, ht, pitch, base);
            }
        });
    vertices.reserve_exact(n_border + 1);
    let idx = |x: usize, y: usize| (y * w + x) as u32;
    let mut triangles = vec![[0u32; 3]; 2 * (w - 1) * (ht - 1)];
    // Cell (x, y): a = (x, y), b = (x+1, y), c = (x, y+1), d = (x+1, y+1) in
    // sample coordinates; (a, c, b) and (b, c, d) face up in the mesh frame.
    triangles
        .par_chunks_mut(2 * (w - 1))
        .enumerate()
        .for_each(|(y, out)| {
            for (x, pair) in out.chunks_exact_mut(2).enumerate() {
                let (a, b, c, d) = (idx(x, y), idx(x + 1, y), idx(x, y + 1), idx(x + 1, y + 1));
                pair[0] = [a, c, b];
                pair[1] = [b, c, d];
            }
        });
    triangles.reserve_exact(3 * n_border);
    let mut border: Vec<u32> = Vec::with_capacity(n_border);
    border.extend((0..w - 1).map(|x| idx(x, ht - 1)));
    border.extend((1..ht).rev().map(|y| idx(w - 1, y)));
    border.extend((1..w).rev().map(|x| idx(x, 0)));
    border.extend((0..ht - 1).map(|y| idx(0, y)));
    close(&mut vertices, &mut triangles, &border, centre(w, ht, pitch));
    Mesh {
        vertices,
        triangles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_border_loop_runs_counter_clockwise_from_above() {
        let (w, h) = (4, 3);
        let corners = [[0, 2], [3, 2], [3, 0], [0, 0]].map(|p| loop_position(p, w, h).unwrap());
        assert!(corners.windows(2).all(|c| c[0] < c[1]), "{corners:?}");
        assert_eq!(loop_position([1, 1], w, h), None);
        // Every border sample gets its own position.
        let mut all: Vec<u64> = (0..h)
            .flat_map(|y| (0..w).filter_map(move |x| loop_position([x, y], w, h)))
            .collect();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn grid_triangle_count_matches() {
        let h = Raster::filled(7, 5, 1.0f32);
        let m = grid_solid(&h, 1.0, 1.0);
        assert_eq!(m.triangles.len() as u64, grid_triangles(7, 5));
    }
}
