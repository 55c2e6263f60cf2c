//! Per-segment geometry relative to the vanishing point, in one pass over a
//! label map: what `classify_planes` needs (does the segment meet the
//! horizon, the vertical line through V, on which side) and what `plane_tree`
//! needs (the lowest pixel, the bounding trapezoid, which segments touch).
//!
//! Points are pixel centres `(x + ½, y + ½)`. The pass walks each row in runs
//! of equal labels, so a label lookup costs one binary search per run, and
//! the extreme slopes of a run seen from V are at its ends (the slope of a
//! point on a row, seen from V, is monotonic along the row), so a run costs
//! O(1). Rows are split in fixed chunks whose results are merged in order:
//! every merged quantity is an integer or a min/max, so the result does not
//! depend on the thread count.

use std::collections::BTreeMap;

use rayon::prelude::*;

use crate::value::Labels;

/// The extreme slopes of a segment's pixels on one side of V.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Envelope {
    /// Smallest slope.
    pub min: f64,
    /// Largest slope.
    pub max: f64,
    /// Pixel-centre coordinate nearest V along the measuring axis (distance).
    pub near_v: f64,
    /// Pixel-centre coordinate farthest from V along the measuring axis (distance).
    pub far_v: f64,
}

impl Envelope {
    fn empty() -> Self {
        Self {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            near_v: f64::INFINITY,
            far_v: 0.0,
        }
    }
    fn add(&mut self, slope: f64, dist: f64) {
        self.min = self.min.min(slope);
        self.max = self.max.max(slope);
        self.near_v = self.near_v.min(dist);
        self.far_v = self.far_v.max(dist);
    }
    fn merge(&mut self, o: &Envelope) {
        self.min = self.min.min(o.min);
        self.max = self.max.max(o.max);
        self.near_v = self.near_v.min(o.near_v);
        self.far_v = self.far_v.max(o.far_v);
    }
    /// True when no pixel was added.
    pub fn is_empty(&self) -> bool {
        self.min > self.max
    }
}

/// What one segment's pixels say about its plane.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentGeometry {
    /// The label.
    pub label: u32,
    /// Pixels.
    pub area: usize,
    /// Bounding box `[x0, y0, x1, y1]`, inclusive pixel indices.
    pub bbox: [usize; 4],
    /// Sum of the `x` indices of the pixels in the lowest row (`bbox[3]`).
    pub lowest_x_sum: u64,
    /// Number of pixels in the lowest row.
    pub lowest_count: u64,
    /// Pixels on the horizon row left / right of V.
    pub horizon: [u64; 2],
    /// Pixels on the vertical line's column above / below V.
    pub vertical: [u64; 2],
    /// Slopes `(y − vy) / (vx − x)` (distance `vx − x`) of the pixels left of V,
    /// and `(y − vy) / (x − vx)` right of V: `[left, right]`. A wall's top and
    /// bottom edges are the lines through V with its extreme slopes.
    pub side_slopes: [Envelope; 2],
    /// Slopes `(x − vx) / (vy − y)` above V and `(x − vx) / (y − vy)` below V:
    /// `[above, below]`. A floor's or ceiling's side edges are the lines through
    /// V with its extreme slopes.
    pub level_slopes: [Envelope; 2],
}

impl SegmentGeometry {
    fn new(label: u32) -> Self {
        Self {
            label,
            area: 0,
            bbox: [usize::MAX, usize::MAX, 0, 0],
            lowest_x_sum: 0,
            lowest_count: 0,
            horizon: [0; 2],
            vertical: [0; 2],
            side_slopes: [Envelope::empty(); 2],
            level_slopes: [Envelope::empty(); 2],
        }
    }

    fn merge(&mut self, o: &SegmentGeometry) {
        if o.area == 0 {
            return;
        }
        self.area += o.area;
        // The lowest row: rows are merged in order, so a later chunk's lowest
        // row is at least as low.
        if o.bbox[3] > self.bbox[3] || self.lowest_count == 0 {
            self.lowest_x_sum = o.lowest_x_sum;
            self.lowest_count = o.lowest_count;
        } else if o.bbox[3] == self.bbox[3] {
            self.lowest_x_sum += o.lowest_x_sum;
            self.lowest_count += o.lowest_count;
        }
        self.bbox[0] = self.bbox[0].min(o.bbox[0]);
        self.bbox[1] = self.bbox[1].min(o.bbox[1]);
        self.bbox[2] = self.bbox[2].max(o.bbox[2]);
        self.bbox[3] = self.bbox[3].max(o.bbox[3]);
        for k in 0..2 {
            self.horizon[k] += o.horizon[k];
            self.vertical[k] += o.vertical[k];
            self.side_slopes[k].merge(&o.side_slopes[k]);
            self.level_slopes[k].merge(&o.level_slopes[k]);
        }
    }

