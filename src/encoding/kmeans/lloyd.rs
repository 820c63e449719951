//! Lloyd's iterations: the assignment step, Yinyang-bounded ([`Yinyang`], [`assign`]) or by
//! the screened exact search ([`assign_screened`]), and the update step ([`update_centres`]).

use rayon::prelude::*;

use super::distance::{pair_distances, PAIRS};
use super::groups::{AtomLayout, CentreGroups};
use super::rounding::{round_down, round_up, unrounded, RoundingBound};
use super::CHUNK_ROWS;
#[cfg(doc)]
use super::{nearest_atom, squared_distance};
use crate::encoding::nearest::AtomTable;

/// The Yinyang bounds carried from one assignment step to the next.
pub(super) struct Yinyang {
    dim: usize,
    grouping: CentreGroups,
    /// Per row and centre group, a lower bound on the distance to the group (see [`Round`]).
    bounds: Vec<f32>,
    /// Per group, how far its centres travelled (see [`Round`]).
    travel: Vec<f64>,
}

impl Yinyang {
    /// The bounds for rows assigned to `centres` (`labels`, at squared distances
    /// `distances`), from the distances between centres alone.
    pub(super) fn new(centres: &[f32], dim: usize, labels: &[usize], distances: &[f32]) -> Self {
        let grouping = CentreGroups::new(centres, dim);
        let groups = grouping.members.len();
        let mut bounds = vec![0f32; labels.len() * groups];
        let travel = vec![0f64; groups];
        let first_round = Round::new(centres, dim, &grouping, &travel);
        bounds
            .par_chunks_mut(CHUNK_ROWS * groups)
            .zip(labels.par_chunks(CHUNK_ROWS))
            .zip(distances.par_chunks(CHUNK_ROWS))
            .for_each(|((bounds, labels), distances)| {
                let rows = bounds.chunks_exact_mut(groups).zip(labels).zip(distances);
                for ((bounds, &label), &d) in rows {
                    first_round.initial_bounds(label, d, bounds);
                }
            });
        drop(first_round);
        Yinyang { dim, grouping, bounds, travel }
    }

    /// The assignment step to `centres`, updated from `previous` by [`update_centres`], which
    /// moved the rows `moved` (see [`assign`]).
    pub(super) fn assign(
        &mut self,
        previous: &[f32],
        centres: &[f32],
        moved: &[usize],
        data: &[f32],
        labels: &mut [usize],
        distances: &mut [f32],
    ) -> (usize, f64) {
        let groups = self.grouping.members.len();
        for &i in moved {
            self.bounds[i * groups..(i + 1) * groups].fill(0.0); // they were for another centre
        }
        add_drift(previous, centres, self.dim, &self.grouping, &mut self.travel);
        let round = Round::new(centres, self.dim, &self.grouping, &self.travel);
        assign(data, &round, labels, distances, &mut self.bounds)
    }
}

/// Assignment step by the screened exact search over all centres ([`AtomTable::nearest`]):
/// the same labels, distances, changed count and inertia (summed per chunk in row order, the
/// chunks in order) as [`assign`] and the plain assignment. Faster than the bounds for long
/// descriptors, where the bounds prune little.
pub(super) fn assign_screened(
    data: &[f32],
    centres: &[f32],
    dim: usize,
    labels: &mut [usize],
    distances: &mut [f32],
) -> (usize, f64) {
    let nearest = AtomTable::new(centres, dim).nearest(data);
    let per_chunk: Vec<(usize, f64)> = nearest
        .par_chunks(CHUNK_ROWS)
        .zip(labels.par_chunks_mut(CHUNK_ROWS))
        .zip(distances.par_chunks_mut(CHUNK_ROWS))
        .map(|((nearest, labels), distances)| {
            let (mut changed, mut inertia) = (0, 0f64);
            for ((&(j, d), label), distance) in nearest.iter().zip(labels).zip(distances) {
                changed += usize::from(j != *label);
                *label = j;
                *distance = d;
                inertia += d as f64;
            }
            (changed, inertia)
        })
        .collect();
    per_chunk.iter().fold((0, 0.0), |(c, s), &(dc, ds)| (c + dc, s + ds))
}

