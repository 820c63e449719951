//! The fit window: the garment's bounding box plus a margin, where every stage after the
//! height map runs on both backends, and the checks a frame passes first.

use super::{Maps, MIN_SIDE};
use crate::error::{Error, Result};
use crate::params::CheckedParams;
use kernels_ref::bspline_surface::SurfaceMaps;
use kernels_ref::grid::{Grid, Mask};

/// Refuses frames smaller than [`MIN_SIDE`] and masks of another size.
pub(crate) fn check_frame(depth: &Grid<f32>, labels: Option<&Grid<u8>>) -> Result<()> {
    let (w, h) = (depth.width(), depth.height());
    if w < MIN_SIDE || h < MIN_SIDE {
        return Err(Error::input(format!(
            "frame is {w}x{h}, smaller than the {MIN_SIDE}x{MIN_SIDE} the pipeline needs"
        )));
    }
    if let Some(l) = labels {
        if !l.same_shape(depth) {
            return Err(Error::input(format!(
                "mask is {}x{} but depth is {w}x{h}",
                l.width(),
                l.height()
            )));
        }
    }
    Ok(())
}

/// The maps of `--maps` in the fit window, as both backends compute them.
pub(crate) struct WindowMaps<'a> {
    pub surface: &'a SurfaceMaps,
    pub shape_index: &'a Grid<f32>,
    pub classes: &'a Grid<u8>,
    pub ridges: &'a Mask,
    pub contours: &'a Mask,
}

impl WindowMaps<'_> {
    /// The frame-sized [`Maps`] of a window at `(x0, y0)` in a `w x h` frame: NaN, class 0
    /// and unset outside the window.
    pub(crate) fn uncropped(&self, x0: usize, y0: usize, w: usize, h: usize) -> Maps {
        let full = |g: &Grid<f32>| g.uncrop(x0, y0, w, h, f32::NAN);
        let mask = |g: &Mask| g.uncrop(x0, y0, w, h, false);
        let s = self.surface;
        Maps {
            surface: SurfaceMaps {
                z: full(&s.z),
                zx: full(&s.zx),
                zy: full(&s.zy),
                zxx: full(&s.zxx),
                zxy: full(&s.zxy),
                zyy: full(&s.zyy),
            },
            shape_index: full(self.shape_index),
            classes: self.classes.uncrop(x0, y0, w, h, 0),
            ridges: mask(self.ridges),
            contours: mask(self.contours),
        }
    }
}

/// Pixels kept around the garment's bounding box for the surface fits: three control spacings
/// of the coarsest ridge level (a least-squares B-spline's edge effect decays by about half
/// per spacing, so to an eighth here) plus half a BSP patch.
pub(crate) fn fit_margin(p: &CheckedParams) -> usize {
    let coarsest = p.ridges.scale_factor.powi(p.ridges.thresholds.len() as i32 - 1);
    (3.0 * p.surface.control_spacing_px * coarsest).ceil() as usize + p.bsp.patch_size / 2
}

/// `(x0, y0, w, h)`: the garment's bounding box grown by `margin` and clipped to the frame,
/// its corner on even coordinates so the LBP pyramid samples the same pixels as on the frame.
pub(crate) fn fit_window(garment: &Mask, margin: usize) -> (usize, usize, usize, usize) {
    let (w, h) = (garment.width(), garment.height());
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for y in 0..h {
        for (x, _) in garment.row(y).iter().enumerate().filter(|(_, g)| **g) {
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
        }
    }
    let x0 = x0.saturating_sub(margin) & !1;
    let y0 = y0.saturating_sub(margin) & !1;
    let (x1, y1) = ((x1 + margin).min(w), (y1 + margin).min(h));
    (x0, y0, x1 - x0, y1 - y0)
}

