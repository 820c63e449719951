//! Fitting and prediction: the mode's fixed point, the hyperparameter search, accuracy,
//! predictive moments, serde and parameter errors.

use super::CENTRES;
use crate::classifier::gp::{
    laplace_mode, starting_hyperparameters, GpClassifier, GpKernel, GpParams, KernelHyperparameters,
};
use crate::classifier::test_data::{accuracy, blobs};
use crate::classifier::{Classifier, Samples};
use crate::error::Error;

#[test]
fn mode_satisfies_its_fixed_point_equation() {
    // R&W eq. 3.40: at the mode f̂ = K (y − π̂), class by class.
    let (x, y) = blobs(&CENTRES, 12, 1.5, 1);
    let h = starting_hyperparameters(GpKernel::Rbf, &x);
    let mode = laplace_mode(&x, &y, 3, &h).unwrap();
    let n = x.rows();
    let f = &mode.latent;
    let mut worst: f64 = 0.0;
    let norm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    let pi: Vec<f64> = (0..3 * n)
        .map(|ci| {
            let (c, i) = (ci / n, ci % n);
            let top = (0..3).map(|d| f[d * n + i]).fold(f64::NEG_INFINITY, f64::max);
            let total: f64 = (0..3).map(|d| (f[d * n + i] - top).exp()).sum();
            (f[c * n + i] - top).exp() / total
        })
        .collect();
    for c in 0..3 {
        for i in 0..n {
            let k_residual: f64 = (0..n)
                .map(|j| {
                    let y_jc = if y[j] == c { 1.0 } else { 0.0 };
                    h.evaluate(x.row(i), x.row(j)) * (y_jc - pi[c * n + j])
                })
                .sum();
            worst = worst.max((f[c * n + i] - k_residual).abs());
        }
    }
    assert!(worst <= 1e-6 * norm, "max |f - K(y - pi)| = {worst}, |f| = {norm}");
    assert!(mode.newton_iterations > 1);
}

#[test]
fn optimisation_does_not_lower_the_marginal_likelihood() {
    let (x, y) = blobs(&CENTRES, 10, 2.0, 2);
    let start = laplace_mode(&x, &y, 3, &starting_hyperparameters(GpKernel::Rbf, &x)).unwrap();
    let gp = GpParams::new().max_evaluations(25).check().unwrap().fit(&x, &y, 3).unwrap();
    assert!(gp.log_marginal_likelihood() >= start.log_marginal_likelihood);
    assert!(gp.evaluations() <= 25 && gp.evaluations() > 3);
    assert_ne!(gp.hyperparameters(), starting_hyperparameters(GpKernel::Rbf, &x));
}

#[test]
fn classifies_separable_blobs_with_probabilities() {
    let (x, y) = blobs(&CENTRES, 15, 1.0, 3);
    let gp = GpParams::new().max_evaluations(20).check().unwrap().fit(&x, &y, 3).unwrap();
    let (x_test, y_test) = blobs(&CENTRES, 10, 1.0, 4);
    assert_eq!(accuracy(&gp, &x_test, &y_test), 1.0);
    let all = gp.scores_many(&x_test);
    for (i, p) in all.iter().enumerate() {
        assert_eq!(p.len(), 3);
        assert!(p.iter().all(|&v| (0.0..=1.0).contains(&v)));
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let single = gp.scores(x_test.row(i));
        assert!(p.iter().zip(&single).all(|(a, b)| (a - b).abs() < 1e-12));
    }
    // Far from every blob the prediction falls back towards the prior: no class is sure.
    let far = gp.scores(&[40.0, -40.0]);
    assert!(far.iter().all(|&v| v < 0.6), "{far:?}");
}

#[test]
fn linear_kernel_separates_linearly_separable_classes() {
    let (x, y) = blobs(&CENTRES, 15, 1.0, 5);
    let gp = GpParams::new().kernel(GpKernel::Linear).max_evaluations(20).check().unwrap();
    let gp = gp.fit(&x, &y, 3).unwrap();
    assert_eq!(gp.hyperparameters().kernel(), GpKernel::Linear);
    let (x_test, y_test) = blobs(&CENTRES, 10, 1.0, 6);
    assert_eq!(accuracy(&gp, &x_test, &y_test), 1.0);
    // A linear model keeps its preference far out along a class's direction (while its
    // latent variance grows there, so the probability stays moderate).
    assert_eq!(gp.predict(&[40.0, 0.0]), 1);
    assert_eq!(gp.predict(&[0.0, 40.0]), 2);
    assert_eq!(gp.predict(&[-40.0, -40.0]), 0);
}

