//! Unit tests of the SVM: analytic solutions, the optimality conditions of the dual, the
//! multi-class schemes, and the invariance of the model to cache, threads and serialisation.

use kernels_ref::rng::SplitMix64;
use proptest::prelude::*;

use super::*;
use crate::classifier::Classifier;

fn linear(c: f64) -> CheckedSvmParams {
    SvmParams::new().c(c).kernel(Kernel::Linear).check().unwrap()
}

fn assert_close(got: f64, want: f64, tol: f64) {
    assert!((got - want).abs() <= tol, "got {got}, want {want} (tolerance {tol})");
}

/// `n` samples of `dim` uniform features in [0, 1), labels from a noisy nonlinear rule over
/// `n_classes` classes (so the classes overlap and some multipliers reach C).
fn random_problem(seed: u64, n: usize, dim: usize, n_classes: usize) -> (Samples, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let data: Vec<f64> = (0..n * dim).map(|_| rng.next_f64()).collect();
    let x = Samples::new(n, dim, data);
    let y = (0..n)
        .map(|r| {
            let row = x.row(r);
            let score =
                (row[0] * 3.0 + row[1 % dim] * row[1 % dim] * 2.0 + rng.next_f64()) as usize;
            if r < n_classes {
                r // every class present
            } else {
                score % n_classes
            }
        })
        .collect();
    (x, y)
}

/// Three Gaussian-ish blobs around (0, 0), (5, 0) and (0, 5).
fn blobs(seed: u64, per_class: usize) -> (Samples, Vec<usize>) {
    let centres = [[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]];
    let mut rng = SplitMix64::new(seed);
    let mut rows = Vec::new();
    let mut y = Vec::new();
    for _ in 0..per_class {
        for (c, centre) in centres.iter().enumerate() {
            let jitter = |rng: &mut SplitMix64| (rng.next_f64() - 0.5) * 2.0;
            rows.push([centre[0] + jitter(&mut rng), centre[1] + jitter(&mut rng)]);
            y.push(c);
        }
    }
    (Samples::from_rows(&rows), y)
}

#[test]
fn two_points_linear_give_the_bisector() {
    // alpha = 1/2 each, w = (1, 0), b = 0: f(x) = x_0.
    let x = Samples::from_rows(&[[1.0, 0.0], [-1.0, 0.0]]);
    let model = fit(&linear(1000.0), &x, &[0, 1], 2).unwrap();
    for probe in [[0.3, 5.0], [-2.0, 1.0], [0.0, -7.0]] {
        assert_close(model.decision_values(&probe)[0], probe[0], 1e-6);
    }
    assert_close(model.rho()[0], 0.0, 1e-12);
    assert_eq!(model.dual_coef(), &[vec![0.5, -0.5]]);
    assert_eq!(model.predict(&[0.1, 0.0]), 0);
    assert_eq!(model.predict(&[-0.1, 0.0]), 1);
}

#[test]
fn two_points_rbf_match_the_closed_form() {
    // Q = [[1, -k], [-k, 1]] with k = K(x1, x2): one SMO step gives alpha = 2 / (2 - 2k) each,
    // and f(x) = alpha (K(x, x1) - K(x, x2)), rho = 0.
    let gamma = 0.5;
    let (x1, x2) = ([0.0, 0.0], [1.0, 1.0]);
    let x = Samples::from_rows(&[x1, x2]);
    let params = SvmParams::new().c(10.0).kernel(Kernel::rbf(gamma)).check().unwrap();
    let model = fit(&params, &x, &[0, 1], 2).unwrap();
    let rbf =
        |a: [f64; 2], b: [f64; 2]| (-gamma * ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))).exp();
    let alpha = 1.0 / (1.0 - rbf(x1, x2));
    for probe in [[0.2, -0.3], [0.9, 1.4], [3.0, 0.0]] {
        let want = alpha * (rbf(probe, x1) - rbf(probe, x2));
        assert_close(model.decision_values(&probe)[0], want, 1e-6);
    }
}

