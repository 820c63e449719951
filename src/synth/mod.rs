//! `clothsort synth`: a seeded synthetic dataset of crumpled garments seen by depth sensors.
//!
//! The model, from the outside in:
//! - **Items** ([`garment`]): each draws a fabric (cotton jersey, jaconet, knitted wool, denim
//!   twill, terry) with its thickness, areal density, bending rigidity and texture, and a
//!   flat silhouette (torso, sleeves, legs, collar, hems) from per-category distributions
//!   that overlap.
//! - **Configurations** ([`crumple`]): the item is put on the table at a random angle, folded
//!   over itself 1-3 times (more if it does not fit the view), then gets wrinkles whose
//!   half-width follows from the fabric's bending length and thickness, and a few heaps.
//! - **Sensors** ([`sensor`]): a tilted table 0.7-0.9 m below the camera; `stereo` keeps the
//!   texture under 0.15 mm noise, `xtion` quantises, smooths and drops pixels.
//!
//! - **Piles** ([`pile`]): several garments dropped on one table, stacked in drop order, for
//!   the sorting task (pick the top garment, recognise it, grasp it on a fold, remove it).
//!
//! Every item, configuration and sensor draws from its own seeded stream, so a frame is the
//! same whatever else is generated alongside it, and the whole output is byte-identical for a
//! seed.

pub mod crumple;
pub mod garment;
pub mod pile;
pub mod random;
pub mod sensor;

use crate::error::{Error, Result};
use crate::io::{write_png_gray16, write_png_gray8, Manifest, ManifestFrame};
use crate::progress::progress_bar;
use crumple::Configuration;
use garment::{Item, CATEGORIES};
use kernels_ref::grid::Grid;
use kernels_ref::plane::Intrinsics;
use random::{stream, uniform};
use rayon::prelude::*;
use sensor::{measure, render, Scene, DEPTH_UNIT_MM};
use std::path::{Path, PathBuf};

pub use sensor::Sensor;

/// The largest frame side the generator accepts.
pub const MAX_SIDE: usize = 8192;

/// What to generate; [`SynthParams::check`] validates it once.
#[derive(Clone, Debug)]
pub struct SynthParams {
    pub categories: Vec<String>,
    pub items_per_class: usize,
    pub configs_per_item: usize,
    pub width: usize,
    pub height: usize,
    /// Each configuration is rendered by every sensor listed.
    pub sensors: Vec<Sensor>,
    pub seed: u64,
}

impl Default for SynthParams {
    /// The paper's dataset shape (5 classes x 10 items x 21 configurations) at VGA.
    fn default() -> Self {
        SynthParams {
            categories: CATEGORIES.iter().map(|c| c.to_string()).collect(),
            items_per_class: 10,
            configs_per_item: 21,
            width: 640,
            height: 480,
            sensors: vec![Sensor::Stereo],
            seed: 0,
        }
    }
}

/// Parameters that passed [`SynthParams::check`].
#[derive(Clone, Debug)]
pub struct CheckedSynthParams(SynthParams);

impl SynthParams {
    pub fn check(self) -> Result<CheckedSynthParams> {
        if self.items_per_class < 2 {
            return Err(Error::parameter(format!(
                "--items-per-class {} must be at least 2: folds split by item",
                self.items_per_class
            )));
        }
        if self.configs_per_item == 0 {
            return Err(Error::parameter("--configs-per-item must be at least 1"));
        }
        check_frames(self.width, self.height, &self.categories)?;
        if self.sensors.is_empty() || self.categories.len() < 2 {
            return Err(Error::parameter("need at least one sensor and two categories"));
        }
        Ok(CheckedSynthParams(self))
    }
}

/// The checks single-garment and pile scenes share: frame size and known categories.
pub(crate) fn check_frames(width: usize, height: usize, categories: &[String]) -> Result<()> {
    for (name, v) in [("--width", width), ("--height", height)] {
        if !(64..=MAX_SIDE).contains(&v) {
            return Err(Error::parameter(format!("{name} {v} must be in 64..={MAX_SIDE}")));
        }
    }
    if let Some(c) = categories.iter().find(|c| !CATEGORIES.contains(&c.as_str())) {
        return Err(Error::parameter(format!(
            "unknown category `{c}` (the generator knows {})",
            CATEGORIES.join(", ")
        )));
    }
    Ok(())
}

impl CheckedSynthParams {
    pub fn get(&self) -> &SynthParams {
        &self.0
    }
}

/// One generated frame: which item and configuration, and what each sensor recorded.
pub struct SynthFrame {
    pub category: String,
    pub item: String,
    pub config: usize,
    /// Depth in units of [`DEPTH_UNIT_MM`] (0 = no reading), per sensor.
    pub depth: Vec<(Sensor, Grid<u16>)>,
    /// 0 background, 1 table, 2 garment; shared by all sensors (same camera, same pose).
    pub mask: Grid<u8>,
}

/// The item id of item `i` of `category`.
pub fn item_id(category: &str, i: usize) -> String {
    format!("{category}-{i:02}")
}

