//! `blend` (paper §2.4, Eq. 8): the final height map
//! `Z_final = Z_scene + Σₖ rₖ (λ_rough Z_rough + λ_main Z_main + λ_detail Z_detail + λ_prim Z_prim)`,
//! with global weights, per-segment overrides (by segment name or label), and the paper's
//! ordering rule: "the system prevents the user from generating, for a given object, a
//! surface whose relief exceeds the one of other objects closer to the observer".
//!
//! `rₖ` is a per-segment gain: by default 1 for segments whose plane is frontal (the
//! figures; or every segment when no scene is connected) and 0 for receding planes
//! (floors and walls stay flat, as in the paper's Fig. 10); `gain_by_segment` overrides it.
//!
//! The ordering rule: segment `j` is *nearer* than its neighbour `k` when it is in front
//! along (nearly) their whole shared border — at least 90 % of the border's pixel pairs have
//! `Z_scene(j) > Z_scene(k)` — as an occluding figure is; then every pixel of `k` is
//! clamped to at most the lowest scene height of `j` on that border. A receding plane such
//! as the floor is nearer than a figure standing on it only below its feet, so it does not
//! clamp the figure. Every clamp is reported: which segment, by which neighbour, how
//! many pixels and by how much.
//!
//! The main pass is one streaming sweep over the inputs (a per-label weight table, rows in
//! parallel); border statistics come from a second sweep over labels and `Z_scene`, and the
//! clamp touches only the segments that need it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, ParamValue, Params, PortSpec,
};
use crate::raster::Raster;
use crate::scene::{PlaneClass, Scene};
use crate::segments;
use crate::value::{Labels, PortType, Stat, Value};

/// The four volume contributions, in the order of Eq. 8.
pub const TERMS: [&str; 4] = ["rough", "main", "detail", "prim"];

/// Per-label weights for the four terms (already multiplied by `rₖ`).
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    /// `table[label] = [w_rough, w_main, w_detail, w_prim]`.
    pub table: Vec<[f32; 4]>,
}

/// One clamp made by the ordering rule.
#[derive(Clone, Debug, PartialEq)]
pub struct Clamp {
    /// The clamped segment.
    pub label: u32,
    /// The nearer neighbour that bounds it.
    pub by: u32,
    /// The bound (lowest scene height of `by` on the shared border).
    pub cap: f32,
    /// Pixels lowered.
    pub pixels: usize,
    /// Largest amount lowered.
    pub max_excess: f32,
}

/// Evaluates Eq. 8 without the ordering rule.
pub fn blend_heights(
    labels: &Raster<u32>,
    z_scene: &Raster<f32>,
    terms: [Option<&Raster<f32>>; 4],
    weights: &Weights,
) -> Raster<f32> {
    let (w, h) = z_scene.size();
    let mut out = Raster::filled(w, h, 0.0f32);
    let zero = [0.0f32; 4];
    // Labels come in runs along a row, and within a run the weights are
    // constant: each run is Z_scene plus one vectorisable axpy per term, in
    // Eq. 8's order (a non-finite volume sample adds nothing).
    out.par_rows_mut().for_each(|(y, dst)| {
        let lab = labels.row(y);
        dst.copy_from_slice(z_scene.row(y));
        let rows = terms.map(|t| t.map(|t| t.row(y)));
        let mut x = 0;
        while x < w {
            let l = lab[x];
            let end = segments::run_end(lab, x);
            let wt = weights.table.get(l as usize).unwrap_or(&zero);
            for (t, row) in rows.iter().enumerate() {
                if let Some(row) = row
                    && wt[t] != 0.0
                {
                    let k = wt[t];
                    for (d, &z) in dst[x..end].iter_mut().zip(&row[x..end]) {
                        *d += if z.is_finite() { k * z } else { 0.0 };
                    }
                }
            }
            x = end;
        }
    });
    out
}

/// Border statistics of every ordered pair of adjacent segments: for (k, j), the
/// differences `Z_scene(j) − Z_scene(k)` across the border and the scene heights of `j`
/// there, summarised.
#[derive(Clone, Debug, Default)]
struct Border {
    diffs: Vec<f32>,
    min_j: f32,
}

