//! Global least-squares cubic B-spline surface of the height map, with analytic derivatives.
//!
//! One tensor-product uniform cubic B-spline covers the whole image, a control point every
//! `control_spacing_px` pixels in x and y, knots extended past the image edges so that every
//! pixel sees the same four basis functions per axis. This is the "global tensor-product fit"
//! paper-notes allows in place of the authors' 45 px tiles: it has no seams to average away.
//!
//! With every pixel weighted equally, the least-squares problem separates:
//! `C = Gy^-1 By^T Z Bx Gx^-1` with the small banded Gram matrices `G = B^T B`, factored once
//! with faer's Cholesky. Pixels with weight 0 (invalid depth) are handled by EM-style
//! re-imputation: they are replaced by the current fit and the fit is repeated, which converges
//! to the weighted least-squares solution.

use crate::grid::{Grid, Mask};
use faer::linalg::solvers::Llt;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rayon::prelude::*;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceParams {
    /// Distance between control points (px); larger is smoother.
    pub control_spacing_px: f64,
    /// EM re-imputation rounds for pixels without data (0 = fit the filled map as it is).
    pub fill_iterations: usize,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        SurfaceParams { control_spacing_px: 16.0, fill_iterations: 3 }
    }
}

impl SurfaceParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.control_spacing_px.is_finite() && self.control_spacing_px >= 2.0) {
            return Err("surface.control_spacing_px must be a number >= 2".into());
        }
        Ok(())
    }
}

