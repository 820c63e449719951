//! BSP local descriptor (paper III-D-1): a 5 x 5 cubic B-spline patch fitted to the height map
//! around subsampled ridge pixels.
//!
//! Each `P x P` window (default 35) of the raw height map is approximated in the least-squares
//! sense by a tensor-product cubic B-spline surface on the clamped knot vector
//! `[0 0 0 0 1 2 2 2 2]` normalised to `[0, 1]`; the 25 control heights, centred on their own
//! mean, are the descriptor. Complete windows use one precomputed operator `(A^T A)^-1 A^T`
//! ([`PatchOperator`]); windows with missing pixels are either refitted with 0/1 weights or
//! dropped ([`IncompletePatch`]).

use crate::grid::{Grid, Mask};
use crate::rng::SplitMix64;
use crate::symmetric::mirror_lower;
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, Par, Side};
use rayon::prelude::*;

/// Number of basis functions per axis (9 knots, degree 3).
pub const BASIS: usize = 5;
/// Number of control points, and so the descriptor length.
pub const CONTROLS: usize = BASIS * BASIS;

/// Clamped knot vector `[0 0 0 0 1 2 2 2 2] / 2`.
const KNOTS: [f64; 9] = [0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 1.0];
const DEGREE: usize = 3;

/// Below this ratio of the smallest Cholesky pivot to the largest diagonal entry the weighted
/// normal equations are treated as singular: some control point is barely seen by the valid
/// pixels and its value would be noise.
pub const MIN_PIVOT_RATIO: f64 = 1e-10;

/// How far (in multiples of the used pixels' height range, plus 1 mm) a weighted fit's control
/// may lie outside that range before the fit counts as an extrapolation and is refused.
pub const MAX_CONTROL_OVERSHOOT: f64 = 1.0;

/// The 5 cubic B-spline basis values at `u` on the clamped knots `[0 0 0 0 .5 1 1 1 1]`,
/// by the Cox-de Boor recursion.
///
/// `u` is clamped to `[0, 1]`; at `u = 1` the last basis is 1 (the last non-empty knot span is
/// taken as closed on the right). The values sum to 1 (partition of unity). A NaN `u` gives
/// all zeros.
///
/// ```
/// let b = kernels_ref::bsp::clamped_cubic_basis(1.0);
/// assert_eq!(b, [0.0, 0.0, 0.0, 0.0, 1.0]);
/// let s: f64 = kernels_ref::bsp::clamped_cubic_basis(0.3).iter().sum();
/// assert!((s - 1.0).abs() < 1e-12);
/// ```
pub fn clamped_cubic_basis(u: f64) -> [f64; BASIS] {
    if u.is_nan() {
        return [0.0; BASIS];
    }
    let u = u.clamp(0.0, 1.0);
    let last_span = last_non_empty_span();
    // Degree 0: indicator of each knot span [t_i, t_{i+1}); 8 spans for 9 knots.
    let mut n = [0.0f64; 8];
    for (i, ni) in n.iter_mut().enumerate() {
        let (a, b) = (KNOTS[i], KNOTS[i + 1]);
        let inside = a <= u && u < b;
        // Without this the half-open spans would leave u = 1 with no basis at all.
        let right_end = i == last_span && u == b;
        *ni = if inside || right_end { 1.0 } else { 0.0 };
    }
    // Raise the degree one step at a time; each step has one fewer function.
    for p in 1..=DEGREE {
        for i in 0..(KNOTS.len() - 1 - p) {
            let left = ratio(u - KNOTS[i], KNOTS[i + p] - KNOTS[i]) * n[i];
            let right = ratio(KNOTS[i + p + 1] - u, KNOTS[i + p + 1] - KNOTS[i + 1]) * n[i + 1];
            n[i] = left + right;
        }
    }
    let mut out = [0.0; BASIS];
    out.copy_from_slice(&n[..BASIS]);
    out
}

/// Cox-de Boor's convention: a term over a zero-length knot span is 0.
fn ratio(num: f64, den: f64) -> f64 {
    if den == 0.0 {
        0.0
    } else {
        num / den
    }
}

fn last_non_empty_span() -> usize {
    (0..KNOTS.len() - 1).rev().find(|&i| KNOTS[i] < KNOTS[i + 1]).unwrap_or(0)
}

/// Basis values at the `P` sample positions `u = i / (P - 1)` of one patch axis.
fn axis_basis(patch_size: usize) -> Vec<[f64; BASIS]> {
    let denom = (patch_size.max(2) - 1) as f64;
    (0..patch_size).map(|i| clamped_cubic_basis(i as f64 / denom)).collect()
}

/// Entry of the design matrix at row `pixel = j * P + i`, column `control = 5 * b + a`:
/// `B_a(u_i) * B_b(v_j)`.
fn design_value(axis: &[[f64; BASIS]], i: usize, j: usize, control: usize) -> f64 {
    axis[i][control % BASIS] * axis[j][control / BASIS]
}

