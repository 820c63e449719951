//! `clothsort experiments`: the paper's comparisons (Tables I-III and the codebook-size
//! curve) on any dataset, with the same item-level folds for every row.
//!
//! The work, in order: per-frame features into `OUT/features` (an `extract` folder, resumed
//! like one); for each sensor, every planned evaluation that is not cached yet, split by
//! split, with the split's codebooks learned once for all rows ([`crate::eval::evaluate_rows`]);
//! then `report.md`, `report.json` and the PNGs, rebuilt from the cache each time.

pub mod cache;
pub mod plan;
mod report;

use crate::classifier::choice::ClassifierSettings;
use crate::dataset::{load_frames, FrameRecord};
use crate::error::{Error, Result};
use crate::eval::{evaluate_rows, EvalReport, EvalTimings, RowSettings, SharedFolds};
use crate::features::Backend;
use crate::fusion::{BlockSet, CodebookSettings};
use crate::io::Manifest;
use crate::params::CheckedParams;
use crate::progress::progress_bar;
use indicatif::ProgressBar;
use plan::{Plan, PlanAtoms};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How the experiments run.
pub struct ExperimentSettings {
    pub out: PathBuf,
    pub folds: usize,
    pub repeats: usize,
    pub seed: u64,
    /// Classifier settings every row starts from (the row sets the kind).
    pub classifier: ClassifierSettings,
    /// Codebook settings every row starts from (the row sets the sizes and the encoding).
    pub codebook: CodebookSettings,
    pub jobs: usize,
    pub max_pixels: u64,
    pub show_progress: bool,
    /// Codebook sizes of the rows and of the curve.
    pub atoms: PlanAtoms,
}

/// One finished evaluation.
pub struct RowResult {
    pub id: String,
    pub sensor: String,
    pub report: EvalReport,
    /// Repeats computed by this run (the others came from the cache).
    pub computed_repeats: usize,
    /// The folds' fingerprint in each repeat ([`SharedFolds::fingerprint`]).
    pub folds: Vec<u32>,
}

/// What a run did.
pub struct ExperimentSummary {
    pub plan: Plan,
    pub results: Vec<RowResult>,
    pub frames: usize,
    pub features_seconds: f64,
    pub evaluation_seconds: f64,
    /// Where the evaluations of this run spent their time.
    pub timings: EvalTimings,
    pub report: PathBuf,
}

impl ExperimentSummary {
    /// The result of evaluation `id` on `sensor`.
    pub fn result(&self, id: &str, sensor: &str) -> Option<&RowResult> {
        self.results.iter().find(|r| r.id == id && r.sensor == sensor)
    }
}

/// Runs every evaluation of the plan on the manifest's frames that the cache does not hold,
/// then writes the report.
pub fn run_experiments(
    manifest_path: &Path,
    params: &CheckedParams,
    backend: &Backend,
    s: &ExperimentSettings,
) -> Result<ExperimentSummary> {
    check_settings(s)?;
    let manifest = Manifest::read(manifest_path)?;
    let dir = manifest_path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(&s.out).map_err(|e| Error::io(&s.out, e))?;
    let start = Instant::now();
    if s.show_progress {
        eprintln!("clothsort experiments: features of {} frames", manifest.frames.len());
    }
    let features = s.out.join("features");
    let frames = load_frames(&manifest, dir, &features, params, backend, s.jobs, s.max_pixels)?;
    let features_seconds = start.elapsed().as_secs_f64();

    let mut sensors: Vec<String> = Vec::new();
    for f in &frames {
        if !sensors.contains(&f.sensor) {
            sensors.push(f.sensor.clone());
        }
    }
    let base = RowSettings {
        blocks: BlockSet::all(),
        classifier: s.classifier.clone(),
        codebook: s.codebook.clone(),
    };
    let plan = Plan::new(&sensors, &base, &s.atoms);
    // Folds dealt over every item of every sensor: each sensor's rows see the same ones.
    let folds = SharedFolds::new(&frames, s.folds, s.repeats, s.seed)?;

    let start = Instant::now();
    let mut results = Vec::new();
    let mut timings = EvalTimings::default();
    let pending = pending_work(&plan, &frames, &folds, s)?;
    let total: usize = pending.iter().map(|p| p.work(s.folds)).sum();
    let bar = progress_bar(total, "row-splits", s.show_progress);
    for sensor_work in pending {
        bar.set_message(sensor_work.sensor.clone());
        let (rows, spent) = sensor_work.run(&folds, s.repeats, &bar)?;
        results.extend(rows);
        timings.add(&spent);
    }
    bar.finish_and_clear();
    check_same_folds(&results)?;
    let evaluation_seconds = start.elapsed().as_secs_f64();
    let mut summary = ExperimentSummary {
        plan,
        results,
        frames: frames.len(),
        features_seconds,
        evaluation_seconds,
        timings,
        report: s.out.join("report.md"),
    };
    report::write_report(&summary, manifest_path, s)?;
    summary.report = s.out.join("report.md");
    Ok(summary)
}

/// One sensor's frames and the evaluations to run or read on them.
struct SensorWork {
    sensor: String,
    frames: Vec<FrameRecord>,
    rows: Vec<(String, RowSettings, PathBuf)>,
    /// Repeats each row still needs.
    todo: Vec<BTreeSet<usize>>,
}

