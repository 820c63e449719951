//! llc.wgsl against `clothsort::encoding::{llc_encode, llc_code}`.

use crate::support::{engine_or_skip, l1, HISTOGRAM_L1};
use clothsort::encoding::{
    fit_codebook, llc_code, llc_encode, AtomWeighting, CheckedLlcParams, Codebook, KMeansParams,
    LlcParams, AUTHORS_CODE_SIGMA,
};
use clothsort::error::Error;
use clothsort::gpu::llc;
use clothsort::gpu::{GpuCodebook, GpuEngine};
use kernels_ref::rng::SplitMix64;

/// Per-descriptor coefficients may differ from the CPU's f64 ones by this much.
const COEFFICIENT_ABSOLUTE: f64 = 1e-3;

pub(crate) fn normal(rng: &mut SplitMix64) -> f64 {
    let u = rng.next_f64().max(1e-300);
    let v = rng.next_f64();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// `n` descriptors of `dim` values from a mixture of 40 Gaussian blobs (shared by `seed`'s
/// family of calls through `centre_seed`), like BSP patches of a few surface types.
pub(crate) fn blob_descriptors(n: usize, dim: usize, centre_seed: u64, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(centre_seed);
    let centres: Vec<f64> = (0..40 * dim).map(|_| 3.0 * normal(&mut rng)).collect();
    let mut rng = SplitMix64::new(seed);
    let mut out = Vec::with_capacity(n * dim);
    for _ in 0..n {
        let c = rng.below(40);
        let spread = 0.3 + rng.next_f64();
        out.extend((0..dim).map(|d| (centres[c * dim + d] + spread * normal(&mut rng)) as f32));
    }
    out
}

/// A codebook of `k` atoms fitted to 4000 blob descriptors (few Lloyd steps: fast in debug).
pub(crate) fn fitted_codebook(k: usize, dim: usize) -> Codebook {
    let sample = blob_descriptors(4000.max(4 * k), dim, 11, 12);
    let params = KMeansParams::new(k).seed(5).max_iter(8).check().unwrap();
    fit_codebook(&params, &sample, dim).unwrap()
}

fn weightings() -> [(&'static str, AtomWeighting); 3] {
    [
        ("none", AtomWeighting::None),
        ("paper", AtomWeighting::default()),
        ("authors", AtomWeighting::AuthorsCode { sigma: AUTHORS_CODE_SIGMA }),
    ]
}

/// Per-descriptor comparison: (fraction of identical atom lists, max coefficient difference
/// where the lists agree, relative to the code's largest |coefficient| when that exceeds 1).
fn compare_codes(
    engine: &GpuEngine,
    gpu_codebook: &GpuCodebook,
    codebook: &Codebook,
    params: &CheckedLlcParams,
    descriptors: &[f32],
) -> (f64, f64) {
    let gpu = llc::codes(engine, gpu_codebook, params, descriptors).unwrap();
    let rows: Vec<&[f32]> = descriptors.chunks_exact(codebook.dim()).collect();
    assert_eq!(gpu.len(), rows.len());
    let (mut same, mut worst) = (0usize, 0f64);
    for (g, x) in gpu.iter().zip(rows.iter().copied()) {
        let c = llc_code(params, codebook, x).unwrap();
        if g.atoms == c.atoms {
            same += 1;
            // Relative to the code's largest coefficient: ill-conditioned codes have large
            // coefficients of both signs (summing to 1), known to f32 relative precision.
            let scale = c.coefficients.iter().fold(1f64, |m, v| m.max(v.abs()));
            for (a, b) in g.coefficients.iter().zip(&c.coefficients) {
                worst = worst.max((a - b).abs() / scale);
            }
        }
    }
    (same as f64 / rows.len().max(1) as f64, worst)
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn llc_matches_cpu_on_fitted_codebooks() {
    let Some(engine) = engine_or_skip() else { return };
    for k_atoms in [32, 256, 512] {
        let codebook = fitted_codebook(k_atoms, 25);
        let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
        let frame = blob_descriptors(2000, 25, 11, 100 + k_atoms as u64);
        for (name, weighting) in weightings() {
            let params = LlcParams::new().weighting(weighting).check().unwrap();
            let gpu = llc::encode(&engine, &gpu_codebook, &params, &frame).unwrap();
            let cpu = llc_encode(&params, &codebook, &frame).unwrap();
            let distance = l1(&gpu, &cpu);
            let (same_atoms, coefficient) =
                compare_codes(&engine, &gpu_codebook, &codebook, &params, &frame[..400 * 25]);
            println!(
                "llc K={k_atoms} {name}: pooled L1 {distance:.3e}, max |diff| {:.3e}; codes: \
                 {:.4} identical atom lists, max coefficient diff {coefficient:.3e}",
                max_difference(&gpu, &cpu),
                same_atoms
            );
            assert!(distance <= HISTOGRAM_L1, "K={k_atoms} {name}: L1 {distance}");
            assert!(same_atoms >= 0.999, "K={k_atoms} {name}: atoms agree on {same_atoms}");
            assert!(coefficient <= COEFFICIENT_ABSOLUTE, "K={k_atoms} {name}: {coefficient}");
        }
    }
}

/// Integer atoms with duplicates; descriptors on atoms (distance 0), at exact midpoints
/// (ties between two atoms) and on a five-fold duplicated atom (trace 0: uniform code).
#[test]
fn ties_and_duplicated_atoms_follow_the_cpu() {
    let Some(engine) = engine_or_skip() else { return };
    let dim = 25;
    let mut rng = SplitMix64::new(21);
    let mut atoms: Vec<f32> = (0..40 * dim).map(|_| (rng.below(9) as f32) - 4.0).collect();
    // Atom 3 repeated at 10 and 30, atom 7 repeated five times at 35..40.
    let copy = |atoms: &mut Vec<f32>, from: usize, to: usize| {
        let row: Vec<f32> = atoms[from * dim..(from + 1) * dim].to_vec();
        atoms[to * dim..(to + 1) * dim].copy_from_slice(&row);
    };
    copy(&mut atoms, 3, 10);
    copy(&mut atoms, 3, 30);
    for to in 35..40 {
        copy(&mut atoms, 7, to);
    }
    // Equal populations for the copies, so that weighted keys tie as well.
    let mut populations: Vec<u64> = (0..40).map(|_| 20 + rng.below(200) as u64).collect();
    populations[10] = populations[3];
    populations[30] = populations[3];
    populations[35..40].fill(77);
    let codebook = Codebook::new(dim, atoms.clone(), populations).unwrap();
    let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
    let row = |j: usize| atoms[j * dim..(j + 1) * dim].to_vec();
    let mut frame = Vec::new();
    for j in 0..40 {
        frame.extend(row(j));
    }
    for (a, b) in [(0, 1), (2, 5), (3, 4), (8, 9), (12, 13), (3, 20)] {
        // Midpoints of integer points are exact: both distances tie exactly.
        frame.extend(row(a).iter().zip(row(b)).map(|(p, q)| (p + q) / 2.0));
    }
    for (name, weighting) in weightings() {
        for k in [1, 2, 5, 8] {
            let params = LlcParams::new().neighbours(k).weighting(weighting).check().unwrap();
            let (same_atoms, coefficient) =
                compare_codes(&engine, &gpu_codebook, &codebook, &params, &frame);
            let gpu = llc::encode(&engine, &gpu_codebook, &params, &frame).unwrap();
            let cpu = llc_encode(&params, &codebook, &frame).unwrap();
            let distance = l1(&gpu, &cpu);
            println!(
                "llc ties {name} k={k}: {same_atoms:.4} identical atom lists, max coefficient \
                 diff {coefficient:.3e}, pooled L1 {distance:.3e}"
            );
            assert_eq!(same_atoms, 1.0, "{name} k={k}: tie order differs");
            assert!(coefficient <= COEFFICIENT_ABSOLUTE, "{name} k={k}: {coefficient}");
            assert!(distance <= HISTOGRAM_L1, "{name} k={k}: L1 {distance}");
        }
    }
    // x on atom 7 with k = 5 picks its five copies at distance 0: the uniform code.
    let params = LlcParams::new().weighting(AtomWeighting::None).check().unwrap();
    let code = &llc::codes(&engine, &gpu_codebook, &params, &row(7)).unwrap()[0];
    assert_eq!(code.atoms, vec![7, 35, 36, 37, 38]);
    assert_eq!(code.coefficients, vec![0.2f32 as f64; 5]);
}

#[test]
fn frame_without_descriptors_encodes_as_zeros() {
    let Some(engine) = engine_or_skip() else { return };
    let codebook = fitted_codebook(32, 25);
    let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
    let params = LlcParams::new().check().unwrap();
    assert_eq!(llc::encode(&engine, &gpu_codebook, &params, &[]).unwrap(), vec![0.0; 32]);
    assert_eq!(llc_encode(&params, &codebook, &[]).unwrap(), vec![0.0; 32]);
    assert!(llc::codes(&engine, &gpu_codebook, &params, &[]).unwrap().is_empty());
}

#[test]
fn llc_bad_inputs_are_errors() {
    let Some(engine) = engine_or_skip() else { return };
    let codebook = fitted_codebook(32, 25);
    let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
    let params = LlcParams::new().check().unwrap();
    let input_err = |r: Result<Vec<f32>, Error>| matches!(r, Err(Error::Input { .. }));
    // 26 values: not a whole number of 25-value descriptors.
    assert!(input_err(llc::encode(&engine, &gpu_codebook, &params, &[0.0; 26])));
    // A 5-d frame against a 25-d codebook (length not a multiple of 25).
    assert!(input_err(llc::encode(&engine, &gpu_codebook, &params, &[0.0; 5 * 7])));
    let mut nan = vec![0.0; 50];
    nan[30] = f32::NAN;
    assert!(input_err(llc::encode(&engine, &gpu_codebook, &params, &nan)));
    let param_err = |r: Result<Vec<f32>, Error>| matches!(r, Err(Error::Parameter { .. }));
    let small =
        llc::upload_codebook(&engine, &Codebook::new(25, vec![0.0; 75], vec![1; 3]).unwrap());
    assert!(param_err(llc::encode(&engine, &small.unwrap(), &params, &[0.0; 25])));
    let nine = LlcParams::new().neighbours(9).check().unwrap();
    assert!(param_err(llc::encode(&engine, &gpu_codebook, &nine, &[0.0; 25])));
}

/// Frame-sized and dataset-sized inputs (2000 and 20000 descriptors, K = 256): the pooled
/// codes agree with the CPU's within the conformance tolerances. Speed is in
/// `benches/gpu.rs`.
#[test]
fn llc_matches_cpu_on_large_inputs() {
    let Some(engine) = engine_or_skip() else { return };
    let codebook = fitted_codebook(256, 25);
    let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
    let params = LlcParams::new().check().unwrap();
    for n in [2000, 20000] {
        let frame = blob_descriptors(n, 25, 11, 7);
        let gpu = llc::encode(&engine, &gpu_codebook, &params, &frame).unwrap();
        let cpu = llc_encode(&params, &codebook, &frame).unwrap();
        let distance = l1(&gpu, &cpu);
        assert!(distance <= HISTOGRAM_L1, "n={n}: L1 {distance}");
    }
}