/// Uniform cubic B-spline basis values `[b0, b1, b2, b3]` at local parameter `u` in [0, 1],
/// and their first and second derivatives with respect to `u`.
///
/// ```
/// use kernels_ref::bspline_surface::cubic_basis;
/// let (b, _, _) = cubic_basis(0.3);
/// assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-15);
/// ```
pub fn cubic_basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let v = 1.0 - u;
    let (u2, u3) = (u * u, u * u * u);
    let b = [
        v * v * v / 6.0,
        (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
        (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
        u3 / 6.0,
    ];
    let d1 =
        [-v * v / 2.0, (3.0 * u2 - 4.0 * u) / 2.0, (-3.0 * u2 + 2.0 * u + 1.0) / 2.0, u2 / 2.0];
    let d2 = [v, 3.0 * u - 2.0, 1.0 - 3.0 * u, u];
    (b, d1, d2)
}

/// The basis along one image axis: for each pixel, its first control index and the four
/// weights (and derivatives per pixel) of controls `first..first + 4`.
#[derive(Clone, Debug)]
pub struct AxisBasis {
    spacing: f64,
    controls: usize,
    first: Vec<usize>,
    value: Vec<[f64; 4]>,
    d1: Vec<[f64; 4]>,
    d2: Vec<[f64; 4]>,
}

impl AxisBasis {
    /// Basis for `n` pixels at positions 0..n; `None` if there would be more controls than
    /// pixels (the fit would be under-determined).
    pub fn new(n: usize, spacing: f64) -> Option<AxisBasis> {
        let spans = (((n.max(1) - 1) as f64 / spacing).ceil() as usize).max(1);
        let controls = spans + 3;
        if controls > n {
            return None;
        }
        let mut basis =
            AxisBasis { spacing, controls, first: vec![], value: vec![], d1: vec![], d2: vec![] };
        for i in 0..n {
            let (k, b, d1, d2) = basis.at(i as f64);
            basis.first.push(k);
            basis.value.push(b);
            basis.d1.push(d1);
            basis.d2.push(d2);
        }
        Some(basis)
    }

    pub fn controls(&self) -> usize {
        self.controls
    }

    /// Pixels along the axis.
    pub fn len(&self) -> usize {
        self.first.len()
    }

    /// True for an axis of no pixels (never built by [`AxisBasis::new`]).
    pub fn is_empty(&self) -> bool {
        self.first.is_empty()
    }

    /// Distance between control points (px).
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// For each pixel, the index of the first of its four controls (non-decreasing).
    pub fn first(&self) -> &[usize] {
        &self.first
    }

    /// For each pixel, the weights of its four controls.
    pub fn values(&self) -> &[[f64; 4]] {
        &self.value
    }

    /// For each pixel, the first derivatives (per pixel) of its four weights.
    pub fn first_derivatives(&self) -> &[[f64; 4]] {
        &self.d1
    }

    /// For each pixel, the second derivatives (per pixel squared) of its four weights.
    pub fn second_derivatives(&self) -> &[[f64; 4]] {
        &self.d2
    }

    /// First control index, values and derivatives (per pixel) at position `t` pixels.
    fn at(&self, t: f64) -> (usize, [f64; 4], [f64; 4], [f64; 4]) {
        let s = t / self.spacing;
        let k = (s.floor().max(0.0) as usize).min(self.controls - 4);
        let (b, d1, d2) = cubic_basis(s - k as f64);
        let inv = 1.0 / self.spacing;
        (k, b, d1.map(|v| v * inv), d2.map(|v| v * inv * inv))
    }

    /// `B^T B`, the Gram matrix of the basis over the pixels.
    fn gram(&self) -> Mat<f64> {
        let mut g = Mat::<f64>::zeros(self.controls, self.controls);
        for (k, b) in self.first.iter().zip(&self.value) {
            for i in 0..4 {
                for j in 0..4 {
                    g[(k + i, k + j)] += b[i] * b[j];
                }
            }
        }
        g
    }
}

/// A fitted surface: control heights, row-major with rows along y, over the two axis bases.
#[derive(Clone, Debug)]
pub struct BSplineSurface {
    bx: AxisBasis,
    by: AxisBasis,
    controls: Vec<f64>,
}

/// The fitted height and its derivatives, all in mm (x and y scaled by `pixel_mm`).
#[derive(Clone, Debug)]
pub struct SurfaceMaps {
    pub z: Grid<f32>,
    pub zx: Grid<f32>,
    pub zy: Grid<f32>,
    pub zxx: Grid<f32>,
    pub zxy: Grid<f32>,
    pub zyy: Grid<f32>,
}

impl BSplineSurface {
    /// Least-squares fit to every pixel of `z` (all finite, weight 1).
    /// `None` when the image is too small for the spacing (fewer pixels than controls).
    ///
    /// ```
    /// use kernels_ref::{bspline_surface::BSplineSurface, grid::Grid};
    /// let ramp = Grid::from_fn(40, 30, |x, y| (2.0 * x as f64 - y as f64) as f32);
    /// let s = BSplineSurface::fit(&ramp, 8.0).unwrap();
    /// let d = s.eval(10.5, 7.25);
    /// assert!((d[0] - 13.75).abs() < 1e-9 && (d[1] - 2.0).abs() < 1e-9);
    /// ```
    pub fn fit<T: Copy + Into<f64> + Sync>(z: &Grid<T>, spacing: f64) -> Option<BSplineSurface> {
        let bx = AxisBasis::new(z.width(), spacing)?;
        let by = AxisBasis::new(z.height(), spacing)?;
        let normal = NormalEquations::new(&bx, &by)?;
        let controls = normal.solve(&project(&bx, &by, z));
        Some(BSplineSurface { bx, by, controls })
    }

    /// Weighted fit: pixels where `has_data` is false carry no weight. Their values in `z`
    /// (finite: e.g. a nearest-neighbour fill) only seed the EM re-imputation.
    pub fn fit_weighted(
        z: &Grid<f32>,
        has_data: &Mask,
        p: &SurfaceParams,
    ) -> Option<BSplineSurface> {
        let bx = AxisBasis::new(z.width(), p.control_spacing_px)?;
        let by = AxisBasis::new(z.height(), p.control_spacing_px)?;
        let normal = NormalEquations::new(&bx, &by)?;
        let mut projection = project(&bx, &by, z);
        let controls = normal.solve(&projection);
        let mut surface = BSplineSurface { bx, by, controls };
        let w = z.width();
        let mut missing: Vec<(usize, usize, f64)> = (0..z.len())
            .filter(|&i| !has_data.data()[i])
            .map(|i| (i % w, i / w, z.data()[i] as f64))
            .collect();
        for _ in 0..(if missing.is_empty() { 0 } else { p.fill_iterations }) {
            // The projection is linear in the data, so re-imputing a pixel only adds its
            // change: the cost of a round is the missing pixels, not the frame.
            let fitted: Vec<f64> =
                missing.par_iter().map(|&(x, y, _)| surface.value_at_pixel(x, y)).collect();
            for (m, v) in missing.iter_mut().zip(fitted) {
                let (x, y, old) = *m;
                scatter(&surface.bx, &surface.by, &mut projection, x, y, v - old);
                m.2 = v;
            }
            surface.controls = normal.solve(&projection);
        }
        Some(surface)
    }

    /// Control heights `(rows along y) x (columns along x)`, row-major.
    pub fn controls(&self) -> (usize, usize, &[f64]) {
        (self.by.controls, self.bx.controls, &self.controls)
    }

    fn control(&self, row: usize, col: usize) -> f64 {
        self.controls[row * self.bx.controls + col]
    }

    /// `[z, z_x, z_y, z_xx, z_xy, z_yy]` at any point (pixel units), in f64.
    pub fn eval(&self, x: f64, y: f64) -> [f64; 6] {
        let (kx, bx, dx, ddx) = self.bx.at(x);
        let (ky, by, dy, ddy) = self.by.at(y);
        let mut out = [0.0; 6];
        for j in 0..4 {
            for i in 0..4 {
                let c = self.control(ky + j, kx + i);
                out[0] += by[j] * bx[i] * c;
                out[1] += by[j] * dx[i] * c;
                out[2] += dy[j] * bx[i] * c;
                out[3] += by[j] * ddx[i] * c;
                out[4] += dy[j] * dx[i] * c;
                out[5] += ddy[j] * bx[i] * c;
            }
        }
        out
    }

    fn value_at_pixel(&self, x: usize, y: usize) -> f64 {
        let (kx, bx) = (self.bx.first[x], &self.bx.value[x]);
        let (ky, by) = (self.by.first[y], &self.by.value[y]);
        let mut v = 0.0;
        for (j, byj) in by.iter().enumerate() {
            for (i, bxi) in bx.iter().enumerate() {
                v += byj * bxi * self.control(ky + j, kx + i);
            }
        }
        v
    }

    /// Height and derivatives at every pixel, separably: first along x for each control row,
    /// then along y. Derivatives are per mm, with `pixel_mm` the pixel footprint.
    pub fn maps(&self, pixel_mm: f64) -> SurfaceMaps {
        let (w, h) = (self.bx.first.len(), self.by.first.len());
        let rows = self.control_rows_along_x();
        let mut planes: [Vec<f32>; 6] = std::array::from_fn(|_| vec![0.0f32; w * h]);
        let [z, zx, zy, zxx, zxy, zyy] = &mut planes;
        z.par_chunks_mut(w)
            .zip(zx.par_chunks_mut(w))
            .zip(zy.par_chunks_mut(w))
            .zip(zxx.par_chunks_mut(w))
            .zip(zxy.par_chunks_mut(w))
            .zip(zyy.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (((((z, zx), zy), zxx), zxy), zyy))| {
                let taps = self.row_taps(&rows, y, pixel_mm);
                for x in 0..w {
                    let d = taps.at(x);
                    (z[x], zx[x], zy[x]) = (d[0] as f32, d[1] as f32, d[2] as f32);
                    (zxx[x], zxy[x], zyy[x]) = (d[3] as f32, d[4] as f32, d[5] as f32);
                }
            });
        let [z, zx, zy, zxx, zxy, zyy] = planes.map(|p| Grid::from_vec(w, h, p));
        SurfaceMaps { z, zx, zy, zxx, zxy, zyy }
    }

    /// `f([z, z_x, z_y, z_xx, z_xy, z_yy])` (per mm) at every pixel of `region` (`T::default()`
    /// elsewhere), without keeping the six maps: for a stage that needs one derived value.
    pub fn map_derivatives<T, F>(&self, pixel_mm: f64, region: &Mask, f: F) -> Grid<T>
    where
        T: Send + Copy + Default,
        F: Fn([f64; 6]) -> T + Sync,
    {
        let (w, h) = (self.bx.first.len(), self.by.first.len());
        let rows = self.control_rows_along_x();
        let mut out = vec![T::default(); w * h];
        out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let taps = self.row_taps(&rows, y, pixel_mm);
            for ((x, v), &inside) in row.iter_mut().enumerate().zip(region.row(y)) {
                if inside {
                    *v = f(taps.at(x));
                }
            }
        });
        Grid::from_vec(w, h, out)
    }

    /// For each control row j: its value, d/dx and d2/dx2 along x at every pixel column.
    fn control_rows_along_x(&self) -> Vec<[Vec<f64>; 3]> {
        let w = self.bx.first.len();
        (0..self.by.controls)
            .into_par_iter()
            .map(|j| {
                let mut out = [vec![0.0; w], vec![0.0; w], vec![0.0; w]];
                for (x, &k) in self.bx.first.iter().enumerate() {
                    for i in 0..4 {
                        let c = self.control(j, k + i);
                        out[0][x] += self.bx.value[x][i] * c;
                        out[1][x] += self.bx.d1[x][i] * c;
                        out[2][x] += self.bx.d2[x][i] * c;
                    }
                }
                out
            })
            .collect()
    }

    /// The four control rows under pixel row `y` and their weights along y, for
    /// [`RowTaps::at`]; lengths in mm.
    fn row_taps<'a>(&self, rows: &'a [[Vec<f64>; 3]], y: usize, pixel_mm: f64) -> RowTaps<'a> {
        let k = self.by.first[y];
        let w = self.bx.first.len();
        RowTaps {
            b: self.by.value[y],
            d1: self.by.d1[y],
            d2: self.by.d2[y],
            rows: std::array::from_fn(|j| std::array::from_fn(|d| &rows[k + j][d][..w])),
            s1: 1.0 / pixel_mm,
            s2: 1.0 / (pixel_mm * pixel_mm),
        }
    }
}

