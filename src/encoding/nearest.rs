//! Exact nearest-atom searches, screened by one matrix product.
//!
//! Encoding a frame (and a k-means assignment step) asks, for many rows x, which atoms c_j
//! minimise the computed [`squared_distance`] `e_j = squared_distance(c_j, x)` (BoF, k-means)
//! or the k smallest keys `scale_j * e_j` (LLC). Scanning all K atoms costs 3 d flops per
//! pair in a kernel that cannot use the fastest matrix code. [`AtomTable`] instead:
//!
//! 1. computes approximate distances `d~_j = |x|^2 + |c_j|^2 - 2 x.c_j` for a block of rows
//!    at once, the dot products from one f32 matrix product (faer), the norms in f64;
//! 2. bounds how far each d~_j can be from e_j (see `ScreenBound`, in bound.rs);
//! 3. keeps the atoms that may still be among the answers and evaluates only those with the
//!    exact kernel, in increasing index order, with the same comparisons as the full scan.
//!
//! The answers are bit-identical to the full scans ([`nearest_atom`], [`k_smallest_scan`]):
//! the screen only removes atoms that provably cannot be chosen, and the choice among the
//! rest is made on the same exact values by the same procedure.

use std::sync::atomic::{AtomicBool, Ordering};

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::kmeans::{nearest_atom, squared_distance};
use bound::ScreenBound;
use kernels::{Block, Candidates, LANES};

mod bound;
mod kernels;

/// Rows per matrix product (and per parallel task): 256 rows against 512 atoms is 512 KiB of
/// dot products, which stays in cache while it is screened.
const SCREEN_ROWS: usize = 256;
/// Fewer atoms than this: the full scan is as fast (measured, see [`Screening::Auto`]).
const MIN_ATOMS: usize = 16;
/// Shorter descriptors than this: the full scan is as fast.
const MIN_DIM: usize = 8;
/// Screening is skipped for a block when `(|x| + |c|)^2` could exceed this, so that no
/// product, sum or distance (the exact kernel's included) can overflow f32 on its way.
const LARGEST_SCREENED: f64 = 1e36;

/// Benchmarks only: when set, every [`AtomTable`] scans all atoms.
static PLAIN_SCANS: AtomicBool = AtomicBool::new(false);

/// Makes every [`AtomTable`] scan all atoms (`true`) or screen where it pays (`false`, the
/// default). For before/after benchmarks only: the results are the same either way.
#[doc(hidden)]
pub fn set_plain_scans(on: bool) {
    PLAIN_SCANS.store(on, Ordering::Relaxed);
}

/// When an [`AtomTable`] screens.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Screening {
    /// Where it pays: at least [`MIN_ATOMS`] atoms of at least [`MIN_DIM`] values.
    Auto,
    /// Whenever the values allow it (tests: small codebooks exercise the screen too).
    #[cfg(test)]
    Always,
    /// Never: the full scans.
    #[cfg(test)]
    Never,
}

/// A codebook's atoms prepared for many exact nearest-atom searches.
///
/// ```
/// use clothsort::encoding::nearest::AtomTable;
/// // Atoms at 0, 1, ..., 31 on a line; rows at 2.4 and 30.6.
/// let atoms: Vec<f32> = (0..32).map(|j| j as f32).collect();
/// let table = AtomTable::new(&atoms, 1);
/// let found = table.nearest(&[2.4, 30.6]);
/// assert_eq!((found[0].0, found[1].0), (2, 31));
/// // The exact kernel's f32 squared distances, (2.4 - 2)^2 and (30.6 - 31)^2.
/// assert!(found.iter().all(|&(_, d)| (d - 0.16).abs() < 1e-5));
/// ```
pub struct AtomTable<'a> {
    atoms: &'a [f32],
    dim: usize,
    k: usize,
    /// The largest |c_j|.
    largest_norm: f64,
    /// None: scan all atoms.
    screen: Option<Screen>,
}

