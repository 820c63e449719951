//! Breiman's random forest (Breiman 2001, "Random Forests", Machine Learning 45) of CART
//! classification trees, as in the paper's Table II (2000 trees, D/5 features per split).
//!
//! Each tree learns from its own bootstrap sample of the training rows and, at every node,
//! looks for the best Gini split among `max_features` features drawn at random without
//! replacement. Trees are grown fully (down to pure leaves) unless `max_depth` or
//! `min_samples_leaf` stop them earlier. A forest's score for a class is the mean over the
//! trees of the class shares in the leaf the sample falls into (scikit-learn's
//! `predict_proba`, not Breiman's hard vote), so the scores of one sample sum to 1.
//!
//! Tree `t` draws its bootstrap sample and its candidate features from a generator seeded from
//! `(seed, t)` alone, so a forest does not depend on how many threads grew it.
//!
//! Splits are exact: a node tries every threshold of every candidate feature. How it gets its
//! rows in order of each candidate feature without sorting them at every node is explained in
//! `forest/grow.rs`.
//!
//! ```
//! use clothsort::classifier::forest::{MaxFeatures, RandomForestParams};
//! use clothsort::classifier::{Classifier, Samples};
//!
//! // Two features, two classes split at x0 = 0.5.
//! let x = Samples::from_rows(&[[0.0, 1.0], [0.2, 0.0], [0.8, 1.0], [1.0, 0.0]]);
//! let y = [0, 0, 1, 1];
//! let params = RandomForestParams::new()
//!     .n_trees(50)
//!     .max_features(MaxFeatures::Count(1))
//!     .seed(7)
//!     .check()?;
//! let forest = params.fit(&x, &y, 2)?;
//! assert_eq!(forest.predict(&[0.9, 0.5]), 1);
//! let scores = forest.scores(&[0.1, 0.5]);
//! assert!((scores.iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! # Ok::<(), clothsort::error::Error>(())
//! ```

use kernels_ref::rng::SplitMix64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{argmax, check_training_set, Classifier, Samples};
use crate::error::{Error, Result};

mod grow;
mod ranks;

/// How many features every split of every tree considers.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum MaxFeatures {
    /// `max(1, floor(f * D))` of the D features for `f` in (0, 1]; the paper's D/5 is
    /// `Fraction(0.2)`.
    Fraction(f64),
    /// Exactly `k` features, `1 <= k <= D`.
    Count(usize),
    /// `max(1, floor(sqrt(D)))`, Breiman's usual choice for classification.
    Sqrt,
    /// All D features: bagged CART trees.
    All,
}

impl MaxFeatures {
    /// The number of candidate features per split for `n_features` features.
    fn resolve(self, n_features: usize) -> Result<usize> {
        let k = match self {
            // Truncation as in scikit-learn's `max(1, int(f * n_features))`.
            MaxFeatures::Fraction(f) => ((f * n_features as f64) as usize).max(1),
            MaxFeatures::Count(k) => k,
            MaxFeatures::Sqrt => ((n_features as f64).sqrt() as usize).max(1),
            MaxFeatures::All => n_features,
        };
        if k > n_features {
            return Err(Error::parameter(format!(
                "random forest max_features {k} exceeds the {n_features} features of the samples"
            )));
        }
        Ok(k)
    }
}

/// Unchecked random-forest settings, a builder; [`RandomForestParams::check`] validates them.
///
/// Defaults follow the paper: 2000 trees, `MaxFeatures::Fraction(0.2)` (D/5), trees grown to
/// pure leaves (`min_samples_leaf` 1, no `max_depth`), bootstrap samples, seed 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RandomForestParams {
    n_trees: usize,
    max_features: MaxFeatures,
    max_depth: Option<usize>,
    min_samples_leaf: usize,
    bootstrap: bool,
    seed: u64,
}

impl Default for RandomForestParams {
    fn default() -> Self {
        RandomForestParams {
            n_trees: 2000,
            max_features: MaxFeatures::Fraction(0.2),
            max_depth: None,
            min_samples_leaf: 1,
            bootstrap: true,
            seed: 0,
        }
    }
}

impl RandomForestParams {
    /// The defaults (see the type's documentation).
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of trees, at least 1.
    pub fn n_trees(mut self, n_trees: usize) -> Self {
        self.n_trees = n_trees;
        self
    }

    /// Candidate features per split.
    pub fn max_features(mut self, max_features: MaxFeatures) -> Self {
        self.max_features = max_features;
        self
    }

