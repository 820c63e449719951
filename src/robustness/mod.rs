//! `clothsort robustness`: how well what is learned under one condition (a sensor model, a
//! noise level, a lens: the manifest's `sensor` column) recognises frames of another. For
//! each block set, a train-condition x test-condition matrix of accuracy.
//!
//! The folds are dealt by item once over every item of the manifest ([`SharedFolds`], as
//! `experiments` deals them) and shared by every cell: in each repeat and outer split, the
//! codebooks, scaler and classifier are learned on the training items' frames of the train
//! condition and tested on the test items' frames of every condition ([`condition_split`]
//! asserts that no test item is trained on, in any condition). One task per (repeat, split,
//! train condition) learns each codebook once, encodes each frame it needs once per
//! codebook, fits one classifier per block set and tests every condition with it. Features
//! are cached in `OUT/features` (an `extract` folder, shared in format with `experiments`),
//! finished tasks in `OUT/cells/`.
//!
//! Every classifier is fitted through [`crate::eval::run_split`] with the settings' own
//! [`ClassifierSettings`], as `eval` and `experiments` fit theirs: model selection added
//! there (or to the settings) applies here too.

mod cache;
mod report;
mod split;

pub use split::{condition_split, ConditionSplit};

use crate::alignment::{ColumnMoments, MomentAlignment};
use crate::classifier::choice::ClassifierSettings;
use crate::classifier::Samples;
use crate::dataset::{load_frames, FrameRecord};
use crate::encoding::CheckedLlcParams;
use crate::error::{Error, Result};
use crate::eval::{label_indices, run_split, split_seed, EvalReport, SharedFolds};
use crate::features::Backend;
use crate::fusion::{
    block_layout, fit_descriptor_codebook, fuse, local_code, Block, BlockSet, BspEncoding,
    CodebookSettings, Descriptor, LocalCodes,
};
use crate::io::Manifest;
use crate::params::CheckedParams;
use crate::progress::progress_bar;
use crate::scaler::MinMaxScaler;
use crate::tune::{tuned_split, TuneProblem};
use cache::TaskOutcome;
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How the matrices are computed.
#[derive(Clone, Debug)]
pub struct RobustnessSettings {
    pub out: PathBuf,
    /// The conditions, in this order; empty: every condition of the manifest, in order of
    /// first appearance.
    pub conditions: Vec<String>,
    /// One matrix per block set.
    pub blocks: Vec<BlockSet>,
    pub folds: usize,
    pub repeats: usize,
    pub seed: u64,
    /// Every block set's classifier (the seed is set per split).
    pub classifier: ClassifierSettings,
    pub codebook: CodebookSettings,
    /// Feature extraction threads.
    pub jobs: usize,
    pub max_pixels: u64,
    pub show_progress: bool,
    /// Sensor adaptation ([`crate::alignment`]): before a model meets another condition's
    /// test frames, their raw features are moment-matched to the training frames, with the
    /// moments of that condition's frames of the *training* items (unlabeled: their labels
    /// are not read, and no test frame is used).
    pub adapt: bool,
}

/// L-S-T-B, L-S-T and each of B, L, S, T: the fused vector, its global part and its blocks.
pub fn default_block_sets() -> Vec<BlockSet> {
    ["B,L,S,T", "L,S,T", "B", "L", "S", "T"]
        .iter()
        .map(|b| b.parse().expect("the default block sets are valid"))
        .collect()
}

