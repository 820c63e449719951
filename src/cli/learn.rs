//! `eval`, `train` and `classify`: from per-frame features to categories.

use super::{check_masks, ComputeArgs, FrameArgs, LensArgs};
use crate::camera::{CameraSource, CameraTally};
use crate::classifier::choice::{ClassifierKind, ClassifierSettings, Fusion};
use crate::classifier::svm::Multiclass;
use crate::dataset::{load_frames, read_feature_table, FrameRecord};
use crate::encoding::{AtomWeighting, LlcParams, AUTHORS_CODE_SIGMA, PAPER_SIGMA};
use crate::error::{Error, Result};
use crate::eval::{evaluate_frames, evaluate_table, EvalReport, EvalSettings};
use crate::features::Backend;
use crate::fusion::{BlockSet, BspEncoding, CodebookSettings};
use crate::io::Manifest;
use crate::model::{Model, PixelFootprint};
use crate::recogniser::{Classification, Recogniser};
use crate::tune::TuneSettings;
use clap::Args;
use std::path::{Path, PathBuf};

/// What the learning commands share: blocks, classifier, codebook, where features live.
/// The classifier and its options, shared by `eval`, `train` and `robustness`.
#[derive(Args, Debug, Clone)]
pub struct ClassifierArgs {
    /// svm-rbf, svm-linear, rf, gp-rbf or gp-linear.
    #[arg(long, default_value = "svm-rbf")]
    pub classifier: ClassifierKind,
    /// SVM cost.
    #[arg(long, default_value_t = 10.0)]
    pub c: f64,
    /// RBF SVM gamma of the concatenated vector (implies --fusion concat; default there
    /// 10 / feature dimensions, the paper's).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// How svm-rbf combines the blocks: `average` (one RBF kernel per block, each block's
    /// width from its own spread on the training rows, averaged; the default) or `concat`
    /// (one RBF on the concatenated vector, the paper's). See docs/robustness.md.
    #[arg(long, value_parser = ["average", "concat"])]
    pub fusion: Option<String>,
    /// Multi-class SVM: ovo (libsvm) or ovr (the paper's text).
    #[arg(long, default_value = "ovo", value_parser = ["ovo", "ovr"])]
    pub multiclass: String,
    /// Random forest trees.
    #[arg(long, default_value_t = 2000)]
    pub trees: usize,
    #[command(flatten)]
    pub tuning: TuneArgs,
}

impl ClassifierArgs {
    /// The settings these options name, with `seed` (not yet checked).
    pub fn settings(&self, seed: u64) -> ClassifierSettings {
        ClassifierSettings {
            kind: self.classifier,
            c: self.c,
            gamma: self.gamma,
            fusion: match (self.fusion.as_deref(), self.gamma) {
                (Some("concat"), _) | (None, Some(_)) => Fusion::Concatenate,
                _ => Fusion::average(),
            },
            multiclass: if self.multiclass == "ovr" { Multiclass::Ovr } else { Multiclass::Ovo },
            trees: self.trees,
            seed,
            tune: self.tuning.settings(),
        }
    }
}

/// `--tune [--tune-folds N]`, shared by `eval`, `train`, `experiments` and `robustness`.
#[derive(Args, Debug, Clone)]
pub struct TuneArgs {
    /// Choose C, the kernel width and a weight per block by an inner cross-validation (by
    /// item) on the training frames only: C = --c * 2^{-4,-2,..,6}, width (averaged kernels;
    /// gamma with --fusion concat) = its default * 2^{-6,-4,..,2},
    /// weights in {0, 0.25, 0.5, 1, 1.5, 2}. SVMs only (svm-rbf, svm-linear); in
    /// `experiments` the RF and GP rows run as given.
    #[arg(long)]
    pub tune: bool,
    /// Inner folds of --tune.
    #[arg(long, default_value_t = 3, requires = "tune")]
    pub tune_folds: usize,
}

