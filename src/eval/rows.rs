//! Several evaluations on the same frames and the same folds at once. Every split's codebooks
//! and codes are learned once and shared by the rows that use them (Table I's six rows need
//! one BSP codebook per split, not six), and every row sees the same item-level folds.

use super::folds::{item_folds, split};
use super::{label_indices, run_split, split_seed};
use crate::classifier::choice::ClassifierSettings;
use crate::dataset::FrameRecord;
use crate::encoding::{Codebook, LlcParams};
use crate::error::{Error, Result};
use crate::fusion::{
    block_layout, fit_descriptor_codebook, fuse, local_code, Block, BlockSet, BspEncoding,
    CodebookSettings, Descriptor, LocalCodes,
};
use crate::scaler::MinMaxScaler;
use crate::tune::{tuned_split, TuneChoice, TuneProblem, TunedSplit};
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// One evaluation: which blocks, how their codebooks are learned, which classifier.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowSettings {
    pub blocks: BlockSet,
    pub classifier: ClassifierSettings,
    pub codebook: CodebookSettings,
}

/// The fold of every item in each repeat, shared by all rows (and all sensors: the folds are
/// dealt over the items of every frame given, so a sensor's subset keeps them).
#[derive(Clone, Debug, PartialEq)]
pub struct SharedFolds {
    pub folds: usize,
    /// The seed of the folds and of every split's codebooks and classifier.
    pub seed: u64,
    per_repeat: Vec<BTreeMap<String, usize>>,
}

impl SharedFolds {
    /// Stratified item folds of `frames` for repeats `0..repeats`, seeded as `eval` seeds them.
    pub fn new(frames: &[FrameRecord], folds: usize, repeats: usize, seed: u64) -> Result<Self> {
        if repeats == 0 {
            return Err(Error::parameter("`repeats` must be at least 1"));
        }
        // One row per item, so that an item's frame count does not matter.
        let mut items: BTreeMap<&str, &str> = BTreeMap::new();
        for f in frames {
            if let Some(other) = items.insert(&f.item, &f.category) {
                if other != f.category {
                    return Err(Error::input(format!(
                        "item `{}` appears in two categories ({other}, {})",
                        f.item, f.category
                    )));
                }
            }
        }
        let names: Vec<String> = items.keys().map(|s| s.to_string()).collect();
        let (_, y) = label_indices(items.values().copied());
        let per_repeat = (0..repeats)
            .map(|r| {
                let fold_of = item_folds(&names, &y, folds, split_seed(seed, r, None))?;
                Ok(names.iter().cloned().zip(fold_of).collect())
            })
            .collect::<Result<_>>()?;
        Ok(SharedFolds { folds, seed, per_repeat })
    }

    pub fn repeats(&self) -> usize {
        self.per_repeat.len()
    }

    /// The fold of every frame in repeat `r`.
    pub fn of_frames(&self, frames: &[FrameRecord], r: usize) -> Vec<usize> {
        frames.iter().map(|f| self.per_repeat[r][&f.item]).collect()
    }

    /// A checksum of repeat `r`'s (item, fold) pairs: rows with equal fingerprints were
    /// evaluated on the same folds.
    pub fn fingerprint(&self, r: usize) -> u32 {
        let mut h = crc32fast::Hasher::new();
        for (item, fold) in &self.per_repeat[r] {
            h.update(item.as_bytes());
            h.update(&[0]);
            h.update(&(*fold as u64).to_le_bytes());
        }
        h.finalize()
    }
}

/// One repeat of one row: the test labels and predictions of each fold, label indices into
/// the frames' sorted categories.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RepeatOutcome {
    pub labels: Vec<String>,
    pub folds_fingerprint: u32,
    /// Classifier input dimensions.
    pub dims: usize,
    /// (truth, predicted) of every fold, in fold order.
    pub splits: Vec<(Vec<usize>, Vec<usize>)>,
    /// What `--tune` chose in every fold, in fold order (empty without `--tune`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tuned: Vec<TuneChoice>,
}

