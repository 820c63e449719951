//! A dense row-major 2-D raster, the one image type every stage passes around.

use rayon::prelude::*;

/// Row-major image of `width * height` values; `(x, y)` with `y` pointing down.
///
/// ```
/// use kernels_ref::grid::Grid;
/// let mut g = Grid::new(3, 2, 0.0f32);
/// g[(2, 1)] = 5.0;
/// assert_eq!(g.data()[5], 5.0);
/// assert_eq!(g.get(3, 0), None);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Grid<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

impl<T: Clone> Grid<T> {
    /// A grid filled with `value`.
    pub fn new(width: usize, height: usize, value: T) -> Self {
        Grid { width, height, data: vec![value; width * height] }
    }

    /// The value at `(x, y)`, or `None` outside the grid (signed, so neighbour offsets are easy).
    pub fn get_signed(&self, x: isize, y: isize) -> Option<&T> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            None
        } else {
            Some(&self.data[y as usize * self.width + x as usize])
        }
    }

    /// The `w x h` window whose top-left pixel is `(x0, y0)`; panics if it leaves the grid
    /// (a programming error).
    pub fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> Grid<T> {
        assert!(x0 + w <= self.width && y0 + h <= self.height, "crop window outside the grid");
        let mut data = Vec::with_capacity(w * h);
        for y in y0..y0 + h {
            data.extend_from_slice(&self.data[y * self.width + x0..y * self.width + x0 + w]);
        }
        Grid { width: w, height: h, data }
    }

    /// A `width x height` grid filled with `fill`, with `self` placed at `(x0, y0)`: the
    /// inverse of [`crop`](Self::crop).
    ///
    /// ```
    /// use kernels_ref::grid::Grid;
    /// let g = Grid::from_fn(4, 3, |x, y| x + 10 * y);
    /// assert_eq!(g.crop(1, 1, 2, 2).uncrop(1, 1, 4, 3, 0).data()[5], 11);
    /// ```
    pub fn uncrop(&self, x0: usize, y0: usize, width: usize, height: usize, fill: T) -> Grid<T> {
        let mut out = Grid::new(width, height, fill);
        for y in 0..self.height {
            out.row_mut(y0 + y)[x0..x0 + self.width].clone_from_slice(self.row(y));
        }
        out
    }

    /// Applies `f` to every value (in parallel), keeping the shape.
    pub fn map<U: Send, F: Fn(&T) -> U + Sync>(&self, f: F) -> Grid<U>
    where
        T: Sync,
    {
        Grid {
            width: self.width,
            height: self.height,
            data: self.data.par_iter().map(&f).collect(),
        }
    }

    /// `f` of the two values at every pixel of `self` and `other` (the same size), in
    /// parallel: a per-pixel combination without an indexed lookup per pixel.
    ///
    /// ```
    /// use kernels_ref::grid::Grid;
    /// let a = Grid::from_fn(3, 2, |x, y| x + y);
    /// let b = Grid::new(3, 2, 10);
    /// assert_eq!(a.zip_map(&b, |&p, &q| p * q).data(), &[0, 10, 20, 10, 20, 30]);
    /// ```
    pub fn zip_map<U: Sync, V: Send, F: Fn(&T, &U) -> V + Sync>(
        &self,
        other: &Grid<U>,
        f: F,
    ) -> Grid<V>
    where
        T: Sync,
    {
        assert_eq!((self.width, self.height), (other.width, other.height), "grids differ in size");
        Grid {
            width: self.width,
            height: self.height,
            data: self.data.par_iter().zip(&other.data).map(|(a, b)| f(a, b)).collect(),
        }
    }
}

impl<T> Grid<T> {
    /// Wraps `data` (row-major); panics if its length is not `width * height`, a programming error.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Self {
        assert_eq!(data.len(), width * height, "grid data length must be width * height");
        Grid { width, height, data }
    }

    /// A grid whose value at `(x, y)` is `f(x, y)`, computed in parallel.
    pub fn par_from_fn<F: Fn(usize, usize) -> T + Sync>(width: usize, height: usize, f: F) -> Self
    where
        T: Send + Default + Clone,
    {
        let mut data = vec![T::default(); width * height];
        if width > 0 {
            data.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
                for (x, v) in row.iter_mut().enumerate() {
                    *v = f(x, y);
                }
            });
        }
        Grid { width, height, data }
    }

    /// A grid whose value at `(x, y)` is `f(x, y)`.
    pub fn from_fn<F: FnMut(usize, usize) -> T>(width: usize, height: usize, mut f: F) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Grid { width, height, data }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn len(&self) -> usize {
        self.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    pub fn data(&self) -> &[T] {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The value at `(x, y)`, or `None` outside the grid.
    pub fn get(&self, x: usize, y: usize) -> Option<&T> {
        if x < self.width && y < self.height {
            Some(&self.data[y * self.width + x])
        } else {
            None
        }
    }

    /// Row `y` as a slice.
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Row `y` as a mutable slice.
    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        &mut self.data[y * self.width..(y + 1) * self.width]
    }

    /// Same shape as `other`?
    pub fn same_shape<U>(&self, other: &Grid<U>) -> bool {
        self.width == other.width && self.height == other.height
    }
}

impl<T> std::ops::Index<(usize, usize)> for Grid<T> {
    type Output = T;
    fn index(&self, (x, y): (usize, usize)) -> &T {
        debug_assert!(x < self.width && y < self.height);
        &self.data[y * self.width + x]
    }
}

impl<T> std::ops::IndexMut<(usize, usize)> for Grid<T> {
    fn index_mut(&mut self, (x, y): (usize, usize)) -> &mut T {
        debug_assert!(x < self.width && y < self.height);
        &mut self.data[y * self.width + x]
    }
}

/// A boolean region (garment, table, valid pixels...).
pub type Mask = Grid<bool>;

impl Mask {
    /// Number of `true` pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }
}