#[test]
fn four_points_keep_only_the_closest_pair() {
    // Class 0 at x_0 >= 2, class 1 at x_0 <= 0; the closest points (2, 0) and (0, 0) are the
    // only support vectors, and the maximal margin hyperplane is x_0 = 1: f(x) = x_0 - 1.
    let x = Samples::from_rows(&[[2.0, 0.0], [3.0, 1.0], [0.0, 0.0], [-1.0, 2.0]]);
    let model = fit(&linear(100.0), &x, &[0, 0, 1, 1], 2).unwrap();
    assert_eq!(model.n_support_vectors(), 2);
    assert_eq!(model.support_indices(), &[0, 2]);
    for probe in [[1.0, 0.0], [5.0, 3.0], [-2.0, -4.0], [1.5, 9.0]] {
        assert_close(model.decision_values(&probe)[0], probe[0] - 1.0, 1e-6);
    }
    assert_close(model.rho()[0], 1.0, 1e-6);
}

/// `y_i alpha_i` of every training sample for a binary model (0 for non-support vectors).
fn signed_alphas(model: &SvmModel, n: usize) -> Vec<f64> {
    let mut coef = vec![0.0; n];
    for (s, &row) in model.support_indices().iter().enumerate() {
        coef[row] = model.dual_coef()[0][s];
    }
    coef
}

#[test]
fn the_dual_solution_is_feasible_and_optimal_within_eps() {
    let (x, y) = random_problem(11, 120, 4, 2);
    let c = 0.5;
    let eps = 1e-3;
    let params = SvmParams::new().c(c).kernel(Kernel::rbf(2.0)).eps(eps).check().unwrap();
    let model = fit(&params, &x, &y, 2).unwrap();
    let coef = signed_alphas(&model, y.len());

    // 0 <= alpha <= C with the sign of y, and sum y alpha = 0.
    let sum: f64 = coef.iter().sum();
    assert!(sum.abs() < 1e-9, "sum y alpha = {sum}");
    let (mut at_bound, mut free) = (0, 0);
    for (&a, &label) in coef.iter().zip(&y) {
        let alpha = if label == 0 { a } else { -a };
        assert!((0.0..=c).contains(&alpha), "alpha = {alpha}");
        if alpha == c {
            at_bound += 1;
        } else if alpha > 0.0 {
            free += 1;
        }
    }
    assert!(at_bound > 0 && free > 0, "{at_bound} at C, {free} free: a weak test problem");

    // KKT: y f(x) >= 1 at alpha = 0, <= 1 at alpha = C, = 1 in between, up to eps.
    let tol = 2.0 * eps;
    for (r, (&a, &label)) in coef.iter().zip(&y).enumerate() {
        let sign = if label == 0 { 1.0 } else { -1.0 };
        let margin = sign * model.decision_values(x.row(r))[0];
        let alpha = sign * a;
        if alpha == 0.0 {
            assert!(margin >= 1.0 - tol, "row {r}: alpha 0, margin {margin}");
        } else if alpha == c {
            assert!(margin <= 1.0 + tol, "row {r}: alpha C, margin {margin}");
        } else {
            assert!((margin - 1.0).abs() <= tol, "row {r}: free, margin {margin}");
        }
    }
}

#[test]
fn ovo_and_ovr_separate_three_blobs() {
    let (x, y) = blobs(3, 20);
    for multiclass in [Multiclass::Ovo, Multiclass::Ovr] {
        let params = SvmParams::new().c(10.0).multiclass(multiclass).check().unwrap();
        let model = fit(&params, &x, &y, 3).unwrap();
        assert_eq!(model.predict_samples(&x), y, "{multiclass:?}");
        assert_eq!(model.predict(&[0.2, -0.1]), 0);
        assert_eq!(model.predict(&[5.3, 0.4]), 1);
        assert_eq!(model.predict(&[-0.4, 4.8]), 2);
        let scores = model.scores(&[5.0, 0.0]);
        assert_eq!(scores.len(), 3);
        match multiclass {
            // class 1 wins both of its pairs; the third vote goes to 0 or 2
            Multiclass::Ovo => {
                assert_eq!(scores[1], 1.0);
                assert_eq!(scores.iter().sum::<f64>(), 1.5);
            }
            Multiclass::Ovr => {
                assert!(scores[1] > 0.0 && scores[0] < 0.0 && scores[2] < 0.0, "{scores:?}")
            }
        }
        let pairs_or_classes = model.decision_values(&[0.0, 0.0]).len();
        assert_eq!(pairs_or_classes, 3);
        assert_eq!(model.rho().len(), 3);
    }
}

