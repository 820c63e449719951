//! Growing the trees of a random forest: exact CART splits, found by sweeping each candidate
//! feature's thresholds over the node's rows in increasing order of value.
//!
//! Rows are ordered by their rank among a feature's distinct values (integers are cheaper to
//! sort and compare than floats, and the order and the split points are the same). A node
//! gets its rows in rank order for a feature from the cheapest of three sources:
//!
//! * the same list of its nearest ancestor that tried the feature, picking its own rows out
//!   of it in one branch-free pass (every node keeps its lists until its subtree is done);
//! * the feature's presorted order of all training rows, picked the same way;
//! * sorting its rows, when every list to pick from is much longer than the node.
//!
//! A feature that is constant on a node is constant below it too, which the node records so
//! that its descendants skip the feature without looking at their rows.
//!
//! Whatever the source, the sweep sees the same rows in the same order of rank (rows of equal
//! rank are never separated, and the sums over them do not depend on their order), so the
//! trees are the same as with a plain sort at every node.

use kernels_ref::rng::SplitMix64;
use rayon::prelude::*;

use super::ranks::{feature_ranks, Layout, Narrow, Tally, Wide};
use super::{tree_rng, Node, RandomForestParams, Tree, LEAF};
use crate::classifier::Samples;

/// What the trees of one fit need besides the data.
pub(super) struct Settings<'a> {
    pub params: &'a RandomForestParams,
    pub n_classes: usize,
    /// Candidate features per split, resolved against the number of features.
    pub max_features: usize,
}

/// Grows the forest's trees on rows `x` with labels `y`, in parallel on the current rayon
/// pool, and returns each with its bootstrap weights (the times each row was drawn).
pub(super) fn grow_trees(x: &Samples, y: &[usize], s: &Settings) -> Vec<(Tree, Vec<u32>)> {
    if x.rows() < 1 << 16 {
        grow_trees_with::<Narrow>(x, y, s)
    } else {
        grow_trees_with::<Wide>(x, y, s)
    }
}

/// [`grow_trees`] with layout `L`, which must fit `x.rows()`.
pub(super) fn grow_trees_with<L: Layout>(
    x: &Samples,
    y: &[usize],
    s: &Settings,
) -> Vec<(Tree, Vec<u32>)> {
    let (n_rows, p) = (x.rows(), s.params);
    let (ranks, rank_values, sorted_keys) = feature_ranks::<L>(x);
    let mut reciprocals = L::table(n_rows + 1, 0.0);
    for w in 0..=n_rows {
        reciprocals[w] = 1.0 / w as f64;
    }
    let grower = TreeGrower::<L> {
        ranks: &ranks,
        rank_values: &rank_values,
        sorted_keys: &sorted_keys,
        reciprocals: &reciprocals,
        n_rows,
        labels: y,
        n_classes: s.n_classes,
        n_features: x.cols(),
        max_features: s.max_features,
        max_depth: p.max_depth.unwrap_or(usize::MAX),
        min_samples_leaf: p.min_samples_leaf,
    };
    (0..p.n_trees)
        .into_par_iter()
        .map_init(
            || grower.scratch(),
            |scratch, t| {
                // Tree `t` draws everything from its own generator, so the forest does not
                // depend on the threads that grew it.
                let mut rng = tree_rng(p.seed, t);
                let weights = if p.bootstrap {
                    let mut counts = vec![0u32; n_rows];
                    for _ in 0..n_rows {
                        counts[rng.below(n_rows)] += 1;
                    }
                    counts
                } else {
                    vec![1u32; n_rows]
                };
                (grower.grow(&mut rng, &weights, scratch), weights)
            },
        )
        .collect()
}

