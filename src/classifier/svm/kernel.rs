//! Kernel evaluation and the Q matrix of a C-SVC problem, as in libsvm's `Kernel` and `SVC_Q`.
//!
//! Everything is computed in `f64` with the sums in feature order, as libsvm does on its
//! `double` features, so that the values agree bit for bit; only the cached Q columns are
//! rounded to `f32`, like libsvm's `Qfloat`.

use serde::{Deserialize, Serialize};

use super::cache::ColumnCache;
use crate::classifier::Samples;

/// The kernel once its parameters are known (gamma resolved against the feature count).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) enum KernelFn {
    /// `<x, z>`.
    Linear,
    /// `exp(-gamma |x - z|^2)`.
    Rbf {
        /// Width, > 0.
        gamma: f64,
    },
    /// Given as a matrix (libsvm `-t 4`): a support vector holds its row number in the
    /// training set, a sample its kernel values against every training row.
    Precomputed,
}

/// libsvm `Kernel::dot`: a plain sum in feature order (no reassociation, so no SIMD split),
/// which is what makes our kernel values identical to libsvm's.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut sum = 0.0;
    for (x, y) in a.iter().zip(b) {
        sum += x * y;
    }
    sum
}

impl KernelFn {
    /// libsvm `Kernel::k_function`, the kernel between a new sample and a support vector at
    /// prediction time. For RBF it sums the squared differences directly, as libsvm does
    /// there (training uses the `|x|^2 + |z|^2 - 2 <x, z>` form of [`SvcQ`]).
    pub(crate) fn eval(&self, x: &[f64], z: &[f64]) -> f64 {
        match *self {
            KernelFn::Linear => dot(x, z),
            KernelFn::Rbf { gamma } => {
                let mut sum = 0.0;
                for (a, b) in x.iter().zip(z) {
                    let d = a - b;
                    sum += d * d;
                }
                (-gamma * sum).exp()
            }
            // libsvm `kernel_precomputed`: the sample's value at the support vector's row.
            KernelFn::Precomputed => x[z[0] as usize],
        }
    }
}

/// The rows of one binary problem and what the kernel needs of them; the part of `SVC_Q`
/// that is not the cache (so that a column can be filled while the cache is borrowed).
struct ProblemRows<'a> {
    data: &'a Samples,
    /// Row of `data` at each position; positions are swapped by shrinking.
    rows: Vec<usize>,
    /// `<x_i, x_i>` per position, for RBF only (libsvm `x_square`).
    x_square: Vec<f64>,
    /// +1 / -1 per position.
    y: Vec<i8>,
    kernel: KernelFn,
}

impl ProblemRows<'_> {
    /// libsvm `kernel_linear` / `kernel_rbf` between positions `i` and `j`.
    fn kernel(&self, i: usize, j: usize) -> f64 {
        let (a, b) = (self.data.row(self.rows[i]), self.data.row(self.rows[j]));
        self.kernel_from_dot(i, j, dot(a, b))
    }

    /// The kernel between positions `i` and `j` from their dot product.
    fn kernel_from_dot(&self, i: usize, j: usize, dot: f64) -> f64 {
        match self.kernel {
            KernelFn::Linear => dot,
            KernelFn::Rbf { gamma } => {
                (-gamma * (self.x_square[i] + self.x_square[j] - 2.0 * dot)).exp()
            }
            KernelFn::Precomputed => unreachable!("precomputed kernels are held densely"),
        }
    }

    /// `Q[i][j] = y_i y_j K(x_i, x_j)`, rounded to `f32` (libsvm `SVC_Q::get_Q`).
    fn q(&self, i: usize, j: usize) -> f32 {
        (f64::from(self.y[i] * self.y[j]) * self.kernel(i, j)) as f32
    }

    /// `out[j - from] = q(i, j)` for `j` in `from..from + out.len()`, bit for bit: each dot
    /// product is still summed in order, but [`COLUMN_DOTS`] of them at once. One dot is a
    /// chain of dependent additions, as long as the features; several chains side by side
    /// keep the adder busy (about 4x faster on 539 features).
    fn q_column(&self, i: usize, from: usize, out: &mut [f32]) {
        let a = self.data.row(self.rows[i]);
        let mut blocks = out.chunks_exact_mut(COLUMN_DOTS);
        let mut j = from;
        for block in &mut blocks {
            let b: [&[f64]; COLUMN_DOTS] =
                std::array::from_fn(|t| &self.data.row(self.rows[j + t])[..a.len()]);
            let mut sums = [0.0f64; COLUMN_DOTS];
            for (k, &x) in a.iter().enumerate() {
                for (sum, b) in sums.iter_mut().zip(&b) {
                    *sum += x * b[k];
                }
            }
            for (t, (entry, &dot)) in block.iter_mut().zip(&sums).enumerate() {
                let k = self.kernel_from_dot(i, j + t, dot);
                *entry = (f64::from(self.y[i] * self.y[j + t]) * k) as f32;
            }
            j += COLUMN_DOTS;
        }
        for entry in blocks.into_remainder() {
            *entry = self.q(i, j);
            j += 1;
        }
    }
}