fn borders(labels: &Raster<u32>, z: &Raster<f32>) -> BTreeMap<(u32, u32), Border> {
    let (w, h) = labels.size();
    let chunks: Vec<BTreeMap<(u32, u32), Border>> = (0..h)
        .into_par_iter()
        .chunks(64)
        .map(|rows| {
            // Borders come in runs of the same pair: a small cache of the
            // last pairs seen saves most of the map lookups.
            let mut index: BTreeMap<(u32, u32), usize> = BTreeMap::new();
            let mut items: Vec<((u32, u32), Border)> = Vec::new();
            // Label 0 never forms a pair, so (0, 0) marks an empty slot.
            let mut recent: [((u32, u32), usize); 4] = [((0, 0), 0); 4];
            let mut add = |k: u32, j: u32, zk: f32, zj: f32| {
                if k == 0 || j == 0 || k == j {
                    return;
                }
                for (a, b, za, zb) in [(k, j, zk, zj), (j, k, zj, zk)] {
                    let key = (a, b);
                    let i = match recent.iter().find(|(rk, _)| *rk == key) {
                        Some(&(_, i)) => i,
                        None => {
                            let i = *index.entry(key).or_insert_with(|| {
                                items.push((
                                    key,
                                    Border {
                                        diffs: Vec::new(),
                                        min_j: f32::INFINITY,
                                    },
                                ));
                                items.len() - 1
                            });
                            recent.rotate_right(1);
                            recent[0] = (key, i);
                            i
                        }
                    };
                    let e = &mut items[i].1;
                    e.diffs.push(zb - za);
                    e.min_j = e.min_j.min(zb);
                }
            };
            for y in rows {
                let l0 = labels.row(y);
                let z0 = z.row(y);
                let next = (y + 1 < h).then(|| (labels.row(y + 1), z.row(y + 1)));
                for x in 0..w {
                    if x + 1 < w && l0[x] != l0[x + 1] {
                        add(l0[x], l0[x + 1], z0[x], z0[x + 1]);
                    }
                    if let Some((l1, z1)) = next
                        && l0[x] != l1[x]
                    {
                        add(l0[x], l1[x], z0[x], z1[x]);
                    }
                }
            }
            items.into_iter().collect::<BTreeMap<_, _>>()
        })
        .collect();
    // Merge in chunk order: deterministic whatever the thread count.
    let mut all: BTreeMap<(u32, u32), Border> = BTreeMap::new();
    for m in chunks {
        for (k, b) in m {
            let e = all.entry(k).or_insert(Border {
                diffs: Vec::new(),
                min_j: f32::INFINITY,
            });
            e.diffs.extend(b.diffs);
            e.min_j = e.min_j.min(b.min_j);
        }
    }
    all
}

/// The `q`-quantile (0–1) of `v` (0 for an empty slice).
fn quantile(v: &mut [f32], q: f64) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let i = ((v.len() - 1) as f64 * q).floor() as usize;
    let (_, m, _) = v.select_nth_unstable_by(i, f32::total_cmp);
    *m
}

