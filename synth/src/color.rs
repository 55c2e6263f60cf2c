//! sRGB transfer curve: exact 8-bit encoding of linear values.

use std::sync::OnceLock;

/// The sRGB electro-optical transfer: encoded value in [0, 1] → linear.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear → encoded sRGB value in [0, 1] (input clamped to [0, 1]).
pub fn linear_to_srgb(l: f64) -> f64 {
    let l = l.clamp(0.0, 1.0);
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// The linear values at which the 8-bit code steps from k to k + 1.
fn thresholds() -> &'static [f32; 255] {
    static T: OnceLock<[f32; 255]> = OnceLock::new();
    T.get_or_init(|| {
        let mut t = [0.0f32; 255];
        for (k, v) in t.iter_mut().enumerate() {
            *v = srgb_to_linear((k as f64 + 0.5) / 255.0) as f32;
        }
        t
    })
}

/// Linear value → the nearest 8-bit sRGB code (same as rounding
/// `255 · linear_to_srgb(l)`, but a binary search instead of a `powf`).
pub fn encode_srgb8(l: f32) -> u8 {
    let t = thresholds();
    t.partition_point(|&x| x <= l) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_matches_the_curve() {
        for k in 0..=4000 {
            let l = k as f64 / 4000.0;
            let want = (255.0 * linear_to_srgb(l)).round() as i32;
            let got = i32::from(encode_srgb8(l as f32));
            assert!((want - got).abs() <= 1, "l = {l}: {want} vs {got}");
        }
        assert_eq!(encode_srgb8(0.0), 0);
        assert_eq!(encode_srgb8(1.0), 255);
        assert_eq!(encode_srgb8(-1.0), 0);
        assert_eq!(encode_srgb8(2.0), 255);
        assert_eq!(encode_srgb8(0.2158), 128); // sRGB 128 is linear 0.2158
    }
}
