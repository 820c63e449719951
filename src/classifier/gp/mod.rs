//! Multi-class Gaussian process classification with the Laplace approximation, as in
//! Rasmussen & Williams (2006), "Gaussian Processes for Machine Learning" (R&W), section 3.5.
//!
//! Each class `c` has a latent function `f^c` with a zero-mean GP prior; all classes share one
//! covariance function ([`GpKernel::Rbf`] or [`GpKernel::Linear`]) and its hyperparameters, so
//! the prior covariance of all latent values is block-diagonal with `C` equal blocks. Class
//! probabilities are the softmax of the latent values. Training finds the posterior mode `f̂`
//! by Newton's method (R&W Algorithm 3.3) and, unless switched off, chooses the two
//! hyperparameters by maximising the Laplace approximation `log q(y | X, θ)` of the log
//! marginal likelihood with Nelder-Mead on their logarithms (derivative-free, a bounded
//! number of evaluations, from a deterministic start; see [`GpParams`]).
//!
//! Prediction (R&W Algorithm 3.4) uses the exact Gaussian predictive mean and covariance of
//! the latent values `f*` and estimates `E[softmax(f*)]` by Monte Carlo with a fixed number of
//! antithetic samples from a fixed seed, so the same input always gets the same
//! probabilities; they sum to 1.
//!
//! Cost: a factorisation of Algorithm 3.3 (`C` dense `n x n` Cholesky factors and inverses)
//! takes `C n³` flops, and every evaluation of `log q` needs at least one, at the mode. The
//! mode search reuses factorisations (from the previous mode, or made in single precision)
//! for most of its Newton steps, so a warm-started evaluation usually costs one or two; see
//! the `laplace` module. Memory grows as `C n²`: the best mode's matrices, the current
//! evaluation's and single-precision copies, about 130 MB for n = 840, C = 5.
//!
//! ```
//! use clothsort::classifier::gp::{GpKernel, GpParams};
//! use clothsort::classifier::{Classifier, Samples};
//!
//! let x = Samples::from_rows(&[
//!     [0.0, 0.0], [0.3, 0.1], [0.1, 0.4],
//!     [3.0, 3.0], [3.2, 2.9], [2.8, 3.3],
//! ]);
//! let y = [0, 0, 0, 1, 1, 1];
//! let params = GpParams::new().kernel(GpKernel::Rbf).max_evaluations(20).check()?;
//! let gp = params.fit(&x, &y, 2)?;
//! let p = gp.scores(&[2.9, 3.1]);
//! assert!(p[1] > p[0]);
//! assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! assert!(gp.log_marginal_likelihood().is_finite());
//! # Ok::<(), clothsort::error::Error>(())
//! ```

mod kernel;
mod laplace;
mod nelder_mead;

use std::fmt;

use faer::Mat;
use rayon::prelude::*;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

pub use kernel::{GpKernel, KernelHyperparameters};

use super::{check_training_set, Classifier, Samples};
use crate::error::{Error, Result};
use kernel::{pair_base, PairwiseBase};
use laplace::Posterior;

/// The search stays within a factor of 1000 either way of the starting hyperparameters; far
/// outside, `log q` is flat (the kernel is constant or white) and the search would only drift.
const SEARCH_HALF_WIDTH: f64 = 6.907_755_278_982_137; // ln 1000

/// First simplex edge in log space: one e-fold of each hyperparameter.
const SEARCH_STEP: f64 = 1.0;

/// The search has converged once the simplex's three values of `log q` lie within this many
/// nats of each other, and its vertices within [`SIZE_TOLERANCE`] of the best. A difference
/// of 0.05 in `log q` is a Bayes factor of 1.05 between two hyperparameter settings, far below
/// anything that tells them apart, and on the 840-row problems the classifiers are trained
/// on, the last evaluations before it is reached raise `log q` by less than 0.03 in all
/// (measured on 5 splits of a 5-class stereo feature set, neither accuracy nor test
/// log-likelihood changed).
const VALUE_TOLERANCE: f64 = 0.05;

