//! Grasp candidates: triplets of a ridge pixel and the two wrinkle-contour pixels that bound
//! its wrinkle, ranked by how well a two-finger gripper can pinch the wrinkle.
//!
//! The paper: "For each ridge point, its two contour points are searched for along the two
//! maximum curvature directions on the ridge-shaped region. Once a triplet has been matched it
//! is a graspable point. All graspable positions are sorted by a flatness ratio obtained from
//! the triplets." Here:
//!
//! * the direction is the image-plane direction of the principal curvature of largest
//!   magnitude, across the crest ([`max_curvature_direction`]); both senses are walked;
//! * each walk goes in 4-connected pixel steps (Amanatides-Woo traversal of the ray from the
//!   ridge pixel's centre), so it enters every pixel the ray passes through and cannot slip
//!   between the pixels of an 8-connected one-pixel line, whatever the line's angle;
//! * a walk ends at its first contour pixel (a match), or without a match when it leaves the
//!   image or `region`, enters a pixel whose height is NaN, goes farther than
//!   [`GraspParams::max_search_px`], or meets a ridge pixel farther than [`OWN_CREST_PX`] from
//!   its start: that pixel is the crest of another wrinkle, so the contour beyond it would not
//!   bound this one;
//! * width = distance between the two contour points in the image plane (mm: pixels times
//!   `pixel_mm`); height = ridge height minus the mean height of the two contour points (mm);
//!   flatness = width / height. A low, wide wrinkle is flat; a tall, narrow fold is what the
//!   fingers can close on, so candidates are sorted by ascending flatness (ties by the ridge
//!   pixel's raster index).
//!
//! On a Gaussian fold `z = A exp(-d^2 / (2 s^2))` the contours (Laplacian zero-crossings) sit
//! at the inflection lines `d = +-s`: width `2 s`, height `A (1 - e^-1/2)`, flatness
//! `2 s / (0.39 A)`.
//!
//! [`camera_point`] and [`surface_normal_camera`] give a chosen grasp its 3-D position and
//! approach direction (minus the normal) from the depth map.

use crate::bspline_surface::SurfaceMaps;
use crate::curvature::principal_curvatures;
use crate::grid::{Grid, Mask};
use crate::plane::Intrinsics;
use faer::Mat;
use rayon::prelude::*;

/// Synthetic folds through the real CPU stages, and the timing.
#[cfg(test)]
mod fold_tests;
/// Hand-made masks and maps, directions, camera geometry, parameters.
#[cfg(test)]
mod unit_tests;

/// Ridge pixels entered within this walk distance (px) of the start belong to the start's own
/// thinned crest and do not end the walk.
pub const OWN_CREST_PX: f64 = 2.0;

/// Limits of [`grasp_candidates`]. The defaults follow the TSD's ranges (`tsd::TsdParams`:
/// half-widths 5..50 px from a ridge to its nearest contour, heights 5..50 mm, at the
/// nominal 1 mm per pixel the ridge thresholds assume):
///
/// * `max_search_px` 60: a little beyond the TSD's widest half-width, so every wrinkle the
///   TSD counts can be matched on both sides;
/// * `min_width_mm` 10: twice the TSD's narrowest half-width; closer contours are mostly the
///   spline's ringing on a flat patch;
/// * `max_width_mm` 80: a two-finger gripper's opening (85 mm for the common parallel
///   grippers): a wider wrinkle cannot be pinched across;
/// * `min_height_mm` 5: the TSD's lowest wrinkle, and above the depth noise of a
///   structured-light sensor at about 1 m; it is also what keeps flatness finite;
/// * `max_height_mm` 100: twice the TSD's highest; a taller "wrinkle" is a garment's edge over
///   the table or a pile, not a fold.
///
/// ```
/// let p = kernels_ref::grasp::GraspParams::default();
/// assert_eq!((p.max_search_px, p.min_width_mm, p.max_width_mm), (60.0, 10.0, 80.0));
/// assert!(p.validate().is_ok());
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraspParams {
    /// Longest walk from the ridge pixel to each of its contours (px along the walk).
    pub max_search_px: f64,
    /// Smallest distance between the two contour points (mm).
    pub min_width_mm: f64,
    /// Largest distance between the two contour points (mm).
    pub max_width_mm: f64,
    /// Smallest ridge height above the contours' mean (mm); must be > 0.
    pub min_height_mm: f64,
    /// Largest ridge height above the contours' mean (mm).
    pub max_height_mm: f64,
}

