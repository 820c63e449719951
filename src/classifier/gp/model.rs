//! The trained classifier: prediction (R&W Algorithm 3.4) and what a saved model holds.

use std::fmt;

use faer::Mat;
use rayon::prelude::*;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::factorisation::factorise;
use super::kernel::{pair_base, PairwiseBase};
use super::laplace::softmax_rows;
use super::posterior::{expected_softmax, Posterior};
use super::{KernelHyperparameters, PREDICTION_BATCH};
use crate::classifier::{check_training_set, Classifier, Samples};
use crate::error::{Error, Result};

/// A trained multi-class Laplace GP classifier; its scores are predictive class
/// probabilities.
///
/// Keeps the training rows, the hyperparameters and the latent mode `f̂`, and with them the
/// matrices of Algorithm 3.4 (`y − π̂`, the `E_c` as triangular factors, and `M`).
/// Serialisation writes only the former; deserialisation recomputes the matrices from them
/// (one factorisation, a tenth of a second for 840 rows and 5 classes), which keeps saved
/// models small (the training rows dominate) and checks their consistency.
#[derive(Clone)]
pub struct GpClassifier {
    pub(super) state: GpState,
    pub(super) posterior: Posterior,
}

impl GpClassifier {
    /// The hyperparameters in use (the optimised ones when optimisation was on).
    pub fn hyperparameters(&self) -> KernelHyperparameters {
        self.state.hyperparameters
    }

    /// `log q(y | X, θ)` at [`GpClassifier::hyperparameters`].
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.state.log_marginal_likelihood
    }

    /// Evaluations of `log q(y | X, θ)` that training spent.
    pub fn evaluations(&self) -> usize {
        self.state.evaluations
    }

    /// The posterior mode `f̂`, class `c`'s value at training row `i` at `c * n + i`.
    pub fn latent_mode(&self) -> &[f64] {
        &self.state.latent_mode
    }

    /// Number of features a sample must have.
    pub fn n_features(&self) -> usize {
        self.state.x_train.cols()
    }

    /// Mean (`C` values) and covariance (`C x C`, row-major) of the Gaussian approximation of
    /// the latent values `f*` at `x` (R&W eqs. 3.42-3.43, the first part of Algorithm 3.4).
    ///
    /// Panics if `x` does not have [`GpClassifier::n_features`] values.
    pub fn latent_predictive(&self, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let one = Samples::new(1, x.len(), x.to_vec());
        let (mean, mut covariances) = self.moments(&one, 0, 1);
        let mean = (0..self.state.n_classes).map(|c| mean[(0, c)]).collect();
        (mean, covariances.remove(0))
    }

    /// [`Classifier::scores`] of every row of `x`, in batches of matrix products and with the
    /// Monte-Carlo averages in parallel.
    ///
    /// Panics if `x` does not have [`GpClassifier::n_features`] columns.
    pub fn scores_many(&self, x: &Samples) -> Vec<Vec<f64>> {
        assert_eq!(x.cols(), self.n_features(), "GP classifier: samples have the wrong width");
        let mut scores = Vec::with_capacity(x.rows());
        let mut start = 0;
        while start < x.rows() {
            let end = (start + PREDICTION_BATCH).min(x.rows());
            let (mean, covariances) = self.moments(x, start, end);
            let batch: Vec<Vec<f64>> = (0..end - start)
                .into_par_iter()
                .map(|j| {
                    let m: Vec<f64> = (0..self.state.n_classes).map(|c| mean[(j, c)]).collect();
                    expected_softmax(
                        &m,
                        &covariances[j],
                        self.state.predictive_samples / 2,
                        self.state.seed,
                    )
                })
                .collect();
            scores.extend(batch);
            start = end;
        }
        scores
    }

    /// Predictive moments of rows `start..end` of `x`.
    fn moments(&self, x: &Samples, start: usize, end: usize) -> (Mat<f64>, Vec<Vec<f64>>) {
        assert_eq!(x.cols(), self.n_features(), "GP classifier: sample has the wrong length");
        let kernel = self.state.hyperparameters.kernel();
        let n = self.state.x_train.rows();
        let columns: Vec<Vec<f64>> = (start..end)
            .into_par_iter()
            .map(|j| {
                (0..n)
                    .map(|i| {
                        self.state.hyperparameters.covariance_from_base(pair_base(
                            kernel,
                            self.state.x_train.row(i),
                            x.row(j),
                        ))
                    })
                    .collect()
            })
            .collect();
        let k_star = Mat::from_fn(n, end - start, |i, j| columns[j][i]);
        let k_star_star: Vec<f64> =
            (start..end).map(|j| self.state.hyperparameters.evaluate(x.row(j), x.row(j))).collect();
        self.posterior.latent_moments(k_star.as_ref(), &k_star_star)
    }
}