    /// The centre of the segment's lowest pixel row: `(mean x + ½, y + ½)`.
    pub fn lowest_point(&self) -> [f64; 2] {
        let x = if self.lowest_count > 0 {
            self.lowest_x_sum as f64 / self.lowest_count as f64
        } else {
            self.bbox[0] as f64
        };
        [x + 0.5, self.bbox[3] as f64 + 0.5]
    }

    /// True when some pixel lies on the horizon row.
    pub fn crosses_horizon(&self) -> bool {
        self.horizon[0] + self.horizon[1] > 0
    }

    /// True when some pixel lies on the column of the vertical line through V.
    pub fn crosses_vertical(&self) -> bool {
        self.vertical[0] + self.vertical[1] > 0
    }
}

/// The geometry of every segment of `labels` (in the order of
/// `labels.segments`) seen from the vanishing point `vp`, and the number of
/// 4-neighbour pixel pairs between each pair of different labels
/// (`(a, b)` with `a < b`; 0 is skipped).
pub fn segment_geometry(labels: &Labels, vp: [f64; 2]) -> (Vec<SegmentGeometry>, Adjacency) {
    let r = &labels.raster;
    let (w, h) = r.size();
    let segs = &labels.segments;
    let [vx, vy] = vp;
    let horizon_row = (vy >= 0.0 && vy < h as f64).then(|| vy.floor() as usize);
    let vertical_col = (vx >= 0.0 && vx < w as f64).then(|| vx.floor() as usize);
    const CHUNK: usize = 64;
    let chunks: Vec<(Vec<SegmentGeometry>, Adjacency)> = (0..h.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut g: Vec<SegmentGeometry> =
                segs.iter().map(|s| SegmentGeometry::new(s.label)).collect();
            let mut adj = Adjacency::new();
            for y in c * CHUNK..((c + 1) * CHUNK).min(h) {
                let row = r.row(y);
                if y + 1 < h {
                    count_vertical_pairs(row, r.row(y + 1), &mut adj);
                }
                let yc = y as f64 + 0.5;
                let mut x0 = 0;
                while x0 < w {
                    let l = row[x0];
                    let mut x1 = x0 + 1;
                    while x1 < w && row[x1] == l {
                        x1 += 1;
                    }
                    if x1 < w && row[x1] != 0 && l != 0 {
                        *adj.entry(ordered(l, row[x1])).or_insert(0) += 1;
                    }
                    if l != 0
                        && let Ok(i) = segs.binary_search_by_key(&l, |s| s.label)
                    {
                        add_run(&mut g[i], y, x0, x1 - 1, yc, vp, horizon_row, vertical_col);
                    }
                    x0 = x1;
                }
            }
            (g, adj)
        })
        .collect();
    let mut out: Vec<SegmentGeometry> =
        segs.iter().map(|s| SegmentGeometry::new(s.label)).collect();
    let mut adj = Adjacency::new();
    for (g, a) in chunks {
        for (o, c) in out.iter_mut().zip(&g) {
            o.merge(c);
        }
        for (k, v) in a {
            *adj.entry(k).or_insert(0) += v;
        }
    }
    (out, adj)
}

/// Pixel pairs between two labels, keyed `(smaller, larger)`.
pub type Adjacency = BTreeMap<(u32, u32), u64>;

fn ordered(a: u32, b: u32) -> (u32, u32) {
    if a < b { (a, b) } else { (b, a) }
}