/// One pixel row's share of the separable evaluation: the weights along y and the four
/// control rows (value, d/dx, d2/dx2 along x) they combine, sliced to the image width so the
/// loop over x needs no bounds checks.
struct RowTaps<'a> {
    b: [f64; 4],
    d1: [f64; 4],
    d2: [f64; 4],
    rows: [[&'a [f64]; 3]; 4],
    s1: f64,
    s2: f64,
}

impl RowTaps<'_> {
    /// `[z, z_x, z_y, z_xx, z_xy, z_yy]` at column `x`, lengths in mm.
    #[inline(always)]
    fn at(&self, x: usize) -> [f64; 6] {
        let (b, d1, d2) = (&self.b, &self.d1, &self.d2);
        let mut acc = [0.0f64; 6];
        for j in 0..4 {
            let [r0, r1, r2] = &self.rows[j];
            acc[0] += b[j] * r0[x];
            acc[1] += b[j] * r1[x];
            acc[2] += d1[j] * r0[x];
            acc[3] += b[j] * r2[x];
            acc[4] += d1[j] * r1[x];
            acc[5] += d2[j] * r0[x];
        }
        let (s1, s2) = (self.s1, self.s2);
        [acc[0], acc[1] * s1, acc[2] * s1, acc[3] * s2, acc[4] * s2, acc[5] * s2]
    }
}

