//! `segment_ops`: tidying a segmentation (SPEC §5.3): merge named segments,
//! fill holes, remove specks, relabel compactly.
//!
//! In that order: `merge` maps segments onto others (a figure split in two,
//! the fragments of an automatic segmentation); `fill_holes` gives each
//! unlabelled (0) area that does not touch the image border to the segment
//! that surrounds most of it; `remove_specks_frac` gives every connected
//! piece (4-connected) of a segment smaller than that share of the image to
//! the neighbour it shares the longest border with; `relabel` renumbers the
//! segments that remain 1..k in their label order, keeping names. Specks
//! are visited in raster order, so the result is deterministic.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
};
use crate::raster::Raster;
use crate::value::{Labels, PortType, Segment, Stat, Value};

/// What [`segment_ops`] should do.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SegmentOps {
    /// Segment name → the segment it merges into.
    pub merge: BTreeMap<String, String>,
    /// Fill unlabelled holes.
    pub fill_holes: bool,
    /// Pieces under this many pixels go to a neighbour (0: none).
    pub min_piece_px: usize,
    /// Renumber 1..k.
    pub relabel: bool,
}

/// What [`segment_ops`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OpsReport {
    /// Segments merged away.
    pub merged: usize,
    /// Pixels of holes filled.
    pub hole_px: usize,
    /// Specks removed.
    pub specks: usize,
}

/// The 4-connected components of `r`: per pixel the component index, and
/// for each component its value, pixel count and whether it touches the border.
fn components(r: &Raster<u32>) -> (Vec<u32>, Vec<(u32, usize, bool)>) {
    let (w, h) = r.size();
    let mut comp = vec![u32::MAX; w * h];
    let mut info = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if comp[start] != u32::MAX {
            continue;
        }
        let v = r.data()[start];
        let id = info.len() as u32;
        let (mut n, mut border) = (0usize, false);
        comp[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            n += 1;
            let (x, y) = (i % w, i / w);
            border |= x == 0 || y == 0 || x + 1 == w || y + 1 == h;
            let mut visit = |j: usize| {
                if comp[j] == u32::MAX && r.data()[j] == v {
                    comp[j] = id;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        info.push((v, n, border));
    }
    (comp, info)
}

/// Gives each component for which `take` holds the value it borders most
/// (ties to the smaller value; `allow_zero` decides if 0 may win). Returns
/// how many components and pixels changed.
fn absorb(
    r: &mut Raster<u32>,
    take: impl Fn(u32, usize, bool) -> bool,
    allow_zero: bool,
) -> (usize, usize) {
    let (w, h) = r.size();
    let (comp, info) = components(r);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); info.len()];
    for (i, &c) in comp.iter().enumerate() {
        if take(info[c as usize].0, info[c as usize].1, info[c as usize].2) {
            members[c as usize].push(i);
        }
    }
    let (mut n, mut px) = (0, 0);
    for (c, pixels) in members.iter().enumerate() {
        if pixels.is_empty() {
            continue;
        }
        let mut border: BTreeMap<u32, usize> = BTreeMap::new();
        for &i in pixels {
            let (x, y) = (i % w, i / w);
            let nb = [
                (x > 0).then(|| i - 1),
                (x + 1 < w).then(|| i + 1),
                (y > 0).then(|| i - w),
                (y + 1 < h).then(|| i + w),
            ];
            for j in nb.into_iter().flatten() {
                if comp[j] != c as u32 {
                    let v = r.data()[j];
                    if v != 0 || allow_zero {
                        *border.entry(v).or_default() += 1;
                    }
                }
            }
        }
        // Most shared border; the BTreeMap visits smaller values first.
        let Some((&to, _)) = border.iter().rev().max_by_key(|&(_, n)| *n) else {
            continue;
        };
        for &i in pixels {
            r.data_mut()[i] = to;
        }
        n += 1;
        px += pixels.len();
    }
    (n, px)
}

