//! `snap_outline`: coarse outlines snapped onto the painting's edges with
//! intelligent scissors (livewire, Mortensen & Barrett 1995), the tool the
//! paper's GUI uses to segment (§2.1: "the objects outlines are detected
//! using the interactive livewire boundary extraction algorithm").
//!
//! For each polygon, every vertex first moves to the strongest edge pixel
//! within `snap_radius_frac` (M&B's cursor snap), then each pair of
//! consecutive vertices is joined by the least-cost path through the edge
//! cost map inside a corridor of `corridor_frac` around the straight edge
//! ([`livewire::livewire`], which the editor calls interactively). Edges
//! that should not move stay straight: edges along the image border, edges
//! mostly hidden under later shapes (their true outline is not visible, so
//! there is nothing to snap to), and every edge of an SVG element marked
//! `data-snap="false"` (e.g. straight architecture).
//!
//! The node snaps the shapes of an SVG (as [`crate::svg_labels`] reads them)
//! and/or polygons given as a parameter, and rasterises the snapped outlines
//! into labels the same way (document order, no anti-aliasing). [`snap_svg`]
//! writes the snapped outlines back into the SVG text, keeping every other
//! attribute, for files such as `graphs/tabitha_segments.svg`.

pub mod livewire;

use std::collections::BTreeSet;
use std::sync::Arc;

use tiny_skia::{FillRule, Path, PathBuilder, Transform};

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
};
use crate::raster::Raster;
use crate::svg_labels::{
    SvgDoc, compact_labels, labels_by_name, paint_shapes, parse_svg, raster_fit,
};
use crate::value::{Labels, PortType, Stat, Value};

pub use livewire::{livewire, livewire_refined, snap_point};

/// Snapping parameters in pixels of the raster being snapped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnapParams {
    /// Half-width of the corridor around each edge, px.
    pub corridor_px: f64,
    /// How far a vertex may move to the strongest nearby edge, px.
    pub snap_radius_px: f64,
    /// Gaussian σ before the gradient, px.
    pub sigma_px: f64,
}

/// Snaps the closed polygon `poly` (raster coordinates, pixel `(x, y)`
/// covering `[x, x+1) × [y, y+1)`) onto the edges of `gray`. Edge `i` joins
/// vertex `i` to `i + 1`; where `keep[i]` is true it stays straight, and a
/// vertex moves only when neither of its edges is kept. Returns the snapped
/// outline as pixel centres (or kept vertices), closed implicitly.
pub fn snap_polygon(
    gray: &Raster<f32>,
    poly: &[[f64; 2]],
    keep: &[bool],
    p: &SnapParams,
) -> Vec<[f64; 2]> {
    let n = poly.len();
    let (gw, gh) = gray.size();
    if n < 3 || gw == 0 || gh == 0 {
        return poly.to_vec();
    }
    let kept = |i: usize| keep.get(i).copied().unwrap_or(false);
    let pixel = |v: [f64; 2]| {
        [
            (v[0].floor().max(0.0) as usize).min(gw - 1),
            (v[1].floor().max(0.0) as usize).min(gh - 1),
        ]
    };
    // Snapped vertex pixels, or `None` where the vertex stays put.
    let snapped: Vec<Option<[usize; 2]>> = (0..n)
        .map(|i| {
            let fixed = kept(i) || kept((i + n - 1) % n);
            (!fixed).then(|| snap_point(gray, poly[i], p.snap_radius_px, p.sigma_px))
        })
        .collect();
    let centre = |q: [usize; 2]| [q[0] as f64 + 0.5, q[1] as f64 + 0.5];
    let mut out = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        let start = snapped[i].map_or(poly[i], centre);
        if kept(i) {
            out.push(start);
            continue;
        }
        let a = snapped[i].unwrap_or_else(|| pixel(poly[i]));
        let b = snapped[j].unwrap_or_else(|| pixel(poly[j]));
        let (_, pts) = livewire_refined(gray, a, b, p.corridor_px, p.sigma_px);
        if snapped[i].is_none() {
            out.push(poly[i]);
            out.extend(pts.iter().skip(1).take(pts.len().saturating_sub(2)));
        } else {
            out.extend(pts.iter().take(pts.len().saturating_sub(1)));
        }
    }
    out.dedup();
    out
}

