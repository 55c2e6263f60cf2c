//! The checkerboard ("red-black") split layout every red-black solver here uses.
//!
//! A `w × h` grid is stored as two half-grids, one per colour: pixel `(x, y)`
//! has colour `c = (x + y) & 1` (0 red, 1 black) and sits at index
//! `y·hw + x/2` of half-grid `c`, with `hw = ⌈w/2⌉`. Updating one colour then
//! reads only the other colour's half-grid, so a sweep over one colour is a
//! plain parallel loop over mutable rows of one array and shared rows of the
//! other — no unsafe code, no copies, and contiguous memory for SIMD.
//!
//! Neighbours: for colour `c` in row `y` let `t = (y + c) & 1`. The left and
//! right neighbours of entry `k` are entries `k − 1 + t` and `k + t` of the
//! other colour's row `y`; the up and down neighbours are entry `k` of the
//! other colour's rows `y − 1` and `y + 1`. Entries whose `x` would be `≥ w`
//! (the last entry of some rows when `w` is odd) are padding: solvers keep
//! them inert (zero weights, zero values).

/// A grid split by colour.
#[derive(Clone, Debug, PartialEq)]
pub struct Split<T> {
    /// Width of the full grid.
    pub w: usize,
    /// Height of the full grid.
    pub h: usize,
    /// Entries per row of each half-grid, `⌈w/2⌉`.
    pub hw: usize,
    /// The two half-grids, red (`(x + y)` even) then black.
    pub c: [Vec<T>; 2],
}

impl<T: Copy> Split<T> {
    /// A grid filled with `v` (padding included).
    pub fn filled(w: usize, h: usize, v: T) -> Self {
        let hw = w.div_ceil(2);
        Self {
            w,
            h,
            hw,
            c: [vec![v; hw * h], vec![v; hw * h]],
        }
    }

    /// A grid from a function of `(x, y)`; padding gets `pad`.
    pub fn from_fn(w: usize, h: usize, pad: T, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut s = Self::filled(w, h, pad);
        for y in 0..h {
            for x in 0..w {
                s.set(x, y, f(x, y));
            }
        }
        s
    }

    /// The value at `(x, y)`.
    #[inline(always)]
    pub fn get(&self, x: usize, y: usize) -> T {
        self.c[(x + y) & 1][y * self.hw + (x >> 1)]
    }

    /// Sets the value at `(x, y)`.
    #[inline(always)]
    pub fn set(&mut self, x: usize, y: usize, v: T) {
        let hw = self.hw;
        self.c[(x + y) & 1][y * hw + (x >> 1)] = v;
    }

    /// The value at `(x, y)` given as signed coordinates, `None` outside the grid.
    #[inline(always)]
    pub fn get_i(&self, x: isize, y: isize) -> Option<T> {
        (x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h)
            .then(|| self.get(x as usize, y as usize))
    }

    /// The grid in row-major order.
    pub fn to_row_major(&self) -> Vec<T> {
        let mut out = Vec::with_capacity(self.w * self.h);
        for y in 0..self.h {
            for x in 0..self.w {
                out.push(self.get(x, y));
            }
        }
        out
    }

    /// Row `y` of colour `c`.
    #[inline(always)]
    pub fn row(&self, c: usize, y: usize) -> &[T] {
        &self.c[c][y * self.hw..(y + 1) * self.hw]
    }
}

/// Entries per parallel task: small grids run on one thread, where the cost
/// of splitting the work would exceed the work.
pub const TASK_ENTRIES: usize = 1 << 14;

/// Rows of `hw` entries per parallel task (see [`TASK_ENTRIES`]).
#[inline(always)]
pub fn rows_per_task(hw: usize) -> usize {
    (TASK_ENTRIES / hw.max(1)).max(1)
}

/// The `x` of entry `k` of colour `c` in row `y`: `2k + t`.
#[inline(always)]
pub fn x_of(c: usize, y: usize, k: usize) -> usize {
    2 * k + shift(c, y)
}

/// The shift `t = (y + c) & 1` of colour `c` in row `y` (see the module doc).
#[inline(always)]
pub fn shift(c: usize, y: usize) -> usize {
    (y + c) & 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_follow_the_documented_rule() {
        for (w, h) in [(5, 4), (6, 3), (1, 1), (2, 5)] {
            let s = Split::from_fn(w, h, usize::MAX, |x, y| y * w + x);
            for c in 0..2 {
                for y in 0..h {
                    let t = shift(c, y);
                    for k in 0..s.hw {
                        let x = x_of(c, y, k);
                        if x >= w {
                            assert_eq!(s.row(c, y)[k], usize::MAX);
                            continue;
                        }
                        assert_eq!(s.row(c, y)[k], y * w + x);
                        let o = s.row(1 - c, y);
                        if x > 0 {
                            assert_eq!(o[k + t - 1], y * w + x - 1);
                        }
                        if x + 1 < w {
                            assert_eq!(o[k + t], y * w + x + 1);
                        }
                        if y > 0 {
                            assert_eq!(s.row(1 - c, y - 1)[k], (y - 1) * w + x);
                        }
                        if y + 1 < h {
                            assert_eq!(s.row(1 - c, y + 1)[k], (y + 1) * w + x);
                        }
                    }
                }
            }
            assert_eq!(s.to_row_major(), (0..w * h).collect::<Vec<_>>());
        }
    }
}
