//! Ridge stage: GPU twin of `kernels_ref::ridges::{ridge_candidates, ridges}`. The candidates
//! and the multi-scale thresholds run per pixel on the device (shaders/ridges.wgsl), then the
//! mask is thinned there too ([`GpuEngine::thin_device`]). Pixel for pixel identical to the
//! CPU: the thresholds compare f32 bits against the f32 that decides as the CPU's f64.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::{check_buffer, f32_floor_bound, mask_from_words, to_words};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::ridges::RidgeParams;

const SHADER: Shader = wgsl_shader!("ridges");
const WORKGROUP_SIZE: usize = 256;
/// k2 levels the shader binds (RidgeParams::validate allows 1 to 6 thresholds).
const MAX_LEVELS: usize = 6;

/// The shader's uniform block (`Params` in shaders/ridges.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct RidgeShaderParams {
    pixel_count: u32,
    row_stride: u32,
    class_bits: u32,
    level_count: u32,
    thresholds: [u32; 8],
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", RidgeShaderParams {
    pixel_count, row_stride, class_bits, level_count, thresholds,
});

/// `kernels_ref::ridges::ridge_candidates`: garment pixels whose (filtered) shape-index
/// class is one of `p.classes`. Identical to the CPU.
pub fn candidates(
    engine: &GpuEngine,
    classes: &Grid<u8>,
    garment: &Mask,
    p: &RidgeParams,
) -> Result<Mask> {
    check_params(p)?;
    if !classes.same_shape(garment) {
        return Err(Error::input(format!(
            "class map is {}x{} but the garment mask is {}x{}",
            classes.width(),
            classes.height(),
            garment.width(),
            garment.height()
        )));
    }
    let pixels = classes.len();
    if pixels == 0 {
        return Ok(garment.clone());
    }
    let classes_u32 = to_words(classes.data());
    let classes_buffer = engine.upload(&classes_u32)?;
    let garment_buffer = engine.upload(&to_words(garment.data()))?;
    let mut rec = engine.record("ridge_candidates");
    let out = record_candidates(engine, &mut rec, &classes_buffer, &garment_buffer, pixels, p)?;
    let k = rec.read(&out)?;
    let back = rec.finish()?;
    Ok(mask_from_words(classes.width(), classes.height(), &back.u32(k)))
}

/// `kernels_ref::ridges::ridges`: `k2_levels[l]` thresholded at `p.thresholds[l]`, OR-ed,
/// kept on `candidates`, thinned. Identical to the CPU.
///
/// There may be fewer levels than thresholds (a level too coarse for the image is
/// dropped, as `coarse_level_k2` does), but not more: extra levels, which the CPU would
/// ignore, are refused as an input error.
pub fn run(
    engine: &GpuEngine,
    k2_levels: &[Grid<f32>],
    candidates: &Mask,
    p: &RidgeParams,
) -> Result<Mask> {
    check_params(p)?;
    check_levels(k2_levels.len(), p)?;
    let (width, height) = (candidates.width(), candidates.height());
    for (l, k2) in k2_levels.iter().enumerate() {
        if !k2.same_shape(candidates) {
            return Err(Error::input(format!(
                "k2 level {l} is {}x{} but the candidates are {width}x{height}",
                k2.width(),
                k2.height()
            )));
        }
    }
    if candidates.is_empty() {
        return Ok(candidates.clone());
    }
    let pixels = candidates.len();
    let levels = k2_levels.iter().map(|k2| engine.upload(k2.data())).collect::<Result<Vec<_>>>()?;
    let level_refs: Vec<&DeviceBuffer> = levels.iter().collect();
    let candidates_buffer = engine.upload(&to_words(candidates.data()))?;
    let mut rec = engine.record("ridges");
    let strong = record_strong(engine, &mut rec, &level_refs, &candidates_buffer, pixels, p)?;
    Ok(super::thinning::on_device(engine, rec, &strong, width, height, false)?.mask)
}

