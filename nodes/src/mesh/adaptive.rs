//! The adaptive top surface: greedy insertion ([`super::greedy`]) run on a
//! fixed grid of tiles in parallel, stitched into one triangulation.
//!
//! Tiles meet along shared lines whose samples are fixed first: each
//! internal line segment between tile corners is simplified in 1-D
//! (Douglas–Peucker, which is greedy insertion on a polyline) to the same
//! error bound, and both tiles insert exactly those points and may insert no
//! other point on the line. So the tiles' triangulations share every vertex
//! and edge of their common border: the stitched surface has no T-junction.
//! The tiling depends on the map's size only, and each tile is
//! deterministic, so the result is the same for any number of threads.
//!
//! A triangle budget is honoured exactly as one global greedy run over the
//! tiles would: every tile records the error of each of its insertions, the
//! sequences are merged by largest error first until the budget is spent,
//! and tiles that must stop early are run again to their share.

use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use super::greedy::{Greedy, Tile, TileMesh};
use crate::node::NodeError;
use crate::raster::Raster;

/// A triangulated top surface over the samples of a height map.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Surface {
    /// Vertices as sample coordinates `(x, y)`, `y` down, sorted row-major.
    pub points: Vec<[u32; 2]>,
    /// Triangles with positive orientation in sample coordinates (`y` down).
    pub triangles: Vec<[u32; 3]>,
    /// Largest vertical error of the surface over all samples.
    pub max_error: f64,
    /// Number of tiles it was computed in.
    pub tiles: usize,
}

impl Surface {
    /// Vertices on the map's border.
    pub fn border_count(&self, width: usize, height: usize) -> usize {
        let (w, h) = (width as u32 - 1, height as u32 - 1);
        self.points
            .iter()
            .filter(|p| p[0] == 0 || p[1] == 0 || p[0] == w || p[1] == h)
            .count()
    }
}

/// Triangles of the closed solid over a surface with `v` vertices, `b` of them
/// on the border: `2v − b − 2` on top, two per border edge on the walls, one
/// per border edge in the bottom fan.
pub fn solid_triangles(v: u64, b: u64) -> u64 {
    2 * v + 2 * b - 2
}

/// Samples per tile the map is split into (about 1 MP: enough tiles to keep
/// both cores busy at 2 MP, few enough that shared borders cost little).
pub const TILE_SAMPLES: usize = 1 << 20;

/// Tile boundaries along one axis of `n` samples: `k + 1` positions from 0 to `n − 1`.
fn cuts(n: usize, side: f64) -> Vec<u32> {
    let k = (((n - 1) as f64 / side).round() as usize).clamp(1, (n - 1).max(1));
    (0..=k).map(|i| (i * (n - 1) / k) as u32).collect()
}

/// Simplifies the samples along a straight line of the grid, from `start`
/// in steps of `step` for `n` steps, to error `max_error` (Douglas–Peucker,
/// splitting at the worst sample first). Returns the inner points kept, in
/// order along the line, and the largest remaining error. `forced` (a step
/// count in `1..n`) is always kept.
fn simplify_line(
    h: &Raster<f32>,
    start: [u32; 2],
    step: [u32; 2],
    n: u32,
    max_error: f64,
    forced: Option<u32>,
) -> (Vec<[u32; 2]>, f64) {
    let at = |k: u32| [start[0] + step[0] * k, start[1] + step[1] * k];
    let z = |k: u32| {
        let p = at(k);
        f64::from(*h.at(p[0] as usize, p[1] as usize))
    };
    let mut keep = Vec::new();
    let mut worst = 0f64;
    let mut stack = match forced {
        Some(f) if f > 0 && f < n => {
            keep.push(f);
            vec![(0u32, f), (f, n)]
        }
        _ => vec![(0u32, n)],
    };
    while let Some((i0, i1)) = stack.pop() {
        let (z0, z1) = (z(i0), z(i1));
        let mut best = (0f64, 0u32);
        for k in i0 + 1..i1 {
            let t = f64::from(k - i0) / f64::from(i1 - i0);
            let e = (z(k) - (z0 + (z1 - z0) * t)).abs();
            if e > best.0 {
                best = (e, k);
            }
        }
        if best.0 > max_error {
            keep.push(best.1);
            stack.push((i0, best.1));
            stack.push((best.1, i1));
        } else {
            worst = worst.max(best.0);
        }
    }
    keep.sort_unstable();
    (keep.into_iter().map(at).collect(), worst)
}

