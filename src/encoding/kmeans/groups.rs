//! The centres as the Yinyang assignment sees them: split into groups ([`CentreGroups`]) and
//! laid out in blocks for [`block_distances`] ([`AtomLayout`]).

use super::distance::{block_distances, GROUP};

/// A fixed split of the centres into groups for the Yinyang bounds: about one group per 16
/// centres, formed by a few Lloyd iterations on the centres themselves from the first ones
/// (k-means++ picked those spread out). Any split gives the same results; a good one skips
/// more distances.
pub(super) struct CentreGroups {
    /// The group of each centre.
    pub(super) group_of: Vec<usize>,
    /// The centres of each group, ascending.
    pub(super) members: Vec<Vec<usize>>,
}

impl CentreGroups {
    pub(super) fn new(centres: &[f32], dim: usize) -> Self {
        let k = centres.len() / dim;
        let groups = (k / 16).max(1);
        let mut means: Vec<f64> = centres[..groups * dim].iter().map(|&v| f64::from(v)).collect();
        let mut group_of = vec![0usize; k];
        for _ in 0..5 {
            for (j, centre) in centres.chunks_exact(dim).enumerate() {
                let mut best = (0, f64::INFINITY);
                for (g, mean) in means.chunks_exact(dim).enumerate() {
                    let d: f64 =
                        centre.iter().zip(mean).map(|(&a, &b)| (f64::from(a) - b).powi(2)).sum();
                    if d < best.1 {
                        best = (g, d);
                    }
                }
                group_of[j] = best.0;
            }
            let mut sums = vec![0f64; groups * dim];
            let mut counts = vec![0usize; groups];
            for (j, centre) in centres.chunks_exact(dim).enumerate() {
                counts[group_of[j]] += 1;
                for (s, &v) in sums[group_of[j] * dim..].iter_mut().zip(centre) {
                    *s += f64::from(v);
                }
            }
            for ((mean, sum), &count) in
                means.chunks_exact_mut(dim).zip(sums.chunks_exact(dim)).zip(&counts)
            {
                if count > 0 {
                    for (m, &s) in mean.iter_mut().zip(sum) {
                        *m = s / count as f64;
                    }
                }
            }
        }
        let mut members = vec![Vec::new(); groups];
        for (j, &g) in group_of.iter().enumerate() {
            members[g].push(j);
        }
        // Drop empty groups, renumbering the others.
        members.retain(|m| !m.is_empty());
        for (g, m) in members.iter().enumerate() {
            for &j in m {
                group_of[j] = g;
            }
        }
        CentreGroups { group_of, members }
    }
}

/// The centres in blocks of [`GROUP`], one [`CentreGroups`] group after the other (each padded
/// to whole blocks with infinite values, whose distances are infinite), dimension-major within
/// a block: value `i` of the atom in slot `b * GROUP + lane` is at `(b * dim + i) * GROUP +
/// lane`. One pass over a descriptor then gives its distances to a whole block.
pub(super) struct AtomLayout {
    pub(super) dim: usize,
    values: Vec<f32>,
    /// The centre in each slot (`usize::MAX` for padding).
    ids: Vec<usize>,
    /// The first block of each group, then the number of blocks.
    starts: Vec<usize>,
    /// The group of each centre.
    pub(super) group_of: Vec<usize>,
}

impl AtomLayout {
    pub(super) fn new(centres: &[f32], dim: usize, grouping: &CentreGroups) -> Self {
        let mut ids = Vec::new();
        let mut starts = vec![0];
        for members in &grouping.members {
            let blocks = members.len().div_ceil(GROUP);
            ids.extend_from_slice(members);
            ids.resize(ids.len() + blocks * GROUP - members.len(), usize::MAX);
            starts.push(starts[starts.len() - 1] + blocks);
        }
        let mut values = vec![f32::INFINITY; ids.len() * dim];
        for (slot, &j) in ids.iter().enumerate() {
            if j == usize::MAX {
                continue;
            }
            let block = &mut values[slot / GROUP * GROUP * dim..];
            for (i, &v) in centres[j * dim..(j + 1) * dim].iter().enumerate() {
                block[i * GROUP + slot % GROUP] = v;
            }
        }
        AtomLayout { dim, values, ids, starts, group_of: grouping.group_of.clone() }
    }

    pub(super) fn groups(&self) -> usize {
        self.starts.len() - 1
    }

    /// The most slots of a group.
    pub(super) fn widest_group(&self) -> usize {
        self.starts.windows(2).map(|w| (w[1] - w[0]) * GROUP).max().unwrap_or(0)
    }

    /// Fills `out` with the squared distances from `x` to the slots of group `g`, bit for bit
    /// those of [`squared_distance`], and returns the centres in those slots.
    pub(super) fn distances(&self, g: usize, x: &[f32], out: &mut [f32]) -> &[usize] {
        let (first, end) = (self.starts[g], self.starts[g + 1]);
        let block_len = GROUP * self.dim;
        let blocks = &self.values[first * block_len..end * block_len];
        block_distances(blocks, x, &mut out[..(end - first) * GROUP]);
        &self.ids[first * GROUP..end * GROUP]
    }
}
