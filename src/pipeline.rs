//! The per-frame pipeline on the CPU: depth -> height map -> B-spline surface -> curvatures ->
//! shape index -> LBP -> ridges and contours -> TSD and BSP, each stage a `kernels_ref` call,
//! timed. The GPU engine (a later issue) runs the same stages and must agree with these.

use crate::backend::Backend;
use crate::camera::UsedCamera;
use crate::error::{Error, Result};
use crate::io::{read_depth, read_mask, DepthReadOptions};
use crate::params::CheckedParams;
use kernels_ref::bsp::bsp_descriptors;
use kernels_ref::bspline_surface::{BSplineSurface, SurfaceMaps};
use kernels_ref::contours::{contours, laplacian};
use kernels_ref::curvature::curvature_maps;
use kernels_ref::distance_transform::nearest_feature_for;
use kernels_ref::finddd::{finddd_descriptors, FINDDD_DIMS};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMap};
use kernels_ref::lbp::lbp_features;
use kernels_ref::ridges::{coarse_level_k2, ridge_candidates, ridges};
use kernels_ref::shape_index::{filtered_classes, shape_index_maps, si_histogram, SI_CLASSES};
use kernels_ref::tsd::tsd_histogram;
use std::time::Instant;

/// Smallest frame side the pipeline accepts: a B-spline fit and a 3-level pyramid need room.
pub const MIN_SIDE: usize = 16;

/// The global feature blocks of one frame (the BSP descriptors are local and kept apart).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Blocks {
    pub si: Vec<f32>,
    pub lbp: Vec<f32>,
    pub tsd: Vec<f32>,
}

/// What one frame gives, plus the intermediate maps when asked for.
#[derive(Clone, Debug)]
pub struct FrameFeatures {
    pub width: usize,
    pub height: usize,
    /// The intrinsics the frame was computed with, and where they came from.
    pub camera: UsedCamera,
    pub pixel_mm: f64,
    pub heights: HeightMap,
    pub blocks: Blocks,
    /// BSP descriptors, 25 values each.
    pub bsp: Vec<[f32; 25]>,
    /// FINDDD descriptors of the baseline, [`FINDDD_DIMS`] values each.
    pub finddd: Vec<[f32; FINDDD_DIMS]>,
    /// Whether the FINDDD stage ran ([`CheckedParams::computes_finddd`]); when not,
    /// `finddd` is empty.
    pub finddd_computed: bool,
    pub ridge_pixels: usize,
    pub contour_pixels: usize,
    pub tsd_pairs: usize,
    /// Where the stages ran: "cpu" or "gpu".
    pub backend: &'static str,
    /// (stage, milliseconds) in pipeline order.
    pub timings_ms: Vec<(&'static str, f64)>,
    pub maps: Option<Maps>,
}

/// Intermediate maps, for `--maps` and the visualisations.
#[derive(Clone, Debug)]
pub struct Maps {
    pub surface: SurfaceMaps,
    pub shape_index: Grid<f32>,
    /// Majority-filtered classes, 0 = none.
    pub classes: Grid<u8>,
    pub ridges: Mask,
    pub contours: Mask,
}

pub(crate) struct Timer {
    last: Instant,
    pub(crate) log: Vec<(&'static str, f64)>,
}

impl Timer {
    pub(crate) fn new() -> Self {
        Timer { last: Instant::now(), log: Vec::new() }
    }

