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
/// none), for the pixel footprint.
pub(crate) fn median_garment_depth(depth: &Grid<f32>, garment: &Mask) -> f64 {
    let pick = |in_garment: bool| -> Vec<f32> {
        let pairs = depth.data().iter().zip(garment.data());
        pairs.filter(|(d, g)| (**g || !in_garment) && d.is_finite()).map(|(d, _)| *d).collect()
    };
    let mut z = pick(true);
    if z.is_empty() {
        z = pick(false);
    }
    let mid = z.len() / 2;
    // height_map already refused a frame without valid depth, so `z` is not empty.
    *z.select_nth_unstable_by(mid, f32::total_cmp).1 as f64
}
