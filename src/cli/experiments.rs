//! `clothsort experiments`: the paper's tables on a dataset, cached and resumable.

use super::{jobs, ComputeArgs};
use crate::classifier::choice::ClassifierSettings;
use crate::cli::learn::TuneArgs;
use crate::error::Result;
use crate::experiments::plan::PlanAtoms;
use crate::experiments::{run_experiments, ExperimentSettings};
use crate::features::Backend;
use crate::fusion::CodebookSettings;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ExperimentsArgs {
    /// Dataset manifest; its `sensor` column gives Table III's columns.
    #[arg(long)]
    pub manifest: PathBuf,
    /// Output folder: report.md, report.json, PNGs, features/ and rows/ (the caches).
    #[arg(long, default_value = "experiments")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    #[arg(long, default_value_t = 10)]
    pub repeats: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Descriptors sampled from each split's training frames to learn each BSP codebook.
    #[arg(long, default_value_t = 100_000)]
    pub codebook_sample: usize,
    /// Descriptors sampled to learn each FINDDD codebook (the paper: 1e5; see
    /// `fusion::FINDDD_SAMPLE`).
    #[arg(long, default_value_t = crate::fusion::FINDDD_SAMPLE)]
    pub finddd_codebook_sample: usize,
    /// BSP codebook atoms of every row but the curve's.
    #[arg(long, default_value_t = 256)]
    pub codebook_size: usize,
    /// FINDDD codebook atoms of every row but the curve's.
    #[arg(long, default_value_t = crate::fusion::FINDDD_ATOMS)]
    pub finddd_codebook_size: usize,
    /// Codebook sizes of the curve, comma-separated.
    #[arg(long, default_value = "32,64,128,256,512", value_delimiter = ',')]
    pub curve_atoms: Vec<usize>,
    /// SVM cost.
    #[arg(long, default_value_t = 10.0)]
    pub c: f64,
    /// Random forest trees.
    #[arg(long, default_value_t = 2000)]
    pub trees: usize,
    #[command(flatten)]
    pub tuning: TuneArgs,
    #[command(flatten)]
    pub compute: ComputeArgs,
}

pub fn experiments_command(a: &ExperimentsArgs) -> Result<()> {
    let params = a.compute.params()?;
    let tune = a.tuning.settings();
    let classifier =
        ClassifierSettings { c: a.c, trees: a.trees, tune, ..ClassifierSettings::default() };
    classifier.check()?;
    let codebook = CodebookSettings {
        sample: a.codebook_sample,
        finddd_sample: a.finddd_codebook_sample,
        ..CodebookSettings::default()
    };
    let settings = ExperimentSettings {
        out: a.out.clone(),
        folds: a.folds,
        repeats: a.repeats,
        seed: a.seed,
        classifier,
        codebook,
        jobs: jobs(a.compute.jobs)?,
        max_pixels: a.compute.max_pixels,
        show_progress: true,
        atoms: PlanAtoms {
            bsp: a.codebook_size,
            finddd: a.finddd_codebook_size,
            curve: a.curve_atoms.clone(),
        },
    };
    let backend = Backend::open(a.compute.backend)?;
    let s = run_experiments(&a.manifest, &params, &backend, &settings)?;
    let computed: usize = s.results.iter().map(|r| r.computed_repeats).sum();
    eprintln!(
        "clothsort experiments: {} evaluations on {} frames, {computed} repeats computed \
         ({:.0} s features, {:.0} s evaluations): {}",
        s.results.len(),
        s.frames,
        s.features_seconds,
        s.evaluation_seconds,
        s.report.display()
    );
    Ok(())
}
