//! `clothsort synth`: a dataset of single crumpled garments, or piles of them.

use crate::error::{Error, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder (created); manifest.csv (piles: piles.csv) is written last.
    #[arg(long)]
    pub out: PathBuf,
    /// single: one garment per frame, the dataset for training (manifest.csv); pile:
    /// piles of garments on the table for the sorting task (piles.csv); pile-views: the
    /// piles taken apart, each garment as much of it as shows, a training set for sorting
    /// (manifest.csv).
    #[arg(long, default_value = "single", value_parser = ["single", "pile", "pile-views"])]
    pub scene: String,
    /// Pile views: the fewest visible pixels (at 640 px wide, scaled by the area) a garment
    /// needs to be a view.
    #[arg(long, default_value_t = 4000)]
    pub min_visible: usize,
    /// Garment items per category (the paper: 10). Piles draw from items
    /// --item-offset .. --item-offset + this of each category.
    #[arg(long, default_value_t = 10)]
    pub items_per_class: usize,
    /// Crumpled configurations per item (the paper: 21).
    #[arg(long, default_value_t = 21)]
    pub configs_per_item: usize,
    /// Garments per pile (pile scenes).
    #[arg(long, default_value_t = 5)]
    pub garments: usize,
    /// Number of piles (pile scenes).
    #[arg(long, default_value_t = 10)]
    pub piles: usize,
    /// First item index piles draw from: the default 10 keeps piles to items a default
    /// dataset (items 0..9) never trained on (pile scenes).
    #[arg(long, default_value_t = 10)]
    pub item_offset: usize,
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    #[arg(long, default_value_t = 480)]
    pub height: usize,
    /// stereo (low noise, texture kept), xtion (quantised, smoothed, holes) or both (each
    /// configuration rendered by both sensors).
    #[arg(long, default_value = "stereo", value_parser = ["stereo", "xtion", "both"])]
    pub sensor: String,
    /// Multiplies each sensor model's depth noise (0 = none).
    #[arg(long, default_value_t = 1.0)]
    pub noise_scale: f64,
    /// Millimetres per unit of the written 16-bit depth PNGs (the manifest's depth_scale_mm).
    #[arg(long, default_value_t = 0.1)]
    pub depth_unit_mm: f64,
    /// Horizontal field of view of the camera (degrees; fx = fy from it, principal point
    /// centred). Without --distance-mm the camera stands tan(29 deg) / tan(fov / 2) times
    /// farther than 700-900 mm, so the same table area is in view.
    #[arg(long, default_value_t = 58.0)]
    pub fov_deg: f64,
    /// Camera-to-table range MIN,MAX (mm), in place of the lens-scaled 700-900 mm.
    #[arg(long)]
    pub distance_mm: Option<String>,
    /// Domain randomisation: sharp creases, ripples, buckles, hard fold edges, more
    /// textures and sizes, bowed and grained tables (single scenes).
    #[arg(long)]
    pub randomise: bool,
    /// A TOML file of [[condition]] tables (name, sensor, and optionally noise_scale,
    /// depth_unit_mm, fov_deg, distance_mm, width, height, randomise): every configuration
    /// is rendered under each, into DIR/<name>/, one manifest.csv (single scenes).
    #[arg(long, conflicts_with_all = [
        "sensor", "noise_scale", "depth_unit_mm", "fov_deg", "distance_mm", "randomise",
        "width", "height",
    ])]
    pub conditions: Option<PathBuf>,
    /// Comma-separated subset of tshirt,shirt,sweater,jeans,towel.
    #[arg(long, default_value = "tshirt,shirt,sweater,jeans,towel", value_delimiter = ',')]
    pub categories: Vec<String>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub(super) fn synth_command(a: &SynthArgs) -> Result<()> {
    use crate::synth::pile::{synthesize_pile_views, synthesize_piles, PileParams};
    use crate::synth::{synthesize, Sensor, SynthParams};
    let sensors = match a.sensor.as_str() {
        "stereo" => vec![Sensor::Stereo],
        "xtion" => vec![Sensor::Xtion],
        _ => vec![Sensor::Stereo, Sensor::Xtion],
    };
    let categories: Vec<String> = a.categories.iter().map(|c| c.trim().to_string()).collect();
    let distance_mm = a.distance_mm.as_deref().map(parse_distance).transpose()?;
    if a.scene != "single" {
        let knobs = [
            ("--noise-scale", a.noise_scale != 1.0),
            ("--depth-unit-mm", a.depth_unit_mm != 0.1),
            ("--fov-deg", a.fov_deg != 58.0),
            ("--distance-mm", distance_mm.is_some()),
            ("--randomise", a.randomise),
            ("--conditions", a.conditions.is_some()),
        ];
        if let Some((flag, _)) = knobs.iter().find(|k| k.1) {
            return Err(Error::parameter(format!("{flag} is for --scene single only")));
        }
        let params = PileParams {
            garments: a.garments,
            categories,
            items_per_class: a.items_per_class,
            item_offset: a.item_offset,
            width: a.width,
            height: a.height,
            sensors,
            seed: a.seed,
            piles: a.piles,
        }
        .check()?;
        std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
        if a.scene == "pile-views" {
            let scale = (a.width as f64 / 640.0).powi(2);
            let min_visible = (a.min_visible as f64 * scale).round() as usize;
            let s = synthesize_pile_views(&params, min_visible, &a.out, true)?;
            eprintln!(
                "clothsort synth: {} garment views of {} piles in {:.1} s, manifest {}",
                s.views,
                a.piles,
                s.seconds,
                s.manifest.display()
            );
            return Ok(());
        }
        let s = synthesize_piles(&params, &a.out, true)?;
        eprintln!(
            "clothsort synth: {} piles of {} garments in {:.1} s, index {}",
            s.piles,
            a.garments,
            s.seconds,
            s.index.display()
        );
        return Ok(());
    }
    let conditions = match &a.conditions {
        Some(path) => crate::synth::read_conditions(path)?,
        None => Vec::new(),
    };
    let params = SynthParams {
        categories,
        items_per_class: a.items_per_class,
        configs_per_item: a.configs_per_item,
        width: a.width,
        height: a.height,
        sensors,
        seed: a.seed,
        noise_scale: a.noise_scale,
        depth_unit_mm: a.depth_unit_mm,
        fov_deg: a.fov_deg,
        distance_mm,
        randomise: a.randomise,
        conditions,
    }
    .check()?;
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let s = synthesize(&params, &a.out, true)?;
    eprintln!(
        "clothsort synth: {} frames in {:.1} s, manifest {}",
        s.frames,
        s.seconds,
        s.manifest.display()
    );
    Ok(())
}

/// `MIN,MAX` in mm (checked further by `SynthParams::check`).
fn parse_distance(text: &str) -> Result<[f64; 2]> {
    let bad = || Error::parameter(format!("--distance-mm `{text}` must be MIN,MAX in mm"));
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad())?;
    match v[..] {
        [lo, hi] => Ok([lo, hi]),
        _ => Err(bad()),
    }
}
