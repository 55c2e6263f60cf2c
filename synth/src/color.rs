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

/// Buckets of the linear range for [`encode_srgb8`]: the code at each bucket's start.
const BUCKETS: usize = 4096;

fn bucket_codes() -> &'static [u8; BUCKETS] {
    static B: OnceLock<[u8; BUCKETS]> = OnceLock::new();
    B.get_or_init(|| {
        let t = thresholds();
        let mut b = [0u8; BUCKETS];
        for (k, v) in b.iter_mut().enumerate() {
            let l = k as f32 / BUCKETS as f32;
            *v = t.partition_point(|&x| x <= l) as u8;
        }
        b
    })
}

/// Linear value → the nearest 8-bit sRGB code (same as rounding
/// `255 · linear_to_srgb(l)`, but a table look-up and a step or two over the
/// code thresholds instead of a `powf`).
pub fn encode_srgb8(l: f32) -> u8 {
    let t = thresholds();
    if l.is_nan() || l <= 0.0 {
        return 0;
    }
    if l >= 1.0 {
        return 255;
    }
    let mut code = bucket_codes()[(l * BUCKETS as f32) as usize] as usize;
    while code < 255 && t[code] <= l {
        code += 1;
    }
    code as u8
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
        assert_eq!(encode_srgb8(f32::NAN), 0);
        // Exactly the binary search over the thresholds, everywhere.
        let t = thresholds();
        for k in 0..=200_000 {
            let l = k as f32 / 200_000.0;
            assert_eq!(
                encode_srgb8(l),
                t.partition_point(|&x| x <= l) as u8,
                "l = {l}"
            );
        }
        for &x in t.iter() {
            for l in [
                x,
                f32::from_bits(x.to_bits() - 1),
                f32::from_bits(x.to_bits() + 1),
            ] {
                assert_eq!(
                    encode_srgb8(l),
                    t.partition_point(|&y| y <= l) as u8,
                    "l = {l}"
                );
            }
        }
    }
}
