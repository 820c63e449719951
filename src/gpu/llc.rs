//! LLC stage: weighted locality-constrained linear coding of a frame's descriptors with sum
//! pooling and L2 normalisation, GPU twin of `crate::encoding::llc_encode`.
//!
//! The codebook goes to the device once ([`GpuEngine::upload_codebook`]) and serves every
//! frame. Each descriptor is coded by one invocation (k nearest atoms by the locality key,
//! the regularised k x k solve, coefficients summing to one); each workgroup of 64 sums its
//! codes per atom, and a last one-workgroup pass adds those partial sums and normalises. No
//! float atomics: the result is deterministic.
//!
//! Precision: the CPU works in f64 from the f32 inputs. Here distances are the CPU's f32
//! distances bit for bit (same lane order, squares rounded before they are added), so the
//! chosen atoms and their tie order agree, except where weighted keys tie to ~1e-7 (the f64
//! atom scales are rounded to f32). C and its Cholesky solve are f32: with beta = 1e-4 the
//! system's condition reaches ~1e4, and coefficients agree with the CPU's to ~1e-5 of the
//! code's largest coefficient (~1e-4 where duplicated atoms make C singular but for the
//! ridge); pooled codes to ~1e-5 L1 (see tests/gpu_conformance/llc.rs). A double-f32 C with
//! one step of iterative refinement was tried and dropped: WGSL cannot mark operations
//! exact, and lavapipe's compiler reassociates them (TwoSum of a computed pair came back 0,
//! of the same values uploaded exact), so the gain depended on the driver.

use std::sync::{Arc, Mutex};

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use crate::encoding::kmeans::check_descriptors;
use crate::encoding::{AtomWeighting, CheckedLlcParams, Codebook, LlcCode};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};

/// Most atoms per code the shader holds (`MAX_NEIGHBOURS` in shaders/llc.wgsl).
pub const GPU_MAX_NEIGHBOURS: usize = 8;
/// Descriptors per workgroup of the `encode` pass (`WORKGROUP` in the shader).
const WORKGROUP_SIZE: usize = 64;
const SHADER: Shader = wgsl_shader!("llc");

/// A [`Codebook`] on the device, made once by [`GpuEngine::upload_codebook`] and reused for
/// every frame (LLC and bag of features). Use it only with the engine that made it.
pub struct GpuCodebook {
    k: usize,
    dim: usize,
    /// K x dim f32, row-major.
    pub(crate) atoms: DeviceBuffer,
    populations: Vec<u64>,
    /// Ranking factors per weighting seen so far, uploaded on first use and kept (a few KB
    /// each) so that no recording can outlive the buffer it binds.
    scales: Mutex<Vec<(AtomWeighting, Arc<DeviceBuffer>)>>,
}

impl std::fmt::Debug for GpuCodebook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuCodebook({} atoms x {})", self.k, self.dim)
    }
}

impl GpuCodebook {
    /// Number of atoms K.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Values per atom (and per descriptor).
    pub fn dim(&self) -> usize {
        self.dim
    }
}

/// The shader's uniform block (`Params` in shaders/llc.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LlcParamsBlock {
    n: u32,
    dim: u32,
    atoms: u32,
    neighbours: u32,
    row_stride: u32,
    blocks: u32,
    write_codes: u32,
    beta: f32,
    /// Always 1.0 (see `one` in the shader).
    one: f32,
    block_offset: u32,
    row_offset: u32,
    use_status: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", LlcParamsBlock {
    n, dim, atoms, neighbours, row_stride, blocks, write_codes, beta, one, block_offset,
    row_offset, use_status,
});

/// A frame's descriptors on the device, in one or more buffers (the BSP stage leaves them in
/// chunks): the record_ variants of LLC and BoF take a list of these.
#[derive(Clone, Copy)]
pub(crate) struct DeviceDescriptors<'a> {
    /// `n` x dim f32, row-major; finite wherever the row is used.
    pub descriptors: &'a DeviceBuffer,
    /// Rows.
    pub n: usize,
    /// Optional u32 per row, the BSP stage's patch status: a row is used only when its status
    /// is 0 (complete) or 1 (weighted), as `bsp_descriptors` keeps it. None: every row.
    pub status: Option<&'a DeviceBuffer>,
}

