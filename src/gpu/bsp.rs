//! BSP stage: the 5 x 5 cubic B-spline patch descriptors of a height map around subsampled
//! ridge pixels, GPU twin of `kernels_ref::bsp::bsp_descriptors`.
//!
//! Centre selection (`subsample_centres`, `cap_indices`) stays on the host: it is a cheap scan
//! of the ridge mask whose order defines the output. Every patch solve of a frame runs in one
//! dispatch (one workgroup per centre; several dispatches when the outputs exceed one storage
//! binding), reading the height map and the usable mask where earlier stages left them.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::bsp::{
    cap_indices, clamped_cubic_basis, subsample_centres, BspDescriptors, BspParams,
    IncompletePatch, PatchOperator, BASIS, CONTROLS, MAX_CONTROL_OVERSHOOT, MIN_PIVOT_RATIO,
};
use kernels_ref::grid::{Grid, Mask};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// Double-float refinement steps of a weighted solve: each shrinks the error by about
/// cond(A^T W A) * 6e-8; two reach f32 output rounding (~2e-6 relative) on the random and CTU
/// windows of the conformance tests.
const REFINE_WEIGHTED: u32 = 2;
/// Refinement steps of a complete window: the f32 operator alone leaves ~1e-5 mm on 50 mm of
/// relief, at the absolute tolerance; one step brings it to ~1e-6.
const REFINE_COMPLETE: u32 = 1;

const SHADER: Shader = wgsl_shader!("bsp");

/// The shader's uniform block (`Params` in shaders/bsp.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct BspShaderParams {
    width: u32,
    height: u32,
    patch_size: u32,
    patch_count: u32,
    groups_x: u32,
    min_used: u32,
    weighted: u32,
    refine_weighted: u32,
    refine_complete: u32,
    min_pivot_ratio: f32,
    max_overshoot: f32,
    /// Always 0 (opaque() in the shader).
    zero_bits: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", BspShaderParams {
    width, height, patch_size, patch_count, groups_x, min_used, weighted, refine_weighted,
    refine_complete, min_pivot_ratio, max_overshoot, zero_bits,
});

/// What the fit of one centre gave (the `Fit` of `kernels_ref::bsp`, with the reason).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PatchStatus {
    /// Complete window, fitted by the precomputed operator: kept.
    Complete,
    /// Window with unusable pixels, refitted with 0/1 weights: kept.
    Weighted,
    /// The window leaves the image: skipped.
    Outside,
    /// Incomplete window under `IncompletePatch::Skip`: skipped.
    Incomplete,
    /// Fewer usable pixels than `min_valid_fraction` (or than 25): skipped.
    TooFew,
    /// Weighted normal equations not positive definite or a pivot below the ratio: skipped.
    Singular,
    /// A weighted fit's control overshoots the used heights' range: skipped.
    Implausible,
}

impl PatchStatus {
    fn from_code(code: u32) -> Result<Self> {
        use PatchStatus::*;
        Ok(match code {
            0 => Complete,
            1 => Weighted,
            2 => Outside,
            3 => Incomplete,
            4 => TooFew,
            5 => Singular,
            6 => Implausible,
            _ => return Err(Error::device(format!("GPU BSP stage returned status {code}"))),
        })
    }

    /// True when the patch gives a descriptor.
    pub fn is_kept(self) -> bool {
        matches!(self, PatchStatus::Complete | PatchStatus::Weighted)
    }
}

/// One centre's fit as the GPU made it.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchFit {
    pub status: PatchStatus,
    /// Centred control heights (meaningful when [`PatchStatus::is_kept`]).
    pub descriptor: [f32; CONTROLS],
    /// Weighted fits: smallest Cholesky pivot / largest diagonal entry (refused at <= 1e-10).
    pub pivot_ratio: f32,
    /// Weighted fits: how far the worst control lies outside the used range, in units of the
    /// allowed slack (refused above 1).
    pub overshoot: f32,
}

