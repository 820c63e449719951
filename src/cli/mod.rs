//! The `clothsort` command line.

use crate::bundled::{write_ctu_frame, CTU_FRAMES};
use crate::error::{Error, Result};
use crate::extract::{extract, ExtractOptions, Shard};
use crate::features::features_of_files;
use crate::features::{Backend, BackendChoice};
use crate::io::Manifest;
use crate::io::{DepthReadOptions, DEFAULT_MAX_PIXELS};
use crate::params::{CheckedParams, FeatureParams};
use crate::report::{features_json, write_maps};
use clap::{Args, Parser, Subcommand};
use kernels_ref::shape_index::SI_CLASS_NAMES;
use std::path::{Path, PathBuf};

mod adapt;
mod camera;
mod check_gpu;
mod experiments;
pub mod flags;
mod learn;
mod robustness;
mod serve;
mod sort;
mod synth;
pub use camera::LensArgs;
pub use check_gpu::CheckGpuArgs;
pub use experiments::ExperimentsArgs;
pub use learn::{ClassifyArgs, EvalArgs, LearnArgs, TrainArgs};
pub use robustness::RobustnessArgs;
pub use serve::ServeArgs;
pub use sort::{CameraArgs, SortParamArgs, SortSceneArgs, SortSimArgs};
pub use synth::SynthArgs;

#[derive(Parser, Debug)]
#[command(name = "clothsort", version, about = "Garment recognition from one depth map")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Per-frame features of one depth map, as one JSON object on stdout.
    Features(FeaturesArgs),
    /// The main job on embedded data: synthesises a small dataset, cross-validates L-S-T-B
    /// by item, trains a model and classifies the three bundled real depth maps with it.
    Demo(DemoArgs),
    /// Per-frame features of a whole dataset (resumable, shardable) into a folder.
    Extract(ExtractArgs),
    /// Prints every stage parameter with its default value.
    Params(ParamsArgs),
    /// Cross-validated accuracy of a feature set and classifier (folds split by item).
    Eval(EvalArgs),
    /// Trains a model on a whole dataset.
    Train(TrainArgs),
    /// Categories of depth maps, one JSON line each, with a trained model.
    Classify(ClassifyArgs),
    /// Adapts a trained model to another sensor from unlabeled depth maps of it (at least 2,
    /// better 50 or more; moment matching of the raw features, see docs/robustness.md).
    Adapt(adapt::AdaptArgs),
    /// The paper's comparisons (Tables I-III, codebook-size curve) on a dataset, into a report.
    Experiments(ExperimentsArgs),
    /// Train-condition x test-condition accuracy matrices (conditions: the manifest's
    /// `sensor` column) for L-S-T-B and its blocks, into a report with heat maps.
    Robustness(RobustnessArgs),
    /// Generates a synthetic dataset of crumpled garments (depth, masks, manifest.csv), or
    /// piles of garments for the sorting task (--scene pile).
    Synth(SynthArgs),
    /// Segments a pile, picks the top garment, recognises it and finds its grasp points.
    SortScene(SortSceneArgs),
    /// The sorting loop on generated piles: Table IV, segmentation IoU, grasp success.
    SortSim(SortSimArgs),
    /// Answers classification requests over HTTP with a model loaded once (see README).
    Serve(ServeArgs),
    /// Compares this machine's GPU backend with the CPU reference on real depth maps (default:
    /// the bundled CTU frames), check by check with the conformance tolerances.
    CheckGpu(CheckGpuArgs),
}

#[derive(Args, Debug)]
pub struct ExtractArgs {
    /// Dataset manifest: CSV with columns depth,mask,item,category,sensor,depth_scale_mm.
    #[arg(long)]
    pub manifest: PathBuf,
    /// Output folder: frames/<key>.json, frames/<key>.bsp.npy and index.csv.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub compute: ComputeArgs,
    /// Do only frames k with k % N == I (e.g. a job array's index): I/N.
    #[arg(long, default_value = "0/1")]
    pub shard: Shard,
}