#[test]
fn predictive_covariance_is_symmetric_and_shrinks_near_data() {
    let (x, y) = blobs(&CENTRES, 10, 1.0, 7);
    let gp = GpParams::new().optimise(false).check().unwrap().fit(&x, &y, 3).unwrap();
    let (mean, cov) = gp.latent_predictive(x.row(0));
    let (_, cov_far) = gp.latent_predictive(&[100.0, 100.0]);
    let prior = gp.hyperparameters().evaluate(&[0.0, 0.0], &[0.0, 0.0]);
    assert_eq!(mean.len(), 3);
    for c in 0..3 {
        for d in 0..3 {
            assert!((cov[c * 3 + d] - cov[d * 3 + c]).abs() < 1e-12);
        }
        assert!(cov[c * 4] > 0.0 && cov[c * 4] < prior);
        assert!((cov_far[c * 4] - prior).abs() < 1e-9);
    }
}

#[test]
fn serde_round_trip_predicts_the_same() {
    let (x, y) = blobs(&CENTRES, 8, 1.5, 8);
    let gp = GpParams::new().max_evaluations(10).seed(3).check().unwrap().fit(&x, &y, 3).unwrap();
    let text = serde_json::to_string(&gp).unwrap();
    let back: GpClassifier = serde_json::from_str(&text).unwrap();
    assert_eq!(back.hyperparameters(), gp.hyperparameters());
    assert_eq!(back.log_marginal_likelihood(), gp.log_marginal_likelihood());
    let (probe, _) = blobs(&CENTRES, 5, 3.0, 9);
    for i in 0..probe.rows() {
        let (a, b) = (gp.scores(probe.row(i)), back.scores(probe.row(i)));
        // JSON may round the last bit of a float; the predictions must not notice.
        assert!(a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 1e-9), "{a:?} vs {b:?}");
        assert_eq!(gp.predict(probe.row(i)), back.predict(probe.row(i)));
    }
    let mut value = serde_json::to_value(&gp).unwrap();
    value["latent_mode"].as_array_mut().unwrap().pop();
    assert!(serde_json::from_value::<GpClassifier>(value).is_err());
}

#[test]
fn fixed_hyperparameters_are_kept() {
    let (x, y) = blobs(&CENTRES, 6, 1.0, 10);
    let params = GpParams::new().optimise(false).length_scale(0.5).signal_std(3.0);
    let gp = params.check().unwrap().fit(&x, &y, 3).unwrap();
    assert_eq!(
        gp.hyperparameters(),
        KernelHyperparameters::Rbf { length_scale: 0.5, signal_std: 3.0 }
    );
    let direct = laplace_mode(&x, &y, 3, &gp.hyperparameters()).unwrap();
    assert_eq!(direct.latent, gp.latent_mode());
    assert_eq!(gp.evaluations(), 1);
}

#[test]
fn bad_parameters_are_parameter_errors() {
    let bad = [
        GpParams::new().max_evaluations(0),
        GpParams::new().predictive_samples(0),
        GpParams::new().predictive_samples(999),
        GpParams::new().bias_std(1.0),
        GpParams::new().kernel(GpKernel::Linear).length_scale(1.0),
        GpParams::new().signal_std(-1.0),
        GpParams::new().length_scale(f64::NAN),
        GpParams::new().kernel(GpKernel::Linear).bias_std(f64::INFINITY),
    ];
    for p in bad {
        assert!(matches!(p.check(), Err(Error::Parameter { .. })), "{p:?}");
    }
    let (x, y) = blobs(&CENTRES, 4, 1.0, 11);
    let params = GpParams::new().optimise(false).check().unwrap();
    assert!(matches!(params.fit(&x, &y, 2), Err(Error::Input { .. })));
    let bad_h = KernelHyperparameters::Rbf { length_scale: 0.0, signal_std: 1.0 };
    assert!(matches!(laplace_mode(&x, &y, 3, &bad_h), Err(Error::Parameter { .. })));
}

#[test]
fn starting_point_heuristics() {
    let x = Samples::from_rows(&[[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]]);
    // Distances 5, 5 and 10: the median is 5.
    assert_eq!(
        starting_hyperparameters(GpKernel::Rbf, &x),
        KernelHyperparameters::Rbf { length_scale: 5.0, signal_std: 1.0 }
    );
    // Mean squared norm (0 + 25 + 100) / 3.
    let KernelHyperparameters::Linear { signal_std, bias_std } =
        starting_hyperparameters(GpKernel::Linear, &x)
    else {
        panic!("linear kernel expected");
    };
    assert!((signal_std - (3.0f64 / 125.0).sqrt()).abs() < 1e-15 && bias_std == 1.0);
}
