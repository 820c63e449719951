//! The GPU executor: the stages of [`super::STAGES`] on the engine, with the frame's maps kept
//! on the device from the height map to the BSP patches.
//!
//! What comes back to the host, and why: the raw heights (the garment mask needs connected
//! components and a nearest-pixel fill, which stay on the CPU), the spline projections (the
//! small banded solves run in f64 on the host), the thinned ridge and contour masks (TSD
//! pairs and BSP centres are picked from them on the host) with the fitted height map and the
//! nearest-contour indices for TSD, and the features. The RANSAC table plane and the TSD
//! histogram run on the CPU.

use super::stages::{Stage, StageTimer};
use super::window::{check_frame, fit_margin, fit_window, median_garment_depth, WindowMaps};
use super::{Blocks, FrameFeatures, Maps};
use crate::error::{Error, Result};
use crate::gpu::{
    bsp, bspline_surface, contours, distance_transform, finddd, height_map, lbp, majority_filter,
    ridges, shape_index, thinning,
};
use crate::gpu::{
    lbp_features_from_counts, si_histogram_from_counts, to_words, DeviceBuffer, GpuEngine,
    ReadBack, Recording, SurfaceBuffers,
};
use crate::params::CheckedParams;
use kernels_ref::bspline_surface::{SurfaceMaps, SurfaceParams};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map_from_plane, table_plane};
use kernels_ref::tsd::tsd_histogram;

