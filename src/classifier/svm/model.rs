//! The trained SVM: support vectors shared by all binary machines, libsvm's `svm_model`.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::kernel::KernelFn;
use super::{BinaryProblem, BinarySolution, Kernel, Multiclass};
use crate::classifier::{Classifier, Samples};

/// A trained SVM classifier.
///
/// Like libsvm's model, it stores each support vector once, grouped by class in training
/// order, with one coefficient row per binary machine slot:
/// - one-versus-one: `n_classes - 1` rows in libsvm's `sv_coef` layout (the machine of pair
///   `(i, j)` keeps its coefficients of class `i` in row `j - 1` and those of class `j` in row
///   `i`), `rho` per pair in the order (0,1), (0,2), ..., (1,2), ...;
/// - one-versus-rest: `n_classes` rows, row `c` for the machine of class `c` against the rest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SvmModel {
    kernel: KernelFn,
    multiclass: Multiclass,
    n_classes: usize,
    n_features: usize,
    /// Support vectors, row-major, `n_support_vectors() x n_features`.
    support_vectors: Vec<f64>,
    /// Row in the training set of each support vector.
    support_indices: Vec<usize>,
    /// Support vectors of each class (libsvm `nSV`).
    support_per_class: Vec<usize>,
    /// `y_i alpha_i` of each machine slot for each support vector (libsvm `sv_coef`).
    dual_coef: Vec<Vec<f64>>,
    /// Offset of each binary machine: decision value = `sum coef K(sv, x) - rho`.
    rho: Vec<f64>,
    /// SMO iterations of each binary machine.
    iterations: Vec<usize>,
}

/// Builds the model from the solutions, as the end of libsvm's `svm_train` does: a training
/// sample is a support vector when any machine gives it a non-zero coefficient.
pub(super) fn assemble(
    grouped: &Samples,
    perm: &[usize],
    count: &[usize],
    problems: &[BinaryProblem],
    solutions: &[BinarySolution],
    kernel: KernelFn,
    multiclass: Multiclass,
) -> SvmModel {
    let n_classes = count.len();
    let l = grouped.rows();
    let mut class_of = Vec::with_capacity(l);
    for (c, &n) in count.iter().enumerate() {
        class_of.extend(std::iter::repeat_n(c, n));
    }

    let mut nonzero = vec![false; l];
    for (problem, solution) in problems.iter().zip(solutions) {
        for (&row, &coef) in problem.rows.iter().zip(&solution.coef) {
            if coef.abs() > 0.0 {
                nonzero[row] = true;
            }
        }
    }

    let mut support_per_class = vec![0usize; n_classes];
    let mut sv_position = vec![usize::MAX; l];
    let mut support_vectors = Vec::new();
    let mut support_indices = Vec::new();
    for row in (0..l).filter(|&r| nonzero[r]) {
        sv_position[row] = support_indices.len();
        support_per_class[class_of[row]] += 1;
        support_vectors.extend_from_slice(grouped.row(row));
        support_indices.push(perm[row]);
    }
    let total_sv = support_indices.len();

    let slots = match multiclass {
        Multiclass::Ovo => n_classes - 1,
        Multiclass::Ovr => n_classes,
    };
    let mut dual_coef = vec![vec![0.0; total_sv]; slots];
    let mut pair = 0;
    for (index, (problem, solution)) in problems.iter().zip(solutions).enumerate() {
        // For ovo, the machine of pair (i, j): classes i < j, enumerated like libsvm.
        let (i, j) = match multiclass {
            Multiclass::Ovo => {
                let (i, j) = pair_classes(n_classes, pair);
                pair += 1;
                (i, j)
            }
            Multiclass::Ovr => (index, index),
        };
        for (&row, &coef) in problem.rows.iter().zip(&solution.coef) {
            if !nonzero[row] {
                continue;
            }
            let slot = match multiclass {
                Multiclass::Ovo if class_of[row] == i => j - 1,
                Multiclass::Ovo => i,
                Multiclass::Ovr => index,
            };
            dual_coef[slot][sv_position[row]] = coef;
        }
    }

    SvmModel {
        kernel,
        multiclass,
        n_classes,
        n_features: grouped.cols(),
        support_vectors,
        support_indices,
        support_per_class,
        dual_coef,
        rho: solutions.iter().map(|s| s.rho).collect(),
        iterations: solutions.iter().map(|s| s.iterations).collect(),
    }
}

/// The classes `(i, j)` of the `pair`-th one-versus-one machine.
fn pair_classes(n_classes: usize, pair: usize) -> (usize, usize) {
    let mut p = 0;
    for i in 0..n_classes {
        for j in i + 1..n_classes {
            if p == pair {
                return (i, j);
            }
            p += 1;
        }
    }
    unreachable!("pair {pair} of {n_classes} classes")
}

impl SvmModel {
    /// Number of distinct support vectors (libsvm's `total_sv`).
    pub fn n_support_vectors(&self) -> usize {
        self.support_indices.len()
    }

    /// Support vectors of each class (libsvm's `nr_sv`).
    pub fn support_vectors_per_class(&self) -> &[usize] {
        &self.support_per_class
    }

    /// Row in the training set of each support vector, grouped by class (libsvm's
    /// `sv_indices`, 0-based here).
    pub fn support_indices(&self) -> &[usize] {
        &self.support_indices
    }

    /// The `index`-th support vector.
    pub fn support_vector(&self, index: usize) -> &[f64] {
        &self.support_vectors[index * self.n_features..(index + 1) * self.n_features]
    }