/// One dispatch's outputs: centres `first .. first + count` of the recorded list.
pub(crate) struct BspPatchChunk {
    pub first: usize,
    pub count: usize,
    /// `count * 25` f32: the centred controls.
    pub descriptors: DeviceBuffer,
    /// `count` u32: the `PatchStatus` codes (0 complete, 1 weighted, 2.. skipped).
    pub status: DeviceBuffer,
    /// `count` pairs of f32: pivot ratio and overshoot (see [`PatchFit`]).
    pub margins: DeviceBuffer,
    /// The chunk's centres, `count` pairs of u32.
    centres: DeviceBuffer,
}

/// The stage's outputs on the device, in centre order over the chunks.
pub(crate) struct BspPatchBuffers {
    pub chunks: Vec<BspPatchChunk>,
}

/// The complete-window operator of one patch size, as the shader reads it.
struct HostOperator {
    /// `P*P` pixels x 25 weights, pixel-major: `PatchOperator`'s f64 values rounded to f32.
    weights: Vec<f32>,
    /// `P` samples x (5 basis values in f32, then their f64 rounding errors).
    axis: Vec<f32>,
}

/// Operators by patch size, built once per process (~20 ms for P = 35).
fn host_operator(patch_size: usize) -> Result<Arc<HostOperator>> {
    static CACHE: OnceLock<Mutex<HashMap<usize, Arc<HostOperator>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(op) = cache.lock().unwrap_or_else(|e| e.into_inner()).get(&patch_size) {
        return Ok(Arc::clone(op));
    }
    let op = PatchOperator::new(patch_size).map_err(Error::parameter)?;
    let pixels = patch_size * patch_size;
    debug_assert_eq!(op.weights().len(), pixels * CONTROLS);
    let weights: Vec<f32> = op.weights().iter().map(|&w| w as f32).collect();
    let denom = (patch_size - 1) as f64;
    let mut axis = Vec::with_capacity(patch_size * 2 * BASIS);
    for i in 0..patch_size {
        let b = clamped_cubic_basis(i as f64 / denom);
        axis.extend(b.map(|v| v as f32));
        axis.extend(b.map(|v| (v - (v as f32) as f64) as f32));
    }
    let op = Arc::new(HostOperator { weights, axis });
    cache.lock().unwrap_or_else(|e| e.into_inner()).insert(patch_size, Arc::clone(&op));
    Ok(op)
}

fn check_params(p: &BspParams) -> Result<()> {
    p.validate().map_err(|e| Error::parameter(format!("BSP: {e}")))?;
    if p.patch_size > u16::MAX as usize {
        return Err(Error::limits(format!("BSP patch_size {} is too large", p.patch_size)));
    }
    Ok(())
}

/// The smallest used-pixel count that passes `(used as f64) < f * P^2 || used < 25` (the
/// CPU's refusal), so that the shader decides on integers exactly as the CPU does.
fn min_used_pixels(p: &BspParams) -> u32 {
    let bound = p.min_valid_fraction * (p.patch_size * p.patch_size) as f64;
    // Integers below 2^53 are exact in f64: ceil gives the first n with !(n < bound).
    (bound.ceil() as u32).max(CONTROLS as u32)
}

/// BSP descriptors of `height` (mm) around the ridge pixels, equal to
/// `kernels_ref::bsp::bsp_descriptors` within f32 rounding: same centres, counts and
/// descriptors, except weighted windows whose refusal sits on a threshold (pivot ratio
/// near 1e-10, where f32 cannot resolve it, or a control on the overshoot bound).
///
/// Unlike the CPU twin (which returns an empty result), invalid parameters are an
/// [`Error::Parameter`] and masks of another size an [`Error::Input`].
pub fn descriptors(
    engine: &GpuEngine,
    height: &Grid<f32>,
    usable: &Mask,
    ridges: &Mask,
    p: &BspParams,
) -> Result<BspDescriptors> {
    check_params(p)?;
    check_shapes(height, usable)?;
    check_shapes(height, ridges)?;
    let flags: Vec<u32> = usable.data().iter().map(|&u| u as u32).collect();
    let (heights, usable) = (engine.upload(height.data())?, engine.upload(&flags)?);
    descriptors_on_device(engine, &heights, &usable, height.width(), height.height(), ridges, p)
}