/// Assignment step: nearest centre and squared distance of every row; returns how many labels
/// changed and the inertia.
///
/// Accelerated with Yinyang bounds (Ding et al. 2015) without changing any result. The centres
/// are split into fixed groups ([`CentreGroups`]); `bounds` holds, per row and group, a lower
/// bound on the exact distance from the row to every centre of the group other than the row's
/// own, lowered each round by how far the group's centres moved. The row's squared distance to
/// its own centre is always computed with [`squared_distance`]; a group is scanned only where
/// its bound does not prove every centre in it farther (in computed distance, with a margin for
/// rounding, see [`RoundingBound`]) than the best so far, and the nearest centre is the lowest
/// index among those at the smallest computed distance, as [`nearest_atom`] finds it. So
/// labels, distances, the changed count and the inertia are those of the plain assignment.
pub(super) fn assign(
    data: &[f32],
    round: &Round<'_>,
    labels: &mut [usize],
    distances: &mut [f32],
    bounds: &mut [f32],
) -> (usize, f64) {
    let dim = round.layout.dim;
    let groups = round.layout.groups();
    let per_chunk: Vec<(usize, f64)> = data
        .par_chunks(CHUNK_ROWS * dim)
        .zip(labels.par_chunks_mut(CHUNK_ROWS))
        .zip(distances.par_chunks_mut(CHUNK_ROWS))
        .zip(bounds.par_chunks_mut(CHUNK_ROWS * groups))
        .map(|(((rows, labels), distances), bounds)| {
            let (mut changed, mut inertia) = (0, 0f64);
            let mut scratch = Scratch::new(&round.layout);
            let mut own = [0f32; PAIRS];
            let batches = (rows.chunks(PAIRS * dim).zip(labels.chunks_mut(PAIRS)))
                .zip(distances.chunks_mut(PAIRS).zip(bounds.chunks_mut(PAIRS * groups)));
            for ((rows, labels), (distances, bounds)) in batches {
                // The distances to the rows' own centres, several at once.
                let mut pairs: [(&[f32], &[f32]); PAIRS] = [(&[], &[]); PAIRS];
                for ((pair, row), &label) in
                    pairs.iter_mut().zip(rows.chunks_exact(dim)).zip(&*labels)
                {
                    *pair = (&round.centres[label * dim..(label + 1) * dim], row);
                }
                pair_distances(&pairs[..labels.len()], &mut own);
                let rows = rows.chunks_exact(dim).zip(labels).zip(distances);
                for ((((row, label), distance), bounds), &d) in
                    rows.zip(bounds.chunks_exact_mut(groups)).zip(&own)
                {
                    let (nearest, d) = round.nearest(row, *label, d, bounds, &mut scratch);
                    changed += usize::from(nearest != *label);
                    *label = nearest;
                    *distance = d;
                    inertia += d as f64;
                }
            }
            (changed, inertia)
        })
        .collect();
    per_chunk.iter().fold((0, 0.0), |(c, s), &(dc, ds)| (c + dc, s + ds))
}

/// Per-chunk working space of [`Round::nearest`].
struct Scratch {
    /// Per group, a lower bound on the distance from the row to the group.
    lowers: Vec<f32>,
    /// The groups scanned, with (smallest computed distance, its centre, second smallest).
    scanned: Vec<(usize, (f32, usize, f32))>,
    /// Distances to one group's slots.
    slots: Vec<f32>,
}

impl Scratch {
    pub(super) fn new(layout: &AtomLayout) -> Self {
        let groups = layout.groups();
        Scratch {
            lowers: vec![0.0; groups],
            scanned: Vec::with_capacity(groups),
            slots: vec![0.0; layout.widest_group()],
        }
    }
}