/// The least-squares fit of a complete `P x P` patch, precomputed once per patch size.
///
/// Holds the 25 x `P*P` operator `(A^T A)^-1 A^T` (f64, stored pixel-major), where `A` is the design
/// matrix: pixel `(i, j)` (x = column `i`, y = row `j`, patch index `j * P + i`) is sampled at
/// `u = i / (P - 1)`, `v = j / (P - 1)`, and control index = `5 * row_v + col_u`.
///
/// ```
/// use kernels_ref::bsp::PatchOperator;
/// let op = PatchOperator::new(5).unwrap();
/// // A flat patch is fitted by flat control points (partition of unity).
/// let c = op.apply(&[2.0f32; 25]);
/// assert!(c.iter().all(|&v| (v - 2.0).abs() < 1e-5));
/// ```
#[derive(Clone, Debug)]
pub struct PatchOperator {
    patch_size: usize,
    /// `P*P` pixels of 25 weights each (pixel-major).
    operator: Vec<f64>,
    /// Basis values along one axis (the patch is square, so u and v share them).
    axis: Vec<[f64; BASIS]>,
}

impl PatchOperator {
    /// Builds the operator for `patch_size >= 5` (fewer samples per axis than basis functions
    /// would leave the fit underdetermined).
    pub fn new(patch_size: usize) -> Result<Self, String> {
        if patch_size < BASIS {
            return Err(format!("patch_size must be >= {BASIS}, got {patch_size}"));
        }
        let axis = axis_basis(patch_size);
        let pixels = patch_size * patch_size;
        let a = Mat::<f64>::from_fn(pixels, CONTROLS, |r, c| {
            design_value(&axis, r % patch_size, r / patch_size, c)
        });
        let mut ata = Mat::<f64>::zeros(CONTROLS, CONTROLS);
        matmul(&mut ata, Accum::Replace, a.transpose(), &a, 1.0, Par::Seq);
        let llt = ata
            .llt(Side::Lower)
            .map_err(|e| format!("B-spline normal equations not positive definite: {e:?}"))?;
        let op = llt.solve(a.transpose());
        // Pixel-major copy: apply() adds each pixel's 25 weights at once, which vectorises.
        let operator = (0..pixels)
            .flat_map(|c| (0..CONTROLS).map(move |r| (r, c)))
            .map(|(r, c)| op[(r, c)])
            .collect();
        Ok(PatchOperator { patch_size, operator, axis })
    }

    /// The patch side `P`.
    pub fn patch_size(&self) -> usize {
        self.patch_size
    }

    /// The least-squares operator, pixel-major: pixel `i`'s 25 weights are
    /// `weights()[25 * i..25 * i + 25]` (the GPU twin uploads them as they are).
    pub fn weights(&self) -> &[f64] {
        &self.operator
    }

    /// The 25 fitted control heights (not centred) of a complete row-major `P*P` patch.
    ///
    /// Panics if `patch.len() != P * P` (a programming error).
    pub fn apply(&self, patch: &[f32]) -> [f32; CONTROLS] {
        to_f32(&self.apply_f64(patch))
    }

    /// As [`apply`](Self::apply), keeping f64 so that centring large heights loses nothing.
    fn apply_f64(&self, patch: &[f32]) -> [f64; CONTROLS] {
        let pixels = self.patch_size * self.patch_size;
        assert_eq!(patch.len(), pixels, "patch must have patch_size^2 pixels");
        let mut out = [0.0; CONTROLS];
        for (weights, &h) in self.operator.chunks_exact(CONTROLS).zip(patch) {
            let h = h as f64;
            for (o, &w) in out.iter_mut().zip(weights) {
                *o += w * h;
            }
        }
        out
    }

    /// Weighted least-squares fit using only the pixels where `use_pixel` is true (weights 1/0).
    ///
    /// `None` when fewer than `min_valid_fraction` of the pixels are used, when the 25 x 25
    /// normal equations are singular or ill-conditioned (Cholesky fails or a pivot is tiny),
    /// or when a control lands further outside the used heights' range than that range itself
    /// (plus 1 mm): an extrapolation, not a fit.
    /// Panics if either slice is not `P * P` long (a programming error).
    ///
    /// ```
    /// use kernels_ref::bsp::PatchOperator;
    /// let op = PatchOperator::new(7).unwrap();
    /// let mut use_pixel = vec![true; 49];
    /// use_pixel[10] = false;
    /// let c = op.apply_weighted(&[3.0f32; 49], &use_pixel, 0.6).unwrap();
    /// assert!(c.iter().all(|&v| (v - 3.0).abs() < 1e-4));
    /// ```
    pub fn apply_weighted(
        &self,
        patch: &[f32],
        use_pixel: &[bool],
        min_valid_fraction: f64,
    ) -> Option<[f32; CONTROLS]> {
        self.apply_weighted_f64(patch, use_pixel, min_valid_fraction).map(|c| to_f32(&c))
    }

