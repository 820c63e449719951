//! TSD histogram (paper III-C-3): the width and height of wrinkles.
//!
//! For every ridge pixel, its nearest contour pixel gives a width (image-plane distance, px)
//! and a height (ridge height minus contour height, mm). Pairs with both values inside
//! `[min, max]` go into a `bins x bins` histogram, vectorised with width bins as rows and
//! L2-normalised (default 10 x 10 over [5, 50]: 100 dims).

use crate::grid::{Grid, Mask};

/// Parameters of [`tsd_histogram`]: both axes share the range `[min, max]` and `bins`.
///
/// ```
/// let p = kernels_ref::tsd::TsdParams::default();
/// assert_eq!((p.min, p.max, p.bins), (5.0, 50.0, 10));
/// assert!(p.validate().is_ok());
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TsdParams {
    /// Lower bound, inclusive (px for width, mm for height).
    pub min: f64,
    /// Upper bound, inclusive: a value equal to `max` goes in the last bin.
    pub max: f64,
    /// Uniform bins per axis.
    pub bins: usize,
}

impl Default for TsdParams {
    fn default() -> Self {
        TsdParams { min: 5.0, max: 50.0, bins: 10 }
    }
}

impl TsdParams {
    /// Checks: finite `min < max`, `bins >= 1`.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.min.is_finite() && self.max.is_finite() && self.min < self.max) {
            return Err(format!("need finite min < max, got [{}, {}]", self.min, self.max));
        }
        if self.bins == 0 {
            return Err("bins must be >= 1".into());
        }
        Ok(())
    }
}

/// Output of [`tsd_histogram`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tsd {
    /// `bins * bins` values, index `bins * width_bin + height_bin`; unit L2 norm, or all zeros
    /// when no pair was kept.
    pub histogram: Vec<f32>,
    /// Ridge pixels that have a nearest contour pixel.
    pub pairs: usize,
    /// Pairs whose width and height both fell in `[min, max]`.
    pub kept: usize,
}

/// The bin of `value` on one axis, or `None` when it is non-finite or outside `[min, max]`
/// (or `p` is invalid). `value == max` goes in the last bin.
///
/// ```
/// use kernels_ref::tsd::{tsd_bin, TsdParams};
/// let p = TsdParams::default();
/// assert_eq!(tsd_bin(12.0, &p), Some(1));
/// assert_eq!(tsd_bin(50.0, &p), Some(9));
/// assert_eq!(tsd_bin(4.9, &p), None);
/// ```
pub fn tsd_bin(value: f64, p: &TsdParams) -> Option<usize> {
    if p.validate().is_err() || !value.is_finite() || value < p.min || value > p.max {
        return None;
    }
    let t = (value - p.min) / (p.max - p.min);
    // Clamping puts value == max (t = 1) in the last bin instead of one past it.
    Some(((t * p.bins as f64).floor() as usize).min(p.bins - 1))
}

/// The TSD histogram of the ridge pixels.
///
/// `nearest_contour` holds, for each pixel, the linear index `y * w + x` of its nearest
/// contour pixel (`u32::MAX`, or any index outside the image, when there is none); `height` is
/// in mm. Invalid `p` or grids of different shapes give an all-zero histogram (empty if
/// `bins == 0`) with no pairs.
///
/// ```
/// use kernels_ref::{grid::{Grid, Mask}, tsd};
/// let mut ridges = Mask::new(20, 1, false);
/// ridges[(12, 0)] = true;
/// let nearest = Grid::new(20, 1, 0u32); // contour pixel (0, 0)
/// let mut height = Grid::new(20, 1, 0.0f32);
/// height[(12, 0)] = 20.0;
/// let t = tsd::tsd_histogram(&ridges, &nearest, &height, &Default::default());
/// assert_eq!(t.histogram[10 * 1 + 3], 1.0);
/// ```
pub fn tsd_histogram(
    ridges: &Mask,
    nearest_contour: &Grid<u32>,
    height: &Grid<f32>,
    p: &TsdParams,
) -> Tsd {
    let empty = Tsd { histogram: vec![0.0; p.bins * p.bins], ..Default::default() };
    if p.validate().is_err() || !ridges.same_shape(nearest_contour) || !ridges.same_shape(height) {
        return empty;
    }
    let mut counts = vec![0.0f64; p.bins * p.bins];
    let (mut pairs, mut kept) = (0, 0);
    for (r, _) in ridges.data().iter().enumerate().filter(|(_, &is_ridge)| is_ridge) {
        let Some((width, dh)) = ridge_pair(r, nearest_contour, height) else {
            continue;
        };
        pairs += 1;
        if let (Some(wb), Some(hb)) = (tsd_bin(width, p), tsd_bin(dh, p)) {
            counts[p.bins * wb + hb] += 1.0;
            kept += 1;
        }
    }
    Tsd { histogram: l2_normalised(&counts), pairs, kept }
}

