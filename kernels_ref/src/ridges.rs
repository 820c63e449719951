//! Ridges: crests of the wrinkles, from multi-scale thresholds of the ridge curvature.
//!
//! The ridge strength is `-k2`, the largest curvature of the negated surface (a crest bends
//! down across itself). Level `l` measures it on the B-spline fit with control spacing
//! `spacing * scale_factor^l` — the same smoothing as fitting an image downscaled by
//! `scale_factor^l`, without resampling — and keeps pixels above `thresholds[l]`. The levels
//! are OR-ed, kept where the (majority-filtered) shape-index class is one of `classes` (ridge,
//! dome) and inside the garment, then thinned to one pixel with Guo-Hall.
//!
//! Thresholds are in 1/mm. The authors' 0.05 / 0.1 / 0.15 are per-level values in mm/px² on
//! images each 1.5x smaller; with about 1 mm per pixel at level 0 they are 0.05, 0.1/1.5^2 and
//! 0.15/1.5^4 per mm: 0.05, 0.044, 0.030. Our spline is smoother than their 7-tap Gaussian
//! derivative, so the defaults are a little lower (see `RidgeParams::default`).

use crate::bspline_surface::{BSplineSurface, SurfaceParams};
use crate::curvature::principal_curvatures;
use crate::grid::{Grid, Mask};
use crate::thinning::thin;
use rayon::prelude::*;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RidgeParams {
    /// Ridge strength (-k2, 1/mm) a pixel must exceed at each level; one entry per level.
    pub thresholds: Vec<f64>,
    /// Spacing growth from one level to the next.
    pub scale_factor: f64,
    /// Shape-index classes a ridge pixel may have (7 ridge, 8 dome).
    pub classes: Vec<u8>,
}

impl Default for RidgeParams {
    fn default() -> Self {
        RidgeParams { thresholds: vec![0.03, 0.025, 0.02], scale_factor: 1.5, classes: vec![7, 8] }
    }
}

impl RidgeParams {
    pub fn validate(&self) -> Result<(), String> {
        if self.thresholds.is_empty() || self.thresholds.len() > 6 {
            return Err("ridges.thresholds needs 1 to 6 levels".into());
        }
        if self.thresholds.iter().any(|t| !(t.is_finite() && *t >= 0.0)) {
            return Err("ridges.thresholds must be numbers >= 0".into());
        }
        if !(self.scale_factor.is_finite() && self.scale_factor >= 1.0) {
            return Err("ridges.scale_factor must be >= 1".into());
        }
        if self.classes.iter().any(|c| !(1..=9).contains(c)) {
            return Err("ridges.classes must be shape-index classes 1..9".into());
        }
        Ok(())
    }
}

/// Whether the ridge strength `-k2` exceeds `threshold` (NaN, where k2 was not evaluated, does
/// not).
///
/// ```
/// use kernels_ref::ridges::is_strong_ridge;
/// assert!(is_strong_ridge(-0.1, 0.05));
/// assert!(!is_strong_ridge(-0.01, 0.05) && !is_strong_ridge(0.2, 0.05));
/// assert!(!is_strong_ridge(f32::NAN, 0.05));
/// ```
pub fn is_strong_ridge(k2: f32, threshold: f64) -> bool {
    (-k2 as f64) > threshold
}

/// The minimum principal curvature `k2` at each coarser level `1..levels` (level 0 is the
/// caller's own surface), from fits of `height` with growing control spacing; evaluated in
/// `region` only (NaN elsewhere).
pub fn coarse_level_k2(
    height: &Grid<f32>,
    has_data: &Mask,
    region: &Mask,
    surface: &SurfaceParams,
    p: &RidgeParams,
    pixel_mm: f64,
) -> Vec<Grid<f32>> {
    (1..p.thresholds.len())
        .filter_map(|l| {
            let spacing = surface.control_spacing_px * p.scale_factor.powi(l as i32);
            let params = SurfaceParams { control_spacing_px: spacing, ..surface.clone() };
            // A level too coarse for the image contributes nothing rather than failing.
            let fit = BSplineSurface::fit_weighted(height, has_data, &params)?;
            let k2 = fit.map_derivatives(pixel_mm, region, |d| {
                principal_curvatures(d[1], d[2], d[3], d[4], d[5]).1 as f32
            });
            Some(k2.zip_map(region, |&k, &inside| if inside { k } else { f32::NAN }))
        })
        .collect()
}

/// Pixels that may become ridge pixels: in the garment, with an allowed (filtered)
/// shape-index class. The coarse levels need their curvature there only.
pub fn ridge_candidates(classes: &Grid<u8>, garment: &Mask, p: &RidgeParams) -> Mask {
    garment.zip_map(classes, |&g, c| g && p.classes.contains(c))
}

/// The thinned ridge map: `k2_levels[l]` thresholded at `thresholds[l]`, OR-ed, kept on the
/// `candidates` of [`ridge_candidates`], thinned.
pub fn ridges(k2_levels: &[Grid<f32>], candidates: &Mask, p: &RidgeParams) -> Mask {
    let mut kept = candidates.clone();
    kept.data_mut().par_iter_mut().enumerate().for_each(|(i, keep)| {
        if *keep {
            *keep = k2_levels
                .iter()
                .zip(&p.thresholds)
                .any(|(k2, &t)| is_strong_ridge(k2.data()[i], t));
        }
    });
    thin(&kept)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curvature::curvature_maps;
    use crate::shape_index::{shape_class, shape_index};
    use crate::test_support::sine_wrinkles;

    #[test]
    fn sine_wrinkles_give_ridges_on_the_crests() {
        // h = A sin(2 pi x / L), 1 px = 1 mm: crests at x = L/4 + kL.
        let (w, h, a, l) = (240usize, 80usize, 10.0f64, 80.0f64);
        let height = sine_wrinkles(w, h, a, l);
        let has = Mask::new(w, h, true);
        // Control spacing 8 px: the coarsest level (18 px) still resolves an 80 px wavelength;
        // at 36 px (the default 16 px base) it would not, and its crests would shift.
        let sp = SurfaceParams { control_spacing_px: 8.0, ..SurfaceParams::default() };
        let rp = RidgeParams::default();
        let fit = BSplineSurface::fit_weighted(&height, &has, &sp).unwrap();
        let (k1, k2) = curvature_maps(&fit.maps(1.0), &has);
        let classes = Grid::from_fn(w, h, |x, y| {
            shape_class(shape_index(k1[(x, y)] as f64, k2[(x, y)] as f64))
        });
        let candidates = ridge_candidates(&classes, &has, &rp);
        let mut levels = vec![k2];
        levels.extend(coarse_level_k2(&height, &has, &candidates, &sp, &rp, 1.0));
        assert_eq!(levels.len(), 3);
        let r = ridges(&levels, &candidates, &rp);
        assert!(r.count() > 0);
        // Away from the band ends (see below), every ridge pixel sits on a crest.
        for y in 20..h - 20 {
            for x in 0..w {
                if r[(x, y)] {
                    let phase = (x as f64 - l / 4.0).rem_euclid(l);
                    let off = phase.min(l - phase);
                    assert!(off <= 1.0, "ridge pixel ({x}, {y}) is {off} px off a crest");
                }
            }
        }
        // Every crest is found on every row away from the band ends, which thinning shortens
        // by about half the band's width.
        for crest in [20usize, 100, 180] {
            for y in 20..h - 20 {
                assert!((crest - 1..=crest + 1).any(|x| r[(x, y)]), "crest {crest} row {y}");
            }
        }
    }
}