    fn apply_weighted_f64(
        &self,
        patch: &[f32],
        use_pixel: &[bool],
        min_valid_fraction: f64,
    ) -> Option<[f64; CONTROLS]> {
        let p = self.patch_size;
        assert_eq!(patch.len(), p * p, "patch must have patch_size^2 pixels");
        assert_eq!(use_pixel.len(), p * p, "use_pixel must have patch_size^2 entries");
        let used = use_pixel.iter().filter(|&&u| u).count();
        if (used as f64) < min_valid_fraction * (p * p) as f64 || used < CONTROLS {
            return None;
        }
        let (acc, b) = self.weighted_normal_equations(patch, use_pixel);
        let normal = Mat::<f64>::from_fn(CONTROLS, CONTROLS, |r, c| acc[r][c]);
        let rhs = Mat::<f64>::from_fn(CONTROLS, 1, |r, _| b[r]);
        let llt = normal.llt(Side::Lower).ok()?;
        let max_diag = (0..CONTROLS).map(|k| normal[(k, k)]).fold(0.0, f64::max);
        let l = llt.L();
        let min_pivot = (0..CONTROLS).map(|k| l[(k, k)] * l[(k, k)]).fold(f64::INFINITY, f64::min);
        if min_pivot.is_nan() || min_pivot <= MIN_PIVOT_RATIO * max_diag {
            return None;
        }
        let x = llt.solve(&rhs);
        let mut out = [0.0; CONTROLS];
        for (k, o) in out.iter_mut().enumerate() {
            *o = x[(k, 0)];
        }
        // A control seen by few pixels, all far from it, can pass the pivot test and still
        // extrapolate to absurd heights; a cubic spline's controls of real data stay within a
        // few times its range.
        let (lo, hi) = patch
            .iter()
            .zip(use_pixel)
            .filter(|(_, &u)| u)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), (&z, _)| {
                (l.min(f64::from(z)), h.max(f64::from(z)))
            });
        let slack = MAX_CONTROL_OVERSHOOT * (hi - lo) + 1.0;
        let plausible = out.iter().all(|&v| v.is_finite() && v >= lo - slack && v <= hi + slack);
        plausible.then_some(out)
    }
}

impl PatchOperator {
    /// `A^T W A` and `A^T W z` with 0/1 weights. The design rows are tensor products
    /// `u_i (x) v_j`, so each patch row j first sums its used pixels' 5x5 `u u^T` and 5-vector
    /// `u z`, then adds their Kronecker products with `v_j v_j^T` and `v_j`: about 40 000
    /// multiply-adds a patch instead of 25 x 25 per pixel. Both matrices are symmetric, and
    /// entry `(s, r)` would be the sum of the same products in the same order as `(r, s)`
    /// (`x * y == y * x` exactly), so only the lower triangles are summed and then mirrored:
    /// the same bits for about 60% of the work.
    fn weighted_normal_equations(
        &self,
        patch: &[f32],
        use_pixel: &[bool],
    ) -> ([[f64; CONTROLS]; CONTROLS], [f64; CONTROLS]) {
        let p = self.patch_size;
        let mut normal = [[0.0f64; CONTROLS]; CONTROLS];
        let mut rhs = [0.0f64; CONTROLS];
        for j in 0..p {
            let (mut uu, mut uz) = ([[0.0f64; BASIS]; BASIS], [0.0f64; BASIS]);
            for i in (0..p).filter(|&i| use_pixel[j * p + i]) {
                let (u, z) = (&self.axis[i], patch[j * p + i] as f64);
                for a in 0..BASIS {
                    uz[a] += u[a] * z;
                    for c in 0..=a {
                        uu[a][c] += u[a] * u[c];
                    }
                }
            }
            mirror_lower(&mut uu);
            let v = &self.axis[j];
            // Control index = 5 * (v basis) + (u basis).
            for bv in 0..BASIS {
                for a in 0..BASIS {
                    rhs[BASIS * bv + a] += uz[a] * v[bv];
                }
                for dv in 0..=bv {
                    let vv = v[bv] * v[dv];
                    for a in 0..BASIS {
                        // Columns up to the diagonal: all of them left of the diagonal block.
                        let columns = if dv == bv { a + 1 } else { BASIS };
                        for c in 0..columns {
                            normal[BASIS * bv + a][BASIS * dv + c] += uu[a][c] * vv;
                        }
                    }
                }
            }
        }
        mirror_lower(&mut normal);
        (normal, rhs)
    }
}

fn to_f32(c: &[f64; CONTROLS]) -> [f32; CONTROLS] {
    let mut out = [0.0f32; CONTROLS];
    for (o, &v) in out.iter_mut().zip(c) {
        *o = v as f32;
    }
    out
}

/// The descriptor from fitted control heights: each minus the mean of the 25 control values.
///
/// Because B-splines are a partition of unity, adding a constant to the height adds the same
/// constant to every control point, so it cancels exactly here. (The paper notes say "minus the
/// patch mean"; the control mean is used because it makes that cancellation exact.)
///
/// ```
/// let d = kernels_ref::bsp::centre_controls(&[1.0; 25]);
/// assert_eq!(d, [0.0f32; 25]);
/// ```
pub fn centre_controls(c: &[f64; CONTROLS]) -> [f32; CONTROLS] {
    let mean = c.iter().sum::<f64>() / CONTROLS as f64;
    let mut out = [0.0f32; CONTROLS];
    for (o, &v) in out.iter_mut().zip(c) {
        *o = (v - mean) as f32;
    }
    out
}

/// What to do with a window that has NaN heights or pixels outside the valid mask.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IncompletePatch {
    /// Refit with weight 0 on the missing pixels (skipped if too few remain or ill-posed).
    #[default]
    Weighted,
    /// Drop the window.
    Skip,
}

/// Parameters of [`bsp_descriptors`].
///
/// ```
/// let p = kernels_ref::bsp::BspParams::default();
/// assert_eq!((p.patch_size, p.stride, p.max_patches), (35, 2, 4000));
/// assert!(p.validate().is_ok());
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BspParams {
    /// Window side `P` in px: odd (so the centre pixel is the middle) and >= 5.
    pub patch_size: usize,
    /// Ridge pixels are subsampled to at most one per `stride x stride` cell.
    pub stride: usize,
    /// At most this many centres are fitted (evenly spaced subset, see [`cap_indices`]).
    pub max_patches: usize,
    pub incomplete: IncompletePatch,
    /// Weighted fits need at least this fraction of usable pixels, in (0, 1].
    pub min_valid_fraction: f64,
    /// Seeds the offset of the capped subset.
    pub seed: u64,
}