impl TuneArgs {
    /// The tuning asked for, if any.
    pub fn settings(&self) -> Option<TuneSettings> {
        self.tune.then(|| TuneSettings { folds: self.tune_folds, ..Default::default() })
    }
}

#[derive(Args, Debug, Clone)]
pub struct LearnArgs {
    /// Blocks to fuse, any of B (BSP+LLC), L (LBP), S (shape index), T (TSD) and F (the
    /// FINDDD baseline's bag of features).
    #[arg(long, default_value = "B,L,S,T")]
    pub blocks: BlockSet,
    #[command(flatten)]
    pub model: ClassifierArgs,
    /// Codebook atoms (K).
    #[arg(long, default_value_t = 256)]
    pub codebook_size: usize,
    /// Atoms of the FINDDD codebook (block F).
    #[arg(long, default_value_t = crate::fusion::FINDDD_ATOMS)]
    pub finddd_codebook_size: usize,
    /// Descriptors sampled from the training frames to learn the BSP codebook.
    #[arg(long, default_value_t = 100_000)]
    pub codebook_sample: usize,
    /// Descriptors sampled to learn the FINDDD codebook (the paper: 1e5; see
    /// `fusion::FINDDD_SAMPLE`).
    #[arg(long, default_value_t = crate::fusion::FINDDD_SAMPLE)]
    pub finddd_codebook_sample: usize,
    /// LLC atom weighting: paper, authors-code or none.
    #[arg(long, default_value = "paper", value_parser = ["paper", "authors-code", "none"])]
    pub atom_weighting: String,
    /// How BSP descriptors become the BSP block: llc (weighted LLC) or bof (hard assignment).
    #[arg(long, default_value = "llc", value_parser = ["llc", "bof"])]
    pub encoding: String,
    /// Sigma of the atom weights (default: paper 0.5e-2, authors-code 0.0005).
    #[arg(long)]
    pub sigma: Option<f64>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Folder of `extract --out` outputs to reuse (missing frames are computed and added).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    #[command(flatten)]
    pub compute: ComputeArgs,
}

impl LearnArgs {
    /// The defaults of every option, features cached in `cache`.
    pub fn parse_defaults(cache: PathBuf) -> LearnArgs {
        #[derive(clap::Parser)]
        struct Only {
            #[command(flatten)]
            learn: LearnArgs,
        }
        let mut a = <Only as clap::Parser>::parse_from(["demo"]).learn;
        a.cache = Some(cache);
        a
    }

    pub fn classifier_settings(&self) -> Result<ClassifierSettings> {
        let s = self.model.settings(self.seed);
        s.check()?;
        Ok(s)
    }

    pub fn codebook_settings(&self) -> Result<CodebookSettings> {
        let weighting = match self.atom_weighting.as_str() {
            "none" => AtomWeighting::None,
            "authors-code" => {
                AtomWeighting::AuthorsCode { sigma: self.sigma.unwrap_or(AUTHORS_CODE_SIGMA) }
            }
            _ => AtomWeighting::Paper { sigma: self.sigma.unwrap_or(PAPER_SIGMA) },
        };
        let llc = LlcParams::new().weighting(weighting);
        llc.clone().check()?;
        for (flag, atoms, sample_flag, sample) in [
            ("--codebook-size", self.codebook_size, "--codebook-sample", self.codebook_sample),
            (
                "--finddd-codebook-size",
                self.finddd_codebook_size,
                "--finddd-codebook-sample",
                self.finddd_codebook_sample,
            ),
        ] {
            if atoms < 2 || sample < atoms {
                return Err(Error::parameter(format!(
                    "{flag} {atoms} needs at least 2 atoms and {sample_flag} >= it"
                )));
            }
        }
        let encoding = if self.encoding == "bof" { BspEncoding::Bof } else { BspEncoding::Llc };
        Ok(CodebookSettings {
            atoms: self.codebook_size,
            sample: self.codebook_sample,
            llc,
            encoding,
            finddd_atoms: self.finddd_codebook_size,
            finddd_sample: self.finddd_codebook_sample,
        })
    }