/// Checks a chunk against the codebook's dimension and the u32 range of the shaders.
pub(crate) fn check_device_descriptors(
    chunk: &DeviceDescriptors<'_>,
    dim: usize,
    stage: &str,
) -> Result<()> {
    let fits = chunk.n.checked_mul(dim * 4).is_some_and(|b| b as u64 <= chunk.descriptors.len());
    let status_fits = chunk.status.is_none_or(|s| chunk.n as u64 * 4 <= s.len());
    if !fits || !status_fits || chunk.n >= u32::MAX as usize / dim.max(1) {
        return Err(Error::device(format!(
            "{stage}: {} descriptors of {dim} values do not fit a buffer of {} bytes (or their \
             status buffer)",
            chunk.n,
            chunk.descriptors.len()
        )));
    }
    Ok(())
}

/// The outputs of [`GpuEngine::record_llc_encode`] on the device.
pub(crate) struct LlcBuffers {
    /// K f32: the pooled, L2-normalised code.
    pub pooled: DeviceBuffer,
    /// n x k (atom u32, weight f32 bits) pairs, when asked for.
    pub codes: Option<DeviceBuffer>,
    /// Intermediate buffers the recorded passes use: kept until the caller drops the
    /// outputs (after the recording ran), so the pool cannot hand them to a buffer that a
    /// submission before this one fills (e.g. `engine.zeroed`).
    _scratch: Vec<DeviceBuffer>,
}

/// Uploads `codebook`'s atoms once; the populations stay on the host for the weights.
pub fn upload_codebook(engine: &GpuEngine, codebook: &Codebook) -> Result<GpuCodebook> {
    if codebook.k() > u32::MAX as usize / codebook.dim().max(1) {
        return Err(Error::limits(format!("codebook of {} atoms is too large", codebook.k())));
    }
    Ok(GpuCodebook {
        k: codebook.k(),
        dim: codebook.dim(),
        atoms: engine.upload(codebook.atoms())?,
        populations: codebook.populations().to_vec(),
        scales: Mutex::new(Vec::new()),
    })
}

/// The L2-normalised sum of the LLC codes of `descriptors` (row-major, `codebook.dim()`
/// values each): K values, like [`crate::encoding::llc_encode`]; all zeros for no
/// descriptors.
///
/// Errors: [`Error::Parameter`] when k exceeds K or [`GPU_MAX_NEIGHBOURS`];
/// [`Error::Input`] when the length is not a multiple of the dimension or a value is NaN
/// or infinite; [`Error::Limits`] when the descriptors exceed one storage binding.
pub fn encode(
    engine: &GpuEngine,
    codebook: &GpuCodebook,
    params: &CheckedLlcParams,
    descriptors: &[f32],
) -> Result<Vec<f32>> {
    check_neighbours(params, codebook)?;
    let n = check_descriptors(descriptors, codebook.dim, "GPU LLC")?;
    let uploaded = engine.upload(descriptors)?;
    let chunk = DeviceDescriptors { descriptors: &uploaded, n, status: None };
    let mut rec = engine.record("llc");
    let out = record_encode(engine, &mut rec, codebook, params, &[chunk], false)?;
    let pooled = rec.read(&out.pooled)?;
    Ok(rec.finish()?.f32(pooled))
}