#[test]
fn ovo_ties_go_to_the_lowest_class() {
    // The prediction is the first class with the most votes (libsvm's `vote_max_idx`),
    // including probes far from every blob where the votes can split 1-1-1.
    let (x, y) = blobs(5, 10);
    let model = fit(&SvmParams::new().c(10.0).check().unwrap(), &x, &y, 3).unwrap();
    for probe in [[2.5, 2.5], [1.0, 1.0], [4.0, 4.0], [-3.0, -3.0]] {
        let votes = model.votes(&probe);
        let best = *votes.iter().max().unwrap();
        let first = votes.iter().position(|&v| v == best).unwrap();
        assert_eq!(model.predict(&probe), first, "votes {votes:?}");
    }
}

#[test]
fn a_tiny_cache_gives_the_same_model() {
    let (x, y) = random_problem(21, 150, 6, 3);
    let base = SvmParams::new().c(10.0).kernel(Kernel::rbf_per_feature(1.0));
    let large = fit(&base.clone().check().unwrap(), &x, &y, 3).unwrap();
    let tiny = fit(&base.clone().cache_bytes(1).check().unwrap(), &x, &y, 3).unwrap();
    assert_eq!(large, tiny);
    let ovr = base.multiclass(Multiclass::Ovr);
    let large = fit(&ovr.clone().check().unwrap(), &x, &y, 3).unwrap();
    let tiny = fit(&ovr.cache_bytes(1).check().unwrap(), &x, &y, 3).unwrap();
    assert_eq!(large, tiny);
}

#[test]
fn shrinking_changes_the_path_not_the_answer() {
    let (x, y) = random_problem(31, 300, 5, 3);
    let base = SvmParams::new().c(10.0).kernel(Kernel::rbf(2.0));
    let on = fit(&base.clone().shrinking(true).check().unwrap(), &x, &y, 3).unwrap();
    let off = fit(&base.shrinking(false).check().unwrap(), &x, &y, 3).unwrap();
    let (probes, _) = random_problem(32, 200, 5, 3);
    for r in 0..probes.rows() {
        let row = probes.row(r);
        assert_eq!(on.predict(row), off.predict(row), "probe {r}");
        for (a, b) in on.decision_values(row).iter().zip(off.decision_values(row)) {
            assert_close(*a, b, 1e-2);
        }
    }
}

#[test]
fn parallel_training_equals_sequential() {
    let (x, y) = random_problem(41, 160, 5, 4);
    for multiclass in [Multiclass::Ovo, Multiclass::Ovr] {
        let params = SvmParams::new().c(10.0).multiclass(multiclass).check().unwrap();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| fit(&params, &x, &y, 4).unwrap())
        };
        assert_eq!(run(1), run(4));
    }
}

#[test]
fn bad_parameters_are_refused() {
    let bad = [
        SvmParams::new().c(0.0),
        SvmParams::new().c(-1.0),
        SvmParams::new().c(f64::NAN),
        SvmParams::new().c(f64::INFINITY),
        SvmParams::new().eps(0.0),
        SvmParams::new().eps(f64::NAN),
        SvmParams::new().kernel(Kernel::rbf(0.0)),
        SvmParams::new().kernel(Kernel::rbf(-2.0)),
        SvmParams::new().kernel(Kernel::rbf(f64::INFINITY)),
        SvmParams::new().kernel(Kernel::rbf_per_feature(f64::NAN)),
        SvmParams::new().kernel(Kernel::rbf_per_feature(0.0)),
        SvmParams::new().cache_bytes(0),
    ];
    for params in bad {
        match params.check() {
            Err(Error::Parameter { reason }) => assert!(reason.starts_with("SVM"), "{reason}"),
            other => panic!("{params:?} gave {other:?}"),
        }
    }
    assert!(SvmParams::paper().check().is_ok());
}

