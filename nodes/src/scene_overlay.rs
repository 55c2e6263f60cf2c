//! `scene_overlay`: the perspective scene drawn over the painting, so that a
//! user can check at a glance what the scene nodes decided — the picture a
//! perspective tool (fSpy, Photoshop's Vanishing Point) shows while the lines
//! are set, and the guide a procedural tool draws over its viewport.
//!
//! On the lightness image, dimmed so that the marks stand out, it draws:
//! * each segment's plane class as a translucent tint (with `labels` and a
//!   classified scene): floors green, ceilings cyan, left walls orange, right
//!   walls magenta, frontal planes blue, oblique planes violet; unclassified
//!   segments are hatched, because they still need the user;
//! * the line segments the automatic vanishing point was estimated from
//!   (`lines`): those that point at V red, the other usable ones white, the
//!   ignored ones (too short, near horizontal or vertical, or dropped by
//!   `lines_in`) dark gray;
//! * the horizon and the vertical line through V in yellow, and V itself as a
//!   ringed cross (on the border, pointing at it, when V lies outside);
//! * a flagged estimate's other candidates as magenta rings (a smaller
//!   wedge on the border for one outside the picture), each numbered as the
//!   notes list them (the N of `rilievo pin --candidate N`), and each plane's
//!   contact point and G₀ point as a ringed dot.
//!
//! Marks are sized from the image diagonal, so a preview and a full run look
//! alike. The picture is an 8-bit sRGB PNG, like `render_preview`'s.

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec, Role,
};
use crate::raster::Raster;
use crate::scene::{LineRole, PlaneClass, Scene};
use crate::value::{FileBlob, Labels, PortType, Value};

/// An sRGB colour, 8 bits per channel.
pub type Rgb8 = [u8; 3];

/// Floors (horizontal, lower).
pub const FLOOR: Rgb8 = [60, 200, 80];
/// Ceilings (horizontal, upper).
pub const CEILING: Rgb8 = [40, 200, 230];
/// Left walls.
pub const LEFT_WALL: Rgb8 = [255, 150, 40];
/// Right walls.
pub const RIGHT_WALL: Rgb8 = [230, 60, 170];
/// Frontal planes.
pub const FRONTAL: Rgb8 = [70, 120, 255];
/// Oblique planes.
pub const OBLIQUE: Rgb8 = [160, 90, 240];
/// The hatching of unclassified segments.
pub const HATCH: Rgb8 = [255, 255, 255];
/// The horizon and the vertical line through V.
pub const GUIDE: Rgb8 = [255, 220, 0];
/// Line segments that point at V.
pub const SUPPORT: Rgb8 = [255, 40, 40];
/// Usable line segments that do not point at V.
pub const USABLE: Rgb8 = [235, 235, 235];
/// Ignored line segments.
pub const IGNORED: Rgb8 = [90, 90, 90];
/// V.
pub const VP: Rgb8 = [255, 0, 0];
/// Other candidates for V.
pub const CANDIDATE: Rgb8 = [255, 0, 255];
/// Contact and G₀ points.
pub const POINT: Rgb8 = [255, 255, 255];
/// The dark ring around point marks.
pub const RING: Rgb8 = [0, 0, 0];

/// The tint of a plane class (`None`: hatched).
pub fn class_colour(c: PlaneClass) -> Option<Rgb8> {
    match c {
        PlaneClass::Frontal => Some(FRONTAL),
        PlaneClass::VerticalLeft => Some(LEFT_WALL),
        PlaneClass::VerticalRight => Some(RIGHT_WALL),
        PlaneClass::HorizontalLower => Some(FLOOR),
        PlaneClass::HorizontalUpper => Some(CEILING),
        PlaneClass::Oblique(_) => Some(OBLIQUE),
        PlaneClass::Unclassified => None,
    }
}

/// What to draw besides V and its lines.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlayStyle {
    /// Opacity of the class tints, in [0, 1].
    pub tint: f32,
    /// Whether the detected line segments are drawn.
    pub lines: bool,
}

/// An sRGB canvas being drawn on.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<Rgb8>,
}