/// Where [`evaluate_rows`] spent its time (seconds): learning codebooks, encoding frames, and
/// fitting and applying each classifier kind (summed over rows that ran side by side).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EvalTimings {
    pub codebooks: f64,
    pub codes: f64,
    pub classifiers: BTreeMap<String, f64>,
}

impl EvalTimings {
    pub fn add(&mut self, other: &EvalTimings) {
        self.codebooks += other.codebooks;
        self.codes += other.codes;
        for (k, v) in &other.classifiers {
            *self.classifiers.entry(k.clone()).or_default() += v;
        }
    }
}

/// One row's result on one split: input dimensions, truth, predictions, seconds taken, and
/// what tuning chose.
type RowSplit = (usize, Vec<usize>, Vec<usize>, f64, Option<TuneChoice>);

/// A codebook: descriptors, atoms, sample size. Rows with equal keys share it.
type CodebookKey = (Descriptor, usize, usize);
/// A code: its codebook, the encoding and the LLC settings.
type CodeKey = (CodebookKey, BspEncoding, String);

fn code_keys(row: &RowSettings) -> Vec<(Block, CodeKey)> {
    let c = &row.codebook;
    let llc = |p: &LlcParams| format!("{p:?}");
    let mut keys = Vec::new();
    if row.blocks.contains(Block::Bsp) {
        keys.push((Block::Bsp, ((Descriptor::Bsp, c.atoms, c.sample), c.encoding, llc(&c.llc))));
    }
    if row.blocks.contains(Block::Finddd) {
        let book = (Descriptor::Finddd, c.finddd_atoms, c.finddd_sample);
        keys.push((Block::Finddd, (book, BspEncoding::Bof, String::new())));
    }
    keys
}

/// How many splits' codes may be held at once (one split's codes, for the whole plan's
/// rows, take about 12 MB per thousand frames).
const SPLITS_AHEAD: usize = 3;

/// Evaluates every `rows[i]` on the repeats `todo[i]` lists, calling `done(i, r, outcome)` as
/// each repeat finishes (so that a caller can keep it), with codebooks and codes learned once
/// per split for all rows. `bar` advances by one per (row, fold).
///
/// Every (split, row) fit is a task of its own, started as soon as its split's codes are
/// ready, while the next splits' codebooks are learned: k-means is only partly parallel and a
/// split's slowest rows would leave cores idle, so the work of up to [`SPLITS_AHEAD`] splits
/// overlaps. Every split keeps its own seed, so results do not depend on this schedule.
pub fn evaluate_rows(
    frames: &[FrameRecord],
    rows: &[RowSettings],
    folds: &SharedFolds,
    todo: &[BTreeSet<usize>],
    bar: &ProgressBar,
    mut done: impl FnMut(usize, usize, RepeatOutcome) -> Result<()> + Send,
) -> Result<EvalTimings> {
    assert_eq!(rows.len(), todo.len(), "one repeat list per row");
    for row in rows {
        row.classifier.check()?;
        row.codebook.llc.clone().check()?;
    }
    let (labels, y) = label_indices(frames.iter().map(|f| f.category.as_str()));
    let items: Vec<String> = frames.iter().map(|f| f.item.clone()).collect();
    let repeats: BTreeSet<usize> = todo.iter().flatten().copied().collect();
    // Every split to run, in order (a repeat's folds one after another), with its rows.
    let mut splits = Vec::new();
    for &r in &repeats {
        let active: Vec<usize> = (0..rows.len()).filter(|&i| todo[i].contains(&r)).collect();
        let fold_of = folds.of_frames(frames, r);
        for k in 0..folds.folds {
            let (train, test) = split(&fold_of, k, Some(&items));
            if train.is_empty() || test.is_empty() {
                return Err(Error::input(format!("fold {k} leaves no training or no test frame")));
            }
            let seed = split_seed(folds.seed, r, Some(k));
            splits.push(Split { repeat: r, train, test, seed, active: active.clone() });
        }
    }
    let fits: Vec<Mutex<Vec<Option<Result<RowSplit>>>>> =
        splits.iter().map(|s| Mutex::new(s.active.iter().map(|_| None).collect())).collect();
    let left: Vec<AtomicUsize> = splits.iter().map(|s| AtomicUsize::new(s.active.len())).collect();
    let timings = Mutex::new(EvalTimings::default());
    let classes = labels.len();
    let mut repeats_done = Finished { next: 0, labels: &labels, folds };
    rayon::scope(|scope| -> Result<()> {
        for (n, s) in splits.iter().enumerate() {
            if n >= SPLITS_AHEAD {
                wait_until(|| left[n - SPLITS_AHEAD].load(Ordering::Acquire) == 0);
            }
            repeats_done.collect(&splits, &fits, &left, rows, &timings, &mut done)?;
            let mut spent = EvalTimings::default();
            let active = s.active.iter().map(|&i| &rows[i]);
            let codes = Arc::new(split_codes(frames, &s.train, active, s.seed, &mut spent)?);
            lock(&timings).add(&spent);
            for (slot, &i) in s.active.iter().enumerate() {
                let (codes, y, fits, left) = (Arc::clone(&codes), &y, &fits[n], &left[n]);
                scope.spawn(move |_| {
                    let fit = run_row(frames, &rows[i], y, classes, s, &codes);
                    lock(fits)[slot] = Some(fit);
                    left.fetch_sub(1, Ordering::Release);
                    bar.inc(1);
                });
            }
        }
        Ok(())
    })?;
    repeats_done.collect(&splits, &fits, &left, rows, &timings, &mut done)?;
    Ok(timings.into_inner().unwrap_or_else(|e| e.into_inner()))
}

