//! Greedy insertion over one rectangular tile of a height map (Garland &
//! Heckbert 1995, "Fast polygonal approximation of terrains and height
//! fields", algorithm III): a Delaunay triangulation of the tile's corners
//! (plus any points fixed on its borders) is refined by inserting, again and
//! again, the sample of largest vertical error, until every triangle fits its
//! samples within the bound or the insertion budget is spent.
//!
//! Every triangle remembers its worst sample (found by rasterising the
//! triangle over the grid, exact integer edge tests, one plane per triangle),
//! and a max-heap of triangles by that error picks the next point, so an
//! insertion costs only the rescans of the few triangles it creates or flips
//! (Lawson flips with exact integer `incircle`). Points are grid samples, so
//! all predicates are exact in `i128`: no epsilon, and the result is a
//! function of the input alone.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

const NONE: u32 = u32::MAX;

/// A rectangle of samples, inclusive bounds, with the sides whose samples are
/// fixed by a neighbouring tile (no point may be inserted on them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// Leftmost column.
    pub x0: u32,
    /// Topmost row.
    pub y0: u32,
    /// Rightmost column.
    pub x1: u32,
    /// Bottom row.
    pub y1: u32,
    /// Locked sides: left, top, right, bottom.
    pub locked: [bool; 4],
}

/// What one tile produced.
#[derive(Clone, Debug, Default)]
pub struct TileMesh {
    /// Vertices as sample coordinates `(x, y)` (global, `y` down).
    pub points: Vec<[u32; 2]>,
    /// Triangles, counter-clockwise in sample coordinates with `y` down
    /// (positive `orient`), indices into `points`.
    pub triangles: Vec<[u32; 3]>,
    /// The error of each greedy insertion, in order (fixed points excluded).
    pub insertions: Vec<Insertion>,
    /// Largest remaining error over the tile's unlocked samples.
    pub max_error: f64,
}

/// One greedy insertion: the error it removed and whether it lay on the tile's
/// outer (unlocked) border, which adds a wall vertex to the solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Insertion {
    /// The sample's vertical error just before it was inserted.
    pub error: f64,
    /// True when the sample lies on the tile's border.
    pub on_border: bool,
}

#[derive(Clone, Copy, Debug)]
struct Tri {
    /// Vertices, `orient(v0, v1, v2) > 0`.
    v: [u32; 3],
    /// `adj[i]` is the triangle across edge `(v[i], v[i+1])`, or `NONE`.
    adj: [u32; 3],
}

/// A heap entry; stale when `stamp` no longer matches the triangle's.
#[derive(Clone, Copy, Debug)]
struct Entry {
    error: f64,
    tri: u32,
    stamp: u32,
}

impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        // Larger error first; ties broken by the lower triangle index.
        self.error
            .total_cmp(&o.error)
            .then(o.tri.cmp(&self.tri))
            .then(self.stamp.cmp(&o.stamp))
    }
}

#[inline]
fn orient(a: [i64; 2], b: [i64; 2], c: [i64; 2]) -> i128 {
    i128::from(b[0] - a[0]) * i128::from(c[1] - a[1])
        - i128::from(b[1] - a[1]) * i128::from(c[0] - a[0])
}

/// Positive when `d` lies inside the circumcircle of `(a, b, c)`, `orient > 0`.
#[inline]
fn incircle(a: [i64; 2], b: [i64; 2], c: [i64; 2], d: [i64; 2]) -> i128 {
    let q = |p: [i64; 2]| {
        let (x, y) = (i128::from(p[0] - d[0]), i128::from(p[1] - d[1]));
        (x, y, x * x + y * y)
    };
    let (ax, ay, aa) = q(a);
    let (bx, by, bb) = q(b);
    let (cx, cy, cc) = q(c);
    aa * (bx * cy - by * cx) - bb * (ax * cy - ay * cx) + cc * (ax * by - ay * bx)
}

/// The greedy refiner of one tile.
pub struct Greedy<'a> {
    heights: &'a [f32],
    stride: usize,
    tile: Tile,
    max_error: f64,
    pts: Vec<[i64; 2]>,
    z: Vec<f64>,
    tris: Vec<Tri>,
    /// Worst unlocked sample of each triangle: (error, sample index).
    cand: Vec<(f64, u32)>,
    stamp: Vec<u32>,
    heap: BinaryHeap<Entry>,
    touched: Vec<u32>,
    stack: Vec<u32>,
    last: u32,
}