/// What screening needs about the atoms.
struct Screen {
    bound: ScreenBound,
    /// Per atom, its parts of the lower and upper bounds ([`ScreenBound::atom_terms`]),
    /// padded to a multiple of [`LANES`] with +inf.
    atom_low: Vec<f64>,
    atom_high: Vec<f64>,
}

impl<'a> AtomTable<'a> {
    /// The table of `atoms` (row-major, `dim` values each; `dim > 0` and finite values, as a
    /// [`Codebook`](super::Codebook) holds).
    pub fn new(atoms: &'a [f32], dim: usize) -> Self {
        Self::with_screening(atoms, dim, Screening::Auto)
    }

    pub(crate) fn with_screening(atoms: &'a [f32], dim: usize, screening: Screening) -> Self {
        assert!(dim > 0 && atoms.len() % dim == 0, "atoms of {dim} values");
        let k = atoms.len() / dim;
        let norms: Vec<f64> = atoms.chunks_exact(dim).map(norm_squared).collect();
        let largest_norm = norms.iter().copied().fold(0.0, f64::max).sqrt();
        let screened = match screening {
            Screening::Auto => k >= MIN_ATOMS && dim >= MIN_DIM,
            #[cfg(test)]
            Screening::Always => k > 0,
            #[cfg(test)]
            Screening::Never => false,
        };
        let screen = ScreenBound::new(dim).filter(|_| screened).map(|bound| {
            let padded = k.next_multiple_of(LANES);
            let mut atom_low = vec![f64::INFINITY; padded];
            let mut atom_high = vec![f64::INFINITY; padded];
            for ((low, high), &norm) in atom_low.iter_mut().zip(&mut atom_high).zip(&norms) {
                (*low, *high) = bound.atom_terms(norm);
            }
            Screen { bound, atom_low, atom_high }
        });
        AtomTable { atoms, dim, k, largest_norm, screen }
    }

    /// Number of atoms.
    pub fn k(&self) -> usize {
        self.k
    }

    /// The nearest atom to each row of `rows` (row-major, `dim` values each, finite) and its
    /// [`squared_distance`]: the first atom, in index order, with the smallest value, exactly
    /// as a scan over all atoms finds it. `(0, inf)` for every row of an empty table.
    pub fn nearest(&self, rows: &[f32]) -> Vec<(usize, f32)> {
        self.nearest_counted(rows).0
    }

    /// [`nearest`](Self::nearest), and how many distances it evaluated exactly.
    pub(crate) fn nearest_counted(&self, rows: &[f32]) -> (Vec<(usize, f32)>, usize) {
        let mut out = vec![(0, f32::INFINITY); rows.len() / self.dim];
        let evaluated = out
            .par_chunks_mut(SCREEN_ROWS)
            .zip(rows.par_chunks(SCREEN_ROWS * self.dim))
            .map(|(out, block)| self.nearest_block(block, out))
            .sum();
        (out, evaluated)
    }

    /// For each row of `rows`, the `k` atoms with the smallest keys `scales[j] *
    /// squared_distance(atom j, x)` (in f64), ascending, an equal key after the lower
    /// index: `k` values a row, exactly those of [`k_smallest_scan`]. Needs `k <= self.k()`
    /// and `scales.len() == self.k()`; the screen needs finite scales >= 0 (otherwise all
    /// atoms are scanned).
    pub fn k_smallest_keys(&self, rows: &[f32], scales: &[f64], k: usize) -> Vec<usize> {
        self.k_smallest_counted(rows, scales, k).0
    }

    /// [`k_smallest_keys`](Self::k_smallest_keys), and how many keys it evaluated exactly.
    pub(crate) fn k_smallest_counted(
        &self,
        rows: &[f32],
        scales: &[f64],
        k: usize,
    ) -> (Vec<usize>, usize) {
        assert!(k <= self.k && scales.len() == self.k, "k <= {} and one scale an atom", self.k);
        let mut out = vec![0usize; rows.len() / self.dim * k];
        if k == 0 {
            return (out, 0);
        }
        // Scales padded like the atoms; None when they do not allow the screen.
        let padded = scales.iter().all(|s| s.is_finite() && *s >= 0.0).then(|| {
            let mut padded = scales.to_vec();
            padded.resize(self.k.next_multiple_of(LANES), 1.0);
            padded
        });
        let evaluated = out
            .par_chunks_mut(SCREEN_ROWS * k)
            .zip(rows.par_chunks(SCREEN_ROWS * self.dim))
            .map(|(out, block)| self.k_smallest_block(block, scales, padded.as_deref(), k, out))
            .sum();
        (out, evaluated)
    }

