//! Per-segment bookkeeping shared by the nodes that work segment by segment
//! (albedo, inflate, primitives, light): a dense numbering of the labels so
//! per-segment tables are plain `Vec`s indexed by a small integer, and
//! [`find_segment`], the lookup of a segment a parameter names, with the one
//! "unknown segment" error every node gives.
//!
//! Label maps from `load_labels` use labels 1..=K, but a [`Labels`] may hold
//! any `u32`; a lookup table indexed by label works up to [`MAX_LUT_LABEL`],
//! beyond that the raster is renumbered once (binary search per pixel).

use std::borrow::Cow;

use rayon::prelude::*;

use crate::node::{NodeError, param_error};
use crate::value::{Labels, Segment};

/// Largest label for which a direct lookup table (4 bytes per label value) is used.
pub const MAX_LUT_LABEL: u32 = 1 << 24;

/// Labels renumbered densely: index 0 is "unlabelled", `i` in 1..=K is
/// `labels.segments[i - 1]`.
pub struct Dense<'a> {
    /// The label of every pixel, possibly renumbered (then `lut` is the identity).
    pub pixels: Cow<'a, [u32]>,
    /// Label value → dense index.
    pub lut: Vec<u32>,
    /// Number of dense indices, K + 1 (index 0 included).
    pub count: usize,
}

impl Dense<'_> {
    /// The dense index of a pixel's (possibly renumbered) label.
    #[inline(always)]
    pub fn index(&self, label: u32) -> usize {
        self.lut[label as usize] as usize
    }

    /// The dense index of segment `i` of `labels.segments` (i.e. `i + 1`).
    pub fn of_segment(i: usize) -> usize {
        i + 1
    }
}

/// Builds the dense numbering of `labels`.
pub fn dense(labels: &Labels) -> Dense<'_> {
    let k = labels.segments.len();
    let max = labels.max_label();
    if max <= MAX_LUT_LABEL {
        let mut lut = vec![0u32; max as usize + 1];
        for (i, s) in labels.segments.iter().enumerate() {
            lut[s.label as usize] = i as u32 + 1;
        }
        Dense {
            pixels: Cow::Borrowed(labels.raster.data()),
            lut,
            count: k + 1,
        }
    } else {
        let segs = &labels.segments;
        let pixels: Vec<u32> = labels
            .raster
            .data()
            .par_iter()
            .with_min_len(4096)
            .map(|&l| {
                segs.binary_search_by_key(&l, |s| s.label)
                    .map_or(0, |i| i as u32 + 1)
            })
            .collect();
        Dense {
            pixels: Cow::Owned(pixels),
            lut: (0..=k as u32).collect(),
            count: k + 1,
        }
    }
}

/// One past the last index of the run of labels equal to `labels[start]`
/// that begins at `start` (`start < labels.len()`). Compares 16 labels at a
/// time (vectorised) while they all match, then one by one.
#[inline]
pub fn run_end(labels: &[u32], start: usize) -> usize {
    const BLOCK: usize = 16;
    let l = labels[start];
    let mut i = start + 1;
    while i + BLOCK <= labels.len()
        && labels[i..i + BLOCK]
            .iter()
            .fold(true, |all, &m| all & (m == l))
    {
        i += BLOCK;
    }
    while i < labels.len() && labels[i] == l {
        i += 1;
    }
    i
}

/// The segment `name` of `labels` (a name, or a label number such as "7"),
/// given in parameter `param`; else the one "unknown segment" error every
/// node gives, listing the first known names.
pub fn find_segment<'a>(
    labels: &'a Labels,
    param: &str,
    name: &str,
) -> Result<&'a Segment, NodeError> {
    labels.find(name).ok_or_else(|| {
        param_error(
            param,
            format!(
                "names segment \"{name}\", which is not in the labels; known segments: {}",
                known_names(labels)
            ),
        )
    })
}

/// The names of the first segments, for "unknown segment" errors.
pub fn known_names(labels: &Labels) -> String {
    const MAX: usize = 20;
    let mut names: Vec<String> = labels
        .segments
        .iter()
        .take(MAX)
        .map(|s| format!("\"{}\"", s.name))
        .collect();
    if labels.segments.len() > MAX {
        names.push(format!("… ({} in all)", labels.segments.len()));
    }
    if names.is_empty() {
        "none (the label map has no segments)".to_string()
    } else {
        names.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::Raster;

    #[test]
    fn an_unknown_segment_names_the_parameter_and_lists_a_few_known_ones() {
        let many = Labels::from_raster(Raster::from_fn(30, 10, |x, y| (y * 30 + x) as u32 + 1));
        assert_eq!(find_segment(&many, "p", "segment_7").unwrap().label, 7);
        let e = find_segment(&many, "merge", "sky").unwrap_err().to_string();
        assert!(e.contains("`merge`") && e.contains("\"sky\""), "{e}");
        assert!(
            e.contains("\"segment_20\"") && !e.contains("\"segment_21\""),
            "{e}"
        );
        assert!(e.contains("(300 in all)"), "{e}");
        let none = Labels::from_raster(Raster::from_vec(2, 1, vec![0, 0]).unwrap());
        let e = find_segment(&none, "p", "sky").unwrap_err().to_string();
        assert!(e.contains("none (the label map has no segments)"), "{e}");
    }

    #[test]
    fn small_and_huge_labels_give_the_same_numbering() {
        let small = Labels::from_raster(Raster::from_vec(4, 1, vec![0, 7, 3, 7]).unwrap());
        let huge =
            Labels::from_raster(Raster::from_vec(4, 1, vec![0, u32::MAX, 3, u32::MAX]).unwrap());
        let (a, b) = (dense(&small), dense(&huge));
        let ia: Vec<usize> = a.pixels.iter().map(|&l| a.index(l)).collect();
        let ib: Vec<usize> = b.pixels.iter().map(|&l| b.index(l)).collect();
        assert_eq!(ia, vec![0, 2, 1, 2]);
        assert_eq!(ia, ib);
        assert_eq!((a.count, b.count), (3, 3));
    }
}
