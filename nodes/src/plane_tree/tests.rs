//! Tests of `plane_tree` on the hand-made room.

use super::*;
use crate::classify_planes::{ClassifyInput, classify_planes};
use crate::scene::Plane;
use crate::scene_fixtures::{V, label::*, room, scene};

/// The room classified with the back wall and the figure frontal.
fn classified() -> Scene {
    let mut input = ClassifyInput::default();
    input.classes.insert(BACK, PlaneClass::Frontal);
    input.classes.insert(FIGURE, PlaneClass::Frontal);
    classify_planes(&scene(), &room(), &input).unwrap()
}

fn plane(s: &Scene, l: u32) -> &Plane {
    s.plane(l).unwrap()
}

#[test]
fn the_automatic_tree_of_the_room() {
    let s = plane_tree(&classified(), &room(), &TreeInput::default()).unwrap();
    assert_eq!(plane(&s, FLOOR).depth, Some(0));
    assert_eq!(plane(&s, FLOOR).master, None);
    // The figure (x 24..28, rows 16..24) rests on the floor by its lowest row.
    let f = plane(&s, FIGURE);
    assert_eq!((f.master, f.depth), (Some(FLOOR), Some(1)));
    assert_eq!(f.contact, Some([26.0, 23.5]));
    assert!(f.reason.contains("lowest pixel"));
    assert_eq!(plane(&s, BACK).contact, Some([20.0, 13.5]));
    // The left wall meets the floor at the near bottom corner of its
    // trapezoid: on the line through V bounding its pixels from below, at its
    // nearest column (x = 0.5).
    let w = plane(&s, LEFT);
    assert_eq!((w.master, w.depth), (Some(FLOOR), Some(1)));
    let t = w.trapezoid.unwrap();
    assert_eq!(w.contact, Some(t[0]));
    assert_eq!(t[0][0], 0.5);
    let slope = (t[0][1] - V[1]) / (V[0] - t[0][0]);
    // Every left-wall pixel centre lies on or above that line, and one on it.
    let r = room();
    let mut on = false;
    for y in 0..30 {
        for x in 0..20 {
            if *r.raster.at(x, y) == LEFT {
                let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                let line = V[1] + slope * (V[0] - cx);
                assert!(cy <= line + 1e-9, "({x}, {y}) below the bottom edge");
                on |= (cy - line).abs() < 1e-9;
            }
        }
    }
    assert!(on);
    // The ceiling hangs from a wall, one level deeper.
    let c = plane(&s, CEILING);
    assert!(matches!(c.master, Some(LEFT | RIGHT)), "{:?}", c.master);
    assert_eq!(c.depth, Some(2));
    // The cloud has no class: reported, not in the tree.
    assert_eq!(plane(&s, CLOUD).depth, None);
    assert!(
        s.notes
            .iter()
            .any(|n| n.contains("segment_7 is not in the tree")),
        "{:?}",
        s.notes
    );
    let rep = s.report();
    assert!(
        rep.contains("touches segment_1") && rep.contains("tree depth 2"),
        "{rep}"
    );
}

#[test]
fn g0_points_and_user_contacts() {
    let mut scene = classified();
    // Make the cloud frontal; it touches nothing, so it gets a G0 point.
    let cloud = scene.planes.iter_mut().find(|p| p.label == CLOUD).unwrap();
    cloud.class = PlaneClass::Frontal;
    let mut input = TreeInput::default();
    input.g0_points.insert(CLOUD, [20.0, 20.0]);
    // A well: the figure's contact below its lowest pixel, on the floor.
    input.contacts.insert(FIGURE, [25.0, 26.0]);
    let s = plane_tree(&scene, &room(), &input).unwrap();
    let c = plane(&s, CLOUD);
    assert_eq!(
        (c.master, c.g0_point, c.depth),
        (Some(FLOOR), Some([20.0, 20.0]), Some(1))
    );
    assert!(s.report().contains("G0 from the main plane at (20, 20)"));
    assert_eq!(plane(&s, FIGURE).contact, Some([25.0, 26.0]));
    assert!(plane(&s, FIGURE).reason.contains("set by the user"));
}

#[test]
fn a_cycle_in_user_masters_is_an_error_naming_it() {
    let mut input = TreeInput::default();
    input.masters.insert(FIGURE, BACK);
    input.masters.insert(BACK, FIGURE);
    let e = plane_tree(&classified(), &room(), &input)
        .unwrap_err()
        .to_string();
    assert!(e.contains("masters") && e.contains("cycle"), "{e}");
    assert!(e.contains("segment_4") && e.contains("segment_6"), "{e}");
    input.masters.clear();
    input.masters.insert(FIGURE, FIGURE);
    let e = plane_tree(&classified(), &room(), &input)
        .unwrap_err()
        .to_string();
    assert!(e.contains("its own master"), "{e}");
}

#[test]
fn a_contact_outside_both_planes_is_an_error() {
    let mut input = TreeInput::default();
    // (3, 1) is in the cloud, far from the figure and the floor.
    input.contacts.insert(FIGURE, [3.0, 1.0]);
    let e = plane_tree(&classified(), &room(), &input)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("contacts") && e.contains("neither") && e.contains("in segment_7"),
        "{e}"
    );
    assert!(
        e.contains("\"segment_6\"") && e.contains("\"segment_1\""),
        "{e}"
    );
    input.contacts.insert(FIGURE, [500.0, 1.0]);
    let e = plane_tree(&classified(), &room(), &input)
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside the picture"), "{e}");
    // Within two pixels of the figure is accepted (a click on its outline).
    input.contacts.insert(FIGURE, [29.5, 20.0]);
    assert!(plane_tree(&classified(), &room(), &input).is_ok());
}

#[test]
fn conflicting_annotations_are_errors() {
    let mut input = TreeInput::default();
    input.g0_points.insert(FIGURE, [20.0, 20.0]);
    input.contacts.insert(FIGURE, [26.0, 23.0]);
    let e = plane_tree(&classified(), &room(), &input)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("g0_points") && e.contains("conflicts") && e.contains("segment_6"),
        "{e}"
    );
    let mut input = TreeInput::default();
    input.contacts.insert(FLOOR, [20.0, 20.0]);
    let e = plane_tree(&classified(), &room(), &input)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("the main plane") && e.contains("segment_1"),
        "{e}"
    );
    // A ceiling given a frontal master needs a contact point.
    let mut input = TreeInput::default();
    input.masters.insert(CEILING, BACK);
    let e = plane_tree(&classified(), &room(), &input)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("contacts") && e.contains("segment_5") && e.contains("segment_4"),
        "{e}"
    );
}

#[test]
fn a_scene_without_main_plane_or_classes_is_refused() {
    let e = plane_tree(&scene(), &room(), &TreeInput::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("classify_planes"), "{e}");
    let mut s = classified();
    s.main_plane = None;
    let e = plane_tree(&s, &room(), &TreeInput::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no main plane"), "{e}");
}

#[test]
fn a_master_outside_the_tree_leaves_its_slave_unreachable() {
    // The figure stands on the cloud, which has no class.
    let mut input = TreeInput::default();
    input.masters.insert(FIGURE, CLOUD);
    let s = plane_tree(&classified(), &room(), &input).unwrap();
    assert_eq!(plane(&s, FIGURE).depth, None);
    assert!(
        s.notes
            .iter()
            .any(|n| n.contains("not reachable") && n.contains("segment_6 (master segment_7)")),
        "{:?}",
        s.notes
    );
}