/// See [`VALUE_TOLERANCE`]: 0.1 in the logarithms is 10% in each hyperparameter, well inside
/// the range over which `log q` changes by less than [`VALUE_TOLERANCE`] there.
const SIZE_TOLERANCE: f64 = 0.1;

/// Rows of test points handled per batch of matrix products in [`GpClassifier::scores_many`].
const PREDICTION_BATCH: usize = 256;

/// Unchecked GP classifier settings, a builder; [`GpParams::check`] validates them.
///
/// Defaults: RBF kernel, hyperparameters optimised with at most 40 evaluations of
/// `log q(y | X, θ)` (fewer once the search has converged: the simplex's values within 0.05
/// of each other and its vertices within 10% of the best), starting from the
/// median-distance heuristic (RBF: ℓ = the median distance between training rows, σ_f = 1;
/// linear: σ_f = 1 / sqrt(mean |x|²), σ_b = 1) unless set below, and 2000 Monte-Carlo
/// samples (1000 antithetic pairs) per prediction with seed 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpParams {
    kernel: GpKernel,
    optimise: bool,
    max_evaluations: usize,
    length_scale: Option<f64>,
    signal_std: Option<f64>,
    bias_std: Option<f64>,
    predictive_samples: usize,
    seed: u64,
}

impl Default for GpParams {
    fn default() -> Self {
        GpParams {
            kernel: GpKernel::Rbf,
            optimise: true,
            max_evaluations: 40,
            length_scale: None,
            signal_std: None,
            bias_std: None,
            predictive_samples: 2000,
            seed: 0,
        }
    }
}

impl GpParams {
    /// The defaults (see the type's documentation).
    pub fn new() -> Self {
        Self::default()
    }

    /// The covariance function of every class.
    pub fn kernel(mut self, kernel: GpKernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// Whether to maximise `log q(y | X, θ)` over the hyperparameters (else they stay at the
    /// starting values).
    pub fn optimise(mut self, optimise: bool) -> Self {
        self.optimise = optimise;
        self
    }

    /// Most evaluations of `log q(y | X, θ)` (each one a Newton mode search) the optimiser
    /// may spend, at least 1.
    pub fn max_evaluations(mut self, max_evaluations: usize) -> Self {
        self.max_evaluations = max_evaluations;
        self
    }

    /// Starting (or, without optimisation, final) RBF length scale ℓ.
    pub fn length_scale(mut self, length_scale: f64) -> Self {
        self.length_scale = Some(length_scale);
        self
    }

    /// Starting (or final) signal standard deviation σ_f of either kernel.
    pub fn signal_std(mut self, signal_std: f64) -> Self {
        self.signal_std = Some(signal_std);
        self
    }

    /// Starting (or final) bias standard deviation σ_b of the linear kernel.
    pub fn bias_std(mut self, bias_std: f64) -> Self {
        self.bias_std = Some(bias_std);
        self
    }

    /// Monte-Carlo samples of `f*` per prediction, a positive even number (they come in
    /// antithetic pairs); the standard error of a probability is at most
    /// `0.5 / sqrt(samples / 2)`, and usually well below it.
    pub fn predictive_samples(mut self, predictive_samples: usize) -> Self {
        self.predictive_samples = predictive_samples;
        self
    }

    /// Seed of the Monte-Carlo samples.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Validates the settings.
    pub fn check(&self) -> Result<CheckedGpParams> {
        if self.max_evaluations == 0 {
            return Err(Error::parameter("GP max_evaluations must be at least 1, got 0"));
        }
        if self.predictive_samples == 0 || self.predictive_samples % 2 == 1 {
            return Err(Error::parameter(format!(
                "GP predictive_samples must be a positive even number, got {}",
                self.predictive_samples
            )));
        }
        match self.kernel {
            GpKernel::Rbf if self.bias_std.is_some() => {
                return Err(Error::parameter("GP bias_std applies to the linear kernel only"));
            }
            GpKernel::Linear if self.length_scale.is_some() => {
                return Err(Error::parameter("GP length_scale applies to the RBF kernel only"));
            }
            _ => {}
        }
        for (name, value) in [
            ("length_scale", self.length_scale),
            ("signal_std", self.signal_std),
            ("bias_std", self.bias_std),
        ] {
            if let Some(v) = value {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(Error::parameter(format!(
                        "GP {name} must be positive and finite, got {v}"
                    )));
                }
            }
        }
        Ok(CheckedGpParams(self.clone()))
    }
}

