//! The `Scene` value (§2.2 of the paper): the vanishing point, the class of
//! every segment's plane, and the master/slave tree of touching planes.
//!
//! The scene nodes (`vanishing_point`, `classify_planes`, `plane_tree`) each
//! add to it; `plane_gradients` reads it. It prints as a readable report so a
//! user can see which plane got which class and why.

use std::fmt::Write as _;

use crate::node::NodeError;
use crate::value::Labels;

/// The class of a segment's plane (paper §2.2, Fig. 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PlaneClass {
    /// Parallel to the picture plane: constant height.
    Frontal,
    /// Perpendicular to the picture plane, left of the vertical line through V.
    VerticalLeft,
    /// Perpendicular to the picture plane, right of the vertical line through V.
    VerticalRight,
    /// Horizontal, below the horizon (floors).
    HorizontalLower,
    /// Horizontal, above the horizon (ceilings).
    HorizontalUpper,
    /// Oblique of type A (vertical rotated about x), B (horizontal rotated about y)
    /// or C (rotated about z); its vanishing point V′ and direction are user given.
    Oblique(ObliqueType),
    /// Not classified yet: the user must choose.
    Unclassified,
}

/// The paper's three oblique plane types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObliqueType {
    /// A vertical plane rotated about the x axis.
    A,
    /// A horizontal plane rotated about the y axis.
    B,
    /// A vertical or horizontal plane rotated about the z axis.
    C,
}

impl PlaneClass {
    /// Every class a user may assign, by [`PlaneClass::name`].
    pub const USER_CHOICES: &'static [&'static str] = &[
        "frontal",
        "vertical_left",
        "vertical_right",
        "horizontal_lower",
        "horizontal_upper",
        "oblique_a",
        "oblique_b",
        "oblique_c",
    ];

    /// The class called `name` (see [`PlaneClass::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "frontal" => PlaneClass::Frontal,
            "vertical_left" => PlaneClass::VerticalLeft,
            "vertical_right" => PlaneClass::VerticalRight,
            "horizontal_lower" => PlaneClass::HorizontalLower,
            "horizontal_upper" => PlaneClass::HorizontalUpper,
            "oblique_a" => PlaneClass::Oblique(ObliqueType::A),
            "oblique_b" => PlaneClass::Oblique(ObliqueType::B),
            "oblique_c" => PlaneClass::Oblique(ObliqueType::C),
            "unclassified" => PlaneClass::Unclassified,
            _ => return None,
        })
    }

    /// True for the vertical classes.
    pub fn is_vertical(self) -> bool {
        matches!(self, PlaneClass::VerticalLeft | PlaneClass::VerticalRight)
    }

    /// True for the horizontal classes.
    pub fn is_horizontal(self) -> bool {
        matches!(
            self,
            PlaneClass::HorizontalLower | PlaneClass::HorizontalUpper
        )
    }

    /// The name used in graph files and reports.
    pub fn name(self) -> &'static str {
        match self {
            PlaneClass::Frontal => "frontal",
            PlaneClass::VerticalLeft => "vertical_left",
            PlaneClass::VerticalRight => "vertical_right",
            PlaneClass::HorizontalLower => "horizontal_lower",
            PlaneClass::HorizontalUpper => "horizontal_upper",
            PlaneClass::Oblique(ObliqueType::A) => "oblique_a",
            PlaneClass::Oblique(ObliqueType::B) => "oblique_b",
            PlaneClass::Oblique(ObliqueType::C) => "oblique_c",
            PlaneClass::Unclassified => "unclassified",
        }
    }
}

/// What the scene knows about one segment's plane.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    /// The segment's label.
    pub label: u32,
    /// The segment's name.
    pub name: String,
    /// Its class.
    pub class: PlaneClass,
    /// Why it got that class ("crosses the horizon left of V", "set by the user").
    pub reason: String,
    /// The master plane it touches, if any (`None` for the main plane and free planes).
    pub master: Option<u32>,
    /// The contact point in pixels at the evaluated scale, if any.
    pub contact: Option<[f64; 2]>,
    /// Depth in the touching-plane tree (0 for the main plane).
    pub depth: Option<u32>,
    /// A user point on the main plane whose height is this plane's G₀
    /// (non-touching and oblique planes), in pixels at the evaluated scale.
    pub g0_point: Option<[f64; 2]>,
    /// V′ and the ramp direction of an oblique plane.
    pub oblique: Option<Oblique>,
    /// The bounding trapezoid (receding planes): four corners in pixels, the
    /// first being the corner nearest the viewer.
    pub trapezoid: Option<[[f64; 2]; 4]>,
    /// Pixels in the segment.
    pub area: usize,
}

/// What the ramp of an oblique plane needs besides G₀ (paper Eqs. 6–7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oblique {
    /// The plane's own vanishing point V′, in pixels at the evaluated scale.
    pub vp: [f64; 2],
    /// Direction of the ramp in degrees, counter-clockwise from the image's
    /// `x` axis with `y` up (the paper's frame): heights vary along it and are
    /// constant across it; 0 on the line through V′ across it.
    pub direction_deg: f64,
}

impl Plane {
    /// A plane of segment `label` called `name` with nothing known yet.
    pub fn new(label: u32, name: &str, class: PlaneClass, reason: impl Into<String>) -> Self {
        Self {
            label,
            name: name.to_string(),
            class,
            reason: reason.into(),
            master: None,
            contact: None,
            depth: None,
            g0_point: None,
            oblique: None,
            trapezoid: None,
            area: 0,
        }
    }
}