/// The tiles of a `w × h` map of about `tile_samples` samples each, with the
/// points fixed on their shared borders.
struct Tiling {
    tiles: Vec<Tile>,
    fixed: Vec<Vec<[u32; 2]>>,
    /// Distinct vertices before any greedy insertion, and how many lie on the map's border.
    base_vertices: u64,
    base_border: u64,
    border_error: f64,
}

fn tiling(h: &Raster<f32>, max_error: f64, tile_samples: usize) -> Tiling {
    let (w, ht) = h.size();
    let side = (tile_samples.max(4) as f64).sqrt();
    let xs = cuts(w, side);
    let ys = cuts(ht, side);
    let (nx, ny) = (xs.len() - 1, ys.len() - 1);
    // The highest sample is always a vertex, so that the solid is exactly
    // as tall as asked (base + depth).
    let top = h
        .data()
        .iter()
        .enumerate()
        .fold((0usize, f32::NEG_INFINITY), |b, (i, &z)| {
            if z > b.1 { (i, z) } else { b }
        })
        .0;
    let top = [(top % w) as u32, (top / w) as u32];
    // The segment index `s` with cuts[s] <= v <= cuts[s + 1].
    let segment = |cuts: &[u32], v: u32| {
        cuts.partition_point(|&c| c <= v)
            .saturating_sub(1)
            .min(cuts.len() - 2)
    };
    let (tk, tl) = (segment(&xs, top[0]), segment(&ys, top[1]));
    let on_vertical = top[0] == xs[tk] && tk > 0;
    let on_horizontal = top[1] == ys[tl] && tl > 0;
    let mut border_error = 0f64;
    // vertical[k][l]: inner points of the line x = xs[k] between ys[l] and ys[l+1].
    let mut vertical = vec![vec![Vec::new(); ny]; nx + 1];
    let mut horizontal = vec![vec![Vec::new(); nx]; ny + 1];
    let mut jobs = Vec::new();
    for k in 1..nx {
        for l in 0..ny {
            jobs.push((true, k, l));
        }
    }
    for l in 1..ny {
        for k in 0..nx {
            jobs.push((false, k, l));
        }
    }
    let lines: Vec<(Vec<[u32; 2]>, f64)> = jobs
        .par_iter()
        .map(|&(vert, k, l)| {
            if vert {
                let f =
                    (on_vertical && !on_horizontal && k == tk && l == tl).then(|| top[1] - ys[l]);
                simplify_line(h, [xs[k], ys[l]], [0, 1], ys[l + 1] - ys[l], max_error, f)
            } else {
                let f =
                    (on_horizontal && !on_vertical && k == tk && l == tl).then(|| top[0] - xs[k]);
                simplify_line(h, [xs[k], ys[l]], [1, 0], xs[k + 1] - xs[k], max_error, f)
            }
        })
        .collect();
    let mut fixed_count = 0u64;
    for (&(vert, k, l), (pts, e)) in jobs.iter().zip(lines) {
        border_error = border_error.max(e);
        fixed_count += pts.len() as u64;
        if vert {
            vertical[k][l] = pts;
        } else {
            horizontal[l][k] = pts;
        }
    }
    let mut tiles = Vec::new();
    let mut fixed = Vec::new();
    for l in 0..ny {
        for k in 0..nx {
            let locked = [k > 0, l > 0, k + 1 < nx, l + 1 < ny];
            tiles.push(Tile {
                x0: xs[k],
                y0: ys[l],
                x1: xs[k + 1],
                y1: ys[l + 1],
                locked,
            });
            let mut f = Vec::new();
            f.extend_from_slice(&vertical[k][l]);
            f.extend_from_slice(&vertical[k + 1][l]);
            f.extend_from_slice(&horizontal[l][k]);
            f.extend_from_slice(&horizontal[l + 1][k]);
            fixed.push(f);
        }
    }
    let corners = ((nx + 1) * (ny + 1)) as u64;
    let mut base_vertices = corners + fixed_count;
    let mut base_border = 2 * (nx + ny) as u64;
    let is_corner = xs.contains(&top[0]) && ys.contains(&top[1]);
    if !on_vertical && !on_horizontal && !is_corner {
        fixed[tl * nx + tk].push(top);
        base_vertices += 1;
        if top[0] == 0 || top[1] == 0 || top[0] as usize == w - 1 || top[1] as usize == ht - 1 {
            base_border += 1;
        }
    }
    Tiling {
        tiles,
        fixed,
        base_vertices,
        base_border,
        border_error,
    }
}

