//! Support vector classification: a port of LIBSVM 3.x's C-SVC (Chang and Lin).
//!
//! The binary solver is libsvm's `Solver` (SMO with the second-order working-set selection of
//! Fan, Chen and Lin 2005, shrinking, the same `rho`), fed by an LRU cache of kernel columns
//! under a byte budget; kernels are linear or RBF, evaluated in `f64` in libsvm's order. With
//! the same data and parameters it returns libsvm's model: the same support vectors, the same
//! `rho` and the same predictions as `svm-train -s 0` / `svm-predict` (see
//! `tests/svm_libsvm.rs`).
//!
//! Multi-class problems are split one-versus-one exactly as libsvm does (pairs `i < j` in class
//! order, class `i` as +1, votes, ties to the lowest class), or one-versus-rest.
//!
//! ```
//! use clothsort::classifier::svm::{self, Kernel, SvmParams};
//! use clothsort::classifier::{Classifier, Samples};
//!
//! // Two classes on either side of x0 = 0.
//! let x = Samples::from_rows(&[[-2.0, 0.5], [-1.0, -0.5], [1.0, 0.3], [2.0, -0.2]]);
//! let y = [0, 0, 1, 1];
//! let params = SvmParams::new().c(10.0).kernel(Kernel::Linear).check()?;
//! let model = svm::fit(&params, &x, &y, 2)?;
//! assert_eq!(model.predict(&[-3.0, 0.0]), 0);
//! assert_eq!(model.predict(&[0.5, 1.0]), 1);
//! assert_eq!(model.n_support_vectors(), 2);
//! // The pair (0, 1) decides class 0 where its decision value is positive.
//! assert!(model.decision_values(&[-3.0, 0.0])[0] > 0.0);
//! # Ok::<(), clothsort::error::Error>(())
//! ```

mod blocks;
mod cache;
mod kernel;
mod model;
mod params;
mod precomputed;
mod solver;
#[cfg(test)]
mod tests;

use rayon::prelude::*;

use self::kernel::{KernelFn, SvcQ};
use crate::classifier::{check_training_set, Samples};
use crate::error::{Error, Result};

pub use self::blocks::{
    average_kernel, block_gammas, block_ranges, block_sq_distances, check_block_kernel,
    fit_block_rbf, BlockKernel, BlockRbfSvm,
};
pub use self::model::SvmModel;
pub use self::params::{CheckedSvmParams, Gamma, Kernel, Multiclass, SvmParams};
pub use self::precomputed::{fit_precomputed, KernelMatrix, PrecomputedSvm};

/// One binary C-SVC problem: positions in the class-grouped training matrix and their +1/-1.
struct BinaryProblem {
    rows: Vec<usize>,
    y: Vec<i8>,
}

/// The solution of one binary problem (libsvm `decision_function`).
struct BinarySolution {
    /// `y_i alpha_i` per position of the problem.
    coef: Vec<f64>,
    rho: f64,
    iterations: usize,
}

/// Trains an SVM on `x` (one sample per row) with labels `y` in `0..n_classes`.
///
/// Errors: [`Error::Input`] when the training set fails [`check_training_set`] or has no
/// feature. The binary problems are solved in parallel (rayon); the model is the same as a
/// sequential run's, bit for bit.
pub fn fit(
    params: &CheckedSvmParams,
    x: &Samples,
    y: &[usize],
    n_classes: usize,
) -> Result<SvmModel> {
    check_training_set(x, y, n_classes)?;
    if x.cols() == 0 {
        return Err(Error::input("SVM training samples have no feature"));
    }
    let params = params.params();
    let kernel = params.kernel.resolve(x.cols());
    let classes = ClassGroups::new(y, n_classes, params.multiclass);
    let grouped = x.select(&classes.perm);

    // libsvm gives each problem the whole budget, one after the other; problems solved at the
    // same time share it here. The cache size changes no value, only the speed.
    let at_once = rayon::current_num_threads().clamp(1, classes.problems.len());
    let cache_bytes = params.cache_bytes / at_once;
    let solutions: Vec<BinarySolution> = classes
        .problems
        .par_iter()
        .map(|problem| {
            let q =
                SvcQ::new(&grouped, problem.rows.clone(), problem.y.clone(), kernel, cache_bytes);
            train_one(q, problem, params)
        })
        .collect();
    Ok(classes.assemble(&grouped, &solutions, kernel, params.multiclass))
}

