//! Wrinkle contours: zero-crossings of the Laplacian `z_xx + z_yy` of the fitted surface, the
//! lines where a wrinkle's flank turns from convex to concave (its inflection lines).
//!
//! A pixel is on a contour when the Laplacian changes sign between it and its right or lower
//! neighbour and it is the one of the pair closer to zero, so each crossing marks one pixel.
//! On a flat patch the Laplacian is noise around zero; a crossing counts only when the
//! Laplacian changes by more than `min_contrast` (1/mm) across the pair. The result is
//! limited to the garment and thinned with Guo-Hall.

use crate::grid::{Grid, Mask};
use crate::thinning::thin;
use rayon::prelude::*;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContourParams {
    /// Smallest change of the Laplacian across a zero-crossing (1/mm).
    pub min_contrast: f64,
}

impl Default for ContourParams {
    fn default() -> Self {
        ContourParams { min_contrast: 2e-3 }
    }
}

impl ContourParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.min_contrast.is_finite() && self.min_contrast >= 0.0) {
            return Err("contours.min_contrast must be a number >= 0".into());
        }
        Ok(())
    }
}

/// The Laplacian map `zxx + zyy`.
pub fn laplacian(zxx: &Grid<f32>, zyy: &Grid<f32>) -> Grid<f32> {
    zxx.zip_map(zyy, |&a, &b| a + b)
}

/// Unthinned zero-crossings of `lap` with at least `min_contrast` across the pair.
///
/// ```
/// use kernels_ref::{contours::zero_crossings, grid::Grid};
/// let lap = Grid::from_vec(4, 1, vec![-0.3f32, -0.1, 0.2, 0.4]);
/// assert_eq!(zero_crossings(&lap, 0.01).data(), &[false, true, false, false]);
/// ```
pub fn zero_crossings(lap: &Grid<f32>, min_contrast: f64) -> Mask {
    // Written per pixel (is it the marked one of a crossing pair with any 4-neighbour?) so
    // rows are independent: the pair (a, b), b right of or below a, marks a if |a| <= |b|.
    let crossing = |a: f32, b: f32| {
        ((a < 0.0 && b >= 0.0) || (a >= 0.0 && b < 0.0)) && ((a - b).abs() as f64) > min_contrast
    };
    let (w, h) = (lap.width(), lap.height());
    let mut out = Mask::new(w, h, false);
    out.data_mut().par_chunks_mut(w.max(1)).enumerate().for_each(|(y, marks)| {
        // The row, and the rows above and below where they exist.
        let row = lap.row(y);
        let up = y.checked_sub(1).map(|u| lap.row(u));
        let down = (y + 1 < h).then(|| lap.row(y + 1));
        for (x, mark) in marks.iter_mut().enumerate() {
            let a = row[x];
            let after = [row.get(x + 1), down.map(|d| &d[x])];
            let before = [x.checked_sub(1).map(|l| &row[l]), up.map(|u| &u[x])];
            *mark = after.into_iter().flatten().any(|&b| crossing(a, b) && a.abs() <= b.abs())
                || before.into_iter().flatten().any(|&b| crossing(b, a) && a.abs() < b.abs());
        }
    });
    out
}

/// The thinned contour map inside `garment`.
pub fn contours(lap: &Grid<f32>, garment: &Mask, p: &ContourParams) -> Mask {
    let z = zero_crossings(lap, p.min_contrast);
    let inside = z.zip_map(garment, |&c, &g| c && g);
    thin(&inside)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bspline_surface::{BSplineSurface, SurfaceParams};
    use crate::test_support::sine_wrinkles;

    #[test]
    fn sine_wrinkle_contours_lie_on_the_inflection_lines() {
        let (w, h, a, l) = (240usize, 40usize, 10.0f64, 80.0f64);
        let height = sine_wrinkles(w, h, a, l);
        let fit = BSplineSurface::fit_weighted(
            &height,
            &Mask::new(w, h, true),
            &SurfaceParams::default(),
        )
        .unwrap();
        let m = fit.maps(1.0);
        let c =
            contours(&laplacian(&m.zxx, &m.zyy), &Mask::new(w, h, true), &ContourParams::default());
        assert!(c.count() > 0);
        for y in 0..h {
            for x in 0..w {
                if c[(x, y)] {
                    let phase = (x as f64).rem_euclid(l / 2.0);
                    let off = phase.min(l / 2.0 - phase);
                    assert!(off <= 1.0, "contour pixel ({x}, {y}) is {off} px off an inflection");
                }
            }
        }
        for line in [40usize, 80, 120, 160, 200] {
            assert!((line - 1..=line + 1).any(|x| c[(x, h / 2)]), "inflection {line}");
        }
    }

    #[test]
    fn flat_noise_below_contrast_gives_no_contour() {
        let lap = Grid::from_fn(20, 20, |x, y| if (x + y) % 2 == 0 { 1e-4f32 } else { -1e-4 });
        assert_eq!(zero_crossings(&lap, 1e-3).count(), 0);
        assert!(zero_crossings(&lap, 0.0).count() > 0);
    }
}