impl Default for GraspParams {
    fn default() -> Self {
        GraspParams {
            max_search_px: 60.0,
            min_width_mm: 10.0,
            max_width_mm: 80.0,
            min_height_mm: 5.0,
            max_height_mm: 100.0,
        }
    }
}

impl GraspParams {
    /// Checks: `1 <= max_search_px <= 100 000`; `0 <= min_width_mm <= max_width_mm`;
    /// `0 < min_height_mm <= max_height_mm`; minima finite, maxima may be infinite.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.max_search_px >= 1.0 && self.max_search_px <= 1e5) {
            return Err("grasp.max_search_px must be in [1, 100000]".into());
        }
        if !(self.min_width_mm.is_finite()
            && self.min_width_mm >= 0.0
            && self.max_width_mm >= self.min_width_mm)
        {
            return Err("grasp needs finite 0 <= min_width_mm <= max_width_mm".into());
        }
        if !(self.min_height_mm.is_finite()
            && self.min_height_mm > 0.0
            && self.max_height_mm >= self.min_height_mm)
        {
            return Err("grasp needs finite 0 < min_height_mm <= max_height_mm".into());
        }
        Ok(())
    }
}

/// Unit direction `(dx, dy)` in the image plane of the principal curvature of largest
/// magnitude of the Monge patch `z = f(x, y)`: across a ridge. It is the eigenvector of the
/// shape operator `I^-1 II` (first and second fundamental forms, as in
/// [`principal_curvatures`]) for that curvature, as a parameter-space (image) vector. The sign
/// is canonical: `dx > 0`, or `dx == 0` and `dy > 0`. At an umbilic point (a plane, a
/// sphere's apex) every direction is principal and the answer is `(1, 0)`; NaN input gives
/// NaN.
///
/// ```
/// use kernels_ref::grasp::max_curvature_direction;
/// // The cylinder z = -x^2 / (2 R), R = 40, at x = 12: it bends across x only.
/// let (r, x) = (40.0, 12.0);
/// let (dx, dy) = max_curvature_direction(-x / r, 0.0, -1.0 / r, 0.0, 0.0);
/// assert!((dx - 1.0).abs() < 1e-12 && dy.abs() < 1e-12);
/// // The same cylinder along the diagonal: z = -((x - y) / sqrt 2)^2 / (2 R) at the axis.
/// let (dx, dy) = max_curvature_direction(0.0, 0.0, -0.5 / r, 0.5 / r, -0.5 / r);
/// let h = std::f64::consts::FRAC_1_SQRT_2;
/// assert!((dx - h).abs() < 1e-12 && (dy + h).abs() < 1e-12);
/// ```
pub fn max_curvature_direction(zx: f64, zy: f64, zxx: f64, zxy: f64, zyy: f64) -> (f64, f64) {
    if ![zx, zy, zxx, zxy, zyy].iter().all(|v| v.is_finite()) {
        return (f64::NAN, f64::NAN);
    }
    let w = (1.0 + zx * zx + zy * zy).sqrt();
    let (e, f, g) = (1.0 + zx * zx, zx * zy, 1.0 + zy * zy);
    let (l, m, n) = (zxx / w, zxy / w, zyy / w);
    let (k1, k2) = principal_curvatures(zx, zy, zxx, zxy, zyy);
    let k = if k1.abs() >= k2.abs() { k1 } else { k2 };
    // (II - k I) v = 0: v is orthogonal to both rows of the singular symmetric matrix
    // [[a, b], [b, c]]; the longer row gives the better-conditioned answer.
    let (a, b, c) = (l - k * e, m - k * f, n - k * g);
    let (v, len2) =
        if a * a >= c * c { ((-b, a), a * a + b * b) } else { ((c, -b), b * b + c * c) };
    let scale = l.abs() + m.abs() + n.abs();
    let len = len2.sqrt();
    if len.is_nan() || len <= 1e-9 * scale {
        return (1.0, 0.0);
    }
    let (dx, dy) = (v.0 / len, v.1 / len);
    if dx > 0.0 || (dx == 0.0 && dy > 0.0) {
        (dx, dy)
    } else {
        (-dx, -dy)
    }
}

