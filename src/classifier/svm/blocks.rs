//! An SVM on the weighted average of one RBF kernel per feature block:
//! `K(x, z) = sum_b w_b exp(-gamma_b |x_b - z_b|^2) / sum_b w_b`, each block's width
//! `gamma_b = width / m_b` set by `m_b`, the mean squared distance between the training rows
//! in that block (`2 sum_{d in b} var_d`, over all ordered pairs).
//!
//! Why (measured 2026-12-22, `docs/robustness.md`): one RBF on the concatenated vector weighs
//! a block by its share of the squared distance, so the 232 noise-sensitive LBP columns
//! outvote the 9 SI columns and a block that fails on a new sensor drags the fused vector
//! down with it (cross-condition accuracy 41%). With one kernel per block, each block holds
//! a fixed share of the similarity whatever its dimension and spread, and the widths follow
//! the data instead of the paper's `10 / D`, so a sensor with other noise or a lens with
//! other pixels does not change what "near" means (cross-condition 52%, same-condition
//! +2.6 points). A sum of kernels is a kernel, so the SVM is the usual C-SVC on a
//! precomputed matrix ([`super::fit_precomputed`]).
//!
//! ```
//! use clothsort::classifier::svm::{fit_block_rbf, BlockKernel, SvmParams};
//! use clothsort::classifier::{Classifier, Samples};
//!
//! // Two blocks: column 0 separates the classes, columns 1-2 are noise.
//! let x = Samples::from_rows(&[[0.0, 0.3, 0.9], [0.1, 0.8, 0.1], [0.9, 0.2, 0.7], [1.0, 0.6, 0.4]]);
//! let kernel = BlockKernel { lengths: vec![1, 2], weights: vec![2.0, 1.0], width: 1.0 };
//! let model = fit_block_rbf(&SvmParams::new().c(10.0).check()?, &kernel, &x, &[0, 0, 1, 1], 2)?;
//! assert_eq!(model.predict(&[0.05, 0.5, 0.5]), 0);
//! assert_eq!(model.predict(&[0.95, 0.5, 0.5]), 1);
//! // Widths: 1 / (2 * population variance) per block.
//! let g = model.gammas();
//! assert!((g[0] - 1.0 / (2.0 * 0.205)).abs() < 1e-12);
//! # Ok::<(), clothsort::error::Error>(())
//! ```

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

use super::{fit_precomputed, CheckedSvmParams, KernelMatrix, SvmModel};
use crate::classifier::{Classifier, Samples};
use crate::error::{Error, Result};

/// The blocks of the averaged kernel and how they count.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlockKernel {
    /// Columns of each block, in column order.
    pub lengths: Vec<usize>,
    /// Weight of each block in the average, >= 0, not all 0.
    pub weights: Vec<f64>,
    /// `gamma_b = width / m_b` (1: a block's kernel is `exp(-1)` at its mean squared
    /// distance).
    pub width: f64,
}

impl BlockKernel {
    /// Column ranges of the blocks.
    pub fn ranges(&self) -> Vec<Range<usize>> {
        block_ranges(&self.lengths)
    }

    fn check(&self, cols: usize) -> Result<()> {
        if self.lengths.iter().sum::<usize>() != cols || self.lengths.len() != self.weights.len() {
            return Err(Error::input(format!(
                "block kernel: blocks of {:?} columns (weights {:?}) for {cols}-column samples",
                self.lengths, self.weights
            )));
        }
        check_block_kernel(Some(&self.weights), self.width)
    }
}

/// Checks the settings of a [`BlockKernel`] before any data: weights finite, >= 0 and not
/// all 0; width finite and > 0.
pub fn check_block_kernel(weights: Option<&[f64]>, width: f64) -> Result<()> {
    if let Some(w) = weights {
        if w.iter().any(|w| !(w.is_finite() && *w >= 0.0)) || !w.iter().any(|w| *w > 0.0) {
            return Err(Error::parameter(format!(
                "block kernel weights {w:?} must be finite, >= 0 and not all 0"
            )));
        }
    }
    if !(width.is_finite() && width > 0.0) {
        return Err(Error::parameter(format!("block kernel width {width} must be finite and > 0")));
    }
    Ok(())
}

/// `0..l0, l0..l0+l1, ...`.
pub fn block_ranges(lengths: &[usize]) -> Vec<Range<usize>> {
    let mut start = 0;
    lengths
        .iter()
        .map(|&l| {
            start += l;
            start - l..start
        })
        .collect()
}

