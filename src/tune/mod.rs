//! Model selection (`--tune`): an inner item-level cross-validation on the training rows of
//! one outer split chooses the SVM's C (and the RBF's gamma) on a log2 grid and a weight per
//! block of the fused vector.
//!
//! - **Grid** (LIBSVM's `grid.py` steps of 2^2, centred on the defaults instead of spanning
//!   `grid.py`'s whole range): C = C0 * 2^{-4,-2,0,2,4,6}, gamma = gamma0 * 2^{-6,-4,-2,0,2},
//!   C0 = `--c` (10), gamma0 = `--gamma` or 10 / D. For D = 539 that is C in 2^{-0.7..9.3}
//!   and gamma in 2^{-11.7..-3.7}, inside `grid.py`'s C = 2^{-5..15}, gamma = 2^{3..-15}. The
//!   defaults are on the grid, so the choice never scores below them in the inner CV.
//!   gamma0 is stated for unit weights; with weights it scales as 10 / D does, by
//!   D / sum_b w_b^2 D_b (D_b the block's columns), so that dropping a block does not also
//!   narrow the kernel. The choice reports the gamma applied to the weighted vectors.
//! - **Block weights**: a multiplier per block applied after min-max scaling, so that the RBF
//!   kernel becomes `exp(-gamma sum_b w_b^2 d_b)`, `d_b` the block's squared distance. They
//!   are searched by coordinate ascent on {0, 0.25, 0.5, 1, 1.5, 2} (one block at a time,
//!   the others fixed; 2 sweeps) at the grid's C and gamma, then the grid is searched again
//!   with the weights fixed. A single block gets no weight (it would only rescale gamma).
//! - **The defaults win unless clearly beaten**: the best point replaces them only when its
//!   inner accuracy exceeds theirs by `min_gain_se` (1) standard errors,
//!   `sqrt(p (1 - p) / n)` over the `n` inner validation rows. Measured 2026-12-22 on
//!   144-frame training sets (`docs/robustness.md`): without the rule, tuning lowered the
//!   fused same-condition accuracy from 61.1% to 58.5%.
//! - **Ties** (equal inner accuracy) go to the point nearest the defaults: the fewest grid
//!   steps from C0 and gamma0, the weight nearest 1, then the smaller value. The search is
//!   deterministic.
//! - **Inner folds** split the outer training rows by item (`--tune-folds`, 3), dealt with
//!   the outer split's seed; [`check_inner_folds`] refuses any inner split that holds a frame
//!   of an outer test item. The scaler is fitted on each inner training part. The BSP
//!   codebook is not relearned: it is learned once per outer split on the outer training
//!   frames (unsupervised, it sees no outer test item) and the inner CV reuses its codes.
//! - **Speed**: per inner fold, the per-block squared distances (or dot products, for the
//!   linear SVM) of the scaled rows are computed once; every candidate's kernel is a weighted
//!   sum of them, and the SVM trains on the precomputed kernel
//!   ([`crate::classifier::svm::fit_precomputed`]).
//!
//! RF and GP classifiers are refused: a forest is invariant to feature scales (only weight 0
//! would change it) and the GPs' own hyper-parameters are not searched here.

mod gram;
mod search;

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

pub use gram::{Candidate, FoldKernels, KernelKind};
pub use search::{tune, TuneProblem};

/// How `--tune` searches (see the module documentation for the defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TuneSettings {
    /// Inner folds, split by item.
    pub folds: usize,
    /// C = C0 * 2^step for each step.
    pub c_steps: Vec<i32>,
    /// gamma = gamma0 * 2^step for each step (RBF only).
    pub gamma_steps: Vec<i32>,
    /// The weights a block may take.
    pub weights: Vec<f64>,
    /// Coordinate-ascent sweeps over the blocks.
    pub sweeps: usize,
    /// The defaults are kept unless the best point beats them in the inner cross-validation
    /// by at least this many standard errors of the defaults' inner accuracy,
    /// `sqrt(p (1 - p) / n)` (the "one-standard-error rule" of Hastie, Tibshirani and
    /// Friedman, ESL 7.10, in its simplest form): on small training sets the inner
    /// accuracies differ by noise, and a choice made from noise scores below the defaults.
    #[serde(default = "default_min_gain_se")]
    pub min_gain_se: f64,
}

fn default_min_gain_se() -> f64 {
    1.0
}

impl Default for TuneSettings {
    fn default() -> Self {
        TuneSettings {
            folds: 3,
            c_steps: vec![-4, -2, 0, 2, 4, 6],
            gamma_steps: vec![-6, -4, -2, 0, 2],
            weights: vec![0.0, 0.25, 0.5, 1.0, 1.5, 2.0],
            sweeps: 2,
            min_gain_se: default_min_gain_se(),
        }
    }
}

