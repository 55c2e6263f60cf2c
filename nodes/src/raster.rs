//! `Raster<T>`: a row-major 2-D grid, origin top-left, `x` right, `y` down.
//!
//! Every image-like value in rilievo (RGB, gray, labels, masks, heights,
//! normals) is a `Raster` of some pixel type. It is deliberately plain: a
//! width, a height and a `Vec`, so that algorithms can work on `data` slices
//! and rows directly and rayon can split rows without ceremony.

use rayon::prelude::*;

/// A row-major grid of `T`, `width * height == data.len()`.
#[derive(Clone, Debug, PartialEq)]
pub struct Raster<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

impl<T: Clone> Raster<T> {
    /// A raster filled with `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }
}

impl<T: Clone + Send + Sync> Raster<T> {
    /// Applies `f` to every pixel (in parallel over rows), giving a new raster.
    pub fn map<U: Send, F: Fn(&T) -> U + Sync + Send>(&self, f: F) -> Raster<U> {
        let data: Vec<U> = self.data.par_iter().with_min_len(4096).map(f).collect();
        Raster {
            width: self.width,
            height: self.height,
            data,
        }
    }
}

impl<T> Raster<T> {
    /// Wraps `data`; `None` when its length is not `width * height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Option<Self> {
        (width.checked_mul(height) == Some(data.len())).then_some(Self {
            width,
            height,
            data,
        })
    }

    /// Builds a raster from a function of `(x, y)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the raster has no pixels.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The pixels, row after row.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The pixels, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the raster, giving its pixels.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The pixel at `(x, y)`; panics when out of bounds (an internal bug, never user input).
    pub fn at(&self, x: usize, y: usize) -> &T {
        &self.data[y * self.width + x]
    }

    /// The pixel at `(x, y)`, mutable.
    pub fn at_mut(&mut self, x: usize, y: usize) -> &mut T {
        &mut self.data[y * self.width + x]
    }

    /// The pixel at `(x, y)`, or `None` outside the raster.
    pub fn get(&self, x: isize, y: isize) -> Option<&T> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            None
        } else {
            Some(&self.data[y as usize * self.width + x as usize])
        }
    }

    /// Row `y`.
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Row `y`, mutable.
    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        &mut self.data[y * self.width..(y + 1) * self.width]
    }

    /// Iterator over rows.
    pub fn rows(&self) -> std::slice::ChunksExact<'_, T> {
        self.data.chunks_exact(self.width.max(1))
    }

    /// Bytes of pixel payload, for the cache's memory budget.
    pub fn byte_size(&self) -> usize {
        self.data.len() * std::mem::size_of::<T>()
    }
}

impl<T: Send> Raster<T> {
    /// Parallel iterator over `(y, row)` with mutable rows.
    pub fn par_rows_mut(&mut self) -> impl IndexedParallelIterator<Item = (usize, &mut [T])> {
        self.data
            .par_chunks_exact_mut(self.width.max(1))
            .enumerate()
    }
}

impl<T: Sync> Raster<T> {
    /// Parallel iterator over `(y, row)`.
    pub fn par_rows(&self) -> impl IndexedParallelIterator<Item = (usize, &[T])> {
        self.data.par_chunks_exact(self.width.max(1)).enumerate()
    }
}

/// Gray or height values.
pub type GrayRaster = Raster<f32>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_vec_checks_length() {
        assert!(Raster::from_vec(2, 3, vec![0u8; 6]).is_some());
        assert!(Raster::from_vec(2, 3, vec![0u8; 5]).is_none());
        assert!(Raster::<u8>::from_vec(usize::MAX, 2, vec![]).is_none());
    }

    #[test]
    fn indexing_is_row_major() {
        let r = Raster::from_fn(3, 2, |x, y| x + 10 * y);
        assert_eq!(r.data(), &[0, 1, 2, 10, 11, 12]);
        assert_eq!(*r.at(2, 1), 12);
        assert_eq!(r.get(-1, 0), None);
        assert_eq!(r.get(2, 1), Some(&12));
        assert_eq!(r.row(1), &[10, 11, 12]);
    }

    #[test]
    fn empty_rasters_iterate_safely() {
        let r = Raster::<f32>::filled(0, 0, 0.0);
        assert!(r.is_empty());
        assert_eq!(r.rows().count(), 0);
        assert_eq!(r.par_rows().count(), 0);
    }
}