/// One graspable triplet.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct GraspCandidate {
    /// The ridge pixel `[x, y]`: where the fingers close.
    pub ridge: [usize; 2],
    /// The contour pixels found along `+direction` and along `-direction`.
    pub contours: [[usize; 2]; 2],
    /// Unit walk direction in the image plane ([`max_curvature_direction`] at the ridge).
    pub direction: [f64; 2],
    /// Image-plane distance between the two contour points (mm).
    pub width_mm: f64,
    /// Ridge height minus the mean height of the two contour points (mm).
    pub height_mm: f64,
    /// `width_mm / height_mm`: the lower, the better to grasp.
    pub flatness: f64,
}

/// The inputs every walk reads.
struct Scene<'a> {
    width: usize,
    height: &'a Grid<f32>,
    ridges: &'a Mask,
    contours: &'a Mask,
    region: &'a Mask,
}

/// Grasp candidates of the ridge pixels inside `region`, most graspable (lowest flatness)
/// first; see the module docs for the walk and the measures.
///
/// `surface` gives the walk directions (derivatives per mm, as [`SurfaceMaps`] holds them; a
/// pixel is square, so the direction is the same in pixels); `height` (mm) gives the heights,
/// e.g. the fitted `surface.z` as the TSD reads them, or a measured height map with NaN where
/// there is no depth (walks stop there). Errors: invalid `p`, `pixel_mm` not a positive
/// number, or grids of different shapes.
///
/// ```
/// use kernels_ref::bspline_surface::SurfaceMaps;
/// use kernels_ref::grasp::{grasp_candidates, GraspParams};
/// use kernels_ref::grid::{Grid, Mask};
/// // A fold along y at x = 10 bending across x, its contours at x = 4 and x = 16.
/// let (w, h) = (21, 5);
/// let flat = Grid::new(w, h, 0.0f32);
/// let surface = SurfaceMaps {
///     z: flat.clone(), zx: flat.clone(), zy: flat.clone(),
///     zxx: Grid::new(w, h, -0.1), zxy: flat.clone(), zyy: flat.clone(),
/// };
/// let height = Grid::from_fn(w, h, |x, _| if x == 10 { 12.0f32 } else { 2.0 });
/// let ridges = Mask::from_fn(w, h, |x, y| x == 10 && y == 2);
/// let contours = Mask::from_fn(w, h, |x, _| x == 4 || x == 16);
/// let all = Mask::new(w, h, true);
/// let c = grasp_candidates(&surface, &height, &ridges, &contours, &all, 1.5, &GraspParams::default())
///     .unwrap();
/// assert_eq!(c.len(), 1);
/// assert_eq!((c[0].ridge, c[0].contours), ([10, 2], [[16, 2], [4, 2]]));
/// assert_eq!((c[0].width_mm, c[0].height_mm, c[0].flatness), (18.0, 10.0, 1.8));
/// ```
pub fn grasp_candidates(
    surface: &SurfaceMaps,
    height: &Grid<f32>,
    ridges: &Mask,
    contours: &Mask,
    region: &Mask,
    pixel_mm: f64,
    p: &GraspParams,
) -> Result<Vec<GraspCandidate>, String> {
    p.validate()?;
    if !(pixel_mm.is_finite() && pixel_mm > 0.0) {
        return Err(format!("grasp: pixel_mm must be a positive number, got {pixel_mm}"));
    }
    let s = surface;
    let same = [&s.zx, &s.zy, &s.zxx, &s.zxy, &s.zyy].iter().all(|g| g.same_shape(height))
        && s.z.same_shape(height)
        && ridges.same_shape(height)
        && contours.same_shape(height)
        && region.same_shape(height);
    if !same {
        return Err("grasp: surface maps, height and masks must all have the same size".into());
    }
    let scene = Scene { width: height.width(), height, ridges, contours, region };
    let mut out: Vec<GraspCandidate> = (0..height.len())
        .into_par_iter()
        .filter(|&i| ridges.data()[i] && region.data()[i])
        .filter_map(|i| candidate_at(i, s, &scene, pixel_mm, p))
        .collect();
    let index = |c: &GraspCandidate| c.ridge[1] * scene.width + c.ridge[0];
    out.sort_by(|a, b| a.flatness.total_cmp(&b.flatness).then(index(a).cmp(&index(b))));
    Ok(out)
}

