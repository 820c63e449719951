//! SVM kernel stage: kernel values between query vectors and a model's support vectors, the
//! GPU twin of the `K(x, sv)` evaluations in `SvmModel::decision_values` (libsvm
//! `Kernel::k_function`: linear `<x, z>`, RBF `exp(-gamma |x - z|^2)`).
//!
//! The CPU evaluates everything in f64 (features, sums, `exp`). The device has no f64: each
//! f64 goes up as an f32 pair (hi, lo), the per-feature terms use both halves and the sums
//! are compensated, so a kernel value carries about one f32 rounding per term plus `exp`'s
//! f32 error: ~1e-7 relative for linear kernels without cancellation and ~1e-7 |ln K|
//! relative for RBF. The values come back as f32.
//!
//! The decision function stays on the host: with `kvalue[s]` from
//! [`GpuEngine::svm_kernel_values`], decision value `p` is `sum_s coef[s] kvalue[s] - rho[p]`
//! over the support vectors of the pair's two classes, exactly the loops of
//! `SvmModel::decision_values` after its `kvalue` line.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use crate::classifier::svm::{Kernel, SvmModel};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};

const SHADER: Shader = wgsl_shader!("svm_kernel");
const WORKGROUP_SIZE: usize = 64;

/// Support vectors on the device, made once by [`GpuEngine::upload_support_vectors`] (or
/// [`GpuEngine::upload_svm_model`]) and reused for every query. Use it only with the engine
/// that made it.
pub struct GpuSupportVectors {
    n: usize,
    features: usize,
    /// 0 linear, 1 RBF.
    kind: u32,
    gamma: f64,
    /// Feature-major `features x n` (hi, lo) f32 pairs.
    buffer: DeviceBuffer,
}

impl std::fmt::Debug for GpuSupportVectors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuSupportVectors({} x {})", self.n, self.features)
    }
}

impl GpuSupportVectors {
    /// Number of support vectors n.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True when there is no support vector.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Features per vector.
    pub fn n_features(&self) -> usize {
        self.features
    }
}

/// The shader's uniform block (`Params` in shaders/svm_kernel.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct SvmKernelParams {
    support_vectors: u32,
    features: u32,
    queries: u32,
    row_stride: u32,
    kind: u32,
    gamma: f32,
    /// Always 1.0 (see `one` in the shader).
    one: f32,
    padding: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", SvmKernelParams {
    support_vectors, features, queries, row_stride, kind, gamma, one,
});

/// `v` as (hi, lo) f32 with hi + lo = v to ~2^-48 relative; None when `v` is not finite in
/// f32.
fn split(v: f64) -> Option<[f32; 2]> {
    let hi = v as f32;
    let lo = (v - hi as f64) as f32;
    (hi.is_finite() && lo.is_finite()).then_some([hi, lo])
}

/// Uploads the support vectors of `model` with its kernel.
pub fn upload_svm_model(engine: &GpuEngine, model: &SvmModel) -> Result<GpuSupportVectors> {
    let n = model.n_support_vectors();
    let mut vectors = Vec::with_capacity(n * model.n_features());
    for s in 0..n {
        vectors.extend_from_slice(model.support_vector(s));
    }
    upload_support_vectors(engine, model.kernel(), model.n_features(), &vectors)
}