/// Douglas–Peucker simplification of a closed outline to within `tol`.
pub fn simplify_closed(pts: &[[f64; 2]], tol: f64) -> Vec<[f64; 2]> {
    let n = pts.len();
    if n <= 4 {
        return pts.to_vec();
    }
    // Split at the point farthest from the first one.
    let far = (1..n)
        .max_by(|&a, &b| d2(pts[a], pts[0]).total_cmp(&d2(pts[b], pts[0])))
        .unwrap_or(n / 2);
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[far] = true;
    let ring: Vec<[f64; 2]> = pts
        .iter()
        .chain(std::iter::once(&pts[0]))
        .copied()
        .collect();
    dp(&ring, 0, far, tol, &mut keep);
    let mut keep_ring = vec![false; n + 1];
    dp(&ring, far, n, tol, &mut keep_ring);
    (0..n)
        .filter(|&i| keep[i] || keep_ring[i])
        .map(|i| pts[i])
        .collect()
}

fn d2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn dp(pts: &[[f64; 2]], i: usize, j: usize, tol: f64, keep: &mut [bool]) {
    // Iterative, so a long outline cannot overflow the stack.
    let mut stack = vec![(i, j)];
    while let Some((i, j)) = stack.pop() {
        if j <= i + 1 {
            continue;
        }
        let (a, b) = (pts[i], pts[j]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        let (mut best, mut at) = (0.0, i);
        for (k, q) in pts.iter().enumerate().take(j).skip(i + 1) {
            let d = if len > 0.0 {
                ((q[0] - a[0]) * dy - (q[1] - a[1]) * dx).abs() / len
            } else {
                d2(*q, a).sqrt()
            };
            if d > best {
                best = d;
                at = k;
            }
        }
        if best > tol {
            keep[at] = true;
            stack.push((i, at));
            stack.push((at, j));
        }
    }
}

/// Which edges of each polygon of `shapes[k]` stay straight: edges along the
/// border of the `size` canvas (in document units), edges mostly hidden in
/// `coarse` (labels in document order, scaled by `sxy`) under a later shape,
/// and all edges of shapes named in `frozen`.
fn kept_edges(
    label: u32,
    poly: &[[f64; 2]],
    doc_size: (f64, f64),
    coarse: &Raster<u32>,
    sxy: (f64, f64),
    frozen: bool,
) -> Vec<bool> {
    let n = poly.len();
    let (dw, dh) = doc_size;
    let on_border = |a: [f64; 2], b: [f64; 2]| {
        let t = 1.5;
        (a[0] <= t && b[0] <= t)
            || (a[1] <= t && b[1] <= t)
            || (a[0] >= dw - t && b[0] >= dw - t)
            || (a[1] >= dh - t && b[1] >= dh - t)
    };
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            if frozen || on_border(a, b) {
                return true;
            }
            // Sample the edge once per raster pixel; hidden where a later shape lies.
            let len = (d2(a, b).sqrt() * sxy.0.max(sxy.1)).ceil().max(1.0) as usize;
            let (mut hidden, mut total) = (0usize, 0usize);
            for s in 0..=len {
                let t = s as f64 / len as f64;
                let x = ((a[0] + t * (b[0] - a[0])) * sxy.0).floor() as isize;
                let y = ((a[1] + t * (b[1] - a[1])) * sxy.1).floor() as isize;
                if let Some(&l) = coarse.get(x, y) {
                    total += 1;
                    hidden += usize::from(l > label);
                }
            }
            total == 0 || hidden * 2 > total
        })
        .collect()
}

/// The polygons of one shape, each a list of points.
pub type ShapePolygons = Vec<Vec<[f64; 2]>>;

/// What snapping did, for statistics.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SnapReport {
    /// Polygons snapped.
    pub polygons: usize,
    /// Edges snapped with the livewire.
    pub edges_snapped: usize,
    /// Edges kept straight (border, hidden, or frozen).
    pub edges_kept: usize,
    /// Shapes not rewritten (rect, circle, ellipse elements) by [`snap_svg`].
    pub unchanged: Vec<String>,
}

