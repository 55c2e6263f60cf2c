//! Checks shared by nodes that combine inputs: sizes that must match.
//!
//! A label map drawn on one image and a painting of another size would give
//! segments that cut across the wrong pixels without any visible error, so
//! every node that combines a segmentation with a raster calls
//! [`same_size`] first, and the user reads one sentence naming both ports.

use crate::node::NodeError;

/// `Ok` when `a` and `b` have the same `(width, height)`; otherwise an error
/// naming both inputs (`what_a` is the one reported as wrong).
pub fn same_size(
    what_a: &str,
    a: (usize, usize),
    what_b: &str,
    b: (usize, usize),
) -> Result<(), NodeError> {
    if a == b {
        return Ok(());
    }
    Err(NodeError::Input {
        port: what_a.to_string(),
        message: format!(
            "is {}x{} but `{what_b}` is {}x{}: they must be the same size (draw the \
             segmentation on the painting itself, at its full resolution)",
            a.0, a.1, b.0, b.1
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_sizes_pass_and_others_name_both_ports() {
        assert!(same_size("labels", (4, 3), "gray", (4, 3)).is_ok());
        let e = same_size("labels", (4, 3), "gray", (3, 4)).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("`labels` is 4x3") && m.contains("`gray` is 3x4"),
            "{m}"
        );
    }
}
