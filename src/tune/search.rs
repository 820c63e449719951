//! The inner cross-validation and the search over C, gamma and the block weights.

use super::gram::{Candidate, FoldKernels, KernelKind};
use super::{check_inner_folds, BlockWeights, TuneChoice, TuneSettings};
use crate::classifier::choice::{ClassifierKind, ClassifierSettings, Fusion};
use crate::classifier::svm::{fit_precomputed, SvmParams};
use crate::classifier::Samples;
use crate::error::{Error, Result};
use crate::eval::folds::item_folds;
use crate::scaler::MinMaxScaler;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;

/// The training part of one outer split, as the tuner sees it.
pub struct TuneProblem<'a> {
    /// Fused, unscaled training rows.
    pub x: &'a Samples,
    /// `(block name, columns)` in column order; the lengths add up to `x.cols()`.
    pub layout: &'a [(String, usize)],
    /// Labels in `0..n_classes`.
    pub y: &'a [usize],
    pub n_classes: usize,
    /// The item of every row: inner folds split by item.
    pub items: &'a [&'a str],
    /// The items of the outer split's test rows; none may appear among `items`.
    pub outer_test_items: &'a BTreeSet<&'a str>,
}

/// A point of the search: indices into the C steps, the gamma steps, and the weight of each
/// block.
type Point = (usize, usize, Vec<usize>);

/// Chooses C, gamma (RBF) and the block weights of `classifier` for `p` by inner
/// cross-validation (see the module documentation); `seed` deals the inner folds.
pub fn tune(
    p: &TuneProblem,
    classifier: &ClassifierSettings,
    s: &TuneSettings,
    seed: u64,
) -> Result<TuneChoice> {
    s.check()?;
    let kind = match classifier.kind {
        ClassifierKind::SvmRbf => KernelKind::Rbf,
        ClassifierKind::SvmLinear => KernelKind::Linear,
        other => {
            return Err(Error::parameter(format!(
                "`tune` chooses SVM parameters (svm-rbf, svm-linear), not {}'s",
                other.name()
            )))
        }
    };
    let dims: usize = p.layout.iter().map(|(_, l)| l).sum();
    assert_eq!(dims, p.x.cols(), "the block layout covers every column");
    let mut search = Search::new(p, kind, s, seed)?;
    search.averaged = classifier.averages_kernels();
    let c0 = classifier.c;
    // The width searched: the averaged kernels' `width`, or the concatenated kernel's gamma.
    let gamma0 = match &classifier.fusion {
        Fusion::AverageKernels { width, .. } if search.averaged => *width,
        _ => classifier.gamma.unwrap_or(10.0 / dims.max(1) as f64),
    };
    let gammas: Vec<i32> = if kind == KernelKind::Rbf { s.gamma_steps.clone() } else { vec![0] };
    search.values = Values {
        c: s.c_steps.iter().map(|&e| c0 * 2f64.powi(e)).collect(),
        gamma: gammas.iter().map(|&e| gamma0 * 2f64.powi(e)).collect(),
        multiclass: classifier.multiclass,
    };
    let centre = (
        s.c_steps.iter().position(|&e| e == 0).expect("checked"),
        gammas.iter().position(|&e| e == 0).expect("checked"),
    );
    let one = s.weights.iter().position(|&w| w == 1.0).expect("checked");
    let blocks = p.layout.len();
    let mut w = vec![one; blocks];

    let grid = |search: &mut Search, w: &[usize]| -> Result<(usize, usize)> {
        let points: Vec<Point> = (0..s.c_steps.len())
            .flat_map(|ci| (0..gammas.len()).map(move |gi| (ci, gi, w.to_vec())))
            .collect();
        search.evaluate(&points)?;
        // Ties: the fewest steps from the centre, then the smaller C, then the smaller gamma.
        let key = |&(ci, gi): &(usize, usize)| {
            let steps = s.c_steps[ci].abs() + gammas[gi].abs();
            (std::cmp::Reverse(search.score(&(ci, gi, w.to_vec()))), steps, ci, gi)
        };
        Ok(points.iter().map(|(ci, gi, _)| (*ci, *gi)).min_by_key(key).expect("a grid"))
    };
    let (mut ci, mut gi) = grid(&mut search, &w)?;
    if blocks > 1 {
        for _ in 0..s.sweeps {
            let before = w.clone();
            for b in 0..blocks {
                let points: Vec<Point> = (0..s.weights.len())
                    .map(|wi| {
                        let mut v = w.clone();
                        v[b] = wi;
                        (ci, gi, v)
                    })
                    .filter(|(_, _, v)| v.iter().any(|&wi| s.weights[wi] > 0.0))
                    .collect();
                search.evaluate(&points)?;
                // Ties: the weight nearest 1, then the smaller one.
                let key = |pt: &Point| {
                    let weight = s.weights[pt.2[b]];
                    let from_one = ((weight - 1.0).abs() * 1e9) as u64;
                    (std::cmp::Reverse(search.score(pt)), from_one, (weight * 1e9) as u64)
                };
                w = points.iter().min_by_key(|pt| key(pt)).expect("a weight").2.clone();
            }
            if w == before {
                break;
            }
        }
        (ci, gi) = grid(&mut search, &w)?;
    }

    let total = search.val_rows as f64;
    let defaults = (centre.0, centre.1, vec![one; blocks]);
    let default_accuracy = search.score(&defaults) as f64 / total;
    let best_accuracy = search.score(&(ci, gi, w.clone())) as f64 / total;
    let se = (default_accuracy * (1.0 - default_accuracy) / total).sqrt();
    let kept_defaults = best_accuracy - default_accuracy < s.min_gain_se * se;
    if kept_defaults {
        (ci, gi, w) = defaults;
    }
    let weights = BlockWeights {
        weights: w.iter().map(|&wi| s.weights[wi]).collect(),
        ..BlockWeights::ones(p.layout)
    };
    Ok(TuneChoice {
        c: search.values.c[ci],
        gamma: (kind == KernelKind::Rbf).then(|| search.gamma(gi, &w)),
        weights,
        inner_accuracy: search.score(&(ci, gi, w.clone())) as f64 / total,
        default_accuracy,
        kept_defaults,
        settings: s.clone(),
        c0,
        gamma0: (kind == KernelKind::Rbf).then_some(gamma0),
        candidates: search.scores.len(),
        averaged: search.averaged,
    })
}