    /// Every manifest frame's record, from the cache (or a temporary folder) after
    /// extracting what is missing on `--backend`.
    pub fn frames(&self, manifest_path: &Path) -> Result<Vec<FrameRecord>> {
        self.frames_on(manifest_path, &Backend::open(self.compute.backend)?)
    }

    /// [`Self::frames`], extracting on `backend`.
    pub fn frames_on(&self, manifest_path: &Path, backend: &Backend) -> Result<Vec<FrameRecord>> {
        let params = self.compute.params()?;
        let manifest = Manifest::read(manifest_path)?;
        let dir = manifest_path.parent().unwrap_or(Path::new("."));
        let jobs = super::jobs(self.compute.jobs)?;
        let scratch;
        let cache = match &self.cache {
            Some(c) => c.clone(),
            None => {
                scratch = tempfile::tempdir().map_err(|e| Error::io(&std::env::temp_dir(), e))?;
                scratch.path().to_path_buf()
            }
        };
        load_frames(&manifest, dir, &cache, &params, backend, jobs, self.compute.max_pixels)
    }
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Dataset manifest: folds split by item.
    #[arg(long, required_unless_present = "features", conflicts_with = "features")]
    pub manifest: Option<PathBuf>,
    /// Feature table CSV (numeric columns, optional `fold`, `label` last): folds by row, or
    /// the table's own `fold` column.
    #[arg(long)]
    pub features: Option<PathBuf>,
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    #[arg(long, default_value_t = 10)]
    pub repeats: usize,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write the confusion matrix as a PNG heat map.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub learn: LearnArgs,
}

pub fn eval_command(a: &EvalArgs) -> Result<()> {
    let settings = EvalSettings {
        blocks: a.learn.blocks.clone(),
        classifier: a.learn.classifier_settings()?,
        codebook: a.learn.codebook_settings()?,
        folds: a.folds,
        repeats: a.repeats,
        seed: a.learn.seed,
    };
    let (report, backend) = match (&a.manifest, &a.features) {
        (Some(m), _) => {
            let backend = Backend::open(a.learn.compute.backend)?;
            (evaluate_frames(&a.learn.frames_on(m, &backend)?, &settings, true)?, Some(backend))
        }
        (None, Some(t)) => (evaluate_table(&read_feature_table(t)?, &settings, true)?, None),
        (None, None) => return Err(Error::parameter("give --manifest or --features")),
    };
    print_report(&report, a.json, backend.as_ref());
    if let Some(plot) = &a.plot {
        report.write_plot(plot)?;
    }
    Ok(())
}

/// Prints the report; its JSON says on which backend this run extracted missing frames (null
/// for a feature table).
pub fn print_report(report: &EvalReport, json: bool, backend: Option<&Backend>) {
    if json {
        let mut v = report.to_json();
        v["backend"] = backend.map(Backend::name).into();
        v["adapter"] = backend.and_then(Backend::adapter).into();
        println!("{}", serde_json::to_string_pretty(&v).expect("JSON serialises"));
    } else {
        print!("{}", report.to_text());
    }
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    #[arg(long)]
    pub manifest: PathBuf,
    /// Model file to write.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub learn: LearnArgs,
}

pub fn train_command(a: &TrainArgs) -> Result<()> {
    let frames = a.learn.frames(&a.manifest)?;
    let model = train_model(&frames, &a.learn)?;
    model.save(&a.out)?;
    if let Some(t) = &model.tuning {
        let gamma = t.gamma.map_or(String::new(), |g| format!(", {} {g}", t.width_name()));
        eprintln!(
            "clothsort train: tuned C {}{gamma}, block weights {}, inner accuracy {:.1}% \
             (defaults {:.1}%)",
            t.c,
            t.weights.describe(),
            100.0 * t.inner_accuracy,
            100.0 * t.default_accuracy
        );
    }
    eprintln!(
        "clothsort train: {} frames, labels {}, {} on {}: {}",
        frames.len(),
        model.labels.join(","),
        model.settings.kind.name(),
        model.encoder.blocks.name(),
        a.out.display()
    );
    Ok(())
}