/// Locks `m`, also after a panic elsewhere (the data are plain results).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs other tasks of the pool (or naps) until `ready()`.
fn wait_until(ready: impl Fn() -> bool) {
    while !ready() {
        if !matches!(rayon::yield_now(), Some(rayon::Yield::Executed)) {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }
}

/// Hands finished repeats to the caller, in order.
struct Finished<'a> {
    /// First split not handed over yet.
    next: usize,
    labels: &'a [String],
    folds: &'a SharedFolds,
}

impl Finished<'_> {
    /// Every repeat whose splits have all finished, from the first not yet handed over.
    fn collect(
        &mut self,
        splits: &[Split],
        fits: &[Mutex<Vec<Option<Result<RowSplit>>>>],
        left: &[AtomicUsize],
        rows: &[RowSettings],
        timings: &Mutex<EvalTimings>,
        done: &mut impl FnMut(usize, usize, RepeatOutcome) -> Result<()>,
    ) -> Result<()> {
        let k = self.folds.folds;
        while self.next + k <= splits.len()
            && left[self.next..self.next + k].iter().all(|l| l.load(Ordering::Acquire) == 0)
        {
            let first = &splits[self.next];
            let mut outcomes: Vec<RepeatOutcome> = first
                .active
                .iter()
                .map(|_| RepeatOutcome {
                    labels: self.labels.to_vec(),
                    folds_fingerprint: self.folds.fingerprint(first.repeat),
                    dims: 0,
                    splits: Vec::new(),
                    tuned: Vec::new(),
                })
                .collect();
            for split in &fits[self.next..self.next + k] {
                let results = std::mem::take(&mut *lock(split));
                for ((outcome, fit), &i) in outcomes.iter_mut().zip(results).zip(&first.active) {
                    let (dims, truth, predicted, seconds, tuned) =
                        fit.expect("a finished split has every row's fit")?;
                    outcome.tuned.extend(tuned);
                    let kind = rows[i].classifier.kind.name().to_string();
                    *lock(timings).classifiers.entry(kind).or_default() += seconds;
                    outcome.dims = dims;
                    outcome.splits.push((truth, predicted));
                }
            }
            for (&i, outcome) in first.active.iter().zip(outcomes) {
                done(i, first.repeat, outcome)?;
            }
            self.next += k;
        }
        Ok(())
    }
}

/// One (repeat, fold) split: its frames, seed, and the rows that still need it.
struct Split {
    repeat: usize,
    train: Vec<usize>,
    test: Vec<usize>,
    seed: u64,
    active: Vec<usize>,
}