impl RobustnessSettings {
    /// Checks the settings once, before any work.
    pub fn check(&self) -> Result<()> {
        if self.blocks.is_empty() {
            return Err(Error::parameter("`blocks_list` needs at least one block set"));
        }
        for (i, b) in self.blocks.iter().enumerate() {
            if self.blocks[..i].contains(b) {
                return Err(Error::parameter(format!("`blocks_list`: {} given twice", b.name())));
            }
        }
        for (i, c) in self.conditions.iter().enumerate() {
            if self.conditions[..i].contains(c) {
                return Err(Error::parameter(format!("`conditions`: `{c}` given twice")));
            }
        }
        if self.conditions.len() == 1 {
            return Err(Error::parameter("`conditions` needs at least 2 conditions"));
        }
        if self.folds < 2 {
            return Err(Error::parameter(format!("`folds` {} must be at least 2", self.folds)));
        }
        if self.repeats == 0 {
            return Err(Error::parameter("`repeats` must be at least 1"));
        }
        let c = &self.codebook;
        let least = c.llc.clone().check()?.neighbours().max(2);
        for (flag, atoms, sample_flag, sample) in [
            ("`codebook_size`", c.atoms, "`codebook_sample`", c.sample),
            ("`finddd_codebook_size`", c.finddd_atoms, "`finddd_codebook_sample`", c.finddd_sample),
        ] {
            if atoms < least || sample < atoms {
                return Err(Error::parameter(format!(
                    "{flag} {atoms} must be at least {least} (the LLC neighbours) and at most \
                     {sample_flag} ({sample})"
                )));
            }
        }
        self.classifier.check()
    }
}

/// One block set's matrix: `cells[train][test]`, condition indices.
#[derive(Clone, Debug)]
pub struct RobustnessMatrix {
    pub blocks: BlockSet,
    /// Classifier input dimensions.
    pub dims: usize,
    pub cells: Vec<Vec<EvalReport>>,
}

impl RobustnessMatrix {
    /// Accuracy (%) mean and std of cell (train, test).
    pub fn percent(&self, train: usize, test: usize) -> (f64, f64) {
        let (m, s) = self.cells[train][test].accuracy();
        (100.0 * m, 100.0 * s)
    }
}

/// What a run did.
pub struct RobustnessSummary {
    pub conditions: Vec<String>,
    pub matrices: Vec<RobustnessMatrix>,
    /// Frames of the chosen conditions.
    pub frames: usize,
    /// (repeat, split, train condition) tasks computed by this run and read from the cache.
    pub computed_tasks: usize,
    pub cached_tasks: usize,
    /// The folds' fingerprint in each repeat ([`SharedFolds::fingerprint`]).
    pub folds: Vec<u32>,
    pub features_seconds: f64,
    pub evaluation_seconds: f64,
    pub report: PathBuf,
}

impl RobustnessSummary {
    /// The matrix of `blocks` (a name such as `L-S-T-B`).
    pub fn matrix(&self, blocks: &str) -> Option<&RobustnessMatrix> {
        self.matrices.iter().find(|m| m.blocks.name() == blocks)
    }
}