/// The separable least-squares machinery of one image size and spacing without the data: the
/// two axis bases and the factored Gram matrices. For a fit whose projection `By^T Z Bx` is
/// computed elsewhere (the GPU engine): [`SeparableSolver::solve`] turns a projection into
/// controls with the same Cholesky solve as [`BSplineSurface::fit_weighted`].
pub struct SeparableSolver {
    bx: AxisBasis,
    by: AxisBasis,
    normal: NormalEquations,
}

impl SeparableSolver {
    /// For a `width x height` image; `None` exactly when [`BSplineSurface::fit`] and
    /// [`BSplineSurface::fit_weighted`] return `None` at this size and spacing.
    pub fn new(width: usize, height: usize, spacing: f64) -> Option<SeparableSolver> {
        let bx = AxisBasis::new(width, spacing)?;
        let by = AxisBasis::new(height, spacing)?;
        let normal = NormalEquations::new(&bx, &by)?;
        Some(SeparableSolver { bx, by, normal })
    }

    /// The basis along x (image columns).
    pub fn x_basis(&self) -> &AxisBasis {
        &self.bx
    }

    /// The basis along y (image rows).
    pub fn y_basis(&self) -> &AxisBasis {
        &self.by
    }

    /// `By^T Z Bx` of `z` (`y_basis().controls()` rows of `x_basis().controls()`, row-major),
    /// as the CPU fit computes it.
    pub fn projection<T: Copy + Into<f64> + Sync>(&self, z: &Grid<T>) -> Vec<f64> {
        project(&self.bx, &self.by, z)
    }

    /// The controls `Gy^-1 T Gx^-1` of a projection `T` laid out like [`Self::projection`]'s.
    pub fn solve(&self, projection: &[f64]) -> Vec<f64> {
        self.normal.solve(projection)
    }

    /// The surface of these controls (laid out like [`BSplineSurface::controls`]).
    pub fn surface(&self, controls: Vec<f64>) -> BSplineSurface {
        BSplineSurface { bx: self.bx.clone(), by: self.by.clone(), controls }
    }
}

