//! Distance transform stage: GPU twin of `kernels_ref::distance_transform` (nearest feature
//! pixel of every pixel, Felzenszwalb & Huttenlocher), index for index identical.
//!
//! The CPU's two separable passes map onto three dispatches (shaders/distance_transform.wgsl):
//! one invocation per column runs the CPU's downward/upward sweeps (nearest feature row, the
//! row above winning ties), one invocation per row builds the CPU's lower envelope of
//! parabolas with the same pops, and one invocation per pixel finds the parabola the CPU's
//! argmin scan stops at by binary search (the envelope's starts are strictly increasing, so
//! the scan's predicate is monotone and both stop at the same one). The arithmetic is integer
//! and exact (the CPU's i64 cross products on two i32 limbs), so the GPU takes every decision
//! the CPU takes, ties included.
//!
//! `nearest_feature_for` on the CPU crops to the bounding box of both masks first; the shader
//! computes that box with atomics in the column pass and the row pass leaves `u32::MAX`
//! outside it. Inside the box the crop changes nothing: no feature lies outside it, and the
//! exact comparisons are invariant under the shift of origin.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::{check_buffer, to_words};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::distance_transform::NearestFeature;
use kernels_ref::grid::{Grid, Mask};

const SHADER: Shader = wgsl_shader!("distance_transform");
/// The column and envelope passes use 64-wide workgroups over columns / rows; the argmin
/// pass 16 x 16 over pixels.
const WORKGROUP: usize = 64;
const TILE: usize = 16;
/// Largest side the shader's i32 arithmetic keeps exact (squared coordinates below 2^29,
/// denominators below 2^15).
pub(crate) const MAX_DISTANCE_TRANSFORM_SIDE: usize = 16384;
/// Largest side on a software adapter: lavapipe stops any invocation after ~32K loop
/// iterations in all (measured: the last pixels of a 16384-px row were never written), and
/// the envelope pass loops up to ~3 times per column of its row.
pub(crate) const MAX_SOFTWARE_SIDE: usize = 8192;

/// The shader's uniform block (`Params` in shaders/distance_transform.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DistanceParams {
    width: u32,
    height: u32,
    use_bbox: u32,
    padding: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", DistanceParams {
    width, height, use_bbox,
});

/// Records `kernels_ref::distance_transform::nearest_feature_for` on device masks (one u32
/// per pixel, non-zero = set): for every pixel of the bounding box of `features | queries`
/// the linear index `y * width + x` of its nearest feature pixel, `u32::MAX` outside the
/// box or where there is no feature (the CPU's `Grid<u32>` layout, row-major).
pub(crate) fn record_nearest_feature_for(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    features: &DeviceBuffer,
    queries: &DeviceBuffer,
    width: usize,
    height: usize,
) -> Result<DeviceBuffer> {
    record_nearest(engine, rec, features, Some(queries), width, height)
}

/// Records `kernels_ref::distance_transform::nearest_feature`'s `nearest` map of a device
/// mask: the nearest feature index of every pixel (`u32::MAX`: no feature at all).
pub(crate) fn record_nearest_feature(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    features: &DeviceBuffer,
    width: usize,
    height: usize,
) -> Result<DeviceBuffer> {
    record_nearest(engine, rec, features, None, width, height)
}