/// Extracts (or reads back) the manifest's features, computes every task the cache does not
/// hold, and writes `report.md`, `report.json` and one PNG per block set into `s.out`.
pub fn run_robustness(
    manifest_path: &Path,
    params: &CheckedParams,
    backend: &Backend,
    s: &RobustnessSettings,
) -> Result<RobustnessSummary> {
    s.check()?;
    let manifest = Manifest::read(manifest_path)?;
    let dir = manifest_path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(&s.out).map_err(|e| Error::io(&s.out, e))?;
    let start = Instant::now();
    if s.show_progress {
        eprintln!("clothsort robustness: features of {} frames", manifest.frames.len());
    }
    let features = s.out.join("features");
    let all = load_frames(&manifest, dir, &features, params, backend, s.jobs, s.max_pixels)?;
    let features_seconds = start.elapsed().as_secs_f64();
    let conditions = chosen_conditions(&all, &s.conditions)?;
    // Dealt over every item of the manifest, whichever conditions are chosen.
    let folds = SharedFolds::new(&all, s.folds, s.repeats, s.seed)?;
    let data = cache::frames_fingerprint(&all);
    let frames: Vec<FrameRecord> =
        all.into_iter().filter(|f| conditions.contains(&f.sensor)).collect();

    let start = Instant::now();
    let cells = cache::cells_dir(&s.out, s, data);
    let (labels, y) = label_indices(frames.iter().map(|f| f.category.as_str()));
    let names: Vec<String> = s.blocks.iter().map(BlockSet::name).collect();
    // Every task, with what the cache already holds of it.
    let mut tasks = Vec::new();
    for r in 0..s.repeats {
        for k in 0..s.folds {
            for (train, condition) in conditions.iter().enumerate() {
                let path = cache::task_path(&cells, r, k, condition);
                let held = cache::load_task(&path)?
                    .filter(|t| t.labels == labels && t.folds_fingerprint == folds.fingerprint(r));
                tasks.push(Task { repeat: r, fold: k, train, path, held });
            }
        }
    }
    let todo = tasks.iter().filter(|t| !t.complete(&names, &conditions)).count();
    let bar = progress_bar(todo, "tasks", s.show_progress);
    bar.set_message("(repeat, split, train condition)");
    let items: Vec<String> = frames.iter().map(|f| f.item.clone()).collect();
    let sensors: Vec<String> = frames.iter().map(|f| f.sensor.clone()).collect();
    let context =
        Context { frames: &frames, y: &y, classes: labels.len(), conditions: &conditions };
    let outcomes: Vec<TaskOutcome> = tasks
        .into_par_iter()
        .map(|mut t| {
            if t.complete(&names, &conditions) {
                return Ok(t.held.take().expect("a complete task is held"));
            }
            let fold_of = folds.of_frames(&frames, t.repeat);
            let split = condition_split(&items, &sensors, &fold_of, t.fold, &conditions);
            let missing: Vec<&BlockSet> =
                s.blocks.iter().filter(|b| !t.has(&b.name(), &conditions)).collect();
            let seed = split_seed(s.seed, t.repeat, Some(t.fold));
            let mut outcome = t.held.take().unwrap_or_else(|| TaskOutcome {
                labels: labels.clone(),
                folds_fingerprint: folds.fingerprint(t.repeat),
                ..TaskOutcome::default()
            });
            context.run_task(&split, t.train, &missing, s, seed, &mut outcome)?;
            cache::save_task(&t.path, &outcome)?;
            bar.inc(1);
            Ok(outcome)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let matrices = gather(&outcomes, s, &conditions, &labels)?;
    let mut summary = RobustnessSummary {
        conditions,
        matrices,
        frames: frames.len(),
        computed_tasks: todo,
        cached_tasks: outcomes.len() - todo,
        folds: (0..s.repeats).map(|r| folds.fingerprint(r)).collect(),
        features_seconds,
        evaluation_seconds: start.elapsed().as_secs_f64(),
        report: s.out.join("report.md"),
    };
    report::write_report(&summary, manifest_path, s)?;
    summary.report = s.out.join("report.md");
    Ok(summary)
}

/// The conditions to evaluate: `wanted` (each must be in the manifest), else every
/// condition in order of first appearance; at least two.
fn chosen_conditions(frames: &[FrameRecord], wanted: &[String]) -> Result<Vec<String>> {
    let mut present: Vec<String> = Vec::new();
    for f in frames {
        if !present.contains(&f.sensor) {
            present.push(f.sensor.clone());
        }
    }
    for c in wanted {
        if !present.contains(c) {
            return Err(Error::parameter(format!(
                "`conditions`: `{c}` is not in the manifest's sensor column ({})",
                present.join(", ")
            )));
        }
    }
    let chosen = if wanted.is_empty() { present } else { wanted.to_vec() };
    if chosen.len() < 2 {
        return Err(Error::input(format!(
            "a robustness matrix needs at least 2 conditions in the manifest's sensor column, \
             it has only {}",
            chosen.join(", ")
        )));
    }
    Ok(chosen)
}

/// One (repeat, split, train condition) and what the cache holds of it.
struct Task {
    repeat: usize,
    fold: usize,
    train: usize,
    path: PathBuf,
    held: Option<TaskOutcome>,
}

impl Task {
    /// Whether the cache holds block set `blocks` tested on every condition.
    fn has(&self, blocks: &str, conditions: &[String]) -> bool {
        let Some(held) = &self.held else { return false };
        held.results.get(blocks).is_some_and(|r| conditions.iter().all(|c| r.contains_key(c)))
    }

    fn complete(&self, blocks: &[String], conditions: &[String]) -> bool {
        blocks.iter().all(|b| self.has(b, conditions))
    }
}

/// What every task reads.
struct Context<'a> {
    frames: &'a [FrameRecord],
    /// Label index of every frame.
    y: &'a [usize],
    classes: usize,
    conditions: &'a [String],
}

impl Context<'_> {
    /// Learns on the training frames of condition `train` and tests every condition's test
    /// frames, for each block set of `blocks`; adds the results to `outcome`.
    fn run_task(
        &self,
        split: &ConditionSplit,
        train: usize,
        blocks: &[&BlockSet],
        s: &RobustnessSettings,
        seed: u64,
        outcome: &mut TaskOutcome,
    ) -> Result<()> {
        let training = &split.train[train];
        if training.is_empty() || split.test.iter().any(Vec::is_empty) {
            return Err(Error::input(format!(
                "a split leaves no training frame of {} or no test frame of some condition",
                self.conditions[train]
            )));
        }
        // The frames encoded: the training frames, every condition's test frames, then (to
        // adapt) the other conditions' frames of the training items, whose labels are unused.
        let references: Vec<&[usize]> = (0..self.conditions.len())
            .map(|c| if s.adapt && c != train { &split.train[c][..] } else { &[][..] })
            .collect();
        let tested = training.len() + split.test.iter().map(Vec::len).sum::<usize>();
        let encoded: Vec<usize> = training
            .iter()
            .chain(split.test.iter().flatten())
            .chain(references.iter().copied().flatten())
            .copied()
            .collect();
        let wants = |b: Block| blocks.iter().any(|set| set.contains(b));
        let c = &s.codebook;
        let llc = c.llc.clone().check()?;
        let code = |d, atoms, sample, encoding| {
            self.codes(training, &encoded, (d, atoms, sample, encoding), &llc, seed)
        };
        let bsp = wants(Block::Bsp)
            .then(|| code(Descriptor::Bsp, c.atoms, c.sample, c.encoding))
            .transpose()?;
        let finddd = wants(Block::Finddd)
            .then(|| code(Descriptor::Finddd, c.finddd_atoms, c.finddd_sample, BspEncoding::Bof))
            .transpose()?;
        let fits: Vec<(String, usize, Vec<usize>)> = blocks
            .par_iter()
            .map(|set| {
                let fused = |positions: std::ops::Range<usize>| {
                    let rows: Vec<Vec<f64>> = positions
                        .map(|p| {
                            let local = LocalCodes {
                                bsp: bsp.as_ref().map(|v: &Vec<Vec<f32>>| &v[p][..]),
                                finddd: finddd.as_ref().map(|v: &Vec<Vec<f32>>| &v[p][..]),
                            };
                            fuse(set, &self.frames[encoded[p]], &local)
                        })
                        .collect();
                    Samples::from_rows(&rows)
                };
                let raw_train = fused(0..training.len());
                let mut raw_test = fused(training.len()..tested);
                if s.adapt {
                    let source = ColumnMoments::fit(&raw_train)?;
                    let mut reference_at = tested;
                    let mut test_at = 0;
                    for (test, reference) in split.test.iter().zip(&references) {
                        if !reference.is_empty() {
                            let target = fused(reference_at..reference_at + reference.len());
                            let rows = test_at..test_at + test.len();
                            adapt_rows(&source, &target, &mut raw_test, rows)?;
                        }
                        reference_at += reference.len();
                        test_at += test.len();
                    }
                }
                let scaler = MinMaxScaler::fit(&raw_train)?;
                let x_train = scaler.transform(&raw_train)?;
                let x_test = scaler.transform(&raw_test)?;
                let frame = |p: usize| &self.frames[encoded[p]];
                let local = LocalCodes {
                    bsp: bsp.as_ref().map(|v: &Vec<Vec<f32>>| &v[0][..]),
                    finddd: finddd.as_ref().map(|v: &Vec<Vec<f32>>| &v[0][..]),
                };
                let layout = block_layout(set, frame(0), &local);
                let items: Vec<&str> =
                    training.iter().map(|&f| self.frames[f].item.as_str()).collect();
                let test_items: BTreeSet<&str> =
                    split.test.iter().flatten().map(|&f| self.frames[f].item.as_str()).collect();
                let y_train: Vec<usize> = training.iter().map(|&f| self.y[f]).collect();
                let problem = TuneProblem {
                    x: &raw_train,
                    layout: &layout,
                    y: &y_train,
                    n_classes: self.classes,
                    items: &items,
                    outer_test_items: &test_items,
                };
                let tuned = tuned_split(&s.classifier, &problem, seed, (x_train, x_test))?;
                let (x_train, x_test) = (&tuned.x_train, &tuned.x_test);
                let xy = (x_train, &training[..]);
                let lengths: Vec<usize> = layout.iter().map(|(_, l)| *l).collect();
                let (y, classes) = (self.y, self.classes);
                let predicted =
                    run_split(&tuned.classifier, seed, xy, &lengths, x_test, y, classes)?;
                Ok((set.name(), x_train.cols(), predicted))
            })
            .collect::<Result<_>>()?;
        for (name, dims, predicted) in fits {
            let per_condition = outcome.results.entry(name.clone()).or_default();
            let mut at = 0;
            for (condition, test) in self.conditions.iter().zip(&split.test) {
                let truth: Vec<usize> = test.iter().map(|&f| self.y[f]).collect();
                let mine = predicted[at..at + test.len()].to_vec();
                per_condition.insert(condition.clone(), (truth, mine));
                at += test.len();
            }
            outcome.dims.insert(name, dims);
        }
        Ok(())
    }

    /// Every `encoded` frame's code of descriptor `d`, from a codebook of `atoms` atoms
    /// learned on (at most `sample` descriptors of) the `training` frames with `seed`, as
    /// `eval` learns a split's codebook.
    fn codes(
        &self,
        training: &[usize],
        encoded: &[usize],
        (d, atoms, sample, encoding): (Descriptor, usize, usize, BspEncoding),
        llc: &CheckedLlcParams,
        seed: u64,
    ) -> Result<Vec<Vec<f32>>> {
        let frames: Vec<&FrameRecord> = training.iter().map(|&f| &self.frames[f]).collect();
        let book = fit_descriptor_codebook(&frames, d, atoms, sample, seed)?;
        encoded.par_iter().map(|&f| local_code(&book, d, encoding, llc, &self.frames[f])).collect()
    }
}

