//! Table plane: a robust plane fit to the table's 3-D points and the height map above it.
//!
//! Pixels are back-projected with pinhole intrinsics, so a tilted table is an exact plane even
//! though its depth is not linear in the pixel coordinates. The fit is RANSAC (seeded) on a
//! subsample of the candidate pixels, then total-least-squares refits on the inliers of all
//! candidate pixels; the inlier set is recomputed after each refit.

use crate::grid::{Grid, Mask};
use crate::rng::SplitMix64;
use crate::symmetric::mirror_lower;
use faer::Mat;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Sample points a RANSAC hypothesis is scored on between checks of whether it can still win.
const SCORE_BLOCK: usize = 1024;

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// A camera with a 58 degree horizontal field of view (ASUS Xtion, Kinect v1 class) and the
    /// principal point at the image centre: used when the caller knows nothing better.
    pub fn default_for(width: usize, height: usize) -> Self {
        let f = width as f64 / (2.0 * (29.0f64).to_radians().tan());
        Intrinsics { fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 }
    }

    /// Camera-frame point (mm) of pixel `(u, v)` at depth `z` mm.
    pub fn backproject(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        [(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z]
    }
}

/// The plane `normal . p = offset`, `normal` a unit vector pointing toward the camera
/// (negative z), so that `normal . p - offset` is the height above the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub normal: [f64; 3],
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p` from the plane, positive toward the camera.
    ///
    /// ```
    /// use kernels_ref::plane::Plane;
    /// let table = Plane { normal: [0.0, 0.0, -1.0], offset: -1000.0 };
    /// assert_eq!(table.height_of([5.0, 5.0, 990.0]), 10.0);
    /// ```
    pub fn height_of(&self, p: [f64; 3]) -> f64 {
        dot(self.normal, p) - self.offset
    }

    /// The plane through three points, oriented toward the camera; `None` if they are collinear.
    pub fn through(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<Plane> {
        let n = cross(sub(b, a), sub(c, a));
        let len = dot(n, n).sqrt();
        if len < 1e-9 {
            return None;
        }
        Some(Plane::oriented([n[0] / len, n[1] / len, n[2] / len], a))
    }

    fn oriented(n: [f64; 3], point: [f64; 3]) -> Plane {
        let n = if n[2] > 0.0 { [-n[0], -n[1], -n[2]] } else { n };
        Plane { normal: n, offset: dot(n, point) }
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlaneParams {
    /// RANSAC hypotheses.
    pub ransac_iterations: usize,
    /// A point is an inlier when its distance to the plane is below this (mm).
    pub inlier_threshold_mm: f64,
    /// Candidate pixels RANSAC scores each hypothesis on (an evenly strided subsample).
    pub max_samples: usize,
    /// Candidate pixels the refits and the RMS use (an evenly strided subsample): a plane has
    /// three unknowns, so 200 000 points pin it far below the sensor's noise.
    pub max_fit_points: usize,
    /// Total-least-squares refits on the inliers after RANSAC.
    pub refinements: usize,
    pub seed: u64,
}

impl Default for PlaneParams {
    fn default() -> Self {
        PlaneParams {
            ransac_iterations: 256,
            inlier_threshold_mm: 5.0,
            max_samples: 20_000,
            max_fit_points: 200_000,
            refinements: 3,
            seed: 0,
        }
    }
}

impl PlaneParams {
    pub fn validate(&self) -> Result<(), String> {
        if self.ransac_iterations == 0 {
            return Err("plane.ransac_iterations must be at least 1".into());
        }
        if !(self.inlier_threshold_mm.is_finite() && self.inlier_threshold_mm > 0.0) {
            return Err("plane.inlier_threshold_mm must be a positive number".into());
        }
        if self.max_samples < 3 || self.max_fit_points < 3 {
            return Err("plane.max_samples and plane.max_fit_points must be at least 3".into());
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFit {
    pub plane: Plane,
    /// Root mean square distance of the inliers from the plane (mm).
    pub rms_mm: f64,
    pub inliers: usize,
}

/// Fits the table plane to the candidate pixels (finite depth and `candidates` true).
/// `None` when fewer than three candidates exist or they are all collinear.
pub fn fit_table_plane(
    depth: &Grid<f32>,
    candidates: &Mask,
    cam: &Intrinsics,
    p: &PlaneParams,
) -> Option<PlaneFit> {
    let points = candidate_points(depth, candidates, cam, p.max_fit_points);
    if points.len() < 3 {
        return None;
    }
    let stride = points.len().div_ceil(p.max_samples).max(1);
    let sample: Vec<[f64; 3]> = points.iter().step_by(stride).copied().collect();
    // Hypotheses are drawn in order from the seed, then scored in parallel; the best is the
    // first with the highest score, so the result does not depend on scheduling.
    let mut rng = SplitMix64::new(p.seed);
    let hypotheses: Vec<Plane> = (0..p.ransac_iterations)
        .filter_map(|_| {
            let tri = [0; 3].map(|_| sample[rng.below(sample.len())]);
            Plane::through(tri[0], tri[1], tri[2])
        })
        .collect();
    // Scored on coordinate columns: the same sums as `height_of`, in a loop that vectorises.
    let column = |k: usize| -> Vec<f64> { sample.iter().map(|q| q[k]).collect() };
    let columns = [column(0), column(1), column(2)];
    let mut plane = hypotheses[best_hypothesis(&hypotheses, &columns, p.inlier_threshold_mm)?];
    for _ in 0..p.refinements {
        let current = plane;
        match total_least_squares(&points, |q| current.height_of(q).abs() < p.inlier_threshold_mm) {
            Some(refit) => plane = refit,
            None => break,
        }
    }
    // Summed in order: a parallel float reduction would vary with scheduling.
    let inlier_d = points.iter().map(|&q| plane.height_of(q));
    let (n, sq) = inlier_d
        .filter(|d| d.abs() < p.inlier_threshold_mm)
        .fold((0, 0.0), |(n, sq), d| (n + 1, sq + d * d));
    let rms_mm = if n > 0 { (sq / n as f64).sqrt() } else { f64::NAN };
    Some(PlaneFit { plane, rms_mm, inliers: n })
}

/// The index of the first hypothesis with the most sample points (`columns`: their x, y and z)
/// within `threshold` of it; `None` without hypotheses.
///
/// A hypothesis is dropped once even all its remaining points could not lift it to the best
/// complete score seen so far. That never drops one with the highest score (its bound stays at
/// or above every complete score), so the pick is the one the full scores give, whichever
/// hypotheses the threads happened to drop.
fn best_hypothesis(hypotheses: &[Plane], columns: &[Vec<f64>; 3], threshold: f64) -> Option<usize> {
    let [xs, ys, zs] = columns;
    let n = xs.len();
    let best_seen = AtomicUsize::new(0);
    let scores: Vec<usize> = hypotheses
        .par_iter()
        .map(|h| {
            let ([a, b, c], d) = (h.normal, h.offset);
            let mut near = 0usize;
            for start in (0..n).step_by(SCORE_BLOCK) {
                if near + (n - start) < best_seen.load(Ordering::Relaxed) {
                    return 0;
                }
                let end = (start + SCORE_BLOCK).min(n);
                let (xs, ys, zs) = (&xs[start..end], &ys[start..end], &zs[start..end]);
                for i in 0..xs.len() {
                    near += ((a * xs[i] + b * ys[i] + c * zs[i] - d).abs() < threshold) as usize;
                }
            }
            best_seen.fetch_max(near, Ordering::Relaxed);
            near
        })
        .collect();
    (0..hypotheses.len()).max_by_key(|&i| (scores[i], std::cmp::Reverse(i)))
}

/// Height (mm) above `plane` of every pixel; NaN where the depth is not finite.
pub fn height_above_plane(depth: &Grid<f32>, plane: &Plane, cam: &Intrinsics) -> Grid<f32> {
    let w = depth.width();
    let mut out = Grid::new(w, depth.height(), f32::NAN);
    let n = plane.normal;
    // height = z * (n . ray) - offset with ray = ((x - cx) / fx, (y - cy) / fy, 1): the x part
    // of n . ray is the same on every row.
    let along_x: Vec<f64> = (0..w).map(|x| n[0] * (x as f64 - cam.cx) / cam.fx).collect();
    out.data_mut().par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
        let along_y = n[1] * (y as f64 - cam.cy) / cam.fy + n[2];
        for ((h, &z), ax) in row.iter_mut().zip(depth.row(y)).zip(&along_x) {
            if z.is_finite() {
                *h = (z as f64 * (ax + along_y) - plane.offset) as f32;
            }
        }
    });
    out
}

/// Back-projected candidate pixels, every `k`-th in raster order so that at most `max` remain.
fn candidate_points(
    depth: &Grid<f32>,
    candidates: &Mask,
    cam: &Intrinsics,
    max: usize,
) -> Vec<[f64; 3]> {
    let h = depth.height();
    // The columns of row `y` that are candidates with finite depth, on the row slices.
    let usable = |y: usize| {
        let pairs = candidates.row(y).iter().zip(depth.row(y)).enumerate();
        pairs.filter(|(_, (&c, z))| c && z.is_finite()).map(|(x, _)| x)
    };
    let per_row: Vec<usize> = (0..h).into_par_iter().map(|y| usable(y).count()).collect();
    let count: usize = per_row.iter().sum();
    let stride = count.div_ceil(max.max(1)).max(1);
    // Raster index of each row's first candidate, so rows pick their k-th points in parallel.
    let first: Vec<usize> = per_row
        .iter()
        .scan(0, |acc, &c| {
            let start = *acc;
            *acc += c;
            Some(start)
        })
        .collect();
    let rows: Vec<Vec<[f64; 3]>> = (0..h)
        .into_par_iter()
        .map(|y| {
            // Candidates until the next one whose raster index is a multiple of `stride`
            // (a countdown rather than a division per pixel).
            let mut until_pick = (stride - first[y] % stride) % stride;
            let mut picked = Vec::with_capacity(per_row[y].div_ceil(stride));
            for x in usable(y) {
                if until_pick == 0 {
                    picked.push(cam.backproject(x as f64, y as f64, depth[(x, y)] as f64));
                    until_pick = stride;
                }
                until_pick -= 1;
            }
            picked
        })
        .collect();
    rows.concat()
}

/// The plane minimising the sum of squared perpendicular distances to the `points` that
/// `inlier` keeps: through their centroid, normal along the covariance's smallest eigenvector.
/// The inlier test runs once per point, in parallel; the sums then run in order over the
/// flags (the refits see up to 200 000 points).
fn total_least_squares(
    points: &[[f64; 3]],
    inlier: impl Fn([f64; 3]) -> bool + Sync,
) -> Option<Plane> {
    let flags: Vec<bool> = points.par_iter().map(|&q| inlier(q)).collect();
    let kept = || points.iter().zip(&flags).filter(|(_, &f)| f).map(|(&q, _)| q);
    let count = kept().count();
    if count < 3 {
        return None;
    }
    let n = count as f64;
    let mut c = [0.0; 3];
    for q in kept() {
        for k in 0..3 {
            c[k] += q[k] / n;
        }
    }
    // The lower triangle, mirrored: (j, i) would sum the same products in the same order.
    let mut sums = [[0.0; 3]; 3];
    for q in kept() {
        let d = sub(q, c);
        for i in 0..3 {
            for j in 0..=i {
                sums[i][j] += d[i] * d[j];
            }
        }
    }
    mirror_lower(&mut sums);
    let cov = Mat::<f64>::from_fn(3, 3, |i, j| sums[i][j]);
    let eig = cov.self_adjoint_eigen(faer::Side::Lower).ok()?;
    let u = eig.U();
    let normal = [u[(0, 0)], u[(1, 0)], u[(2, 0)]];
    let len = dot(normal, normal).sqrt();
    if len.is_nan() || len <= 0.0 {
        return None;
    }
    Some(Plane::oriented(normal.map(|v| v / len), c))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Depth of a tilted table plane seen through `cam`, with a box-shaped bump of `bump` mm.
    fn tilted_scene(cam: &Intrinsics, w: usize, h: usize, bump: f64) -> (Grid<f32>, Plane) {
        let n = {
            let v = [0.2, -0.3, -1.0];
            let l = dot(v, v).sqrt();
            v.map(|c| c / l)
        };
        let plane = Plane { normal: n, offset: dot(n, [0.0, 0.0, 1000.0]) };
        let depth = Grid::from_fn(w, h, |x, y| {
            // Ray r(t) = t * (x', y', 1); intersect n . r = offset + height.
            let ray = [(x as f64 - cam.cx) / cam.fx, (y as f64 - cam.cy) / cam.fy, 1.0];
            let lift = if x > w / 3 && x < w / 2 && y > h / 3 && y < h / 2 { bump } else { 0.0 };
            ((plane.offset + lift) / dot(n, ray)) as f32
        });
        (depth, plane)
    }

    #[test]
    fn recovers_a_tilted_plane_under_perspective_and_ignores_a_bump() {
        let cam = Intrinsics::default_for(160, 120);
        let (depth, truth) = tilted_scene(&cam, 160, 120, 40.0);
        let all = Mask::new(160, 120, true);
        let fit = fit_table_plane(&depth, &all, &cam, &PlaneParams::default()).unwrap();
        for k in 0..3 {
            assert!((fit.plane.normal[k] - truth.normal[k]).abs() < 1e-6);
        }
        assert!((fit.plane.offset - truth.offset).abs() < 1e-3);
        assert!(fit.rms_mm < 1e-3);
        let heights = height_above_plane(&depth, &fit.plane, &cam);
        assert!((heights[(60, 50)] - 40.0).abs() < 1e-2, "{}", heights[(60, 50)]);
        assert!(heights[(5, 5)].abs() < 1e-2);
    }

    #[test]
    fn invalid_depth_gives_nan_height_and_is_not_fitted() {
        let cam = Intrinsics::default_for(40, 30);
        let mut depth = Grid::new(40, 30, 800.0f32);
        depth[(3, 3)] = f32::NAN;
        let fit = fit_table_plane(&depth, &Mask::new(40, 30, true), &cam, &PlaneParams::default())
            .unwrap();
        assert_eq!(fit.inliers, 40 * 30 - 1);
        let heights = height_above_plane(&depth, &fit.plane, &cam);
        assert!(heights[(3, 3)].is_nan());
        assert!(heights[(4, 4)].abs() < 1e-3);
    }

    #[test]
    fn too_few_points_give_none() {
        let cam = Intrinsics::default_for(4, 4);
        let depth = Grid::new(4, 4, f32::NAN);
        assert!(fit_table_plane(&depth, &Mask::new(4, 4, true), &cam, &PlaneParams::default())
            .is_none());
    }

    /// Every hypothesis scored on every point, as before 2026-12-25.
    fn best_hypothesis_reference(
        hypotheses: &[Plane],
        columns: &[Vec<f64>; 3],
        t: f64,
    ) -> Option<usize> {
        let score = |h: &Plane| {
            let n = columns[0].len();
            (0..n)
                .filter(|&i| (h.height_of([columns[0][i], columns[1][i], columns[2][i]])).abs() < t)
                .count()
        };
        (0..hypotheses.len()).max_by_key(|&i| (score(&hypotheses[i]), std::cmp::Reverse(i)))
    }

    #[test]
    fn dropping_hopeless_hypotheses_picks_what_the_full_scores_pick() {
        // Points on two planes (a table and a raised shelf) plus noise, and hypotheses
        // through random triples: many tie, many are hopeless.
        for seed in 0..40u64 {
            let mut rng = SplitMix64::new(seed);
            let n = 500 + rng.below(5000);
            let points: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    let (x, y) = (rng.next_f64() * 400.0, rng.next_f64() * 300.0);
                    let z = match rng.below(3) {
                        0 => 800.0 + rng.next_f64(),
                        1 => 750.0 + 0.1 * x,
                        _ => 600.0 + rng.next_f64() * 200.0,
                    };
                    [x, y, z]
                })
                .collect();
            let hypotheses: Vec<Plane> = (0..64)
                .filter_map(|_| {
                    let t = [0; 3].map(|_| points[rng.below(n)]);
                    Plane::through(t[0], t[1], t[2])
                })
                .collect();
            let columns = [0, 1, 2].map(|k| points.iter().map(|q| q[k]).collect::<Vec<_>>());
            let threshold = [0.5, 2.0, 10.0][seed as usize % 3];
            assert_eq!(
                best_hypothesis(&hypotheses, &columns, threshold),
                best_hypothesis_reference(&hypotheses, &columns, threshold),
                "seed {seed}"
            );
        }
    }

    #[test]
    fn the_fit_is_deterministic_for_a_seed() {
        let cam = Intrinsics::default_for(80, 60);
        let (mut depth, _) = tilted_scene(&cam, 80, 60, 30.0);
        let mut rng = SplitMix64::new(1);
        for v in depth.data_mut() {
            *v += (rng.next_f64() as f32 - 0.5) * 4.0;
        }
        let all = Mask::new(80, 60, true);
        let a = fit_table_plane(&depth, &all, &cam, &PlaneParams::default()).unwrap();
        let b = fit_table_plane(&depth, &all, &cam, &PlaneParams::default()).unwrap();
        assert_eq!(a, b);
    }
}