/// The triplet of ridge pixel `i`, if both walks find a contour and it passes `p`'s limits.
fn candidate_at(
    i: usize,
    s: &SurfaceMaps,
    scene: &Scene,
    pixel_mm: f64,
    p: &GraspParams,
) -> Option<GraspCandidate> {
    let at = |g: &Grid<f32>| g.data()[i] as f64;
    let ridge_height = at(scene.height);
    if !ridge_height.is_finite() {
        return None;
    }
    let (dx, dy) =
        max_curvature_direction(at(&s.zx), at(&s.zy), at(&s.zxx), at(&s.zxy), at(&s.zyy));
    if !(dx.is_finite() && dy.is_finite()) {
        return None;
    }
    let start = [i % scene.width, i / scene.width];
    let ahead = walk_to_contour(start, [dx, dy], scene, p.max_search_px)?;
    let behind = walk_to_contour(start, [-dx, -dy], scene, p.max_search_px)?;
    let gap = [ahead[0] as f64 - behind[0] as f64, ahead[1] as f64 - behind[1] as f64];
    let width_mm = gap[0].hypot(gap[1]) * pixel_mm;
    let h = |q: [usize; 2]| scene.height[(q[0], q[1])] as f64;
    let height_mm = ridge_height - 0.5 * (h(ahead) + h(behind));
    let fits = (p.min_width_mm..=p.max_width_mm).contains(&width_mm)
        && (p.min_height_mm..=p.max_height_mm).contains(&height_mm);
    fits.then(|| GraspCandidate {
        ridge: start,
        contours: [ahead, behind],
        direction: [dx, dy],
        width_mm,
        height_mm,
        flatness: width_mm / height_mm,
    })
}

/// The first contour pixel on the ray from `start`'s centre along the unit vector `dir`, or
/// `None` (see the module docs for where a walk ends). Pixels are entered in the order the
/// ray crosses into them, one axis step at a time; a ray through a pixel corner steps in x
/// first.
fn walk_to_contour(
    start: [usize; 2],
    dir: [f64; 2],
    scene: &Scene,
    max_px: f64,
) -> Option<[usize; 2]> {
    let (w, h) = (scene.width as i64, scene.height.height() as i64);
    let mut cell = [start[0] as i64, start[1] as i64];
    let step = dir.map(|d| if d < 0.0 { -1i64 } else { 1 });
    // Distance along the ray between successive crossings of each axis' pixel edges
    // (infinite for an axis the ray does not move along), and to the next crossing.
    let t_delta = dir.map(|d| 1.0 / d.abs());
    let mut t_next = t_delta.map(|t| 0.5 * t);
    loop {
        let axis = if t_next[0] <= t_next[1] { 0 } else { 1 };
        let t = t_next[axis];
        // Also ends a walk whose direction is zero or NaN (t infinite or NaN).
        if t.is_nan() || t > max_px {
            return None;
        }
        cell[axis] += step[axis];
        t_next[axis] += t_delta[axis];
        if cell[0] < 0 || cell[1] < 0 || cell[0] >= w || cell[1] >= h {
            return None;
        }
        let i = cell[1] as usize * scene.width + cell[0] as usize;
        if !scene.region.data()[i] || scene.height.data()[i].is_nan() {
            return None;
        }
        if scene.contours.data()[i] {
            return Some([cell[0] as usize, cell[1] as usize]);
        }
        if scene.ridges.data()[i] && t > OWN_CREST_PX {
            return None;
        }
    }
}