    /// Coefficients `y_i alpha_i`, one row per machine slot (see the type's documentation).
    pub fn dual_coef(&self) -> &[Vec<f64>] {
        &self.dual_coef
    }

    /// Offset of each binary machine (libsvm's `rho`), in [`decision_values`] order.
    ///
    /// [`decision_values`]: SvmModel::decision_values
    pub fn rho(&self) -> &[f64] {
        &self.rho
    }

    /// SMO iterations of each binary machine.
    pub fn iterations(&self) -> &[usize] {
        &self.iterations
    }

    /// The multi-class scheme.
    pub fn multiclass(&self) -> Multiclass {
        self.multiclass
    }

    /// The kernel, with gamma resolved.
    pub fn kernel(&self) -> Kernel {
        match self.kernel {
            KernelFn::Linear => Kernel::Linear,
            KernelFn::Rbf { gamma } => Kernel::rbf(gamma),
            KernelFn::Precomputed => {
                unreachable!("a precomputed-kernel model is only reached through PrecomputedSvm")
            }
        }
    }

    /// Features per sample.
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// The decision value of every binary machine for `x` (libsvm `svm_predict_values`):
    /// one-versus-one, one per pair (0,1), (0,2), ..., (1,2), ..., positive for the first
    /// class of the pair; one-versus-rest, one per class.
    ///
    /// Panics when `x` has not [`n_features`](Self::n_features) values.
    pub fn decision_values(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.n_features, "SVM sample has the wrong number of features");
        let kvalue: Vec<f64> = (0..self.n_support_vectors())
            .map(|s| self.kernel.eval(x, self.support_vector(s)))
            .collect();
        self.decision_values_from_kernel(&kvalue)
    }

    /// [`Self::decision_values`] from the kernel values `K(x, sv_s)` of every support vector,
    /// computed elsewhere (the GPU engine's `svm_kernel_values`).
    ///
    /// Panics when `kvalue` has not one value per support vector.
    pub fn decision_values_from_kernel(&self, kvalue: &[f64]) -> Vec<f64> {
        assert_eq!(kvalue.len(), self.n_support_vectors(), "one kernel value per SV");
        match self.multiclass {
            Multiclass::Ovo => {
                let k = self.n_classes;
                let mut start = vec![0usize; k];
                for c in 1..k {
                    start[c] = start[c - 1] + self.support_per_class[c - 1];
                }
                let mut values = Vec::with_capacity(k * (k - 1) / 2);
                for i in 0..k {
                    for j in i + 1..k {
                        let (si, sj) = (start[i], start[j]);
                        let (ci, cj) = (self.support_per_class[i], self.support_per_class[j]);
                        let (coef1, coef2) = (&self.dual_coef[j - 1], &self.dual_coef[i]);
                        let mut sum = 0.0;
                        for s in si..si + ci {
                            sum += coef1[s] * kvalue[s];
                        }
                        for s in sj..sj + cj {
                            sum += coef2[s] * kvalue[s];
                        }
                        values.push(sum - self.rho[values.len()]);
                    }
                }
                values
            }
            Multiclass::Ovr => self
                .dual_coef
                .iter()
                .zip(&self.rho)
                .map(|(coef, rho)| {
                    let mut sum = 0.0;
                    for (c, kv) in coef.iter().zip(kvalue) {
                        sum += c * kv;
                    }
                    sum - rho
                })
                .collect(),
        }
    }

    /// One-versus-one votes per class for `x` (a decision value > 0 votes for the pair's
    /// first class, otherwise for the second, as in libsvm). Panics for one-versus-rest.
    pub fn votes(&self, x: &[f64]) -> Vec<usize> {
        self.votes_from_values(&self.decision_values(x))
    }

    /// The votes of the one-versus-one decision values `values`.
    fn votes_from_values(&self, values: &[f64]) -> Vec<usize> {
        assert_eq!(self.multiclass, Multiclass::Ovo, "votes exist for one-versus-one only");
        let k = self.n_classes;
        let mut votes = vec![0usize; k];
        let mut p = 0;
        for i in 0..k {
            for j in i + 1..k {
                votes[if values[p] > 0.0 { i } else { j }] += 1;
                p += 1;
            }
        }
        votes
    }

    /// The predicted class of every row of `x`, in parallel.
    pub fn predict_samples(&self, x: &Samples) -> Vec<usize> {
        (0..x.rows()).into_par_iter().map(|r| self.predict(x.row(r))).collect()
    }
}

impl Classifier for SvmModel {
    fn n_classes(&self) -> usize {
        self.n_classes
    }

    /// One-versus-one: votes divided by `n_classes - 1` (so in [0, 1]; the first class with
    /// the most votes wins, as in libsvm); one-versus-rest: the decision values.
    fn scores(&self, x: &[f64]) -> Vec<f64> {
        self.scores_from_values(self.decision_values(x))
    }
}

impl SvmModel {
    /// [`Classifier::scores`] from the kernel values of every support vector.
    pub fn scores_from_kernel(&self, kvalue: &[f64]) -> Vec<f64> {
        self.scores_from_values(self.decision_values_from_kernel(kvalue))
    }

    fn scores_from_values(&self, values: Vec<f64>) -> Vec<f64> {
        match self.multiclass {
            Multiclass::Ovo => {
                let others = (self.n_classes - 1) as f64;
                self.votes_from_values(&values).into_iter().map(|v| v as f64 / others).collect()
            }
            Multiclass::Ovr => values,
        }
    }
}