impl<'a> Greedy<'a> {
    /// A tile of `heights` (row-major, `stride` samples per row) triangulated
    /// by its two corner triangles, refining until every error is at most
    /// `max_error`.
    pub fn new(heights: &'a [f32], stride: usize, tile: Tile, max_error: f64) -> Self {
        let mut g = Self {
            heights,
            stride,
            tile,
            max_error,
            pts: Vec::new(),
            z: Vec::new(),
            tris: Vec::new(),
            cand: Vec::new(),
            stamp: Vec::new(),
            heap: BinaryHeap::new(),
            touched: Vec::new(),
            stack: Vec::new(),
            last: 0,
        };
        let (x0, y0, x1, y1) = (tile.x0, tile.y0, tile.x1, tile.y1);
        let tl = g.add_point([x0, y0]);
        let tr = g.add_point([x1, y0]);
        let br = g.add_point([x1, y1]);
        let bl = g.add_point([x0, y1]);
        // In sample coordinates (y down) (tl, tr, br) and (tl, br, bl) have
        // positive orientation; they share the diagonal tl–br.
        g.tris.push(Tri {
            v: [tl, tr, br],
            adj: [NONE, NONE, 1],
        });
        g.tris.push(Tri {
            v: [tl, br, bl],
            adj: [0, NONE, NONE],
        });
        g.cand = vec![(0.0, 0); 2];
        g.stamp = vec![0; 2];
        g
    }

    fn add_point(&mut self, p: [u32; 2]) -> u32 {
        self.pts.push([i64::from(p[0]), i64::from(p[1])]);
        let i = p[1] as usize * self.stride + p[0] as usize;
        self.z.push(f64::from(self.heights[i]));
        (self.pts.len() - 1) as u32
    }

    /// Inserts fixed points (on the tile's border), before refining.
    pub fn insert_fixed(&mut self, points: &[[u32; 2]]) {
        for &p in points {
            let q = [i64::from(p[0]), i64::from(p[1])];
            let t = self.locate(q);
            self.touched.clear();
            self.insert(t, p);
        }
        self.touched.clear();
    }