/// Every descriptor's code (atoms by increasing key, coefficients summing to one), like
/// [`crate::encoding::llc_code`] on each row; the coefficients are the shader's f32.
/// For inspection and tests: [`GpuEngine::llc_encode`] does not read them back.
///
/// Errors: as [`GpuEngine::llc_encode`].
pub fn codes(
    engine: &GpuEngine,
    codebook: &GpuCodebook,
    params: &CheckedLlcParams,
    descriptors: &[f32],
) -> Result<Vec<LlcCode>> {
    check_neighbours(params, codebook)?;
    let n = check_descriptors(descriptors, codebook.dim, "GPU LLC")?;
    let uploaded = engine.upload(descriptors)?;
    let chunk = DeviceDescriptors { descriptors: &uploaded, n, status: None };
    let mut rec = engine.record("llc codes");
    let out = record_encode(engine, &mut rec, codebook, params, &[chunk], true)?;
    let codes = out.codes.as_ref().map(|codes| rec.read(codes)).transpose()?;
    let back = rec.finish()?;
    let pairs = codes.map(|c| back.u32(c)).unwrap_or_default();
    let k = params.neighbours();
    Ok(pairs
        .chunks_exact(2 * k)
        .take(n)
        .map(|code| LlcCode {
            atoms: code.chunks_exact(2).map(|p| p[0] as usize).collect(),
            coefficients: code.chunks_exact(2).map(|p| f32::from_bits(p[1]) as f64).collect(),
        })
        .collect())
}

