//! `svg_labels`: segments drawn as vector outlines (Inkscape, Illustrator, a
//! hand-written SVG) become a `Labels` map (SPEC §5.3, paper §2.1 and Fig. 4).
//!
//! Every closed path or shape of the document (`path`, `polygon`, `rect`,
//! `circle`, `ellipse`, also inside transformed groups) is one segment,
//! painted in document order so that later shapes cover earlier ones, as in
//! the SVG itself. A segment is named after its element's `inkscape:label`
//! or else its `id`; shapes with the same name form one segment, and an
//! unnamed shape is `shape_<n>` (its position among the shapes). Labels are
//! numbered 1, 2, … in order of first appearance; a shape entirely covered
//! by later ones (or outside the canvas) leaves no segment and is listed in
//! the `hidden` statistic.
//!
//! The SVG's user space is the painting in pixels at full resolution: the
//! document's `width × height` (usually equal to its `viewBox`) is fitted onto
//! the raster, which has the size of the optional `like` input (the painting,
//! at the evaluated preview scale) or else the document's own size × scale.
//! Rasterisation (tiny-skia) has anti-aliasing off: a pixel belongs to a
//! shape when its centre is inside (the shape's own fill rule; non-zero when
//! it has no fill), so label maps never blend.
//!
//! The document is parsed with usvg without fonts and with every image
//! resolver switched off: scripts, external images, external entities and
//! links to other files are ignored and never fetched (the `ignored`
//! statistic says what was skipped). Files over [`MAX_SVG_BYTES`] or with
//! more than [`MAX_VERTICES`] path vertices in total are refused before any
//! raster is made, so a pathological file cannot hang or exhaust memory.

use std::collections::BTreeMap;
use std::sync::Arc;

use tiny_skia::{FillRule, Mask, Path, PathSegment, Transform};

use crate::check::same_size;
use crate::node::{
    EvalCtx, Inputs, Limits, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
    Role, SourceFile,
};
use crate::raster::Raster;
use crate::resample::scaled_size;
use crate::value::{Labels, PortType, Segment, Stat, Value};

/// Largest SVG file accepted, in bytes.
pub const MAX_SVG_BYTES: usize = 64 << 20;

/// Largest total number of path vertices (points of all shapes, after
/// shapes such as circles became curves) accepted. A hand-traced painting
/// has a few thousand; a pixel-exact trace of a 20 MP painting a few
/// hundred thousand.
pub const MAX_VERTICES: usize = 500_000;

/// Largest number of XML nodes accepted.
const MAX_XML_NODES: u32 = 2_000_000;

/// One closed shape of an SVG document, in document order.
#[derive(Clone, Debug)]
pub struct SvgShape {
    /// The segment name (label, id, or `shape_<n>`).
    pub name: String,
    /// The element's `id` ("" when it has none), to find it again in the file.
    pub element_id: String,
    /// The outline in document user units (painting pixels at full resolution).
    pub path: Path,
    /// How the outline is filled.
    pub fill_rule: FillRule,
    /// The outline's transform from the element's own coordinates to
    /// document units (its groups' and its own `transform`s).
    pub to_document: Transform,
}

impl SvgShape {
    /// The outline's subpaths as polygons of their anchor points (curve
    /// control points dropped), each without a repeated closing point.
    pub fn anchor_polygons(&self) -> Vec<Vec<[f64; 2]>> {
        let mut out = Vec::new();
        let mut cur: Vec<[f64; 2]> = Vec::new();
        let pt = |p: tiny_skia::Point| [f64::from(p.x), f64::from(p.y)];
        for seg in self.path.segments() {
            match seg {
                PathSegment::MoveTo(p) => {
                    if cur.len() >= 3 {
                        out.push(std::mem::take(&mut cur));
                    }
                    cur.clear();
                    cur.push(pt(p));
                }
                PathSegment::LineTo(p)
                | PathSegment::QuadTo(_, p)
                | PathSegment::CubicTo(_, _, p) => cur.push(pt(p)),
                PathSegment::Close => {}
            }
        }
        if cur.len() >= 3 {
            out.push(cur);
        }
        for poly in &mut out {
            if poly.len() > 1 && poly.first() == poly.last() {
                poly.pop();
            }
            poly.dedup();
        }
        out.retain(|p| p.len() >= 3);
        out
    }
}