/// The centres of one assignment step and what the bounds of [`assign`] need about them.
///
/// A row's stored bound for group g is at most (a lower bound on its exact distance to the
/// group's centres, its own excepted) + `travel[g]` at the time it was stored; `travel[g]` only
/// grows, by at least how far the group's centres move, so stored bound - `travel[g]` now is a
/// lower bound on the distance to the group now. Rows whose bounds do not change cost no write.
pub(super) struct Round<'a> {
    centres: &'a [f32],
    layout: AtomLayout,
    bound: RoundingBound,
    /// Per group, an upper bound on how far its centres moved since the first round, in f64
    /// and rounded up to f32.
    travel: &'a [f64],
    travel_up: Vec<f32>,
    /// Per centre a and group g, a lower bound on the distance from a to the other centres of
    /// g (f32, rounded down): a row at distance at most u from a is at least that minus u from
    /// them (triangle inequality).
    near: Vec<f32>,
}

impl<'a> Round<'a> {
    pub(super) fn new(
        centres: &'a [f32],
        dim: usize,
        grouping: &CentreGroups,
        travel: &'a [f64],
    ) -> Self {
        let layout = AtomLayout::new(centres, dim, grouping);
        let bound = RoundingBound::new(dim);
        let groups = layout.groups();
        let mut near = vec![0f32; centres.len() / dim * groups];
        near.par_chunks_mut(groups).zip(centres.par_chunks(dim)).enumerate().for_each_init(
            || vec![0f32; layout.widest_group()],
            |slots, (a, (near, centre))| {
                for (g, near) in near.iter_mut().enumerate() {
                    let ids = layout.distances(g, centre, slots);
                    let nearest = (ids.iter().zip(&*slots))
                        .filter(|&(&j, _)| j != a)
                        .fold(f32::INFINITY, |m, (_, &d)| m.min(d));
                    *near = round_down(bound.lower(nearest));
                }
            },
        );
        let travel_up = travel.iter().map(|&t| round_up(t)).collect();
        Round { centres, layout, bound, travel, travel_up, near }
    }

    /// Bounds for a row at squared distance `d` from its centre `label` from the distances
    /// between centres alone.
    pub(super) fn initial_bounds(&self, label: usize, d: f32, bounds: &mut [f32]) {
        let own = self.bound.upper(d);
        let near = &self.near[label * bounds.len()..(label + 1) * bounds.len()];
        for (g, (stored, &near)) in bounds.iter_mut().zip(near).enumerate() {
            *stored = self.store(g, f64::from(near) - own);
        }
    }

    /// The stored form of a lower bound on the distance to group `g` (see [`Round`]).
    fn store(&self, g: usize, lower: f64) -> f32 {
        let travel = self.travel[g];
        // Lowered past the rounding of the addition, and of a subtraction that made `lower`.
        round_down(lower + travel - (lower.abs() + travel) * 2f64.powi(-50))
    }

    /// The nearest centre to `row` and its squared distance, as [`nearest_atom`] gives them;
    /// `label` is the row's centre so far, `d` its squared distance to it, and `bounds` its
    /// group bounds, updated here.
    fn nearest(
        &self,
        row: &[f32],
        label: usize,
        d: f32,
        bounds: &mut [f32],
        scratch: &mut Scratch,
    ) -> (usize, f32) {
        let layout = &self.layout;
        let groups = layout.groups();
        let mut best = (label, d);
        // Most rows are settled by their stored bounds alone, without a square root.
        let stored = min_difference(bounds, &self.travel_up);
        if self.bound.beyond(unrounded(stored), d) {
            return best;
        }
        // Per group, the better of the stored bound and the one from the distances between
        // centres (both in f32, each within a relative 2^-24 of its exact value).
        let root = self.bound.upper(d);
        let own = round_up(root);
        let near = &self.near[label * groups..(label + 1) * groups];
        let nearest_other = lower_bounds(bounds, &self.travel_up, near, own, &mut scratch.lowers);
        // A computed distance is provably larger than best.1 from any centre whose lower
        // bound exceeds this.
        let mut clearance = self.bound.clearance(root);
        if nearest_other > clearance {
            return best;
        }
        let own = best;
        scratch.scanned.clear();
        for g in 0..groups {
            if scratch.lowers[g] > clearance {
                continue;
            }
            let ids = layout.distances(g, row, &mut scratch.slots);
            let slots = &mut scratch.slots[..ids.len()];
            // The nearest (lowest index among equals: the ids ascend) and the second nearest.
            let first = min_of(slots);
            let at = slots.iter().position(|&d| d == first).unwrap_or(0);
            slots[at] = f32::INFINITY;
            let group = (first, ids[at], min_of(slots));
            if group.0 < best.1 || (group.0 == best.1 && group.1 < best.0) {
                best = (group.1, group.0);
                clearance = self.bound.clearance(self.bound.upper(best.1));
            }
            scratch.scanned.push((g, group));
        }
        for &(g, (first, nearest, second)) in &scratch.scanned {
            let nearest_other = if nearest == best.0 { second } else { first };
            bounds[g] = self.store(g, self.bound.lower(nearest_other));
        }
        if best.0 != own.0 {
            // The old centre joins its group's bound (if that was not scanned).
            let g = layout.group_of[own.0];
            if scratch.scanned.iter().all(|&(scanned, _)| scanned != g) {
                let lower = unrounded(scratch.lowers[g]).min(self.bound.lower(own.1));
                bounds[g] = self.store(g, lower);
            }
        }
        best
    }
}

