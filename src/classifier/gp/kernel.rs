//! Covariance functions shared by all classes, and the pairwise quantities they are built
//! from.

use faer::Mat;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::super::Samples;
use crate::error::{Error, Result};

/// Which covariance function the latent functions have a priori.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum GpKernel {
    /// Squared exponential, `k(x, x') = signal_std² exp(-|x - x'|² / (2 length_scale²))`
    /// (R&W section 4.2.1).
    Rbf,
    /// Linear with a bias, `k(x, x') = signal_std² x·x' + bias_std²`: Bayesian linear
    /// regression with weights of variance `signal_std²` and an intercept of variance
    /// `bias_std²` for each latent function (R&W sections 2.1 and 4.2.2).
    Linear,
}

/// A covariance function with its hyperparameters, the same for every class.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum KernelHyperparameters {
    /// See [`GpKernel::Rbf`].
    Rbf {
        /// Characteristic length scale ℓ.
        length_scale: f64,
        /// Signal standard deviation σ_f.
        signal_std: f64,
    },
    /// See [`GpKernel::Linear`].
    Linear {
        /// Prior standard deviation σ_f of each weight.
        signal_std: f64,
        /// Prior standard deviation σ_b of the intercept.
        bias_std: f64,
    },
}

impl KernelHyperparameters {
    /// Which covariance function these are the hyperparameters of.
    pub fn kernel(&self) -> GpKernel {
        match self {
            KernelHyperparameters::Rbf { .. } => GpKernel::Rbf,
            KernelHyperparameters::Linear { .. } => GpKernel::Linear,
        }
    }

    /// The covariance `k(a, b)`.
    ///
    /// ```
    /// use clothsort::classifier::gp::KernelHyperparameters;
    /// let rbf = KernelHyperparameters::Rbf { length_scale: 1.0, signal_std: 2.0 };
    /// assert_eq!(rbf.evaluate(&[1.0, 2.0], &[1.0, 2.0]), 4.0);
    /// let linear = KernelHyperparameters::Linear { signal_std: 1.0, bias_std: 0.5 };
    /// assert_eq!(linear.evaluate(&[1.0, 2.0], &[3.0, 1.0]), 5.25);
    /// ```
    pub fn evaluate(&self, a: &[f64], b: &[f64]) -> f64 {
        self.covariance_from_base(pair_base(self.kernel(), a, b))
    }

    /// The covariance from the pairwise quantity of [`pair_base`].
    pub(super) fn covariance_from_base(&self, base: f64) -> f64 {
        match *self {
            KernelHyperparameters::Rbf { length_scale, signal_std } => {
                signal_std * signal_std * (-base / (2.0 * length_scale * length_scale)).exp()
            }
            KernelHyperparameters::Linear { signal_std, bias_std } => {
                signal_std * signal_std * base + bias_std * bias_std
            }
        }
    }

    /// Natural logarithms of the two hyperparameters, the coordinates the optimiser moves in.
    pub(super) fn to_log(self) -> [f64; 2] {
        match self {
            KernelHyperparameters::Rbf { length_scale, signal_std } => {
                [length_scale.ln(), signal_std.ln()]
            }
            KernelHyperparameters::Linear { signal_std, bias_std } => {
                [signal_std.ln(), bias_std.ln()]
            }
        }
    }

    /// Inverse of [`KernelHyperparameters::to_log`].
    pub(super) fn from_log(kernel: GpKernel, log: &[f64]) -> Self {
        match kernel {
            GpKernel::Rbf => {
                KernelHyperparameters::Rbf { length_scale: log[0].exp(), signal_std: log[1].exp() }
            }
            GpKernel::Linear => {
                KernelHyperparameters::Linear { signal_std: log[0].exp(), bias_std: log[1].exp() }
            }
        }
    }

    /// Every hyperparameter must be positive and finite.
    pub(super) fn check(&self) -> Result<()> {
        let values = match *self {
            KernelHyperparameters::Rbf { length_scale, signal_std } => {
                [("length_scale", length_scale), ("signal_std", signal_std)]
            }
            KernelHyperparameters::Linear { signal_std, bias_std } => {
                [("signal_std", signal_std), ("bias_std", bias_std)]
            }
        };
        for (name, v) in values {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::parameter(format!(
                    "GP kernel {name} must be positive and finite, got {v}"
                )));
            }
        }
        Ok(())
    }
}

/// What a covariance function reads from a pair of inputs: the squared distance for the RBF
/// kernel, the dot product for the linear one. Hyperparameters only rescale it, so the
/// optimiser computes the pairs once.
///
/// The sum runs in [`LANES`] interleaved partial sums (which the compiler vectorises), in an
/// order that depends only on the positions, so `pair_base(a, b) == pair_base(b, a)` and
/// the squared distance of a row to itself is exactly 0.
pub(super) fn pair_base(kernel: GpKernel, a: &[f64], b: &[f64]) -> f64 {
    match kernel {
        GpKernel::Rbf => lane_sum(a, b, |p, q| (p - q) * (p - q)),
        GpKernel::Linear => lane_sum(a, b, |p, q| p * q),
    }
}