/// Runs every stage of [`super::cpu::extract_features`] on `engine`; the
/// features agree with the CPU's within the conformance tolerances (tests/frames/gpu_features.rs).
/// Frames whose maps exceed the adapter's bindings fail with [`Error::Limits`].
pub fn extract_features(
    engine: &GpuEngine,
    depth: &Grid<f32>,
    labels: Option<&Grid<u8>>,
    p: &CheckedParams,
    keep_maps: bool,
) -> Result<FrameFeatures> {
    check_frame(depth, labels)?;
    let traffic_before = engine.traffic();
    let passes_before = engine.pass_times()?;
    let (w, h) = (depth.width(), depth.height());
    let mut t = StageTimer::new();
    let camera = p.camera_for(w, h);
    let cam = camera.intrinsics;
    let no_height = |e: kernels_ref::height_map::HeightMapError| Error::input(e.to_string());
    let plane = table_plane(depth, labels, &cam, &p.height).map_err(no_height)?;
    let depth_on_device = engine.upload(depth.data())?;
    let mut rec = engine.record("height_map");
    let raw = height_map::record(engine, &mut rec, &depth_on_device, w, h, &plane.plane, &cam)?;
    let raw_read = rec.read(&raw)?;
    let raw = Grid::from_vec(w, h, rec.finish()?.f32(raw_read));
    let hm = height_map_from_plane(depth, labels, plane, raw, &p.height).map_err(no_height)?;
    let pixel_mm = p.pixel_mm.unwrap_or_else(|| median_garment_depth(depth, &hm.garment) / cam.fx);
    t.lap(Stage::HeightMap);

    // The garment's fit window, as on the CPU.
    let (x0, y0, cw, ch) = fit_window(&hm.garment, fit_margin(p));
    let n = cw * ch;
    let height = engine.upload(hm.height.crop(x0, y0, cw, ch).data())?;
    let has_data_mask = hm.has_data.crop(x0, y0, cw, ch);
    let garment_mask = hm.garment.crop(x0, y0, cw, ch);
    let has_data = engine.upload(&to_words(has_data_mask.data()))?;
    let garment = engine.upload(&to_words(garment_mask.data()))?;
    let fit = |spacing: f64| {
        let params = SurfaceParams { control_spacing_px: spacing, ..p.surface.clone() };
        bspline_surface::fit_on_device(engine, &height, &has_data, cw, ch, &params, pixel_mm)
    };
    let surface = fit(p.surface.control_spacing_px)?.ok_or_else(|| {
        Error::input(format!(
            "frame {w}x{h} is too small for B-spline control spacing {} px",
            p.surface.control_spacing_px
        ))
    })?;
    t.lap(Stage::BsplineSurface);

    // Shape index to LBP, and the contour pixels, in one submission.
    let mut rec = engine.record("dense stages");
    let s = &surface;
    let derivatives = [&s.zx, &s.zy, &s.zxx, &s.zxy, &s.zyy];
    let tolerance = p.shape_index.planar_tolerance;
    let shape =
        shape_index::record_in(engine, &mut rec, derivatives, Some(&garment), n, tolerance)?;
    let radius = p.shape_index.majority_radius;
    let classes = majority_filter::record(engine, &mut rec, &shape.classes, cw, ch, radius)?;
    let si_counts = majority_filter::record_si_histogram(engine, &mut rec, &classes, &garment, n)?;
    let lbp_counts = lbp::record_counts(engine, &mut rec, &height, &garment, cw, ch, &p.lbp)?;
    let candidates = ridges::record_candidates(engine, &mut rec, &classes, &garment, n, &p.ridges)?;
    let contour_pixels =
        contours::record_pixels(engine, &mut rec, &s.zxx, &s.zyy, &garment, cw, ch, &p.contours)?;
    let finddd_reads = match p.computes_finddd() {
        true => {
            let f = finddd::record(engine, &mut rec, &s.zx, &s.zy, &garment, cw, ch, &p.finddd)?;
            Some(f.read(&mut rec)?)
        }
        false => None,
    };
    let reads = [rec.read(&si_counts)?, rec.read(&lbp_counts)?, rec.read(&s.z)?];
    let map_reads = match keep_maps {
        true => Some(MapReads::record(&mut rec, s, &shape.shape_index, &classes)?),
        false => None,
    };
    let back = rec.finish()?;
    let si = si_histogram_from_counts(&back.u32(reads[0])).to_vec();
    let lbp = lbp_features_from_counts(&back.u32(reads[1]), &p.lbp);
    let finddd = finddd_reads.map_or_else(Vec::new, |r| r.descriptors(&back, &p.finddd));
    let z = Grid::from_vec(cw, ch, back.f32(reads[2]));
    let maps = map_reads.map(|m| m.take(&back, cw, ch));
    t.lap_together(&[
        Stage::Curvature,
        Stage::ShapeIndex,
        Stage::MajorityFilter,
        Stage::Lbp,
        Stage::Finddd,
    ]);

    // k2 of each coarser fit, on the ridge candidates; a level too coarse for the window
    // contributes nothing, as on the CPU.
    let mut levels: Vec<DeviceBuffer> = vec![shape.k2.clone()];
    for level in 1..p.ridges.thresholds.len() {
        let spacing = p.surface.control_spacing_px * p.ridges.scale_factor.powi(level as i32);
        let Some(coarse) = fit(spacing)? else { continue };
        let mut rec = engine.record("ridge level");
        let derivatives = [&coarse.zx, &coarse.zy, &coarse.zxx, &coarse.zxy, &coarse.zyy];
        let k = shape_index::record_in(engine, &mut rec, derivatives, Some(&candidates), n, 0.0)?;
        rec.submit()?;
        levels.push(k.k2);
    }
    t.lap(Stage::RidgeLevels);
    let mut rec = engine.record("ridges");
    let level_refs: Vec<&DeviceBuffer> = levels.iter().collect();
    let strong = ridges::record_strong(engine, &mut rec, &level_refs, &candidates, n, &p.ridges)?;
    let ridges = thinning::on_device(engine, rec, &strong, cw, ch, true)?;
    drop(levels);
    t.lap(Stage::Ridges);
    let contours =
        thinning::on_device(engine, engine.record("contours"), &contour_pixels, cw, ch, true)?;
    t.lap(Stage::Contours);

    // The nearest contour pixel of every ridge pixel, on the thinned masks the device kept.
    let (ridge_map, contour_map) = (ridges.mask, contours.mask);
    let kept = |m: Option<DeviceBuffer>| m.ok_or_else(|| Error::device("thinning kept no mask"));
    let (ridges_on_device, contours_on_device) = (kept(ridges.device)?, kept(contours.device)?);
    let mut rec = engine.record("distance transform");
    let nearest = distance_transform::record_nearest_feature_for(
        engine,
        &mut rec,
        &contours_on_device,
        &ridges_on_device,
        cw,
        ch,
    )?;
    let nearest_read = rec.read(&nearest)?;
    let nearest = Grid::from_vec(cw, ch, rec.finish()?.u32(nearest_read));
    let tsd = tsd_histogram(&ridge_map, &nearest, &z, &p.tsd);
    drop(nearest);
    t.lap(Stage::Tsd);

    let usable = Grid::from_fn(cw, ch, |x, y| has_data_mask[(x, y)] && garment_mask[(x, y)]);
    let usable = engine.upload(&to_words(usable.data()))?;
    let bsp = bsp::descriptors_on_device(engine, &height, &usable, cw, ch, &ridge_map, &p.bsp)?;
    t.lap(Stage::Bsp);

    let maps = maps.map(|m| m.uncropped(x0, y0, w, h, &ridge_map, &contour_map));
    Ok(FrameFeatures {
        finddd_computed: p.computes_finddd(),
        width: w,
        height: h,
        camera,
        pixel_mm,
        heights: hm,
        blocks: Blocks { si, lbp, tsd: tsd.histogram },
        bsp: bsp.descriptors,
        finddd,
        ridge_pixels: ridge_map.count(),
        contour_pixels: contour_map.count(),
        tsd_pairs: tsd.kept,
        backend: "gpu",
        timings_ms: t.finish(),
        gpu_traffic: Some(engine.traffic().since(&traffic_before)),
        gpu_pass_times: match passes_before {
            Some(before) => engine.pass_times()?.map(|now| now.since(&before)),
            None => None,
        },
        maps,
    })
}

