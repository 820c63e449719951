//! The seeding's rows, grouped by nearest centre, in blocks for [`block_distances`].

use rayon::prelude::*;

use super::distance::GROUP;
use super::seeding::Seeding;
#[cfg(doc)]
use super::{distance::block_distances, groups::AtomLayout, screen::Projection};

/// The rows grouped by the centre nearest to them when this was made (their owner then), by
/// decreasing reach within a group, in blocks of [`GROUP`] laid out as in [`AtomLayout`] (so
/// that one pass gives a candidate's distances to a block). A block's reach is twice the
/// largest upper bound on the exact distance from its rows to their owner: a candidate
/// farther than that from the owner cannot be as near to any of them as the owner, and so not
/// as near as their nearest centre now either (their distance to the owner is unchanged, and
/// their nearest distance only fell since).
#[derive(Default)]
pub(super) struct RowLayout {
    /// Per group: its owner, and its first block (then the number of blocks).
    pub(super) owners: Vec<usize>,
    pub(super) starts: Vec<usize>,
    /// Per block, its reach.
    pub(super) reaches: Vec<f64>,
    /// Per slot, its row (`usize::MAX` for padding), the row's closest distance now (-inf for
    /// padding, so that nothing is nearer) and its values; per row, its slot.
    pub(super) rows: Vec<usize>,
    pub(super) closest: Vec<f32>,
    pub(super) values: Vec<f32>,
    pub(super) slots: Vec<usize>,
    /// With a [`Projection`], the values are the rows' projections, and per slot a candidate
    /// whose projected squared distance exceeds its threshold cannot be nearer.
    pub(super) thresholds: Vec<f32>,
}

impl RowLayout {
    /// Makes the layout again for the current owners, reusing its memory.
    pub(super) fn rebuild(&mut self, seeding: &Seeding<'_>, reach: impl Fn(f32) -> f64) {
        let data = seeding.data;
        // Rows by owner (a counting sort, keeping row order), then by decreasing reach.
        let mut counts = vec![0usize; seeding.owner.iter().max().map_or(0, |&j| j + 1) + 1];
        for &owner in &seeding.owner {
            counts[owner + 1] += 1;
        }
        for j in 1..counts.len() {
            counts[j] += counts[j - 1];
        }
        let mut order = vec![(0f64, 0usize); seeding.owner.len()];
        let mut next = counts.clone();
        for (i, (&owner, &closest)) in seeding.owner.iter().zip(&seeding.closest).enumerate() {
            order[next[owner]] = (reach(closest), i);
            next[owner] += 1;
        }
        self.owners.clear();
        self.starts.clear();
        self.reaches.clear();
        self.rows.clear();
        for (owner, range) in counts.windows(2).enumerate().filter(|(_, r)| r[1] > r[0]) {
            let group = &mut order[range[0]..range[1]];
            group.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            self.owners.push(owner);
            self.starts.push(self.reaches.len());
            for block in group.chunks(GROUP) {
                self.reaches.push(block[0].0);
                self.rows.extend(block.iter().map(|r| r.1));
                self.rows.resize(self.reaches.len() * GROUP, usize::MAX);
            }
        }
        self.starts.push(self.reaches.len());
        self.closest.clear();
        self.closest.extend(self.rows.iter().map(|&i| match i {
            usize::MAX => f32::NEG_INFINITY,
            i => seeding.closest[i],
        }));
        self.slots.resize(seeding.owner.len(), 0);
        for (slot, &i) in self.rows.iter().enumerate().filter(|&(_, &i)| i != usize::MAX) {
            self.slots[i] = slot;
        }
        self.thresholds.clear();
        if let Some(projection) = &seeding.projection {
            self.thresholds.extend(self.rows.iter().map(|&i| match i {
                usize::MAX => f32::NEG_INFINITY,
                i => projection.threshold(&seeding.bound, seeding.closest[i]),
            }));
        }
        let (data, dim) = match &seeding.projection {
            Some(projection) => (&projection.rows[..], projection.m),
            None => (data, seeding.dim),
        };
        // Every value is written below but for padding lanes, whose distances are ignored.
        self.values.resize(self.rows.len() * dim, 0.0);
        let layout = self;
        let blocks = layout.values.par_chunks_mut(GROUP * dim).zip(layout.rows.par_chunks(GROUP));
        blocks.for_each(|(block, rows)| {
            let padding = [0f32; 0];
            let rows: [&[f32]; GROUP] = std::array::from_fn(|lane| match rows[lane] {
                usize::MAX => &padding[..],
                i => &data[i * dim..(i + 1) * dim],
            });
            if rows.iter().all(|row| row.len() == dim) {
                // Written in order, read from GROUP rows at once.
                for (d, column) in block.chunks_exact_mut(GROUP).enumerate() {
                    for (v, row) in column.iter_mut().zip(&rows) {
                        *v = row[d];
                    }
                }
            } else {
                for (lane, row) in rows.iter().enumerate() {
                    for (d, &v) in row.iter().enumerate() {
                        block[d * GROUP + lane] = v;
                    }
                }
            }
        });
    }
}
