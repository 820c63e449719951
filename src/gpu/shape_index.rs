//! Shape-index stage: principal curvatures, shape index and the nine shape classes of every
//! pixel, GPU twin of `kernels_ref::curvature::curvature_maps` followed by
//! `kernels_ref::shape_index::shape_index_maps`.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::f32_strict_bound;
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};

/// First and second derivatives of a height map, row-major, `width * height` values each.
/// A NaN anywhere at a pixel (no depth there) makes that pixel's outputs NaN / class 0, as on
/// the CPU; put NaN outside the region of interest to get `curvature_maps`' masking.
#[derive(Clone, Copy, Debug)]
pub struct DerivativeMaps<'a> {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// dz/dx.
    pub zx: &'a [f32],
    /// dz/dy.
    pub zy: &'a [f32],
    /// d2z/dx2.
    pub zxx: &'a [f32],
    /// d2z/dxdy.
    pub zxy: &'a [f32],
    /// d2z/dy2.
    pub zyy: &'a [f32],
}

/// Per-pixel results of [`GpuEngine::shape_index`], row-major like the input.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeIndexMaps {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Larger principal curvature (normal toward +z), NaN where an input is NaN.
    pub k1: Vec<f32>,
    /// Smaller principal curvature.
    pub k2: Vec<f32>,
    /// Shape index in [-1, 1]; NaN where planar or an input is NaN.
    pub shape_index: Vec<f32>,
    /// Class 1 (cup) .. 9 (cap); 0 where the shape index is NaN.
    pub classes: Vec<u8>,
}

/// The shader's uniform block (`Params` in shaders/shape_index.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ShapeIndexParams {
    pixel_count: u32,
    row_stride: u32,
    planar_tolerance: f32,
    padding: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", ShapeIndexParams {
    pixel_count, row_stride, planar_tolerance,
});

const SHADER: Shader = wgsl_shader!("shape_index");
const WORKGROUP_SIZE: usize = 256;

/// The shape-index stage's outputs on the device: k1, k2, S (f32) and classes (u32 per
/// pixel), row-major like the derivative maps.
pub(crate) struct ShapeIndexBuffers {
    pub k1: DeviceBuffer,
    pub k2: DeviceBuffer,
    pub shape_index: DeviceBuffer,
    pub classes: DeviceBuffer,
}

/// Principal curvatures, shape index and shape classes of every pixel, equal to the CPU
/// reference within f32 rounding (k: ~1e-7 relative; S: ~3e-6, mostly atan2; classes
/// differ only where S sits on a class edge or |k| on `planar_tolerance`).
///
/// Points with both |k1| and |k2| below `planar_tolerance` (1/length unit of the
/// derivatives) are planar: no shape index, class 0. Images larger than one storage
/// binding are processed in several dispatches.
pub fn run(
    engine: &GpuEngine,
    maps: &DerivativeMaps<'_>,
    planar_tolerance: f64,
) -> Result<ShapeIndexMaps> {
    let pixel_count = check_derivative_maps(maps)?;
    check_planar_tolerance(planar_tolerance)?;
    let mut out = ShapeIndexMaps {
        width: maps.width,
        height: maps.height,
        k1: Vec::with_capacity(pixel_count),
        k2: Vec::with_capacity(pixel_count),
        shape_index: Vec::with_capacity(pixel_count),
        classes: Vec::with_capacity(pixel_count),
    };
    let inputs = [maps.zx, maps.zy, maps.zxx, maps.zxy, maps.zyy];
    for start in (0..pixel_count).step_by(engine.max_chunk_pixels.max(1)) {
        let end = (start + engine.max_chunk_pixels).min(pixel_count);
        let uploaded =
            inputs.iter().map(|map| engine.upload(&map[start..end])).collect::<Result<Vec<_>>>()?;
        let derivatives: [&DeviceBuffer; 5] = std::array::from_fn(|k| &uploaded[k]);
        let mut rec = engine.record("shape_index");
        let result = record(engine, &mut rec, derivatives, end - start, planar_tolerance)?;
        let reads = [&result.k1, &result.k2, &result.shape_index, &result.classes]
            .map(|buffer| rec.read(buffer));
        let back = rec.finish()?;
        let [k1, k2, s, classes] = reads;
        out.k1.extend(back.f32(k1?));
        out.k2.extend(back.f32(k2?));
        out.shape_index.extend(back.f32(s?));
        out.classes.extend(back.u32(classes?).into_iter().map(|c| c as u8));
    }
    Ok(out)
}

/// Records the stage on derivative maps already on the device (`zx, zy, zxx, zxy, zyy`,
/// `pixels` f32 each) and returns its output buffers, filled once `rec` has run.
pub(crate) fn record(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    derivatives: [&DeviceBuffer; 5],
    pixels: usize,
    planar_tolerance: f64,
) -> Result<ShapeIndexBuffers> {
    record_in(engine, rec, derivatives, None, pixels, planar_tolerance)
}

/// [`record`] inside `region` (u32 mask; 0 = outside, NaN / class 0
/// there), or everywhere when `None`.
pub(crate) fn record_in(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    derivatives: [&DeviceBuffer; 5],
    region: Option<&DeviceBuffer>,
    pixels: usize,
    planar_tolerance: f64,
) -> Result<ShapeIndexBuffers> {
    check_planar_tolerance(planar_tolerance)?;
    let entry = if region.is_some() { "main_in_region" } else { "main" };
    let pipeline = engine.pipeline(&SHADER, entry)?;
    let bytes = (pixels * 4) as u64;
    let out = ShapeIndexBuffers {
        k1: engine.storage(bytes)?,
        k2: engine.storage(bytes)?,
        shape_index: engine.storage(bytes)?,
        classes: engine.storage(bytes)?,
    };
    let [groups_x, groups_y, row_stride] = engine.linear_dispatch(pixels, WORKGROUP_SIZE);
    let params = ShapeIndexParams {
        pixel_count: pixels as u32,
        row_stride,
        planar_tolerance: f32_strict_bound(planar_tolerance),
        padding: 0,
    };
    let mut bindings = derivatives.to_vec();
    bindings.extend([&out.k1, &out.k2, &out.shape_index, &out.classes]);
    bindings.extend(region);
    rec.dispatch(&pipeline, Some(&params), &bindings, [groups_x, groups_y, 1])?;
    Ok(out)
}

fn check_planar_tolerance(planar_tolerance: f64) -> Result<()> {
    if !(planar_tolerance.is_finite() && planar_tolerance >= 0.0) {
        return Err(Error::parameter(format!(
            "planar_tolerance must be a number >= 0, got {planar_tolerance}"
        )));
    }
    Ok(())
}

/// The pixel count, after checking that every map has `width * height` values.
fn check_derivative_maps(maps: &DerivativeMaps<'_>) -> Result<usize> {
    let pixel_count = maps.width.checked_mul(maps.height).ok_or_else(|| {
        Error::limits(format!("image of {} x {} pixels is too large", maps.width, maps.height))
    })?;
    let named =
        [("zx", maps.zx), ("zy", maps.zy), ("zxx", maps.zxx), ("zxy", maps.zxy), ("zyy", maps.zyy)];
    for (name, map) in named {
        if map.len() != pixel_count {
            return Err(Error::input(format!(
                "derivative map {name} has {} values, expected {} x {} = {pixel_count}",
                map.len(),
                maps.width,
                maps.height
            )));
        }
    }
    Ok(pixel_count)
}