impl TuneSettings {
    /// Checks the settings once: at least 2 inner folds, non-empty grids holding the
    /// defaults (step 0, weight 1), weights finite and >= 0.
    pub fn check(&self) -> Result<()> {
        if self.folds < 2 {
            return Err(Error::parameter(format!(
                "`tune_folds` {} must be at least 2",
                self.folds
            )));
        }
        if !self.c_steps.contains(&0) || !self.gamma_steps.contains(&0) {
            return Err(Error::parameter("the tuning grid must hold the default C and gamma"));
        }
        if !(self.min_gain_se.is_finite() && self.min_gain_se >= 0.0) {
            return Err(Error::parameter("the tuning's minimum gain must be finite and >= 0"));
        }
        if !self.weights.contains(&1.0)
            || self.weights.iter().any(|w| !(w.is_finite() && *w >= 0.0))
        {
            return Err(Error::parameter("tuning weights must be finite, >= 0 and include 1"));
        }
        Ok(())
    }

    /// The grid in words, for reports: `C = 10 * 2^{-4,-2,...}, gamma = ...`; `gamma0` names
    /// the width searched and its centre (`("gamma", "0.0168")`, `("width", "1")`).
    pub fn describe(&self, c0: f64, gamma0: Option<(&str, &str)>) -> String {
        let steps = |s: &[i32]| s.iter().map(i32::to_string).collect::<Vec<_>>().join(",");
        let weights = self.weights.iter().map(f64::to_string).collect::<Vec<_>>().join(", ");
        let mut out = format!("C = {c0} * 2^{{{}}}", steps(&self.c_steps));
        if let Some((name, g)) = gamma0 {
            out += &format!(", {name} = {g} * 2^{{{}}}", steps(&self.gamma_steps));
        }
        out + &format!(
            ", block weights in {{{weights}}} ({} sweeps), {} inner folds by item; the defaults \
             kept unless beaten by {} standard error(s)",
            self.sweeps, self.folds, self.min_gain_se
        )
    }
}

/// A multiplier per block of the fused vector, applied to the scaled vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlockWeights {
    /// Block names in column order (`B`, `L`, `S`, `T`, `F`; `table` for a feature table).
    pub names: Vec<String>,
    /// Columns of each block.
    pub lengths: Vec<usize>,
    pub weights: Vec<f64>,
}

impl BlockWeights {
    /// Weight 1 for every block.
    pub fn ones(layout: &[(String, usize)]) -> BlockWeights {
        BlockWeights {
            names: layout.iter().map(|(n, _)| n.clone()).collect(),
            lengths: layout.iter().map(|(_, l)| *l).collect(),
            weights: vec![1.0; layout.len()],
        }
    }

    /// Columns in all.
    pub fn dims(&self) -> usize {
        self.lengths.iter().sum()
    }

    /// Multiplies every block of `row` by its weight. Panics when the length differs.
    ///
    /// ```
    /// use clothsort::tune::BlockWeights;
    /// let w = BlockWeights { names: vec!["L".into(), "S".into()], lengths: vec![2, 1], weights: vec![0.5, 2.0] };
    /// let mut row = [1.0, 0.4, 0.25];
    /// w.apply_row(&mut row);
    /// assert_eq!(row, [0.5, 0.2, 0.5]);
    /// ```
    pub fn apply_row(&self, row: &mut [f64]) {
        assert_eq!(row.len(), self.dims(), "block weights for {} columns", self.dims());
        let mut start = 0;
        for (&len, &w) in self.lengths.iter().zip(&self.weights) {
            for v in &mut row[start..start + len] {
                *v *= w;
            }
            start += len;
        }
    }

    /// `x` with every row weighted.
    pub fn apply(&self, x: &crate::classifier::Samples) -> crate::classifier::Samples {
        let mut data = x.data().to_vec();
        for row in data.chunks_exact_mut(x.cols().max(1)) {
            self.apply_row(row);
        }
        crate::classifier::Samples::new(x.rows(), x.cols(), data)
    }

    /// `L=1 S=0.5 ...`.
    pub fn describe(&self) -> String {
        let parts: Vec<String> =
            self.names.iter().zip(&self.weights).map(|(n, w)| format!("{n}={w}")).collect();
        parts.join(" ")
    }
}

/// What one tuning chose, and how well it did in the inner cross-validation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TuneChoice {
    pub c: f64,
    /// The RBF's gamma on the weighted vectors, or the averaged kernels' width
    /// ([`crate::classifier::choice::Fusion::AverageKernels`]); `None` for the linear SVM.
    pub gamma: Option<f64>,
    pub weights: BlockWeights,
    /// Inner CV accuracy of the choice (every inner validation row pooled).
    pub inner_accuracy: f64,
    /// Inner CV accuracy of the defaults (C0, gamma0, every weight 1).
    pub default_accuracy: f64,
    /// The best point found did not beat the defaults by
    /// [`TuneSettings::min_gain_se`] standard errors, so the defaults were kept.
    #[serde(default)]
    pub kept_defaults: bool,
    /// The grid searched, with its centre.
    pub settings: TuneSettings,
    pub c0: f64,
    pub gamma0: Option<f64>,
    /// Candidates evaluated (each on every inner fold).
    pub candidates: usize,
    /// The candidates were averaged kernels: `gamma` is their width, the weights weigh the
    /// kernels.
    #[serde(default)]
    pub averaged: bool,
}