/// Uploads `vectors` (row-major, `n_features` values each) for `kernel`; a per-feature
/// gamma is resolved against `n_features` as when fitting.
///
/// Errors: [`Error::Input`] when the length is not a multiple of `n_features` (or it is
/// 0) or a value is not finite in f32; [`Error::Parameter`] for a gamma that is not
/// finite; [`Error::Limits`] beyond one storage binding.
pub fn upload_support_vectors(
    engine: &GpuEngine,
    kernel: Kernel,
    n_features: usize,
    vectors: &[f64],
) -> Result<GpuSupportVectors> {
    if n_features == 0 || vectors.len() % n_features != 0 {
        return Err(Error::input(format!(
            "GPU SVM: {} support-vector values do not form rows of {n_features} features",
            vectors.len()
        )));
    }
    let n = vectors.len() / n_features;
    let (kind, gamma) = match kernel {
        Kernel::Linear => (0, 0.0),
        Kernel::Rbf { gamma } => (1, gamma.resolve(n_features)),
    };
    if !(gamma as f32).is_finite() {
        return Err(Error::parameter(format!("GPU SVM: RBF gamma {gamma} is not finite")));
    }
    let mut pairs = vec![[0f32; 2]; vectors.len()];
    for (s, row) in vectors.chunks_exact(n_features).enumerate() {
        for (f, &v) in row.iter().enumerate() {
            pairs[f * n + s] = split(v)
                .ok_or_else(|| Error::input(format!("GPU SVM: support vector {s} holds {v}")))?;
        }
    }
    Ok(GpuSupportVectors { n, features: n_features, kind, gamma, buffer: engine.upload(&pairs)? })
}

/// Kernel values of every query (row-major `m x n_features`) against every support
/// vector: `m x n` values, query-major (`values[q * n + s]`), as
/// `SvmModel::decision_values` computes them per query.
///
/// Errors: [`Error::Input`] when the length is not a multiple of the feature count or a
/// value is not finite in f32; [`Error::Limits`] when the values exceed one binding.
pub fn values(engine: &GpuEngine, svs: &GpuSupportVectors, queries: &[f64]) -> Result<Vec<f32>> {
    if queries.len() % svs.features != 0 {
        return Err(Error::input(format!(
            "GPU SVM: {} query values are not a multiple of the {} features",
            queries.len(),
            svs.features
        )));
    }
    let m = queries.len() / svs.features;
    let pairs = queries
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            split(v).ok_or_else(|| {
                Error::input(format!("GPU SVM: query {} holds {v}", i / svs.features))
            })
        })
        .collect::<Result<Vec<[f32; 2]>>>()?;
    let uploaded = engine.upload(&pairs)?;
    let mut rec = engine.record("svm_kernel");
    let values = record_values(engine, &mut rec, svs, &uploaded, m)?;
    let read = rec.read(&values)?;
    Ok(rec.finish()?.f32(read))
}

/// Records the kernel values of `m` queries already on the device (`m x n_features`
/// (hi, lo) f32 pairs, row-major, finite) and returns the `m x n` f32 values, filled
/// once `rec` has run.
pub(crate) fn record_values(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    svs: &GpuSupportVectors,
    queries: &DeviceBuffer,
    m: usize,
) -> Result<DeviceBuffer> {
    let pairs = m.checked_mul(svs.n).filter(|&p| p < u32::MAX as usize);
    let fits = m.checked_mul(svs.features * 8).is_some_and(|b| b as u64 <= queries.len());
    let Some(pairs) = pairs.filter(|_| fits) else {
        return Err(Error::device(format!(
            "GPU SVM: {m} queries of {} features do not fit a buffer of {} bytes, or give \
             too many kernel values",
            svs.features,
            queries.len()
        )));
    };
    let values = engine.storage((pairs * 4) as u64)?;
    if pairs == 0 {
        // No query or no support vector: nothing to compute (and an empty buffer cannot
        // be bound as vec2 pairs).
        return Ok(values);
    }
    let [groups_x, groups_y, row_stride] = engine.linear_dispatch(pairs, WORKGROUP_SIZE);
    let params = SvmKernelParams {
        support_vectors: svs.n as u32,
        features: svs.features as u32,
        queries: m as u32,
        row_stride,
        kind: svs.kind,
        gamma: svs.gamma as f32,
        one: 1.0,
        padding: 0,
    };
    let pipeline = engine.pipeline(&SHADER, "main")?;
    rec.dispatch(
        &pipeline,
        Some(&params),
        &[&svs.buffer, queries, &values],
        [groups_x, groups_y, 1],
    )?;
    Ok(values)
}