/// A parsed SVG document: its size and its closed shapes.
#[derive(Clone, Debug)]
pub struct SvgDoc {
    /// `(width, height)` of the document in user units (the painting's pixels).
    pub size: (f64, f64),
    /// The closed shapes, in document (painting) order.
    pub shapes: Vec<SvgShape>,
    /// What was skipped: scripts, external references, open paths, images.
    pub ignored: Vec<String>,
}

/// Parses an SVG document into its closed shapes. The error is one sentence
/// for a file message.
pub fn parse_svg(bytes: &[u8]) -> Result<SvgDoc, String> {
    if bytes.len() > MAX_SVG_BYTES {
        return Err(format!(
            "is {:.1} MB, over the limit of {} MB for an SVG segmentation",
            bytes.len() as f64 / 1e6,
            MAX_SVG_BYTES >> 20
        ));
    }
    if bytes.starts_with(&[0x1f, 0x8b]) {
        return Err("is compressed (SVGZ): save it as a plain SVG".to_string());
    }
    let text = std::str::from_utf8(bytes)
        .map_err(|e| format!("is not UTF-8 text, so not an SVG document ({e})"))?;
    let xml_opt = usvg::roxmltree::ParsingOptions {
        allow_dtd: true,
        nodes_limit: MAX_XML_NODES,
        // External entities are discarded, never fetched.
        entity_resolver: None,
    };
    let doc = usvg::roxmltree::Document::parse_with_options(text, xml_opt)
        .map_err(|e| format!("is not well-formed XML ({e})"))?;
    let root = doc.root_element();
    if root.tag_name().name() != "svg" {
        return Err(format!(
            "is not an SVG document (its root element is <{}>, not <svg>)",
            root.tag_name().name()
        ));
    }
    let mut ignored = Vec::new();
    let (labels, scripts, external) = scan_xml(&doc);
    if scripts > 0 {
        ignored.push(format!("{scripts} script element(s), never run"));
    }
    if !external.is_empty() {
        ignored.push(format!(
            "{} external reference(s), never fetched ({})",
            external.len(),
            external.join(", ")
        ));
    }
    let opt = usvg::Options {
        resources_dir: None,
        image_href_resolver: usvg::ImageHrefResolver {
            resolve_data: Box::new(|_, _, _| None),
            resolve_string: Box::new(|_, _| None),
        },
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_xmltree(&doc, &opt)
        .map_err(|e| format!("is not a usable SVG document ({e})"))?;
    let size = (
        f64::from(tree.size().width()),
        f64::from(tree.size().height()),
    );
    let mut raw = Vec::new();
    let mut open = 0usize;
    let mut vertices = 0usize;
    collect(tree.root(), &mut raw, &mut open, &mut vertices)?;
    if open > 0 {
        ignored.push(format!(
            "{open} open path(s) without fill (lines, not regions)"
        ));
    }
    if raw.is_empty() {
        return Err(
            "contains no closed shapes (no filled or closed path, polygon, rect, circle or \
             ellipse): nothing to segment"
                .to_string(),
        );
    }
    let mut used: std::collections::HashSet<String> = raw
        .iter()
        .filter_map(|(id, ..)| name_for(id, &labels))
        .collect();
    let mut shapes = Vec::with_capacity(raw.len());
    for (n, (id, path, fill_rule, to_document)) in raw.into_iter().enumerate() {
        let name = match name_for(&id, &labels) {
            Some(name) => name,
            None => {
                let mut k = n + 1;
                let mut name = format!("shape_{k}");
                while used.contains(&name) {
                    k += 1_000_000;
                    name = format!("shape_{k}");
                }
                used.insert(name.clone());
                name
            }
        };
        shapes.push(SvgShape {
            name,
            element_id: id,
            path,
            fill_rule,
            to_document,
        });
    }
    Ok(SvgDoc {
        size,
        shapes,
        ignored,
    })
}

/// The segment name of an element with `id`: its `inkscape:label`, else the id.
fn name_for(id: &str, labels: &BTreeMap<String, String>) -> Option<String> {
    if id.is_empty() {
        return None;
    }
    Some(labels.get(id).cloned().unwrap_or_else(|| id.to_string()))
}

/// `inkscape:label`s by id, the number of scripts, and external references.
fn scan_xml(doc: &usvg::roxmltree::Document) -> (BTreeMap<String, String>, usize, Vec<String>) {
    const INKSCAPE: &str = "http://www.inkscape.org/namespaces/inkscape";
    const XLINK: &str = "http://www.w3.org/1999/xlink";
    let mut labels = BTreeMap::new();
    let mut scripts = 0;
    let mut external = Vec::new();
    for node in doc.descendants().filter(|n| n.is_element()) {
        if node.tag_name().name() == "script" {
            scripts += 1;
        }
        if let (Some(id), Some(label)) = (node.attribute("id"), node.attribute((INKSCAPE, "label")))
        {
            let label = label.trim();
            if !label.is_empty() {
                labels.insert(id.to_string(), label.to_string());
            }
        }
        for href in [node.attribute("href"), node.attribute((XLINK, "href"))]
            .into_iter()
            .flatten()
        {
            let h = href.trim();
            if !h.starts_with('#') && !h.starts_with("data:") && external.len() < 5 {
                external.push(format!("<{}> {h}", node.tag_name().name()));
            }
        }
    }
    (labels, scripts, external)
}

type RawShape = (String, Path, FillRule, Transform);

/// Walks the usvg tree in document order, keeping closed or filled paths in
/// document coordinates.
fn collect(
    group: &usvg::Group,
    out: &mut Vec<RawShape>,
    open: &mut usize,
    vertices: &mut usize,
) -> Result<(), String> {
    for node in group.children() {
        match node {
            usvg::Node::Group(g) => collect(g, out, open, vertices)?,
            usvg::Node::Path(p) => {
                if !p.is_visible() {
                    continue;
                }
                *vertices += p.data().points().len();
                if *vertices > MAX_VERTICES {
                    return Err(format!(
                        "has more than {MAX_VERTICES} path vertices: simplify the outlines \
                         (e.g. Inkscape's Path > Simplify) or split the file"
                    ));
                }
                let closed = p.data().segments().any(|s| matches!(s, PathSegment::Close));
                // A line (two points per subpath) encloses nothing, fill or not.
                let has_area = p.data().points().len() >= 3 && {
                    let b = p.data().bounds();
                    b.width() > 0.0 && b.height() > 0.0
                };
                if !has_area || (!closed && p.fill().is_none()) {
                    *open += 1;
                    continue;
                }
                let rule = match p.fill().map(usvg::Fill::rule) {
                    Some(usvg::FillRule::EvenOdd) => FillRule::EvenOdd,
                    _ => FillRule::Winding,
                };
                let ts = p.abs_transform();
                if let Some(path) = p.data().clone().transform(ts) {
                    out.push((p.id().to_string(), path, rule, ts));
                }
            }
            usvg::Node::Image(_) | usvg::Node::Text(_) => {}
        }
    }
    Ok(())
}

/// Paints `shapes` (label, outline in document units, fill rule) in order
/// into a `width × height` raster, document units scaled by `(sx, sy)`;
/// uncovered pixels stay 0. No anti-aliasing.
pub fn paint_shapes<'a>(
    shapes: impl IntoIterator<Item = (u32, &'a Path, FillRule)>,
    (width, height): (usize, usize),
    (sx, sy): (f64, f64),
) -> Raster<u32> {
    let mut raster = Raster::filled(width, height, 0u32);
    let scale = Transform::from_scale(sx as f32, sy as f32);
    for (label, path, rule) in shapes {
        let b = path.bounds();
        let x0 = ((f64::from(b.left()) * sx).floor().max(0.0) as usize).min(width);
        let y0 = ((f64::from(b.top()) * sy).floor().max(0.0) as usize).min(height);
        let x1 = ((f64::from(b.right()) * sx).ceil().max(0.0) as usize).min(width);
        let y1 = ((f64::from(b.bottom()) * sy).ceil().max(0.0) as usize).min(height);
        if x1 <= x0 || y1 <= y0 {
            continue;
        }
        let Some(mut mask) = Mask::new((x1 - x0) as u32, (y1 - y0) as u32) else {
            continue;
        };
        let ts = scale.post_translate(-(x0 as f32), -(y0 as f32));
        mask.fill_path(path, rule, false, ts);
        let mw = x1 - x0;
        for (row, m) in mask.data().chunks_exact(mw).enumerate() {
            let dst = &mut raster.row_mut(y0 + row)[x0..x1];
            for (d, &v) in dst.iter_mut().zip(m) {
                if v != 0 {
                    *d = label;
                }
            }
        }
    }
    raster
}

/// Assigns labels to names in order of first appearance (same name, same label).
pub fn labels_by_name<'a>(names: impl IntoIterator<Item = &'a str>) -> (Vec<u32>, Vec<String>) {
    let mut index: BTreeMap<&str, u32> = BTreeMap::new();
    let mut order = Vec::new();
    let mut labels = Vec::new();
    for name in names {
        let next = order.len() as u32 + 1;
        let l = *index.entry(name).or_insert_with(|| {
            order.push(name.to_string());
            next
        });
        labels.push(l);
    }
    (labels, order)
}