/// The shapes of `doc` with their polygons snapped onto `gray` (which the
/// document is fitted onto as by `svg_labels`). Names in `frozen` are not
/// snapped. Returns, per shape, its snapped polygons in document units.
pub fn snap_doc(
    doc: &SvgDoc,
    gray: &Raster<f32>,
    frozen: &BTreeSet<String>,
    p: &SnapParams,
    ctx: &EvalCtx<'_>,
) -> Result<(Vec<ShapePolygons>, SnapReport), NodeError> {
    let size = gray.size();
    let sxy = (size.0 as f64 / doc.size.0, size.1 as f64 / doc.size.1);
    // Shape order, not names, decides what hides what: paint each shape's index.
    let order: Vec<u32> = (1..=doc.shapes.len() as u32).collect();
    let coarse = paint_shapes(
        doc.shapes
            .iter()
            .zip(&order)
            .map(|(s, &l)| (l, &s.path, s.fill_rule)),
        size,
        sxy,
    );
    let mut report = SnapReport::default();
    let mut out = Vec::with_capacity(doc.shapes.len());
    for (k, shape) in doc.shapes.iter().enumerate() {
        ctx.progress(k as f32 / doc.shapes.len() as f32)?;
        let frozen_shape = frozen.contains(&shape.name) || frozen.contains(&shape.element_id);
        let mut polys = Vec::new();
        for poly in shape.anchor_polygons() {
            let keep = kept_edges(order[k], &poly, doc.size, &coarse, sxy, frozen_shape);
            report.edges_kept += keep.iter().filter(|&&b| b).count();
            report.edges_snapped += keep.iter().filter(|&&b| !b).count();
            report.polygons += 1;
            let scaled: Vec<[f64; 2]> = poly.iter().map(|v| [v[0] * sxy.0, v[1] * sxy.1]).collect();
            let snapped = snap_polygon(gray, &scaled, &keep, p);
            polys.push(
                snapped
                    .into_iter()
                    .map(|v| [v[0] / sxy.0, v[1] / sxy.1])
                    .collect(),
            );
        }
        out.push(polys);
    }
    Ok((out, report))
}

/// A closed path through each polygon.
fn polygons_path(polys: &[Vec<[f64; 2]>]) -> Option<Path> {
    let mut pb = PathBuilder::new();
    for poly in polys.iter().filter(|p| p.len() >= 3) {
        pb.move_to(poly[0][0] as f32, poly[0][1] as f32);
        for v in &poly[1..] {
            pb.line_to(v[0] as f32, v[1] as f32);
        }
        pb.close();
    }
    pb.finish()
}

/// Snapped labels: the SVG's shapes (if any) then the `extra` named polygons,
/// snapped onto `gray` and painted in that order at `gray`'s size.
pub fn snap_labels(
    doc: Option<&SvgDoc>,
    extra: &[(String, Vec<[f64; 2]>)],
    gray: &Raster<f32>,
    scale: f64,
    frozen: &BTreeSet<String>,
    p: &SnapParams,
    ctx: &EvalCtx<'_>,
) -> Result<(Labels, SnapReport), NodeError> {
    let size = gray.size();
    let mut shapes: Vec<(String, Path, FillRule)> = Vec::new();
    let mut report = SnapReport::default();
    // Document units and extra polygons are the painting's full-resolution pixels.
    let doc_sxy = doc.map_or((scale, scale), |d| {
        (size.0 as f64 / d.size.0, size.1 as f64 / d.size.1)
    });
    if let Some(doc) = doc {
        let (snapped, r) = snap_doc(doc, gray, frozen, p, ctx)?;
        report = r;
        for (shape, polys) in doc.shapes.iter().zip(snapped) {
            if let Some(path) = polygons_path(&polys) {
                shapes.push((shape.name.clone(), path, shape.fill_rule));
            }
        }
    }
    for (name, poly) in extra {
        let scaled: Vec<[f64; 2]> = poly
            .iter()
            .map(|v| [v[0] * doc_sxy.0, v[1] * doc_sxy.1])
            .collect();
        let snapped = snap_polygon(gray, &scaled, &[], p);
        report.polygons += 1;
        report.edges_snapped += poly.len();
        let back: Vec<[f64; 2]> = snapped
            .into_iter()
            .map(|v| [v[0] / doc_sxy.0, v[1] / doc_sxy.1])
            .collect();
        if let Some(path) = polygons_path(&[back]) {
            shapes.push((name.clone(), path, FillRule::Winding));
        }
    }
    let (labels, names) = labels_by_name(shapes.iter().map(|s| s.0.as_str()));
    let raster = paint_shapes(
        shapes.iter().zip(&labels).map(|(s, &l)| (l, &s.1, s.2)),
        size,
        doc_sxy,
    );
    Ok((compact_labels(raster, &names).0, report))
}

