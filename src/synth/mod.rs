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
//! - **Conditions** ([`conditions`]): lens, distance, resolution, noise scale, depth unit and
//!   [`randomise`]d garments, several per dataset if wanted, all seeing the same cloth.
//!
//! - **Piles** ([`pile`]): several garments dropped on one table, stacked in drop order, for
//!   the sorting task (pick the top garment, recognise it, grasp it on a fold, remove it).
//!
//! Every item, configuration and sensor draws from its own seeded stream, so a frame is the
//! same whatever else is generated alongside it, and the whole output is byte-identical for a
//! seed.

pub mod conditions;
pub mod crumple;
pub mod garment;
pub mod pile;
pub mod random;
pub mod randomise;
pub mod sensor;

use crate::error::{Error, Result};
use crate::io::{write_png_gray16, write_png_gray8, Manifest, ManifestFrame};
use crate::progress::progress_bar;
use crumple::Configuration;
use garment::{Item, CATEGORIES};
use kernels_ref::grid::Grid;
use kernels_ref::plane::Intrinsics;
use random::{stream, uniform};
use randomise::{OnTable, TableSurface};
use rayon::prelude::*;
use sensor::{measure, render, Scene};
use std::path::{Path, PathBuf};

pub use conditions::{read_conditions, Condition};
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
    /// Multiplies each sensor model's depth noise (1 = the model's own, 0 = none).
    pub noise_scale: f64,
    /// Millimetres per unit of the written 16-bit depth PNGs (the manifest's
    /// `depth_scale_mm`).
    pub depth_unit_mm: f64,
    /// Horizontal field of view of the camera (degrees).
    pub fov_deg: f64,
    /// Camera-to-table range (mm); `None`: 700-900 mm, scaled by tan(29 deg) / tan(fov / 2)
    /// so that a narrower lens sees the same table area.
    pub distance_mm: Option<[f64; 2]>,
    /// Domain randomisation of garments and table ([`randomise`]).
    pub randomise: bool,
    /// When not empty, the conditions every configuration is rendered under, in place of
    /// `sensors` and the knobs above (width, height, noise_scale, depth_unit_mm, fov_deg,
    /// distance_mm, randomise).
    pub conditions: Vec<Condition>,
}

impl Default for SynthParams {
    /// The paper's dataset shape (5 classes x 10 items x 21 configurations) at VGA.
    fn default() -> Self {
        let c = Condition::default();
        SynthParams {
            categories: CATEGORIES.iter().map(|c| c.to_string()).collect(),
            items_per_class: 10,
            configs_per_item: 21,
            width: c.width,
            height: c.height,
            sensors: vec![Sensor::Stereo],
            seed: 0,
            noise_scale: c.noise_scale,
            depth_unit_mm: c.depth_unit_mm,
            fov_deg: c.fov_deg,
            distance_mm: c.distance_mm,
            randomise: c.randomise,
            conditions: Vec::new(),
        }
    }
}

/// Parameters that passed [`SynthParams::check`], with the conditions they render under.
#[derive(Clone, Debug)]
pub struct CheckedSynthParams(SynthParams, Vec<Condition>);

impl SynthParams {
    pub fn check(self) -> Result<CheckedSynthParams> {
        if self.items_per_class < 2 {
            return Err(Error::parameter(format!(
                "`items_per_class` {} must be at least 2: folds split by item",
                self.items_per_class
            )));
        }
        if self.configs_per_item == 0 {
            return Err(Error::parameter("`configs_per_item` must be at least 1"));
        }
        check_frames(self.width, self.height, &self.categories)?;
        if self.sensors.is_empty() || self.categories.len() < 2 {
            return Err(Error::parameter("need at least one sensor and two categories"));
        }
        let setting = |key: &str| format!("`{key}`");
        for c in self.knob_conditions() {
            c.check(&setting)?;
        }
        for (i, c) in self.conditions.iter().enumerate() {
            c.check(&|key| format!("condition `{}`: {key}", c.name))?;
            if !conditions::filename_safe(&c.name) {
                return Err(Error::parameter(format!(
                    "condition name `{}` is no folder name",
                    c.name
                )));
            }
            if self.conditions[..i].iter().any(|d| d.name == c.name) {
                return Err(Error::parameter(format!("condition name `{}` given twice", c.name)));
            }
        }
        let conditions = self.effective_conditions();
        Ok(CheckedSynthParams(self, conditions))
    }

    /// One condition per sensor of `sensors`, named after it, with the knobs' camera.
    fn knob_conditions(&self) -> Vec<Condition> {
        self.sensors
            .iter()
            .map(|&s| Condition {
                name: s.name().to_string(),
                sensor: s,
                noise_scale: self.noise_scale,
                depth_unit_mm: self.depth_unit_mm,
                fov_deg: self.fov_deg,
                distance_mm: self.distance_mm,
                width: self.width,
                height: self.height,
                randomise: self.randomise,
            })
            .collect()
    }

