//! LBP stage: the multi-scale 58-bin local-binary-pattern descriptor of a height map inside
//! the garment, GPU twin of `kernels_ref::lbp::lbp_features`.
//!
//! The pyramid is built on the device with the pyramid stage (bit-identical to the CPU's), the
//! per-level counts are integers, and the host normalises them with the CPU's own f64
//! arithmetic: the features equal the CPU's exactly.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::to_words;
use super::pyramid::reduced_size;
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::lbp::{HistogramNorm, LbpParams, LBP_BINS};

/// The shader's uniform block (`Params` in shaders/lbp.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LbpShaderParams {
    width: u32,
    height: u32,
    bin_offset: u32,
    tolerance_mm: f32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", LbpShaderParams {
    width, height, bin_offset, tolerance_mm,
});

const SHADER: Shader = wgsl_shader!("lbp");
/// Workgroups are 16 x 16 pixels.
const TILE: usize = 16;

/// The LBP descriptor of `height` inside `garment`: per pyramid level `p.first_level ..
/// p.first_level + p.levels` the 58-bin histogram of codes with tolerance
/// `p.tolerance_mm`, normalised per level, lowest level first (`58 * p.levels` values),
/// equal to
/// `kernels_ref::lbp::lbp_features`. Fails on a mask of another shape or invalid `p`.
pub fn run(
    engine: &GpuEngine,
    height: &Grid<f32>,
    garment: &Mask,
    p: &LbpParams,
) -> Result<Vec<f32>> {
    p.validate().map_err(Error::parameter)?;
    if !height.same_shape(garment) {
        return Err(Error::input(format!(
            "garment mask is {}x{} but the height map is {}x{}",
            garment.width(),
            garment.height(),
            height.width(),
            height.height()
        )));
    }
    let mask = to_words(garment.data());
    let (image, mask) = (engine.upload(height.data())?, engine.upload(&mask)?);
    let mut rec = engine.record("lbp");
    let counts =
        record_counts(engine, &mut rec, &image, &mask, height.width(), height.height(), p)?;
    let k = rec.read(&counts)?;
    let back = rec.finish()?;
    Ok(lbp_features_from_counts(&back.u32(k), p))
}

/// Records the LBP counts of pyramid levels `p.first_level .. p.first_level + p.levels` of
/// the `width x height_px` f32 map `height` (NaN = no value) inside `garment` (one u32 per
/// pixel, non-zero = garment): `58 * p.levels` u32, lowest level first. Normalise them
/// with [`lbp_features_from_counts`].
pub(crate) fn record_counts(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    height: &DeviceBuffer,
    garment: &DeviceBuffer,
    width: usize,
    height_px: usize,
    p: &LbpParams,
) -> Result<DeviceBuffer> {
    p.validate().map_err(Error::parameter)?;
    let pixels =
        width.checked_mul(height_px).filter(|&n| u32::try_from(n).is_ok()).ok_or_else(|| {
            Error::limits(format!("image of {width} x {height_px} pixels is too large"))
        })?;
    for (what, buffer) in [("height map", height), ("garment mask", garment)] {
        if buffer.len() != (pixels * 4) as u64 {
            return Err(Error::device(format!(
                "LBP: {what} buffer has {} bytes, expected {width} x {height_px} x 4",
                buffer.len()
            )));
        }
    }
    let counts = engine.storage((LBP_BINS * p.levels * 4) as u64)?;
    rec.clear(&counts);
    let pipeline = engine.pipeline(&SHADER, "lbp_counts")?;
    let per_dimension = engine.limits.max_compute_workgroups_per_dimension as usize;
    if width.div_ceil(TILE) > per_dimension || height_px.div_ceil(TILE) > per_dimension {
        return Err(Error::limits(format!(
            "LBP: a {width} x {height_px} image needs more workgroups than {} dispatches",
            engine.adapter_name()
        )));
    }
    let mut level: Option<(DeviceBuffer, DeviceBuffer)> = None;
    let (mut w, mut h) = (width, height_px);
    // Levels below `first_level` are reduced through but not counted.
    for index in 0..p.pyramid_levels() {
        if index > 0 {
            let (nw, nh) = reduced_size(w, h);
            let (image, mask) = match &level {
                Some((image, mask)) => (image, mask),
                None => (height, garment),
            };
            let next_image = super::pyramid::record_reduce(engine, rec, image, w, h)?;
            let next_mask = super::pyramid::record_reduce_mask(engine, rec, mask, w, h)?;
            level = Some((next_image, next_mask));
            (w, h) = (nw, nh);
        }
        // Only interior pixels have a code.
        if index < p.first_level || w < 3 || h < 3 {
            continue;
        }
        let (image, mask) = match &level {
            Some((image, mask)) => (image, mask),
            None => (height, garment),
        };
        let params = LbpShaderParams {
            width: w as u32,
            height: h as u32,
            bin_offset: (LBP_BINS * (index - p.first_level)) as u32,
            tolerance_mm: p.tolerance_mm,
        };
        let groups = [w.div_ceil(TILE) as u32, h.div_ceil(TILE) as u32, 1];
        rec.dispatch(&pipeline, Some(&params), &[image, mask, &counts], groups)?;
    }
    Ok(counts)
}

/// The descriptor from the counts of [`GpuEngine::record_lbp_counts`]: each level's 58 counts
/// normalised as `kernels_ref::lbp` does (f64 sum or Euclidean norm, a level without counts
/// all zeros); missing counts count as 0.
pub(crate) fn lbp_features_from_counts(counts: &[u32], p: &LbpParams) -> Vec<f32> {
    let mut out = Vec::with_capacity(LBP_BINS * p.levels);
    for level in 0..p.levels {
        let hist: [f64; LBP_BINS] =
            std::array::from_fn(|b| counts.get(level * LBP_BINS + b).copied().unwrap_or(0) as f64);
        let scale = match p.norm {
            HistogramNorm::L1 => hist.iter().sum::<f64>(),
            HistogramNorm::L2 => hist.iter().map(|c| c * c).sum::<f64>().sqrt(),
        };
        out.extend(hist.iter().map(|&c| if scale > 0.0 { (c / scale) as f32 } else { 0.0 }));
    }
    out
}