/// What growing one tree needs to know about the training set and the settings.
struct TreeGrower<'a, L: Layout> {
    /// `ranks[r * n_features + f]`: rank of row `r`'s value among feature `f`'s distinct
    /// values.
    ranks: &'a [L::Rank],
    /// `rank_values[f * n_rows + k]`: the `k`-th smallest distinct value of feature `f`.
    rank_values: &'a [f64],
    /// `sorted_keys[f * n_rows + k]`: the key of the row with the `k`-th smallest value of
    /// feature `f`.
    sorted_keys: &'a [L::Key],
    /// `reciprocals[w] = 1 / w` for `w <= n_rows`: the sweep divides by whole weights, and a
    /// table lookup is much cheaper than a division.
    reciprocals: &'a L::Table<f64>,
    n_rows: usize,
    labels: &'a [usize],
    n_classes: usize,
    n_features: usize,
    max_features: usize,
    max_depth: usize,
    min_samples_leaf: usize,
}

/// The best split found at a node: rows whose rank for `feature` is at most `rank` go left.
struct Split {
    feature: usize,
    rank: u32,
}

/// The best split so far at a node and its Gini proxy (larger is better).
struct Best {
    proxy: f64,
    split: Option<Split>,
}

/// `PathNode::lists` of a feature that the node did not try.
const NOT_TRIED: usize = usize::MAX;
/// `PathNode::lists` of a feature that is constant on the node's rows, and so on the rows of
/// every node below it.
const CONSTANT: usize = usize::MAX - 1;

/// What a tree keeps of a node from splitting it until its subtree is done: its rows in
/// rank order for each feature it tried.
struct PathNode {
    /// Number of rows of the node.
    size: usize,
    /// `lists[f]`: where the node's rows in rank order of feature `f` start in
    /// [`Scratch::lists`] (`size` keys), or [`NOT_TRIED`] or [`CONSTANT`].
    lists: Vec<usize>,
    /// The features whose `lists` entry is set, to clear them for the next node at this depth.
    tried: Vec<u32>,
    /// Where the lists of the node's children start in [`Scratch::lists`].
    lists_end: usize,
}

/// Buffers a thread reuses for every node of every tree it grows.
struct Scratch<L: Layout> {
    /// Features in the order of the current node's partial shuffle.
    feature_order: Vec<u32>,
    /// `node_mark[r] == stamp` for the rows of the node being split.
    node_mark: L::Table<u32>,
    /// `class_weight[r]`: row `r`'s bootstrap weight `<< 32 |` its class, one load for the
    /// sweep.
    class_weight: L::Table<u64>,
    /// Class weights of the node being split.
    totals: Vec<L::Tally>,
    /// Class weights left of the sweep position.
    left: Vec<L::Tally>,
    /// The sorted rows of the nodes in `path`, a stack: a node's lists follow its parent's.
    /// Only `lists[..lists_top]` is in use; the rest is room that need not be cleared.
    lists: Vec<L::Key>,
    lists_top: usize,
    /// `path[d]`: the node being split if it has depth `d`, else its ancestor at depth `d`.
    path: Vec<PathNode>,
}

impl<L: Layout> Scratch<L> {
    /// Makes `path[depth]` the node of `size` rows about to be split, dropping what deeper
    /// nodes of earlier subtrees left.
    fn enter(&mut self, depth: usize, size: usize, n_features: usize) {
        if self.path.len() == depth {
            let lists = vec![NOT_TRIED; n_features];
            self.path.push(PathNode { size, lists, tried: Vec::new(), lists_end: 0 });
        }
        self.lists_top = if depth == 0 { 0 } else { self.path[depth - 1].lists_end };
        let node = &mut self.path[depth];
        node.size = size;
        for f in node.tried.drain(..) {
            node.lists[f as usize] = NOT_TRIED;
        }
    }
}

/// What sorting `m` keys costs, in steps of picking a node's rows out of a longer list: a
/// node sorts its rows when every list it could pick them from is longer than this.
fn sort_cost(m: usize) -> usize {
    let log2_m = (usize::BITS - m.leading_zeros()) as usize;
    // Measured on 840 rows: sorting costs about ten picking steps per key.
    2 * m * log2_m
}