/// Builds `Labels` from a painted raster: segments that left no pixel are
/// dropped (their names returned) and the rest renumbered 1..k in order.
pub fn compact_labels(mut raster: Raster<u32>, names: &[String]) -> (Labels, Vec<String>) {
    let mut count = vec![0u64; names.len() + 1];
    for &l in raster.data() {
        count[l as usize] += 1;
    }
    let mut map = vec![0u32; names.len() + 1];
    let mut segments = Vec::new();
    let mut hidden = Vec::new();
    for (i, name) in names.iter().enumerate() {
        if count[i + 1] > 0 {
            map[i + 1] = segments.len() as u32 + 1;
            segments.push(Segment {
                label: map[i + 1],
                name: name.clone(),
            });
        } else {
            hidden.push(name.clone());
        }
    }
    for l in raster.data_mut() {
        *l = map[*l as usize];
    }
    (Labels { raster, segments }, hidden)
}

/// A raster size `(width, height)` and the document-to-raster scale `(sx, sy)`.
pub type RasterFit = ((usize, usize), (f64, f64));

/// The raster size and the document-to-raster scale for `doc`: the size of
/// `like` when given (the aspect ratios must agree), else the document's
/// own size at preview `scale`.
pub fn raster_fit(
    doc_size: (f64, f64),
    like: Option<(usize, usize)>,
    scale: f64,
    limits: &Limits,
) -> Result<RasterFit, String> {
    let (dw, dh) = doc_size;
    if !(dw >= 1.0 && dh >= 1.0 && dw.is_finite() && dh.is_finite()) {
        return Err(format!(
            "has a size of {dw}x{dh}: give the <svg> a width and height (or viewBox) of the \
             painting in pixels"
        ));
    }
    let size = match like {
        Some((w, h)) => {
            let (a_doc, a_img) = (dw / dh, w as f64 / h as f64);
            // Allow the rounding of a preview size (one pixel either way).
            let tol = 0.005 + 2.0 / (w.min(h).max(1) as f64);
            if (a_doc / a_img - 1.0).abs() > tol {
                return Err(format!(
                    "is {dw}x{dh} (aspect {a_doc:.3}) but the painting `like` is {w}x{h} \
                     (aspect {a_img:.3}): draw the outlines over this painting, with its \
                     size in pixels as the SVG's width, height and viewBox"
                ));
            }
            (w, h)
        }
        None => {
            let (w, h) = (dw.round() as usize, dh.round() as usize);
            if (w as u64).saturating_mul(h as u64) > limits.max_pixels {
                return Err(format!(
                    "is {w}x{h}, over the pixel limit of {:.1} MP",
                    limits.max_pixels as f64 / 1e6
                ));
            }
            scaled_size(w, h, scale)
        }
    };
    Ok((size, (size.0 as f64 / dw, size.1 as f64 / dh)))
}