impl Classifier for GpClassifier {
    fn n_classes(&self) -> usize {
        self.state.n_classes
    }

    /// The predictive class probabilities `E[softmax(f*)]` at `x` (R&W Algorithm 3.4 by
    /// Monte Carlo); they sum to 1.
    ///
    /// Panics if `x` does not have [`GpClassifier::n_features`] values.
    fn scores(&self, x: &[f64]) -> Vec<f64> {
        let (mean, cov) = self.latent_predictive(x);
        expected_softmax(&mean, &cov, self.state.predictive_samples / 2, self.state.seed)
    }
}

impl fmt::Debug for GpClassifier {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpClassifier")
            .field("hyperparameters", &self.state.hyperparameters)
            .field("n_classes", &self.state.n_classes)
            .field("training_rows", &self.state.x_train.rows())
            .field("n_features", &self.state.x_train.cols())
            .field("log_marginal_likelihood", &self.state.log_marginal_likelihood)
            .field("evaluations", &self.state.evaluations)
            .field("predictive_samples", &self.state.predictive_samples)
            .field("seed", &self.state.seed)
            .finish_non_exhaustive()
    }
}

/// What a saved [`GpClassifier`] holds: everything but the matrices recomputed on loading.
#[derive(Clone, Serialize, Deserialize)]
pub(super) struct GpState {
    pub(super) hyperparameters: KernelHyperparameters,
    pub(super) n_classes: usize,
    pub(super) x_train: Samples,
    pub(super) labels: Vec<usize>,
    pub(super) latent_mode: Vec<f64>,
    pub(super) log_marginal_likelihood: f64,
    pub(super) evaluations: usize,
    pub(super) predictive_samples: usize,
    pub(super) seed: u64,
}

impl Serialize for GpClassifier {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        self.state.serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for GpClassifier {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        let state = GpState::deserialize(deserializer)?;
        GpClassifier::from_state(state).map_err(serde::de::Error::custom)
    }
}

impl GpClassifier {
    /// Checks a saved state and recomputes Algorithm 3.4's matrices at its mode.
    fn from_state(s: GpState) -> Result<GpClassifier> {
        let n = s.x_train.rows();
        if s.x_train.data().len() != n * s.x_train.cols() {
            return Err(Error::input("saved GP classifier: training matrix has the wrong size"));
        }
        check_training_set(&s.x_train, &s.labels, s.n_classes)?;
        s.hyperparameters.check()?;
        if s.latent_mode.len() != n * s.n_classes || s.latent_mode.iter().any(|v| !v.is_finite()) {
            return Err(Error::input("saved GP classifier: latent mode has the wrong length"));
        }
        if s.predictive_samples == 0 || s.predictive_samples % 2 == 1 {
            return Err(Error::input("saved GP classifier: predictive_samples must be even"));
        }
        let latent = Mat::from_fn(n, s.n_classes, |i, c| s.latent_mode[c * n + i]);
        let k = PairwiseBase::new(s.hyperparameters.kernel(), &s.x_train)
            .kernel_matrix(&s.hyperparameters);
        let factorisation = factorise(k.as_ref(), softmax_rows(latent.as_ref()).as_ref())?;
        let posterior = Posterior::new(latent.as_ref(), &s.labels, factorisation);
        Ok(GpClassifier { state: s, posterior })
    }
}