impl<L: Layout> TreeGrower<'_, L> {
    /// Buffers for [`TreeGrower::grow`].
    fn scratch(&self) -> Scratch<L> {
        Scratch {
            feature_order: Vec::with_capacity(self.n_features),
            node_mark: L::table(self.n_rows, 0),
            class_weight: L::table(self.n_rows, 0),
            totals: vec![L::Tally::ZERO; self.n_classes],
            left: vec![L::Tally::ZERO; self.n_classes],
            lists: Vec::new(),
            lists_top: 0,
            path: Vec::new(),
        }
    }

    /// Grows one tree on the rows with non-zero `weights` (bootstrap multiplicities), drawing
    /// candidate features from `rng`; `s` may hold what an earlier tree left.
    fn grow(&self, rng: &mut SplitMix64, weights: &[u32], s: &mut Scratch<L>) -> Tree {
        // Each distinct drawn row is kept once, weighted by how often it was drawn: the same
        // Gini splits as repeating it, with less work (scikit-learn does the same).
        let mut rows: Vec<u32> =
            (0..self.n_rows as u32).filter(|&r| weights[r as usize] > 0).collect();
        let leaf = Node { feature: LEAF, threshold: 0.0, payload: 0 };
        let mut tree = Tree { nodes: vec![leaf], leaf_counts: Vec::new() };
        // Every tree starts from the identity shuffle and unmarked rows (stamps are node
        // indices, which repeat from tree to tree).
        s.feature_order.clear();
        s.feature_order.extend(0..self.n_features as u32);
        for (r, (&w, &c)) in weights.iter().zip(self.labels).enumerate() {
            s.node_mark[r] = 0;
            s.class_weight[r] = (w as u64) << 32 | c as u64;
        }
        let mut totals = vec![0.0; self.n_classes];
        // (node index, first row, end of rows, depth); depth first, left child first.
        let mut pending = vec![(0usize, 0usize, rows.len(), 0usize)];
        while let Some((node, start, end, depth)) = pending.pop() {
            totals.fill(0.0);
            for &r in &rows[start..end] {
                totals[self.labels[r as usize]] += weights[r as usize] as f64;
            }
            let classes_present = totals.iter().filter(|&&w| w > 0.0).count();
            let splittable = classes_present > 1
                && depth < self.max_depth
                && end - start >= 2 * self.min_samples_leaf;
            let split = if splittable {
                // Node indices are unique, so the stamp marks exactly this node's rows.
                let stamp = node as u32 + 1;
                for &r in &rows[start..end] {
                    s.node_mark[r as usize] = stamp;
                }
                for (t, &w) in s.totals.iter_mut().zip(&totals) {
                    *t = L::Tally::of(w as usize);
                }
                self.best_split(&rows[start..end], stamp, depth, rng, s)
            } else {
                None
            };
            let Some(split) = split else {
                tree.nodes[node] = self.leaf(&totals, &mut tree.leaf_counts);
                continue;
            };
            let rank =
                |r: u32| L::rank_u32(self.ranks[r as usize * self.n_features + split.feature]);
            let mid = start + partition(&mut rows[start..end], |r| rank(r) <= split.rank);
            // Between the split's value and the next larger one of the feature, so that the
            // trained tree sends every training row the way the split did.
            let values = &self.rank_values[split.feature * self.n_rows..];
            let threshold = midpoint(values[split.rank as usize], values[split.rank as usize + 1]);
            let left_child = tree.nodes.len();
            tree.nodes[node] =
                Node { feature: split.feature as u32, threshold, payload: left_child as u32 };
            tree.nodes.push(leaf);
            tree.nodes.push(leaf);
            pending.push((left_child + 1, mid, end, depth + 1));
            pending.push((left_child, start, mid, depth + 1));
        }
        tree
    }

    /// A leaf with class weights `totals`.
    fn leaf(&self, totals: &[f64], leaf_counts: &mut Vec<u32>) -> Node {
        let present: Vec<usize> = (0..self.n_classes).filter(|&c| totals[c] > 0.0).collect();
        let payload = if present.len() == 1 {
            present[0]
        } else {
            let r = leaf_counts.len() / self.n_classes;
            leaf_counts.extend(totals.iter().map(|&w| w as u32));
            self.n_classes + r
        };
        Node { feature: LEAF, threshold: 0.0, payload: payload as u32 }
    }

    /// The split of `rows` (marked with `stamp` in `s.node_mark`, class weights in
    /// `s.totals`) with the lowest weighted Gini impurity among `max_features` randomly drawn
    /// features; `None` when every feature is constant on these rows.
    ///
    /// As in scikit-learn, constant features do not end the search: drawing goes on past
    /// `max_features` until one non-constant feature has been seen or none is left.
    fn best_split(
        &self,
        rows: &[u32],
        stamp: u32,
        depth: usize,
        rng: &mut SplitMix64,
        s: &mut Scratch<L>,
    ) -> Option<Split> {
        s.enter(depth, rows.len(), self.n_features);
        let total_weight = s.totals.iter().fold(L::Tally::ZERO, |sum, &w| sum + w);
        let total_square = s.totals.iter().fold(L::Tally::ZERO, |sum, &w| sum + w * w);
        let total_weight = total_weight.to_f64() as usize;
        let mut best = Best { proxy: f64::NEG_INFINITY, split: None };
        let mut seen_non_constant = false;
        for k in 0..self.n_features {
            // `k` features have been tried so far.
            if k >= self.max_features && seen_non_constant {
                break;
            }
            // Partial Fisher-Yates: a uniform draw without replacement from the features not
            // yet tried at this node, whatever order earlier nodes left them in.
            let j = k + rng.below(self.n_features - k);
            s.feature_order.swap(k, j);
            let feature = s.feature_order[k] as usize;
            let Some(start) = self.node_keys(rows, stamp, depth, feature, s) else {
                continue;
            };
            seen_non_constant = true;
            let sweep = Sweep {
                keys: &s.lists[start..start + rows.len()],
                class_weight: &s.class_weight,
                totals: &s.totals,
                total_weight,
                total_square,
            };
            self.sweep(&sweep, feature, &mut s.left, &mut best);
        }
        s.path[depth].lists_end = s.lists_top;
        best.split
    }

    /// Appends the node's rows (marked with `stamp`) in rank order of `feature`, as keys, to
    /// `s.lists` and returns where they start; `None`, with nothing appended, if the feature
    /// is constant on them. Either way the node at `depth` of `s.path` remembers it for the
    /// nodes below.
    fn node_keys(
        &self,
        rows: &[u32],
        stamp: u32,
        depth: usize,
        feature: usize,
        s: &mut Scratch<L>,
    ) -> Option<usize> {
        let m = rows.len();
        let budget = sort_cost(m);
        let (ancestors, here) = s.path.split_at_mut(depth);
        let here = &mut here[0];
        here.tried.push(feature as u32);
        let mut source = None;
        // The nearest ancestor that tried the feature has the shortest list; ancestors only
        // grow towards the root.
        for node in ancestors.iter().rev().take_while(|node| node.size <= budget) {
            match node.lists[feature] {
                NOT_TRIED => {}
                CONSTANT => {
                    here.lists[feature] = CONSTANT;
                    return None;
                }
                start => {
                    source = Some((start, node.size));
                    break;
                }
            }
        }
        let start = s.lists_top;
        // One spare slot: picking writes every key and keeps those of the node.
        if s.lists.len() < start + m + 1 {
            s.lists.resize(start + m + 1, L::Key::default());
        }
        let (earlier, out) = s.lists.split_at_mut(start);
        let constant = if let Some((from, len)) = source {
            pick::<L>(&earlier[from..from + len], &s.node_mark, stamp, out);
            L::key_rank(out[0]) == L::key_rank(out[m - 1])
        } else if self.n_rows <= budget {
            let all = &self.sorted_keys[feature * self.n_rows..(feature + 1) * self.n_rows];
            pick::<L>(all, &s.node_mark, stamp, out);
            L::key_rank(out[0]) == L::key_rank(out[m - 1])
        } else {
            let rank = |r: u32| L::rank_u32(self.ranks[r as usize * self.n_features + feature]);
            let first = rank(rows[0]);
            let mut differs = false;
            for (slot, &r) in out.iter_mut().zip(rows) {
                let rank = rank(r);
                differs |= rank != first;
                *slot = L::key(rank, r);
            }
            if differs {
                // By rank; the order of rows of equal rank does not matter.
                out[..m].sort_unstable();
            }
            !differs
        };
        if constant {
            here.lists[feature] = CONSTANT;
            return None;
        }
        s.lists_top = start + m;
        here.lists[feature] = start;
        Some(start)
    }

    /// Tries every threshold of `feature` between the node's rows `s.keys`, in rank order,
    /// and keeps it in `best` if it beats every split tried before; `left` is a buffer.
    fn sweep(&self, s: &Sweep<L>, feature: usize, left: &mut [L::Tally], best: &mut Best) {
        let (m, min_leaf) = (s.keys.len(), self.min_samples_leaf);
        // Minimising the weighted Gini impurity W_L (1 - sum_c p_Lc^2) + W_R (1 - sum_c
        // p_Rc^2) is maximising the proxy sum_c L_c^2 / W_L + sum_c R_c^2 / W_R; the weights
        // are whole numbers, so the running sums of squares are exact.
        left.fill(L::Tally::ZERO);
        let (mut left_weight, mut left_square, mut right_square) =
            (0, L::Tally::ZERO, s.total_square);
        let mut move_left = |key: L::Key| {
            let cw = s.class_weight[L::key_row(key)];
            let (c, weight) = (cw as u32 as usize, (cw >> 32) as usize);
            let w = L::Tally::of(weight);
            let left_c = left[c];
            let right_c = s.totals[c] - left_c;
            left_square = left_square + (L::Tally::TWO * left_c * w + w * w);
            right_square = right_square + (w * w - L::Tally::TWO * right_c * w);
            left[c] = left_c + w;
            left_weight += weight;
            (left_weight, left_square, right_square)
        };
        // A threshold after the first `i` rows needs `min_leaf <= i <= m - min_leaf`, which
        // a node that may split leaves room for.
        let (first, last) = (min_leaf - 1, m - min_leaf);
        for &key in &s.keys[..first] {
            move_left(key);
        }
        for pair in s.keys[first..=last].windows(2) {
            let (left_weight, left_square, right_square) = move_left(pair[0]);
            let rank = L::key_rank(pair[0]);
            if L::key_rank(pair[1]) == rank {
                continue;
            }
            let proxy = left_square.to_f64() * self.reciprocals[left_weight]
                + right_square.to_f64() * self.reciprocals[s.total_weight - left_weight];
            if proxy > best.proxy {
                best.proxy = proxy;
                best.split = Some(Split { feature, rank });
            }
        }
    }
}

