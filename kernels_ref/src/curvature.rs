//! Principal curvatures of a Monge patch `z = f(x, y)` from its first and second derivatives.

use crate::bspline_surface::SurfaceMaps;
use crate::grid::{Grid, Mask};
use rayon::prelude::*;

/// Principal curvatures `(k1, k2)`, `k1 >= k2`, of the graph of `z` with its normal pointing
/// up (toward +z, i.e. away from the table): a bump has both negative, a pit both positive.
/// Units: 1 / (the unit of the derivatives' lengths), mm^-1 for [`SurfaceMaps`].
///
/// ```
/// use kernels_ref::curvature::principal_curvatures;
/// // The apex of a paraboloid cap z = -(x^2 + y^2) / (2 R), R = 50: both curvatures -1/R.
/// let (k1, k2) = principal_curvatures(0.0, 0.0, -0.02, 0.0, -0.02);
/// assert!((k1 + 0.02).abs() < 1e-12 && (k2 + 0.02).abs() < 1e-12);
/// ```
pub fn principal_curvatures(zx: f64, zy: f64, zxx: f64, zxy: f64, zyy: f64) -> (f64, f64) {
    let g = 1.0 + zx * zx + zy * zy;
    let w = g.sqrt();
    // First (E, F, G) and second (L, M, N) fundamental forms.
    let (e, f, gg) = (1.0 + zx * zx, zx * zy, 1.0 + zy * zy);
    let (l, m, n) = (zxx / w, zxy / w, zyy / w);
    let det = e * gg - f * f; // = g
    let mean = (e * n - 2.0 * f * m + gg * l) / (2.0 * det);
    let gauss = (l * n - m * m) / det;
    let disc = (mean * mean - gauss).max(0.0).sqrt();
    (mean + disc, mean - disc)
}

/// The two principal curvature maps (`k1 >= k2`) inside `region`, NaN outside (the stages
/// after this one look at the garment only, and the square roots are the costly part).
pub fn curvature_maps(s: &SurfaceMaps, region: &Mask) -> (Grid<f32>, Grid<f32>) {
    let (w, h) = (s.z.width(), s.z.height());
    let (mut k1, mut k2) = (vec![0.0f32; w * h], vec![0.0f32; w * h]);
    if w == 0 {
        return (Grid::from_vec(w, h, k1), Grid::from_vec(w, h, k2));
    }
    // Row by row on slices, every pixel computed and the region applied as a select, so the
    // loop has no branch and vectorises; the values are those of `principal_curvatures`.
    k1.par_chunks_mut(w)
        .zip(k2.par_chunks_mut(w))
        .zip(region.data().par_chunks(w))
        .zip(rows(&s.zx, w).zip(rows(&s.zy, w)))
        .zip(rows(&s.zxx, w).zip(rows(&s.zxy, w)).zip(rows(&s.zyy, w)))
        .for_each(|((((k1, k2), inside), (zx, zy)), ((zxx, zxy), zyy))| {
            for x in 0..w {
                let d = |r: &[f32]| r[x] as f64;
                let (a, b) = principal_curvatures(d(zx), d(zy), d(zxx), d(zxy), d(zyy));
                let keep = inside[x];
                k1[x] = if keep { a as f32 } else { f32::NAN };
                k2[x] = if keep { b as f32 } else { f32::NAN };
            }
        });
    (Grid::from_vec(w, h, k1), Grid::from_vec(w, h, k2))
}

/// The rows of a map, in parallel.
fn rows(g: &Grid<f32>, w: usize) -> rayon::slice::Chunks<'_, f32> {
    g.data().par_chunks(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_cap_off_axis_has_equal_curvatures() {
        // z = sqrt(R^2 - x^2 - y^2) at (x, y) = (10, -7), R = 40.
        let (r, x, y) = (40.0f64, 10.0f64, -7.0f64);
        let z = (r * r - x * x - y * y).sqrt();
        let (zx, zy) = (-x / z, -y / z);
        let z3 = z * z * z;
        let zxx = -(r * r - y * y) / z3;
        let zyy = -(r * r - x * x) / z3;
        let zxy = -x * y / z3;
        let (k1, k2) = principal_curvatures(zx, zy, zxx, zxy, zyy);
        assert!((k1 + 1.0 / r).abs() < 1e-12, "{k1}");
        assert!((k2 + 1.0 / r).abs() < 1e-12, "{k2}");
    }

    #[test]
    fn cylinder_has_one_zero_curvature() {
        // z = sqrt(R^2 - x^2): curvature -1/R across, 0 along y.
        let (r, x) = (25.0f64, 6.0f64);
        let z = (r * r - x * x).sqrt();
        let (k1, k2) = principal_curvatures(-x / z, 0.0, -r * r / (z * z * z), 0.0, 0.0);
        assert!(k1.abs() < 1e-12 && (k2 + 1.0 / r).abs() < 1e-12);
    }

    #[test]
    fn saddle_has_opposite_curvatures() {
        let (k1, k2) = principal_curvatures(0.0, 0.0, 0.1, 0.0, -0.1);
        assert!((k1 - 0.1).abs() < 1e-12 && (k2 + 0.1).abs() < 1e-12);
        let (k1, k2) = principal_curvatures(0.0, 0.0, 0.0, 0.1, 0.0);
        assert!((k1 - 0.1).abs() < 1e-12 && (k2 + 0.1).abs() < 1e-12);
    }
}