/// Applies `ops` to `labels` (see the module docs).
pub fn segment_ops(labels: &Labels, ops: &SegmentOps) -> Result<(Labels, OpsReport), NodeError> {
    let mut r = labels.raster.clone();
    let mut report = OpsReport::default();
    let mut map: Vec<u32> = (0..=labels.max_label()).collect();
    for (from, to) in &ops.merge {
        let a = crate::segments::find_segment(labels, "merge", from)?.label;
        let b = crate::segments::find_segment(labels, "merge", to)?.label;
        map[a as usize] = b;
        report.merged += 1;
    }
    // Follow chains (a → b → c) so every label lands on a final target.
    for l in 0..map.len() {
        let mut t = map[l];
        for _ in 0..map.len() {
            if map[t as usize] == t {
                break;
            }
            t = map[t as usize];
        }
        map[l] = t;
    }
    for v in r.data_mut() {
        *v = map[*v as usize];
    }
    if ops.fill_holes {
        report.hole_px = absorb(&mut r, |v, _, border| v == 0 && !border, false).1;
    }
    if ops.min_piece_px > 1 {
        let min = ops.min_piece_px;
        report.specks = absorb(&mut r, |v, n, _| v != 0 && n < min, true).0;
    }
    let mut present = vec![false; map.len()];
    for &v in r.data() {
        present[v as usize] = true;
    }
    let kept: Vec<&Segment> = labels
        .segments
        .iter()
        .filter(|s| present[s.label as usize])
        .collect();
    if !ops.relabel {
        let segments = kept.into_iter().cloned().collect();
        return Ok((
            Labels {
                raster: r,
                segments,
            },
            report,
        ));
    }
    let mut new = vec![0u32; map.len()];
    let segments: Vec<Segment> = kept
        .iter()
        .enumerate()
        .map(|(i, s)| {
            new[s.label as usize] = i as u32 + 1;
            Segment {
                label: i as u32 + 1,
                name: s.name.clone(),
            }
        })
        .collect();
    for v in r.data_mut() {
        *v = new[*v as usize];
    }
    Ok((
        Labels {
            raster: r,
            segments,
        },
        report,
    ))
}

/// The `segment_ops` node.
pub struct SegmentOpsNode;

const INPUTS: &[PortSpec] = &[PortSpec::new("labels", PortType::Labels, "a segmentation")];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "labels",
    PortType::Labels,
    "the tidied segmentation",
)];
const TEXT: ParamKind = ParamKind::Text { default: "" };
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "merge",
        kind: ParamKind::Map { value: &TEXT },
        doc: "segment → the segment it merges into (names or label numbers)",
    },
    ParamSpec {
        name: "fill_holes",
        kind: ParamKind::Bool { default: false },
        doc: "unlabelled areas not touching the border go to the segment around them",
    },
    ParamSpec {
        name: "remove_specks_frac",
        kind: ParamKind::Float {
            default: 0.0,
            min: 0.0,
            max: 0.1,
            unit: "frac of area",
        },
        doc: "connected pieces smaller than this share of the image go to the neighbour they \
              border most (0: keep all)",
    },
    ParamSpec {
        name: "relabel",
        kind: ParamKind::Bool { default: true },
        doc: "renumber the remaining segments 1..k in label order, keeping their names",
    },
];