    /// Deepest level a node may have (the root is level 0, so 1 gives stumps); `None` grows
    /// trees until their leaves are pure or cannot be split.
    pub fn max_depth(mut self, max_depth: Option<usize>) -> Self {
        self.max_depth = max_depth;
        self
    }

    /// Fewest distinct training rows a leaf may hold, at least 1.
    pub fn min_samples_leaf(mut self, min_samples_leaf: usize) -> Self {
        self.min_samples_leaf = min_samples_leaf;
        self
    }

    /// Whether each tree learns from a bootstrap sample (Breiman) or from all rows.
    pub fn bootstrap(mut self, bootstrap: bool) -> Self {
        self.bootstrap = bootstrap;
        self
    }

    /// Seed of every random choice; the same seed gives the same forest.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Validates the settings that do not depend on the data; `Count(k)` against the number
    /// of features is checked by `fit`.
    pub fn check(&self) -> Result<CheckedForestParams> {
        if self.n_trees == 0 {
            return Err(Error::parameter("random forest n_trees must be at least 1, got 0"));
        }
        match self.max_features {
            MaxFeatures::Fraction(f) if !(f > 0.0 && f <= 1.0) => {
                return Err(Error::parameter(format!(
                    "random forest max_features fraction must be in (0, 1], got {f}"
                )));
            }
            MaxFeatures::Count(0) => {
                return Err(Error::parameter("random forest max_features count must be >= 1"));
            }
            _ => {}
        }
        if self.max_depth == Some(0) {
            return Err(Error::parameter("random forest max_depth must be at least 1, got 0"));
        }
        if self.min_samples_leaf == 0 {
            return Err(Error::parameter(
                "random forest min_samples_leaf must be at least 1, got 0",
            ));
        }
        Ok(CheckedForestParams(self.clone()))
    }
}

/// Random-forest settings that passed [`RandomForestParams::check`].
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedForestParams(RandomForestParams);

impl CheckedForestParams {
    /// The validated settings.
    pub fn params(&self) -> &RandomForestParams {
        &self.0
    }

    /// Grows the forest on rows `x` with labels `y` in `0..n_classes`; see [`fit`].
    pub fn fit(&self, x: &Samples, y: &[usize], n_classes: usize) -> Result<RandomForest> {
        fit(self, x, y, n_classes)
    }
}

/// Grows a random forest on rows `x` with labels `y` in `0..n_classes`, the trees in
/// parallel on the current rayon pool.
///
/// Fails with [`Error::Input`] for a training set that [`check_training_set`] rejects and
/// with [`Error::Parameter`] when `MaxFeatures::Count` exceeds the number of features.
///
/// ```
/// use clothsort::classifier::forest::{fit, RandomForestParams};
/// use clothsort::classifier::{Classifier, Samples};
///
/// let x = Samples::from_rows(&[[0.0], [1.0], [2.0], [3.0], [4.0], [5.0]]);
/// let y = [0, 0, 1, 1, 2, 2];
/// let forest = fit(&RandomForestParams::new().n_trees(100).check()?, &x, &y, 3)?;
/// assert_eq!(forest.n_trees(), 100);
/// assert_eq!(forest.predict(&[4.6]), 2);
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn fit(
    params: &CheckedForestParams,
    x: &Samples,
    y: &[usize],
    n_classes: usize,
) -> Result<RandomForest> {
    let p = &params.0;
    check_training_set(x, y, n_classes)?;
    let n_rows = x.rows();
    let n_features = x.cols();
    if n_features == 0 {
        return Err(Error::input("random forest needs at least one feature"));
    }
    // Node fields and row indices are u32 to keep the trees small.
    if n_features >= LEAF as usize || n_rows >= u32::MAX as usize {
        return Err(Error::limits(format!(
            "random forest supports fewer than 2^32 - 1 rows and features, got {n_rows} x \
             {n_features}"
        )));
    }
    let max_features = p.max_features.resolve(n_features)?;

    let grown = grow::grow_trees(x, y, &grow::Settings { params: p, n_classes, max_features });

    let oob_accuracy =
        if p.bootstrap { out_of_bag_accuracy(&grown, x, y, n_classes) } else { None };
    let trees = grown.into_iter().map(|(tree, _)| tree).collect();
    Ok(RandomForest { n_classes, n_features, trees, oob_accuracy })
}