fn run_tile(
    h: &Raster<f32>,
    tile: Tile,
    fixed: &[[u32; 2]],
    max_error: f64,
    limit: usize,
    keep_going: &(dyn Fn() -> bool + Sync),
) -> TileMesh {
    let mut g = Greedy::new(h.data(), h.width(), tile, max_error);
    g.insert_fixed(fixed);
    let ins = g.refine(limit, |_| keep_going());
    g.finish(ins)
}

/// Which insertion counts a single greedy run over all tiles would make
/// before its solid exceeded `max_triangles`: the tiles' sequences merged by
/// largest error first (ties to the lower tile).
fn budget_split(tiles: &[TileMesh], start: u64, max_triangles: u64) -> Vec<usize> {
    let mut take = vec![0usize; tiles.len()];
    let mut total = start;
    let mut heads: BinaryHeap<(HeadKey, std::cmp::Reverse<usize>)> = tiles
        .iter()
        .enumerate()
        .filter_map(|(i, t)| {
            t.insertions
                .first()
                .map(|e| (HeadKey(e.error), std::cmp::Reverse(i)))
        })
        .collect();
    while let Some((_, std::cmp::Reverse(i))) = heads.pop() {
        let ins = tiles[i].insertions[take[i]];
        let add = if ins.on_border { 4 } else { 2 };
        if total + add > max_triangles {
            break;
        }
        total += add;
        take[i] += 1;
        if let Some(next) = tiles[i].insertions.get(take[i]) {
            heads.push((HeadKey(next.error), std::cmp::Reverse(i)));
        }
    }
    take
}