impl SensorWork {
    /// (row, fold) pairs left to compute.
    fn work(&self, folds: usize) -> usize {
        folds * self.todo.iter().map(BTreeSet::len).sum::<usize>()
    }

    fn run(
        self,
        folds: &SharedFolds,
        repeats: usize,
        bar: &ProgressBar,
    ) -> Result<(Vec<RowResult>, EvalTimings)> {
        let settings: Vec<RowSettings> = self.rows.iter().map(|(_, s, _)| s.clone()).collect();
        let dirs: Vec<&PathBuf> = self.rows.iter().map(|(_, _, d)| d).collect();
        let timings =
            evaluate_rows(&self.frames, &settings, folds, &self.todo, bar, |i, r, outcome| {
                cache::save_repeat(dirs[i], r, &outcome)
            })?;
        let mut out = Vec::new();
        for (i, (id, row, dir)) in self.rows.iter().enumerate() {
            let labels =
                crate::eval::label_indices(self.frames.iter().map(|f| f.category.as_str())).0;
            let mut report =
                EvalReport::new(labels, &row.blocks.name(), row.classifier.kind.name());
            let mut fingerprints = Vec::new();
            for r in 0..repeats {
                let outcome = cache::load_repeat(dir, r)?.ok_or_else(|| {
                    Error::input(format!("{}: repeat {r} is missing after the run", dir.display()))
                })?;
                if outcome.folds_fingerprint != folds.fingerprint(r)
                    || outcome.labels != report.labels
                {
                    return Err(Error::input(format!(
                        "{}: repeat {r} was computed on other folds or labels; remove the folder",
                        dir.display()
                    )));
                }
                report.add_repeat(r, &outcome);
                fingerprints.push(outcome.folds_fingerprint);
            }
            out.push(RowResult {
                id: id.clone(),
                sensor: self.sensor.clone(),
                report,
                computed_repeats: self.todo[i].len(),
                folds: fingerprints,
            });
        }
        Ok((out, timings))
    }
}

/// What each sensor still needs, from the plan and the cache.
fn pending_work(
    plan: &Plan,
    frames: &[FrameRecord],
    folds: &SharedFolds,
    s: &ExperimentSettings,
) -> Result<Vec<SensorWork>> {
    let mut work = Vec::new();
    for sensor in &plan.sensors {
        let mine: Vec<FrameRecord> =
            frames.iter().filter(|f| &f.sensor == sensor).cloned().collect();
        let data = cache::frames_fingerprint(&mine.iter().collect::<Vec<_>>());
        let mut sw =
            SensorWork { sensor: sensor.clone(), frames: mine, rows: Vec::new(), todo: Vec::new() };
        for row in plan.rows.iter().filter(|r| &r.sensor == sensor) {
            let dir = cache::row_dir(&s.out, &row.id, sensor, &row.settings, folds, data);
            let mut todo = BTreeSet::new();
            for r in 0..s.repeats {
                if cache::load_repeat(&dir, r)?.is_none() {
                    todo.insert(r);
                }
            }
            sw.rows.push((row.id.clone(), row.settings.clone(), dir));
            sw.todo.push(todo);
        }
        work.push(sw);
    }
    Ok(work)
}

/// Every row must have been evaluated on the same folds in each repeat: the comparisons
/// between rows (and sensors) mean nothing otherwise.
pub fn check_same_folds(results: &[RowResult]) -> Result<()> {
    let Some(first) = results.first() else { return Ok(()) };
    for r in results {
        if r.folds != first.folds {
            return Err(Error::input(format!(
                "{} on {} was evaluated on other folds than {} on {}",
                r.id, r.sensor, first.id, first.sensor
            )));
        }
    }
    Ok(())
}

fn check_settings(s: &ExperimentSettings) -> Result<()> {
    let a = &s.atoms;
    if a.curve.is_empty() {
        return Err(Error::parameter("`curve_atoms` needs at least one size"));
    }
    // LLC codes each descriptor with its `neighbours` nearest atoms: BSP codebooks (the
    // curve's too) need at least that many.
    let least = s.codebook.llc.clone().check()?.neighbours().max(2);
    let (bsp_sample, finddd_sample) = (s.codebook.sample, s.codebook.finddd_sample);
    // The curve has BSP and FINDDD codebooks of every size.
    let sizes = a.curve.iter().flat_map(|&k| {
        [(k, "`codebook_sample`", bsp_sample), (k, "`finddd_codebook_sample`", finddd_sample)]
    });
    let sizes = sizes.chain([
        (a.bsp, "`codebook_sample`", bsp_sample),
        (a.finddd, "`finddd_codebook_sample`", finddd_sample),
    ]);
    for (k, flag, sample) in sizes {
        if k < least || k > sample {
            return Err(Error::parameter(format!(
                "codebook size {k} must be at least {least} (the LLC neighbours) and at most \
                 {flag} ({sample})"
            )));
        }
    }
    s.classifier.check()
}

/// Accuracy (%) mean and std of a report.
pub(crate) fn percent(report: &EvalReport) -> (f64, f64) {
    let (m, s) = report.accuracy();
    (100.0 * m, 100.0 * s)
}

/// Per-class accuracy (%) by label.
pub(crate) fn per_class_percent(report: &EvalReport) -> BTreeMap<String, f64> {
    report.labels.iter().cloned().zip(report.per_class().into_iter().map(|v| 100.0 * v)).collect()
}