/// GP settings that passed [`GpParams::check`].
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedGpParams(GpParams);

impl CheckedGpParams {
    /// The validated settings.
    pub fn params(&self) -> &GpParams {
        &self.0
    }

    /// Trains on rows `x` with labels `y` in `0..n_classes`; see [`fit`].
    pub fn fit(&self, x: &Samples, y: &[usize], n_classes: usize) -> Result<GpClassifier> {
        fit(self, x, y, n_classes)
    }

    /// The starting hyperparameters for `x`: the heuristic, overridden by those set.
    fn start(&self, base: &PairwiseBase) -> KernelHyperparameters {
        let p = &self.0;
        match base.starting_hyperparameters() {
            KernelHyperparameters::Rbf { length_scale, signal_std } => KernelHyperparameters::Rbf {
                length_scale: p.length_scale.unwrap_or(length_scale),
                signal_std: p.signal_std.unwrap_or(signal_std),
            },
            KernelHyperparameters::Linear { signal_std, bias_std } => {
                KernelHyperparameters::Linear {
                    signal_std: p.signal_std.unwrap_or(signal_std),
                    bias_std: p.bias_std.unwrap_or(bias_std),
                }
            }
        }
    }
}

/// Trains a multi-class Laplace GP classifier on rows `x` with labels `y` in `0..n_classes`.
///
/// With optimisation, Nelder-Mead minimises `−log q(y | X, θ)` over the logarithms of the two
/// hyperparameters, starting at the deterministic start (which is also the first point
/// evaluated, so the result is never worse than it) and staying within a factor of 1000 of
/// it, until it has converged (see [`GpParams`]) or spent `max_evaluations`; each
/// evaluation's Newton search starts from the best mode so far. The classifier keeps the best
/// point found.
///
/// Fails with [`Error::Input`] for a training set that [`check_training_set`] rejects, without
/// features, or when no hyperparameters give a usable approximation.
///
/// ```
/// use clothsort::classifier::gp::{fit, GpKernel, GpParams, KernelHyperparameters};
/// use clothsort::classifier::{Classifier, Samples};
///
/// let x = Samples::from_rows(&[[-2.0], [-1.5], [-1.0], [1.0], [1.5], [2.0]]);
/// let y = [0, 0, 0, 1, 1, 1];
/// let params = GpParams::new().kernel(GpKernel::Linear).optimise(false).signal_std(2.0);
/// let gp = fit(&params.check()?, &x, &y, 2)?;
/// let expected = KernelHyperparameters::Linear { signal_std: 2.0, bias_std: 1.0 };
/// assert_eq!(gp.hyperparameters(), expected);
/// assert_eq!(gp.predict(&[3.0]), 1);
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn fit(
    params: &CheckedGpParams,
    x: &Samples,
    y: &[usize],
    n_classes: usize,
) -> Result<GpClassifier> {
    fit_with_tolerances(params, x, y, n_classes, VALUE_TOLERANCE, SIZE_TOLERANCE)
}