/// `row` on split `s`, on the split's `codes`.
fn run_row(
    frames: &[FrameRecord],
    row: &RowSettings,
    y: &[usize],
    classes: usize,
    s: &Split,
    codes: &BTreeMap<CodeKey, Vec<Vec<f32>>>,
) -> Result<RowSplit> {
    let start = Instant::now();
    let keys = code_keys(row);
    let code = |f: usize, block: Block| {
        keys.iter().find(|(b, _)| *b == block).map(|(_, key)| &codes[key][f][..])
    };
    let fused = |rows_of: &[usize]| {
        let v: Vec<Vec<f64>> = rows_of
            .iter()
            .map(|&f| {
                let local = LocalCodes { bsp: code(f, Block::Bsp), finddd: code(f, Block::Finddd) };
                fuse(&row.blocks, &frames[f], &local)
            })
            .collect();
        crate::classifier::Samples::from_rows(&v)
    };
    let (raw_train, raw_test) = (fused(&s.train), fused(&s.test));
    let scaler = MinMaxScaler::fit(&raw_train)?;
    let (x_train, x_test) = (scaler.transform(&raw_train)?, scaler.transform(&raw_test)?);
    let first = s.train[0];
    let local = LocalCodes { bsp: code(first, Block::Bsp), finddd: code(first, Block::Finddd) };
    let layout = block_layout(&row.blocks, &frames[first], &local);
    let items: Vec<&str> = s.train.iter().map(|&f| frames[f].item.as_str()).collect();
    let test_items: BTreeSet<&str> = s.test.iter().map(|&f| frames[f].item.as_str()).collect();
    let y_train: Vec<usize> = s.train.iter().map(|&f| y[f]).collect();
    let problem = TuneProblem {
        x: &raw_train,
        layout: &layout,
        y: &y_train,
        n_classes: classes,
        items: &items,
        outer_test_items: &test_items,
    };
    let TunedSplit { classifier, x_train, x_test, choice } =
        tuned_split(&row.classifier, &problem, s.seed, (x_train, x_test))?;
    let lengths: Vec<usize> = layout.iter().map(|(_, l)| *l).collect();
    let xy = (&x_train, &s.train[..]);
    let predicted = run_split(&classifier, s.seed, xy, &lengths, &x_test, y, classes)?;
    let truth = s.test.iter().map(|&f| y[f]).collect();
    Ok((x_train.cols(), truth, predicted, start.elapsed().as_secs_f64(), choice))
}

/// Every code the rows need for one split, for every frame: codebooks learned on the
/// training frames with the split's seed.
fn split_codes<'a>(
    frames: &[FrameRecord],
    train: &[usize],
    rows: impl Iterator<Item = &'a RowSettings>,
    seed: u64,
    timings: &mut EvalTimings,
) -> Result<BTreeMap<CodeKey, Vec<Vec<f32>>>> {
    let mut wanted: BTreeMap<CodeKey, LlcParams> = BTreeMap::new();
    for row in rows {
        for (_, key) in code_keys(row) {
            wanted.insert(key, row.codebook.llc.clone());
        }
    }
    let training: Vec<&FrameRecord> = train.iter().map(|&i| &frames[i]).collect();
    let mut books: BTreeMap<CodebookKey, Codebook> = BTreeMap::new();
    let mut codes = BTreeMap::new();
    for (key, llc) in wanted {
        let (book_key, encoding, _) = &key;
        let (d, atoms, sample) = *book_key;
        if !books.contains_key(book_key) {
            let start = Instant::now();
            let book = fit_descriptor_codebook(&training, d, atoms, sample, seed)?;
            books.insert(*book_key, book);
            timings.codebooks += start.elapsed().as_secs_f64();
        }
        let start = Instant::now();
        let book = &books[book_key];
        let llc = llc.check()?;
        let per_frame: Vec<Vec<f32>> = frames
            .par_iter()
            .map(|f| local_code(book, d, *encoding, &llc, f))
            .collect::<Result<_>>()?;
        codes.insert(key, per_frame);
        timings.codes += start.elapsed().as_secs_f64();
    }
    Ok(codes)
}