/// The values at each grid index.
#[derive(Default)]
struct Values {
    c: Vec<f64>,
    gamma: Vec<f64>,
    multiclass: crate::classifier::svm::Multiclass,
}

/// One inner fold: its kernels and labels.
struct Fold {
    kernels: FoldKernels,
    y_train: Vec<usize>,
    y_val: Vec<usize>,
}

/// The inner folds and the scores found so far.
struct Search<'s> {
    folds: Vec<Fold>,
    weights: &'s [f64],
    values: Values,
    /// Columns of each block.
    lengths: Vec<usize>,
    n_classes: usize,
    val_rows: usize,
    /// Inner validation rows classified correctly, summed over the folds.
    scores: BTreeMap<Point, usize>,
    /// Candidates are averaged kernels (weights in the average, the grid over the width).
    averaged: bool,
}

impl<'s> Search<'s> {
    fn new(p: &TuneProblem, kind: KernelKind, s: &'s TuneSettings, seed: u64) -> Result<Self> {
        let k = s.folds;
        let mut items_of: BTreeMap<usize, BTreeSet<&str>> = BTreeMap::new();
        for (&item, &c) in p.items.iter().zip(p.y) {
            items_of.entry(c).or_default().insert(item);
        }
        if let Some((c, set)) = items_of.iter().find(|(_, set)| set.len() < k) {
            return Err(Error::parameter(format!(
                "`tune_folds` {k}: class {c} has only {} items in an outer training part \
                 (inner folds split by item)",
                set.len()
            )));
        }
        let names: Vec<String> = p.items.iter().map(|s| s.to_string()).collect();
        let inner = item_folds(&names, p.y, k, seed)?;
        check_inner_folds(p.items, &inner, k, p.outer_test_items)?;
        let mut ranges: Vec<Range<usize>> = Vec::new();
        let mut start = 0;
        for (_, len) in p.layout {
            ranges.push(start..start + len);
            start += len;
        }
        let folds = (0..k)
            .map(|f| {
                let (val, train): (Vec<usize>, Vec<usize>) =
                    (0..p.x.rows()).partition(|&r| inner[r] == f);
                let raw = p.x.select(&train);
                let scaler = MinMaxScaler::fit(&raw)?;
                let xt = scaler.transform(&raw)?;
                let xv = scaler.transform(&p.x.select(&val))?;
                Ok(Fold {
                    kernels: FoldKernels::new(kind, &xt, &xv, &ranges),
                    y_train: train.iter().map(|&r| p.y[r]).collect(),
                    y_val: val.iter().map(|&r| p.y[r]).collect(),
                })
            })
            .collect::<Result<Vec<Fold>>>()?;
        Ok(Search {
            folds,
            weights: &s.weights,
            values: Values::default(),
            lengths: p.layout.iter().map(|(_, l)| *l).collect(),
            n_classes: p.n_classes,
            val_rows: p.x.rows(),
            scores: BTreeMap::new(),
            averaged: false,
        })
    }

