//! k-means++ seeding, pruned by the triangle inequality without changing its result.

use kernels_ref::rng::SplitMix64;
use rayon::prelude::*;

use super::distance::{block_distances, pair_distances, squared_distance, GROUP, PAIRS};
use super::rounding::RoundingBound;
use super::row_layout::RowLayout;
use super::screen::Projection;
#[cfg(doc)]
use super::{fit_codebook, nearest_atom};
use super::{CheckedKMeansParams, CHUNK_ROWS};
use crate::error::{Error, Result};

/// The seeds alone (see [`seed`]).
#[cfg(test)]
pub(super) fn seed_centres(
    params: &CheckedKMeansParams,
    data: &[f32],
    dim: usize,
) -> Result<Vec<f32>> {
    Ok(seed(params, data, dim)?.centres)
}

/// A k-means++ seeding and what it found on the way: each row's nearest centre (the lowest
/// index among the nearest, as [`nearest_atom`] finds it) and squared distance, and the sum of
/// those per chunk in row order; exactly what a plain assignment to the seeds would give.
pub(super) struct Seeded {
    pub(super) centres: Vec<f32>,
    pub(super) labels: Vec<usize>,
    pub(super) distances: Vec<f32>,
    pub(super) chunk_sums: Vec<f64>,
}

/// k-means++ seeding: the first centre uniform, each next one drawn with probability
/// proportional to the squared distance to the nearest centre so far (D² sampling); with
/// `local_trials > 1`, that many candidates are drawn and the one giving the lowest total
/// potential is kept (scikit-learn's greedy k-means++).
///
/// Accelerated without changing a bit of the result:
/// - Each row remembers its nearest centre so far. A candidate farther from a centre than
///   twice (an upper bound of) a row's distance to that centre cannot come as near to the
///   row (triangle inequality, with a margin for rounding: [`RoundingBound`]), so that row's
///   distance to the candidate is not computed. The rows are kept grouped by nearest centre,
///   by decreasing reach ([`RowLayout`], made again as the centres double), so that the rows
///   that need a distance are a prefix of each group; all candidates of a step go through a
///   group together.
/// - The potential of a chunk of rows is the f64 sum of its closest distances in row order.
///   When every partial sum is exactly representable (all values multiples of some 2^e, the
///   total below 2^(e+53)), that sum is exact, and a candidate's new sum is the old one minus
///   the exact decrease of the rows it takes; otherwise the chunk is summed again in order.
/// - For long descriptors (FINDDD), the rows' projections onto a few principal axes give a
///   cheap lower bound on each distance ([`Projection`]); only the rows it does not rule out
///   get a full distance.
/// - The seeding ends knowing every row's nearest seed and distance, which are exactly what
///   the first assignment step would give, so [`fit_codebook`] starts from them.
///
/// Returns the seeds with what the seeding found about the rows ([`Seeded`]).
pub(super) fn seed(params: &CheckedKMeansParams, data: &[f32], dim: usize) -> Result<Seeded> {
    let n = data.len() / dim;
    let bound = RoundingBound::new(dim);
    // A centre farther than this from a row's owner is farther from the row than the owner.
    let reach = |closest: f32| 2.0 * bound.upper(closest);
    let mut rng = SplitMix64::new(params.seed());
    let first = rng.below(n);
    let first_centre = &data[first * dim..(first + 1) * dim];
    let mut centres = first_centre.to_vec();
    let mut seeding = Seeding {
        data,
        dim,
        bound,
        closest: data.par_chunks(dim).map(|row| squared_distance(row, first_centre)).collect(),
        owner: vec![0; n],
        projection: if params.k() > 1 { Projection::new(data, dim) } else { None },
        layout: RowLayout::default(),
        next_layout: 1,
        chunk_potentials: Vec::new(),
        chunk_exponents: Vec::new(),
    };
    for chunk in seeding.closest.chunks(CHUNK_ROWS) {
        seeding.chunk_potentials.push(chunk.iter().fold(0f64, |sum, &c| sum + c as f64));
        seeding.chunk_exponents.push(chunk.iter().map(|&c| ulp_exponent(c)).min().unwrap_or(0));
    }
    for step in 1..params.k() {
        let potential: f64 = seeding.chunk_potentials.iter().sum();
        if potential <= 0.0 {
            return Err(Error::input(format!(
                "k-means: only {} distinct descriptors for {} atoms",
                centres.len() / dim,
                params.k()
            )));
        }
        let candidates: Vec<usize> = (0..params.local_trials())
            .map(|_| {
                let target = rng.next_f64() * potential;
                sample_by_potential(&seeding.closest, &seeding.chunk_potentials, target)
            })
            .collect();
        if step >= seeding.next_layout {
            let mut layout = std::mem::take(&mut seeding.layout);
            layout.rebuild(&seeding, reach);
            seeding.layout = layout;
            // Made again each time the centres double: staler groups prune a little less.
            seeding.next_layout = 2 * step;
        }
        let nearer = seeding.nearer(&centres, &candidates);
        let trials: Vec<Trial> =
            nearer.into_par_iter().map(|nearer| seeding.trial(nearer)).collect();
        // The candidate whose addition leaves the smallest potential (ties to the earliest).
        let mut best = (0, f64::INFINITY);
        for (t, trial) in trials.iter().enumerate() {
            if trial.potential < best.1 {
                best = (t, trial.potential);
            }
        }
        let trial = trials.into_iter().nth(best.0).expect("one trial per candidate");
        seeding.take(trial, step);
        let centre = candidates[best.0];
        centres.extend_from_slice(&data[centre * dim..(centre + 1) * dim]);
    }
    Ok(Seeded {
        centres,
        labels: seeding.owner,
        distances: seeding.closest,
        chunk_sums: seeding.chunk_potentials,
    })
}