impl Default for BspParams {
    fn default() -> Self {
        BspParams {
            patch_size: 35,
            stride: 2,
            max_patches: 4000,
            incomplete: IncompletePatch::Weighted,
            min_valid_fraction: 0.6,
            seed: 0,
        }
    }
}

impl BspParams {
    /// Checks: odd `patch_size >= 5`, `stride >= 1`, `max_patches >= 1`,
    /// `min_valid_fraction` in (0, 1].
    pub fn validate(&self) -> Result<(), String> {
        if self.patch_size < BASIS || self.patch_size % 2 != 1 {
            return Err(format!("patch_size must be odd and >= 5, got {}", self.patch_size));
        }
        if self.stride == 0 {
            return Err("stride must be >= 1".into());
        }
        if self.max_patches == 0 {
            return Err("max_patches must be >= 1".into());
        }
        let f = self.min_valid_fraction;
        if !(f > 0.0 && f <= 1.0) {
            return Err(format!("min_valid_fraction must be in (0, 1], got {f}"));
        }
        Ok(())
    }
}

/// Output of [`bsp_descriptors`]; `descriptors[k]` belongs to `centres[k]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BspDescriptors {
    /// Centred control heights (mm), control index `5 * row_v + col_u`.
    pub descriptors: Vec<[f32; CONTROLS]>,
    /// Window centres `(x, y)` in px.
    pub centres: Vec<(u32, u32)>,
    /// Subsampled ridge centres, before the cap and before skipping.
    pub candidates: usize,
    /// Descriptors that came from the weighted (incomplete-window) fit.
    pub weighted: usize,
    /// Centres kept by the cap that gave no descriptor (window leaves the image, or incomplete
    /// and skipped). `descriptors.len() + skipped == min(candidates, max_patches)`.
    pub skipped: usize,
}

/// Ridge pixels subsampled on a `stride` grid: the first ridge pixel (raster order) of each
/// `stride x stride` cell, cells in raster order. Taking the first ridge pixel rather than the
/// cell corner keeps a one-pixel ridge that runs along an odd row.
///
/// ```
/// use kernels_ref::grid::Mask;
/// let mut ridges = Mask::new(4, 4, false);
/// ridges[(1, 1)] = true;
/// ridges[(3, 1)] = true;
/// assert_eq!(kernels_ref::bsp::subsample_centres(&ridges, 2), vec![(1, 1), (3, 1)]);
/// ```
pub fn subsample_centres(ridges: &Mask, stride: usize) -> Vec<(u32, u32)> {
    let stride = stride.max(1);
    let (w, h) = (ridges.width(), ridges.height());
    let mut out = Vec::new();
    for cy in (0..h).step_by(stride) {
        for cx in (0..w).step_by(stride) {
            if let Some(c) = first_ridge_in_cell(ridges, cx, cy, stride) {
                out.push(c);
            }
        }
    }
    out
}

