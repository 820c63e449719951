//! Bag-of-features stage: hard-assignment histogram of a frame's descriptors over a codebook,
//! GPU twin of `crate::encoding::{bof_histogram, bof_encode}`.
//!
//! One invocation per descriptor finds its nearest atom with the CPU's f32 distance (same
//! lane order, bit for bit on IEEE f32 without fused multiply-add; ties to the lowest
//! index) and counts it with a u32 `atomicAdd`, so the counts equal the CPU's. A one-workgroup
//! pass normalises them in f32 (the CPU divides in f64 and rounds: L1 agrees to the last
//! bit for counts below 2^24, L2 to a few ulp).

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::llc::{check_device_descriptors, DeviceDescriptors, GpuCodebook};
use crate::encoding::kmeans::check_descriptors;
use crate::encoding::BofNorm;
use crate::error::Result;
use bytemuck::{Pod, Zeroable};

const SHADER: Shader = wgsl_shader!("bof");
const WORKGROUP_SIZE: usize = 64;

/// The shader's uniform block (`Params` in shaders/bof.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct BofParamsBlock {
    n: u32,
    dim: u32,
    atoms: u32,
    row_stride: u32,
    norm: u32,
    /// Always 1.0 (see `one` in the shader).
    one: f32,
    use_status: u32,
    padding: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", BofParamsBlock {
    n, dim, atoms, row_stride, norm, one, use_status,
});

/// The outputs of [`GpuEngine::record_bof_encode`] on the device.
pub(crate) struct BofBuffers {
    /// K u32: descriptors per nearest atom.
    pub counts: DeviceBuffer,
    /// K f32: the counts normalised as asked.
    pub normalised: DeviceBuffer,
    /// Bound where a chunk has no status; kept until the recording ran.
    _placeholder: DeviceBuffer,
}

/// Descriptors (row-major, `codebook.dim()` values each) per nearest atom, equal to
/// [`crate::encoding::bof_histogram`].
///
/// Errors: [`Error::Input`](crate::error::Error::Input) when the length is not a multiple
/// of the dimension or a value is NaN or infinite;
/// [`Error::Limits`](crate::error::Error::Limits) when the descriptors exceed one storage
/// binding.
pub fn histogram(
    engine: &GpuEngine,
    codebook: &GpuCodebook,
    descriptors: &[f32],
) -> Result<Vec<u64>> {
    let n = check_descriptors(descriptors, codebook.dim(), "GPU bag of features")?;
    let uploaded = engine.upload(descriptors)?;
    let chunk = DeviceDescriptors { descriptors: &uploaded, n, status: None };
    let mut rec = engine.record("bof");
    let out = record_encode(engine, &mut rec, codebook, &[chunk], BofNorm::L1)?;
    let counts = rec.read(&out.counts)?;
    Ok(rec.finish()?.u32(counts).into_iter().map(u64::from).collect())
}

/// The normalised hard-assignment histogram (K values) like
/// [`crate::encoding::bof_encode`]; all zeros for no descriptors.
///
/// Errors: as [`GpuEngine::bof_histogram`].
pub fn encode(
    engine: &GpuEngine,
    codebook: &GpuCodebook,
    descriptors: &[f32],
    norm: BofNorm,
) -> Result<Vec<f32>> {
    let n = check_descriptors(descriptors, codebook.dim(), "GPU bag of features")?;
    let uploaded = engine.upload(descriptors)?;
    let chunk = DeviceDescriptors { descriptors: &uploaded, n, status: None };
    let mut rec = engine.record("bof");
    let out = record_encode(engine, &mut rec, codebook, &[chunk], norm)?;
    let normalised = rec.read(&out.normalised)?;
    Ok(rec.finish()?.f32(normalised))
}

/// Records the stage on a frame's descriptors already on the device, in one or more
/// chunks (e.g. the BSP stage's, with its status buffers), and returns the counts and the
/// normalised histogram of all their used rows, filled once `rec` has run.
pub(crate) fn record_encode(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    codebook: &GpuCodebook,
    chunks: &[DeviceDescriptors<'_>],
    norm: BofNorm,
) -> Result<BofBuffers> {
    for chunk in chunks {
        check_device_descriptors(chunk, codebook.dim(), "GPU bag of features")?;
    }
    let out = BofBuffers {
        counts: engine.storage((codebook.k() * 4) as u64)?,
        normalised: engine.storage((codebook.k() * 4) as u64)?,
        _placeholder: engine.storage(4)?,
    };
    rec.clear(&out.counts);
    let mut params = BofParamsBlock {
        n: 0,
        dim: codebook.dim() as u32,
        atoms: codebook.k() as u32,
        row_stride: 0,
        norm: match norm {
            BofNorm::L1 => 0,
            BofNorm::L2 => 1,
        },
        one: 1.0,
        use_status: 0,
        padding: 0,
    };
    let count = engine.pipeline(&SHADER, "count")?;
    for chunk in chunks.iter().filter(|c| c.n > 0) {
        let [groups_x, groups_y, row_stride] = engine.linear_dispatch(chunk.n, WORKGROUP_SIZE);
        params.n = chunk.n as u32;
        params.row_stride = row_stride;
        params.use_status = chunk.status.is_some() as u32;
        let bindings = [
            &out.counts,
            &out.normalised,
            &codebook.atoms,
            chunk.descriptors,
            chunk.status.unwrap_or(&out._placeholder),
        ];
        rec.dispatch(&count, Some(&params), &bindings, [groups_x, groups_y, 1])?;
    }
    let normalise = engine.pipeline(&SHADER, "normalise")?;
    rec.dispatch(&normalise, Some(&params), &[&out.counts, &out.normalised], [1, 1, 1])?;
    Ok(out)
}