#[derive(Clone, Copy, PartialEq)]
struct HeadKey(f64);
impl Eq for HeadKey {}
impl PartialOrd for HeadKey {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for HeadKey {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}

/// The smallest adaptive solid: the four corners and the highest sample on
/// top (four triangles if that sample lies on the border), five walls, five
/// triangles in the bottom fan.
pub const MIN_SOLID_TRIANGLES: u64 = 18;

/// Greedy-insertion surface of `h` with vertical error at most `max_error`
/// (same unit as `h`) at every sample, unless the closed solid over it would
/// then exceed `max_triangles`, in which case the worst errors are removed
/// first until the budget is spent. `tile_samples` sets the tile size (use
/// [`TILE_SAMPLES`]). `progress` receives fractions and may cancel.
pub fn adaptive_surface(
    h: &Raster<f32>,
    max_error: f64,
    max_triangles: u64,
    tile_samples: usize,
    progress: &(dyn Fn(f32) -> Result<(), NodeError> + Sync),
) -> Result<Surface, NodeError> {
    let (w, ht) = h.size();
    if w < 2 || ht < 2 {
        return Err(NodeError::Invalid(format!(
            "a surface needs a height map of at least 2x2 samples, got {w}x{ht}"
        )));
    }
    if max_triangles < MIN_SOLID_TRIANGLES {
        return Err(crate::node::param_error(
            "max_triangles",
            format!(
                "is {max_triangles}, but the smallest solid has {MIN_SOLID_TRIANGLES} triangles"
            ),
        ));
    }
    let mut plan = tiling(h, max_error, tile_samples);
    // Tiny budgets: the fixed tile borders alone would use a good part of
    // them, so refine the map as one tile.
    if plan.tiles.len() > 1
        && solid_triangles(plan.base_vertices, plan.base_border) > max_triangles / 4
    {
        // (One tile starts with at most 5 vertices: 18 triangles, within the budget.)
        plan = tiling(h, max_error, usize::MAX);
    }
    let start = solid_triangles(plan.base_vertices, plan.base_border);
    let spare = ((max_triangles - start) / 2) as usize;
    let done = AtomicUsize::new(0);
    let n = plan.tiles.len();
    let cancelled = std::sync::atomic::AtomicBool::new(false);
    let keep_going = || {
        let f = done.load(Ordering::Relaxed) as f32 / n as f32;
        if progress(0.9 * f).is_err() {
            cancelled.store(true, Ordering::Relaxed);
        }
        !cancelled.load(Ordering::Relaxed)
    };
    let run = |jobs: &[(usize, usize)]| -> Vec<TileMesh> {
        jobs.par_iter()
            .with_max_len(1)
            .map(|&(i, limit)| {
                let m = run_tile(
                    h,
                    plan.tiles[i],
                    &plan.fixed[i],
                    max_error,
                    limit,
                    &keep_going,
                );
                done.fetch_add(1, Ordering::Relaxed);
                m
            })
            .collect()
    };
    let all: Vec<(usize, usize)> = (0..n).map(|i| (i, spare)).collect();
    let mut meshes = run(&all);
    if cancelled.load(Ordering::Relaxed) {
        return Err(NodeError::Cancelled);
    }
    let grown: u64 = meshes
        .iter()
        .flat_map(|m| &m.insertions)
        .map(|i| if i.on_border { 4 } else { 2 })
        .sum();
    if start + grown > max_triangles {
        // Over budget: the tiles that must stop early run again to their share.
        let take = budget_split(&meshes, start, max_triangles);
        let again: Vec<(usize, usize)> = take
            .iter()
            .enumerate()
            .filter(|&(i, &k)| k < meshes[i].insertions.len())
            .map(|(i, &k)| (i, k))
            .collect();
        done.store(n - again.len(), Ordering::Relaxed);
        for ((i, _), m) in again.iter().zip(run(&again)) {
            meshes[*i] = m;
        }
        if cancelled.load(Ordering::Relaxed) {
            return Err(NodeError::Cancelled);
        }
    }
    progress(0.95)?;
    Ok(stitch(&meshes, w, plan.border_error))
}

/// One triangulation from the tiles': shared points get one index.
fn stitch(meshes: &[TileMesh], w: usize, border_error: f64) -> Surface {
    let key = |p: [u32; 2]| p[1] as u64 * w as u64 + p[0] as u64;
    let mut keys: Vec<u64> = meshes
        .iter()
        .flat_map(|m| m.points.iter().map(|&p| key(p)))
        .collect();
    keys.par_sort_unstable();
    keys.dedup();
    let points: Vec<[u32; 2]> = keys
        .iter()
        .map(|&k| [(k % w as u64) as u32, (k / w as u64) as u32])
        .collect();
    let mut triangles = Vec::with_capacity(meshes.iter().map(|m| m.triangles.len()).sum());
    for m in meshes {
        let global: Vec<u32> = m
            .points
            .iter()
            .map(|&p| {
                keys.binary_search(&key(p))
                    .expect("every tile point is in the merged list") as u32
            })
            .collect();
        triangles.extend(m.triangles.iter().map(|t| t.map(|i| global[i as usize])));
    }
    let max_error = meshes
        .iter()
        .map(|m| m.max_error)
        .fold(border_error, f64::max);
    Surface {
        points,
        triangles,
        max_error,
        tiles: meshes.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuts_cover_the_axis() {
        assert_eq!(cuts(2, 100.0), vec![0, 1]);
        assert_eq!(cuts(11, 5.0), vec![0, 5, 10]);
        let c = cuts(5472, 1024.0);
        assert_eq!((c[0], *c.last().unwrap(), c.len()), (0, 5471, 6));
    }

    #[test]
    fn line_simplification_keeps_corners_of_a_polyline() {
        // A tent: 0 at both ends, 10 in the middle.
        let h = Raster::from_fn(21, 1, |x, _| 10.0 - (x as f32 - 10.0).abs());
        let (pts, e) = simplify_line(&h, [0, 0], [1, 0], 20, 0.01, None);
        assert_eq!(
            simplify_line(&h, [0, 0], [1, 0], 20, 0.01, Some(4)).0,
            vec![[4, 0], [10, 0]]
        );
        assert_eq!(pts, vec![[10, 0]]);
        assert!(e < 1e-9);
    }

    fn field(w: usize, h: usize) -> Raster<f32> {
        Raster::from_vec(w, h, rilievo_synth::relief_field(w, h, 3))
            .unwrap()
            .map(|z| z * 10.0)
    }

    #[test]
    fn tiles_agree_on_their_shared_borders() {
        let h = field(120, 90);
        let ok = |_| Ok(());
        let s = adaptive_surface(&h, 0.05, u64::MAX, 1500, &ok).unwrap();
        assert!(s.tiles > 4, "{} tiles", s.tiles);
        // Every undirected edge of the stitched surface is used twice, except on the map border.
        let mut edges = std::collections::HashMap::new();
        for t in &s.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            let (p, q) = (s.points[a as usize], s.points[b as usize]);
            let on_border = (p[0] == q[0] && (p[0] == 0 || p[0] == 119))
                || (p[1] == q[1] && (p[1] == 0 || p[1] == 89));
            assert_eq!(n, if on_border { 1 } else { 2 }, "edge {p:?}-{q:?}");
        }
        assert!(s.max_error <= 0.05);
    }

    #[test]
    fn the_budget_is_honoured_and_spent_on_the_worst_errors() {
        let h = field(100, 80);
        let ok = |_| Ok(());
        let full = adaptive_surface(&h, 0.01, u64::MAX, 2000, &ok).unwrap();
        let count =
            |s: &Surface| solid_triangles(s.points.len() as u64, s.border_count(100, 80) as u64);
        let n = count(&full);
        let budget = n / 3;
        let cut = adaptive_surface(&h, 0.01, budget, 2000, &ok).unwrap();
        assert!(
            count(&cut) <= budget && count(&cut) + 4 > budget,
            "{} vs {budget}",
            count(&cut)
        );
        assert!(cut.max_error > 0.01 && cut.max_error < 1.0);
        // The same for any tile size as far as the budget goes.
        let one = adaptive_surface(&h, 0.01, budget, usize::MAX, &ok).unwrap();
        assert!(count(&one) <= budget);
        assert_eq!(one.tiles, 1);
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let h = field(150, 100);
        let ok = |_| Ok(());
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| adaptive_surface(&h, 0.02, u64::MAX, 3000, &ok).unwrap())
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn a_small_budget_is_an_error() {
        let h = field(10, 10);
        let ok = |_| Ok(());
        let e = adaptive_surface(&h, 0.01, 17, TILE_SAMPLES, &ok).unwrap_err();
        assert!(e.to_string().contains("max_triangles"), "{e}");
        let s = adaptive_surface(&h, 0.01, 18, TILE_SAMPLES, &ok).unwrap();
        let n = solid_triangles(s.points.len() as u64, s.border_count(10, 10) as u64);
        assert!(n <= 18, "{n}");
    }
}