fn first_ridge_in_cell(ridges: &Mask, x0: usize, y0: usize, stride: usize) -> Option<(u32, u32)> {
    let x1 = (x0 + stride).min(ridges.width());
    let y1 = (y0 + stride).min(ridges.height());
    (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .find(|&(x, y)| ridges[(x, y)])
        .map(|(x, y)| (x as u32, y as u32))
}

/// Indices of the centres kept under the cap: all of `0..n` when `n <= max`, otherwise `max`
/// evenly spaced ones, the k-th being `floor(offset + k * n / max)` with `offset` uniform in
/// `[0, n / max)` from [`SplitMix64`] seeded with `seed`. `max == 0` keeps none.
///
/// ```
/// let k = kernels_ref::bsp::cap_indices(10, 5, 0);
/// assert_eq!(k.len(), 5);
/// assert!(k.windows(2).all(|w| w[1] - w[0] == 2));
/// ```
pub fn cap_indices(n: usize, max: usize, seed: u64) -> Vec<usize> {
    if n <= max {
        return (0..n).collect();
    }
    if max == 0 {
        return Vec::new();
    }
    let step = n as f64 / max as f64;
    let offset = SplitMix64::new(seed).next_f64() * step;
    // step > 1, so the indices are strictly increasing; min() guards against rounding at the end.
    (0..max).map(|k| ((offset + k as f64 * step).floor() as usize).min(n - 1)).collect()
}

/// What one centre produced.
enum Fit {
    Complete([f32; CONTROLS]),
    Weighted([f32; CONTROLS]),
    Skipped,
}

/// BSP descriptors of the height map around subsampled ridge pixels.
///
/// Centres come from [`subsample_centres`] and are capped by [`cap_indices`]; each window is
/// cut from `height` (mm). A pixel is usable when its height is finite and `valid` is true;
/// complete windows use [`PatchOperator::apply`], others follow `p.incomplete`. Windows that
/// leave the image are skipped. Runs in parallel; the output is in centre order whatever the
/// thread count. Invalid `p` (see [`BspParams::validate`]) or grids of different shapes give
/// an empty result.
///
/// ```
/// use kernels_ref::{bsp, grid::{Grid, Mask}};
/// let height = Grid::new(9, 9, 1.0f32);
/// let valid = Mask::new(9, 9, true);
/// let mut ridges = Mask::new(9, 9, false);
/// ridges[(4, 4)] = true;
/// let p = bsp::BspParams { patch_size: 5, ..Default::default() };
/// let out = bsp::bsp_descriptors(&height, &valid, &ridges, &p);
/// assert_eq!(out.centres, vec![(4, 4)]);
/// assert!(out.descriptors[0].iter().all(|v| v.abs() < 1e-5));
/// ```
pub fn bsp_descriptors(
    height: &Grid<f32>,
    valid: &Mask,
    ridges: &Mask,
    p: &BspParams,
) -> BspDescriptors {
    if p.validate().is_err() || !height.same_shape(valid) || !height.same_shape(ridges) {
        return BspDescriptors::default();
    }
    let Ok(op) = PatchOperator::new(p.patch_size) else {
        return BspDescriptors::default();
    };
    let all = subsample_centres(ridges, p.stride);
    let kept: Vec<(u32, u32)> =
        cap_indices(all.len(), p.max_patches, p.seed).into_iter().map(|k| all[k]).collect();
    let fits: Vec<Fit> = kept.par_iter().map(|&c| fit_centre(&op, height, valid, c, p)).collect();

    let mut out = BspDescriptors { candidates: all.len(), ..Default::default() };
    for (centre, fit) in kept.into_iter().zip(fits) {
        match fit {
            Fit::Complete(d) => {
                out.descriptors.push(d);
                out.centres.push(centre);
            }
            Fit::Weighted(d) => {
                out.descriptors.push(d);
                out.centres.push(centre);
                out.weighted += 1;
            }
            Fit::Skipped => out.skipped += 1,
        }
    }
    out
}

fn fit_centre(
    op: &PatchOperator,
    height: &Grid<f32>,
    valid: &Mask,
    (cx, cy): (u32, u32),
    p: &BspParams,
) -> Fit {
    let Some((patch, usable)) = cut_window(height, valid, cx as usize, cy as usize, p.patch_size)
    else {
        return Fit::Skipped;
    };
    if usable.iter().all(|&u| u) {
        return Fit::Complete(centre_controls(&op.apply_f64(&patch)));
    }
    match p.incomplete {
        IncompletePatch::Skip => Fit::Skipped,
        IncompletePatch::Weighted => {
            match op.apply_weighted_f64(&patch, &usable, p.min_valid_fraction) {
                Some(c) => Fit::Weighted(centre_controls(&c)),
                None => Fit::Skipped,
            }
        }
    }
}

/// The row-major `size x size` window centred on `(cx, cy)` and its usable-pixel flags, or
/// `None` when it would leave the image. Unusable pixels get height 0 so that they cannot
/// poison a sum by accident.
fn cut_window(
    height: &Grid<f32>,
    valid: &Mask,
    cx: usize,
    cy: usize,
    size: usize,
) -> Option<(Vec<f32>, Vec<bool>)> {
    let half = size / 2;
    if cx < half || cy < half || cx + half >= height.width() || cy + half >= height.height() {
        return None;
    }
    let (x0, y0) = (cx - half, cy - half);
    let mut patch = Vec::with_capacity(size * size);
    let mut usable = Vec::with_capacity(size * size);
    for y in y0..y0 + size {
        for x in x0..x0 + size {
            let h = height[(x, y)];
            let ok = h.is_finite() && valid[(x, y)];
            patch.push(if ok { h } else { 0.0 });
            usable.push(ok);
        }
    }
    Some((patch, usable))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random control net in [-10, 10).
    fn random_controls(seed: u64) -> [f64; CONTROLS] {
        let mut rng = SplitMix64::new(seed);
        let mut c = [0.0; CONTROLS];
        for v in c.iter_mut() {
            *v = rng.next_f64() * 20.0 - 10.0;
        }
        c
    }

    /// The B-spline surface of `controls`, sampled as a `size x size` row-major patch.
    fn surface_patch(controls: &[f64; CONTROLS], size: usize) -> Vec<f32> {
        let axis = axis_basis(size);
        let mut patch = Vec::with_capacity(size * size);
        for j in 0..size {
            for i in 0..size {
                let h: f64 =
                    (0..CONTROLS).map(|c| design_value(&axis, i, j, c) * controls[c]).sum();
                patch.push(h as f32);
            }
        }
        patch
    }

    fn expected_descriptor(controls: &[f64; CONTROLS]) -> [f64; CONTROLS] {
        let mean = controls.iter().sum::<f64>() / CONTROLS as f64;
        let mut out = *controls;
        for v in out.iter_mut() {
            *v -= mean;
        }
        out
    }

    /// Full-size image whose window centred on (cx, cy) is `patch`; elsewhere flat.
    fn embed(patch: &[f32], size: usize, w: usize, h: usize, cx: usize, cy: usize) -> Grid<f32> {
        let half = size / 2;
        Grid::from_fn(w, h, |x, y| {
            if x + half >= cx && x <= cx + half && y + half >= cy && y <= cy + half {
                patch[(y + half - cy) * size + (x + half - cx)]
            } else {
                0.0
            }
        })
    }

    fn single_ridge(w: usize, h: usize, x: usize, y: usize) -> Mask {
        let mut m = Mask::new(w, h, false);
        m[(x, y)] = true;
        m
    }

    fn assert_close(got: &[f32; CONTROLS], want: &[f64; CONTROLS], tol: f64) {
        for (k, (&g, &w)) in got.iter().zip(want).enumerate() {
            assert!((g as f64 - w).abs() < tol, "control {k}: got {g}, want {w}");
        }
    }

    #[test]
    fn basis_is_partition_of_unity() {
        for k in 0..=1000 {
            let u = k as f64 / 1000.0;
            let b = clamped_cubic_basis(u);
            let s: f64 = b.iter().sum();
            assert!((s - 1.0).abs() < 1e-12, "u = {u}: sum {s}");
            assert!(b.iter().all(|&v| v >= 0.0));
        }
    }

    #[test]
    fn basis_end_values() {
        assert_eq!(clamped_cubic_basis(0.0), [1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(clamped_cubic_basis(1.0), [0.0, 0.0, 0.0, 0.0, 1.0]);
        // Out-of-range u is clamped.
        assert_eq!(clamped_cubic_basis(1.5), clamped_cubic_basis(1.0));
        assert_eq!(clamped_cubic_basis(-0.5), clamped_cubic_basis(0.0));
        assert_eq!(clamped_cubic_basis(f64::NAN), [0.0; 5]);
    }

    #[test]
    fn basis_is_symmetric() {
        // The knot vector is symmetric, so B_i(u) = B_{4-i}(1-u).
        for k in 0..=20 {
            let u = k as f64 / 20.0;
            let (a, b) = (clamped_cubic_basis(u), clamped_cubic_basis(1.0 - u));
            for i in 0..BASIS {
                assert!((a[i] - b[BASIS - 1 - i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn operator_recovers_known_surface() {
        for (seed, size) in [(1, 35), (2, 21), (3, 5)] {
            let c = random_controls(seed);
            let op = PatchOperator::new(size).unwrap();
            let patch = surface_patch(&c, size);
            let got = centre_controls(&op.apply_f64(&patch));
            assert_close(&got, &expected_descriptor(&c), 1e-5);
        }
    }

    #[test]
    fn pipeline_recovers_known_surface() {
        let c = random_controls(11);
        let patch = surface_patch(&c, 35);
        let height = embed(&patch, 35, 50, 45, 25, 22);
        let valid = Mask::new(50, 45, true);
        let out =
            bsp_descriptors(&height, &valid, &single_ridge(50, 45, 25, 22), &Default::default());
        assert_eq!(out.centres, vec![(25, 22)]);
        assert_eq!((out.candidates, out.weighted, out.skipped), (1, 0, 0));
        assert_close(&out.descriptors[0], &expected_descriptor(&c), 1e-6);
    }

    #[test]
    fn weighted_fit_recovers_surface_with_nans() {
        let c = random_controls(5);
        let mut patch = surface_patch(&c, 35);
        let mut rng = SplitMix64::new(99);
        for v in patch.iter_mut() {
            if rng.next_f64() < 0.2 {
                *v = f32::NAN;
            }
        }
        let height = embed(&patch, 35, 40, 40, 20, 20);
        let valid = Mask::new(40, 40, true);
        let out =
            bsp_descriptors(&height, &valid, &single_ridge(40, 40, 20, 20), &Default::default());
        assert_eq!((out.weighted, out.skipped), (1, 0));
        assert_close(&out.descriptors[0], &expected_descriptor(&c), 1e-5);
    }

    #[test]
    fn invalid_mask_pixels_are_weighted_out() {
        let c = random_controls(6);
        let patch = surface_patch(&c, 21);
        let mut height = embed(&patch, 21, 30, 30, 15, 15);
        let mut valid = Mask::new(30, 30, true);
        // Garbage under invalid pixels must not matter.
        for y in 5..12 {
            height[(8, y)] = 1e6;
            valid[(8, y)] = false;
        }
        let p = BspParams { patch_size: 21, ..Default::default() };
        let out = bsp_descriptors(&height, &valid, &single_ridge(30, 30, 15, 15), &p);
        assert_eq!(out.weighted, 1);
        assert_close(&out.descriptors[0], &expected_descriptor(&c), 1e-5);
    }

    #[test]
    fn skip_mode_and_min_fraction_drop_incomplete_patches() {
        let mut height = Grid::new(20, 20, 1.0f32);
        height[(10, 10)] = f32::NAN;
        let valid = Mask::new(20, 20, true);
        let ridges = single_ridge(20, 20, 10, 10);
        let skip =
            BspParams { patch_size: 11, incomplete: IncompletePatch::Skip, ..Default::default() };
        let out = bsp_descriptors(&height, &valid, &ridges, &skip);
        assert_eq!((out.descriptors.len(), out.skipped), (0, 1));

        // Left 60% of the window missing: below the default 0.6 usable fraction.
        let mut valid = Mask::new(20, 20, true);
        for y in 0..20 {
            for x in 0..12 {
                valid[(x, y)] = false;
            }
        }
        let p = BspParams { patch_size: 11, ..Default::default() };
        let out = bsp_descriptors(&Grid::new(20, 20, 1.0f32), &valid, &ridges, &p);
        assert_eq!((out.descriptors.len(), out.skipped, out.weighted), (0, 1, 0));
    }

    #[test]
    fn weighted_fit_rejects_unseen_control_points() {
        // Only the left half of the patch is usable: the rightmost control column is barely
        // constrained, so the fit must be refused even with a permissive fraction.
        let op = PatchOperator::new(9).unwrap();
        let use_pixel: Vec<bool> = (0..81).map(|k| k % 9 <= 4).collect();
        assert!(op.apply_weighted(&[1.0; 81], &use_pixel, 0.1).is_none());
    }

    #[test]
    fn weighted_fit_refuses_extrapolated_controls() {
        // A 35 px window whose bottom-right corner block is missing but for one pixel: that
        // pixel alone pins the corner control, so noise on it would extrapolate wildly.
        let op = PatchOperator::new(35).unwrap();
        let mut use_pixel = vec![true; 35 * 35];
        for y in 22..35 {
            for x in 22..35 {
                use_pixel[y * 35 + x] = false;
            }
        }
        use_pixel[34 * 35 + 22] = true;
        let mut patch = vec![0.0f32; 35 * 35];
        patch[34 * 35 + 22] = 5.0;
        match op.apply_weighted(&patch, &use_pixel, 0.6) {
            None => {}
            Some(c) => assert!(c.iter().all(|v| v.abs() <= 2.0 * 5.0 + 1.0), "{c:?}"),
        }
    }

    #[test]
    fn constant_offset_changes_nothing() {
        let c = random_controls(8);
        let patch = surface_patch(&c, 35);
        let base = embed(&patch, 35, 40, 40, 20, 20);
        let shifted = base.map(|&h| h + 700.0);
        let valid = Mask::new(40, 40, true);
        let ridges = single_ridge(40, 40, 20, 20);
        let a = bsp_descriptors(&base, &valid, &ridges, &Default::default());
        let b = bsp_descriptors(&shifted, &valid, &ridges, &Default::default());
        // 700 mm in f32 carries ~6e-5 mm of rounding in the input itself.
        for (x, y) in a.descriptors[0].iter().zip(&b.descriptors[0]) {
            assert!((x - y).abs() < 2e-4, "{x} vs {y}");
        }
    }

    #[test]
    fn subsampling_keeps_ridge_on_odd_row() {
        let mut ridges = Mask::new(10, 10, false);
        for x in 0..10 {
            ridges[(x, 3)] = true;
        }
        let c = subsample_centres(&ridges, 2);
        assert_eq!(c, vec![(0, 3), (2, 3), (4, 3), (6, 3), (8, 3)]);
        // A column on an odd x as well.
        let mut ridges = Mask::new(10, 10, false);
        for y in 0..10 {
            ridges[(5, y)] = true;
        }
        assert_eq!(subsample_centres(&ridges, 2).len(), 5);
        // Stride 1 keeps every ridge pixel.
        assert_eq!(subsample_centres(&ridges, 1).len(), 10);
    }

    #[test]
    fn subsampling_handles_partial_cells() {
        let mut ridges = Mask::new(5, 5, false);
        ridges[(4, 4)] = true;
        assert_eq!(subsample_centres(&ridges, 2), vec![(4, 4)]);
    }

    #[test]
    fn cap_is_deterministic_and_seeded() {
        let a = cap_indices(1000, 30, 1);
        assert_eq!(a, cap_indices(1000, 30, 1));
        assert_eq!(a.len(), 30);
        assert!(a.windows(2).all(|w| w[0] < w[1]));
        assert!(*a.last().unwrap() < 1000);
        let differs = (2..10).any(|s| cap_indices(1000, 30, s) != a);
        assert!(differs);
        assert_eq!(cap_indices(5, 30, 1), vec![0, 1, 2, 3, 4]);
        assert!(cap_indices(5, 0, 1).is_empty());
    }

    #[test]
    fn cap_applies_in_pipeline() {
        let (w, h) = (60, 60);
        let height = Grid::from_fn(w, h, |x, y| (x as f32 * 0.3).sin() + y as f32 * 0.1);
        let valid = Mask::new(w, h, true);
        let ridges = Mask::from_fn(w, h, |x, y| (10..50).contains(&x) && (10..50).contains(&y));
        let p = BspParams { patch_size: 7, max_patches: 50, seed: 3, ..Default::default() };
        let a = bsp_descriptors(&height, &valid, &ridges, &p);
        assert_eq!(a.candidates, 400);
        assert_eq!(a.descriptors.len(), 50);
        assert_eq!(a, bsp_descriptors(&height, &valid, &ridges, &p));
        let b = bsp_descriptors(&height, &valid, &ridges, &BspParams { seed: 4, ..p.clone() });
        assert_ne!(a.centres, b.centres);
    }

    #[test]
    fn border_patches_are_skipped() {
        let height = Grid::new(20, 20, 0.0f32);
        let valid = Mask::new(20, 20, true);
        let mut ridges = Mask::new(20, 20, false);
        for &(x, y) in &[(2, 10), (10, 2), (17, 10), (10, 17), (10, 10), (3, 3), (16, 16)] {
            ridges[(x, y)] = true;
        }
        let p = BspParams { patch_size: 7, stride: 1, ..Default::default() };
        let out = bsp_descriptors(&height, &valid, &ridges, &p);
        // half = 3: a centre needs 3 <= x, y <= 16.
        assert_eq!(out.centres, vec![(3, 3), (10, 10), (16, 16)]);
        assert_eq!((out.candidates, out.skipped), (7, 4));
    }

    #[test]
    fn output_follows_centre_order() {
        let (w, h) = (40, 30);
        let height = Grid::from_fn(w, h, |x, y| ((x * 7 + y * 3) % 11) as f32);
        let valid = Mask::new(w, h, true);
        let ridges = Mask::from_fn(w, h, |x, y| (x + y) % 5 == 0);
        let p = BspParams { patch_size: 5, ..Default::default() };
        let out = bsp_descriptors(&height, &valid, &ridges, &p);
        let mut sorted = out.centres.clone();
        sorted.sort_by_key(|&(x, y)| (y / 2, x / 2));
        assert_eq!(out.centres, sorted);
        // Each descriptor matches a fit of its own window.
        let op = PatchOperator::new(5).unwrap();
        for (d, &(cx, cy)) in out.descriptors.iter().zip(&out.centres) {
            let (patch, _) = cut_window(&height, &valid, cx as usize, cy as usize, 5).unwrap();
            assert_eq!(*d, centre_controls(&op.apply_f64(&patch)));
        }
    }

    #[test]
    fn validate_rejects_bad_params() {
        assert!(BspParams::default().validate().is_ok());
        for bad in [
            BspParams { patch_size: 34, ..Default::default() },
            BspParams { patch_size: 3, ..Default::default() },
            BspParams { stride: 0, ..Default::default() },
            BspParams { max_patches: 0, ..Default::default() },
            BspParams { min_valid_fraction: 0.0, ..Default::default() },
            BspParams { min_valid_fraction: 1.5, ..Default::default() },
            BspParams { min_valid_fraction: f64::NAN, ..Default::default() },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
            let m = Mask::new(5, 5, true);
            assert_eq!(
                bsp_descriptors(&Grid::new(5, 5, 0.0), &m, &m, &bad),
                BspDescriptors::default()
            );
        }
    }

    #[test]
    fn mismatched_shapes_give_empty_result() {
        let out = bsp_descriptors(
            &Grid::new(10, 10, 0.0),
            &Mask::new(10, 9, true),
            &Mask::new(10, 10, true),
            &Default::default(),
        );
        assert_eq!(out, BspDescriptors::default());
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        /// Every entry of both matrices summed on its own.
        fn weighted_normal_equations_reference(
            op: &PatchOperator,
            patch: &[f32],
            use_pixel: &[bool],
        ) -> ([[f64; CONTROLS]; CONTROLS], [f64; CONTROLS]) {
            let p = op.patch_size;
            let mut normal = [[0.0f64; CONTROLS]; CONTROLS];
            let mut rhs = [0.0f64; CONTROLS];
            for j in 0..p {
                let (mut uu, mut uz) = ([[0.0f64; BASIS]; BASIS], [0.0f64; BASIS]);
                for i in (0..p).filter(|&i| use_pixel[j * p + i]) {
                    let (u, z) = (&op.axis[i], patch[j * p + i] as f64);
                    for a in 0..BASIS {
                        uz[a] += u[a] * z;
                        for c in 0..BASIS {
                            uu[a][c] += u[a] * u[c];
                        }
                    }
                }
                let v = &op.axis[j];
                for bv in 0..BASIS {
                    for a in 0..BASIS {
                        rhs[BASIS * bv + a] += uz[a] * v[bv];
                    }
                    for dv in 0..BASIS {
                        let vv = v[bv] * v[dv];
                        for a in 0..BASIS {
                            for c in 0..BASIS {
                                normal[BASIS * bv + a][BASIS * dv + c] += uu[a][c] * vv;
                            }
                        }
                    }
                }
            }
            (normal, rhs)
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(32))]
            #[test]
            fn basis_sums_to_one(u in 0.0f64..=1.0) {
                let s: f64 = clamped_cubic_basis(u).iter().sum();
                prop_assert!((s - 1.0).abs() < 1e-12);
            }

            /// The triangle-and-mirror sums are bit-equal to the full sums (as written before
            /// 2026-12-25) on random heights and pixel masks.
            #[test]
            fn weighted_normal_equations_equal_the_full_sums(
                seed in any::<u64>(), keep in 0.05f64..1.0, size in 5usize..24,
            ) {
                let op = PatchOperator::new(size).unwrap();
                let mut rng = SplitMix64::new(seed);
                let patch: Vec<f32> = (0..size * size).map(|_| rng.next_f64() as f32 * 90.0).collect();
                let used: Vec<bool> = (0..size * size).map(|_| rng.next_f64() < keep).collect();
                let (normal, rhs) = op.weighted_normal_equations(&patch, &used);
                let (full_normal, full_rhs) = weighted_normal_equations_reference(&op, &patch, &used);
                prop_assert_eq!(rhs.map(f64::to_bits), full_rhs.map(f64::to_bits));
                prop_assert_eq!(normal.map(|r| r.map(f64::to_bits)), full_normal.map(|r| r.map(f64::to_bits)));
            }

            #[test]
            fn descriptors_have_zero_mean(seed in any::<u64>()) {
                let c = random_controls(seed);
                let op = PatchOperator::new(9).unwrap();
                let d = centre_controls(&op.apply_f64(&surface_patch(&c, 9)));
                let m: f32 = d.iter().sum::<f32>() / 25.0;
                prop_assert!(m.abs() < 1e-5);
            }
        }
    }
}