/// `min(a[g] - b[g])` over the groups (in 8 lanes, so that it vectorises).
fn min_difference(a: &[f32], b: &[f32]) -> f32 {
    const LANES: usize = 8;
    let mut minima = [f32::INFINITY; LANES];
    let (a_blocks, b_blocks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let mut min = f32::INFINITY;
    for (&x, &y) in a_blocks.remainder().iter().zip(b_blocks.remainder()) {
        let d = x - y;
        min = if d < min { d } else { min };
    }
    for (x, y) in a_blocks.zip(b_blocks) {
        for lane in 0..LANES {
            let d = x[lane] - y[lane];
            minima[lane] = if d < minima[lane] { d } else { minima[lane] };
        }
    }
    for &m in &minima {
        min = if m < min { m } else { min };
    }
    min
}

/// Per group, `lowers[g] = max(stored[g] - travel[g], near[g] - own)`; returns their minimum.
/// (In 8 lanes, so that it vectorises.)
fn lower_bounds(stored: &[f32], travel: &[f32], near: &[f32], own: f32, lowers: &mut [f32]) -> f32 {
    const LANES: usize = 8;
    let lower = |stored: f32, travel: f32, near: f32| {
        let (a, b) = (stored - travel, near - own);
        if a > b {
            a
        } else {
            b
        }
    };
    let mut minima = [f32::INFINITY; LANES];
    let blocks = stored.chunks_exact(LANES).zip(travel.chunks_exact(LANES));
    for ((s, t), (n, l)) in blocks.zip(near.chunks_exact(LANES).zip(lowers.chunks_exact_mut(LANES)))
    {
        for lane in 0..LANES {
            l[lane] = lower(s[lane], t[lane], n[lane]);
            minima[lane] = if l[lane] < minima[lane] { l[lane] } else { minima[lane] };
        }
    }
    let full = stored.len() - stored.len() % LANES;
    for g in full..stored.len() {
        lowers[g] = lower(stored[g], travel[g], near[g]);
        minima[0] = if lowers[g] < minima[0] { lowers[g] } else { minima[0] };
    }
    min_of(&minima)
}

/// The smallest value (+inf for none; no NaN expected). In 8 lanes, so that it vectorises.
fn min_of(values: &[f32]) -> f32 {
    const LANES: usize = 8;
    let mut minima = [f32::INFINITY; LANES];
    let blocks = values.chunks_exact(LANES);
    let mut min = blocks.remainder().iter().fold(f32::INFINITY, |m, &v| if v < m { v } else { m });
    for block in blocks {
        for lane in 0..LANES {
            minima[lane] = if block[lane] < minima[lane] { block[lane] } else { minima[lane] };
        }
    }
    for &m in &minima {
        min = if m < min { m } else { min };
    }
    min
}

/// Adds to `travel[g]` an upper bound on how far the centres of group `g` moved.
pub(super) fn add_drift(
    previous: &[f32],
    centres: &[f32],
    dim: usize,
    grouping: &CentreGroups,
    travel: &mut [f64],
) {
    let mut drift = vec![0f64; travel.len()];
    for (j, (p, c)) in previous.chunks_exact(dim).zip(centres.chunks_exact(dim)).enumerate() {
        let squared: f64 =
            p.iter().zip(c).map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2)).sum();
        let g = grouping.group_of[j];
        drift[g] = drift[g].max(squared.sqrt());
    }
    // The f64 sum of squares, its root and the addition are within dim + 8 roundings of exact.
    let grow = 1.0 + (dim as f64 + 16.0) * f64::EPSILON;
    for (t, &d) in travel.iter_mut().zip(&drift) {
        *t = (*t + d) * grow;
    }
}