pub fn train_model(frames: &[FrameRecord], a: &LearnArgs) -> Result<Model> {
    let params = match &a.compute.params {
        Some(p) => crate::params::FeatureParams::from_file(p)?,
        None => Default::default(),
    };
    let (blocks, codebook) = (&a.blocks, a.codebook_settings()?);
    Model::train(frames, params, blocks, &codebook, &a.classifier_settings()?, a.seed)
}

#[derive(Args, Debug)]
pub struct ClassifyArgs {
    #[arg(long)]
    pub model: PathBuf,
    #[command(flatten)]
    pub frames: ModelFramesArgs,
}

/// Depth maps for a trained model (`classify`, `adapt`), with their masks, lens and backend.
#[derive(Args, Debug)]
pub struct ModelFramesArgs {
    /// Depth maps (any format `features` reads).
    #[arg(required = true)]
    pub depth: Vec<PathBuf>,
    /// Masks, one per depth map in the same order (0 background, 1 table, 2 garment).
    #[arg(long)]
    pub mask: Vec<PathBuf>,
    /// The camera of the depth maps (wins over the model's [camera]).
    #[command(flatten)]
    pub lens: LensArgs,
    #[command(flatten)]
    pub frame: FrameArgs,
}

pub fn classify_command(c: &ClassifyArgs) -> Result<()> {
    let a = &c.frames;
    check_masks(&a.mask, &a.depth)?;
    let lens = a.lens.lens()?;
    let model = Model::load(&c.model)?;
    let params = model.frame_params()?.with_lens(lens);
    let read = a.frame.read.read_options();
    let footprint = model.pixel_footprint;
    let recogniser = Recogniser::new(model, Backend::open(a.frame.backend)?)?;
    let mut cameras = CameraTally::default();
    let result = a.depth.iter().enumerate().try_for_each(|(i, depth)| {
        let mask = a.mask.get(i).map(PathBuf::as_path);
        let c = recogniser.classify_file(&params, depth, mask, &read)?;
        println!("{}", serde_json::to_string(&c).expect("JSON serialises"));
        cameras.add(&c.camera, c.width, c.height);
        if let Some(note) = footprint.and_then(|f| footprint_note(&f, depth, &c)) {
            eprintln!("{note}");
        }
        Ok(())
    });
    cameras.print_note();
    result
}

/// The `note:` for a frame whose pixel footprint is more than 2x off the model's training
/// footprint, naming the likely cause.
fn footprint_note(model: &PixelFootprint, depth: &Path, c: &Classification) -> Option<String> {
    let ratio = model.mismatch(c.pixel_mm)?;
    let cause = match c.camera.source {
        CameraSource::Default => {
            "no camera was stated for it, and the assumed lens is likely not its own: state it \
             with --camera or --fov-deg"
        }
        CameraSource::Flag => {
            "the lens --camera / --fov-deg states, or the camera distance, differs from the \
             training frames'"
        }
        CameraSource::Params | CameraSource::Manifest => {
            "its lens or camera distance differs from the training frames': state its camera \
             with --camera or --fov-deg"
        }
    };
    Some(format!(
        "note: {}: pixel footprint {:.3} mm, {ratio:.2}x the model's training footprint \
         {:.3} mm (p10-p90 {:.3}-{:.3} mm): {cause}",
        depth.display(),
        c.pixel_mm,
        model.median_mm,
        model.p10_mm,
        model.p90_mm
    ))
}