/// `By^T Z Bx` (rows along y), the data side of the separable normal equations: each pixel
/// scatters into its four x controls, then each row into its four y controls.
fn project<T: Copy + Into<f64> + Sync>(bx: &AxisBasis, by: &AxisBasis, z: &Grid<T>) -> Vec<f64> {
    let ncx = bx.controls;
    let rows: Vec<Vec<f64>> = (0..z.height())
        .into_par_iter()
        .map(|y| {
            let mut acc = vec![0.0; ncx];
            // Each pixel's four controls as one slice: one bounds check a pixel, not four.
            for ((&v, &k), b) in z.row(y).iter().zip(&bx.first).zip(&bx.value) {
                let v: f64 = v.into();
                let a: &mut [f64; 4] = (&mut acc[k..k + 4]).try_into().expect("4 controls");
                for i in 0..4 {
                    a[i] += b[i] * v;
                }
            }
            acc
        })
        .collect();
    let mut t = vec![0.0; by.controls * ncx];
    for (y, row) in rows.iter().enumerate() {
        let k = by.first[y];
        for j in 0..4 {
            let b = by.value[y][j];
            let out = &mut t[(k + j) * ncx..(k + j + 1) * ncx];
            for (o, v) in out.iter_mut().zip(row) {
                *o += b * v;
            }
        }
    }
    t
}

/// Adds the contribution of a change `delta` at pixel `(x, y)` to a projection.
fn scatter(bx: &AxisBasis, by: &AxisBasis, t: &mut [f64], x: usize, y: usize, delta: f64) {
    let (kx, ky, ncx) = (bx.first[x], by.first[y], bx.controls);
    for j in 0..4 {
        for i in 0..4 {
            t[(ky + j) * ncx + kx + i] += by.value[y][j] * bx.value[x][i] * delta;
        }
    }
}

/// The Cholesky factors of the two Gram matrices, so `C = Gy^-1 T Gx^-1`.
struct NormalEquations {
    gx: Llt<f64>,
    gy: Llt<f64>,
    ncx: usize,
    ncy: usize,
}

impl NormalEquations {
    fn new(bx: &AxisBasis, by: &AxisBasis) -> Option<Self> {
        let gx = bx.gram().llt(Side::Lower).ok()?;
        let gy = by.gram().llt(Side::Lower).ok()?;
        Some(NormalEquations { gx, gy, ncx: bx.controls, ncy: by.controls })
    }