/// What a split sweep reads.
struct Sweep<'a, L: Layout> {
    /// The node's rows in rank order of the feature.
    keys: &'a [L::Key],
    /// [`Scratch::class_weight`].
    class_weight: &'a L::Table<u64>,
    /// Class weights of the node.
    totals: &'a [L::Tally],
    /// Sum of `totals`.
    total_weight: usize,
    /// Sum of the squares of `totals`.
    total_square: L::Tally,
}

/// Writes the keys of `sorted` whose row is marked with `stamp` to the front of `out`, in
/// order. `out` must have room for one more key than there are marked rows.
fn pick<L: Layout>(sorted: &[L::Key], node_mark: &L::Table<u32>, stamp: u32, out: &mut [L::Key]) {
    // Branch-free: every key is written, and only the node's keys advance the end.
    let mut end = 0;
    for &key in sorted {
        out[end] = key;
        end += (node_mark[L::key_row(key)] == stamp) as usize;
    }
}

/// A threshold `t` with `a <= t < b` for `a < b`, the midpoint where it is representable.
pub(super) fn midpoint(a: f64, b: f64) -> f64 {
    // Halving first cannot overflow; the rounded sum lies in [a, b], and if it rounds up to b
    // the left side's value a is the only threshold that still separates them.
    let t = a / 2.0 + b / 2.0;
    if t < b {
        t
    } else {
        a
    }
}

/// Reorders `rows` so that the rows with `goes_left` come first; returns how many they are.
fn partition(rows: &mut [u32], goes_left: impl Fn(u32) -> bool) -> usize {
    let mut mid = 0;
    for i in 0..rows.len() {
        if goes_left(rows[i]) {
            rows.swap(mid, i);
            mid += 1;
        }
    }
    mid
}