/// Partial sums of [`pair_base`].
const LANES: usize = 8;

/// `Σ_i term(a_i, b_i)` in [`LANES`] partial sums, combined pairwise.
#[inline]
fn lane_sum(a: &[f64], b: &[f64], term: impl Fn(f64, f64) -> f64) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let split = a.len().min(b.len()) / LANES * LANES;
    let mut acc = [0.0; LANES];
    for (x, y) in a[..split].chunks_exact(LANES).zip(b[..split].chunks_exact(LANES)) {
        for t in 0..LANES {
            acc[t] += term(x[t], y[t]);
        }
    }
    let tail: f64 = a[split..].iter().zip(&b[split..]).map(|(&p, &q)| term(p, q)).sum();
    let quads = [acc[0] + acc[4], acc[1] + acc[5], acc[2] + acc[6], acc[3] + acc[7]];
    ((quads[0] + quads[2]) + (quads[1] + quads[3])) + tail
}

/// [`pair_base`] of every pair of training rows.
pub(super) struct PairwiseBase {
    kernel: GpKernel,
    values: Mat<f64>,
}

impl PairwiseBase {
    /// Computes the symmetric `n x n` table, rows in parallel.
    pub(super) fn new(kernel: GpKernel, x: &Samples) -> PairwiseBase {
        let n = x.rows();
        // Row i holds the pairs (i, j >= i); each is computed once, exactly as a test point
        // would be, so a training row given to `predict` sees the same covariances.
        let upper: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|i| (i..n).map(|j| pair_base(kernel, x.row(i), x.row(j))).collect())
            .collect();
        let values = Mat::from_fn(n, n, |i, j| {
            let (lo, hi) = if i <= j { (i, j) } else { (j, i) };
            upper[lo][hi - lo]
        });
        PairwiseBase { kernel, values }
    }

    /// The covariance matrix K of the training rows under `h`: the lower triangle column by
    /// column, then mirrored (the table is symmetric, so K is exactly symmetric either way).
    pub(super) fn kernel_matrix(&self, h: &KernelHyperparameters) -> Mat<f64> {
        debug_assert_eq!(h.kernel(), self.kernel);
        let n = self.values.nrows();
        let mut k = Mat::<f64>::zeros(n, n);
        for j in 0..n {
            let base = self.values.col(j).try_as_col_major().expect("a column-major table");
            let k_j = k.col_as_slice_mut(j);
            for (k_ij, &b) in k_j[j..].iter_mut().zip(&base.as_slice()[j..]) {
                *k_ij = h.covariance_from_base(b);
            }
        }
        // Upper triangle from the lower one, in tiles that stay in cache.
        const TILE: usize = 64;
        for jb in (0..n).step_by(TILE) {
            for ib in (0..=jb).step_by(TILE) {
                for j in jb..(jb + TILE).min(n) {
                    for i in ib..(ib + TILE).min(j) {
                        k[(i, j)] = k[(j, i)];
                    }
                }
            }
        }
        k
    }

    /// The deterministic starting point of the hyperparameter search.
    ///
    /// RBF: ℓ = the median distance between distinct training rows (the usual median
    /// heuristic), σ_f = 1. Linear: σ_f = 1 / sqrt(mean |x|²), so that the weight term has
    /// prior variance 1 on average at the training rows, like the RBF's σ_f², and σ_b = 1.
    pub(super) fn starting_hyperparameters(&self) -> KernelHyperparameters {
        let n = self.values.nrows();
        match self.kernel {
            GpKernel::Rbf => {
                let mut distances: Vec<f64> = (0..n)
                    .flat_map(|j| (0..j).map(move |i| (i, j)))
                    .map(|(i, j)| self.values[(i, j)])
                    .filter(|&d2| d2 > 0.0)
                    .collect();
                let length_scale = if distances.is_empty() {
                    1.0
                } else {
                    let mid = distances.len() / 2;
                    let (_, median, _) = distances.select_nth_unstable_by(mid, f64::total_cmp);
                    median.sqrt()
                };
                KernelHyperparameters::Rbf { length_scale, signal_std: 1.0 }
            }
            GpKernel::Linear => {
                let mean_square = (0..n).map(|i| self.values[(i, i)]).sum::<f64>() / n as f64;
                let signal_std = if mean_square > 0.0 { 1.0 / mean_square.sqrt() } else { 1.0 };
                KernelHyperparameters::Linear { signal_std, bias_std: 1.0 }
            }
        }
    }
}