/// Width (px) and height difference (mm) between ridge pixel `r` and its nearest contour
/// pixel, or `None` when it has none.
fn ridge_pair(r: usize, nearest_contour: &Grid<u32>, height: &Grid<f32>) -> Option<(f64, f64)> {
    let c = nearest_contour.data()[r] as usize;
    if c >= nearest_contour.len() {
        return None;
    }
    let w = nearest_contour.width();
    let (dx, dy) = ((r % w) as f64 - (c % w) as f64, (r / w) as f64 - (c / w) as f64);
    let dh = height.data()[r] as f64 - height.data()[c] as f64;
    Some((dx.hypot(dy), dh))
}

/// `v / |v|`, or zeros when `|v| == 0` (an empty histogram stays empty).
fn l2_normalised(v: &[f64]) -> Vec<f32> {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if norm > 0.0 {
        v.iter().map(|x| (x / norm) as f32).collect()
    } else {
        vec![0.0; v.len()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1-row scene: contour at x = 0 with height 0; each `(x, h)` is a ridge pixel at x with
    /// height h, so its width is x.
    fn row_scene(ridges: &[(usize, f32)]) -> (Mask, Grid<u32>, Grid<f32>) {
        let w = 64;
        let mut mask = Mask::new(w, 1, false);
        let mut height = Grid::new(w, 1, 0.0f32);
        for &(x, h) in ridges {
            mask[(x, 0)] = true;
            height[(x, 0)] = h;
        }
        (mask, Grid::new(w, 1, 0u32), height)
    }

    fn run(ridges: &[(usize, f32)]) -> Tsd {
        let (m, n, h) = row_scene(ridges);
        tsd_histogram(&m, &n, &h, &TsdParams::default())
    }

    #[test]
    fn single_pair_lands_in_its_bin() {
        let t = run(&[(12, 20.0)]);
        assert_eq!(t.histogram.len(), 100);
        // width bin 1, height bin 3: index 10 * 1 + 3.
        assert_eq!(t.histogram[13], 1.0);
        assert_eq!(t.histogram.iter().filter(|&&v| v != 0.0).count(), 1);
        assert_eq!((t.pairs, t.kept), (1, 1));
    }

    #[test]
    fn width_uses_euclidean_distance_in_2d() {
        // Ridge at (9, 12), contour at (0, 0): width 15 -> bin 2; height 5 -> bin 0.
        let (w, h) = (16, 16);
        let mut ridges = Mask::new(w, h, false);
        ridges[(9, 12)] = true;
        let nearest = Grid::new(w, h, 0u32);
        let mut height = Grid::new(w, h, 10.0f32);
        height[(9, 12)] = 15.0;
        let t = tsd_histogram(&ridges, &nearest, &height, &TsdParams::default());
        assert_eq!(t.histogram[20], 1.0);
    }

    #[test]
    fn out_of_range_values_are_dropped() {
        // Width 4 < 5, width 60 > 50 (image is 64 wide), height 4.9, height 50.5, negative height.
        let t = run(&[(4, 20.0), (60, 20.0), (10, 4.9), (11, 50.5), (13, -20.0)]);
        assert_eq!((t.pairs, t.kept), (5, 0));
        assert!(t.histogram.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn bounds_are_inclusive() {
        let t = run(&[(5, 5.0), (50, 50.0)]);
        assert_eq!(t.kept, 2);
        let v = 1.0 / 2f32.sqrt();
        assert!((t.histogram[0] - v).abs() < 1e-7);
        assert!((t.histogram[99] - v).abs() < 1e-7);
    }

    #[test]
    fn max_goes_in_last_bin() {
        let p = TsdParams::default();
        assert_eq!(tsd_bin(50.0, &p), Some(9));
        assert_eq!(tsd_bin(5.0, &p), Some(0));
        assert_eq!(tsd_bin(9.5, &p), Some(1)); // exactly on a bin edge goes up
        assert_eq!(tsd_bin(50.0001, &p), None);
        assert_eq!(tsd_bin(f64::NAN, &p), None);
        assert_eq!(tsd_bin(f64::INFINITY, &p), None);
    }

    #[test]
    fn histogram_is_l2_normalised() {
        // Three pairs in bin 13, one in bin 0: (3, 1) / sqrt(10).
        let t = run(&[(12, 20.0), (13, 21.0), (11, 19.0), (6, 6.0)]);
        let norm: f32 = t.histogram.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-6);
        assert!((t.histogram[13] - 3.0 / 10f32.sqrt()).abs() < 1e-6);
        assert!((t.histogram[0] - 1.0 / 10f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn empty_histogram_stays_zero() {
        let t = run(&[]);
        assert_eq!(t.histogram, vec![0.0; 100]);
        assert_eq!((t.pairs, t.kept), (0, 0));
    }

    #[test]
    fn ridges_without_contour_are_not_pairs() {
        let (m, mut n, mut h) = row_scene(&[(12, 20.0), (20, 20.0)]);
        n[(20, 0)] = u32::MAX;
        h[(0, 0)] = f32::NAN; // the contour of (12, 0): non-finite height is dropped
        let t = tsd_histogram(&m, &n, &h, &TsdParams::default());
        assert_eq!((t.pairs, t.kept), (1, 0));
        // Out-of-image indices are treated as "none" rather than panicking.
        n[(12, 0)] = 10_000;
        let t = tsd_histogram(&m, &n, &h, &TsdParams::default());
        assert_eq!(t.pairs, 0);
    }

    #[test]
    fn custom_bins() {
        let (m, n, h) = row_scene(&[(12, 20.0)]);
        let p = TsdParams { min: 0.0, max: 40.0, bins: 4 };
        let t = tsd_histogram(&m, &n, &h, &p);
        // width 12 -> bin 1, height 20 -> bin 2.
        assert_eq!(t.histogram.len(), 16);
        assert_eq!(t.histogram[4 + 2], 1.0);
    }

    #[test]
    fn invalid_params_and_shapes() {
        assert!(TsdParams { min: 5.0, max: 5.0, bins: 10 }.validate().is_err());
        assert!(TsdParams { min: f64::NAN, max: 5.0, bins: 10 }.validate().is_err());
        assert!(TsdParams { bins: 0, ..Default::default() }.validate().is_err());
        let bad = TsdParams { bins: 0, ..Default::default() };
        assert_eq!(tsd_bin(10.0, &bad), None);
        let (m, n, h) = row_scene(&[(12, 20.0)]);
        assert!(tsd_histogram(&m, &n, &h, &bad).histogram.is_empty());
        let other = Grid::new(3, 3, 0.0f32);
        let t = tsd_histogram(&m, &n, &other, &TsdParams::default());
        assert_eq!((t.histogram, t.pairs), (vec![0.0; 100], 0));
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn bins_are_in_range_and_monotone(a in -10.0f64..60.0, b in -10.0f64..60.0) {
                let p = TsdParams::default();
                let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
                if let (Some(x), Some(y)) = (tsd_bin(lo, &p), tsd_bin(hi, &p)) {
                    prop_assert!(x <= y && y < p.bins);
                }
                prop_assert_eq!(tsd_bin(a, &p).is_some(), (5.0..=50.0).contains(&a));
            }
        }
    }
}
