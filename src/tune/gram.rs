//! Per-block pairwise quantities of one inner fold, computed once, from which every
//! candidate's kernel is a weighted sum: squared distances for the RBF kernel
//! (`K = exp(-gamma sum_b w_b^2 d_b)`), dot products for the linear one (`K = sum_b w_b^2 g_b`).
//! Both are what the SVM would compute on the weighted vectors, up to rounding.

use crate::classifier::svm::KernelMatrix;
use crate::classifier::Samples;
use rayon::prelude::*;
use std::ops::Range;

/// Which pairwise quantity a kernel needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelKind {
    /// Squared distances, for `exp(-gamma |x - z|^2)`.
    Rbf,
    /// Dot products, for `<x, z>`.
    Linear,
}

/// The per-block pairs of one inner fold: training x training and validation x training.
pub struct FoldKernels {
    pub kind: KernelKind,
    blocks: usize,
    n_train: usize,
    n_val: usize,
    /// `[(i * n_train + j) * blocks + b]`.
    train: Vec<f64>,
    /// `[(v * n_train + j) * blocks + b]`.
    val: Vec<f64>,
}

/// `sum a_k b_k` (dot) or `sum (a_k - b_k)^2`, in four independent lanes (vectorisable; the
/// order differs from libsvm's, which only matters in the last bits of a tuning score).
fn pair_value(kind: KernelKind, a: &[f64], b: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for t in 0..4 {
            lanes[t] += match kind {
                KernelKind::Linear => x[t] * y[t],
                KernelKind::Rbf => (x[t] - y[t]) * (x[t] - y[t]),
            };
        }
    }
    let mut sum = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
    for (x, y) in ra.iter().zip(rb) {
        sum += match kind {
            KernelKind::Linear => x * y,
            KernelKind::Rbf => (x - y) * (x - y),
        };
    }
    sum
}

impl FoldKernels {
    /// The pairs of the scaled (unweighted) `train` and `val` rows, blocks at `ranges`.
    pub fn new(kind: KernelKind, train: &Samples, val: &Samples, ranges: &[Range<usize>]) -> Self {
        let (nt, nv, nb) = (train.rows(), val.rows(), ranges.len());
        let per_row = |a: &[f64], upto: usize| -> Vec<f64> {
            let mut out = Vec::with_capacity(upto * nb);
            for j in 0..upto {
                let b = train.row(j);
                out.extend(ranges.iter().map(|r| pair_value(kind, &a[r.clone()], &b[r.clone()])));
            }
            out
        };
        // The lower triangle of the symmetric training part, mirrored.
        let lower: Vec<Vec<f64>> =
            (0..nt).into_par_iter().map(|i| per_row(train.row(i), i + 1)).collect();
        let mut t = vec![0.0; nt * nt * nb];
        for (i, row) in lower.iter().enumerate() {
            for j in 0..=i {
                let values = &row[j * nb..(j + 1) * nb];
                t[(i * nt + j) * nb..(i * nt + j + 1) * nb].copy_from_slice(values);
                t[(j * nt + i) * nb..(j * nt + i + 1) * nb].copy_from_slice(values);
            }
        }
        let v: Vec<f64> =
            (0..nv).into_par_iter().flat_map_iter(|i| per_row(val.row(i), nt)).collect();
        FoldKernels { kind, blocks: nb, n_train: nt, n_val: nv, train: t, val: v }
    }

    fn kernel_value(&self, pairs: &[f64], gamma: f64, w2: &[f64]) -> f64 {
        let s: f64 = pairs.iter().zip(w2).map(|(p, w)| p * w).sum();
        match self.kind {
            KernelKind::Rbf => (-gamma * s).exp(),
            KernelKind::Linear => s,
        }
    }

    /// The training kernel for squared weights `w2` (gamma ignored for the linear kernel).
    pub fn train_kernel(&self, gamma: f64, w2: &[f64]) -> KernelMatrix {
        let nb = self.blocks;
        let values: Vec<f64> = self
            .train
            .par_chunks(self.n_train * nb)
            .flat_map_iter(|row| row.chunks_exact(nb).map(|p| self.kernel_value(p, gamma, w2)))
            .collect();
        KernelMatrix::new(self.n_train, values).expect("finite kernel values")
    }

    /// The validation rows' kernel values against the training rows, one row each.
    pub fn val_kernel(&self, gamma: f64, w2: &[f64]) -> Vec<Vec<f64>> {
        let nb = self.blocks;
        self.val
            .par_chunks(self.n_train * nb)
            .map(|row| row.chunks_exact(nb).map(|p| self.kernel_value(p, gamma, w2)).collect())
            .collect()
    }

    pub fn n_val(&self) -> usize {
        self.n_val
    }
}