/// [`descriptors`] of a height map and usable mask already on the device
/// (`width * height_px` f32 and u32); centres come from `ridges` on the host. Submits and
/// waits.
pub(crate) fn descriptors_on_device(
    engine: &GpuEngine,
    heights: &DeviceBuffer,
    usable: &DeviceBuffer,
    width: usize,
    height_px: usize,
    ridges: &Mask,
    p: &BspParams,
) -> Result<BspDescriptors> {
    check_params(p)?;
    let all = subsample_centres(ridges, p.stride);
    let kept: Vec<(u32, u32)> =
        cap_indices(all.len(), p.max_patches, p.seed).into_iter().map(|k| all[k]).collect();
    let fits = patch_fits_on_device(engine, heights, usable, width, height_px, &kept, p)?;
    let mut out = BspDescriptors { candidates: all.len(), ..Default::default() };
    for (centre, fit) in kept.into_iter().zip(fits) {
        match fit.status {
            PatchStatus::Complete | PatchStatus::Weighted => {
                out.weighted += (fit.status == PatchStatus::Weighted) as usize;
                out.descriptors.push(fit.descriptor);
                out.centres.push(centre);
            }
            _ => out.skipped += 1,
        }
    }
    Ok(out)
}

/// The fit of each of `centres` (x, y), skipped ones included, with how close the weighted
/// fits came to a refusal threshold.
pub fn patch_fits(
    engine: &GpuEngine,
    height: &Grid<f32>,
    usable: &Mask,
    centres: &[(u32, u32)],
    p: &BspParams,
) -> Result<Vec<PatchFit>> {
    check_params(p)?;
    check_shapes(height, usable)?;
    if centres.is_empty() {
        return Ok(Vec::new());
    }
    let flags: Vec<u32> = usable.data().iter().map(|&u| u as u32).collect();
    let (heights, usable) = (engine.upload(height.data())?, engine.upload(&flags)?);
    patch_fits_on_device(engine, &heights, &usable, height.width(), height.height(), centres, p)
}

/// The fits of `centres` on maps already on the device; submits and waits.
fn patch_fits_on_device(
    engine: &GpuEngine,
    heights: &DeviceBuffer,
    usable: &DeviceBuffer,
    w: usize,
    h: usize,
    centres: &[(u32, u32)],
    p: &BspParams,
) -> Result<Vec<PatchFit>> {
    if centres.is_empty() {
        return Ok(Vec::new());
    }
    let mut rec = engine.record("bsp");
    let out = record_patches(engine, &mut rec, heights, usable, w, h, centres, p)?;
    let mut reads = Vec::with_capacity(out.chunks.len());
    for chunk in &out.chunks {
        reads.push([
            rec.read(&chunk.descriptors)?,
            rec.read(&chunk.status)?,
            rec.read(&chunk.margins)?,
        ]);
    }
    let back = rec.finish()?;
    let mut fits = Vec::with_capacity(centres.len());
    for (chunk, [d, s, m]) in out.chunks.iter().zip(reads) {
        debug_assert_eq!(chunk.first, fits.len());
        let (descriptors, status, margins) = (back.f32(d), back.u32(s), back.f32(m));
        for (k, &code) in status.iter().enumerate().take(chunk.count) {
            let mut descriptor = [0.0f32; CONTROLS];
            descriptor.copy_from_slice(&descriptors[k * CONTROLS..(k + 1) * CONTROLS]);
            fits.push(PatchFit {
                status: PatchStatus::from_code(code)?,
                descriptor,
                pivot_ratio: margins[2 * k],
                overshoot: margins[2 * k + 1],
            });
        }
    }
    Ok(fits)
}