/// `width / m_b` per block, `m_b = 2 sum_{d in b} var_d` the mean squared distance between
/// the rows of `x` over all ordered pairs (population variance); 0 for a constant block
/// (its kernel is then 1 everywhere and adds a constant).
pub fn block_gammas(x: &Samples, ranges: &[Range<usize>], width: f64) -> Vec<f64> {
    let n = x.rows().max(1) as f64;
    let mut mean = vec![0.0; x.cols()];
    for r in 0..x.rows() {
        for (m, v) in mean.iter_mut().zip(x.row(r)) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = vec![0.0; x.cols()];
    for r in 0..x.rows() {
        for ((s, v), m) in var.iter_mut().zip(x.row(r)).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    ranges
        .iter()
        .map(|range| {
            let m_b = 2.0 * var[range.clone()].iter().sum::<f64>() / n;
            if m_b > 0.0 {
                width / m_b
            } else {
                0.0
            }
        })
        .collect()
}

/// `|a_b - z_b|^2` of every block, summed in column order.
pub fn block_sq_distances(a: &[f64], z: &[f64], ranges: &[Range<usize>], out: &mut [f64]) {
    for (o, r) in out.iter_mut().zip(ranges) {
        let mut sum = 0.0;
        for (x, y) in a[r.clone()].iter().zip(&z[r.clone()]) {
            sum += (x - y) * (x - y);
        }
        *o = sum;
    }
}

/// `sum_b w_b exp(-gamma_b d_b) / sum_b w_b` for the per-block squared distances `d`.
pub fn average_kernel(d: &[f64], gammas: &[f64], weights: &[f64]) -> f64 {
    let mut sum = 0.0;
    let mut total = 0.0;
    for ((d, g), w) in d.iter().zip(gammas).zip(weights) {
        if *w > 0.0 {
            sum += w * (-g * d).exp();
            total += w;
        }
    }
    sum / total
}

/// A C-SVC on the block-averaged RBF kernel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlockRbfSvm {
    /// The machines, trained on the precomputed kernel (their support vectors are training
    /// row numbers).
    svm: SvmModel,
    kernel: BlockKernel,
    gammas: Vec<f64>,
    n_features: usize,
    /// The support vectors' features, row-major, in the machines' support-vector order.
    support_vectors: Vec<f64>,
}

/// Trains the C-SVC of `params` (its kernel is ignored) on the block-averaged kernel of `x`.
pub fn fit_block_rbf(
    params: &CheckedSvmParams,
    kernel: &BlockKernel,
    x: &Samples,
    y: &[usize],
    n_classes: usize,
) -> Result<BlockRbfSvm> {
    kernel.check(x.cols())?;
    let ranges = kernel.ranges();
    let gammas = block_gammas(x, &ranges, kernel.width);
    let n = x.rows();
    let nb = ranges.len();
    let lower: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut d = vec![0.0; nb];
            (0..=i)
                .map(|j| {
                    block_sq_distances(x.row(i), x.row(j), &ranges, &mut d);
                    average_kernel(&d, &gammas, &kernel.weights)
                })
                .collect()
        })
        .collect();
    let mut values = vec![0.0; n * n];
    for (i, row) in lower.iter().enumerate() {
        for (j, &k) in row.iter().enumerate() {
            values[i * n + j] = k;
            values[j * n + i] = k;
        }
    }
    let model = fit_precomputed(params, &KernelMatrix::new(n, values)?, y, n_classes)?;
    let support_vectors = model.support_indices().iter().flat_map(|&r| x.row(r).to_vec()).collect();
    Ok(BlockRbfSvm {
        svm: model.into_model(),
        kernel: kernel.clone(),
        gammas,
        n_features: x.cols(),
        support_vectors,
    })
}

impl BlockRbfSvm {
    /// `gamma_b` of every block, as fitted.
    pub fn gammas(&self) -> &[f64] {
        &self.gammas
    }

    pub fn kernel(&self) -> &BlockKernel {
        &self.kernel
    }

    pub fn n_features(&self) -> usize {
        self.n_features
    }

    pub fn n_support_vectors(&self) -> usize {
        self.svm.n_support_vectors()
    }

    /// The `s`-th support vector's features.
    pub fn support_vector(&self, s: usize) -> &[f64] {
        &self.support_vectors[s * self.n_features..(s + 1) * self.n_features]
    }

    /// The kernel value of `x` against every support vector.
    pub fn kernel_values(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.n_features, "SVM sample has the wrong number of features");
        let ranges = self.kernel.ranges();
        let mut d = vec![0.0; ranges.len()];
        (0..self.n_support_vectors())
            .map(|s| {
                block_sq_distances(x, self.support_vector(s), &ranges, &mut d);
                average_kernel(&d, &self.gammas, &self.kernel.weights)
            })
            .collect()
    }

    /// Scores from each block's RBF values `per_block[b][s] = exp(-gamma_b |x_b - sv_s,b|^2)`
    /// (e.g. the GPU engine's `svm_kernel_values`, one upload per block).
    pub fn scores_from_block_kernels(&self, per_block: &[Vec<f64>]) -> Vec<f64> {
        let total: f64 = self.kernel.weights.iter().filter(|w| **w > 0.0).sum();
        let kvalue: Vec<f64> = (0..self.n_support_vectors())
            .map(|s| {
                let mut sum = 0.0;
                for (w, k) in self.kernel.weights.iter().zip(per_block) {
                    if *w > 0.0 {
                        sum += w * k[s];
                    }
                }
                sum / total
            })
            .collect();
        self.svm.scores_from_kernel(&kvalue)
    }

    /// The decision values of the binary machines ([`SvmModel::decision_values`]).
    pub fn decision_values(&self, x: &[f64]) -> Vec<f64> {
        self.svm.decision_values_from_kernel(&self.kernel_values(x))
    }
}

impl Classifier for BlockRbfSvm {
    fn n_classes(&self) -> usize {
        self.svm.n_classes()
    }

    fn scores(&self, x: &[f64]) -> Vec<f64> {
        self.svm.scores_from_kernel(&self.kernel_values(x))
    }
}