/// Median depth (mm) of the garment's valid pixels (of all valid pixels if the garment has
/// none), for the pixel footprint: the element of rank `n / 2` in `f32::total_cmp` order.
pub(crate) fn median_garment_depth(depth: &Grid<f32>, garment: &Mask) -> f64 {
    let pairs = || depth.data().iter().zip(garment.data());
    let in_garment = pairs().filter(|(d, g)| **g && d.is_finite()).count();
    let take_all = in_garment == 0;
    let values =
        || pairs().filter(move |(d, g)| (**g || take_all) && d.is_finite()).map(|(d, _)| *d);
    let n = if take_all { values().count() } else { in_garment };
    // height_map already refused a frame without valid depth, so there is a value.
    rank_by_total_order(values, n / 2) as f64
}

/// The element of rank `k` (0-based) of `values()` in `f32::total_cmp` order, which
/// `select_nth_unstable_by(k, f32::total_cmp)` would give, by two 16-bit radix passes over
/// the values instead of a copy and a partition (a 4-MP garment has 1-2 million of them).
/// `k` must be below the number of values.
fn rank_by_total_order<I: Iterator<Item = f32>>(values: impl Fn() -> I, k: usize) -> f32 {
    // Unsigned keys in the order of `total_cmp`: negative values reversed below the positive.
    let key = |v: f32| {
        let b = v.to_bits();
        if b >> 31 == 1 {
            !b
        } else {
            b | 0x8000_0000
        }
    };
    let mut high = vec![0usize; 1 << 16];
    for v in values() {
        high[(key(v) >> 16) as usize] += 1;
    }
    let (top, below) = bucket_of_rank(&high, k);
    let mut low = vec![0usize; 1 << 16];
    for v in values().filter(|&v| (key(v) >> 16) as usize == top) {
        low[(key(v) & 0xFFFF) as usize] += 1;
    }
    let (bottom, _) = bucket_of_rank(&low, k - below);
    let bits = ((top as u32) << 16) | bottom as u32;
    let b = if bits >> 31 == 1 { bits & 0x7FFF_FFFF } else { !bits };
    f32::from_bits(b)
}

/// The bucket holding rank `k` of a histogram, and how many values lie in buckets before it.
fn bucket_of_rank(counts: &[usize], k: usize) -> (usize, usize) {
    let mut below = 0;
    for (bucket, &c) in counts.iter().enumerate() {
        if k < below + c {
            return (bucket, below);
        }
        below += c;
    }
    panic!("rank {k} beyond {below} values");
}

#[cfg(test)]
mod tests {
    use super::*;
    use kernels_ref::rng::SplitMix64;

    #[test]
    fn rank_by_total_order_is_select_nth() {
        let mut rng = SplitMix64::new(11);
        for n in [1usize, 2, 3, 10, 1000, 5001] {
            // Negative, positive, signed zeros, repeats and extremes.
            let mut v: Vec<f32> = (0..n)
                .map(|i| match i % 7 {
                    0 => -0.0,
                    1 => 0.0,
                    2 => 1000.0,
                    3 => f32::MIN_POSITIVE,
                    _ => (rng.next_f64() * 4000.0 - 1000.0) as f32,
                })
                .collect();
            for k in [0, n / 2, n - 1] {
                let got = rank_by_total_order(|| v.iter().copied(), k);
                let want = *v.select_nth_unstable_by(k, f32::total_cmp).1;
                assert_eq!(got.to_bits(), want.to_bits(), "n {n} k {k}");
            }
        }
    }

    #[test]
    fn the_median_falls_back_to_every_valid_pixel_without_a_garment() {
        let depth = Grid::from_vec(4, 1, vec![1.0, f32::NAN, 3.0, 2.0]);
        assert_eq!(median_garment_depth(&depth, &Mask::new(4, 1, false)), 2.0);
        let garment = Mask::from_vec(4, 1, vec![true, true, false, false]);
        assert_eq!(median_garment_depth(&depth, &garment), 1.0);
    }
}