/// Writes `polys` (document units) as the geometry attribute of `tag`, in
/// the element's own coordinates (`to_document` inverted).
fn geometry_text(tag: &str, polys: &[Vec<[f64; 2]>], to_document: Transform) -> Option<String> {
    let inv = to_document.invert()?;
    let local = |v: [f64; 2]| {
        let mut p = [tiny_skia::Point::from_xy(v[0] as f32, v[1] as f32)];
        inv.map_points(&mut p);
        (p[0].x, p[0].y)
    };
    let num = |v: f32| {
        let s = format!("{:.1}", v);
        s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
    };
    match tag {
        "polygon" | "polyline" if polys.len() == 1 => Some(
            polys[0]
                .iter()
                .map(|&v| {
                    let (x, y) = local(v);
                    format!("{},{}", num(x), num(y))
                })
                .collect::<Vec<_>>()
                .join(" "),
        ),
        "path" => Some(
            polys
                .iter()
                .map(|poly| {
                    let pts: Vec<String> = poly
                        .iter()
                        .map(|&v| {
                            let (x, y) = local(v);
                            format!("{} {}", num(x), num(y))
                        })
                        .collect();
                    format!("M {} Z", pts.join(" L "))
                })
                .collect::<Vec<_>>()
                .join(" "),
        ),
        _ => None,
    }
}

/// Snaps every polygon of the SVG `text` onto `gray` (the painting's
/// lightness) and returns the SVG with the new outlines (simplified to
/// within `simplify_px` document units) written into each `polygon`,
/// `polyline` or `path` element that has an id; everything else in the file
/// is kept byte for byte. Shapes named or id'd in `frozen`, and elements
/// with `data-snap="false"`, are kept as drawn.
pub fn snap_svg(
    text: &str,
    gray: &Raster<f32>,
    frozen: &BTreeSet<String>,
    p: &SnapParams,
    simplify_px: f64,
    ctx: &EvalCtx<'_>,
) -> Result<(String, SnapReport), NodeError> {
    let doc = parse_svg(text.as_bytes()).map_err(NodeError::Invalid)?;
    let xml = usvg::roxmltree::Document::parse_with_options(
        text,
        usvg::roxmltree::ParsingOptions {
            allow_dtd: true,
            ..Default::default()
        },
    )
    .map_err(|e| NodeError::Invalid(format!("the SVG is not well-formed XML ({e})")))?;
    let mut frozen = frozen.clone();
    for n in xml.descendants().filter(|n| n.is_element()) {
        if let (Some(id), Some("false" | "no")) = (n.attribute("id"), n.attribute("data-snap")) {
            frozen.insert(id.to_string());
        }
    }
    let (snapped, mut report) = snap_doc(&doc, gray, &frozen, p, ctx)?;
    let mut edits: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    for (shape, polys) in doc.shapes.iter().zip(&snapped) {
        if frozen.contains(&shape.name) || frozen.contains(&shape.element_id) {
            continue; // kept byte for byte
        }
        let Some(el) = xml
            .descendants()
            .find(|n| n.is_element() && n.attribute("id") == Some(shape.element_id.as_str()))
            .filter(|_| !shape.element_id.is_empty())
        else {
            report.unchanged.push(shape.name.clone());
            continue;
        };
        let tag = el.tag_name().name();
        let attr = if tag == "path" { "d" } else { "points" };
        let simplified: Vec<Vec<[f64; 2]>> = polys
            .iter()
            .map(|q| simplify_closed(q, simplify_px))
            .collect();
        match (
            el.attributes().find(|a| a.name() == attr),
            geometry_text(tag, &simplified, shape.to_document),
        ) {
            (Some(a), Some(g)) => edits.push((a.range_value(), g)),
            _ => report.unchanged.push(shape.name.clone()),
        }
    }
    edits.sort_by_key(|e| std::cmp::Reverse(e.0.start));
    let mut out = text.to_string();
    for (range, g) in edits {
        out.replace_range(range, &g);
    }
    Ok((out, report))
}