/// Update step: every centre becomes the mean of its rows (summed in row order, in f64).
/// A cluster left empty takes the row farthest from its centre (ties to the lowest row
/// index), taken from a cluster that keeps at least one row; `labels` is updated to match, and
/// the rows so moved are returned with the centres.
pub(super) fn update_centres(
    data: &[f32],
    dim: usize,
    k: usize,
    labels: &mut [usize],
    distances: &[f32],
) -> (Vec<f32>, Vec<usize>) {
    let mut counts = vec![0u64; k];
    for &label in labels.iter() {
        counts[label] += 1;
    }
    // Each cluster's sums add its rows in row order, as one pass over the rows does; in
    // parallel by ranges of dimensions (whole cache lines, one range per thread), each range
    // passing over all rows in order.
    let width = dim.div_ceil(rayon::current_num_threads()).next_multiple_of(16);
    let ranges: Vec<Vec<f64>> = (0..dim.div_ceil(width))
        .into_par_iter()
        .map(|r| {
            let (start, end) = (r * width, ((r + 1) * width).min(dim));
            let width = end - start;
            let mut sums = vec![0f64; k * width];
            for (row, &label) in data.chunks_exact(dim).zip(labels.iter()) {
                let sum = &mut sums[label * width..(label + 1) * width];
                for (s, &v) in sum.iter_mut().zip(&row[start..end]) {
                    *s += v as f64;
                }
            }
            sums
        })
        .collect();
    let mut sums = vec![0f64; k * dim];
    for (r, range) in ranges.iter().enumerate() {
        let (start, end) = (r * width, ((r + 1) * width).min(dim));
        for (sum, part) in sums.chunks_exact_mut(dim).zip(range.chunks_exact(end - start)) {
            sum[start..end].copy_from_slice(part);
        }
    }
    let mut moved = Vec::new();
    if counts.contains(&0) {
        let mut farthest_first: Vec<usize> = (0..labels.len()).collect();
        farthest_first.sort_by(|&a, &b| distances[b].total_cmp(&distances[a]).then(a.cmp(&b)));
        let mut donors = farthest_first.into_iter();
        for empty in 0..k {
            if counts[empty] != 0 {
                continue;
            }
            let Some(row_index) = donors.by_ref().find(|&i| counts[labels[i]] > 1) else {
                break; // unreachable while n >= k: some cluster then has two rows
            };
            let row = &data[row_index * dim..(row_index + 1) * dim];
            let old = labels[row_index];
            counts[old] -= 1;
            for (s, &v) in sums[old * dim..(old + 1) * dim].iter_mut().zip(row) {
                *s -= v as f64;
            }
            counts[empty] = 1;
            for (s, &v) in sums[empty * dim..(empty + 1) * dim].iter_mut().zip(row) {
                *s = v as f64;
            }
            labels[row_index] = empty;
            moved.push(row_index);
        }
    }
    let centres = sums
        .chunks_exact(dim)
        .zip(&counts)
        .flat_map(|(sum, &count)| sum.iter().map(move |&s| (s / count.max(1) as f64) as f32))
        .collect();
    (centres, moved)
}