    /// The gamma of grid index `gi` at weights `w`: gamma0 is stated for unit weights, and
    /// scales with the weighted dimensions `sum_b w_b^2 len_b` as the default 10 / D scales
    /// with D, so that dropping or shrinking a block does not also narrow the kernel. The
    /// averaged kernels' width needs no such correction (each block has its own).
    fn gamma(&self, gi: usize, w: &[usize]) -> f64 {
        if self.averaged {
            return self.values.gamma[gi];
        }
        let weighted: f64 =
            w.iter().zip(&self.lengths).map(|(&wi, &l)| self.weights[wi].powi(2) * l as f64).sum();
        let dims: usize = self.lengths.iter().sum();
        self.values.gamma[gi] * dims as f64 / weighted
    }

    fn score(&self, point: &Point) -> usize {
        self.scores[point]
    }

    /// Scores every point not scored yet: per (gamma, weights), each fold's kernel is built
    /// once for all the C values.
    fn evaluate(&mut self, points: &[Point]) -> Result<()> {
        let mut groups: BTreeMap<(usize, Vec<usize>), Vec<usize>> = BTreeMap::new();
        for (ci, gi, w) in points {
            if !self.scores.contains_key(&(*ci, *gi, w.clone())) {
                groups.entry((*gi, w.clone())).or_default().push(*ci);
            }
        }
        for ((gi, w), cs) in groups {
            let plain: Vec<f64> = w.iter().map(|&wi| self.weights[wi]).collect();
            let w2: Vec<f64> = plain.iter().map(|w| w * w).collect();
            let gamma = self.gamma(gi, &w);
            let candidate = if self.averaged {
                Candidate::Averaged { width: gamma, w: &plain }
            } else {
                Candidate::Concatenated { gamma, w2: &w2 }
            };
            let mut correct = vec![0usize; cs.len()];
            for fold in &self.folds {
                let k_train = fold.kernels.train_kernel(&candidate);
                let k_val = fold.kernels.val_kernel(&candidate);
                for (slot, &ci) in cs.iter().enumerate() {
                    let params = SvmParams::new()
                        .c(self.values.c[ci])
                        .multiclass(self.values.multiclass)
                        .check()?;
                    let model = fit_precomputed(&params, &k_train, &fold.y_train, self.n_classes)?;
                    correct[slot] += (0..fold.kernels.n_val())
                        .into_par_iter()
                        .filter(|&v| model.predict(&k_val[v]) == fold.y_val[v])
                        .count();
                }
            }
            for (&ci, n) in cs.iter().zip(correct) {
                self.scores.insert((ci, gi, w.clone()), n);
            }
        }
        Ok(())
    }
}