/// Records the patch fits of `centres` on a height map (`width * height_px` f32, NaN = no
/// value) and usable mask (u32 per pixel) already on the device. Outputs per centre: the
/// 25 centred controls, a status code and the two margins (see [`BspPatchChunk`]); a
/// centre is kept when its status is 0 or 1, as `bsp_descriptors` keeps its fit.
#[allow(clippy::too_many_arguments)]
pub(crate) fn record_patches(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    height: &DeviceBuffer,
    usable: &DeviceBuffer,
    width: usize,
    height_px: usize,
    centres: &[(u32, u32)],
    p: &BspParams,
) -> Result<BspPatchBuffers> {
    check_params(p)?;
    let pixels = width
        .checked_mul(height_px)
        .filter(|&n| n <= u32::MAX as usize)
        .ok_or_else(|| Error::limits(format!("image {width} x {height_px} is too large")))?;
    for (name, buffer) in [("height map", height), ("usable mask", usable)] {
        if buffer.len() < (pixels * 4) as u64 {
            return Err(Error::device(format!(
                "BSP {name} holds {} bytes, expected {width} x {height_px} x 4",
                buffer.len()
            )));
        }
    }
    if let Some(&(x, y)) =
        centres.iter().find(|&&(x, y)| x as usize >= width || y as usize >= height_px)
    {
        return Err(Error::input(format!(
            "BSP centre ({x}, {y}) outside the {width} x {height_px} image"
        )));
    }
    let ps = p.patch_size;
    // No window fits: every centre is Outside and the operator is never read.
    let fits_image = ps <= width && ps <= height_px;
    let (weights, axis) = if fits_image && !centres.is_empty() {
        let op = host_operator(ps)?;
        (engine.upload(&op.weights)?, engine.upload(&op.axis)?)
    } else {
        (engine.zeroed(4 * CONTROLS as u64)?, engine.zeroed(4 * (ps * 2 * BASIS) as u64)?)
    };
    let pipeline = engine.pipeline(&SHADER, "main")?;
    let per_chunk = (engine.max_chunk_pixels / CONTROLS).max(1);
    let mut chunks = Vec::new();
    for first in (0..centres.len()).step_by(per_chunk) {
        let count = per_chunk.min(centres.len() - first);
        let flat: Vec<u32> =
            centres[first..first + count].iter().flat_map(|&(x, y)| [x, y]).collect();
        let chunk = BspPatchChunk {
            first,
            count,
            descriptors: engine.storage((count * CONTROLS * 4) as u64)?,
            status: engine.storage((count * 4) as u64)?,
            margins: engine.storage((count * 8) as u64)?,
            centres: engine.upload(&flat)?,
        };
        let [groups_x, groups_y, _] = engine.linear_dispatch(count, 1);
        let params = BspShaderParams {
            width: width as u32,
            height: height_px as u32,
            patch_size: ps as u32,
            patch_count: count as u32,
            groups_x,
            min_used: min_used_pixels(p),
            weighted: (p.incomplete == IncompletePatch::Weighted) as u32,
            refine_weighted: REFINE_WEIGHTED,
            refine_complete: REFINE_COMPLETE,
            min_pivot_ratio: MIN_PIVOT_RATIO as f32,
            max_overshoot: MAX_CONTROL_OVERSHOOT as f32,
            zero_bits: 0,
        };
        let bindings = [
            height,
            usable,
            &weights,
            &axis,
            &chunk.centres,
            &chunk.descriptors,
            &chunk.status,
            &chunk.margins,
        ];
        rec.dispatch(&pipeline, Some(&params), &bindings, [groups_x, groups_y, 1])?;
        chunks.push(chunk);
    }
    Ok(BspPatchBuffers { chunks })
}

fn check_shapes<T, U>(a: &Grid<T>, b: &Grid<U>) -> Result<()> {
    if !a.same_shape(b) {
        return Err(Error::input(format!(
            "BSP mask is {}x{} but the height map is {}x{}",
            b.width(),
            b.height(),
            a.width(),
            a.height()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_used_matches_the_cpu_comparison() {
        for (size, f) in [(35usize, 0.6), (5, 0.6), (7, 1.0), (9, 0.1), (11, 0.3333)] {
            let p = BspParams { patch_size: size, min_valid_fraction: f, ..Default::default() };
            let n = min_used_pixels(&p) as usize;
            let refused = |used: usize| (used as f64) < f * (size * size) as f64 || used < 25;
            assert!(!refused(n), "{size} {f}");
            assert!(n == 0 || refused(n - 1), "{size} {f}");
        }
    }
}