impl Canvas {
    /// Sets the pixel at `(x, y)` if it lies in the picture.
    fn set(&mut self, x: i64, y: i64, c: Rgb8) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }

    /// A disc of radius `r` at `p`: the ring from 0 to `r`.
    fn disc(&mut self, p: [f64; 2], r: f64, c: Rgb8) {
        self.ring(p, r / 2.0, r, c);
    }

    /// A ring of radius `r` and width `t` at `p`.
    fn ring(&mut self, p: [f64; 2], r: f64, t: f64, c: Rgb8) {
        let ro = r + t / 2.0;
        let ri = (r - t / 2.0).max(0.0);
        let (x0, x1) = ((p[0] - ro).floor() as i64, (p[0] + ro).ceil() as i64);
        let (y0, y1) = ((p[1] - ro).floor() as i64, (p[1] + ro).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 + 0.5 - p[0], y as f64 + 0.5 - p[1]);
                let d2 = dx * dx + dy * dy;
                if d2 <= ro * ro && d2 >= ri * ri {
                    self.set(x, y, c);
                }
            }
        }
    }

    /// A segment from `a` to `b`, `t` pixels wide, clipped to the picture
    /// (so a line through a far V costs what its visible part does).
    fn line(&mut self, a: [f64; 2], b: [f64; 2], t: f64, c: Rgb8) {
        let Some((a, b)) = clip(a, b, self.w as f64, self.h as f64, t) else {
            return;
        };
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        let r = t / 2.0;
        for k in 0..=steps {
            let u = k as f64 / steps as f64;
            let p = [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])];
            if r <= 0.75 {
                self.set(p[0].floor() as i64, p[1].floor() as i64, c);
            } else {
                self.disc(p, r, c);
            }
        }
    }
}

/// Whether `p` lies in the `w`×`h` picture (its border included).
fn inside_picture(p: [f64; 2], w: usize, h: usize) -> bool {
    p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= w as f64 && p[1] <= h as f64
}

/// Where the ray from the picture's centre towards `p` (outside it) leaves
/// the picture, and the ray's unit direction.
fn border_tip(w: usize, h: usize, p: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let c = [w as f64 / 2.0, h as f64 / 2.0];
    let d = [p[0] - c[0], p[1] - c[1]];
    let n = d[0].hypot(d[1]).max(1e-9);
    let u = [d[0] / n, d[1] / n];
    let reach = |u: f64, size: f64, c: f64| {
        if u > 0.0 {
            (size - 1.0 - c) / u
        } else if u < 0.0 {
            -c / u
        } else {
            f64::INFINITY
        }
    };
    let t = reach(u[0], w as f64, c[0])
        .min(reach(u[1], h as f64, c[1]))
        .max(0.0);
    ([c[0] + t * u[0], c[1] + t * u[1]], u)
}

/// Digits 0–9 as 3×5 bitmaps, a row per entry (top first), the high bit of
/// three on the left.
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b001, 0b001, 0b001],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

impl Canvas {
    /// A wedge of arm `arm` and line width `t` whose tip is at `tip`,
    /// pointing along `u`.
    fn arrow(&mut self, tip: [f64; 2], u: [f64; 2], arm: f64, t: f64, c: Rgb8) {
        let base = [tip[0] - 2.0 * arm * u[0], tip[1] - 2.0 * arm * u[1]];
        let side = [-u[1] * arm * 0.6, u[0] * arm * 0.6];
        for s in [1.0, -1.0] {
            self.line([base[0] + s * side[0], base[1] + s * side[1]], tip, t, c);
        }
        self.line(base, tip, t, c);
    }