fn record_nearest(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    features: &DeviceBuffer,
    queries: Option<&DeviceBuffer>,
    width: usize,
    height: usize,
) -> Result<DeviceBuffer> {
    let pixels = width * height;
    if pixels == 0 {
        return Err(Error::input(format!("empty {width}x{height} image")));
    }
    let max_side =
        if engine.is_software() { MAX_SOFTWARE_SIDE } else { MAX_DISTANCE_TRANSFORM_SIDE };
    if width > max_side || height > max_side {
        return Err(Error::limits(format!(
            "{width}x{height} image: the GPU distance transform on {} takes up to \
             {max_side} px a side",
            engine.adapter_name()
        )));
    }
    check_buffer("features", features, pixels)?;
    if let Some(q) = queries {
        check_buffer("queries", q, pixels)?;
    }
    let params = DistanceParams {
        width: width as u32,
        height: height as u32,
        use_bbox: queries.is_some() as u32,
        padding: 0,
    };
    let rows = engine.storage(pixels as u64 * 4)?;
    let stack = engine.storage(pixels as u64 * 8)?;
    let counts = engine.storage(height as u64 * 4)?;
    let ends = engine.storage(pixels as u64 * 4)?;
    let nearest = engine.storage(pixels as u64 * 4)?;
    let bbox = engine.upload(&[u32::MAX, u32::MAX, 0, 0])?;
    let columns = engine.pipeline(&SHADER, "columns")?;
    let envelope = engine.pipeline(&SHADER, "envelope")?;
    let argmin = engine.pipeline(&SHADER, "argmin")?;
    // Without queries the features stand in for them (read-only, ignored by the shader).
    let queries = queries.unwrap_or(features);
    rec.dispatch(
        &columns,
        Some(&params),
        &[features, queries, &rows, &bbox],
        [width.div_ceil(WORKGROUP) as u32, 1, 1],
    )?;
    rec.dispatch(
        &envelope,
        Some(&params),
        &[&rows, &bbox, &stack, &counts, &ends],
        [height.div_ceil(WORKGROUP) as u32, 1, 1],
    )?;
    rec.dispatch(
        &argmin,
        Some(&params),
        &[&rows, &bbox, &stack, &counts, &ends, &nearest],
        [width.div_ceil(TILE) as u32, height.div_ceil(TILE) as u32, 1],
    )?;
    Ok(nearest)
}

/// GPU twin of `kernels_ref::distance_transform::nearest_feature_for`: identical indices.
pub fn nearest_feature_for(
    engine: &GpuEngine,
    features: &Mask,
    queries: &Mask,
) -> Result<Grid<u32>> {
    let (w, h) = (features.width(), features.height());
    if !queries.same_shape(features) {
        return Err(Error::input(format!(
            "queries mask is {}x{}, features mask is {w}x{h}",
            queries.width(),
            queries.height()
        )));
    }
    if w * h == 0 {
        return Ok(Grid::new(w, h, u32::MAX));
    }
    let f = engine.upload(&to_words(features.data()))?;
    let q = engine.upload(&to_words(queries.data()))?;
    let mut rec = engine.record("nearest_feature_for");
    let out = record_nearest_feature_for(engine, &mut rec, &f, &q, w, h)?;
    let k = rec.read(&out)?;
    Ok(Grid::from_vec(w, h, rec.finish()?.u32(k)))
}

/// GPU twin of `kernels_ref::distance_transform::nearest_feature`: identical `nearest`;
/// `dist2` follows from it on the host, with the CPU's arithmetic.
pub fn nearest_feature(engine: &GpuEngine, features: &Mask) -> Result<NearestFeature> {
    let (w, h) = (features.width(), features.height());
    if w * h == 0 {
        let dist2 = Grid::new(w, h, f32::INFINITY);
        return Ok(NearestFeature { dist2, nearest: Grid::new(w, h, u32::MAX) });
    }
    let f = engine.upload(&to_words(features.data()))?;
    let mut rec = engine.record("nearest_feature");
    let out = record_nearest_feature(engine, &mut rec, &f, w, h)?;
    let k = rec.read(&out)?;
    let nearest = Grid::from_vec(w, h, rec.finish()?.u32(k));
    let dist2 = Grid::from_fn(w, h, |x, y| match nearest[(x, y)] {
        u32::MAX => f32::INFINITY,
        n => {
            let (fx, fy) = (n as usize % w, n as usize / w);
            let d2 = (fx.abs_diff(x) as i64).pow(2) + (fy.abs_diff(y) as i64).pow(2);
            d2 as f32
        }
    });
    Ok(NearestFeature { dist2, nearest })
}