/// What a detected straight line segment did for the automatic vanishing
/// point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LineRole {
    /// It points at V within the inlier tolerance.
    Supports,
    /// It was used by the search but does not point at V.
    Usable,
    /// It was not used: too short, within `exclude_deg` of horizontal or
    /// vertical, or dropped by `lines_in`.
    Ignored,
}

/// A straight line segment the automatic vanishing point was estimated from,
/// in pixels at the evaluated scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneLine {
    /// One end.
    pub a: [f64; 2],
    /// The other end.
    pub b: [f64; 2],
    /// What it did for V.
    pub role: LineRole,
}

/// The perspective scene of a painting.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Raster size the coordinates refer to.
    pub size: (usize, usize),
    /// The vanishing point V in pixels (`x` right, `y` down); may lie outside the image.
    pub vanishing_point: [f64; 2],
    /// Confidence of an automatic estimate in [0, 1]; 1 for a manual point.
    pub confidence: f64,
    /// Planes, sorted by label.
    pub planes: Vec<Plane>,
    /// The main (floor) plane's label.
    pub main_plane: Option<u32>,
    /// Remarks for the user (segments that need a class, ignored contacts…).
    pub notes: Vec<String>,
    /// The line segments an automatic V was estimated from, or the
    /// orthogonals the user drew (as supporters; empty for a manual point).
    pub lines: Vec<SceneLine>,
    /// A flagged automatic V's next best distinct candidates, best first, in
    /// pixels at the evaluated scale.
    pub candidates: Vec<[f64; 2]>,
}

impl Scene {
    /// A scene with only a vanishing point.
    pub fn new(size: (usize, usize), vanishing_point: [f64; 2], confidence: f64) -> Self {
        Self {
            size,
            vanishing_point,
            confidence,
            planes: Vec::new(),
            main_plane: None,
            notes: Vec::new(),
            lines: Vec::new(),
            candidates: Vec::new(),
        }
    }

    /// The plane of segment `label`.
    pub fn plane(&self, label: u32) -> Option<&Plane> {
        self.planes.iter().find(|p| p.label == label)
    }

    /// The horizon `l_h`: the row `y` of the horizontal line through V.
    pub fn horizon_y(&self) -> f64 {
        self.vanishing_point[1]
    }

    /// The vertical line `l_v` through V: its column `x`.
    pub fn vertical_x(&self) -> f64 {
        self.vanishing_point[0]
    }

    /// Checks that `labels` has the scene's size; the error names `port`.
    pub fn check_labels(&self, labels: &Labels, port: &str) -> Result<(), NodeError> {
        if labels.raster.size() == self.size {
            return Ok(());
        }
        Err(NodeError::Input {
            port: port.to_string(),
            message: format!(
                "is {}x{} but the scene was built on a {}x{} image; connect the labels of the same painting at the same scale",
                labels.raster.width(),
                labels.raster.height(),
                self.size.0,
                self.size.1
            ),
        })
    }

    /// Approximate bytes held.
    pub fn byte_size(&self) -> usize {
        200 + self
            .planes
            .iter()
            .map(|p| 96 + p.name.len() + p.reason.len())
            .sum::<usize>()
            + self.notes.iter().map(String::len).sum::<usize>()
            + self.lines.len() * std::mem::size_of::<SceneLine>()
            + self.candidates.len() * 16
    }

    /// A readable multi-line report.
    pub fn report(&self) -> String {
        let mut s = String::new();
        let [vx, vy] = self.vanishing_point;
        let _ = writeln!(
            s,
            "vanishing point ({vx:.1}, {vy:.1}) px in {}x{}, confidence {:.2}",
            self.size.0, self.size.1, self.confidence
        );
        if let Some(main) = self.main_plane {
            let name = self.plane(main).map_or("?", |p| p.name.as_str());
            let _ = writeln!(s, "main plane: {name} (label {main})");
        }
        let _ = writeln!(
            s,
            "horizon y = {vy:.1}, vertical line x = {vx:.1}{}",
            if vx < 0.0 || vy < 0.0 || vx > self.size.0 as f64 || vy > self.size.1 as f64 {
                " (V outside the picture)"
            } else {
                ""
            }
        );
        for p in &self.planes {
            let _ = write!(s, "  {:<24} {:<17} {}", p.name, p.class.name(), p.reason);
            if let Some(o) = p.oblique {
                let [x, y] = o.vp;
                let _ = write!(
                    s,
                    "; V' ({x:.1}, {y:.1}), ramp direction {:.1} deg",
                    o.direction_deg
                );
            }
            if let Some([x, y]) = p.g0_point {
                let _ = write!(s, "; G0 from the main plane at ({x:.0}, {y:.0})");
            }
            if let Some(m) = p.master {
                let master = self.plane(m).map_or("?", |q| q.name.as_str());
                let _ = write!(s, "; touches {master}");
            }
            if let Some([x, y]) = p.contact {
                let _ = write!(s, " at ({x:.0}, {y:.0})");
            }
            if let Some(d) = p.depth {
                let _ = write!(s, "; tree depth {d}");
            }
            s.push('\n');
        }
        for n in &self.notes {
            let _ = writeln!(s, "note: {n}");
        }
        s
    }
}