    /// The decimal number `n` with its top left corner at `at`, each bitmap
    /// pixel a square of side `cell`, in `c` on an outline of `outline`.
    fn number(&mut self, n: usize, at: [f64; 2], cell: f64, c: Rgb8, outline: Rgb8) {
        let digits: Vec<usize> = n
            .to_string()
            .bytes()
            .map(|b| usize::from(b - b'0'))
            .collect();
        for (pad, colour) in [(cell / 2.0, outline), (0.0, c)] {
            for (k, &d) in digits.iter().enumerate() {
                for (row, bits) in DIGITS[d].iter().enumerate() {
                    for col in 0..3 {
                        if (bits >> (2 - col)) & 1 == 0 {
                            continue;
                        }
                        let x0 = at[0] + (4 * k + col) as f64 * cell - pad;
                        let y0 = at[1] + row as f64 * cell - pad;
                        let side = cell + 2.0 * pad;
                        for y in y0.round() as i64..(y0 + side).round() as i64 {
                            for x in x0.round() as i64..(x0 + side).round() as i64 {
                                self.set(x, y, colour);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The part of segment `a`–`b` within the picture `[−m, w + m] × [−m, h + m]`
/// (Liang–Barsky), or `None`.
fn clip(a: [f64; 2], b: [f64; 2], w: f64, h: f64, m: f64) -> Option<([f64; 2], [f64; 2])> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0f64, 1f64);
    for (p, q) in [
        (-d[0], a[0] + m),
        (d[0], w + m - a[0]),
        (-d[1], a[1] + m),
        (d[1], h + m - a[1]),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1 && t0.is_finite() && t1.is_finite()).then(|| {
        (
            [a[0] + t0 * d[0], a[1] + t0 * d[1]],
            [a[0] + t1 * d[0], a[1] + t1 * d[1]],
        )
    })
}

/// The 8-bit sRGB value of a lightness `l` (L*/100) dimmed to `0.2 + 0.6 l`,
/// as a gray.
fn background(l: f32) -> Rgb8 {
    let v = if l.is_finite() {
        l.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let g = (255.0 * (0.2 + 0.6 * v)).round() as u8;
    [g, g, g]
}

/// The scene drawn over `gray` (see the module doc); `labels`, when given,
/// must have `gray`'s size.
pub fn draw_overlay(
    gray: &Raster<f32>,
    scene: &Scene,
    labels: Option<&Labels>,
    style: &OverlayStyle,
) -> Raster<Rgb8> {
    let (w, h) = gray.size();
    let diag = (w as f64).hypot(h as f64);
    let unit = (diag / 1000.0).max(1.0);
    // Tint per label (None: hatched, absent: untouched).
    let tints: std::collections::BTreeMap<u32, Option<Rgb8>> = scene
        .planes
        .iter()
        .map(|p| (p.label, class_colour(p.class)))
        .collect();
    let a = style.tint.clamp(0.0, 1.0);
    let hatch = (8.0 * unit).round().max(4.0) as usize;
    let mut img = Raster::filled(w, h, [0u8; 3]);
    img.par_rows_mut().for_each(|(y, row)| {
        let (src, lab) = (gray.row(y), labels.map(|l| l.raster.row(y)));
        for (x, o) in row.iter_mut().enumerate() {
            let mut c = background(src[x]);
            if let Some(t) = lab.and_then(|l| tints.get(&l[x])) {
                match t {
                    Some(t) => {
                        for k in 0..3 {
                            c[k] =
                                (f32::from(c[k]) * (1.0 - a) + f32::from(t[k]) * a).round() as u8;
                        }
                    }
                    None if (x + y) % hatch < hatch / 4 => c = HATCH,
                    None => {}
                }
            }
            *o = c;
        }
    });
    let mut cv = Canvas {
        w,
        h,
        px: img.into_vec(),
    };
    if style.lines {
        // Ignored first, supporters last, so that they stay on top.
        for role in [LineRole::Ignored, LineRole::Usable, LineRole::Supports] {
            let (colour, t) = match role {
                LineRole::Ignored => (IGNORED, unit),
                LineRole::Usable => (USABLE, unit),
                LineRole::Supports => (SUPPORT, 2.0 * unit),
            };
            for l in scene.lines.iter().filter(|l| l.role == role) {
                cv.line(l.a, l.b, t, colour);
            }
        }
    }
    let v = scene.vanishing_point;
    let (wf, hf) = (w as f64, h as f64);
    cv.line([-1.0, v[1]], [wf + 1.0, v[1]], unit, GUIDE);
    cv.line([v[0], -1.0], [v[0], hf + 1.0], unit, GUIDE);
    for p in &scene.planes {
        for q in [p.contact, p.g0_point].into_iter().flatten() {
            cv.disc(q, 3.0 * unit, RING);
            cv.disc(q, 2.0 * unit, POINT);
        }
    }
    for (k, &c) in scene.candidates.iter().enumerate() {
        let c = if inside_picture(c, w, h) {
            cv.ring(c, 6.0 * unit, 3.0 * unit, RING);
            cv.ring(c, 6.0 * unit, 1.5 * unit, CANDIDATE);
            c
        } else {
            // Outside: a smaller wedge on the border, numbered beside it.
            let (tip, u) = border_tip(w, h, c);
            cv.arrow(tip, u, 8.0 * unit, 3.0 * unit, RING);
            cv.arrow(tip, u, 8.0 * unit, 1.5 * unit, CANDIDATE);
            [tip[0] - 12.0 * unit * u[0], tip[1] - 12.0 * unit * u[1]]
        };
        // Its number as listed, up and to the right of the ring, or on the
        // other side where that would leave the picture.
        let cell = 2.0 * unit.round();
        let n = k + 1;
        let width = (4 * n.to_string().len() - 1) as f64 * cell;
        let gap = 9.0 * unit;
        let x = if c[0] + gap + width <= w as f64 {
            c[0] + gap
        } else {
            c[0] - gap - width
        };
        let y = if c[1] - gap - 5.0 * cell >= 0.0 {
            c[1] - gap - 5.0 * cell
        } else {
            c[1] + gap
        };
        cv.number(n, [x, y], cell, CANDIDATE, RING);
    }
    let arm = 12.0 * unit;
    if inside_picture(v, w, h) {
        cv.ring(v, 8.0 * unit, 3.5 * unit, RING);
        cv.ring(v, 8.0 * unit, 2.0 * unit, VP);
        cv.line([v[0] - arm, v[1]], [v[0] + arm, v[1]], 2.0 * unit, VP);
        cv.line([v[0], v[1] - arm], [v[0], v[1] + arm], 2.0 * unit, VP);
    } else {
        // A wedge on the border pointing at V, from the picture's centre.
        let (tip, u) = border_tip(w, h, v);
        cv.arrow(tip, u, arm, 2.0 * unit, VP);
    }
    Raster::from_fn(w, h, |x, y| cv.px[y * w + x])
}

/// An 8-bit sRGB PNG of `img`.
pub fn encode_rgb8(img: &Raster<Rgb8>) -> Result<Vec<u8>, NodeError> {
    let (w, h) = img.size();
    let data: Vec<u8> = img.data().iter().flatten().copied().collect();
    crate::render_preview::encode_png8(w, h, true, &data)
}

/// The `scene_overlay` node.
pub struct SceneOverlay;

const INPUTS: &[PortSpec] = &[
    PortSpec::new(
        "gray",
        PortType::Gray,
        "the painting's lightness, drawn dimmed underneath",
    ),
    PortSpec::new("scene", PortType::Scene, "the scene to draw"),
    PortSpec::optional(
        "labels",
        PortType::Labels,
        "segments, to tint each with its plane's class",
    ),
];
const OUTPUTS: &[PortSpec] = &[PortSpec::new(
    "file",
    PortType::File,
    "8-bit sRGB PNG of the scene over the painting",
)];
const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "tint",
        kind: ParamKind::Float {
            default: 0.35,
            min: 0.0,
            max: 1.0,
            unit: "",
        },
        doc: "opacity of the plane-class tints (0: none)",
    },
    ParamSpec {
        name: "lines",
        kind: ParamKind::Bool { default: true },
        doc: "draw the line segments an automatic V was estimated from (red: pointing at V)",
    },
];

impl Node for SceneOverlay {
    fn kind(&self) -> &'static str {
        "scene_overlay"
    }
    fn label(&self) -> &'static str {
        "Scene overlay"
    }
    fn category(&self) -> &'static str {
        "Output"
    }
    fn doc(&self) -> &'static str {
        "Draws the perspective scene over the painting as a PNG: plane classes as tints \
         (unclassified segments hatched), the line segments an automatic V was estimated from \
         (red where they point at V), the horizon and the vertical line, V (or an arrow to it), \
         a flagged estimate's other candidates, contact and G0 points."
    }
    fn role(&self) -> Role {
        Role::Export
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
        let scene = inputs.scene("scene")?;
        let labels = inputs.labels_opt("labels")?;
        let (w, h) = gray.size();
        if w == 0 || h == 0 {
            return Err(NodeError::Input {
                port: "gray".into(),
                message: "is empty".into(),
            });
        }
        if scene.size != (w, h) {
            return Err(NodeError::Input {
                port: "scene".into(),
                message: format!(
                    "was built on a {}x{} image but `gray` is {w}x{h}; connect the scene and \
                     the lightness of the same painting at the same scale",
                    scene.size.0, scene.size.1
                ),
            });
        }
        if let Some(l) = labels {
            scene.check_labels(l, "labels")?;
        }
        let style = OverlayStyle {
            tint: params.float("tint")? as f32,
            lines: params.bool("lines")?,
        };
        ctx.progress(0.1)?;
        let img = draw_overlay(gray, scene, labels.map(Arc::as_ref), &style);
        ctx.progress(0.7)?;
        let [vx, vy] = scene.vanishing_point;
        let blob = FileBlob {
            bytes: encode_rgb8(&img)?,
            extension: "png",
            summary: format!(
                "scene overlay {w}x{h}: V ({vx:.1}, {vy:.1}), {} line segments, {} planes",
                scene.lines.len(),
                scene.planes.len()
            ),
        };
        Ok(Outputs::new(vec![Value::File(Arc::new(blob))]))
    }
}

#[cfg(test)]
mod tests;
