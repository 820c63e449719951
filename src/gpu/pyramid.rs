//! Gaussian-pyramid stage: one Burt-Adelson reduction of an f32 map and the matching mask
//! subsampling, GPU twins of `kernels_ref::pyramid::{reduce, reduce_mask}`.
//!
//! `reduce` is bit-identical to the CPU (same taps, same order, one rounding per product and
//! sum, mirror borders, NaN in gives NaN out), which the LBP stage needs: its codes compare
//! neighbouring values, so any rounding difference could flip a bit.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::{mask_from_words, to_words};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::grid::{Grid, Mask};

/// The shader's uniform block (`Params` in shaders/pyramid.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PyramidParams {
    src_width: u32,
    src_height: u32,
    dst_width: u32,
    dst_height: u32,
    /// Always 0: the shader XORs values with it to keep the compiler from fusing or
    /// reordering the f32 arithmetic.
    opaque_zero: u32,
    padding: [u32; 3],
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", PyramidParams {
    src_width, src_height, dst_width, dst_height, opaque_zero,
});

const SHADER: Shader = wgsl_shader!("pyramid");
/// Workgroups are 16 x 16 output pixels.
const TILE: usize = 16;

/// The size of the next pyramid level: `(ceil(w / 2), ceil(h / 2))`, as `kernels_ref`.
pub(crate) fn reduced_size(width: usize, height: usize) -> (usize, usize) {
    (width.div_ceil(2), height.div_ceil(2))
}

/// One pyramid level of `src`: blur with `[1, 4, 6, 4, 1] / 16` along x then y (mirror
/// borders) and keep the even pixels; `(ceil(w / 2), ceil(h / 2))` values, bit-identical to
/// `kernels_ref::pyramid::reduce` (NaN where any tap is NaN).
pub fn reduce(engine: &GpuEngine, src: &Grid<f32>) -> Result<Grid<f32>> {
    let (w, h) = (src.width(), src.height());
    let (ow, oh) = reduced_size(w, h);
    if ow * oh == 0 {
        return Ok(Grid::from_vec(ow, oh, Vec::new()));
    }
    let input = engine.upload(src.data())?;
    let mut rec = engine.record("reduce");
    let out = record_reduce(engine, &mut rec, &input, w, h)?;
    let k = rec.read(&out)?;
    let back = rec.finish()?;
    Ok(Grid::from_vec(ow, oh, back.f32(k)))
}

/// The mask of the next level, `out(x, y) = mask(2x, 2y)`, as `kernels_ref::pyramid::reduce_mask`.
pub fn reduce_mask(engine: &GpuEngine, mask: &Mask) -> Result<Mask> {
    let (w, h) = (mask.width(), mask.height());
    let (ow, oh) = reduced_size(w, h);
    if ow * oh == 0 {
        return Ok(Grid::from_vec(ow, oh, Vec::new()));
    }
    let bits = to_words(mask.data());
    let input = engine.upload(&bits)?;
    let mut rec = engine.record("reduce_mask");
    let out = record_reduce_mask(engine, &mut rec, &input, w, h)?;
    let k = rec.read(&out)?;
    let back = rec.finish()?;
    Ok(mask_from_words(ow, oh, &back.u32(k)))
}

/// Records `reduce` of the `width x height` f32 map `src` (row-major, NaN = no value) and
/// returns the `reduced_size` output buffer, filled once `rec` has run.
pub(crate) fn record_reduce(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    src: &DeviceBuffer,
    width: usize,
    height: usize,
) -> Result<DeviceBuffer> {
    record_reduced(engine, rec, "reduce", src, width, height)
}

/// Records `reduce_mask` of the `width x height` mask `src` (one u32 per pixel, non-zero =
/// set) and returns the 0/1 `reduced_size` output buffer.
pub(crate) fn record_reduce_mask(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    src: &DeviceBuffer,
    width: usize,
    height: usize,
) -> Result<DeviceBuffer> {
    record_reduced(engine, rec, "reduce_mask", src, width, height)
}

fn record_reduced(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    entry: &'static str,
    src: &DeviceBuffer,
    width: usize,
    height: usize,
) -> Result<DeviceBuffer> {
    let (ow, oh) = reduced_size(width, height);
    let dst = engine.storage((ow * oh * 4) as u64)?;
    record_level(engine, rec, entry, src, width, height, &dst)?;
    Ok(dst)
}

fn record_level(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    entry: &'static str,
    src: &DeviceBuffer,
    width: usize,
    height: usize,
    dst: &DeviceBuffer,
) -> Result<()> {
    let pixels = width
        .checked_mul(height)
        .ok_or_else(|| Error::limits(format!("image of {width} x {height} pixels is too large")))?;
    if src.len() != (pixels * 4) as u64 {
        return Err(Error::device(format!(
            "{entry}: source buffer has {} bytes, expected {width} x {height} x 4",
            src.len()
        )));
    }
    let (ow, oh) = reduced_size(width, height);
    if dst.len() < (ow * oh * 4) as u64 {
        return Err(Error::device(format!(
            "{entry}: destination buffer has {} bytes, expected {ow} x {oh} x 4",
            dst.len()
        )));
    }
    if ow * oh == 0 {
        return Ok(());
    }
    let groups = [ow.div_ceil(TILE), oh.div_ceil(TILE)];
    let per_dimension = engine.limits.max_compute_workgroups_per_dimension as usize;
    if groups.iter().any(|&g| g > per_dimension) || u32::try_from(pixels).is_err() {
        return Err(Error::limits(format!(
            "{entry}: a {width} x {height} image needs more workgroups than {} dispatches",
            engine.adapter_name()
        )));
    }
    let params = PyramidParams {
        src_width: width as u32,
        src_height: height as u32,
        dst_width: ow as u32,
        dst_height: oh as u32,
        opaque_zero: 0,
        padding: [0; 3],
    };
    let pipeline = engine.pipeline(&SHADER, entry)?;
    rec.dispatch(&pipeline, Some(&params), &[src, dst], [groups[0] as u32, groups[1] as u32, 1])
}
