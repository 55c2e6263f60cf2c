//! A tiny deterministic PRNG (SplitMix64) and hash-based noise, so scenes
//! depend only on their seed and never on a crate's version or the platform.

/// SplitMix64 (Steele, Lea, Flood 2014): 64-bit state, passes BigCrush, one
/// multiply-xorshift finaliser per draw.
#[derive(Clone, Debug)]
pub struct SplitMix64 {
    state: u64,
}

/// The SplitMix64 finaliser: a good 64-bit mixing function.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SplitMix64 {
    /// A generator seeded with `seed` (any value, including 0, is fine).
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.state)
    }

    /// Uniform in [0, 1) with 53 bits of precision.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Uniform integer in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        self.int(0, n.saturating_sub(1))
    }

    /// Uniform integer in `lo..=hi` (`lo` when `hi < lo`).
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        if hi <= lo {
            return lo;
        }
        let n = (hi - lo + 1) as u64;
        lo + (self.next_u64() % n) as usize
    }
}

/// A hash of a seed and two lattice coordinates, uniform in [-1, 1].
pub fn hash2(seed: u64, i: i64, j: i64) -> f64 {
    // One finaliser over a linear combination of the coordinates with odd
    // 64-bit constants: plenty for texture, half the cost of nesting two.
    let h = mix64(
        seed.wrapping_add((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .wrapping_add((j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)),
    );
    (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
}

/// `⌊x⌋` as an integer without a libm call (x86-64 without SSE4.1 has no
/// rounding instruction); `x` must be well inside the `i64` range.
#[inline]
pub fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// Smooth value noise in [-1, 1] on a unit lattice (bilinear with a
/// smoothstep fade, so it is C¹ and has no visible grid).
pub fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (i, j) = (floor_i64(x), floor_i64(y));
    let (tx, ty) = (x - i as f64, y - j as f64);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = hash2(seed, i, j);
    let b = hash2(seed, i + 1, j);
    let c = hash2(seed, i, j + 1);
    let d = hash2(seed, i + 1, j + 1);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_ranges_hold() {
        let mut a = SplitMix64::new(7);
        let mut b = SplitMix64::new(7);
        for _ in 0..1000 {
            let x = a.next_f64();
            assert_eq!(x.to_bits(), b.next_f64().to_bits());
            assert!((0.0..1.0).contains(&x));
            let k = a.int(1, 6);
            assert_eq!(k, b.int(1, 6));
            assert!((1..=6).contains(&k));
        }
        assert_ne!(SplitMix64::new(1).next_u64(), SplitMix64::new(2).next_u64());
    }

    #[test]
    fn floor_matches_std() {
        for x in [
            -2.5,
            -2.0,
            -1e-300,
            -0.0,
            0.0,
            0.3,
            1.0,
            7.999_999,
            1e12,
            -1e12 - 0.5,
        ] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn noise_is_bounded_and_continuous() {
        let mut prev = value_noise(3, 0.0, 0.5);
        for k in 1..2000 {
            let x = k as f64 * 0.001;
            let v = value_noise(3, x, 0.5);
            assert!((-1.0..=1.0).contains(&v));
            assert!((v - prev).abs() < 0.01, "jump at x = {x}");
            prev = v;
        }
    }
}