    fn solve(&self, t: &[f64]) -> Vec<f64> {
        let t = Mat::<f64>::from_fn(self.ncy, self.ncx, |r, c| t[r * self.ncx + c]);
        let left = self.gy.solve(&t);
        let c = self.gx.solve(left.transpose().to_owned()); // = C^T
        let mut out = vec![0.0; self.ncy * self.ncx];
        for r in 0..self.ncy {
            for k in 0..self.ncx {
                out[r * self.ncx + k] = c[(k, r)];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bicubic polynomial (degree 3 in x and in y) and its exact derivatives.
    fn bicubic(x: f64, y: f64) -> [f64; 6] {
        let (a, b) = (x / 50.0, y / 40.0);
        let px = [1.0, 0.5, -0.7, 0.3];
        let py = [2.0, -0.4, 0.6, 0.25];
        let poly = |c: &[f64; 4], t: f64| c[0] + c[1] * t + c[2] * t * t + c[3] * t * t * t;
        let d1 = |c: &[f64; 4], t: f64| c[1] + 2.0 * c[2] * t + 3.0 * c[3] * t * t;
        let d2 = |c: &[f64; 4], t: f64| 2.0 * c[2] + 6.0 * c[3] * t;
        let (fx, gy) = (poly(&px, a), poly(&py, b));
        let s = 10.0; // mm of height per unit of the product
        [
            s * fx * gy,
            s * d1(&px, a) / 50.0 * gy,
            s * fx * d1(&py, b) / 40.0,
            s * d2(&px, a) / 2500.0 * gy,
            s * d1(&px, a) / 50.0 * d1(&py, b) / 40.0,
            s * fx * d2(&py, b) / 1600.0,
        ]
    }

    #[test]
    fn reproduces_a_bicubic_polynomial_and_its_derivatives() {
        let (w, h) = (97, 83);
        let z = Grid::from_fn(w, h, |x, y| bicubic(x as f64, y as f64)[0]);
        let s = BSplineSurface::fit(&z, 7.0).unwrap();
        let points = [(0.0, 0.0), (13.3, 71.9), (48.0, 41.0), (96.0, 82.0), (60.7, 2.2)];
        // Each term is compared relative to its largest magnitude over the image, since a
        // derivative may cross zero at a sample point.
        let mut scale = [0.0f64; 6];
        for y in 0..h {
            for x in 0..w {
                let v = bicubic(x as f64, y as f64);
                for k in 0..6 {
                    scale[k] = scale[k].max(v[k].abs());
                }
            }
        }
        // Exact up to the round-off of the normal equations (f64 samples).
        let tol = [1e-9; 6];
        for &(x, y) in &points {
            let (got, want) = (s.eval(x, y), bicubic(x, y));
            for k in 0..6 {
                let err = (got[k] - want[k]).abs() / scale[k];
                assert!(
                    err <= tol[k],
                    "term {k} at ({x}, {y}): {} vs {} ({err:e})",
                    got[k],
                    want[k]
                );
            }
        }
    }

    #[test]
    fn maps_agree_with_pointwise_evaluation_and_scale_with_pixel_size() {
        let z = Grid::from_fn(50, 40, |x, y| bicubic(x as f64, y as f64)[0] as f32);
        let s = BSplineSurface::fit(&z, 6.0).unwrap();
        let m = s.maps(2.0);
        let p = s.eval(17.0, 23.0);
        assert!((m.z[(17, 23)] as f64 - p[0]).abs() < 1e-5);
        assert!((m.zx[(17, 23)] as f64 - p[1] / 2.0).abs() < 1e-6);
        assert!((m.zxy[(17, 23)] as f64 - p[4] / 4.0).abs() < 1e-7);
        assert!((m.zyy[(17, 23)] as f64 - p[5] / 4.0).abs() < 1e-7);
    }

    #[test]
    fn weighted_fit_ignores_garbage_in_missing_pixels() {
        let (w, h) = (64, 48);
        let mut z = Grid::from_fn(w, h, |x, y| bicubic(x as f64, y as f64)[0] as f32);
        let mut has = Mask::new(w, h, true);
        for (x, y) in [(10, 10), (11, 10), (30, 20), (31, 21), (50, 40), (5, 44)] {
            z[(x, y)] = 1000.0;
            has[(x, y)] = false;
        }
        let p = SurfaceParams { control_spacing_px: 8.0, fill_iterations: 30 };
        let s = BSplineSurface::fit_weighted(&z, &has, &p).unwrap();
        let got = s.eval(30.0, 20.0)[0];
        let want = bicubic(30.0, 20.0)[0];
        assert!((got - want).abs() < 1e-4 * want.abs(), "{got} vs {want}");
    }

    #[test]
    fn separable_solver_reproduces_fit_weighted() {
        let (w, h) = (61, 45);
        let z = Grid::from_fn(w, h, |x, y| ((x * 7 + y * 13) % 17) as f32 - 3.0);
        let has = Mask::from_fn(w, h, |x, y| (x + 2 * y) % 9 != 0);
        let p = SurfaceParams { control_spacing_px: 8.0, fill_iterations: 0 };
        let fit = BSplineSurface::fit_weighted(&z, &has, &p).unwrap();
        let solver = SeparableSolver::new(w, h, 8.0).unwrap();
        let (ncy, ncx) = (solver.y_basis().controls(), solver.x_basis().controls());
        assert_eq!(fit.controls(), (ncy, ncx, &solver.solve(&solver.projection(&z))[..]));
        let again = solver.surface(fit.controls().2.to_vec());
        assert_eq!(again.eval(13.5, 20.25), fit.eval(13.5, 20.25));
        assert!(SeparableSolver::new(3, 9, 8.0).is_none());
    }

    #[test]
    fn too_small_an_image_is_refused() {
        assert!(BSplineSurface::fit(&Grid::new(3, 9, 0.0f32), 8.0).is_none());
        assert!(BSplineSurface::fit(&Grid::new(5, 5, 0.0f32), 8.0).is_some());
    }

    #[test]
    fn basis_derivatives_match_finite_differences() {
        for &u in &[0.1, 0.5, 0.9] {
            let e = 1e-6;
            let (b0, d0, dd0) = cubic_basis(u);
            let (b1, d1, _) = cubic_basis(u + e);
            for i in 0..4 {
                assert!(((b1[i] - b0[i]) / e - d0[i]).abs() < 1e-5);
                assert!(((d1[i] - d0[i]) / e - dd0[i]).abs() < 1e-5);
            }
        }
    }
}