    /// Visibility walk from the last touched triangle; a linear search if the
    /// walk fails (it cannot in a Delaunay triangulation, but costs nothing to guard).
    fn locate(&self, p: [i64; 2]) -> u32 {
        let mut t = self.last.min(self.tris.len() as u32 - 1);
        'walk: for _ in 0..self.tris.len() + 8 {
            let tri = self.tris[t as usize];
            for i in 0..3 {
                let a = self.pts[tri.v[i] as usize];
                let b = self.pts[tri.v[(i + 1) % 3] as usize];
                if orient(a, b, p) < 0 {
                    if tri.adj[i] == NONE {
                        break 'walk;
                    }
                    t = tri.adj[i];
                    continue 'walk;
                }
            }
            return t;
        }
        (0..self.tris.len() as u32)
            .find(|&t| {
                let v = self.tris[t as usize].v.map(|i| self.pts[i as usize]);
                (0..3).all(|i| orient(v[i], v[(i + 1) % 3], p) >= 0)
            })
            .expect("a point of the tile lies in one of its triangles")
    }

    fn set_adj(&mut self, t: u32, old: u32, new: u32) {
        if t == NONE {
            return;
        }
        let adj = &mut self.tris[t as usize].adj;
        for a in adj.iter_mut() {
            if *a == old {
                *a = new;
                return;
            }
        }
    }

    fn new_tri(&mut self, v: [u32; 3], adj: [u32; 3]) -> u32 {
        self.tris.push(Tri { v, adj });
        self.cand.push((0.0, 0));
        self.stamp.push(0);
        (self.tris.len() - 1) as u32
    }

    /// Inserts sample `p`, which lies in triangle `t` (inside or on an edge),
    /// and restores the Delaunay property. Touched triangles go to `touched`.
    /// Returns false when `p` is already a vertex.
    fn insert(&mut self, t: u32, p: [u32; 2]) -> bool {
        let q = [i64::from(p[0]), i64::from(p[1])];
        let tri = self.tris[t as usize];
        let v = tri.v.map(|i| self.pts[i as usize]);
        let o = [
            orient(v[0], v[1], q),
            orient(v[1], v[2], q),
            orient(v[2], v[0], q),
        ];
        if o.iter().filter(|&&x| x == 0).count() >= 2 {
            return false;
        }
        let pi = self.add_point(p);
        self.stack.clear();
        if let Some(k) = o.iter().position(|&x| x == 0) {
            self.split_edge(t, k, pi);
        } else {
            self.split_inside(t, pi);
        }
        while let Some(t) = self.stack.pop() {
            self.legalize(t);
        }
        self.last = t;
        true
    }

    fn split_inside(&mut self, t: u32, p: u32) {
        let Tri {
            v: [a, b, c],
            adj: [na, nb, nc],
        } = self.tris[t as usize];
        let t1 = self.tris.len() as u32;
        let t2 = t1 + 1;
        self.tris[t as usize] = Tri {
            v: [a, b, p],
            adj: [na, t1, t2],
        };
        self.new_tri([b, c, p], [nb, t2, t]);
        self.new_tri([c, a, p], [nc, t, t1]);
        self.set_adj(nb, t, t1);
        self.set_adj(nc, t, t2);
        self.touched.extend([t, t1, t2]);
        self.stack.extend([t, t1, t2]);
    }

    fn split_edge(&mut self, t: u32, k: usize, p: u32) {
        let tri = self.tris[t as usize];
        let (a, b, c) = (tri.v[k], tri.v[(k + 1) % 3], tri.v[(k + 2) % 3]);
        let (u, nb, nc) = (tri.adj[k], tri.adj[(k + 1) % 3], tri.adj[(k + 2) % 3]);
        let t2 = self.tris.len() as u32;
        if u == NONE {
            self.tris[t as usize] = Tri {
                v: [b, c, p],
                adj: [nb, t2, NONE],
            };
            self.new_tri([c, a, p], [nc, NONE, t]);
            self.set_adj(nc, t, t2);
            self.touched.extend([t, t2]);
            self.stack.extend([t, t2]);
            return;
        }
        let ut = self.tris[u as usize];
        let m = (0..3)
            .find(|&m| ut.adj[m] == t)
            .expect("adjacency is symmetric");
        let d = ut.v[(m + 2) % 3];
        let (ua, ub) = (ut.adj[(m + 1) % 3], ut.adj[(m + 2) % 3]);
        let u2 = t2 + 1;
        // t = (b, c, p), t2 = (c, a, p), u = (d, b, p), u2 = (a, d, p).
        self.tris[t as usize] = Tri {
            v: [b, c, p],
            adj: [nb, t2, u],
        };
        self.new_tri([c, a, p], [nc, u2, t]);
        self.tris[u as usize] = Tri {
            v: [d, b, p],
            adj: [ub, t, u2],
        };
        self.new_tri([a, d, p], [ua, u, t2]);
        self.set_adj(nc, t, t2);
        self.set_adj(ua, u, u2);
        self.touched.extend([t, t2, u, u2]);
        self.stack.extend([t, t2, u, u2]);
    }

    /// Triangle `t = (a, b, p)` has the new point at index 2: flips edge
    /// `(a, b)` when the opposite vertex lies inside its circumcircle.
    fn legalize(&mut self, t: u32) {
        let Tri {
            v: [a, b, p],
            adj: [u, ta, tb],
        } = self.tris[t as usize];
        if u == NONE {
            return;
        }
        let ut = self.tris[u as usize];
        let m = (0..3)
            .find(|&m| ut.adj[m] == t)
            .expect("adjacency is symmetric");
        let d = ut.v[(m + 2) % 3];
        let pt = |i: u32| self.pts[i as usize];
        if incircle(pt(a), pt(b), pt(p), pt(d)) <= 0 {
            return;
        }
        let (ua, ub) = (ut.adj[(m + 1) % 3], ut.adj[(m + 2) % 3]);
        self.tris[t as usize] = Tri {
            v: [a, d, p],
            adj: [ua, u, tb],
        };
        self.tris[u as usize] = Tri {
            v: [d, b, p],
            adj: [ub, ta, t],
        };
        self.set_adj(ua, u, t);
        self.set_adj(ta, t, u);
        self.touched.extend([t, u]);
        self.stack.extend([t, u]);
    }

    /// Finds the worst unlocked sample of triangle `t`.
    fn scan(&self, t: u32) -> (f64, u32) {
        let v = self.tris[t as usize].v;
        let [a, b, c] = v.map(|i| self.pts[i as usize]);
        let [za, zb, zc] = v.map(|i| self.z[i as usize]);
        let (bx, by) = ((b[0] - a[0]) as f64, (b[1] - a[1]) as f64);
        let (cx, cy) = ((c[0] - a[0]) as f64, (c[1] - a[1]) as f64);
        let det = bx * cy - cx * by;
        let dzdx = ((zb - za) * cy - (zc - za) * by) / det;
        let dzdy = (bx * (zc - za) - cx * (zb - za)) / det;
        let tile = self.tile;
        let [lock_l, lock_t, lock_r, lock_b] = tile.locked;
        let ylo = a[1]
            .min(b[1])
            .min(c[1])
            .max(i64::from(tile.y0) + i64::from(lock_t));
        let yhi = a[1]
            .max(b[1])
            .max(c[1])
            .min(i64::from(tile.y1) - i64::from(lock_b));
        let xlo0 = a[0]
            .min(b[0])
            .min(c[0])
            .max(i64::from(tile.x0) + i64::from(lock_l));
        let xhi0 = a[0]
            .max(b[0])
            .max(c[0])
            .min(i64::from(tile.x1) - i64::from(lock_r));
        // Edge (p → q) keeps the samples with (qx-px)(y-py) - (qy-py)(x-px) >= 0.
        let edges = [(a, b), (b, c), (c, a)].map(|(p, q)| (p, q[0] - p[0], q[1] - p[1]));
        let mut best = (0.0f64, NONE);
        for y in ylo..=yhi {
            let (mut lo, mut hi) = (xlo0, xhi0);
            for &(p, ex, ey) in &edges {
                // ex (y - py) - ey (x - px) >= 0  ⇔  ey x <= ex (y - py) + ey px.
                let r = ex * (y - p[1]) + ey * p[0];
                match ey.cmp(&0) {
                    Ordering::Greater => hi = hi.min(r.div_euclid(ey)),
                    // div_euclid by a negative divisor rounds up: the ceiling we need.
                    Ordering::Less => lo = lo.max(r.div_euclid(ey)),
                    Ordering::Equal => {
                        if ex * (y - p[1]) < 0 {
                            hi = lo - 1;
                        }
                    }
                }
            }
            if lo > hi {
                continue;
            }
            let start = y as usize * self.stride + lo as usize;
            let row = &self.heights[start..=start + (hi - lo) as usize];
            let z0 = za + dzdy * (y - a[1]) as f64 + dzdx * (lo - a[0]) as f64;
            let m = row_max(row, z0, dzdx);
            if m > best.0 {
                let k = row_argmax(row, z0, dzdx, m);
                best = (m, (start + k) as u32);
            }
        }
        best
    }

    fn rescan_touched(&mut self) {
        self.touched.sort_unstable();
        self.touched.dedup();
        let touched = std::mem::take(&mut self.touched);
        for &t in &touched {
            let c = self.scan(t);
            self.cand[t as usize] = c;
            self.stamp[t as usize] = self.stamp[t as usize].wrapping_add(1);
            if c.0 > self.max_error && c.1 != NONE {
                self.heap.push(Entry {
                    error: c.0,
                    tri: t,
                    stamp: self.stamp[t as usize],
                });
            }
        }
        self.touched = touched;
        self.touched.clear();
    }

    /// Refines until the bound holds, `limit` insertions were made, or
    /// `keep_going` returns false (checked every 1024 insertions).
    pub fn refine(
        &mut self,
        limit: usize,
        mut keep_going: impl FnMut(usize) -> bool,
    ) -> Vec<Insertion> {
        self.touched.extend(0..self.tris.len() as u32);
        self.rescan_touched();
        let mut done = Vec::new();
        while done.len() < limit {
            let Some(e) = self.heap.pop() else { break };
            if self.stamp[e.tri as usize] != e.stamp {
                continue;
            }
            if e.error <= self.max_error {
                break;
            }
            let s = self.cand[e.tri as usize].1 as usize;
            let p = [(s % self.stride) as u32, (s / self.stride) as u32];
            let tile = self.tile;
            let on_border =
                p[0] == tile.x0 || p[0] == tile.x1 || p[1] == tile.y0 || p[1] == tile.y1;
            if self.insert(e.tri, p) {
                done.push(Insertion {
                    error: e.error,
                    on_border,
                });
            } else {
                // The sample is a vertex (its error is rounding only): drop it.
                self.cand[e.tri as usize] = (0.0, NONE);
            }
            self.rescan_touched();
            if done.len() % 1024 == 0 && !keep_going(done.len()) {
                break;
            }
        }
        done
    }

    /// The triangulation so far.
    pub fn finish(self, insertions: Vec<Insertion>) -> TileMesh {
        let max_error = self.cand.iter().map(|c| c.0).fold(0.0, f64::max);
        TileMesh {
            points: self
                .pts
                .iter()
                .map(|p| [p[0] as u32, p[1] as u32])
                .collect(),
            triangles: self.tris.iter().map(|t| t.v).collect(),
            insertions,
            max_error,
        }
    }
}