/// The `snap_outline` node.
pub struct SnapOutline;

const INPUTS: &[PortSpec] = &[PortSpec::new(
    "gray",
    PortType::Gray,
    "the painting's lightness, whose edges the outlines snap to",
)];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "labels",
    PortType::Labels,
    "the snapped outlines as segments (SVG shapes in document order, then the polygons)",
)];
const POINTS: ParamKind = ParamKind::Points;
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "path",
        kind: ParamKind::Path,
        doc: "an SVG of coarse outlines (optional); its user units are the painting's pixels",
    },
    ParamSpec {
        name: "polygons",
        kind: ParamKind::Map { value: &POINTS },
        doc: "more coarse outlines: segment name → polygon [(x, y), ...] in painting pixels, \
              painted after the SVG's shapes in name order",
    },
    ParamSpec {
        name: "corridor_frac",
        kind: ParamKind::Float {
            default: 0.005,
            min: 0.0,
            max: 0.1,
            unit: "frac of diagonal",
        },
        doc: "how far a snapped outline may leave the coarse one (half-width of the corridor)",
    },
    ParamSpec {
        name: "snap_radius_frac",
        kind: ParamKind::Float {
            default: 0.003,
            min: 0.0,
            max: 0.1,
            unit: "frac of diagonal",
        },
        doc: "how far a vertex may move to the strongest nearby edge before the paths are traced",
    },
    ParamSpec {
        name: "frozen",
        kind: ParamKind::Text { default: "" },
        doc: "comma-separated segment names kept exactly as drawn (straight architecture); SVG \
              elements with data-snap=\"false\" are kept too",
    },
];

impl Node for SnapOutline {
    fn kind(&self) -> &'static str {
        "snap_outline"
    }
    fn label(&self) -> &'static str {
        "Snap outlines"
    }
    fn category(&self) -> &'static str {
        "Segmentation"
    }
    fn doc(&self) -> &'static str {
        "Snaps coarse outlines (an SVG and/or polygons) onto the painting's edges with \
         intelligent scissors: each vertex moves to the strongest nearby edge, then consecutive \
         vertices are joined by the least-cost path (gradient, Laplacian zero crossings, edge \
         direction) inside a corridor; border and hidden edges stay straight."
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
        let gray = inputs.gray("gray")?;
        let (w, h) = gray.size();
        let diag = ((w * w + h * h) as f64).sqrt();
        let p = SnapParams {
            corridor_px: params.float("corridor_frac")? * diag,
            snap_radius_px: params.float("snap_radius_frac")? * diag,
            sigma_px: 1.0,
        };
        let doc = match params.file_opt("path")? {
            Some(file) => {
                let err = |message: String| NodeError::File {
                    path: file.path.clone(),
                    message,
                };
                let doc = parse_svg(&file.bytes).map_err(err)?;
                // Refuses an SVG drawn for a painting of another shape.
                raster_fit(doc.size, Some((w, h)), ctx.scale, &ctx.limits).map_err(err)?;
                Some(doc)
            }
            None => None,
        };
        let mut extra = Vec::new();
        for (name, v) in params.map("polygons")? {
            let crate::node::ParamValue::Points(pts) = v else {
                continue;
            };
            if pts.len() < 3 {
                return Err(crate::node::param_error(
                    "polygons",
                    format!(
                        "entry \"{name}\" has {} point(s): a polygon needs at least 3",
                        pts.len()
                    ),
                ));
            }
            extra.push((name.clone(), pts.clone()));
        }
        let frozen: BTreeSet<String> = params
            .text("frozen")?
            .split(',')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect();
        // Polygons follow the SVG's frame when there is one, else the points'.
        let scale = if doc.is_none() && !extra.is_empty() {
            ctx.point_scale(gray.size(), "polygons")?
        } else {
            ctx.scale
        };
        let (labels, report) = snap_labels(doc.as_ref(), &extra, gray, scale, &frozen, &p, ctx)?;
        let n = labels.segments.len() as i64;
        Ok(Outputs::new(vec![Value::Labels(Arc::new(labels))])
            .with_stat("segments", Stat::Int(n))
            .with_stat("edges_snapped", Stat::Int(report.edges_snapped as i64))
            .with_stat("edges_kept", Stat::Int(report.edges_kept as i64)))
    }
}

#[cfg(test)]
mod tests;