/// The generator of tree `tree`. Seeding with `seed + tree` would give neighbouring trees the
/// same SplitMix64 stream shifted by one draw; one SplitMix64 output of the mixed pair gives
/// every tree its own, unrelated starting state instead.
fn tree_rng(seed: u64, tree: usize) -> SplitMix64 {
    let mixed = seed ^ (tree as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    SplitMix64::new(SplitMix64::new(mixed).next_u64())
}

/// Out-of-bag accuracy (Breiman 2001, section 3.1): every row is classified by the trees whose
/// bootstrap sample missed it; rows that no tree missed are left out. `None` when no row was
/// ever out of bag.
fn out_of_bag_accuracy(
    grown: &[(Tree, Vec<u32>)],
    x: &Samples,
    y: &[usize],
    n_classes: usize,
) -> Option<f64> {
    let verdicts: Vec<Option<bool>> = row_blocks(x.rows())
        .flat_map_iter(|rows| {
            let mut scores = vec![vec![0.0; n_classes]; rows.len()];
            let mut voters = vec![0usize; rows.len()];
            for (tree, in_bag) in grown {
                for (i, r) in rows.clone().enumerate() {
                    if in_bag[r] == 0 {
                        tree.add_leaf_distribution(x.row(r), n_classes, &mut scores[i]);
                        voters[i] += 1;
                    }
                }
            }
            rows.zip(scores.into_iter().zip(voters))
                .map(|(r, (scores, voters))| (voters > 0).then(|| argmax(&scores) == y[r]))
        })
        .collect();
    let judged = verdicts.iter().flatten().count();
    let correct = verdicts.iter().flatten().filter(|&&right| right).count();
    (judged > 0).then(|| correct as f64 / judged as f64)
}

/// `0..n_rows` in blocks of [`ROW_BLOCK`] rows, in parallel. Scoring a block tree by tree
/// keeps each tree's nodes in cache for all its rows; every row still adds up the trees in
/// their order, so its scores are those of scoring it alone.
fn row_blocks(n_rows: usize) -> impl IndexedParallelIterator<Item = std::ops::Range<usize>> {
    (0..n_rows.div_ceil(ROW_BLOCK))
        .into_par_iter()
        .map(move |b| b * ROW_BLOCK..((b + 1) * ROW_BLOCK).min(n_rows))
}

/// Rows scored together by [`row_blocks`].
const ROW_BLOCK: usize = 16;

/// `Node::feature` of a leaf.
const LEAF: u32 = u32::MAX;

/// One node of a tree, 16 bytes. A split sends `x[feature] <= threshold` to the left child
/// `payload` and everything else (NaN included) to the right child `payload + 1`. A leaf
/// (`feature == LEAF`) holds its class distribution in `payload`: a class index `c <
/// n_classes` for a pure leaf, else `n_classes + r` for row `r` of [`Tree::leaf_counts`].
/// Serialised as a `[feature, threshold, payload]` triple to keep saved forests compact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "(u32, f64, u32)", into = "(u32, f64, u32)")]
struct Node {
    feature: u32,
    threshold: f64,
    payload: u32,
}

impl From<(u32, f64, u32)> for Node {
    fn from((feature, threshold, payload): (u32, f64, u32)) -> Self {
        Node { feature, threshold, payload }
    }
}

impl From<Node> for (u32, f64, u32) {
    fn from(n: Node) -> Self {
        (n.feature, n.threshold, n.payload)
    }
}

/// One CART tree in flat storage; the root is node 0 and children always come after their
/// parent, which [`RandomForest`]'s deserialisation checks so that every walk ends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Tree {
    nodes: Vec<Node>,
    /// Class counts (with bootstrap multiplicity), `n_classes` per impure leaf. Pure leaves,
    /// nearly all of them in a fully grown tree, need no row.
    leaf_counts: Vec<u32>,
}

impl Tree {
    /// The payload of the leaf that `x` falls into.
    fn leaf_payload(&self, x: &[f64]) -> u32 {
        let mut i = 0;
        loop {
            let node = self.nodes[i];
            if node.feature == LEAF {
                return node.payload;
            }
            // NaN fails `<=` and goes right, like every value above the threshold.
            let goes_left = x[node.feature as usize] <= node.threshold;
            i = node.payload as usize + if goes_left { 0 } else { 1 };
        }
    }

    /// Adds the class shares of the leaf that `x` falls into to `scores`.
    fn add_leaf_distribution(&self, x: &[f64], n_classes: usize, scores: &mut [f64]) {
        let payload = self.leaf_payload(x) as usize;
        if payload < n_classes {
            scores[payload] += 1.0;
        } else {
            let r = payload - n_classes;
            let counts = &self.leaf_counts[r * n_classes..(r + 1) * n_classes];
            let total: u32 = counts.iter().sum();
            let inv = 1.0 / total as f64;
            for (s, &c) in scores.iter_mut().zip(counts) {
                *s += c as f64 * inv;
            }
        }
    }
}