/// Rasterises `doc` into labels of `size`, document units scaled by `scale_xy`.
/// Returns the labels and the names of shapes that left no pixel.
pub fn rasterize_doc(
    doc: &SvgDoc,
    size: (usize, usize),
    scale_xy: (f64, f64),
) -> (Labels, Vec<String>) {
    let (labels, names) = labels_by_name(doc.shapes.iter().map(|s| s.name.as_str()));
    let raster = paint_shapes(
        doc.shapes
            .iter()
            .zip(&labels)
            .map(|(s, &l)| (l, &s.path, s.fill_rule)),
        size,
        scale_xy,
    );
    compact_labels(raster, &names)
}

/// Reads `file` as an SVG segmentation and rasterises it (see the module docs).
pub fn svg_labels(
    file: &SourceFile,
    like: Option<(usize, usize)>,
    scale: f64,
    limits: &Limits,
) -> Result<(Labels, SvgReport), NodeError> {
    let err = |message: String| NodeError::File {
        path: file.path.clone(),
        message,
    };
    let doc = parse_svg(&file.bytes).map_err(err)?;
    let (size, sxy) = raster_fit(doc.size, like, scale, limits).map_err(err)?;
    let (labels, hidden) = rasterize_doc(&doc, size, sxy);
    Ok((
        labels,
        SvgReport {
            shapes: doc.shapes.len(),
            hidden,
            ignored: doc.ignored,
        },
    ))
}

