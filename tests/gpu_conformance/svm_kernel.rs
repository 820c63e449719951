//! svm_kernel.wgsl against the kernel values of `SvmModel::decision_values` (libsvm
//! `k_function`, f64).

use crate::llc::normal;
use crate::support::{agreement, assert_maps_close, engine_or_skip, float_diff};
use clothsort::classifier::svm::{self, Kernel, Multiclass, SvmModel, SvmParams};
use clothsort::classifier::{Classifier, Samples};
use clothsort::error::Error;
use clothsort::gpu::svm_kernel;
use kernels_ref::rng::SplitMix64;

/// The fused feature length of the paper's BSP + FINDDD vectors.
const FEATURES: usize = 539;

/// libsvm `k_function` in f64, as `KernelFn::eval` (crate-private) computes it.
fn cpu_kernel(kernel: Kernel, x: &[f64], z: &[f64]) -> f64 {
    match kernel {
        Kernel::Linear => x.iter().zip(z).fold(0.0, |s, (a, b)| s + a * b),
        Kernel::Rbf { gamma } => {
            let sum = x.iter().zip(z).fold(0.0, |s, (a, b)| s + (a - b) * (a - b));
            (-gamma.resolve(x.len()) * sum).exp()
        }
    }
}

/// Scaled-feature-like rows: values in about [-1, 1].
fn rows(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = SplitMix64::new(seed);
    (0..n * FEATURES).map(|_| (0.4 * normal(&mut rng)).clamp(-1.0, 1.0)).collect()
}

fn cpu_values(kernel: Kernel, svs: &[f64], queries: &[f64]) -> Vec<f32> {
    let mut out = Vec::new();
    for q in queries.chunks_exact(FEATURES) {
        out.extend(svs.chunks_exact(FEATURES).map(|s| cpu_kernel(kernel, q, s) as f32));
    }
    out
}

#[test]
fn kernel_values_match_cpu() {
    let Some(engine) = engine_or_skip() else { return };
    let svs = rows(300, 1);
    let mut queries = rows(8, 2);
    // Two queries next to support vectors (RBF near 1, differences far below the values).
    for (q, s) in [(6, 17), (7, 250)] {
        for f in 0..FEATURES {
            queries[q * FEATURES + f] = svs[s * FEATURES + f] + 1e-4 * ((f % 7) as f64 - 3.0);
        }
    }
    for kernel in [Kernel::Linear, Kernel::rbf_per_feature(10.0), Kernel::rbf(0.5)] {
        let gpu_svs = svm_kernel::upload_support_vectors(&engine, kernel, FEATURES, &svs).unwrap();
        let gpu = svm_kernel::values(&engine, &gpu_svs, &queries).unwrap();
        let cpu = cpu_values(kernel, &svs, &queries);
        assert_eq!(gpu.len(), 8 * 300);
        assert_maps_close(&format!("svm kernel {kernel:?}"), &gpu, &cpu);
    }
}

/// Decision values of a trained model from GPU kernel values, against the model's own.
fn decision_values(model: &SvmModel, kvalue: &[f64]) -> Vec<f64> {
    let per_class = model.support_vectors_per_class();
    let k = per_class.len();
    let mut start = vec![0usize; k];
    for c in 1..k {
        start[c] = start[c - 1] + per_class[c - 1];
    }
    let mut values = Vec::new();
    for i in 0..k {
        for j in i + 1..k {
            let (coef1, coef2) = (&model.dual_coef()[j - 1], &model.dual_coef()[i]);
            let mut sum = 0.0;
            for s in start[i]..start[i] + per_class[i] {
                sum += coef1[s] * kvalue[s];
            }
            for s in start[j]..start[j] + per_class[j] {
                sum += coef2[s] * kvalue[s];
            }
            values.push(sum - model.rho()[values.len()]);
        }
    }
    values
}