/// How a frame is read: the depth unit and the size limit.
#[derive(Args, Debug, Clone)]
pub struct ReadArgs {
    /// Millimetres per stored depth unit (0.1 for the paper's robot-head PNGs).
    #[arg(long, default_value_t = 1.0)]
    pub depth_scale: f32,
    /// Refuse frames with more pixels than this.
    #[arg(long, default_value_t = DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
}

impl ReadArgs {
    pub fn read_options(&self) -> DepthReadOptions {
        DepthReadOptions { depth_scale_mm: self.depth_scale, max_pixels: self.max_pixels }
    }
}

/// How `features` reads and processes its frame.
#[derive(Args, Debug, Clone)]
pub struct InputArgs {
    #[command(flatten)]
    pub read: ReadArgs,
    /// TOML or JSON file overriding stage parameters (see `clothsort params`).
    #[arg(long)]
    pub params: Option<PathBuf>,
    #[command(flatten)]
    pub lens: LensArgs,
    /// Where the stages run: auto (GPU when an adapter exists), gpu or cpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

/// How the commands that take a model read and process one frame (`classify`, `sort-scene`).
#[derive(Args, Debug, Clone)]
pub struct FrameArgs {
    #[command(flatten)]
    pub read: ReadArgs,
    /// Where the stages run: auto (GPU when an adapter exists), gpu or cpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

/// The options of the commands that extract the features of a dataset (`extract`,
/// `experiments` and the learning commands, through [`LearnArgs`]): threads, stage
/// parameters, frame size limit and backend.
#[derive(Args, Debug, Clone)]
pub struct ComputeArgs {
    /// Worker threads for feature extraction (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// TOML or JSON file overriding stage parameters.
    #[arg(long)]
    pub params: Option<PathBuf>,
    #[command(flatten)]
    pub lens: LensArgs,
    /// Refuse frames with more pixels than this.
    #[arg(long, default_value_t = DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
    /// Where feature extraction runs: auto (GPU when an adapter exists), gpu or cpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

impl ComputeArgs {
    /// The checked stage parameters of `--params` with the lens of `--camera` / `--fov-deg`.
    pub fn params(&self) -> Result<CheckedParams> {
        Ok(load_params(self.params.as_deref())?.with_lens(self.lens.lens()?))
    }
}

#[derive(Args, Debug)]
pub struct FeaturesArgs {
    /// Depth map: 16-bit PNG, 32-bit float or 16-bit TIFF, .npy (f32, f64, u16, i32) or PFM.
    pub depth: PathBuf,
    /// Mask PNG: 0 background, 1 table, 2 garment (or 0 / non-zero = garment).
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// Write intermediate maps and pictures into this directory.
    #[arg(long)]
    pub maps: Option<PathBuf>,
    /// Indent the JSON.
    #[arg(long)]
    pub pretty: bool,
    /// Also compute the FINDDD baseline's descriptors (off by default: no block of the
    /// method reads them, and they cost about a fifth of a 4-MP frame).
    #[arg(long)]
    pub finddd: bool,
    /// Add `gpu_traffic` to the JSON: the frame's dispatches, submissions, host round trips
    /// and bytes uploaded and read back on the GPU backend (null on the CPU); and
    /// `gpu_pass_ms`: each stage's passes and their device time from timestamp queries
    /// (null on the CPU and on adapters without timestamps).
    #[arg(long)]
    pub profile: bool,
    #[command(flatten)]
    pub input: InputArgs,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Where to write each frame's maps and pictures.
    #[arg(long, default_value = "demo-output")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct ParamsArgs {
    /// Print JSON instead of TOML.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Features(a) => features(&a),
        Command::Demo(a) => demo(&a),
        Command::Extract(a) => extract_command(&a),
        Command::Synth(a) => synth::synth_command(&a),
        Command::Eval(a) => learn::eval_command(&a),
        Command::Train(a) => learn::train_command(&a),
        Command::Classify(a) => learn::classify_command(&a),
        Command::Adapt(a) => adapt::adapt_command(&a),
        Command::Experiments(a) => experiments::experiments_command(&a),
        Command::Robustness(a) => robustness::robustness_command(&a),
        Command::SortScene(a) => sort::sort_scene_command(&a),
        Command::SortSim(a) => sort::sort_sim_command(&a),
        Command::Serve(a) => serve::serve_command(&a),
        Command::CheckGpu(a) => check_gpu::check_gpu_command(&a),
        Command::Params(a) => {
            print!("{}", FeatureParams::default().to_text(a.json));
            Ok(())
        }
    }
}

/// `--mask` given once per depth map, or not at all.
pub(crate) fn check_masks(masks: &[PathBuf], depths: &[PathBuf]) -> Result<()> {
    if !masks.is_empty() && masks.len() != depths.len() {
        return Err(Error::parameter(format!(
            "{} --mask for {} depth maps: give one per depth map or none",
            masks.len(),
            depths.len()
        )));
    }
    Ok(())
}

pub(crate) fn load_params(path: Option<&Path>) -> Result<CheckedParams> {
    match path {
        Some(p) => FeatureParams::from_file(p)?.check(),
        None => Ok(CheckedParams::default()),
    }
}

fn features(a: &FeaturesArgs) -> Result<()> {
    let params = load_params(a.input.params.as_deref())?
        .with_lens(a.input.lens.lens()?)
        .with_finddd(a.finddd);
    let backend = Backend::open(a.input.backend)?;
    if let Some(engine) = backend.engine() {
        engine.set_pass_timing(a.profile);
    }
    let read = a.input.read.read_options();
    let f =
        features_of_files(&backend, &a.depth, a.mask.as_deref(), &read, &params, a.maps.is_some())?;
    if let Some(dir) = &a.maps {
        write_maps(&f, dir)?;
    }
    let mut cameras = crate::camera::CameraTally::default();
    cameras.add(&f.camera, f.width, f.height);
    cameras.print_note();
    let mut v = features_json(&f, backend.adapter());
    if a.profile {
        let traffic = serde_json::to_value(f.gpu_traffic).expect("counts serialise");
        let passes = serde_json::to_value(&f.gpu_pass_times).expect("times serialise");
        let object = v.as_object_mut().expect("features JSON is an object");
        object.insert("gpu_traffic".into(), traffic);
        object.insert("gpu_pass_ms".into(), passes);
    }
    let text = if a.pretty { serde_json::to_string_pretty(&v) } else { serde_json::to_string(&v) };
    println!("{}", text.expect("JSON values serialise"));
    Ok(())
}

fn demo(a: &DemoArgs) -> Result<()> {
    use crate::eval::{evaluate_frames, EvalSettings};
    use crate::fusion::BlockSet;
    use crate::synth::{synthesize, SynthParams};
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let scratch = tempfile::tempdir().map_err(|e| Error::io(&std::env::temp_dir(), e))?;

    // 1. A small synthetic dataset: 5 categories x 5 items x 6 configurations.
    let data = scratch.path().join("synth");
    std::fs::create_dir_all(&data).map_err(|e| Error::io(&data, e))?;
    // Xtion frames, like the real ones the model will be applied to at the end.
    let synth = SynthParams {
        items_per_class: 5,
        configs_per_item: 6,
        sensors: vec![crate::synth::Sensor::Xtion],
        ..SynthParams::default()
    };
    eprintln!("1/4 synthesising 150 Xtion frames (5 categories x 5 items x 6 configurations)");
    let s = synthesize(&synth.check()?, &data, true)?;

    // 2. Per-frame features.
    eprintln!("2/4 extracting features");
    let learn = LearnArgs::parse_defaults(scratch.path().join("features"));
    let backend = Backend::open(learn.compute.backend)?;
    let frames = learn.frames_on(&s.manifest, &backend)?;

    // 3. Item-level cross-validation of L-S-T-B and L-S-T with SVM RBF.
    eprintln!("3/4 5-fold cross-validation by item");
    let settings = EvalSettings { repeats: 1, ..EvalSettings::default() };
    let report = evaluate_frames(&frames, &settings, true)?;
    let global = EvalSettings { blocks: "L,S,T".parse::<BlockSet>().expect("valid"), ..settings };
    let global = evaluate_frames(&frames, &global, true)?;
    print!("{}", report.to_text());
    let (m, sd) = global.accuracy();
    println!("L-S-T (global blocks only): {:.1} +- {:.1} %", 100.0 * m, 100.0 * sd);
    report.write_plot(&a.out.join("confusion.png"))?;

    // 4. A model of the whole set, applied to the real CTU depth maps.
    eprintln!("4/4 training on all 150 frames, classifying the bundled real depth maps");
    let model = learn::train_model(&frames, &learn)?;
    model.save(&a.out.join("demo.model"))?;
    let params = CheckedParams::default();
    let read = DepthReadOptions::default();
    let recogniser = crate::recogniser::Recogniser::new(model, backend.clone())?;
    println!("\nreal CTU frames (ASUS Xtion), classified by the synthetic-data model:");
    println!(
        "{:<10} {:<17} {:>8} {:>7} {:>6}  {:<8} dominant shape classes",
        "frame", "garment", "pixels", "ridges", "ms", "category"
    );
    for (name, what, _) in CTU_FRAMES {
        let path = write_ctu_frame(scratch.path(), name)?;
        let f = features_of_files(&backend, &path, None, &read, &params, true)?;
        write_maps(&f, &a.out.join(name))?;
        let c = recogniser.classify_file(&params, &path, None, &read)?;
        println!(
            "{name:<10} {what:<17} {:>8} {:>7} {:>6.0}  {:<8} {}",
            f.heights.garment.count(),
            f.ridge_pixels,
            c.timings_ms["total"].as_f64().unwrap_or(0.0),
            c.category,
            dominant_classes(&f.blocks.si)
        );
    }
    println!(
        "confusion matrix: {0}/confusion.png, model: {0}/demo.model, maps: {0}/<frame>/",
        a.out.display()
    );
    Ok(())
}

/// The three largest shape-index classes with their share of the classified pixels.
fn dominant_classes(si: &[f32]) -> String {
    let mut order: Vec<usize> = (0..si.len()).collect();
    order.sort_by(|&a, &b| si[b].total_cmp(&si[a]));
    // L2 normalisation keeps the counts' proportions, so a value over the sum is a share.
    let sum: f32 = si.iter().sum();
    order
        .iter()
        .take(3)
        .map(|&c| {
            format!("{} {:.0}%", SI_CLASS_NAMES[c], 100.0 * si[c] / sum.max(f32::MIN_POSITIVE))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn extract_command(a: &ExtractArgs) -> Result<()> {
    let params = a.compute.params()?;
    let manifest = Manifest::read(&a.manifest)?;
    let dir = a.manifest.parent().unwrap_or(Path::new("."));
    let jobs = jobs(a.compute.jobs)?;
    let opts = ExtractOptions {
        out: a.out.clone(),
        backend: Backend::open(a.compute.backend)?,
        jobs,
        shard: a.shard,
        max_pixels: a.compute.max_pixels,
    };
    let s = extract(&manifest, dir, &params, &opts)?;
    s.cameras.print_note();
    let rate = if s.seconds > 0.0 { s.computed as f64 / s.seconds } else { 0.0 };
    println!("shard {}/{}: {} frames", a.shard.index, a.shard.count, s.in_shard);
    println!("  already done  {:>7}", s.already_done);
    println!("  computed      {:>7}  ({:.2} frames/s, {:.1} s)", s.computed, rate, s.seconds);
    println!("  failed        {:>7}", s.failed.len());
    for (depth, why) in &s.failed {
        println!("    {}: {why}", depth.display());
    }
    println!("outputs: {}/frames/, index: {}/index.csv", a.out.display(), a.out.display());
    match s.failed.len() {
        0 => Ok(()),
        n => Err(Error::input(format!("{n} frame(s) failed; see the list above"))),
    }
}

/// `--jobs`, defaulting to every core.
fn jobs(requested: Option<usize>) -> Result<usize> {
    let jobs =
        requested.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(Error::parameter("--jobs must be at least 1"));
    }
    Ok(jobs)
}