#[test]
fn bad_training_sets_are_refused() {
    let params = SvmParams::new().check().unwrap();
    let x = Samples::from_rows(&[[0.0], [1.0]]);
    assert!(matches!(fit(&params, &x, &[0], 2), Err(Error::Input { .. })));
    assert!(matches!(fit(&params, &x, &[0, 0], 2), Err(Error::Input { .. })));
    assert!(matches!(fit(&params, &x, &[0, 2], 2), Err(Error::Input { .. })));
    let empty = Samples::new(2, 0, Vec::new());
    assert!(matches!(fit(&params, &empty, &[0, 1], 2), Err(Error::Input { .. })));
    let nan = Samples::from_rows(&[[0.0], [f64::NAN]]);
    assert!(matches!(fit(&params, &nan, &[0, 1], 2), Err(Error::Input { .. })));
}

#[test]
fn gamma_per_feature_is_resolved_at_fit_time() {
    let (x, y) = random_problem(51, 40, 8, 2);
    let model = fit(&SvmParams::paper().check().unwrap(), &x, &y, 2).unwrap();
    assert_eq!(model.kernel(), Kernel::rbf(10.0 / 8.0));
    let fixed = fit(&SvmParams::paper().kernel(Kernel::rbf(1.25)).check().unwrap(), &x, &y, 2);
    assert_eq!(model, fixed.unwrap());
}

#[test]
fn a_deserialised_model_predicts_the_same() {
    let (x, y) = random_problem(61, 120, 5, 3);
    for multiclass in [Multiclass::Ovo, Multiclass::Ovr] {
        let params = SvmParams::paper().multiclass(multiclass).check().unwrap();
        let model = fit(&params, &x, &y, 3).unwrap();
        let json = serde_json::to_string(&model).unwrap();
        let back: SvmModel = serde_json::from_str(&json).unwrap();
        let (probes, _) = random_problem(62, 100, 5, 3);
        assert_eq!(model.predict_samples(&probes), back.predict_samples(&probes));
        for r in 0..probes.rows() {
            let (a, b) =
                (model.decision_values(probes.row(r)), back.decision_values(probes.row(r)));
            for (u, v) in a.iter().zip(&b) {
                assert_close(*u, *v, 1e-12);
            }
        }
    }
}