/// Dot products [`ProblemRows::q_column`] computes side by side.
const COLUMN_DOTS: usize = 8;

/// libsvm `SVC_Q`: the matrix `Q = (y_i y_j K(x_i, x_j))` of one binary C-SVC problem, handed
/// out column by column through an LRU cache, or held whole when the kernel was precomputed.
pub(crate) struct SvcQ<'a> {
    /// `Q[i][i]` in `f64` (libsvm `QD`).
    diagonal: Vec<f64>,
    storage: Storage<'a>,
}

/// Where the columns of Q come from.
enum Storage<'a> {
    /// Computed from the features on demand, kept in libsvm's cache.
    Cached { rows: ProblemRows<'a>, cache: ColumnCache },
    /// The whole `l x l` matrix, row-major, in position order (rows and columns swapped
    /// together): with a precomputed kernel a column costs nothing to compute, so there is
    /// nothing for a cache to save.
    Dense { l: usize, q: Vec<f32> },
}

impl<'a> SvcQ<'a> {
    /// The problem on `rows` of `data` with labels `y` (+1 / -1), caching up to
    /// `cache_bytes` of columns.
    pub(crate) fn new(
        data: &'a Samples,
        rows: Vec<usize>,
        y: Vec<i8>,
        kernel: KernelFn,
        cache_bytes: usize,
    ) -> SvcQ<'a> {
        assert_ne!(kernel, KernelFn::Precomputed, "a precomputed kernel has no features");
        let l = rows.len();
        let x_square = match kernel {
            KernelFn::Rbf { .. } => rows.iter().map(|&r| dot(data.row(r), data.row(r))).collect(),
            KernelFn::Linear | KernelFn::Precomputed => Vec::new(),
        };
        let rows = ProblemRows { data, rows, x_square, y, kernel };
        let diagonal = (0..l).map(|i| rows.kernel(i, i)).collect();
        SvcQ {
            diagonal,
            storage: Storage::Cached { rows, cache: ColumnCache::new(l, cache_bytes) },
        }
    }

    /// The problem whose kernel between positions `i` and `j` is `kernel(i, j)` (symmetric),
    /// labels `y`: Q rounded to `f32` exactly as [`Self::new`] rounds it, so that the same
    /// kernel values give the same solver steps.
    pub(crate) fn precomputed(y: &[i8], kernel: impl Fn(usize, usize) -> f64) -> SvcQ<'static> {
        let l = y.len();
        let mut q = vec![0f32; l * l];
        for i in 0..l {
            for j in 0..l {
                q[i * l + j] = (f64::from(y[i] * y[j]) * kernel(i, j)) as f32;
            }
        }
        let diagonal = (0..l).map(|i| kernel(i, i)).collect();
        SvcQ { diagonal, storage: Storage::Dense { l, q } }
    }

    /// The diagonal `Q[i][i]` (libsvm `get_QD`).
    pub(crate) fn diagonal(&self) -> &[f64] {
        &self.diagonal
    }

    /// Fills what is missing of column `i` up to `len` (libsvm `get_Q` without the return).
    fn fill(&mut self, i: usize, len: usize) {
        if let Storage::Cached { rows, cache } = &mut self.storage {
            let start = cache.request(i, len);
            if start < len {
                let column = cache.column_mut(i);
                rows.q_column(i, start, &mut column[start..len]);
            }
        }
    }

    /// Column `i` up to `len`, once [`Self::fill`]ed.
    fn get(&self, i: usize, len: usize) -> &[f32] {
        match &self.storage {
            Storage::Cached { cache, .. } => &cache.column(i)[..len],
            // Q is symmetric and kept so: row i is column i.
            Storage::Dense { l, q } => &q[i * l..i * l + len],
        }
    }

    /// `Q[i][0..len)` (libsvm `get_Q`).
    pub(crate) fn column(&mut self, i: usize, len: usize) -> &[f32] {
        self.fill(i, len);
        self.get(i, len)
    }

    /// `Q[i][0..len)` and the whole diagonal.
    pub(crate) fn column_and_diagonal(&mut self, i: usize, len: usize) -> (&[f32], &[f64]) {
        self.fill(i, len);
        (self.get(i, len), &self.diagonal)
    }

    /// Columns `i` and `j` up to `len` together, for one SMO step. Fetching `j` cannot evict
    /// `i` (see [`ColumnCache::new`]).
    pub(crate) fn column_pair(&mut self, i: usize, j: usize, len: usize) -> (&[f32], &[f32]) {
        self.fill(i, len);
        self.fill(j, len);
        (self.get(i, len), self.get(j, len))
    }

    /// libsvm `SVC_Q::swap_index`: positions `i` and `j` trade places everywhere.
    pub(crate) fn swap_index(&mut self, i: usize, j: usize) {
        match &mut self.storage {
            Storage::Cached { rows, cache } => {
                cache.swap_index(i, j);
                rows.rows.swap(i, j);
                if !rows.x_square.is_empty() {
                    rows.x_square.swap(i, j);
                }
                rows.y.swap(i, j);
            }
            Storage::Dense { l, q } => {
                if i != j {
                    let (lo, hi) = (i.min(j), i.max(j));
                    let (head, tail) = q.split_at_mut(hi * *l);
                    head[lo * *l..(lo + 1) * *l].swap_with_slice(&mut tail[..*l]);
                    for row in q.chunks_exact_mut(*l) {
                        row.swap(i, j);
                    }
                }
            }
        }
        self.diagonal.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rbf_forms_agree_and_q_is_symmetric() {
        let data = Samples::from_rows(&[[0.1, 0.5, 0.0], [0.9, 0.2, 0.3], [0.4, 0.4, 0.8]]);
        let kernel = KernelFn::Rbf { gamma: 0.7 };
        let mut q = SvcQ::new(&data, vec![0, 1, 2], vec![1, -1, 1], kernel, 1 << 20);
        let c0 = q.column(0, 3).to_vec();
        let c1 = q.column(1, 3).to_vec();
        assert_eq!(c0[1], c1[0]);
        let direct = kernel.eval(data.row(0), data.row(1));
        assert!((f64::from(c0[1]) + direct).abs() < 1e-7, "y_0 y_1 = -1");
        assert_eq!(q.diagonal(), &[1.0, 1.0, 1.0]);
    }

    #[test]
    fn columns_are_bit_for_bit_the_single_entries() {
        // 21 positions: two blocks of eight dots and a remainder, from any start.
        let rows: Vec<Vec<f64>> = (0..21)
            .map(|r| (0..37).map(|k| ((r * 37 + k) as f64 * 0.7548).sin() / 3.0).collect())
            .collect();
        let data = Samples::from_rows(&rows);
        for kernel in [KernelFn::Linear, KernelFn::Rbf { gamma: 0.37 }] {
            let y = (0..21).map(|r| if r % 3 == 0 { -1 } else { 1 }).collect();
            let q = SvcQ::new(&data, (0..21).rev().collect(), y, kernel, 1 << 20);
            let Storage::Cached { rows, .. } = &q.storage else { unreachable!() };
            for i in [0, 5, 20] {
                for from in [0, 3, 13, 21] {
                    let mut out = vec![0f32; 21 - from];
                    rows.q_column(i, from, &mut out);
                    for (t, &v) in out.iter().enumerate() {
                        assert_eq!(v.to_bits(), rows.q(i, from + t).to_bits(), "{i} {from} {t}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_dense_q_swaps_like_a_cached_one() {
        let data = Samples::from_rows(&[[1.0, 2.0], [3.0, -1.0], [0.5, 0.5], [-1.0, 0.25]]);
        let y = vec![1, 1, -1, -1];
        let mut cached = SvcQ::new(&data, vec![0, 1, 2, 3], y.clone(), KernelFn::Linear, 1 << 20);
        let mut dense = SvcQ::precomputed(&y, |i, j| dot(data.row(i), data.row(j)));
        for (i, j) in [(0, 3), (1, 2), (2, 2), (3, 1)] {
            cached.swap_index(i, j);
            dense.swap_index(i, j);
            for c in 0..4 {
                assert_eq!(cached.column(c, 4), dense.column(c, 4), "after swap ({i}, {j})");
            }
            assert_eq!(cached.diagonal(), dense.diagonal());
        }
    }

    #[test]
    fn swap_index_keeps_the_matrix() {
        let data = Samples::from_rows(&[[1.0, 2.0], [3.0, -1.0], [0.5, 0.5]]);
        let mut q = SvcQ::new(&data, vec![0, 1, 2], vec![1, 1, -1], KernelFn::Linear, 1 << 20);
        let before: Vec<Vec<f32>> = (0..3).map(|i| q.column(i, 3).to_vec()).collect();
        q.swap_index(0, 2);
        let after: Vec<Vec<f32>> = (0..3).map(|i| q.column(i, 3).to_vec()).collect();
        let perm = [2, 1, 0];
        for i in 0..3 {
            for j in 0..3 {
                assert_eq!(after[i][j], before[perm[i]][perm[j]]);
            }
        }
        assert_eq!(q.diagonal(), &[0.5, 10.0, 5.0]);
    }
}