/// Applies the ordering rule to `out` for the segments in `volume` (those with a
/// volume contribution), returning the clamps made.
pub fn apply_ordering(
    out: &mut Raster<f32>,
    labels: &Raster<u32>,
    z_scene: &Raster<f32>,
    volume: &[bool],
) -> Vec<Clamp> {
    const TOL: f32 = 1e-5;
    let mut caps: BTreeMap<u32, (f32, u32)> = BTreeMap::new();
    for ((k, j), mut b) in borders(labels, z_scene) {
        if !volume.get(k as usize).copied().unwrap_or(false) {
            continue;
        }
        if quantile(&mut b.diffs, 0.1) > TOL {
            let e = caps.entry(k).or_insert((f32::INFINITY, j));
            if b.min_j < e.0 {
                *e = (b.min_j, j);
            }
        }
    }
    let mut clamps = Vec::new();
    if caps.is_empty() {
        return clamps;
    }
    let max_label = caps.keys().next_back().copied().unwrap_or(0) as usize;
    let mut cap_of = vec![f32::INFINITY; max_label + 1];
    for (&k, &(c, _)) in &caps {
        cap_of[k as usize] = c;
    }
    // Per label: pixels lowered and the largest amount (a count and a max,
    // so the reduction order does not matter).
    let n_caps = cap_of.len();
    let totals: Vec<(usize, f32)> = out
        .par_rows_mut()
        .fold(
            || vec![(0usize, 0f32); n_caps],
            |mut acc, (y, dst)| {
                for (v, &l) in dst.iter_mut().zip(labels.row(y)) {
                    let li = l as usize;
                    if li < n_caps && *v > cap_of[li] {
                        let e = &mut acc[li];
                        e.0 += 1;
                        e.1 = e.1.max(*v - cap_of[li]);
                        *v = cap_of[li];
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![(0usize, 0f32); n_caps],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    x.0 += y.0;
                    x.1 = x.1.max(y.1);
                }
                a
            },
        );
    let totals = totals
        .into_iter()
        .enumerate()
        .filter(|(_, (n, _))| *n > 0)
        .map(|(l, t)| (l as u32, t));
    for (l, (n, e)) in totals {
        let (cap, by) = caps[&l];
        clamps.push(Clamp {
            label: l,
            by,
            cap,
            pixels: n,
            max_excess: e,
        });
    }
    clamps
}

fn weight_param(
    params: &Params<'_>,
    labels: &Labels,
    name: &str,
) -> Result<BTreeMap<u32, f64>, NodeError> {
    let mut out = BTreeMap::new();
    for (seg, v) in params.map(name)? {
        let s = crate::segments::find_segment(labels, name, seg)?;
        if let ParamValue::Float(f) = v {
            out.insert(s.label, *f);
        }
    }
    Ok(out)
}

/// Builds the per-label weight table from global weights, overrides and gains.
pub fn weights(
    labels: &Labels,
    scene: Option<&Scene>,
    global: [f64; 4],
    overrides: [&BTreeMap<u32, f64>; 4],
    gains: &BTreeMap<u32, f64>,
) -> Result<Weights, NodeError> {
    let max = labels.max_label() as usize;
    if max > 16_000_000 {
        return Err(NodeError::Invalid(format!(
            "labels go up to {max}; relabel them compactly (segment_ops) before blending"
        )));
    }
    let mut table = vec![[0.0f32; 4]; max + 1];
    for s in &labels.segments {
        let default_gain = match scene.and_then(|sc| sc.plane(s.label)) {
            Some(p) => {
                if matches!(p.class, PlaneClass::Frontal | PlaneClass::Unclassified) {
                    1.0
                } else {
                    0.0
                }
            }
            None => 1.0,
        };
        let r = gains.get(&s.label).copied().unwrap_or(default_gain);
        for t in 0..4 {
            let w = overrides[t].get(&s.label).copied().unwrap_or(global[t]);
            table[s.label as usize][t] = (r * w) as f32;
        }
    }
    Ok(Weights { table })
}

/// The `blend` node.
pub struct Blend;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "z_scene",
        PortType::Height,
        "the flat-layered scene (plane_gradients)",
    ),
    PortSpec::new("labels", PortType::Labels, "the segmentation"),
    PortSpec::optional(
        "scene",
        PortType::Scene,
        "plane classes: receding planes get no volume by default",
    ),
    PortSpec::optional("z_rough", PortType::Height, "inflation (inflate)"),
    PortSpec::optional("z_main", PortType::Height, "shape from shading (sfs)"),
    PortSpec::optional("z_detail", PortType::Height, "fine detail (detail)"),
    PortSpec::optional("z_prim", PortType::Height, "primitives (primitives)"),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new("height", PortType::Height, "Z_final")];
const WEIGHT: ParamKind = ParamKind::Float {
    default: 0.0,
    min: -10.0,
    max: 10.0,
    unit: "",
};
const GAIN: ParamKind = ParamKind::Float {
    default: 1.0,
    min: 0.0,
    max: 10.0,
    unit: "",
};
const fn weight(name: &'static str, default: f64, doc: &'static str) -> ParamSpec {
    ParamSpec {
        name,
        kind: ParamKind::Float {
            default,
            min: -10.0,
            max: 10.0,
            unit: "× scene depth",
        },
        doc,
    }
}
const PARAMS: &[ParamSpec] = &[
    weight(
        "rough",
        0.06,
        "λ_rough: weight of Z_rough (heights are fractions of the scene depth)",
    ),
    weight("main", 0.06, "λ_main: weight of Z_main"),
    weight(
        "detail",
        0.02,
        "λ_detail: weight of Z_detail (the paper advises below 0.05)",
    ),
    weight("prim", 0.06, "λ_prim: weight of Z_prim"),
    ParamSpec {
        name: "rough_by_segment",
        kind: ParamKind::Map { value: &WEIGHT },
        doc: "λ_rough per segment, overriding the global weight",
    },
    ParamSpec {
        name: "main_by_segment",
        kind: ParamKind::Map { value: &WEIGHT },
        doc: "λ_main per segment",
    },
    ParamSpec {
        name: "detail_by_segment",
        kind: ParamKind::Map { value: &WEIGHT },
        doc: "λ_detail per segment",
    },
    ParamSpec {
        name: "prim_by_segment",
        kind: ParamKind::Map { value: &WEIGHT },
        doc: "λ_prim per segment",
    },
    ParamSpec {
        name: "gain_by_segment",
        kind: ParamKind::Map { value: &GAIN },
        doc: "rₖ per segment (default 1 for frontal planes, 0 for receding ones)",
    },
    ParamSpec {
        name: "ordering",
        kind: ParamKind::Bool { default: true },
        doc: "clamp each object below the scene height of nearer objects it borders",
    },
];