    /// The conditions every configuration is rendered under: `conditions`, or one per
    /// sensor with the knobs.
    pub fn effective_conditions(&self) -> Vec<Condition> {
        if self.conditions.is_empty() {
            self.knob_conditions()
        } else {
            self.conditions.clone()
        }
    }
}

/// The checks single-garment and pile scenes share: frame size and known categories.
pub(crate) fn check_frames(width: usize, height: usize, categories: &[String]) -> Result<()> {
    for (name, v) in [("`width`", width), ("`height`", height)] {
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

    /// The conditions every configuration is rendered under.
    pub fn conditions(&self) -> &[Condition] {
        &self.1
    }
}

/// One generated frame under the single-condition knobs (`sensors`, `width`, ...; not
/// `conditions`, see [`synth_views`]): which item and configuration, and what each sensor
/// recorded.
pub struct SynthFrame {
    pub category: String,
    pub item: String,
    pub config: usize,
    /// Depth in units of `depth_unit_mm` (0 = no reading), per sensor.
    pub depth: Vec<(Sensor, Grid<u16>)>,
    /// 0 background, 1 table, 2 garment; shared by all sensors (same camera, same pose).
    pub mask: Grid<u8>,
    /// The camera every sensor saw it with.
    pub camera: Intrinsics,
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

/// One configuration of an item before any sensor sees it.
pub struct FrameCloth {
    pub scene: Scene,
    pub camera: Intrinsics,
    pub item: Item,
    pub configuration: Configuration,
    pub cloth: crumple::ClothHeights,
    /// The table's bow and texture, when randomised.
    pub table: Option<TableSurface>,
}

/// The cloth of configuration `config` of item `item` of category number `class` under
/// condition `cond`: the scene, the camera and the garment's height field.
///
/// The cloth (item, folds, wrinkles, heaps, pose) is drawn for the view of the default lens
/// at the reference distance (700-900 mm) at the condition's aspect ratio, whatever its lens
/// and distance, so conditions of one aspect ratio see the same cloth; only the grid it is
/// sampled on follows the condition's pixel footprint. With `randomise` the item, the
/// configuration and the table draw extras from streams of their own.
pub fn frame_cloth(
    p: &SynthParams,
    cond: &Condition,
    class: usize,
    item: usize,
    config: usize,
) -> FrameCloth {
    let (w, h) = (cond.width, cond.height);
    let item_key = item_key(&p.categories[class], class, item);
    let mut it = Item::draw(&p.categories[class], &mut stream(p.seed, 1, item_key, 0));
    if cond.randomise {
        it.randomise(&mut stream(p.seed, 40, item_key, 0));
    }
    let mut rng = stream(p.seed, 2, item_key, config as u64);
    let mut scene = Scene::draw(&mut rng);
    let view = scene.view_mm(&Intrinsics::default_for(w, h), w, h);
    let shift = [uniform(&mut rng, -0.1, 0.1) * view[0], uniform(&mut rng, -0.1, 0.1) * view[1]];
    let mut cfg = Configuration::draw(&it, 0.6 * view[0].min(view[1]), shift, &mut rng);
    let table = cond.randomise.then(|| {
        let mut extra = stream(p.seed, 41, item_key, config as u64);
        cfg.randomise(&mut extra);
        TableSurface::draw(&mut extra)
    });
    scene.distance_mm = cond.distance_for(scene.distance_mm);
    let camera = cond.camera();
    // Cells as large as a pixel's footprint at the table's centre.
    let cloth = cfg.heights(&it, scene.distance_mm / camera.fx);
    FrameCloth { scene, camera, item: it, configuration: cfg, cloth, table }
}

/// True depth (mm) and mask of `cloth` seen by its camera at `width` x `height`.
fn render_cloth(c: &FrameCloth, width: usize, height: usize) -> (Grid<f32>, Grid<u8>) {
    match &c.table {
        None => render(&c.scene, &c.camera, width, height, &c.cloth),
        Some(table) => {
            render(&c.scene, &c.camera, width, height, &OnTable { cloth: &c.cloth, table })
        }
    }
}

/// One condition's view of a configuration.
pub struct SynthView {
    /// Index into the conditions ([`CheckedSynthParams::conditions`]).
    pub condition: usize,
    /// Depth in units of the condition's `depth_unit_mm` (0 = no reading).
    pub depth: Grid<u16>,
    /// 0 background, 1 table, 2 garment.
    pub mask: Grid<u8>,
    pub camera: Intrinsics,
}

/// Configuration `config` of item `item` of category number `class` under each of
/// `conditions` (those sharing a camera share one rendering).
fn views_under(
    p: &SynthParams,
    conditions: &[Condition],
    class: usize,
    item: usize,
    config: usize,
) -> Vec<SynthView> {
    let key = item_key(&p.categories[class], class, item);
    let mut rendered: Vec<(_, Grid<f32>, Grid<u8>, Intrinsics)> = Vec::new();
    let mut out = Vec::with_capacity(conditions.len());
    for (i, cond) in conditions.iter().enumerate() {
        let rk = cond.render_key();
        let at = match rendered.iter().position(|r| r.0 == rk) {
            Some(at) => at,
            None => {
                let cloth = frame_cloth(p, cond, class, item, config);
                let (z, mask) = render_cloth(&cloth, cond.width, cond.height);
                rendered.push((rk, z, mask, cloth.camera));
                rendered.len() - 1
            }
        };
        let (_, z, mask, camera) = &rendered[at];
        let s = cond.sensor;
        let mut noise = stream(p.seed, 3 + s as u64, key, config as u64);
        let depth = measure(s, z, camera, &mut noise, cond.readout());
        out.push(SynthView { condition: i, depth, mask: mask.clone(), camera: *camera });
    }
    out
}

/// Configuration `config` of item `item` of category number `class` under every condition
/// of `p` (its `conditions`, or one per sensor).
pub fn synth_views(
    p: &CheckedSynthParams,
    class: usize,
    item: usize,
    config: usize,
) -> Vec<SynthView> {
    views_under(p.get(), p.conditions(), class, item, config)
}

/// Generates configuration `config` of item `item` of category number `class` under the
/// single-condition knobs.
pub fn synth_frame(p: &CheckedSynthParams, class: usize, item: usize, config: usize) -> SynthFrame {
    let q = p.get();
    let category = &q.categories[class];
    let conditions = q.knob_conditions();
    let views = views_under(q, &conditions, class, item, config);
    let (mask, camera) = (views[0].mask.clone(), views[0].camera);
    let depth = views.into_iter().map(|v| (conditions[v.condition].sensor, v.depth)).collect();
    SynthFrame {
        category: category.clone(),
        item: item_id(category, item),
        config,
        depth,
        mask,
        camera,
    }
}

/// What [`synthesize`] wrote.
pub struct SynthSummary {
    pub manifest: PathBuf,
    pub frames: usize,
    pub seconds: f64,
}

/// Writes the whole dataset into `out`: `<condition>/<category>/<item>_c<NN>_depth.png`
/// (a condition is named after its sensor unless a conditions file names it), the matching
/// `_mask.png`, and `manifest.csv` (written last, atomically, like every file) with each
/// frame's camera.
pub fn synthesize(p: &CheckedSynthParams, out: &Path, progress: bool) -> Result<SynthSummary> {
    let start = std::time::Instant::now();
    let q = p.get();
    let jobs: Vec<(usize, usize, usize)> = (0..q.categories.len())
        .flat_map(|c| {
            (0..q.items_per_class)
                .flat_map(move |i| (0..q.configs_per_item).map(move |k| (c, i, k)))
        })
        .collect();
    for cond in p.conditions() {
        for c in &q.categories {
            let dir = out.join(&cond.name).join(c);
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
    }
    let bar = progress_bar(jobs.len(), "configurations", progress);
    let rows: Vec<Vec<ManifestFrame>> = jobs
        .par_iter()
        .map(|&(c, i, k)| {
            let views = synth_views(p, c, i, k);
            let rows = views
                .iter()
                .map(|v| write_view(out, p, &q.categories[c], &item_id(&q.categories[c], i), k, v))
                .collect::<Result<_>>()?;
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

fn write_view(
    out: &Path,
    p: &CheckedSynthParams,
    category: &str,
    item: &str,
    config: usize,
    v: &SynthView,
) -> Result<ManifestFrame> {
    let cond = &p.conditions()[v.condition];
    let dir = out.join(&cond.name).join(category);
    let stem = format!("{item}_c{config:02}");
    let depth_path = dir.join(format!("{stem}_depth.png"));
    let mask_path = dir.join(format!("{stem}_mask.png"));
    write_png_gray16(&depth_path, &v.depth)?;
    write_png_gray8(&mask_path, &v.mask)?;
    Ok(ManifestFrame {
        depth: depth_path,
        mask: Some(mask_path),
        item: item.to_string(),
        category: category.to_string(),
        sensor: cond.name.clone(),
        depth_scale_mm: cond.depth_unit_mm as f32,
        camera: Some(v.camera),
    })
}

#[cfg(test)]
mod randomise_tests;
#[cfg(test)]
mod tests;