/// Records `ridge_candidates` on the device: `classes` (u32 class per pixel) and
/// `garment` (u32 mask), `pixels` values each; returns the u32 candidate mask.
pub(crate) fn record_candidates(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    classes: &DeviceBuffer,
    garment: &DeviceBuffer,
    pixels: usize,
    p: &RidgeParams,
) -> Result<DeviceBuffer> {
    check_params(p)?;
    check_buffer("class map", classes, pixels)?;
    check_buffer("garment mask", garment, pixels)?;
    let pipeline = engine.pipeline(&SHADER, "candidates_pass")?;
    let out = engine.storage(pixels as u64 * 4)?;
    let [groups_x, groups_y, row_stride] = engine.linear_dispatch(pixels, WORKGROUP_SIZE);
    let params = RidgeShaderParams {
        pixel_count: pixels as u32,
        row_stride,
        class_bits: p.classes.iter().fold(0, |bits, &c| bits | 1 << c),
        level_count: 0,
        thresholds: [0; 8],
    };
    rec.dispatch(&pipeline, Some(&params), &[classes, garment, &out], [groups_x, groups_y, 1])?;
    Ok(out)
}

/// Records the multi-scale thresholds on the device: pixels of `candidates` (u32 mask)
/// where some `k2_levels[l]` (f32, NaN = not evaluated) is a strong ridge at
/// `p.thresholds[l]`; returns the u32 mask before thinning. Up to `p.thresholds.len()`
/// levels, `pixels` values each.
pub(crate) fn record_strong(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    k2_levels: &[&DeviceBuffer],
    candidates: &DeviceBuffer,
    pixels: usize,
    p: &RidgeParams,
) -> Result<DeviceBuffer> {
    check_params(p)?;
    check_levels(k2_levels.len(), p)?;
    check_buffer("candidate mask", candidates, pixels)?;
    for (l, k2) in k2_levels.iter().enumerate() {
        check_buffer(&format!("k2 level {l}"), k2, pixels)?;
    }
    let pipeline = engine.pipeline(&SHADER, "strong_ridges")?;
    let out = engine.storage(pixels as u64 * 4)?;
    let [groups_x, groups_y, row_stride] = engine.linear_dispatch(pixels, WORKGROUP_SIZE);
    let mut thresholds = [0u32; 8];
    for (slot, &t) in thresholds.iter_mut().zip(&p.thresholds) {
        *slot = f32_floor_bound(t).to_bits();
    }
    let params = RidgeShaderParams {
        pixel_count: pixels as u32,
        row_stride,
        class_bits: 0,
        level_count: k2_levels.len() as u32,
        thresholds,
    };
    // Unused level bindings get the candidates (any buffer long enough; never read).
    let mut bindings = vec![candidates];
    bindings.extend((0..MAX_LEVELS).map(|l| k2_levels.get(l).copied().unwrap_or(candidates)));
    bindings.push(&out);
    rec.dispatch(&pipeline, Some(&params), &bindings, [groups_x, groups_y, 1])?;
    Ok(out)
}

fn check_params(p: &RidgeParams) -> Result<()> {
    p.validate().map_err(Error::parameter)
}

fn check_levels(levels: usize, p: &RidgeParams) -> Result<()> {
    if levels > p.thresholds.len() {
        return Err(Error::input(format!(
            "{levels} k2 levels but only {} ridge thresholds",
            p.thresholds.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_bound_decides_like_f64() {
        for bound in [0.0, 0.03, 0.025, 0.02, 1e-3, 1.0 / 3.0, -0.1, 1e-45, 1e300, -1e-300] {
            let t = f32_floor_bound(bound);
            assert!(t as f64 <= bound, "{bound}");
            let up = if t >= 0.0 {
                f32::from_bits(t.to_bits() + 1)
            } else {
                f32::from_bits(t.to_bits() - 1)
            };
            assert!(t == f32::MAX || up as f64 > bound, "{bound}");
        }
    }
}