#[test]
fn the_solver_objective_is_the_dual_objective() {
    // obj = 0.5 a^T Q a - e^T a, recomputed from the returned multipliers.
    let (x, y) = random_problem(71, 60, 3, 2);
    let kernel = KernelFn::Rbf { gamma: 1.5 };
    let signs: Vec<i8> = y.iter().map(|&c| if c == 0 { 1 } else { -1 }).collect();
    let mut q = SvcQ::new(&x, (0..60).collect(), signs.clone(), kernel, 1 << 20);
    let mut alpha = vec![0.0; 60];
    let info = solver::solve(&mut q, &[-1.0; 60], &signs, &mut alpha, 2.0, 2.0, 1e-3, true);
    let mut obj = 0.0;
    for i in 0..60 {
        for j in 0..60 {
            let yy = f64::from(signs[i] * signs[j]);
            obj += 0.5 * alpha[i] * alpha[j] * yy * kernel.eval(x.row(i), x.row(j));
        }
        obj -= alpha[i];
    }
    assert_close(info.obj, obj, 1e-5 * obj.abs());
    assert!(info.iterations > 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn every_binary_machine_respects_its_box(
        seed in 0u64..1000,
        n in 8usize..40,
        c in 0.05f64..20.0,
        n_classes in 2usize..4,
    ) {
        let (x, y) = random_problem(seed, n, 3, n_classes);
        let params = SvmParams::new().c(c).kernel(Kernel::rbf(3.0)).check().unwrap();
        let model = fit(&params, &x, &y, n_classes).unwrap();
        prop_assert!(model.n_support_vectors() <= n);
        let per_class: usize = model.support_vectors_per_class().iter().sum();
        prop_assert_eq!(per_class, model.n_support_vectors());
        // Every coefficient within [-C, C]; per pair, sum y alpha = 0 over its two classes.
        let mut start = vec![0usize; n_classes];
        for k in 1..n_classes {
            start[k] = start[k - 1] + model.support_vectors_per_class()[k - 1];
        }
        for row in model.dual_coef() {
            for &a in row {
                prop_assert!(a.abs() <= c);
            }
        }
        for i in 0..n_classes {
            for j in i + 1..n_classes {
                let range = |k: usize| start[k]..start[k] + model.support_vectors_per_class()[k];
                let sum_i: f64 = range(i).map(|s| model.dual_coef()[j - 1][s]).sum();
                let sum_j: f64 = range(j).map(|s| model.dual_coef()[i][s]).sum();
                prop_assert!(sum_i >= 0.0 && sum_j <= 0.0);
                prop_assert!((sum_i + sum_j).abs() < 1e-9 * c.max(1.0) * n as f64);
            }
        }
    }
}

#[test]
fn a_precomputed_kernel_gives_the_feature_models_bit_for_bit() {
    let (x, y) = random_problem(17, 90, 7, 3);
    let (probes, _) = random_problem(18, 12, 7, 3);
    for multiclass in [Multiclass::Ovo, Multiclass::Ovr] {
        for kernel in [KernelFn::Rbf { gamma: 0.37 }, KernelFn::Linear] {
            let public = match kernel {
                KernelFn::Rbf { gamma } => Kernel::rbf(gamma),
                _ => Kernel::Linear,
            };
            let params =
                SvmParams::new().c(10.0).kernel(public).multiclass(multiclass).check().unwrap();
            let features = fit(&params, &x, &y, 3).unwrap();
            // The kernel as training computes it (libsvm: |x|^2 + |z|^2 - 2 <x, z>).
            let sq: Vec<f64> = (0..x.rows()).map(|i| kernel::dot(x.row(i), x.row(i))).collect();
            let k = KernelMatrix::from_fn(x.rows(), |i, j| {
                let d = kernel::dot(x.row(i), x.row(j));
                match kernel {
                    KernelFn::Rbf { gamma } => (-gamma * (sq[i] + sq[j] - 2.0 * d)).exp(),
                    _ => d,
                }
            });
            let pre = fit_precomputed(&params, &k, &y, 3).unwrap();
            assert_eq!(pre.support_indices(), features.support_indices());
            assert_eq!(pre.rho(), features.rho(), "{multiclass:?} {kernel:?}");
            assert_eq!(pre.dual_coef(), features.dual_coef());
            for p in 0..probes.rows() {
                let row: Vec<f64> =
                    (0..x.rows()).map(|j| kernel.eval(probes.row(p), x.row(j))).collect();
                let (a, b) = (pre.decision_values(&row), features.decision_values(probes.row(p)));
                assert_eq!(a, b);
                assert_eq!(pre.predict(&row), features.predict(probes.row(p)));
            }
        }
    }
}

#[test]
fn a_bad_kernel_matrix_is_refused() {
    assert!(KernelMatrix::new(2, vec![1.0; 3]).is_err());
    assert!(KernelMatrix::new(1, vec![f64::NAN]).is_err());
    let k = KernelMatrix::new(2, vec![1.0, 0.0, 0.0, 1.0]).unwrap();
    let params = SvmParams::new().check().unwrap();
    assert!(fit_precomputed(&params, &k, &[0, 0, 1], 2).is_err(), "one label per row");
}

/// The averaged-kernel SVM against known answers: one block is the plain RBF at the block's
/// hand-computed width, a block of weight 0 is no block at all, and the kernel values are
/// the direct formula.
mod block_kernels {
    use super::*;

    /// `width / (2 sum_d var_d)` with the variances summed the long way.
    fn hand_gamma(x: &Samples, cols: std::ops::Range<usize>, width: f64) -> f64 {
        let n = x.rows() as f64;
        let mut total = 0.0;
        for c in cols {
            let mean = (0..x.rows()).map(|r| x.row(r)[c]).sum::<f64>() / n;
            total += (0..x.rows()).map(|r| (x.row(r)[c] - mean).powi(2)).sum::<f64>() / n;
        }
        width / (2.0 * total)
    }

    #[test]
    fn one_block_is_the_rbf_svm_at_the_blocks_width() {
        let (x, y) = random_problem(31, 60, 5, 3);
        let params = SvmParams::new().c(10.0).check().unwrap();
        let kernel = BlockKernel { lengths: vec![5], weights: vec![1.0], width: 0.7 };
        let block = fit_block_rbf(&params, &kernel, &x, &y, 3).unwrap();
        let gamma = hand_gamma(&x, 0..5, 0.7);
        assert_close(block.gammas()[0], gamma, 1e-12);
        let rbf = SvmParams::new().c(10.0).kernel(Kernel::rbf(gamma)).check().unwrap();
        let plain = fit(&rbf, &x, &y, 3).unwrap();
        assert_eq!(block.n_support_vectors(), plain.n_support_vectors());
        let (probe, _) = random_problem(32, 20, 5, 3);
        for r in 0..probe.rows() {
            let (a, b) = (block.decision_values(probe.row(r)), plain.decision_values(probe.row(r)));
            for (a, b) in a.iter().zip(&b) {
                assert_close(*a, *b, 1e-5);
            }
            assert_eq!(block.predict(probe.row(r)), plain.predict(probe.row(r)));
        }
    }

    #[test]
    fn a_block_of_weight_zero_changes_nothing() {
        let (x, y) = random_problem(33, 50, 7, 3);
        let params = SvmParams::new().c(3.0).check().unwrap();
        let two = BlockKernel { lengths: vec![3, 4], weights: vec![0.0, 2.0], width: 1.0 };
        let with_zero = fit_block_rbf(&params, &two, &x, &y, 3).unwrap();
        let tail = Samples::from_rows(&(0..50).map(|r| x.row(r)[3..].to_vec()).collect::<Vec<_>>());
        let one = BlockKernel { lengths: vec![4], weights: vec![1.0], width: 1.0 };
        let alone = fit_block_rbf(&params, &one, &tail, &y, 3).unwrap();
        for r in 0..50 {
            let a = with_zero.decision_values(x.row(r));
            let b = alone.decision_values(tail.row(r));
            for (a, b) in a.iter().zip(&b) {
                assert_close(*a, *b, 1e-9);
            }
        }
    }

    #[test]
    fn kernel_values_are_the_weighted_average_of_the_block_rbfs() {
        let (x, y) = random_problem(34, 40, 6, 2);
        let params = SvmParams::new().c(10.0).check().unwrap();
        let kernel = BlockKernel { lengths: vec![2, 4], weights: vec![1.5, 0.5], width: 2.0 };
        let m = fit_block_rbf(&params, &kernel, &x, &y, 2).unwrap();
        let (g0, g1) = (hand_gamma(&x, 0..2, 2.0), hand_gamma(&x, 2..6, 2.0));
        assert_close(m.gammas()[0], g0, 1e-12);
        assert_close(m.gammas()[1], g1, 1e-12);
        let q = [0.3, 0.9, 0.1, 0.5, 0.5, 0.2];
        let d = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>();
        let k = m.kernel_values(&q);
        for (s, &value) in k.iter().enumerate() {
            let sv = m.support_vector(s);
            let want = (1.5 * (-g0 * d(&q[..2], &sv[..2])).exp()
                + 0.5 * (-g1 * d(&q[2..], &sv[2..])).exp())
                / 2.0;
            assert_close(value, want, 1e-15);
        }
        // Per-block values combined (the GPU path) give the same scores.
        let per_block: Vec<Vec<f64>> = [(0..2, g0), (2..6, g1)]
            .into_iter()
            .map(|(r, g)| {
                (0..m.n_support_vectors())
                    .map(|s| (-g * d(&q[r.clone()], &m.support_vector(s)[r.clone()])).exp())
                    .collect()
            })
            .collect();
        assert_eq!(m.scores_from_block_kernels(&per_block), m.scores(&q));
    }

    #[test]
    fn bad_block_kernels_are_refused() {
        let (x, y) = random_problem(35, 20, 4, 2);
        let params = SvmParams::new().check().unwrap();
        let wrong = BlockKernel { lengths: vec![2, 3], weights: vec![1.0, 1.0], width: 1.0 };
        assert!(fit_block_rbf(&params, &wrong, &x, &y, 2).is_err());
        let zero = BlockKernel { lengths: vec![2, 2], weights: vec![0.0, 0.0], width: 1.0 };
        assert!(fit_block_rbf(&params, &zero, &x, &y, 2).is_err());
        assert!(check_block_kernel(None, 0.0).is_err());
        assert!(check_block_kernel(Some(&[1.0, -0.5]), 1.0).is_err());
        assert!(check_block_kernel(Some(&[1.0, 0.0]), 1.0).is_ok());
    }
}