/// Moment-matches rows `which` of `rows` from the `target` frames onto the training
/// frames' moments `source`.
fn adapt_rows(
    source: &ColumnMoments,
    target: &Samples,
    rows: &mut Samples,
    which: std::ops::Range<usize>,
) -> Result<()> {
    let alignment = MomentAlignment::new(source.clone(), ColumnMoments::fit(target)?)?;
    let cols = rows.cols();
    let data = &mut rows.data_mut()[which.start * cols..which.end * cols];
    for row in data.chunks_exact_mut(cols.max(1)) {
        alignment.align_row(row);
    }
    Ok(())
}

/// The matrices from every task's outcome.
fn gather(
    outcomes: &[TaskOutcome],
    s: &RobustnessSettings,
    conditions: &[String],
    labels: &[String],
) -> Result<Vec<RobustnessMatrix>> {
    let n = conditions.len();
    let mut matrices = Vec::new();
    for set in &s.blocks {
        let name = set.name();
        let kind = s.classifier.kind.name();
        let mut cells = vec![vec![EvalReport::new(labels.to_vec(), &name, kind); n]; n];
        let mut dims = 0;
        // Tasks are in (repeat, split, train condition) order: folds are added in order.
        for (i, outcome) in outcomes.iter().enumerate() {
            let (r, train) = (i / (s.folds * n), i % n);
            let per_condition = outcome.results.get(&name).ok_or_else(|| {
                Error::input(format!("{name}: a task has no result after the run"))
            })?;
            for (test, condition) in conditions.iter().enumerate() {
                let (truth, predicted) = &per_condition[condition];
                cells[train][test].add_split(r, truth, predicted);
            }
            dims = outcome.dims.get(&name).copied().unwrap_or(0);
        }
        for cell in cells.iter_mut().flatten() {
            cell.dims = dims;
        }
        matrices.push(RobustnessMatrix { blocks: set.clone(), dims, cells });
    }
    Ok(matrices)
}
