//! C-SVC on a precomputed kernel matrix (libsvm `-t 4`): the kernel between training rows is
//! given, not computed from features. Model selection evaluates many kernels that are cheap
//! combinations of matrices computed once (see [`crate::tune`]); the solver then runs on the
//! whole Q matrix held densely, without the column cache.
//!
//! ```
//! use clothsort::classifier::svm::{fit_precomputed, KernelMatrix, SvmParams};
//! // The linear kernel of 1-d samples -2, -1, 1, 2.
//! let x = [-2.0, -1.0, 1.0, 2.0];
//! let k = KernelMatrix::from_fn(4, |i, j| x[i] * x[j]);
//! let model = fit_precomputed(&SvmParams::new().c(10.0).check()?, &k, &[0, 0, 1, 1], 2)?;
//! // A new sample at 3: its kernel values against the training rows.
//! assert_eq!(model.predict(&x.map(|t| 3.0 * t)), 1);
//! assert_eq!(model.predict(&x.map(|t| -0.5 * t)), 0);
//! # Ok::<(), clothsort::error::Error>(())
//! ```

use rayon::prelude::*;

use super::kernel::{KernelFn, SvcQ};
use super::{train_one, BinarySolution, CheckedSvmParams, ClassGroups, SvmModel};
use crate::classifier::{argmax, check_training_set, Classifier, Samples};
use crate::error::{Error, Result};

/// A symmetric `n x n` kernel matrix, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelMatrix {
    n: usize,
    values: Vec<f64>,
}

impl KernelMatrix {
    /// `values[i * n + j] = K(x_i, x_j)`. Errors when the length is not `n * n` or a value is
    /// not finite.
    pub fn new(n: usize, values: Vec<f64>) -> Result<KernelMatrix> {
        if values.len() != n * n {
            return Err(Error::input(format!(
                "a {n} x {n} kernel matrix needs {} values, given {}",
                n * n,
                values.len()
            )));
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(Error::input("a kernel value is NaN or infinite"));
        }
        Ok(KernelMatrix { n, values })
    }

    /// The matrix of `k(i, j)`; panics on a non-finite value.
    pub fn from_fn(n: usize, k: impl Fn(usize, usize) -> f64) -> KernelMatrix {
        let values = (0..n * n).map(|p| k(p / n, p % n)).collect();
        KernelMatrix::new(n, values).expect("finite kernel values")
    }

    /// Rows (= columns).
    pub fn n(&self) -> usize {
        self.n
    }

    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.values[i * self.n + j]
    }
}

/// An SVM trained on a precomputed kernel: it classifies a sample from the sample's kernel
/// values against every training row.
#[derive(Clone, Debug, PartialEq)]
pub struct PrecomputedSvm {
    /// Its support vectors hold their training row number (libsvm's serial number).
    model: SvmModel,
    n_train: usize,
}

/// Trains a C-SVC on the kernel matrix `k` of the training rows, labels `y` in
/// `0..n_classes`: C, the multi-class scheme, `eps` and shrinking come from `params`, its
/// kernel is ignored. With the kernel values the features would give (libsvm's order and
/// rounding), the model is the one [`super::fit`] trains, bit for bit.
pub fn fit_precomputed(
    params: &CheckedSvmParams,
    k: &KernelMatrix,
    y: &[usize],
    n_classes: usize,
) -> Result<PrecomputedSvm> {
    let n = k.n();
    let serials = Samples::new(n, 1, (0..n).map(|i| i as f64).collect());
    check_training_set(&serials, y, n_classes)?;
    let params = params.params();
    let classes = ClassGroups::new(y, n_classes, params.multiclass);
    let grouped = serials.select(&classes.perm);
    let perm = &classes.perm;
    let solutions: Vec<BinarySolution> = classes
        .problems
        .par_iter()
        .map(|problem| {
            let rows: Vec<usize> = problem.rows.iter().map(|&p| perm[p]).collect();
            let q = SvcQ::precomputed(&problem.y, |i, j| k.get(rows[i], rows[j]));
            train_one(q, problem, params)
        })
        .collect();
    let model = classes.assemble(&grouped, &solutions, KernelFn::Precomputed, params.multiclass);
    Ok(PrecomputedSvm { model, n_train: n })
}

impl PrecomputedSvm {
    /// The decision value of every binary machine (as [`SvmModel::decision_values`]) for a
    /// sample whose kernel value against training row `j` is `kernel_row[j]`.
    ///
    /// Panics when `kernel_row` has not one value per training row.
    pub fn decision_values(&self, kernel_row: &[f64]) -> Vec<f64> {
        assert_eq!(kernel_row.len(), self.n_train, "one kernel value per training row");
        let kvalue: Vec<f64> =
            self.model.support_indices().iter().map(|&row| kernel_row[row]).collect();
        self.model.decision_values_from_kernel(&kvalue)
    }

    /// The class scores ([`Classifier::scores`] of the feature model).
    pub fn scores(&self, kernel_row: &[f64]) -> Vec<f64> {
        assert_eq!(kernel_row.len(), self.n_train, "one kernel value per training row");
        let kvalue: Vec<f64> =
            self.model.support_indices().iter().map(|&row| kernel_row[row]).collect();
        self.model.scores_from_kernel(&kvalue)
    }

    /// The predicted class (the first of the best scores, as libsvm).
    pub fn predict(&self, kernel_row: &[f64]) -> usize {
        argmax(&self.scores(kernel_row))
    }

    /// Training rows of the support vectors, grouped by class.
    pub fn support_indices(&self) -> &[usize] {
        self.model.support_indices()
    }

    /// `y_i alpha_i` per machine slot ([`SvmModel::dual_coef`]).
    pub fn dual_coef(&self) -> &[Vec<f64>] {
        self.model.dual_coef()
    }

    /// Offsets ([`SvmModel::rho`]).
    pub fn rho(&self) -> &[f64] {
        self.model.rho()
    }

    pub fn n_classes(&self) -> usize {
        self.model.n_classes()
    }

    /// The machines, whose support vectors are training row numbers.
    pub(super) fn into_model(self) -> SvmModel {
        self.model
    }
}