impl Node for Blend {
    fn kind(&self) -> &'static str {
        "blend"
    }
    fn label(&self) -> &'static str {
        "Blend"
    }
    fn category(&self) -> &'static str {
        "Relief"
    }
    fn doc(&self) -> &'static str {
        "Eq. 8: Z_final = Z_scene + Σ rₖ (λ_rough Z_rough + λ_main Z_main + λ_detail Z_detail + \
         λ_prim Z_prim), with per-segment overrides and the paper's ordering rule (no object \
         rises above a nearer object it borders), reporting every clamp."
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
        let z_scene = inputs.height("z_scene")?;
        let labels = inputs.labels("labels")?;
        let size = z_scene.size();
        crate::check::same_size("labels", labels.raster.size(), "z_scene", size)?;
        let mut terms: [Option<&Raster<f32>>; 4] = [None; 4];
        for (t, name) in TERMS.iter().enumerate() {
            let port = format!("z_{name}");
            if let Some(z) = inputs.height_opt(&port)? {
                crate::check::same_size(&port, z.size(), "z_scene", size)?;
                terms[t] = Some(z.as_ref());
            }
        }
        let global = [
            params.float("rough")?,
            params.float("main")?,
            params.float("detail")?,
            params.float("prim")?,
        ];
        let o = [
            weight_param(params, labels, "rough_by_segment")?,
            weight_param(params, labels, "main_by_segment")?,
            weight_param(params, labels, "detail_by_segment")?,
            weight_param(params, labels, "prim_by_segment")?,
        ];
        let gains = weight_param(params, labels, "gain_by_segment")?;
        let scene = inputs.scene_opt("scene")?;
        let wts = weights(
            labels,
            scene.map(|s| s.as_ref()),
            global,
            [&o[0], &o[1], &o[2], &o[3]],
            &gains,
        )?;
        let mut out = blend_heights(&labels.raster, z_scene, terms, &wts);
        ctx.progress(0.7)?;
        let mut clamps = Vec::new();
        if params.bool("ordering")? {
            let volume: Vec<bool> = wts
                .table
                .iter()
                .map(|w| w.iter().any(|&v| v != 0.0))
                .collect();
            clamps = apply_ordering(&mut out, &labels.raster, z_scene, &volume);
        }
        let name = |l: u32| labels.name_of(l).unwrap_or("?").to_string();
        let mut report = String::new();
        for c in &clamps {
            let _ = writeln!(
                report,
                "{} clamped below {} (nearer) at {:.4}: {} px lowered, by up to {:.4}",
                name(c.label),
                name(c.by),
                c.cap,
                c.pixels,
                c.max_excess
            );
        }
        if report.is_empty() {
            report.push_str("no clamping needed\n");
        }
        let pixels: usize = clamps.iter().map(|c| c.pixels).sum();
        Ok(Outputs::new(vec![Value::Height(Arc::new(out))])
            .with_stat("clamped_segments", Stat::Int(clamps.len() as i64))
            .with_stat("clamped_pixels", Stat::Int(pixels as i64))
            .with_stat("ordering_report", Stat::Text(report)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::value::Segment;

    /// A far object (label 2, scene 0.3) beside a nearer one (label 3, scene 0.5) on a
    /// floor ramp (label 1).
    fn scene() -> (Labels, Raster<f32>, Raster<f32>) {
        let (w, h) = (20, 10);
        let labels = Raster::from_fn(w, h, |x, y| match (x, y) {
            (2..=9, 1..=6) => 2,
            (10..=16, 2..=8) => 3,
            _ => 1,
        });
        let z_scene = Raster::from_fn(w, h, |x, y| match *labels.at(x, y) {
            2 => 0.3,
            3 => 0.5,
            _ => y as f32 / 10.0,
        });
        // A volume of 1.0 everywhere: far object 2 would reach 1.3 > 0.5.
        let vol = Raster::filled(w, h, 1.0);
        let mut l = Labels::from_raster(labels);
        l.segments = vec![
            Segment {
                label: 1,
                name: "floor".into(),
            },
            Segment {
                label: 2,
                name: "far".into(),
            },
            Segment {
                label: 3,
                name: "near".into(),
            },
        ];
        (l, z_scene, vol)
    }

    #[test]
    fn eq_8_adds_weighted_volumes_per_segment() {
        let (labels, z_scene, vol) = scene();
        let gains = BTreeMap::from([(1, 0.0)]);
        let empty = BTreeMap::new();
        let over = BTreeMap::from([(3, 0.5)]);
        let wts = weights(
            &labels,
            None,
            [0.1, 0.0, 0.0, 0.0],
            [&over, &empty, &empty, &empty],
            &gains,
        )
        .unwrap();
        let out = blend_heights(
            &labels.raster,
            &z_scene,
            [Some(&vol), None, None, None],
            &wts,
        );
        assert_eq!(*out.at(0, 9), 0.9, "floor keeps its scene height (gain 0)");
        assert!((out.at(3, 3) - 0.4).abs() < 1e-6, "far: 0.3 + 0.1");
        assert!(
            (out.at(12, 5) - 1.0).abs() < 1e-6,
            "near: 0.5 + 0.5 override"
        );
    }

    #[test]
    fn a_far_object_above_its_nearer_neighbour_is_clamped_and_reported() {
        let (labels, z_scene, vol) = scene();
        let gains = BTreeMap::from([(1, 0.0)]);
        let empty = BTreeMap::new();
        let wts = weights(
            &labels,
            None,
            [1.0, 0.0, 0.0, 0.0],
            [&empty, &empty, &empty, &empty],
            &gains,
        )
        .unwrap();
        let mut out = blend_heights(
            &labels.raster,
            &z_scene,
            [Some(&vol), None, None, None],
            &wts,
        );
        let volume: Vec<bool> = wts.table.iter().map(|w| w[0] != 0.0).collect();
        let clamps = apply_ordering(&mut out, &labels.raster, &z_scene, &volume);
        assert_eq!(clamps.len(), 1, "{clamps:?}");
        let c = &clamps[0];
        assert_eq!((c.label, c.by), (2, 3));
        assert_eq!(c.cap, 0.5);
        assert_eq!(c.pixels, 8 * 6);
        assert!((c.max_excess - 0.8).abs() < 1e-6);
        assert!(
            labels
                .raster
                .data()
                .iter()
                .zip(out.data())
                .all(|(&l, &v)| l != 2 || v <= 0.5)
        );
        // The nearer object is not clamped by the far one, nor by the floor it stands on.
        assert!((out.at(12, 5) - 1.5).abs() < 1e-6);
    }

    #[test]
    fn objects_standing_on_the_floor_are_not_clamped_by_it() {
        // A figure (2) at the floor height of its feet row; the floor (1) ramps up
        // below it and down above it.
        let (w, h) = (12, 12);
        let labels = Raster::from_fn(w, h, |x, y| {
            if (4..8).contains(&x) && (2..8).contains(&y) {
                2
            } else {
                1
            }
        });
        let z = Raster::from_fn(w, h, |x, y| {
            if *labels.at(x, y) == 2 {
                0.7
            } else {
                y as f32 / 10.0
            }
        });
        let mut out = z.clone();
        out.data_mut()
            .iter_mut()
            .zip(labels.data())
            .for_each(|(v, &l)| {
                if l == 2 {
                    *v += 0.2
                }
            });
        let clamps = apply_ordering(&mut out, &labels, &z, &[false, false, true]);
        assert!(clamps.is_empty(), "{clamps:?}");
    }

    #[test]
    fn unknown_segment_in_an_override_is_a_clear_error() {
        let (labels, _, _) = scene();
        let values = [ParamValue::Map(BTreeMap::from([(
            "sky".to_string(),
            ParamValue::Float(1.0),
        )]))];
        const SPECS: &[ParamSpec] = &[ParamSpec {
            name: "gain_by_segment",
            kind: ParamKind::Map { value: &GAIN },
            doc: "",
        }];
        let files = BTreeMap::new();
        let p = Params::new(SPECS, &values, &files);
        let e = weight_param(&p, &labels, "gain_by_segment")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("\"sky\"") && e.contains("\"floor\", \"far\", \"near\""),
            "{e}"
        );
    }
}
