//! Contour stage: GPU twin of `kernels_ref::contours::contours(&laplacian(zxx, zyy), garment,
//! p)`. The Laplacian and its zero-crossings inside the garment are one per-pixel pass
//! (shaders/contours.wgsl); the mask is then thinned on the device
//! ([`GpuEngine::thin_device`]). Pixel for pixel identical to the CPU.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::{check_buffer, f32_floor_bound, to_words};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::contours::ContourParams;
use kernels_ref::grid::{Grid, Mask};

const SHADER: Shader = wgsl_shader!("contours");
/// The shader's 16 x 16 tiles.
const TILE: usize = 16;

/// The shader's uniform block (`Params` in shaders/contours.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ContourShaderParams {
    width: u32,
    height: u32,
    min_contrast: f32,
    padding: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", ContourShaderParams {
    width, height, min_contrast,
});

/// The thinned contour map: zero-crossings of `zxx + zyy` with more than
/// `p.min_contrast` across the pair, inside `garment`, thinned. Identical to
/// `kernels_ref::contours::contours(&laplacian(zxx, zyy), garment, p)`.
pub fn run(
    engine: &GpuEngine,
    zxx: &Grid<f32>,
    zyy: &Grid<f32>,
    garment: &Mask,
    p: &ContourParams,
) -> Result<Mask> {
    p.validate().map_err(Error::parameter)?;
    let (width, height) = (garment.width(), garment.height());
    for (name, map) in [("zxx", zxx), ("zyy", zyy)] {
        if !map.same_shape(garment) {
            return Err(Error::input(format!(
                "{name} is {}x{} but the garment mask is {width}x{height}",
                map.width(),
                map.height()
            )));
        }
    }
    if garment.is_empty() {
        return Ok(garment.clone());
    }
    let zxx_buffer = engine.upload(zxx.data())?;
    let zyy_buffer = engine.upload(zyy.data())?;
    let garment_buffer = engine.upload(&to_words(garment.data()))?;
    let mut rec = engine.record("contours");
    let crossings = record_pixels(
        engine,
        &mut rec,
        &zxx_buffer,
        &zyy_buffer,
        &garment_buffer,
        width,
        height,
        p,
    )?;
    Ok(super::thinning::on_device(engine, rec, &crossings, width, height, false)?.mask)
}

/// Records the unthinned contour pixels on the device: `zxx`, `zyy` (f32, NaN = no value)
/// and `garment` (u32 mask), `width * height` values each, row-major; returns the u32
/// mask of the zero-crossings inside the garment.
#[allow(clippy::too_many_arguments)]
pub(crate) fn record_pixels(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    zxx: &DeviceBuffer,
    zyy: &DeviceBuffer,
    garment: &DeviceBuffer,
    width: usize,
    height: usize,
    p: &ContourParams,
) -> Result<DeviceBuffer> {
    p.validate().map_err(Error::parameter)?;
    let pixels = width
        .checked_mul(height)
        .ok_or_else(|| Error::limits(format!("image of {width} x {height} is too large")))?;
    check_buffer("zxx", zxx, pixels)?;
    check_buffer("zyy", zyy, pixels)?;
    check_buffer("garment mask", garment, pixels)?;
    let groups = [width.div_ceil(TILE), height.div_ceil(TILE)];
    let per_dimension = engine.limits.max_compute_workgroups_per_dimension as usize;
    if groups[0].max(groups[1]) > per_dimension {
        return Err(Error::limits(format!(
            "image of {width} x {height} needs more than {per_dimension} workgroups per \
             dimension"
        )));
    }
    let pipeline = engine.pipeline(&SHADER, "main")?;
    let out = engine.storage(pixels as u64 * 4)?;
    let params = ContourShaderParams {
        width: width as u32,
        height: height as u32,
        min_contrast: f32_floor_bound(p.min_contrast),
        padding: 0,
    };
    rec.dispatch(
        &pipeline,
        Some(&params),
        &[zxx, zyy, garment, &out],
        [groups[0] as u32, groups[1] as u32, 1],
    )?;
    Ok(out)
}