/// The state of the seeding between two centres.
pub(super) struct Seeding<'a> {
    pub(super) data: &'a [f32],
    pub(super) dim: usize,
    pub(super) bound: RoundingBound,
    /// Per row: squared distance to the nearest centre so far, and that centre.
    pub(super) closest: Vec<f32>,
    pub(super) owner: Vec<usize>,
    /// For long descriptors, their projections, whose distances are compared first.
    pub(super) projection: Option<Projection>,
    /// The rows grouped by their nearest centre when it was made, and the step at which it is
    /// made again.
    layout: RowLayout,
    next_layout: usize,
    /// Per chunk of rows: the sum of `closest` in row order, and an exponent e such that every
    /// `closest` of the chunk is a multiple of 2^e.
    chunk_potentials: Vec<f64>,
    chunk_exponents: Vec<i32>,
}

/// What adding one candidate centre would do.
struct Trial {
    /// Sum of the chunk potentials with the candidate added, in chunk order.
    potential: f64,
    /// The rows the candidate is nearer to, with their distance.
    nearer: Vec<(usize, f32)>,
    /// The chunks those rows are in, with their new potential and exponent.
    chunks: Vec<(usize, f64, i32)>,
}

impl Seeding<'_> {
    fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// The rows each candidate is nearer to than their closest centre so far (in no particular
    /// order), with their distance (the plain `squared_distance(row, candidate)`). Each
    /// block is read once for all candidates, so its values stay in cache.
    fn nearer(&self, centres: &[f32], candidates: &[usize]) -> Vec<Vec<(usize, f32)>> {
        let (dim, layout) = (self.dim, &self.layout);
        let xs: Vec<&[f32]> = candidates.iter().map(|&c| self.row(c)).collect();
        // What the layout holds: the rows' projections, or the rows.
        let (width, ys): (usize, Vec<&[f32]>) = match &self.projection {
            Some(projection) => {
                (projection.m, candidates.iter().map(|&c| projection.row(c)).collect())
            }
            None => (dim, xs.clone()),
        };
        let empty = || vec![Vec::new(); xs.len()];
        let groups = layout.owners.par_iter().zip(layout.starts.par_windows(2));
        groups
            .fold(empty, |mut nearer, (&owner, range)| {
                let centre = &centres[owner * dim..(owner + 1) * dim];
                let reaches = &layout.reaches[range[0]..range[1]];
                // Per candidate, the blocks that may hold rows nearer to it: those of reach
                // >= the gap between the candidate and the owner; the others cannot.
                let mut gaps = vec![0f32; xs.len()];
                for (xs, gaps) in xs.chunks(PAIRS).zip(gaps.chunks_mut(PAIRS)) {
                    let mut pairs: [(&[f32], &[f32]); PAIRS] = [(&[], &[]); PAIRS];
                    for (pair, &x) in pairs.iter_mut().zip(xs) {
                        *pair = (centre, x);
                    }
                    pair_distances(&pairs[..xs.len()], gaps);
                }
                let blocks: Vec<usize> = (gaps.iter())
                    .map(|&gap| {
                        let gap = self.bound.lower(gap);
                        reaches.partition_point(|&r| r >= gap)
                    })
                    .collect();
                let widest = blocks.iter().copied().max().unwrap_or(0);
                // A few blocks at a time for all candidates, so that they stay in cache.
                const AT_ONCE: usize = 32;
                let mut d = [0f32; AT_ONCE * GROUP];
                for first in (0..widest).step_by(AT_ONCE) {
                    let candidates = xs.iter().zip(&ys).zip(&blocks).zip(&mut nearer);
                    for (((x, y), &blocks), nearer) in candidates {
                        let end = blocks.min(first + AT_ONCE);
                        if end <= first {
                            continue;
                        }
                        let (start, end) = (range[0] + first, range[0] + end);
                        let slots = start * GROUP..end * GROUP;
                        let d = &mut d[..slots.len()];
                        let values = &layout.values[slots.start * width..slots.end * width];
                        block_distances(values, y, d);
                        let closest = &layout.closest[slots.clone()];
                        let rows = &layout.rows[slots.clone()];
                        if self.projection.is_some() {
                            // Projected distances: only those not above the threshold
                            // (or not finite) need the full distance.
                            let thresholds = &layout.thresholds[slots];
                            let mut survivors = (d.iter().zip(thresholds).enumerate())
                                .filter(|&(_, (&d, &threshold))| !(d.is_finite() && d > threshold))
                                .map(|(e, _)| e)
                                .peekable();
                            let (mut pairs, mut entries) =
                                ([(&[][..], &[][..]); PAIRS], [0; PAIRS]);
                            let mut full = [0f32; PAIRS];
                            while survivors.peek().is_some() {
                                let mut count = 0;
                                for e in survivors.by_ref().take(PAIRS) {
                                    pairs[count] = (self.row(rows[e]), *x);
                                    entries[count] = e;
                                    count += 1;
                                }
                                pair_distances(&pairs[..count], &mut full);
                                for (&e, &full) in entries[..count].iter().zip(&full) {
                                    if full < closest[e] {
                                        nearer.push((rows[e], full));
                                    }
                                }
                            }
                            continue;
                        }
                        for ((d, closest), rows) in (d.chunks_exact(GROUP))
                            .zip(closest.chunks_exact(GROUP))
                            .zip(rows.chunks_exact(GROUP))
                        {
                            let mut lanes = 0u32;
                            for lane in 0..GROUP {
                                lanes |= u32::from(d[lane] < closest[lane]) << lane;
                            }
                            while lanes != 0 {
                                let lane = lanes.trailing_zeros() as usize;
                                lanes &= lanes - 1;
                                nearer.push((rows[lane], d[lane]));
                            }
                        }
                    }
                }
                nearer
            })
            .reduce(empty, |mut all, part| {
                for (all, part) in all.iter_mut().zip(part) {
                    all.extend(part);
                }
                all
            })
    }

    /// The effect of adding a candidate centre nearer to the rows of `nearer` than their
    /// closest so far: the sums of the plain `squared_distance(row, candidate).min(closest)`.
    fn trial(&self, nearer: Vec<(usize, f32)>) -> Trial {
        // The rows taken, by chunk (a counting sort).
        let mut starts = vec![0usize; self.chunk_potentials.len() + 1];
        for &(i, _) in &nearer {
            starts[i / CHUNK_ROWS + 1] += 1;
        }
        for q in 1..starts.len() {
            starts[q] += starts[q - 1];
        }
        let mut by_chunk = vec![(0usize, 0f32); nearer.len()];
        let mut next = starts.clone();
        for &(i, d) in &nearer {
            by_chunk[next[i / CHUNK_ROWS]] = (i, d);
            next[i / CHUNK_ROWS] += 1;
        }
        let mut chunks = Vec::new();
        for (q, range) in starts.windows(2).enumerate().filter(|(_, r)| r[1] > r[0]) {
            let changed = &mut by_chunk[range[0]..range[1]];
            let (old, exponent) = (self.chunk_potentials[q], self.chunk_exponents[q]);
            let exponent = changed.iter().map(|&(_, d)| ulp_exponent(d)).fold(exponent, i32::min);
            let potential = if exact_sum(old, exponent) {
                // Every partial sum, before and after and in any order, is a multiple of
                // 2^exponent below 2^(exponent + 53): all of this is exact, as the sum in
                // order would be.
                let decrease: f64 =
                    changed.iter().map(|&(i, d)| self.closest[i] as f64 - d as f64).sum();
                old - decrease
            } else {
                changed.sort_unstable_by_key(|&(i, _)| i);
                let start = q * CHUNK_ROWS;
                let end = (start + CHUNK_ROWS).min(self.closest.len());
                let mut changed = changed.iter().peekable();
                let mut sum = 0f64;
                for i in start..end {
                    let d = match changed.next_if(|&&(row, _)| row == i) {
                        Some(&(_, d)) => d,
                        None => self.closest[i],
                    };
                    sum += d as f64;
                }
                sum
            };
            chunks.push((q, potential, exponent));
        }
        let mut updated = chunks.iter().peekable();
        let potential = (self.chunk_potentials.iter().enumerate())
            .map(|(q, &old)| updated.next_if(|update| update.0 == q).map_or(old, |update| update.1))
            .sum();
        Trial { potential, nearer, chunks }
    }

    /// Makes the candidate of `trial` centre number `step`.
    fn take(&mut self, trial: Trial, step: usize) {
        for &(i, d) in &trial.nearer {
            self.closest[i] = d;
            self.owner[i] = step;
            self.layout.closest[self.layout.slots[i]] = d;
        }
        for (q, potential, exponent) in trial.chunks {
            self.chunk_potentials[q] = potential;
            self.chunk_exponents[q] = exponent;
        }
    }
}