    pub(crate) fn lap(&mut self, stage: &'static str) {
        let now = Instant::now();
        self.log.push((stage, (now - self.last).as_secs_f64() * 1e3));
        self.last = now;
    }
}

/// Reads a depth file (and its mask) and runs every stage on it on `backend`; errors name the
/// file.
pub fn features_of_files(
    backend: &Backend,
    depth: &std::path::Path,
    mask: Option<&std::path::Path>,
    read: &DepthReadOptions,
    params: &CheckedParams,
    keep_maps: bool,
) -> Result<FrameFeatures> {
    let z = read_depth(depth, read)?;
    let labels = match mask {
        Some(m) => Some(read_mask(m, z.width(), z.height(), read.max_pixels)?),
        None => None,
    };
    backend.extract_features(&z, labels.as_ref(), params, keep_maps).map_err(|e| e.in_file(depth))
}

/// The dense half of the pipeline (height map to LBP), its maps in the fit window.
pub struct DenseFeatures {
    pub heights: HeightMap,
    pub camera: UsedCamera,
    pub pixel_mm: f64,
    /// `(x0, y0, w, h)` of the fit window in the frame.
    pub window: (usize, usize, usize, usize),
    height: Grid<f32>,
    has_data: Mask,
    garment: Mask,
    surface: SurfaceMaps,
    k2: Grid<f32>,
    shape_index: Grid<f32>,
    classes: Grid<u8>,
    pub si: Vec<f32>,
    pub lbp: Vec<f32>,
    pub finddd: Vec<[f32; FINDDD_DIMS]>,
    timer: Timer,
}

/// Runs every per-frame stage. `depth` in mm (NaN = invalid); `labels` (0 background,
/// 1 table, 2 garment) of the same size, when there is a mask.
pub fn extract_features(
    depth: &Grid<f32>,
    labels: Option<&Grid<u8>>,
    p: &CheckedParams,
    keep_maps: bool,
) -> Result<FrameFeatures> {
    let dense = dense_features(depth, labels, p)?;
    Ok(topology_features(dense, p, keep_maps))
}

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

/// Height map, surface, curvature, shape index, majority filter and LBP.
pub fn dense_features(
    depth: &Grid<f32>,
    labels: Option<&Grid<u8>>,
    p: &CheckedParams,
) -> Result<DenseFeatures> {
    check_frame(depth, labels)?;
    let (w, h) = (depth.width(), depth.height());
    let mut t = Timer::new();
    let camera = p.camera_for(w, h);
    let cam = camera.intrinsics;
    let hm = height_map(depth, labels, &cam, &p.height).map_err(|e| Error::input(e.to_string()))?;
    let pixel_mm = p.pixel_mm.unwrap_or_else(|| median_garment_depth(depth, &hm.garment) / cam.fx);
    t.lap("height_map");

    // Every later stage looks at the garment only: fit and measure its bounding box plus a
    // margin, not the whole frame.
    let (x0, y0, cw, ch) = fit_window(&hm.garment, fit_margin(p));
    let height = hm.height.crop(x0, y0, cw, ch);
    let has_data = hm.has_data.crop(x0, y0, cw, ch);
    let garment = hm.garment.crop(x0, y0, cw, ch);

    let too_small = || {
        Error::input(format!(
            "frame {w}x{h} is too small for B-spline control spacing {} px",
            p.surface.control_spacing_px
        ))
    };
    let fit = BSplineSurface::fit_weighted(&height, &has_data, &p.surface).ok_or_else(too_small)?;
    let surface = fit.maps(pixel_mm);
    t.lap("bspline_surface");

    let (k1, k2) = curvature_maps(&surface, &garment);
    t.lap("curvature");

    let (shape_index, raw_classes) =
        shape_index_maps(&k1, &k2, &garment, p.shape_index.planar_tolerance);
    drop(k1);
    t.lap("shape_index");

    let classes = filtered_classes(&raw_classes, &p.shape_index);
    drop(raw_classes);
    let si = si_histogram(&classes, &garment).to_vec();
    debug_assert_eq!(si.len(), SI_CLASSES);
    t.lap("majority_filter");

    let lbp = lbp_features(&height, &garment, &p.lbp);
    t.lap("lbp");

    let finddd = match p.computes_finddd() {
        true => finddd_descriptors(&surface.zx, &surface.zy, &garment, &p.finddd),
        false => Vec::new(),
    };
    t.lap("finddd");
    Ok(DenseFeatures {
        heights: hm,
        camera,
        pixel_mm,
        window: (x0, y0, cw, ch),
        height,
        has_data,
        garment,
        surface,
        k2,
        shape_index,
        classes,
        si,
        lbp,
        finddd,
        timer: t,
    })
}

/// Ridges, contours, TSD and BSP on top of the dense stages.
pub fn topology_features(d: DenseFeatures, p: &CheckedParams, keep_maps: bool) -> FrameFeatures {
    let DenseFeatures { height, has_data, garment, surface, k2, mut timer, .. } = d;
    let t = &mut timer;
    let (x0, y0, cw, ch) = d.window;
    let candidates = ridge_candidates(&d.classes, &garment, &p.ridges);
    let mut k2_levels = vec![k2];
    k2_levels.extend(coarse_level_k2(
        &height,
        &has_data,
        &candidates,
        &p.surface,
        &p.ridges,
        d.pixel_mm,
    ));
    t.lap("ridge_levels");
    let ridge_map = ridges(&k2_levels, &candidates, &p.ridges);
    drop(k2_levels);
    t.lap("ridges");

    let contour_map = contours(&laplacian(&surface.zxx, &surface.zyy), &garment, &p.contours);
    t.lap("contours");

    let nearest = nearest_feature_for(&contour_map, &ridge_map);
    let tsd = tsd_histogram(&ridge_map, &nearest, &surface.z, &p.tsd);
    drop(nearest);
    t.lap("tsd");

    let usable = Grid::par_from_fn(cw, ch, |x, y| has_data[(x, y)] && garment[(x, y)]);
    let bsp = bsp_descriptors(&height, &usable, &ridge_map, &p.bsp);
    t.lap("bsp");

    let (w, h) = (d.heights.height.width(), d.heights.height.height());
    let (ridge_pixels, contour_pixels) = (ridge_map.count(), contour_map.count());
    let maps = keep_maps.then(|| {
        let window = WindowMaps {
            surface: &surface,
            shape_index: &d.shape_index,
            classes: &d.classes,
            ridges: &ridge_map,
            contours: &contour_map,
        };
        window.uncropped(x0, y0, w, h)
    });
    FrameFeatures {
        finddd_computed: p.computes_finddd(),
        width: w,
        height: h,
        camera: d.camera,
        pixel_mm: d.pixel_mm,
        heights: d.heights,
        blocks: Blocks { si: d.si, lbp: d.lbp, tsd: tsd.histogram },
        bsp: bsp.descriptors,
        finddd: d.finddd,
        ridge_pixels,
        contour_pixels,
        tsd_pairs: tsd.kept,
        backend: "cpu",
        timings_ms: timer.log,
        maps,
    }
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