/// A trained random forest; scores are mean leaf class shares (see the module documentation).
///
/// Serialises with serde; deserialisation checks the structure of every tree, so a corrupt
/// file fails to load instead of panicking or looping at prediction time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RandomForestData")]
pub struct RandomForest {
    n_classes: usize,
    n_features: usize,
    trees: Vec<Tree>,
    oob_accuracy: Option<f64>,
}

impl RandomForest {
    /// Number of trees.
    pub fn n_trees(&self) -> usize {
        self.trees.len()
    }

    /// Number of features a sample must have.
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// Total number of nodes over all trees (a size measure).
    pub fn n_nodes(&self) -> usize {
        self.trees.iter().map(|t| t.nodes.len()).sum()
    }

    /// Out-of-bag accuracy over the training rows that at least one tree's bootstrap sample
    /// missed (Breiman's estimate of the test accuracy); `None` without bootstrap samples or
    /// when no row was ever left out.
    pub fn oob_accuracy(&self) -> Option<f64> {
        self.oob_accuracy
    }

    /// [`Classifier::scores`] of every row of `x` (the same values), in parallel.
    ///
    /// Panics if `x` does not have [`RandomForest::n_features`] columns.
    pub fn scores_many(&self, x: &Samples) -> Vec<Vec<f64>> {
        assert_eq!(x.cols(), self.n_features, "random forest: samples have the wrong length");
        let inv = 1.0 / self.trees.len() as f64;
        row_blocks(x.rows())
            .flat_map_iter(|rows| {
                let mut scores = vec![vec![0.0; self.n_classes]; rows.len()];
                for tree in &self.trees {
                    for (r, s) in rows.clone().zip(&mut scores) {
                        tree.add_leaf_distribution(x.row(r), self.n_classes, s);
                    }
                }
                for s in scores.iter_mut().flatten() {
                    *s *= inv;
                }
                scores
            })
            .collect()
    }
}

impl Classifier for RandomForest {
    fn n_classes(&self) -> usize {
        self.n_classes
    }

    /// The mean over the trees of the class shares in the leaf `x` reaches; they sum to 1.
    ///
    /// Panics if `x` does not have [`RandomForest::n_features`] values.
    fn scores(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.n_features, "random forest: sample has the wrong length");
        let mut scores = vec![0.0; self.n_classes];
        for tree in &self.trees {
            tree.add_leaf_distribution(x, self.n_classes, &mut scores);
        }
        let inv = 1.0 / self.trees.len() as f64;
        scores.iter_mut().for_each(|s| *s *= inv);
        scores
    }
}

/// [`RandomForest`] as read, before its structure is checked.
#[derive(Deserialize)]
struct RandomForestData {
    n_classes: usize,
    n_features: usize,
    trees: Vec<Tree>,
    oob_accuracy: Option<f64>,
}

impl TryFrom<RandomForestData> for RandomForest {
    type Error = String;

    fn try_from(d: RandomForestData) -> std::result::Result<Self, String> {
        let c = d.n_classes;
        if c < 2 || d.n_features == 0 || d.trees.is_empty() {
            return Err(format!(
                "random forest with {c} classes, {} features and {} trees",
                d.n_features,
                d.trees.len()
            ));
        }
        for (t, tree) in d.trees.iter().enumerate() {
            let bad = |what: &str| format!("random forest tree {t}: {what}");
            if tree.nodes.is_empty() {
                return Err(bad("no nodes"));
            }
            if tree.leaf_counts.len() % c != 0 {
                return Err(bad("leaf counts are not whole rows"));
            }
            let count_rows = tree.leaf_counts.len() / c;
            if tree.leaf_counts.chunks_exact(c).any(|row| row.iter().all(|&n| n == 0)) {
                return Err(bad("a leaf has no samples"));
            }
            for (i, node) in tree.nodes.iter().enumerate() {
                let p = node.payload as usize;
                if node.feature == LEAF {
                    if p >= c + count_rows {
                        return Err(bad(&format!("leaf {i} points past the leaf counts")));
                    }
                } else if node.feature as usize >= d.n_features
                    || !node.threshold.is_finite()
                    || p <= i
                    || p + 1 >= tree.nodes.len()
                {
                    // Children after their parent: every walk from the root ends at a leaf.
                    return Err(bad(&format!("split {i} is malformed")));
                }
            }
        }
        Ok(RandomForest {
            n_classes: c,
            n_features: d.n_features,
            trees: d.trees,
            oob_accuracy: d.oob_accuracy,
        })
    }
}

#[cfg(test)]
mod tests;