    /// The dot products of a block of rows with every atom (padded like the atoms, padding
    /// 0), with the rows' squared norms; None when the block must be scanned.
    fn products(&self, block: &[f32]) -> Option<(Vec<f32>, Vec<f64>)> {
        let screen = self.screen.as_ref()?;
        if PLAIN_SCANS.load(Ordering::Relaxed) || block.is_empty() {
            return None;
        }
        let m = block.len() / self.dim;
        let row_norms: Vec<f64> = block.chunks_exact(self.dim).map(norm_squared).collect();
        let largest_row = row_norms.iter().copied().fold(0.0, f64::max).sqrt();
        if (largest_row + self.largest_norm).powi(2) > LARGEST_SCREENED {
            return None;
        }
        let stride = screen.atom_low.len();
        let mut dots = vec![0f32; m * stride];
        // dots (k x m, column-major: a row's products contiguous) = atoms (k x d) rows^T.
        let dst = MatMut::from_column_major_slice_with_stride_mut(&mut dots, self.k, m, stride);
        let atoms = MatRef::from_row_major_slice(self.atoms, self.k, self.dim);
        let rows = MatRef::from_column_major_slice(block, self.dim, m);
        matmul(dst, Accum::Replace, atoms, rows, 1.0, Par::Seq);
        Some((dots, row_norms))
    }

    fn block<'b>(&'b self, dots: &'b [f32], row_norms: &'b [f64]) -> Block<'b> {
        let screen = self.screen.as_ref().expect("products come from screened tables");
        Block {
            bound: &screen.bound,
            atom_low: &screen.atom_low,
            atom_high: &screen.atom_high,
            dots,
            row_norms,
        }
    }

    /// Fills `out` for the rows of `block`; returns the number of exact evaluations.
    fn nearest_block(&self, block: &[f32], out: &mut [(usize, f32)]) -> usize {
        let Some((dots, row_norms)) = self.products(block) else {
            for (x, out) in block.chunks_exact(self.dim).zip(out.iter_mut()) {
                *out = nearest_atom(self.atoms, self.dim, x);
            }
            return out.len() * self.k;
        };
        let mut candidates = Candidates::default();
        kernels::nearest_candidates(&self.block(&dots, &row_norms), &mut candidates);
        // The exact scan restricted to the candidates (see `candidates_hold_the_answer`).
        for (r, (x, out)) in block.chunks_exact(self.dim).zip(out.iter_mut()).enumerate() {
            let mut best = (0, f32::INFINITY);
            for &j in candidates.row(r) {
                let d = squared_distance(self.atom(j as usize), x);
                if d < best.1 {
                    best = (j as usize, d);
                }
            }
            *out = best;
        }
        candidates.atoms.len()
    }

    /// Fills `out` (k a row) for the rows of `block`; returns the number of exact
    /// evaluations. `padded`: the scales padded like the atoms, None to scan.
    fn k_smallest_block(
        &self,
        block: &[f32],
        scales: &[f64],
        padded: Option<&[f64]>,
        k: usize,
        out: &mut [usize],
    ) -> usize {
        let screened = padded.and_then(|padded| Some((padded, self.products(block)?)));
        let Some((padded, (dots, row_norms))) = screened else {
            for (x, out) in block.chunks_exact(self.dim).zip(out.chunks_exact_mut(k)) {
                out.copy_from_slice(&k_smallest_scan(self.atoms, self.dim, scales, k, x));
            }
            return out.len() / k * self.k;
        };
        let mut candidates = Candidates::default();
        let mut scratch = Default::default();
        let screen = self.block(&dots, &row_norms);
        kernels::k_smallest_candidates(&screen, padded, k, &mut scratch, &mut candidates);
        // The full scan's procedure on the candidates (see `candidates_hold_the_answer`).
        let mut chosen: Vec<(f64, usize)> = Vec::with_capacity(k + 1);
        for (r, (x, out)) in block.chunks_exact(self.dim).zip(out.chunks_exact_mut(k)).enumerate() {
            chosen.clear();
            for &j in candidates.row(r) {
                let j = j as usize;
                let key = scales[j] * squared_distance(self.atom(j), x) as f64;
                insert_smallest(&mut chosen, k, key, j);
            }
            for (out, &(_, j)) in out.iter_mut().zip(&chosen) {
                *out = j;
            }
        }
        candidates.atoms.len()
    }

    fn atom(&self, j: usize) -> &[f32] {
        &self.atoms[j * self.dim..(j + 1) * self.dim]
    }
}

