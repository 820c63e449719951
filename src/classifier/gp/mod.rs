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

mod factorisation;
mod kernel;
mod laplace;
mod model;
mod nelder_mead;
mod posterior;
#[cfg(test)]
mod tests;

use faer::Mat;
use serde::{Deserialize, Serialize};

pub use kernel::{GpKernel, KernelHyperparameters};
pub use model::GpClassifier;

use super::{check_training_set, Samples};
use crate::error::{Error, Result};
use factorisation::Factorisation;
use kernel::PairwiseBase;
use model::GpState;
use posterior::Posterior;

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
        let mut best: Option<(KernelHyperparameters, laplace::Mode, Factorisation<f32>)> = None;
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