/// [`fit`] with the Nelder-Mead convergence tolerances given (see [`VALUE_TOLERANCE`]).
fn fit_with_tolerances(
    params: &CheckedGpParams,
    x: &Samples,
    y: &[usize],
    n_classes: usize,
    value_tolerance: f64,
    size_tolerance: f64,
) -> Result<GpClassifier> {
    check_training_set(x, y, n_classes)?;
    if x.cols() == 0 {
        return Err(Error::input("GP classifier needs at least one feature"));
    }
    let p = &params.0;
    let base = PairwiseBase::new(p.kernel, x);
    let start = params.start(&base);
    let (hyperparameters, mode, evaluations) = if p.optimise {
        let start_log = start.to_log();
        // The best point so far, with its factorisation in single precision for warm starts.
        let mut best: Option<(KernelHyperparameters, laplace::Mode, laplace::Factorisation<f32>)> =
            None;
        let objective = |log: &[f64]| -> f64 {
            if log.iter().zip(&start_log).any(|(v, s)| (v - s).abs() > SEARCH_HALF_WIDTH) {
                return f64::INFINITY;
            }
            let h = KernelHyperparameters::from_log(p.kernel, log);
            let k = base.kernel_matrix(&h);
            let warm = best.as_ref().map(|(_, m, single)| laplace::WarmStart {
                alpha: m.alpha.as_ref(),
                latent: m.latent.as_ref(),
                kernel: m.kernel_f32.as_ref(),
                factorisation: single,
            });
            match laplace::find_mode(k.as_ref(), y, n_classes, warm) {
                Ok(mode) => {
                    let value = mode.log_marginal_likelihood;
                    if best.as_ref().is_none_or(|(_, b, _)| value > b.log_marginal_likelihood) {
                        let single = mode.factorisation.to_precision::<f32>();
                        best = Some((h, mode, single));
                    }
                    -value
                }
                // A θ where the approximation breaks down is one to move away from.
                Err(_) => f64::INFINITY,
            }
        };
        let stopping = nelder_mead::Stopping {
            max_evaluations: p.max_evaluations,
            value_tolerance,
            size_tolerance,
        };
        let minimum = nelder_mead::minimise(objective, &start_log, SEARCH_STEP, stopping);
        let (h, mode, _) = best.ok_or_else(|| {
            Error::input("GP Laplace approximation failed at every hyperparameter tried")
        })?;
        (h, mode, minimum.evaluations)
    } else {
        let k = base.kernel_matrix(&start);
        (start, laplace::find_mode(k.as_ref(), y, n_classes, None)?, 1)
    };
    let latent_mode = to_class_major(&mode.latent);
    let posterior = Posterior::new(mode.latent.as_ref(), y, mode.factorisation);
    let state = GpState {
        hyperparameters,
        n_classes,
        x_train: x.clone(),
        labels: y.to_vec(),
        latent_mode,
        log_marginal_likelihood: mode.log_marginal_likelihood,
        evaluations,
        predictive_samples: p.predictive_samples,
        seed: p.seed,
    };
    Ok(GpClassifier { state, posterior })
}

/// The posterior mode of R&W Algorithm 3.3 at fixed hyperparameters.
#[derive(Clone, Debug, PartialEq)]
pub struct LaplaceMode {
    /// `f̂` in R&W's order: class `c`'s latent value at row `i` is `latent[c * n + i]`.
    pub latent: Vec<f64>,
    /// The Laplace approximation `log q(y | X, θ)` of the log marginal likelihood (R&W eq.
    /// 3.44).
    pub log_marginal_likelihood: f64,
    /// Newton steps taken from `f = 0`, with a new factorisation or reusing an earlier one.
    pub newton_iterations: usize,
}