impl Node for SegmentOpsNode {
    fn kind(&self) -> &'static str {
        "segment_ops"
    }
    fn label(&self) -> &'static str {
        "Segment operations"
    }
    fn category(&self) -> &'static str {
        "Segmentation"
    }
    fn doc(&self) -> &'static str {
        "Tidies a segmentation: merges named segments into others, fills unlabelled holes from \
         the segment around them, gives specks below a size to the neighbour they border most, \
         and renumbers the segments compactly, keeping their names."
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
        _ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let labels = inputs.labels("labels")?;
        let merge = params
            .map("merge")?
            .iter()
            .filter_map(|(k, v)| match v {
                ParamValue::Text(t) => Some((k.clone(), t.clone())),
                _ => None,
            })
            .collect();
        let ops = SegmentOps {
            merge,
            fill_holes: params.bool("fill_holes")?,
            min_piece_px: (params.float("remove_specks_frac")? * labels.raster.len() as f64).round()
                as usize,
            relabel: params.bool("relabel")?,
        };
        let (out, r) = segment_ops(labels, &ops)?;
        let n = out.segments.len() as i64;
        Ok(Outputs::new(vec![Value::Labels(Arc::new(out))])
            .with_stat("segments", Stat::Int(n))
            .with_stat("merged", Stat::Int(r.merged as i64))
            .with_stat("hole_px", Stat::Int(r.hole_px as i64))
            .with_stat("specks", Stat::Int(r.specks as i64)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(rows: &[&[u32]]) -> Labels {
        let w = rows[0].len();
        let data: Vec<u32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        Labels::from_raster(Raster::from_vec(w, rows.len(), data).unwrap())
    }

    #[test]
    fn merge_follows_chains_and_keeps_target_names() {
        let l = labels(&[&[1, 2, 3, 4]]);
        let mut ops = SegmentOps {
            relabel: true,
            ..Default::default()
        };
        ops.merge.insert("segment_1".into(), "segment_2".into());
        ops.merge.insert("segment_2".into(), "3".into());
        let (out, r) = segment_ops(&l, &ops).unwrap();
        assert_eq!(out.raster.data(), &[1, 1, 1, 2]);
        let names: Vec<_> = out.segments.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["segment_3", "segment_4"]);
        assert_eq!(r.merged, 2);
    }

    #[test]
    fn an_unknown_segment_lists_the_known_ones() {
        let l = labels(&[&[1, 2]]);
        let mut ops = SegmentOps::default();
        ops.merge.insert("st_peter".into(), "segment_1".into());
        let e = segment_ops(&l, &ops).unwrap_err().to_string();
        assert!(
            e.contains("\"st_peter\"") && e.contains("\"segment_1\", \"segment_2\""),
            "{e}"
        );
    }

    #[test]
    fn holes_fill_from_the_surrounding_segment_but_border_gaps_stay() {
        let l = labels(&[
            &[0, 1, 1, 1, 1],
            &[1, 1, 0, 0, 1],
            &[1, 1, 0, 2, 1],
            &[1, 1, 1, 1, 1],
        ]);
        let ops = SegmentOps {
            fill_holes: true,
            ..Default::default()
        };
        let (out, r) = segment_ops(&l, &ops).unwrap();
        assert_eq!(out.raster.row(1), &[1, 1, 1, 1, 1]);
        assert_eq!(*out.raster.at(0, 0), 0);
        assert_eq!(*out.raster.at(3, 2), 2);
        assert_eq!(r.hole_px, 3);
    }

    #[test]
    fn specks_go_to_the_neighbour_with_the_longest_border() {
        let l = labels(&[
            &[1, 1, 1, 2, 2],
            &[1, 3, 1, 2, 2],
            &[1, 1, 4, 2, 2],
            &[1, 1, 2, 2, 2],
        ]);
        let ops = SegmentOps {
            min_piece_px: 2,
            relabel: true,
            ..Default::default()
        };
        let (out, r) = segment_ops(&l, &ops).unwrap();
        // 3 is surrounded by 1; 4 borders 1 twice and 2 twice: the tie goes to 1.
        assert_eq!(out.raster.row(1), &[1, 1, 1, 2, 2]);
        assert_eq!(*out.raster.at(2, 2), 1);
        assert_eq!(out.segments.len(), 2);
        assert_eq!(r.specks, 2);
    }

    #[test]
    fn without_relabel_labels_keep_their_numbers() {
        let l = labels(&[&[5, 5, 9]]);
        let ops = SegmentOps::default();
        let (out, _) = segment_ops(&l, &ops).unwrap();
        assert_eq!(out.raster.data(), &[5, 5, 9]);
        let ops = SegmentOps {
            relabel: true,
            ..Default::default()
        };
        let (out, _) = segment_ops(&l, &ops).unwrap();
        assert_eq!(out.raster.data(), &[1, 1, 2]);
        assert_eq!(out.name_of(2), Some("segment_9"));
    }
}