fn count_vertical_pairs(a: &[u32], b: &[u32], adj: &mut Adjacency) {
    for (&p, &q) in a.iter().zip(b) {
        if p != q && p != 0 && q != 0 {
            *adj.entry(ordered(p, q)).or_insert(0) += 1;
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn add_run(
    g: &mut SegmentGeometry,
    y: usize,
    x0: usize,
    x1: usize,
    yc: f64,
    vp: [f64; 2],
    horizon_row: Option<usize>,
    vertical_col: Option<usize>,
) {
    let [vx, vy] = vp;
    let n = x1 - x0 + 1;
    g.area += n;
    g.bbox[0] = g.bbox[0].min(x0);
    g.bbox[1] = g.bbox[1].min(y);
    g.bbox[2] = g.bbox[2].max(x1);
    if y > g.bbox[3] || g.lowest_count == 0 {
        g.bbox[3] = y;
        g.lowest_x_sum = 0;
        g.lowest_count = 0;
    }
    if y == g.bbox[3] {
        g.lowest_x_sum += (x0..=x1).map(|x| x as u64).sum::<u64>();
        g.lowest_count += n as u64;
    }
    // The run's parts strictly left and right of V (by pixel centre).
    let xl = (vx - 0.5).ceil() as i64 - 1; // last x with x + ½ < vx
    let xr = (vx - 0.5).floor() as i64 + 1; // first x with x + ½ > vx
    let (a, b) = (x0 as i64, x1 as i64);
    let left = (a <= xl).then(|| (a, b.min(xl)));
    let right = (b >= xr).then(|| (a.max(xr), b));
    if horizon_row == Some(y) {
        let len = |p: Option<(i64, i64)>| p.map_or(0, |(p, q)| (q - p + 1) as u64);
        g.horizon[0] += len(left);
        g.horizon[1] += len(right);
    }
    if let Some(col) = vertical_col
        && (x0..=x1).contains(&col)
    {
        g.vertical[usize::from(yc > vy)] += 1;
    }
    let dy = yc - vy;
    if let Some((p, q)) = left {
        for x in [p, q] {
            let d = vx - (x as f64 + 0.5);
            g.side_slopes[0].add(dy / d, d);
        }
    }
    if let Some((p, q)) = right {
        for x in [p, q] {
            let d = x as f64 + 0.5 - vx;
            g.side_slopes[1].add(dy / d, d);
        }
    }
    // Above or below V: the horizontal slopes of the run's ends.
    let d = dy.abs();
    if d > 0.0 {
        let k = usize::from(dy > 0.0);
        g.level_slopes[k].add((x0 as f64 + 0.5 - vx) / d, d);
        g.level_slopes[k].add((x1 as f64 + 0.5 - vx) / d, d);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::Raster;

    /// Brute force over pixels for comparison.
    fn brute(labels: &Labels, vp: [f64; 2]) -> Vec<SegmentGeometry> {
        let r = &labels.raster;
        let (w, h) = r.size();
        let mut out: Vec<_> = labels
            .segments
            .iter()
            .map(|s| SegmentGeometry::new(s.label))
            .collect();
        for y in 0..h {
            for x in 0..w {
                let l = *r.at(x, y);
                let Some(i) = labels.segments.iter().position(|s| s.label == l) else {
                    continue;
                };
                add_run(
                    &mut out[i],
                    y,
                    x,
                    x,
                    y as f64 + 0.5,
                    vp,
                    (vp[1] >= 0.0 && vp[1] < h as f64).then(|| vp[1].floor() as usize),
                    (vp[0] >= 0.0 && vp[0] < w as f64).then(|| vp[0].floor() as usize),
                );
            }
        }
        out
    }

    fn pattern() -> Labels {
        Labels::from_raster(Raster::from_fn(157, 300, |x, y| {
            let v = ((x * 7 + y * 3) / 40 + (x / 13)) % 5;
            if (x + y) % 97 == 0 { 0 } else { v as u32 + 1 }
        }))
    }

    #[test]
    fn runs_and_chunks_agree_with_a_pixel_by_pixel_pass() {
        let l = pattern();
        for vp in [[60.3, 100.7], [-20.0, 500.0], [156.9, 0.2], [77.5, 150.5]] {
            let (fast, _) = segment_geometry(&l, vp);
            let slow = brute(&l, vp);
            for (a, b) in fast.iter().zip(&slow) {
                assert_eq!(a.area, b.area);
                assert_eq!(a.bbox, b.bbox);
                assert_eq!(
                    (a.lowest_x_sum, a.lowest_count),
                    (b.lowest_x_sum, b.lowest_count)
                );
                assert_eq!(a.horizon, b.horizon, "{vp:?}");
                assert_eq!(a.vertical, b.vertical);
                for k in 0..2 {
                    for (e, f) in [
                        (a.side_slopes[k], b.side_slopes[k]),
                        (a.level_slopes[k], b.level_slopes[k]),
                    ] {
                        assert_eq!(e.is_empty(), f.is_empty());
                        if !e.is_empty() {
                            assert!((e.min - f.min).abs() < 1e-12 && (e.max - f.max).abs() < 1e-12);
                            assert!(
                                (e.near_v - f.near_v).abs() < 1e-12
                                    && (e.far_v - f.far_v).abs() < 1e-12
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn adjacency_counts_neighbour_pairs() {
        // 1 1 2
        // 3 3 2
        let l = Labels::from_raster(Raster::from_vec(3, 2, vec![1, 1, 2, 3, 3, 2]).unwrap());
        let (g, adj) = segment_geometry(&l, [1.5, 1.0]);
        assert_eq!(adj.get(&(1, 2)), Some(&1));
        assert_eq!(adj.get(&(1, 3)), Some(&2));
        assert_eq!(adj.get(&(2, 3)), Some(&1));
        assert_eq!(g[0].lowest_point(), [1.0, 0.5]);
        // The horizon row is row 1: label 3 has one pixel centre left of V
        // (0.5) and one on it (1.5), which counts on neither side.
        assert_eq!(g[2].horizon, [1, 0]);
        assert_eq!(g[1].horizon, [0, 1]);
    }

    #[test]
    fn same_result_on_one_thread() {
        let l = pattern();
        let a = segment_geometry(&l, [60.3, 100.7]);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| segment_geometry(&l, [60.3, 100.7]));
        assert_eq!(a, b);
    }
}