/// Runs R&W Algorithm 3.3 on rows `x` with labels `y` in `0..n_classes` at the given
/// hyperparameters, from `f = 0`.
///
/// ```
/// use clothsort::classifier::gp::{laplace_mode, KernelHyperparameters};
/// use clothsort::classifier::Samples;
///
/// let x = Samples::from_rows(&[[0.0], [1.0], [2.0], [3.0]]);
/// let h = KernelHyperparameters::Rbf { length_scale: 1.0, signal_std: 1.0 };
/// let mode = laplace_mode(&x, &[0, 0, 1, 1], 2, &h)?;
/// assert_eq!(mode.latent.len(), 8);
/// // Row 0 leans to class 0, row 3 to class 1.
/// assert!(mode.latent[0] > mode.latent[4] && mode.latent[7] > mode.latent[3]);
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn laplace_mode(
    x: &Samples,
    y: &[usize],
    n_classes: usize,
    hyperparameters: &KernelHyperparameters,
) -> Result<LaplaceMode> {
    check_training_set(x, y, n_classes)?;
    hyperparameters.check()?;
    let k = PairwiseBase::new(hyperparameters.kernel(), x).kernel_matrix(hyperparameters);
    let mode = laplace::find_mode(k.as_ref(), y, n_classes, None)?;
    Ok(LaplaceMode {
        latent: to_class_major(&mode.latent),
        log_marginal_likelihood: mode.log_marginal_likelihood,
        newton_iterations: mode.newton_iterations,
    })
}

/// The deterministic starting hyperparameters that [`fit`] uses for `x` when none are set
/// (see [`GpParams`]).
pub fn starting_hyperparameters(kernel: GpKernel, x: &Samples) -> KernelHyperparameters {
    PairwiseBase::new(kernel, x).starting_hyperparameters()
}