/// Why the screened searches return what the full scans return.
///
/// Let e_j be the exact kernel's value for atom j and lo_j, hi_j the computed bounds of
/// [`ScreenBound`], with lo_j <= e_j <= hi_j for every j (proved there).
///
/// Nearest: the scan returns j0, the lowest index with e_j0 = min_i e_i. For every i,
/// lo_j0 <= e_j0 <= e_i <= hi_i, so lo_j0 <= min_i hi_i and j0 is a candidate; so is every
/// other index with the smallest value, and no candidate has a smaller one. The scan over
/// the candidates in increasing order, replacing the best only on a strictly smaller value,
/// therefore stops on j0 with the value e_j0.
///
/// k smallest keys: key_j = fl(scale_j e_j) and the bounds are L_j = fl(scale_j lo_j),
/// U_j = fl(scale_j hi_j); with scale_j >= 0, rounding is monotone, so L_j <= key_j <= U_j.
/// The insertion procedure returns the k smallest pairs (key_j, j) in lexicographic order,
/// listed ascending (a pair is inserted after the equal keys, which have lower indices, and
/// an equal key at the k-th place is not inserted, its index being higher). The k atoms with
/// the smallest U_j have keys <= T (the k-th smallest U), so the k-th smallest key K_k is
/// <= T, and every atom j among the k smallest pairs has L_j <= key_j <= K_k <= T: it is a
/// candidate. The k smallest pairs of the whole are then the k smallest pairs of the
/// candidates, which the same procedure, run over the candidates in increasing index order,
/// returns in the same order.
#[cfg(doc)]
#[allow(dead_code)]
fn candidates_hold_the_answer() {}

/// |v|^2 in f64 (each square exact).
fn norm_squared(v: &[f32]) -> f64 {
    v.iter().map(|&x| f64::from(x) * f64::from(x)).sum()
}

/// Inserts `(key, j)` into `chosen`, the k smallest keys so far in ascending order, an equal
/// key after the ones already there (so that, with j increasing, ties keep the lower index).
#[inline]
fn insert_smallest(chosen: &mut Vec<(f64, usize)>, k: usize, key: f64, j: usize) {
    if chosen.len() < k || key < chosen[k - 1].0 {
        let at = chosen.partition_point(|&(other, _)| other <= key);
        chosen.insert(at, (key, j));
        chosen.truncate(k);
    }
}

/// The k atoms with the smallest keys `scales[j] * squared_distance(atom j, x)` by a scan
/// over all atoms, ascending, ties to the lower index (the reference of
/// [`AtomTable::k_smallest_keys`], and LLC's procedure for one descriptor).
pub(crate) fn k_smallest_scan(
    atoms: &[f32],
    dim: usize,
    scales: &[f64],
    k: usize,
    x: &[f32],
) -> Vec<usize> {
    let mut chosen: Vec<(f64, usize)> = Vec::with_capacity(k + 1);
    for (j, (atom, &scale)) in atoms.chunks_exact(dim).zip(scales).enumerate() {
        let key = scale * squared_distance(atom, x) as f64;
        insert_smallest(&mut chosen, k, key, j);
    }
    chosen.iter().map(|&(_, j)| j).collect()
}

#[cfg(test)]
mod tests;
