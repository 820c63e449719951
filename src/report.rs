//! The `features` JSON object and the `--maps` directory.

use crate::error::{Error, Result};
use crate::features::FrameFeatures;
use crate::io::{write_npy_f32, write_npy_matrix_f32, write_png_gray8, write_png_rgb8};
use crate::viz::{height_relief_rgb, overlay_rgb, si_class_rgb};
use kernels_ref::grid::Grid;
use serde_json::{json, Map, Value};
use std::path::Path;

/// The one JSON object `clothsort features` prints.
/// `adapter` names the GPU when the backend has one; `backend` says which stages ran.
pub fn features_json(f: &FrameFeatures, adapter: Option<&str>) -> Value {
    let adapter = if f.backend == "gpu" { adapter } else { None };
    let plane = &f.heights.plane;
    let (camera, camera_source) = crate::camera::camera_json(&f.camera);
    let timings: Map<String, Value> = f
        .timings_ms
        .iter()
        .map(|(stage, ms)| (stage.to_string(), json!((ms * 1000.0).round() / 1000.0)))
        .collect();
    json!({
        "width": f.width,
        "height": f.height,
        "backend": f.backend,
        "adapter": adapter,
        "garment_pixels": f.heights.garment.count(),
        "invalid_pixels": f.heights.invalid_pixels,
        "filled_pixels": f.heights.filled_garment_pixels,
        "camera": camera,
        "camera_source": camera_source,
        "pixel_mm": f.pixel_mm,
        "plane": {
            "normal": plane.plane.normal,
            "offset_mm": plane.plane.offset,
            "rms_mm": plane.rms_mm,
            "inliers": plane.inliers,
        },
        "blocks": {
            "si": f.blocks.si,
            "lbp": f.blocks.lbp,
            "tsd": f.blocks.tsd,
        },
        "bsp": { "count": f.bsp.len(), "dims": 25 },
        "finddd": {
            "computed": f.finddd_computed,
            "count": f.finddd.len(),
            "dims": kernels_ref::finddd::FINDDD_DIMS,
        },
        "ridge_pixels": f.ridge_pixels,
        "contour_pixels": f.contour_pixels,
        "tsd_pairs": f.tsd_pairs,
        "timings_ms": timings,
    })
}

/// Writes every map of `--maps DIR` (creating DIR); each file is written atomically.
pub fn write_maps(f: &FrameFeatures, dir: &Path) -> Result<()> {
    let maps = f.maps.as_ref().expect("write_maps needs a frame extracted with keep_maps");
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let (w, h) = (f.width, f.height);
    let garment = &f.heights.garment;
    let height = Grid::from_vec(
        w,
        h,
        f.heights
            .height
            .data()
            .iter()
            .zip(garment.data())
            .map(|(&z, &g)| if g { z } else { f32::NAN })
            .collect(),
    );
    write_npy_f32(&dir.join("height.npy"), &height)?;
    write_npy_f32(&dir.join("shape_index.npy"), &maps.shape_index)?;
    write_png_gray8(&dir.join("si_class.png"), &maps.classes)?;
    write_png_rgb8(&dir.join("si_class_viz.png"), w, h, &si_class_rgb(&maps.classes, garment))?;
    let relief = height_relief_rgb(&maps.surface, garment);
    write_png_rgb8(&dir.join("height_viz.png"), w, h, &relief)?;
    let to_png = |m: &Grid<bool>| m.map(|&b| if b { 255u8 } else { 0 });
    write_png_gray8(&dir.join("ridges.png"), &to_png(&maps.ridges))?;
    write_png_gray8(&dir.join("contours.png"), &to_png(&maps.contours))?;
    let overlay = overlay_rgb(&relief, &maps.ridges, &maps.contours);
    write_png_rgb8(&dir.join("overlay.png"), w, h, &overlay)?;
    let flat: Vec<f32> = f.bsp.iter().flatten().copied().collect();
    write_npy_matrix_f32(&dir.join("bsp.npy"), f.bsp.len(), 25, &flat)?;
    let flat: Vec<f32> = f.finddd.iter().flatten().copied().collect();
    let dims = kernels_ref::finddd::FINDDD_DIMS;
    write_npy_matrix_f32(&dir.join("finddd.npy"), f.finddd.len(), dims, &flat)?;
    Ok(())
}
