//! `clothsort robustness`: train-condition x test-condition accuracy matrices.

use super::{jobs, load_params, ComputeArgs};
use crate::cli::learn::ClassifierArgs;
use crate::error::Result;
use crate::features::Backend;
use crate::fusion::{BlockSet, CodebookSettings};
use crate::robustness::{run_robustness, RobustnessSettings};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RobustnessArgs {
    /// Dataset manifest; its `sensor` column names the conditions (the same items under
    /// each, e.g. `synth --sensor both`).
    #[arg(long)]
    pub manifest: PathBuf,
    /// Output folder: report.md, report.json, robustness_<blocks>.png, features/ and cells/
    /// (the caches).
    #[arg(long, default_value = "robustness")]
    pub out: PathBuf,
    /// Conditions to use, comma-separated, in this order (default: all, manifest order).
    #[arg(long, value_delimiter = ',')]
    pub conditions: Vec<String>,
    /// Block sets, one matrix each: comma-separated, each written with dashes (`L-S-T-B`)
    /// or as one letter.
    #[arg(long, value_delimiter = ',', default_value = "L-S-T-B,L-S-T,B,L,S,T")]
    pub blocks_list: Vec<BlockSet>,
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    #[arg(long, default_value_t = 10)]
    pub repeats: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub model: ClassifierArgs,
    /// BSP codebook atoms (K).
    #[arg(long, default_value_t = 256)]
    pub codebook_size: usize,
    /// Descriptors sampled from each split's training frames to learn the BSP codebook.
    #[arg(long, default_value_t = 100_000)]
    pub codebook_sample: usize,
    /// FINDDD codebook atoms (block F).
    #[arg(long, default_value_t = crate::fusion::FINDDD_ATOMS)]
    pub finddd_codebook_size: usize,
    /// Descriptors sampled to learn each FINDDD codebook.
    #[arg(long, default_value_t = crate::fusion::FINDDD_SAMPLE)]
    pub finddd_codebook_sample: usize,
    /// Sensor adaptation: before a model meets another condition, moment-match that
    /// condition's raw features to the training frames' (mean and std per column, measured
    /// on its frames of the training items, labels unused; see docs/robustness.md).
    #[arg(long)]
    pub adapt: bool,
    #[command(flatten)]
    pub compute: ComputeArgs,
}

impl RobustnessArgs {
    /// The settings, checked.
    pub fn settings(&self) -> Result<RobustnessSettings> {
        let classifier = self.model.settings(self.seed);
        let codebook = CodebookSettings {
            atoms: self.codebook_size,
            sample: self.codebook_sample,
            finddd_atoms: self.finddd_codebook_size,
            finddd_sample: self.finddd_codebook_sample,
            ..CodebookSettings::default()
        };
        let s = RobustnessSettings {
            out: self.out.clone(),
            conditions: self.conditions.clone(),
            blocks: self.blocks_list.clone(),
            folds: self.folds,
            repeats: self.repeats,
            seed: self.seed,
            classifier,
            codebook,
            jobs: jobs(self.compute.jobs)?,
            max_pixels: self.compute.max_pixels,
            show_progress: true,
            adapt: self.adapt,
        };
        s.check()?;
        Ok(s)
    }
}

pub fn robustness_command(a: &RobustnessArgs) -> Result<()> {
    let settings = a.settings()?;
    let params = load_params(a.compute.params.as_deref())?;
    let backend = Backend::open(a.compute.backend)?;
    let s = run_robustness(&a.manifest, &params, &backend, &settings)?;
    eprintln!(
        "clothsort robustness: {} block sets x {} conditions on {} frames, {} tasks computed, \
         {} cached ({:.0} s features, {:.0} s evaluation): {}",
        s.matrices.len(),
        s.conditions.len(),
        s.frames,
        s.computed_tasks,
        s.cached_tasks,
        s.features_seconds,
        s.evaluation_seconds,
        s.report.display()
    );
    Ok(())
}