#[test]
fn trained_model_decides_as_on_the_cpu() {
    let Some(engine) = engine_or_skip() else { return };
    // Three noisy classes in 539-d: a few hundred support vectors.
    let n = 360;
    let mut x = rows(n, 3);
    let y: Vec<usize> = (0..n).map(|i| i % 3).collect();
    for (i, &c) in y.iter().enumerate() {
        for f in 0..20 {
            x[i * FEATURES + c * 20 + f] += 0.3;
        }
    }
    let samples = Samples::new(n, FEATURES, x);
    let params = SvmParams::new().c(10.0).kernel(Kernel::rbf_per_feature(10.0));
    let model =
        svm::fit(&params.multiclass(Multiclass::Ovo).check().unwrap(), &samples, &y, 3).unwrap();
    let gpu_svs = svm_kernel::upload_svm_model(&engine, &model).unwrap();
    let queries = rows(50, 4);
    let gpu = svm_kernel::values(&engine, &gpu_svs, &queries).unwrap();
    let n_sv = model.n_support_vectors();
    let (mut worst, mut gpu_classes, mut cpu_classes) = (0f64, Vec::new(), Vec::new());
    for (q, x) in queries.chunks_exact(FEATURES).enumerate() {
        let kvalue: Vec<f64> = gpu[q * n_sv..(q + 1) * n_sv].iter().map(|&v| v as f64).collect();
        let gpu_values = decision_values(&model, &kvalue);
        let cpu_values = model.decision_values(x);
        for (g, c) in gpu_values.iter().zip(&cpu_values) {
            worst = worst.max((g - c).abs());
        }
        let votes = |values: &[f64]| {
            let mut votes = [0usize; 3];
            for (p, (i, j)) in [(0, 1), (0, 2), (1, 2)].into_iter().enumerate() {
                votes[if values[p] > 0.0 { i } else { j }] += 1;
            }
            clothsort::classifier::argmax(&votes.map(|v| v as f64))
        };
        gpu_classes.push(votes(&gpu_values));
        cpu_classes.push(model.predict(x));
    }
    let same = agreement(&gpu_classes, &cpu_classes);
    println!("svm model: {n_sv} SVs, max decision-value diff {worst:.2e}, predictions {same}");
    assert!(n_sv >= 100, "{n_sv} support vectors");
    assert!(worst < 1e-4, "decision values differ by {worst}");
    assert_eq!(same, 1.0);
    let cpu = cpu_values(
        model.kernel(),
        &(0..n_sv).flat_map(|s| model.support_vector(s).to_vec()).collect::<Vec<_>>(),
        &queries,
    );
    println!("svm model kernel values: {:?}", float_diff(&gpu, &cpu));
}

#[test]
fn svm_bad_inputs_are_errors() {
    let Some(engine) = engine_or_skip() else { return };
    let input_err = |r: Result<(), Error>| matches!(r, Err(Error::Input { .. }));
    let upload = |v: &[f64], d| {
        svm_kernel::upload_support_vectors(&engine, Kernel::Linear, d, v).map(|_| ())
    };
    assert!(input_err(upload(&[0.0; 10], 3)));
    assert!(input_err(upload(&[0.0; 10], 0)));
    assert!(input_err(upload(&[f64::NAN, 0.0], 2)));
    assert!(input_err(upload(&[1e300, 0.0], 2)));
    let svs = svm_kernel::upload_support_vectors(&engine, Kernel::rbf(0.1), 4, &[0.5; 12]).unwrap();
    assert_eq!((svs.len(), svs.n_features()), (3, 4));
    assert!(input_err(svm_kernel::values(&engine, &svs, &[0.0; 5]).map(|_| ())));
    assert!(input_err(svm_kernel::values(&engine, &svs, &[f64::INFINITY; 4]).map(|_| ())));
    let bad_gamma =
        svm_kernel::upload_support_vectors(&engine, Kernel::rbf(f64::NAN), 4, &[0.5; 4]);
    assert!(matches!(bad_gamma, Err(Error::Parameter { .. })));
    assert!(svm_kernel::values(&engine, &svs, &[]).unwrap().is_empty());
}

/// A batch the size of a thousand queries against 300 support vectors (the robot's and a
/// dataset's extremes): the same values as the CPU at that size too. Speed is in
/// `benches/gpu.rs`.
#[test]
fn kernel_values_match_cpu_on_large_batches() {
    let Some(engine) = engine_or_skip() else { return };
    let kernel = Kernel::rbf_per_feature(10.0);
    let svs = rows(300, 5);
    let gpu_svs = svm_kernel::upload_support_vectors(&engine, kernel, FEATURES, &svs).unwrap();
    for m in [1, 1000] {
        let queries = rows(m, 6);
        let gpu = svm_kernel::values(&engine, &gpu_svs, &queries).unwrap();
        let cpu = cpu_values(kernel, &svs, &queries);
        assert_eq!(gpu.len(), m * 300);
        assert_maps_close(&format!("svm kernel, {m} queries"), &gpu, &cpu);
    }
}