/// The key of item `item` of `category` in every draw about it; `fallback_class` stands in
/// for a category the generator does not know.
fn item_key(category: &str, fallback_class: usize, item: usize) -> u64 {
    let class_key = CATEGORIES.iter().position(|c| *c == category).unwrap_or(fallback_class);
    class_key as u64 * 1_000_003 + item as u64
}

/// Item `item` of `category` (one of [`CATEGORIES`]) as every scene of run `seed` sees it:
/// the same item in a dataset frame and in a pile.
pub fn draw_item(seed: u64, category: &str, item: usize) -> Item {
    let fallback = CATEGORIES.len();
    Item::draw(category, &mut stream(seed, 1, item_key(category, fallback, item), 0))
}

/// The cloth of configuration `config` of item `item` of category number `class`, before
/// any camera sees it: the scene, the camera and the garment's height field.
pub(crate) fn frame_cloth(
    p: &SynthParams,
    class: usize,
    item: usize,
    config: usize,
) -> (Scene, Intrinsics, crumple::ClothHeights) {
    let item_key = item_key(&p.categories[class], class, item);
    let it = Item::draw(&p.categories[class], &mut stream(p.seed, 1, item_key, 0));
    let mut rng = stream(p.seed, 2, item_key, config as u64);
    let scene = Scene::draw(&mut rng);
    let cam = Intrinsics::default_for(p.width, p.height);
    let view = scene.view_mm(&cam, p.width, p.height);
    let shift = [uniform(&mut rng, -0.1, 0.1) * view[0], uniform(&mut rng, -0.1, 0.1) * view[1]];
    let cfg = Configuration::draw(&it, 0.6 * view[0].min(view[1]), shift, &mut rng);
    // Cells as large as a pixel's footprint at the table's centre.
    let cloth = cfg.heights(&it, scene.distance_mm / cam.fx);
    (scene, cam, cloth)
}

/// Generates configuration `config` of item `item` of category number `class`.
pub fn synth_frame(p: &CheckedSynthParams, class: usize, item: usize, config: usize) -> SynthFrame {
    let p = p.get();
    let category = &p.categories[class];
    let (scene, cam, cloth) = frame_cloth(p, class, item, config);
    let (z, mask) = render(&scene, &cam, p.width, p.height, &cloth);
    let item_key = item_key(category, class, item);
    let depth = p
        .sensors
        .iter()
        .map(|&s| {
            let mut noise = stream(p.seed, 3 + s as u64, item_key, config as u64);
            (s, measure(s, &z, &cam, &mut noise))
        })
        .collect();
    SynthFrame { category: category.clone(), item: item_id(category, item), config, depth, mask }
}

/// What [`synthesize`] wrote.
pub struct SynthSummary {
    pub manifest: PathBuf,
    pub frames: usize,
    pub seconds: f64,
}

/// Writes the whole dataset into `out`: `<sensor>/<category>/<item>_c<NN>_depth.png`, the
/// matching `_mask.png`, and `manifest.csv` (written last, atomically, like every file).
pub fn synthesize(p: &CheckedSynthParams, out: &Path, progress: bool) -> Result<SynthSummary> {
    let start = std::time::Instant::now();
    let q = p.get();
    let jobs: Vec<(usize, usize, usize)> = (0..q.categories.len())
        .flat_map(|c| {
            (0..q.items_per_class)
                .flat_map(move |i| (0..q.configs_per_item).map(move |k| (c, i, k)))
        })
        .collect();
    for s in &q.sensors {
        for c in &q.categories {
            let dir = out.join(s.name()).join(c);
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
    }
    let bar = progress_bar(jobs.len(), "configurations", progress);
    let rows: Vec<Vec<ManifestFrame>> = jobs
        .par_iter()
        .map(|&(c, i, k)| {
            let frame = synth_frame(p, c, i, k);
            let rows = write_frame(out, &frame)?;
            bar.inc(1);
            Ok(rows)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let manifest = Manifest { frames: rows.into_iter().flatten().collect() };
    let path = out.join("manifest.csv");
    manifest.write(&path)?;
    Ok(SynthSummary {
        manifest: path,
        frames: manifest.frames.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

fn write_frame(out: &Path, f: &SynthFrame) -> Result<Vec<ManifestFrame>> {
    let mut rows = Vec::new();
    for (sensor, depth) in &f.depth {
        let dir = out.join(sensor.name()).join(&f.category);
        let stem = format!("{}_c{:02}", f.item, f.config);
        let depth_path = dir.join(format!("{stem}_depth.png"));
        let mask_path = dir.join(format!("{stem}_mask.png"));
        write_png_gray16(&depth_path, depth)?;
        write_png_gray8(&mask_path, &f.mask)?;
        rows.push(ManifestFrame {
            depth: depth_path,
            mask: Some(mask_path),
            item: f.item.clone(),
            category: f.category.clone(),
            sensor: sensor.name().to_string(),
            depth_scale_mm: DEPTH_UNIT_MM as f32,
            camera: None,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests;