/// The camera-frame point (mm) of pixel `(x, y)`, or `None` outside the image or where the
/// depth is not a positive number.
///
/// ```
/// use kernels_ref::{grasp::camera_point, grid::Grid, plane::Intrinsics};
/// let cam = Intrinsics { fx: 500.0, fy: 500.0, cx: 1.0, cy: 1.0 };
/// let depth = Grid::new(3, 3, 1000.0f32);
/// assert_eq!(camera_point(&depth, &cam, 2, 1), Some([2.0, 0.0, 1000.0]));
/// assert_eq!(camera_point(&depth, &cam, 3, 1), None);
/// ```
pub fn camera_point(
    depth_mm: &Grid<f32>,
    cam: &Intrinsics,
    x: usize,
    y: usize,
) -> Option<[f64; 3]> {
    let z = *depth_mm.get(x, y)? as f64;
    (z.is_finite() && z > 0.0).then(|| cam.backproject(x as f64, y as f64, z))
}

/// Unit normal (camera frame) of the observed surface at pixel `(x, y)`, pointing toward the
/// camera: the total-least-squares plane of the back-projected points of the
/// `(2 radius_px + 1)^2` window (clipped at the image edges), skipping pixels without a
/// positive depth. `None` with fewer than three such points, when they are collinear, or
/// when `(x, y)` is outside the image. A gripper approaches along minus this normal.
///
/// ```
/// use kernels_ref::{grasp::surface_normal_camera, grid::Grid, plane::Intrinsics};
/// // A wall facing the camera at 800 mm, with a hole.
/// let cam = Intrinsics { fx: 500.0, fy: 500.0, cx: 4.0, cy: 4.0 };
/// let mut depth = Grid::new(9, 9, 800.0f32);
/// depth[(4, 4)] = f32::NAN;
/// let n = surface_normal_camera(&depth, &cam, 4, 4, 2).unwrap();
/// assert!(n[0].abs() < 1e-9 && n[1].abs() < 1e-9 && (n[2] + 1.0).abs() < 1e-9);
/// ```
pub fn surface_normal_camera(
    depth_mm: &Grid<f32>,
    cam: &Intrinsics,
    x: usize,
    y: usize,
    radius_px: usize,
) -> Option<[f64; 3]> {
    if x >= depth_mm.width() || y >= depth_mm.height() {
        return None;
    }
    let (x1, y1) =
        ((x + radius_px).min(depth_mm.width() - 1), (y + radius_px).min(depth_mm.height() - 1));
    let points: Vec<[f64; 3]> = (y.saturating_sub(radius_px)..=y1)
        .flat_map(|v| (x.saturating_sub(radius_px)..=x1).map(move |u| (u, v)))
        .filter_map(|(u, v)| camera_point(depth_mm, cam, u, v))
        .collect();
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let mut c = [0.0; 3];
    for q in &points {
        for k in 0..3 {
            c[k] += q[k] / n;
        }
    }
    let mut cov = Mat::<f64>::zeros(3, 3);
    for q in &points {
        for i in 0..3 {
            for j in 0..3 {
                cov[(i, j)] += (q[i] - c[i]) * (q[j] - c[j]);
            }
        }
    }
    let eig = cov.self_adjoint_eigen(faer::Side::Lower).ok()?;
    let s = eig.S().column_vector();
    // Eigenvalues ascending: points within a band a thousandth as thick as it is long
    // (variance ratio 1e-6) are a line, not a plane.
    if s[1].is_nan() || s[1] <= 1e-6 * s[2] {
        return None;
    }
    let u = eig.U();
    let mut normal = [u[(0, 0)], u[(1, 0)], u[(2, 0)]];
    let len = normal.iter().map(|v| v * v).sum::<f64>().sqrt();
    if len.is_nan() || len <= 0.0 {
        return None;
    }
    // Toward the camera (the origin): against the direction from the camera to the patch.
    let facing = normal.iter().zip(&c).map(|(a, b)| a * b).sum::<f64>();
    let sign = if facing > 0.0 { -1.0 } else { 1.0 };
    normal = normal.map(|v| sign * v / len);
    Some(normal)
}
