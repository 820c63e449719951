//! How one fit stores ranks, sorted rows and row-indexed tables ([`Layout`]: 16-bit for
//! fewer than 2^16 rows, 32-bit otherwise), and the ranks and presorted rows of every feature
//! ([`feature_ranks`]).

use std::ops::{Add, Index, IndexMut, Mul, Sub};

use rayon::prelude::*;

use crate::classifier::Samples;

/// How one fit stores ranks, sorted rows and row-indexed tables.
pub(super) trait Layout: 'static {
    /// A row's rank among one feature's distinct values.
    type Rank: Copy + Send + Sync;
    /// A row and its rank for one feature, packed so that sorting keys sorts rows by rank.
    type Key: Copy + Ord + Default + Send + Sync;
    /// Number type of the split sweep, see [`Tally`].
    type Tally: Tally;
    /// A table indexed by a row, or by a weight (at most the number of rows), of length
    /// at least the `len` given to [`Layout::table`].
    type Table<E: Copy + Send + Sync>: Index<usize, Output = E> + IndexMut<usize> + Send + Sync;

    fn table<E: Copy + Send + Sync>(len: usize, fill: E) -> Self::Table<E>;
    fn rank(rank: usize) -> Self::Rank;
    fn rank_u32(rank: Self::Rank) -> u32;
    fn key(rank: u32, row: u32) -> Self::Key;
    fn key_rank(key: Self::Key) -> u32;
    fn key_row(key: Self::Key) -> usize;
}

/// Fewer than 2^16 rows: 16-bit ranks and rows, keys `rank << 16 | row`, half the memory
/// traffic of [`Wide`]; tables of 2^16 entries need no bounds checks; sweeps in `i64`.
pub(super) struct Narrow;

/// Any number of rows (below 2^32): 32-bit ranks and rows, keys `rank << 32 | row`, `Vec`
/// tables; sweeps in `f64`.
pub(super) struct Wide;

impl Layout for Narrow {
    type Rank = u16;
    type Key = u32;
    type Tally = i64;
    type Table<E: Copy + Send + Sync> = Table16<E>;

    fn table<E: Copy + Send + Sync>(len: usize, fill: E) -> Table16<E> {
        assert!(len <= 1 << 16, "narrow layout for {len} rows");
        match vec![fill; 1 << 16].into_boxed_slice().try_into() {
            Ok(entries) => Table16(entries),
            Err(_) => unreachable!("the vector has 2^16 entries"),
        }
    }
    fn rank(rank: usize) -> u16 {
        rank as u16
    }
    fn rank_u32(rank: u16) -> u32 {
        rank as u32
    }
    fn key(rank: u32, row: u32) -> u32 {
        rank << 16 | row
    }
    fn key_rank(key: u32) -> u32 {
        key >> 16
    }
    fn key_row(key: u32) -> usize {
        (key & 0xffff) as usize
    }
}

impl Layout for Wide {
    type Rank = u32;
    type Key = u64;
    type Tally = f64;
    type Table<E: Copy + Send + Sync> = Vec<E>;

    fn table<E: Copy + Send + Sync>(len: usize, fill: E) -> Vec<E> {
        vec![fill; len]
    }
    fn rank(rank: usize) -> u32 {
        rank as u32
    }
    fn rank_u32(rank: u32) -> u32 {
        rank
    }
    fn key(rank: u32, row: u32) -> u64 {
        (rank as u64) << 32 | row as u64
    }
    fn key_rank(key: u64) -> u32 {
        (key >> 32) as u32
    }
    fn key_row(key: u64) -> usize {
        key as u32 as usize
    }
}

/// A [`Narrow`] table: its indices, rows and weights of fewer than 2^16 rows, are below 2^16,
/// so masking them to 16 bits changes nothing and spares the bounds check.
pub(super) struct Table16<E>(Box<[E; 1 << 16]>);

impl<E> Index<usize> for Table16<E> {
    type Output = E;
    fn index(&self, i: usize) -> &E {
        debug_assert!(i < 1 << 16);
        &self.0[i & 0xffff]
    }
}

impl<E> IndexMut<usize> for Table16<E> {
    fn index_mut(&mut self, i: usize) -> &mut E {
        debug_assert!(i < 1 << 16);
        &mut self.0[i & 0xffff]
    }
}

/// The number type of a split sweep's class weights and sums of squares. They are whole
/// numbers, which an `f64` holds exactly below 2^53, so a sweep in `i64` (faster) gives the
/// same proxies as one in `f64` as long as the sums of squares stay below 2^53: with fewer
/// than 2^16 rows they stay below 2^33.
pub(super) trait Tally:
    Copy + Send + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self>
{
    const ZERO: Self;
    const TWO: Self;
    fn of(w: usize) -> Self;
    fn to_f64(self) -> f64;
}

impl Tally for i64 {
    const ZERO: Self = 0;
    const TWO: Self = 2;
    fn of(w: usize) -> Self {
        w as i64
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
}

impl Tally for f64 {
    const ZERO: Self = 0.0;
    const TWO: Self = 2.0;
    fn of(w: usize) -> Self {
        w as f64
    }
    fn to_f64(self) -> f64 {
        self
    }
}

/// Every row's rank among each feature's distinct values, row-major (`ranks[r * d + f]`),
/// and per feature, column-major, the distinct values in increasing order
/// (`rank_values[f * n + k]`, the rest of each column unused) and the rows in increasing
/// order of value as keys (`sorted_keys[f * n + k]`).
///
/// Row-major ranks keep a small node's rows, which it looks up for many features, in few
/// cache lines.
pub(super) fn feature_ranks<L: Layout>(x: &Samples) -> (Vec<L::Rank>, Vec<f64>, Vec<L::Key>) {
    let (n, d) = (x.rows(), x.cols());
    // Per feature: each row's rank, the distinct values, the sorted keys.
    type Column<K> = (Vec<u32>, Vec<f64>, Vec<K>);
    let per_feature: Vec<Column<L::Key>> = (0..d)
        .into_par_iter()
        .map(|f| {
            let mut by_value: Vec<(f64, u32)> = (0..n).map(|r| (x.row(r)[f], r as u32)).collect();
            by_value.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let mut ranks = vec![0u32; n];
            let mut values = vec![0.0; n];
            let mut keys = Vec::with_capacity(n);
            let mut rank = 0;
            for (i, &(v, r)) in by_value.iter().enumerate() {
                // `<` rather than `total_cmp` so that -0.0 and 0.0 share a rank, as they do
                // for the `<=` of a split.
                if i > 0 && by_value[i - 1].0 < v {
                    rank += 1;
                }
                ranks[r as usize] = rank as u32;
                values[rank] = v;
                keys.push(L::key(rank as u32, r));
            }
            (ranks, values, keys)
        })
        .collect();
    let mut ranks = vec![L::rank(0); n * d];
    let mut rank_values = Vec::with_capacity(n * d);
    let mut sorted_keys = Vec::with_capacity(n * d);
    for (f, (r, v, k)) in per_feature.into_iter().enumerate() {
        for (row, rank) in r.into_iter().enumerate() {
            ranks[row * d + f] = L::rank(rank as usize);
        }
        rank_values.extend(v);
        sorted_keys.extend(k);
    }
    (ranks, rank_values, sorted_keys)
}
