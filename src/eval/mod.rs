//! The paper's protocol: k-fold cross-validation split by garment item (or by row for a
//! feature table), repeated with fresh folds; codebook, scaler and classifier are learned on
//! the training folds of each split only.

pub mod folds;
pub mod report;
pub mod rows;

use crate::classifier::choice::ClassifierSettings;
use crate::classifier::{Classifier, Samples};
use crate::dataset::{FeatureTable, FrameRecord};
use crate::error::{Error, Result};
use crate::fusion::{BlockSet, CodebookSettings};
use crate::progress::progress_bar;
use crate::scaler::MinMaxScaler;
use folds::{row_folds, split};
pub use report::EvalReport;
pub use rows::{evaluate_rows, EvalTimings, RepeatOutcome, RowSettings, SharedFolds};

/// What to evaluate and how.
#[derive(Clone, Debug)]
pub struct EvalSettings {
    pub blocks: BlockSet,
    pub classifier: ClassifierSettings,
    pub codebook: CodebookSettings,
    pub folds: usize,
    pub repeats: usize,
    pub seed: u64,
}

impl Default for EvalSettings {
    /// L-S-T-B with SVM RBF, 5 folds repeated 10 times: the paper's protocol.
    fn default() -> Self {
        EvalSettings {
            blocks: BlockSet::all(),
            classifier: ClassifierSettings::default(),
            codebook: CodebookSettings::default(),
            folds: 5,
            repeats: 10,
            seed: 0,
        }
    }
}

/// The sorted labels and every row's label index.
pub fn label_indices<'a>(names: impl Iterator<Item = &'a str>) -> (Vec<String>, Vec<usize>) {
    let names: Vec<&str> = names.collect();
    let mut labels: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    labels.sort();
    labels.dedup();
    let y = names.iter().map(|n| labels.binary_search_by(|l| l.as_str().cmp(n)).unwrap()).collect();
    (labels, y)
}

/// Seed of repeat `r`'s folds (`k = None`) and of split `(r, k)` (codebook, forest): distinct
/// streams for distinct arguments. Public so that a split can be recomputed on its own.
pub fn split_seed(seed: u64, r: usize, k: Option<usize>) -> u64 {
    let mix = |mut z: u64| {
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let k = k.map_or(0, |k| k as u64 + 1);
    mix(mix(mix(seed) ^ r as u64) ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Item-level cross-validation on frame records.
pub fn evaluate_frames(frames: &[FrameRecord], s: &EvalSettings, show: bool) -> Result<EvalReport> {
    s.classifier.check()?;
    check_repeats(s)?;
    let folds = SharedFolds::new(frames, s.folds, s.repeats, s.seed)?;
    let row = RowSettings {
        blocks: s.blocks.clone(),
        classifier: s.classifier.clone(),
        codebook: s.codebook.clone(),
    };
    let (labels, _) = label_indices(frames.iter().map(|f| f.category.as_str()));
    let mut report = EvalReport::new(labels, &s.blocks.name(), s.classifier.kind.name());
    let bar = progress_bar(s.folds * s.repeats, "splits", show);
    let todo = [(0..s.repeats).collect()];
    evaluate_rows(frames, &[row], &folds, &todo, &bar, |_, r, outcome| {
        report.add_repeat(r, &outcome);
        Ok(())
    })?;
    bar.finish_and_clear();
    Ok(report)
}

/// Cross-validation on a feature table: its `fold` column when it has one (then one
/// repeat), else stratified row folds.
pub fn evaluate_table(t: &FeatureTable, s: &EvalSettings, show: bool) -> Result<EvalReport> {
    s.classifier.check()?;
    check_repeats(s)?;
    let (labels, y) = label_indices(t.labels.iter().map(String::as_str));
    let mut report = EvalReport::new(labels, "table", s.classifier.kind.name());
    report.dims = t.x.cols();
    let given = t.folds.clone();
    let (n_folds, repeats) = match &given {
        Some(f) => (f.iter().max().map_or(0, |m| m + 1), 1),
        None => (s.folds, s.repeats),
    };
    if n_folds < 2 {
        return Err(Error::input("the table's `fold` column has fewer than 2 folds"));
    }
    let bar = progress_bar(n_folds * repeats, "splits", show);
    for r in 0..repeats {
        let fold_of = match &given {
            Some(f) => f.clone(),
            None => row_folds(&y, n_folds, split_seed(s.seed, r, None))?,
        };
        for k in 0..n_folds {
            let (train, test) = split(&fold_of, k, None);
            if train.is_empty() || test.is_empty() {
                return Err(Error::input(format!("fold {k} leaves no training or no test row")));
            }
            let raw_train = t.x.select(&train);
            let scaler = MinMaxScaler::fit(&raw_train)?;
            let x_train = scaler.transform(&raw_train)?;
            let x_test = scaler.transform(&t.x.select(&test))?;
            let seed = split_seed(s.seed, r, Some(k));
            let n_classes = report.labels.len();
            let (classifier, x_train, x_test) = match &s.classifier.tune {
                // A table's rows are its items; its columns one block.
                Some(tune) => {
                    let names: Vec<String> = (0..t.x.rows()).map(|i| format!("row{i}")).collect();
                    let items: Vec<&str> = train.iter().map(|&i| names[i].as_str()).collect();
                    let test_items = test.iter().map(|&i| names[i].as_str()).collect();
                    let layout = [("table".to_string(), t.x.cols())];
                    let y_train: Vec<usize> = train.iter().map(|&i| y[i]).collect();
                    let problem = crate::tune::TuneProblem {
                        x: &raw_train,
                        layout: &layout,
                        y: &y_train,
                        n_classes,
                        items: &items,
                        outer_test_items: &test_items,
                    };
                    let c = crate::tune::tune(&problem, &s.classifier, tune, seed)?;
                    // One block: its weight stays 1, nothing to apply.
                    let (xt, xv) = (x_train, x_test);
                    let settings = c.apply(&s.classifier);
                    report.tuned.push(c);
                    (settings, xt, xv)
                }
                None => (s.classifier.clone(), x_train, x_test),
            };
            let lengths = [x_train.cols()];
            let xy = (&x_train, &train[..]);
            let predicted = run_split(&classifier, seed, xy, &lengths, &x_test, &y, n_classes)?;
            let truth: Vec<usize> = test.iter().map(|&i| y[i]).collect();
            report.add_split(r, &truth, &predicted);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    Ok(report)
}

fn check_repeats(s: &EvalSettings) -> Result<()> {
    if s.repeats == 0 {
        return Err(Error::parameter("`repeats` must be at least 1"));
    }
    Ok(())
}

/// Trains `classifier` on one split's training rows (blocks of `lengths` columns) and
/// predicts its test rows (`robustness` runs its classifiers through here too, so that every
/// evaluation learns the same way).
pub(crate) fn run_split(
    classifier: &ClassifierSettings,
    seed: u64,
    (x_train, train): (&Samples, &[usize]),
    lengths: &[usize],
    x_test: &Samples,
    y: &[usize],
    n_classes: usize,
) -> Result<Vec<usize>> {
    let y_train: Vec<usize> = train.iter().map(|&i| y[i]).collect();
    // Every class must be present in training, or the classifier cannot learn it.
    let mut settings = classifier.clone();
    settings.seed = seed;
    let model = settings.fit(x_train, lengths, &y_train, n_classes)?;
    Ok((0..x_test.rows()).map(|i| model.predict(x_test.row(i))).collect())
}