/// What an SVG import did besides the labels, for the node's statistics.
#[derive(Clone, Debug, Default)]
pub struct SvgReport {
    /// Number of closed shapes read.
    pub shapes: usize,
    /// Segments that left no pixel (covered by later shapes or off the canvas).
    pub hidden: Vec<String>,
    /// What was skipped.
    pub ignored: Vec<String>,
}

impl SvgReport {
    /// Adds the report's statistics to `out`.
    pub fn add_stats(&self, mut out: Outputs) -> Outputs {
        out = out.with_stat("shapes", Stat::Int(self.shapes as i64));
        if !self.hidden.is_empty() {
            out = out.with_stat("hidden", Stat::Text(self.hidden.join(", ")));
        }
        if !self.ignored.is_empty() {
            out = out.with_stat("ignored", Stat::Text(self.ignored.join("; ")));
        }
        out
    }
}

/// The `svg_labels` node.
pub struct SvgLabels;

const INPUTS: &[PortSpec] = &[PortSpec::optional(
    "like",
    PortType::Rgb,
    "the painting: the labels take its size (else the SVG's own size × preview scale)",
)];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "labels",
    PortType::Labels,
    "one segment per closed shape (or per name), later shapes on top",
)];
const PARAMS: &[ParamSpec] = &[ParamSpec {
    name: "path",
    kind: ParamKind::Path,
    doc: "the SVG; its user units (viewBox) are the painting's pixels at full resolution",
}];

impl Node for SvgLabels {
    fn kind(&self) -> &'static str {
        "svg_labels"
    }
    fn label(&self) -> &'static str {
        "SVG labels"
    }
    fn category(&self) -> &'static str {
        "Segmentation"
    }
    fn doc(&self) -> &'static str {
        "Reads segment outlines from an SVG: each closed path or shape is a segment, painted in \
         document order (later shapes cover earlier ones), named after its inkscape:label or id \
         (shape_<n> when unnamed). No anti-aliasing; scripts and external references are \
         ignored, never fetched."
    }
    fn role(&self) -> Role {
        Role::Source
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
        let like = inputs.rgb_opt("like")?.map(|i| i.size());
        let (labels, report) = svg_labels(params.file("path")?, like, ctx.scale, &ctx.limits)?;
        if let Some(like) = like {
            same_size("labels", labels.raster.size(), "like", like)?;
        }
        let n = labels.segments.len() as i64;
        let out =
            Outputs::new(vec![Value::Labels(Arc::new(labels))]).with_stat("segments", Stat::Int(n));
        Ok(report.add_stats(out))
    }
}

#[cfg(test)]
mod tests;