/// An `n x C` matrix as R&W's stacked vector (class after class).
fn to_class_major(m: &Mat<f64>) -> Vec<f64> {
    (0..m.ncols()).flat_map(|c| (0..m.nrows()).map(move |i| m[(i, c)])).collect()
}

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
    state: GpState,
    posterior: Posterior,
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
                    laplace::expected_softmax(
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
        laplace::expected_softmax(&mean, &cov, self.state.predictive_samples / 2, self.state.seed)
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
struct GpState {
    hyperparameters: KernelHyperparameters,
    n_classes: usize,
    x_train: Samples,
    labels: Vec<usize>,
    latent_mode: Vec<f64>,
    log_marginal_likelihood: f64,
    evaluations: usize,
    predictive_samples: usize,
    seed: u64,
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
        let factorisation =
            laplace::factorise(k.as_ref(), laplace::softmax_rows(latent.as_ref()).as_ref())?;
        let posterior = Posterior::new(latent.as_ref(), &s.labels, factorisation);
        Ok(GpClassifier { state: s, posterior })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kernels_ref::rng::SplitMix64;

    /// `per_class` points uniform within `spread` of each of `centres`.
    fn blobs(
        centres: &[[f64; 2]],
        per_class: usize,
        spread: f64,
        seed: u64,
    ) -> (Samples, Vec<usize>) {
        let mut rng = SplitMix64::new(seed);
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        for (c, centre) in centres.iter().enumerate() {
            for _ in 0..per_class {
                rows.push([
                    centre[0] + spread * (2.0 * rng.next_f64() - 1.0),
                    centre[1] + spread * (2.0 * rng.next_f64() - 1.0),
                ]);
                labels.push(c);
            }
        }
        (Samples::from_rows(&rows), labels)
    }

    const CENTRES: [[f64; 2]; 3] = [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];

    fn accuracy(gp: &GpClassifier, x: &Samples, y: &[usize]) -> f64 {
        let right = (0..x.rows()).filter(|&i| gp.predict(x.row(i)) == y[i]).count();
        right as f64 / y.len() as f64
    }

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
        let gp =
            GpParams::new().max_evaluations(10).seed(3).check().unwrap().fit(&x, &y, 3).unwrap();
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

    /// 4 overlapping classes in 30 dimensions: centres uniform in [0, 1]^30 (seed 7), each row
    /// its class centre plus uniform noise of half-width 1.5, the labels cycling through the
    /// classes.
    fn reference_problem(rows: usize, seed: u64) -> (Samples, Vec<usize>) {
        let (d, n_classes) = (30, 4);
        let mut rng = SplitMix64::new(7);
        let centres: Vec<Vec<f64>> =
            (0..n_classes).map(|_| (0..d).map(|_| rng.next_f64()).collect()).collect();
        let mut rng = SplitMix64::new(seed);
        let mut data = Vec::with_capacity(rows * d);
        let mut labels = Vec::with_capacity(rows);
        for i in 0..rows {
            let c = i % n_classes;
            for centre in &centres[c] {
                data.push(centre + 1.5 * (2.0 * rng.next_f64() - 1.0));
            }
            labels.push(c);
        }
        (Samples::new(rows, d, data), labels)
    }

    fn relative_error(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
    }

    /// What the implementation with one exact factorisation per Newton step (no reused
    /// factorisations, no warm start from the previous mode's f) gave on
    /// `reference_problem(100, 1)` (100 x 30, 4 classes), with default settings but 15
    /// evaluations and the Nelder-Mead tolerances of then, predicting
    /// `reference_problem(5, 2)`. Mode searches now take other steps to the same mode, which
    /// both determine only to within the gradient tolerance (1e-9 on `a`, so up to about
    /// 1e-6 on `f̂ = K a` with this problem's σ_f). Allowed: log q at fixed hyperparameters
    /// within 1e-9 relative (found 3e-13), the optimised hyperparameters (15 Nelder-Mead
    /// evaluations that must take the same path) within 1e-5 relative (found 2e-9), log q
    /// there within 1e-8 relative (found 2e-9) and the predicted probabilities (seeded Monte
    /// Carlo) within 1e-4 (found 6e-7). (On a 200-row version of the problem and all 40
    /// evaluations: 4e-12, equal, 2e-10 and 1e-6.)
    #[test]
    fn reproduces_results_recorded_before_the_reused_factorisations() {
        struct Recorded {
            kernel: GpKernel,
            start_log_q: f64,
            fitted: [f64; 2],
            fitted_log_q: f64,
            probabilities: [[f64; 4]; 5],
        }
        let recorded = [
            Recorded {
                kernel: GpKernel::Rbf,
                start_log_q: -125.46660835825018,
                fitted: [10.810412509578727, 7.161718742493711],
                fitted_log_q: -107.77974818828328,
                probabilities: [
                    [
                        0.7750826408088562,
                        0.07679049461723679,
                        0.06249382657417124,
                        0.08563303799973503,
                    ],
                    [
                        0.02994071410205931,
                        0.4878217031753811,
                        0.14284022827591583,
                        0.3393973544466436,
                    ],
                    [
                        0.3677794304974802,
                        0.051002520788054624,
                        0.5159264323005945,
                        0.06529161641387075,
                    ],
                    [
                        0.19333587901120183,
                        0.07216893262151776,
                        0.0566592494933784,
                        0.6778359388739027,
                    ],
                    [
                        0.5868755103324453,
                        0.11137908945611229,
                        0.11283747161463846,
                        0.18890792859680317,
                    ],
                ],
            },
            Recorded {
                kernel: GpKernel::Linear,
                start_log_q: -115.70521951865288,
                fitted: [0.5043415191522255, 1.8107660721193872],
                fitted_log_q: -104.26889164851767,
                probabilities: [
                    [
                        0.8084075553731989,
                        0.05772573350211875,
                        0.0507522790893602,
                        0.08311443203532265,
                    ],
                    [
                        0.020870008321831713,
                        0.474812250445465,
                        0.11876272104110785,
                        0.38555502019159565,
                    ],
                    [
                        0.36706788888228814,
                        0.028880635292962788,
                        0.5516740597279272,
                        0.05237741609682213,
                    ],
                    [
                        0.1902348448876509,
                        0.07479385275765647,
                        0.04484731906828731,
                        0.6901239832864053,
                    ],
                    [
                        0.6281056297553695,
                        0.09557344293659586,
                        0.09367377839340435,
                        0.1826471489146313,
                    ],
                ],
            },
        ];
        let (x, y) = reference_problem(100, 1);
        let (x_test, _) = reference_problem(5, 2);
        for r in recorded {
            let start = starting_hyperparameters(r.kernel, &x);
            let mode = laplace_mode(&x, &y, 4, &start).unwrap();
            let e = relative_error(mode.log_marginal_likelihood, r.start_log_q);
            assert!(e < 1e-9, "{:?}: log q at the start differs by {e:e}", r.kernel);
            let params = GpParams::new().kernel(r.kernel).max_evaluations(15).check().unwrap();
            let gp = fit_with_tolerances(&params, &x, &y, 4, 1e-3, 1e-2).unwrap();
            assert_eq!(gp.evaluations(), 15);
            let fitted = match gp.hyperparameters() {
                KernelHyperparameters::Rbf { length_scale, signal_std } => {
                    [length_scale, signal_std]
                }
                KernelHyperparameters::Linear { signal_std, bias_std } => [signal_std, bias_std],
            };
            for (got, want) in fitted.iter().zip(r.fitted) {
                let e = relative_error(*got, want);
                assert!(e < 1e-5, "{:?}: hyperparameters {fitted:?} vs {:?}", r.kernel, r.fitted);
            }
            let e = relative_error(gp.log_marginal_likelihood(), r.fitted_log_q);
            assert!(e < 1e-8, "{:?}: fitted log q differs by {e:e}", r.kernel);
            for (i, want) in r.probabilities.iter().enumerate() {
                let got = gp.scores(x_test.row(i));
                let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(worst < 1e-4, "{:?} row {i}: {got:?} vs {want:?}", r.kernel);
            }
        }
    }

    /// With the default tolerances the search on the problem above stops before the
    /// tolerances of then did (after 40 and 34 evaluations), within [`VALUE_TOLERANCE`] of
    /// the `log q` it reached then.
    #[test]
    fn default_search_converges_early_without_losing_likelihood() {
        let (x, y) = reference_problem(100, 1);
        let then =
            [(GpKernel::Rbf, 40, -107.57926157859492), (GpKernel::Linear, 34, -104.25013213168688)];
        for (kernel, evaluations, log_q) in then {
            let gp = GpParams::new().kernel(kernel).check().unwrap().fit(&x, &y, 4).unwrap();
            assert!(gp.evaluations() < evaluations, "{kernel:?}: {} evaluations", gp.evaluations());
            let loss = log_q - gp.log_marginal_likelihood();
            assert!(loss < VALUE_TOLERANCE, "{kernel:?}: log q {loss} below the old search's");
        }
    }

    /// Models serialised by the implementation before the reused factorisations load and
    /// predict what they predicted then (to rounding).
    #[test]
    fn loads_models_saved_before_the_reused_factorisations() {
        let saved = [
            (
                concat!(
                    r#"{"hyperparameters":{"Rbf":{"length_scale":1.072543662286626,"#,
                    r#""signal_std":7.38905609893065}},"n_classes":3,"x_train":{"rows":12,"#,
                    r#""cols":2,"data":[0.0,0.1,0.4,-0.2,-0.3,0.3,0.2,0.5,3.0,0.2,3.4,-0.1,"#,
                    r#"2.7,0.6,3.1,0.9,0.2,3.1,-0.4,2.8,0.5,3.3,0.1,2.5]},"labels":[0,0,0,0,"#,
                    r#"1,1,1,1,2,2,2,2],"latent_mode":[3.373341191185058,3.0754985540349082,"#,
                    r#"3.1470153669087972,3.098324334180494,-1.6436740498098832,"#,
                    r#"-1.5142878037933372,-1.4898578970064913,-1.5609339282195172,"#,
                    r#"-1.7032614922545197,-1.4948089365377473,-1.5646180257127948,"#,
                    r#"-1.368777764420878,-1.697708839909962,-1.4460200223387443,"#,
                    r#"-1.6568491388395148,-1.6559037357257593,3.3546784971174417,"#,
                    r#"3.01948112145828,3.143217981227695,3.1141246105397964,"#,
                    r#"-1.683383083191628,-1.5917511745508677,-1.511238512419668,"#,
                    r#"-1.7103344409288421,-1.6756323512751496,-1.6294785316962137,"#,
                    r#"-1.490166228069334,-1.442420598454787,-1.7110044473076018,"#,
                    r#"-1.5051933176649812,-1.6533600842212421,-1.5531906823203123,"#,
                    r#"3.386644575446176,3.086560111088635,3.075856538132491,"#,
                    r#"3.0791122053497375],"log_marginal_likelihood":-6.1404519802461355,"#,
                    r#""evaluations":8,"predictive_samples":200,"seed":5}"#,
                ),
                [
                    [0.37930170791675755, 0.30996774685222034, 0.3107305452310224],
                    [0.3994602427200779, 0.22661142433268172, 0.3739283329472402],
                    [0.30170409811757304, 0.3207260818444532, 0.37756982003797407],
                ],
            ),
            (
                concat!(
                    r#"{"hyperparameters":{"Linear":{"signal_std":2.310948749283662,"#,
                    r#""bias_std":2.398875293967098}},"n_classes":3,"x_train":{"rows":12,"#,
                    r#""cols":2,"data":[0.0,0.1,0.4,-0.2,-0.3,0.3,0.2,0.5,3.0,0.2,3.4,-0.1,"#,
                    r#"2.7,0.6,3.1,0.9,0.2,3.1,-0.4,2.8,0.5,3.3,0.1,2.5]},"labels":[0,0,0,0,"#,
                    r#"1,1,1,1,2,2,2,2],"latent_mode":[1.9388163653353654,1.8963530004923288,"#,
                    r#"1.9956028727767023,1.3689270391145378,-0.7239233490390008,"#,
                    r#"-0.7663867138820355,-0.8666487120701406,-1.5076476883306045,"#,
                    r#"-1.224727277027652,-0.4128627154913127,-1.6805375254139416,"#,
                    r#"-0.5407588729722846,-1.0297682591948953,-0.3571286673195646,"#,
                    r#"-1.5245441330387979,-0.9069325046343267,3.102869593986125,"#,
                    r#"3.7755091858614556,2.5304631596414606,2.9702110700145035,"#,
                    r#"-1.916129791144238,-2.6339745770793748,-1.57661503830186,"#,
                    r#"-1.8222865474229974,-0.9090481061404585,-1.5392243331727318,"#,
                    r#"-0.4710587397379083,-0.4619945344801904,-2.37894624494696,"#,
                    r#"-3.0091224719792335,-1.663814447571173,-1.4625633816837316,"#,
                    r#"3.1408570681719046,3.0468372925706717,3.257152563715832,"#,
                    r#"2.363045420395295],"log_marginal_likelihood":-6.488205442029999,"#,
                    r#""evaluations":8,"predictive_samples":200,"seed":5}"#,
                ),
                [
                    [0.35321683579724467, 0.46174305514293906, 0.1850401090598162],
                    [0.3565105660514519, 0.18420246870462786, 0.4592869652439203],
                    [0.13836689660657542, 0.4395005443314578, 0.4221325590619669],
                ],
            ),
        ];
        for (json, expected) in saved {
            let gp: GpClassifier = serde_json::from_str(json).unwrap();
            for (probe, want) in [[1.5, 0.2], [0.3, 1.4], [2.0, 2.0]].iter().zip(expected) {
                let got = gp.scores(probe);
                let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(worst < 1e-9, "{probe:?}: {got:?} vs {want:?}");
                assert_eq!(gp.predict(probe), crate::classifier::argmax(&want));
            }
        }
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
}
