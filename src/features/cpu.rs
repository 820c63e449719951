//! The CPU executor: every stage of [`super::STAGES`] a `kernels_ref` call, timed.

use super::stages::{Stage, StageTimer};
use super::window::{check_frame, fit_margin, fit_window, median_garment_depth, WindowMaps};
use super::{Blocks, FrameFeatures};
use crate::camera::UsedCamera;
use crate::error::{Error, Result};
use crate::params::CheckedParams;
use kernels_ref::bsp::bsp_descriptors;
use kernels_ref::bspline_surface::{BSplineSurface, SurfaceMaps};
use kernels_ref::contours::{contours, laplacian};
use kernels_ref::curvature::curvature_maps;
use kernels_ref::distance_transform::nearest_feature_at;
use kernels_ref::finddd::{finddd_descriptors, FINDDD_DIMS};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMap};
use kernels_ref::lbp::lbp_features;
use kernels_ref::ridges::{coarse_level_k2, ridge_candidates, ridges};
use kernels_ref::shape_index::{filtered_classes, shape_index_maps, si_histogram, SI_CLASSES};
use kernels_ref::tsd::tsd_histogram;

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
    timer: StageTimer,
}

/// Runs every stage on the CPU. `depth` in mm (NaN = invalid); `labels` (0 background,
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

/// Height map, surface, curvature, shape index, majority filter and LBP.
pub fn dense_features(
    depth: &Grid<f32>,
    labels: Option<&Grid<u8>>,
    p: &CheckedParams,
) -> Result<DenseFeatures> {
    check_frame(depth, labels)?;
    let (w, h) = (depth.width(), depth.height());
    let mut t = StageTimer::new();
    let camera = p.camera_for(w, h);
    let cam = camera.intrinsics;
    let hm = height_map(depth, labels, &cam, &p.height).map_err(|e| Error::input(e.to_string()))?;
    let pixel_mm = p.pixel_mm.unwrap_or_else(|| median_garment_depth(depth, &hm.garment) / cam.fx);
    t.lap(Stage::HeightMap);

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
    t.lap(Stage::BsplineSurface);

    let (k1, k2) = curvature_maps(&surface, &garment);
    t.lap(Stage::Curvature);

    let (shape_index, raw_classes) =
        shape_index_maps(&k1, &k2, &garment, p.shape_index.planar_tolerance);
    drop(k1);
    t.lap(Stage::ShapeIndex);

    let classes = filtered_classes(&raw_classes, &p.shape_index);
    drop(raw_classes);
    let si = si_histogram(&classes, &garment).to_vec();
    debug_assert_eq!(si.len(), SI_CLASSES);
    t.lap(Stage::MajorityFilter);

    let lbp = lbp_features(&height, &garment, &p.lbp);
    t.lap(Stage::Lbp);

    let finddd = match p.computes_finddd() {
        true => finddd_descriptors(&surface.zx, &surface.zy, &garment, &p.finddd),
        false => Vec::new(),
    };
    t.lap(Stage::Finddd);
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
    let (x0, y0, _, _) = d.window;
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
    t.lap(Stage::RidgeLevels);
    let ridge_map = ridges(&k2_levels, &candidates, &p.ridges);
    drop(k2_levels);
    t.lap(Stage::Ridges);

    let contour_map = contours(&laplacian(&surface.zxx, &surface.zyy), &garment, &p.contours);
    t.lap(Stage::Contours);

    let nearest = nearest_feature_at(&contour_map, &ridge_map);
    let tsd = tsd_histogram(&ridge_map, &nearest, &surface.z, &p.tsd);
    drop(nearest);
    t.lap(Stage::Tsd);

    let usable = has_data.zip_map(&garment, |&d, &g| d && g);
    let bsp = bsp_descriptors(&height, &usable, &ridge_map, &p.bsp);
    t.lap(Stage::Bsp);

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
        timings_ms: timer.finish(),
        gpu_traffic: None,
        gpu_pass_times: None,
        maps,
    }
}
