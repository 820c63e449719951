//! `sort-scene` and `sort-sim`: the sorting perception on one frame, and its simulation.

use super::{FrameArgs, LensArgs};
use crate::camera::{CameraSensor, CameraTally, SceneCamera};
use crate::error::{Error, Result};
use crate::features::{Backend, BackendChoice};
use crate::io::Source;
use crate::model::Model;
use crate::recogniser::Recogniser;
use crate::sorting::{scene_json, sort_scene_depth, SceneResult, SortParams};
use clap::Args;
use std::path::{Path, PathBuf};

/// Pinhole intrinsics of the depth camera, for the features and the grasps' camera
/// coordinates: --camera or --fov-deg, or any of --fx --fy --cx --cy (the rest from the
/// model's [camera] or the sensor's defaults), over the model's [camera], over --sensor's.
#[derive(Args, Debug, Clone)]
pub struct CameraArgs {
    /// Which defaults the intrinsics take when nothing states them (then with a note).
    #[arg(long, value_enum, default_value_t = CameraSensor::Stereo)]
    pub sensor: CameraSensor,
    #[command(flatten)]
    pub lens: LensArgs,
    #[arg(long, conflicts_with_all = ["camera", "fov_deg"])]
    pub fx: Option<f64>,
    #[arg(long, conflicts_with_all = ["camera", "fov_deg"])]
    pub fy: Option<f64>,
    #[arg(long, conflicts_with_all = ["camera", "fov_deg"])]
    pub cx: Option<f64>,
    #[arg(long, conflicts_with_all = ["camera", "fov_deg"])]
    pub cy: Option<f64>,
}

impl CameraArgs {
    /// The library's camera from the flags (a bad --camera / --fov-deg named by its flag).
    pub fn scene_camera(&self) -> Result<SceneCamera> {
        Ok(SceneCamera {
            sensor: self.sensor,
            lens: self.lens.lens()?,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        })
    }
}

/// Felzenszwalb-Huttenlocher parameters and the rest of the sorting perception.
#[derive(Args, Debug, Clone)]
pub struct SortParamArgs {
    /// TOML or JSON file of sorting parameters (`[segmentation]`, `[grasp]`, ...); the flags
    /// below override it.
    #[arg(long)]
    pub sort_params: Option<PathBuf>,
    /// FH scale: larger k, larger segments.
    #[arg(long)]
    pub k: Option<f64>,
    /// FH: segments smaller than this (px) merge with a neighbour.
    #[arg(long)]
    pub min_size: Option<usize>,
    /// FH: Gaussian smoothing of the heights before the edge weights (px).
    #[arg(long)]
    pub sigma: Option<f64>,
}

impl SortParamArgs {
    pub fn params(&self) -> Result<SortParams> {
        let mut p = match &self.sort_params {
            Some(path) => load_sort_params(path)?,
            None => SortParams::default(),
        };
        if let Some(k) = self.k {
            p.segmentation.k = k;
        }
        if let Some(m) = self.min_size {
            p.segmentation.min_size = m;
        }
        if let Some(s) = self.sigma {
            p.segmentation.sigma = s;
        }
        p.check()?;
        Ok(p)
    }
}

fn load_sort_params(path: &Path) -> Result<SortParams> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let parsed = if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text).map_err(|e| e.to_string())
    } else {
        toml::from_str(&text).map_err(|e| e.to_string())
    };
    parsed.map_err(|e| Error::parameter(format!("{}: {e}", path.display())))
}

#[derive(Args, Debug)]
pub struct SortSceneArgs {
    /// Depth map of the pile (any format `features` reads).
    pub depth: PathBuf,
    #[arg(long)]
    pub model: PathBuf,
    /// PNG of the table's area: non-zero = table or what lies on it, 0 = ignore.
    #[arg(long)]
    pub mask_table: Option<PathBuf>,
    /// Print the result as one JSON object (default: a short summary).
    #[arg(long)]
    pub json: bool,
    /// Draw segments, target and grasps over the depth into this PNG.
    #[arg(long)]
    pub viz: Option<PathBuf>,
    #[command(flatten)]
    pub frame: FrameArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    #[command(flatten)]
    pub sort: SortParamArgs,
}

