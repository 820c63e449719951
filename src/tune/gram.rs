//! Per-block pairwise quantities of one inner fold, computed once, from which every
//! candidate's kernel is a weighted sum: squared distances for the RBF kernel
//! (`K = exp(-gamma sum_b w_b^2 d_b)`), dot products for the linear one (`K = sum_b w_b^2 g_b`).
//! Both are what the SVM would compute on the weighted vectors, up to rounding. The averaged
//! kernels of [`crate::classifier::choice::Fusion::AverageKernels`] are
//! `sum_b w_b exp(-width u_b d_b) / sum_b w_b`, `u_b` the block's unit width on the fold's
//! training rows ([`crate::classifier::svm::block_gammas`]).

use crate::classifier::svm::{average_kernel, block_gammas, KernelMatrix};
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
    /// Each block's width at `width` 1 on the training rows (squared distances only).
    unit_gammas: Vec<f64>,
}

/// One candidate kernel, built from the pairs.
#[derive(Clone, Copy, Debug)]
pub enum Candidate<'a> {
    /// `exp(-gamma sum_b w2_b d_b)` (RBF) or `sum_b w2_b g_b` (linear; gamma ignored): the
    /// concatenated vector with block `b` multiplied by `sqrt(w2_b)`.
    Concatenated { gamma: f64, w2: &'a [f64] },
    /// `sum_b w_b exp(-width u_b d_b) / sum_b w_b`.
    Averaged { width: f64, w: &'a [f64] },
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
        let unit_gammas = match kind {
            KernelKind::Rbf => block_gammas(train, ranges, 1.0),
            KernelKind::Linear => Vec::new(),
        };
        FoldKernels { kind, blocks: nb, n_train: nt, n_val: nv, train: t, val: v, unit_gammas }
    }

    fn kernel_value(&self, pairs: &[f64], candidate: &Candidate, gammas: &[f64]) -> f64 {
        match *candidate {
            Candidate::Concatenated { gamma, w2 } => {
                let s: f64 = pairs.iter().zip(w2).map(|(p, w)| p * w).sum();
                match self.kind {
                    KernelKind::Rbf => (-gamma * s).exp(),
                    KernelKind::Linear => s,
                }
            }
            Candidate::Averaged { w, .. } => average_kernel(pairs, gammas, w),
        }
    }

    /// The block widths of `candidate` (empty unless averaged).
    fn gammas(&self, candidate: &Candidate) -> Vec<f64> {
        match *candidate {
            Candidate::Averaged { width, .. } => {
                assert_eq!(self.kind, KernelKind::Rbf, "averaged kernels are RBF kernels");
                self.unit_gammas.iter().map(|u| width * u).collect()
            }
            Candidate::Concatenated { .. } => Vec::new(),
        }
    }

    /// The training kernel of `candidate`.
    pub fn train_kernel(&self, candidate: &Candidate) -> KernelMatrix {
        let nb = self.blocks;
        let gammas = self.gammas(candidate);
        let values: Vec<f64> = self
            .train
            .par_chunks(self.n_train * nb)
            .flat_map_iter(|row| {
                row.chunks_exact(nb).map(|p| self.kernel_value(p, candidate, &gammas))
            })
            .collect();
        KernelMatrix::new(self.n_train, values).expect("finite kernel values")
    }

    /// The validation rows' kernel values of `candidate` against the training rows.
    pub fn val_kernel(&self, candidate: &Candidate) -> Vec<Vec<f64>> {
        let nb = self.blocks;
        let gammas = self.gammas(candidate);
        self.val
            .par_chunks(self.n_train * nb)
            .map(|row| {
                row.chunks_exact(nb).map(|p| self.kernel_value(p, candidate, &gammas)).collect()
            })
            .collect()
    }

    pub fn n_val(&self) -> usize {
        self.n_val
    }
}
