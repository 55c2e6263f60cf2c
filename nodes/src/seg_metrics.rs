//! Standard measures of a segmentation against ground truth, used by the
//! accuracy tests of `auto_segment` and `snap_outline` (and by anyone
//! comparing segmentations).
//!
//! * **Boundary pixels** of a label raster: pixels whose right or lower
//!   4-neighbour has another label (one pixel per label change, on its upper
//!   or left side, so a segmentation equal to the truth has the same boundary).
//! * **Boundary recall** at tolerance `r` (Neubert & Protzel 2012; Achanta et
//!   al. 2012, SLIC): the fraction of true boundary pixels that have a
//!   boundary pixel of the segmentation within Euclidean distance `r`.
//! * **Under-segmentation error** (Neubert & Protzel 2012, the "corrected"
//!   form that does not punish a region for a few stray pixels):
//!   `UE = (1/N) Σ_S Σ_{P ∩ S ≠ ∅} min(|P ∩ S|, |P \ S|)` over true segments
//!   `S` and regions `P`, `N` the number of pixels: the share of pixels of
//!   regions that leak across a true boundary, counting the smaller side.
//! * **Mean boundary distance** of an outline: the mean over its pixels of the
//!   Euclidean distance to the nearest true boundary pixel.

use std::collections::HashMap;

use crate::raster::Raster;

/// The boundary pixels of `labels` (see the module docs).
pub fn boundary(labels: &Raster<u32>) -> Raster<bool> {
    let (w, h) = labels.size();
    Raster::from_fn(w, h, |x, y| {
        let l = *labels.at(x, y);
        (x + 1 < w && *labels.at(x + 1, y) != l) || (y + 1 < h && *labels.at(x, y + 1) != l)
    })
}

/// Boundary recall of `seg` against `truth` at tolerance `r` px.
pub fn boundary_recall(seg: &Raster<u32>, truth: &Raster<u32>, r: f64) -> f64 {
    let (w, h) = truth.size();
    let bt = boundary(truth);
    let bs = boundary(seg);
    let ri = r.floor() as isize;
    let offsets: Vec<(isize, isize)> = (-ri..=ri)
        .flat_map(|dy| (-ri..=ri).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| ((dx * dx + dy * dy) as f64) <= r * r)
        .collect();
    let (mut total, mut hit) = (0u64, 0u64);
    for y in 0..h {
        for x in 0..w {
            if !bt.at(x, y) {
                continue;
            }
            total += 1;
            let found = offsets.iter().any(|&(dx, dy)| {
                bs.get(x as isize + dx, y as isize + dy)
                    .copied()
                    .unwrap_or(false)
            });
            hit += u64::from(found);
        }
    }
    if total == 0 {
        1.0
    } else {
        hit as f64 / total as f64
    }
}

/// Under-segmentation error of `seg` against `truth` (Neubert & Protzel).
pub fn undersegmentation_error(seg: &Raster<u32>, truth: &Raster<u32>) -> f64 {
    let mut overlap: HashMap<(u32, u32), u64> = HashMap::new();
    let mut region: HashMap<u32, u64> = HashMap::new();
    for (&p, &s) in seg.data().iter().zip(truth.data()) {
        *overlap.entry((p, s)).or_default() += 1;
        *region.entry(p).or_default() += 1;
    }
    let sum: u64 = overlap
        .iter()
        .map(|(&(p, _), &n)| n.min(region[&p] - n))
        .sum();
    sum as f64 / seg.len().max(1) as f64
}

/// Distance (px) from every pixel to the nearest `true` pixel of `mask`
/// (exact Euclidean, brute force within `max_r`; farther is `max_r`).
pub fn distance_to(mask: &Raster<bool>, max_r: usize) -> Raster<f32> {
    let (w, h) = mask.size();
    let pts: Vec<(isize, isize)> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| *mask.at(x, y))
        .map(|(x, y)| (x as isize, y as isize))
        .collect();
    let mut d = Raster::filled(w, h, (max_r * max_r) as f32);
    let r = max_r as isize;
    for &(px, py) in &pts {
        for y in (py - r).max(0)..(py + r + 1).min(h as isize) {
            for x in (px - r).max(0)..(px + r + 1).min(w as isize) {
                let dd = ((x - px) * (x - px) + (y - py) * (y - py)) as f32;
                let v = d.at_mut(x as usize, y as usize);
                if dd < *v {
                    *v = dd;
                }
            }
        }
    }
    d.map(|v| v.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn halves(w: usize, h: usize, split: usize) -> Raster<u32> {
        Raster::from_fn(w, h, |x, _| if x < split { 1 } else { 2 })
    }

    #[test]
    fn a_perfect_segmentation_scores_perfectly() {
        let t = halves(10, 6, 5);
        assert_eq!(boundary_recall(&t, &t, 0.0), 1.0);
        assert_eq!(undersegmentation_error(&t, &t), 0.0);
    }

    #[test]
    fn recall_depends_on_the_tolerance() {
        let t = halves(10, 6, 5);
        let s = halves(10, 6, 7);
        assert_eq!(boundary_recall(&s, &t, 1.0), 0.0);
        assert_eq!(boundary_recall(&s, &t, 2.0), 1.0);
        // One region for everything finds no boundary.
        let one = Raster::filled(10, 6, 1u32);
        assert_eq!(boundary_recall(&one, &t, 2.0), 0.0);
    }

    #[test]
    fn undersegmentation_counts_the_smaller_side_of_leaks() {
        let t = halves(10, 6, 5);
        // Region 2 leaks 2 columns (12 px) into segment 1: counted once for
        // segment 1 (min(12, 30)) and once for segment 2 (min(30, 12)).
        let s = halves(10, 6, 3);
        assert!((undersegmentation_error(&s, &t) - 24.0 / 60.0).abs() < 1e-12);
        // Over-segmentation costs nothing.
        let over = Raster::from_fn(10, 6, |x, y| (x + 10 * y) as u32);
        assert_eq!(undersegmentation_error(&over, &t), 0.0);
    }

    #[test]
    fn distances_are_euclidean() {
        let m = Raster::from_fn(5, 5, |x, y| (x, y) == (0, 0));
        let d = distance_to(&m, 10);
        assert!((d.at(3, 4) - 5.0).abs() < 1e-6);
    }
}