/// An exponent e such that `v` is a multiple of 2^e (`i32::MAX` for 0, which is a multiple of
/// anything).
fn ulp_exponent(v: f32) -> i32 {
    let biased = ((v.to_bits() >> 23) & 0xff) as i32;
    if v == 0.0 {
        i32::MAX
    } else {
        biased.max(1) - 127 - 23
    }
}

/// Whether an f64 sum, in any order, of non-negative multiples of 2^`exponent` totalling at most
/// `total` (times 1 + 2^-40, for a total that was itself summed in order) is exact.
fn exact_sum(total: f64, exponent: i32) -> bool {
    exponent == i32::MAX || total * (1.0 + 2f64.powi(-40)) < 2f64.powi(exponent.saturating_add(53))
}

/// The row where the running sum of `closest` first exceeds `target` (`0 <= target < total`).
/// Rows at distance 0 (already centres, or duplicates of one) are never chosen.
pub(super) fn sample_by_potential(closest: &[f32], chunk_potentials: &[f64], target: f64) -> usize {
    let mut before = 0f64;
    for (c, &chunk_potential) in chunk_potentials.iter().enumerate() {
        if before + chunk_potential > target {
            let start = c * CHUNK_ROWS;
            let rows = &closest[start..(start + CHUNK_ROWS).min(closest.len())];
            let mut running = before;
            for (i, &d) in rows.iter().enumerate() {
                running += d as f64;
                if running > target {
                    return start + i;
                }
            }
            // Rounding made this chunk's running sum fall short of its total.
            return start + rows.iter().rposition(|&d| d > 0.0).unwrap_or(0);
        }
        before += chunk_potential;
    }
    // Rounding put the target past the last row.
    closest.iter().rposition(|&d| d > 0.0).unwrap_or(0)
}