impl TuneChoice {
    /// What `gamma` is: `gamma` of the concatenated kernel or `width` of the averaged ones.
    pub fn width_name(&self) -> &'static str {
        if self.averaged {
            "width"
        } else {
            "gamma"
        }
    }
}

impl TuneChoice {
    /// `base` with the chosen C and gamma, no longer tuning (what trains the final model on
    /// the rows weighted by [`Self::weights`]).
    pub fn apply(
        &self,
        base: &crate::classifier::choice::ClassifierSettings,
    ) -> crate::classifier::choice::ClassifierSettings {
        let mut s = base.clone();
        s.c = self.c;
        if base.averages_kernels() {
            s.fusion = crate::classifier::choice::Fusion::AverageKernels {
                width: self.gamma.expect("an RBF choice has a width"),
                weights: Some(self.weights.weights.clone()),
            };
        } else {
            s.gamma = self.gamma.or(base.gamma);
        }
        s.tune = None;
        s
    }

    /// Whether the weights multiply the scaled rows (the concatenated kernels) rather than
    /// weigh the averaged kernels inside the classifier.
    pub fn weights_rows(base: &crate::classifier::choice::ClassifierSettings) -> bool {
        !base.averages_kernels()
    }
}

/// One outer split's classifier with `classifier.tune` applied: when it asks for tuning, the
/// inner cross-validation on `problem` (the split's raw training rows) chooses C, gamma and
/// block weights, which then weight the scaled `x_train` and `x_test`; otherwise they pass
/// through as they are. Shared by `eval`'s rows and `robustness`, so both tune alike.
pub fn tuned_split(
    classifier: &crate::classifier::choice::ClassifierSettings,
    problem: &TuneProblem,
    seed: u64,
    (x_train, x_test): (crate::classifier::Samples, crate::classifier::Samples),
) -> Result<TunedSplit> {
    match &classifier.tune {
        None => Ok(TunedSplit { classifier: classifier.clone(), x_train, x_test, choice: None }),
        Some(t) => {
            let c = tune(problem, classifier, t, seed)?;
            let (x_train, x_test) = if TuneChoice::weights_rows(classifier) {
                (c.weights.apply(&x_train), c.weights.apply(&x_test))
            } else {
                (x_train, x_test)
            };
            Ok(TunedSplit { classifier: c.apply(classifier), x_train, x_test, choice: Some(c) })
        }
    }
}

/// What [`tuned_split`] gives: the settings to fit, the (weighted) rows, and the choice.
pub struct TunedSplit {
    pub classifier: crate::classifier::choice::ClassifierSettings,
    pub x_train: crate::classifier::Samples,
    pub x_test: crate::classifier::Samples,
    pub choice: Option<TuneChoice>,
}

/// Checks an inner fold assignment of the outer training rows (`inner[r]` the inner fold of
/// row `r`, whose item is `items[r]`): no row of any inner training or validation part may
/// be a frame of an outer test item, and no item may be on both sides of an inner split.
///
/// ```
/// use clothsort::tune::check_inner_folds;
/// use std::collections::BTreeSet;
/// let test: BTreeSet<&str> = ["t1"].into();
/// assert!(check_inner_folds(&["a", "a", "b"], &[0, 0, 1], 2, &test).is_ok());
/// assert!(check_inner_folds(&["a", "t1", "b"], &[0, 0, 1], 2, &test).is_err());
/// ```
pub fn check_inner_folds(
    items: &[&str],
    inner: &[usize],
    folds: usize,
    outer_test_items: &BTreeSet<&str>,
) -> Result<()> {
    assert_eq!(items.len(), inner.len(), "one inner fold per row");
    for k in 0..folds {
        let side = |val: bool| -> BTreeSet<&str> {
            (0..items.len()).filter(|&r| (inner[r] == k) == val).map(|r| items[r]).collect()
        };
        let (train, val) = (side(false), side(true));
        for (part, set) in [("training", &train), ("validation", &val)] {
            if let Some(item) = set.intersection(outer_test_items).next() {
                return Err(Error::input(format!(
                    "tuning leak: inner fold {k}'s {part} part holds outer test item `{item}`"
                )));
            }
        }
        if let Some(item) = train.intersection(&val).next() {
            return Err(Error::input(format!(
                "tuning leak: item `{item}` is on both sides of inner fold {k}"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