const LANES: usize = 8;

/// Largest `|row[k] - (z0 + dz k)|`.
#[inline]
fn row_max(row: &[f32], z0: f64, dz: f64) -> f64 {
    let mut acc = [0f64; LANES];
    let mut chunks = row.chunks_exact(LANES);
    let mut k0 = 0.0;
    for ch in &mut chunks {
        for (l, (a, &h)) in acc.iter_mut().zip(ch).enumerate() {
            let e = (f64::from(h) - (z0 + dz * (k0 + l as f64))).abs();
            *a = if e > *a { e } else { *a };
        }
        k0 += LANES as f64;
    }
    let mut m = acc.iter().copied().fold(0.0, f64::max);
    for (l, &h) in chunks.remainder().iter().enumerate() {
        let e = (f64::from(h) - (z0 + dz * (k0 + l as f64))).abs();
        if e > m {
            m = e;
        }
    }
    m
}

/// The first `k` where the error equals `m` (computed exactly as in [`row_max`]).
#[inline]
fn row_argmax(row: &[f32], z0: f64, dz: f64, m: f64) -> usize {
    let mut chunks = row.chunks_exact(LANES);
    let mut k0 = 0.0;
    let mut base = 0;
    for ch in &mut chunks {
        for (l, &h) in ch.iter().enumerate() {
            let e = (f64::from(h) - (z0 + dz * (k0 + l as f64))).abs();
            if e == m {
                return base + l;
            }
        }
        k0 += LANES as f64;
        base += LANES;
    }
    for (l, &h) in chunks.remainder().iter().enumerate() {
        let e = (f64::from(h) - (z0 + dz * (k0 + l as f64))).abs();
        if e == m {
            return base + l;
        }
    }
    0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tile(w: u32, h: u32) -> Tile {
        Tile {
            x0: 0,
            y0: 0,
            x1: w - 1,
            y1: h - 1,
            locked: [false; 4],
        }
    }

    #[test]
    fn predicates_are_exact() {
        assert!(orient([0, 0], [1, 0], [0, 1]) > 0);
        assert_eq!(orient([0, 0], [2, 2], [5, 5]), 0);
        // (0,0), (2,0), (2,2), (0,2) are cocircular.
        assert_eq!(incircle([0, 0], [2, 0], [2, 2], [0, 2]), 0);
        assert!(incircle([0, 0], [2, 0], [2, 2], [1, 1]) > 0);
        assert!(incircle([0, 0], [2, 0], [2, 2], [5, 5]) < 0);
    }

    #[test]
    fn a_plane_needs_only_the_corners() {
        let (w, h) = (40usize, 30usize);
        let z: Vec<f32> = (0..w * h)
            .map(|i| 0.5 + 0.01 * (i % w) as f32 - 0.02 * (i / w) as f32)
            .collect();
        let mut g = Greedy::new(&z, w, tile(w as u32, h as u32), 1e-4);
        let ins = g.refine(usize::MAX, |_| true);
        assert!(ins.is_empty());
        let m = g.finish(ins);
        assert_eq!((m.points.len(), m.triangles.len()), (4, 2));
        assert!(m.max_error < 1e-5);
    }

    #[test]
    fn a_spike_is_inserted_first_and_triangles_stay_positive() {
        let (w, h) = (33usize, 21usize);
        let mut z = vec![0f32; w * h];
        z[10 * w + 16] = 1.0;
        z[3 * w + 5] = 0.3;
        let mut g = Greedy::new(&z, w, tile(w as u32, h as u32), 0.01);
        let ins = g.refine(usize::MAX, |_| true);
        // The spike first; its fan then overshoots the flat neighbours, which
        // come next, before the smaller spike.
        assert_eq!(ins[0].error, 1.0);
        assert!(ins.iter().any(|i| (i.error - 0.3).abs() < 1e-6), "{ins:?}");
        let m = g.finish(ins);
        assert!(m.points.contains(&[16, 10]) && m.points.contains(&[5, 3]));
        for t in &m.triangles {
            let p = t.map(|i| m.points[i as usize].map(i64::from));
            assert!(orient(p[0], p[1], p[2]) > 0);
        }
        assert!(m.max_error <= 0.01);
    }
}