/// The read-back slots of the maps `--maps` writes.
struct MapReads {
    surface: [usize; 6],
    shape_index: usize,
    classes: usize,
}

/// Those maps on the host, in the fit window.
struct DenseMaps {
    surface: SurfaceMaps,
    shape_index: Grid<f32>,
    classes: Grid<u8>,
}

impl MapReads {
    fn record(
        rec: &mut Recording<'_>,
        s: &SurfaceBuffers,
        shape_index: &DeviceBuffer,
        classes: &DeviceBuffer,
    ) -> Result<MapReads> {
        let mut surface = [0; 6];
        for (slot, map) in surface.iter_mut().zip([&s.z, &s.zx, &s.zy, &s.zxx, &s.zxy, &s.zyy]) {
            *slot = rec.read(map)?;
        }
        Ok(MapReads { surface, shape_index: rec.read(shape_index)?, classes: rec.read(classes)? })
    }

    fn take(self, back: &ReadBack, w: usize, h: usize) -> DenseMaps {
        let grid = |k: usize| Grid::from_vec(w, h, back.f32(k));
        let [z, zx, zy, zxx, zxy, zyy] = self.surface.map(grid);
        let classes = back.u32(self.classes).into_iter().map(|c| c as u8).collect();
        DenseMaps {
            surface: SurfaceMaps { z, zx, zy, zxx, zxy, zyy },
            shape_index: grid(self.shape_index),
            classes: Grid::from_vec(w, h, classes),
        }
    }
}

impl DenseMaps {
    /// The frame-sized [`Maps`], as on the CPU.
    fn uncropped(
        &self,
        x0: usize,
        y0: usize,
        w: usize,
        h: usize,
        ridges: &Mask,
        contours: &Mask,
    ) -> Maps {
        let window = WindowMaps {
            surface: &self.surface,
            shape_index: &self.shape_index,
            classes: &self.classes,
            ridges,
            contours,
        };
        window.uncropped(x0, y0, w, h)
    }
}