/// The training samples grouped by class and the binary problems on them.
struct ClassGroups {
    /// Training row at each grouped position.
    perm: Vec<usize>,
    /// Samples of each class.
    count: Vec<usize>,
    problems: Vec<BinaryProblem>,
}

impl ClassGroups {
    /// libsvm `svm_group_classes`: samples of one class made contiguous, in their order,
    /// classes in index order (libsvm orders them by first appearance; the test writes its
    /// files sorted by class so that both agree); then the binary problems of `multiclass`.
    fn new(y: &[usize], n_classes: usize, multiclass: Multiclass) -> ClassGroups {
        let mut count = vec![0usize; n_classes];
        for &c in y {
            count[c] += 1;
        }
        let mut start = vec![0usize; n_classes];
        for c in 1..n_classes {
            start[c] = start[c - 1] + count[c - 1];
        }
        let mut perm = vec![0usize; y.len()];
        let mut next = start.clone();
        for (i, &c) in y.iter().enumerate() {
            perm[next[c]] = i;
            next[c] += 1;
        }
        let class_of = |position: usize| start.partition_point(|&s| s <= position) - 1;
        let l = y.len();
        let problems: Vec<BinaryProblem> = match multiclass {
            Multiclass::Ovo => {
                let mut problems = Vec::with_capacity(n_classes * (n_classes - 1) / 2);
                for i in 0..n_classes {
                    for j in i + 1..n_classes {
                        let rows_i = start[i]..start[i] + count[i];
                        let rows_j = start[j]..start[j] + count[j];
                        let y = std::iter::repeat_n(1, count[i])
                            .chain(std::iter::repeat_n(-1, count[j]));
                        problems.push(BinaryProblem {
                            rows: rows_i.chain(rows_j).collect(),
                            y: y.collect(),
                        });
                    }
                }
                problems
            }
            Multiclass::Ovr => (0..n_classes)
                .map(|c| BinaryProblem {
                    rows: (0..l).collect(),
                    y: (0..l).map(|r| if class_of(r) == c { 1 } else { -1 }).collect(),
                })
                .collect(),
        };
        ClassGroups { perm, count, problems }
    }

    fn assemble(
        &self,
        grouped: &Samples,
        solutions: &[BinarySolution],
        kernel: KernelFn,
        multiclass: Multiclass,
    ) -> SvmModel {
        model::assemble(
            grouped,
            &self.perm,
            &self.count,
            &self.problems,
            solutions,
            kernel,
            multiclass,
        )
    }
}

/// libsvm `svm_train_one` with `solve_c_svc`: `min 0.5 a^T Q a - e^T a`, `y^T a = 0`,
/// `0 <= a_i <= C`, from `a = 0`; returns `y_i a_i` and `rho`.
fn train_one(mut q: SvcQ<'_>, problem: &BinaryProblem, params: &SvmParams) -> BinarySolution {
    let l = problem.rows.len();
    let mut alpha = vec![0.0; l];
    let minus_ones = vec![-1.0; l];
    let info = solver::solve(
        &mut q,
        &minus_ones,
        &problem.y,
        &mut alpha,
        params.c,
        params.c,
        params.eps,
        params.shrinking,
    );
    let coef = alpha.iter().zip(&problem.y).map(|(a, &y)| a * f64::from(y)).collect();
    BinarySolution { coef, rho: info.rho, iterations: info.iterations }
}