/// Records the stage on a frame's descriptors already on the device, in one or more
/// chunks (e.g. the BSP stage's, with its status buffers), and returns the pooled code of
/// all their used rows (and, with `write_codes`, every row's k (atom, weight bits) pairs
/// in chunk order, `NO_ATOM = u32::MAX` pairs for unused rows), filled once `rec` has run.
pub(crate) fn record_encode(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    codebook: &GpuCodebook,
    params: &CheckedLlcParams,
    chunks: &[DeviceDescriptors<'_>],
    write_codes: bool,
) -> Result<LlcBuffers> {
    check_neighbours(params, codebook)?;
    for chunk in chunks {
        check_device_descriptors(chunk, codebook.dim, "GPU LLC")?;
    }
    let k = params.neighbours();
    let rows: usize = chunks.iter().map(|c| c.n).sum();
    let blocks: usize = chunks.iter().map(|c| c.n.div_ceil(WORKGROUP_SIZE)).sum();
    if rows >= u32::MAX as usize / k || blocks >= u32::MAX as usize / codebook.k {
        return Err(Error::limits(format!("GPU LLC: {rows} descriptors are too many")));
    }
    let partials = engine.storage((blocks.max(1) * codebook.k * 4) as u64)?;
    let pooled = engine.storage((codebook.k * 4) as u64)?;
    let codes =
        if write_codes { Some(engine.storage((rows.max(1) * k * 8) as u64)?) } else { None };
    // Placeholder bindings for what is not wanted (the shader never touches them); two, as
    // one buffer cannot be bound both read-write and read-only in a dispatch.
    let no_codes = engine.storage(8)?;
    let no_status = engine.storage(4)?;
    let codes_binding = codes.as_ref().unwrap_or(&no_codes);
    let scales = scales_for(engine, codebook, params.weighting())?;
    let encode = engine.pipeline(&SHADER, "encode")?;
    let mut block = LlcParamsBlock {
        n: 0,
        dim: codebook.dim as u32,
        atoms: codebook.k as u32,
        neighbours: k as u32,
        row_stride: 0,
        blocks: blocks as u32,
        write_codes: write_codes as u32,
        beta: params.beta() as f32,
        one: 1.0,
        block_offset: 0,
        row_offset: 0,
        use_status: 0,
    };
    for chunk in chunks.iter().filter(|c| c.n > 0) {
        let [groups_x, groups_y, row_stride] = engine.linear_dispatch(chunk.n, WORKGROUP_SIZE);
        block.n = chunk.n as u32;
        block.row_stride = row_stride;
        block.use_status = chunk.status.is_some() as u32;
        let bindings = [
            &partials,
            &pooled,
            &codebook.atoms,
            scales.as_ref(),
            chunk.descriptors,
            codes_binding,
            chunk.status.unwrap_or(&no_status),
        ];
        rec.dispatch(&encode, Some(&block), &bindings, [groups_x, groups_y, 1])?;
        block.block_offset += chunk.n.div_ceil(WORKGROUP_SIZE) as u32;
        block.row_offset += chunk.n as u32;
    }
    let pool = engine.pipeline(&SHADER, "pool")?;
    rec.dispatch(&pool, Some(&block), &[&partials, &pooled], [1, 1, 1])?;
    Ok(LlcBuffers { pooled, codes, _scratch: vec![partials, no_codes, no_status] })
}

/// The device buffer of `weighting`'s ranking factors for `codebook`, made on first use.
fn scales_for(
    engine: &GpuEngine,
    codebook: &GpuCodebook,
    weighting: AtomWeighting,
) -> Result<Arc<DeviceBuffer>> {
    let mut cache = codebook.scales.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some((_, buffer)) = cache.iter().find(|(w, _)| *w == weighting) {
        return Ok(Arc::clone(buffer));
    }
    let scales: Vec<f32> =
        weighting.selection_scales(&codebook.populations).iter().map(|&s| s as f32).collect();
    let buffer = Arc::new(engine.upload(&scales)?);
    cache.push((weighting, Arc::clone(&buffer)));
    Ok(buffer)
}

fn check_neighbours(params: &CheckedLlcParams, codebook: &GpuCodebook) -> Result<()> {
    let k = params.neighbours();
    if k > codebook.k {
        return Err(Error::parameter(format!(
            "LLC: neighbours is {k}, more than the {} atoms of the codebook",
            codebook.k
        )));
    }
    if k > GPU_MAX_NEIGHBOURS {
        return Err(Error::parameter(format!(
            "GPU LLC: neighbours is {k}, the GPU path codes with at most {GPU_MAX_NEIGHBOURS} \
             atoms (use the CPU path)"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoding::{bof_histogram, llc_encode, BofNorm, LlcParams};

    fn values(n: usize, seed: u64) -> Vec<f32> {
        let mut state = seed;
        (0..n)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
            })
            .collect()
    }

    /// Two chunks with BSP-style status buffers: the pooled code and the BoF counts are
    /// those of the kept rows only (skipped rows hold NaN and are never read).
    #[test]
    fn chunks_with_status_pool_only_kept_rows() {
        let Some(engine) = crate::gpu::engine_for_tests() else { return };
        let dim = 25;
        let codebook = Codebook::new(dim, values(32 * dim, 1), (1..=32).collect()).unwrap();
        let gpu_codebook = upload_codebook(&engine, &codebook).unwrap();
        let params = LlcParams::new().check().unwrap();
        let mut kept = Vec::new();
        let mut uploads = Vec::new();
        for (n, seed) in [(100, 2), (70, 3)] {
            let mut rows = values(n * dim, seed);
            let status: Vec<u32> = (0..n as u32).map(|i| [0, 1, 2, 0, 3][i as usize % 5]).collect();
            for (row, &s) in rows.chunks_exact_mut(dim).zip(&status) {
                if s > 1 {
                    row.fill(f32::NAN);
                } else {
                    kept.extend_from_slice(row);
                }
            }
            uploads.push((engine.upload(&rows).unwrap(), engine.upload(&status).unwrap(), n));
        }
        let chunks: Vec<DeviceDescriptors<'_>> = uploads
            .iter()
            .map(|(d, s, n)| DeviceDescriptors { descriptors: d, n: *n, status: Some(s) })
            .collect();
        let mut rec = engine.record("test");
        let llc = record_encode(&engine, &mut rec, &gpu_codebook, &params, &chunks, false).unwrap();
        let bof =
            crate::gpu::bof::record_encode(&engine, &mut rec, &gpu_codebook, &chunks, BofNorm::L1)
                .unwrap();
        let (p, c) = (rec.read(&llc.pooled).unwrap(), rec.read(&bof.counts).unwrap());
        let back = rec.finish().unwrap();
        let cpu = llc_encode(&params, &codebook, &kept).unwrap();
        let l1: f32 = back.f32(p).iter().zip(&cpu).map(|(a, b)| (a - b).abs()).sum();
        assert!(l1 < 1e-5, "L1 {l1}");
        let counts: Vec<u64> = back.u32(c).into_iter().map(u64::from).collect();
        assert_eq!(counts, bof_histogram(&codebook, &kept).unwrap());
    }
}