pub fn sort_scene_command(a: &SortSceneArgs) -> Result<()> {
    let sort = a.sort.params()?;
    let recogniser = Recogniser::new(Model::load(&a.model)?, Backend::open(a.frame.backend)?)?;
    let read = a.frame.read.read_options();
    let camera = a.camera.scene_camera()?;
    let mask = a.mask_table.as_deref().map(Source::File);
    let depth_file = Source::File(&a.depth);
    let (depth, result) =
        sort_scene_depth(&recogniser, &sort, &camera, &depth_file, mask.as_ref(), &read)?;
    let (w, h) = (depth.width(), depth.height());
    let mut cameras = CameraTally::default();
    cameras.add(&camera.resolve(w, h, recogniser.model().feature_params.camera)?, w, h);
    cameras.print_note();
    if let Some(path) = &a.viz {
        crate::sorting::viz::write_scene_png(path, &depth, &result)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&scene_json(&a.depth, &result)).expect("JSON"));
    } else {
        print_summary(&a.depth, &result);
    }
    Ok(())
}

fn print_summary(depth: &Path, r: &SceneResult) {
    println!("{}: {} segments, {} on top", depth.display(), r.segments.len(), {
        r.segments.iter().filter(|s| s.on_top).count()
    });
    match (r.target, &r.category) {
        (Some(t), Some(c)) => println!("target: segment {t}, {c}"),
        _ => println!("target: none (empty table)"),
    }
    for (i, g) in r.grasps.iter().enumerate() {
        let at = g
            .camera_mm
            .map_or("-".to_string(), |p| format!("({:.0}, {:.0}, {:.0}) mm", p[0], p[1], p[2]));
        println!(
            "grasp {}: pixel ({}, {}), {at}, fold {:.1} mm wide, {:.1} mm high",
            i + 1,
            g.pixel[0],
            g.pixel[1],
            g.width_mm,
            g.height_mm
        );
    }
    let total = r.timings_ms.last().map_or(0.0, |t| t.1);
    println!("{:.0} ms on {}", total, r.backend);
}

#[derive(Args, Debug)]
pub struct SortSimArgs {
    #[arg(long)]
    pub model: PathBuf,
    /// Piles to sort.
    #[arg(long, default_value_t = 10)]
    pub piles: usize,
    /// Garments per pile.
    #[arg(long, default_value_t = 5)]
    pub garments: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which sensor the robot sees the piles with.
    #[arg(long, value_enum, default_value_t = CameraSensor::Stereo)]
    pub sensor: CameraSensor,
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    #[arg(long, default_value_t = 480)]
    pub height: usize,
    /// Piles draw items from this index of every category on (a default dataset trains on
    /// items 0-9, so 10 gives garments the model has never seen).
    #[arg(long, default_value_t = 10)]
    pub item_offset: usize,
    /// Grasps tried per garment before a person takes it away.
    #[arg(long, default_value_t = 5)]
    pub max_tries: usize,
    /// How far (px) from a true crest of the garment a grasp may land and still hold.
    #[arg(long, default_value_t = 2)]
    pub crest_tolerance: usize,
    /// Write `sort-sim.json` and `sort-sim.md` into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With --out: also draw every iteration (segments, target, grasps, the garment's true
    /// crests in green) as `pile_PP_step_S.png`.
    #[arg(long, requires = "out")]
    pub viz: bool,
    /// Where the recognition runs: auto (GPU when an adapter exists), gpu or cpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    #[command(flatten)]
    pub sort: SortParamArgs,
}

pub fn sort_sim_command(a: &SortSimArgs) -> Result<()> {
    use crate::sorting::sim::{run_sim, SimSettings};
    use crate::synth::pile::PileParams;
    let sort = a.sort.params()?;
    let model = Model::load(&a.model)?;
    let piles = PileParams {
        garments: a.garments,
        categories: model.labels.clone(),
        item_offset: a.item_offset,
        width: a.width,
        height: a.height,
        sensors: vec![match a.sensor {
            CameraSensor::Stereo => crate::synth::Sensor::Stereo,
            CameraSensor::Xtion => crate::synth::Sensor::Xtion,
        }],
        seed: a.seed,
        piles: a.piles,
        ..PileParams::default()
    }
    .check()?;
    if a.max_tries == 0 {
        return Err(Error::parameter("--max-tries must be at least 1"));
    }
    let params = model.frame_params()?;
    let recogniser = Recogniser::new(model, Backend::open(a.backend)?)?;
    let settings = SimSettings {
        piles,
        sort,
        max_tries: a.max_tries,
        crest_tolerance_px: a.crest_tolerance,
        show_progress: true,
        viz_dir: a.viz.then(|| a.out.clone()).flatten(),
    };
    if let Some(dir) = &settings.viz_dir {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let report = run_sim(&recogniser, &params, &settings)?;
    let md = report.markdown();
    print!("{md}");
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let json = serde_json::to_vec_pretty(&report).expect("a report serialises");
        crate::io::write_atomic(&dir.join("sort-sim.json"), |w| w.write_all(&json))?;
        crate::io::write_atomic(&dir.join("sort-sim.md"), |w| w.write_all(md.as_bytes()))?;
    }
    Ok(())
}
