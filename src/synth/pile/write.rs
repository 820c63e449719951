//! `clothsort synth --scene pile`: every pile, fully present, written per sensor.

use super::{CheckedPileParams, Pile, PileFrame};
use crate::error::{Error, Result};
use crate::io::{write_atomic, write_png_gray16, write_png_gray8};
use crate::progress::progress_bar;
use crate::synth::sensor::DEPTH_UNIT_MM;
use indicatif::ProgressBar;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The columns of `piles.csv`, paths relative to its folder.
pub const PILES_COLUMNS: [&str; 8] =
    ["pile", "depth", "mask", "instances", "crest", "json", "sensor", "depth_scale_mm"];

/// What [`synthesize_piles`] wrote.
pub struct PileSummary {
    pub index: PathBuf,
    pub piles: usize,
    pub seconds: f64,
}

/// One row of `piles.csv`.
struct Row {
    pile: usize,
    files: [PathBuf; 5],
    sensor: &'static str,
}

/// Writes piles `0..p.piles` into `out`: per sensor, `<sensor>/pile_NN_depth.png` (16-bit,
/// units of [`DEPTH_UNIT_MM`]), `_mask.png` (0/1/2), `_instances.png` (0 or garment + 1),
/// `_crest.png` (0/255) and `pile_NN.json` (the garments), then `piles.csv` last. Every
/// file is written atomically.
pub fn synthesize_piles(p: &CheckedPileParams, out: &Path, progress: bool) -> Result<PileSummary> {
    let start = std::time::Instant::now();
    let q = p.get();
    let bar = start_pile_run(p, out, progress)?;
    let rows: Vec<Vec<Row>> = (0..q.piles)
        .into_par_iter()
        .map(|n| {
            let pile = Pile::draw(p, n);
            let frame = pile.render(&vec![true; pile.len()])?;
            let rows = write_pile(out, &pile, &frame)?;
            bar.inc(1);
            Ok(rows)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let index = out.join("piles.csv");
    write_index(&index, rows.iter().flatten())?;
    Ok(PileSummary { index, piles: q.piles, seconds: start.elapsed().as_secs_f64() })
}

/// Creates every sensor's folder under `out` and the run's progress bar (hidden unless
/// `progress`), one tick per pile.
pub(super) fn start_pile_run(
    p: &CheckedPileParams,
    out: &Path,
    progress: bool,
) -> Result<ProgressBar> {
    let q = p.get();
    for s in &q.sensors {
        let dir = out.join(s.name());
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    }
    Ok(progress_bar(q.piles, "piles", progress))
}

/// The pile's garments as JSON: item, category, drop order, what covers them, how much of
/// each is seen.
pub fn pile_json(pile: &Pile, frame: &PileFrame) -> serde_json::Value {
    let garments: Vec<serde_json::Value> = pile
        .garments
        .iter()
        .map(|g| {
            serde_json::json!({
                "index": g.index,
                "item": g.item,
                "category": g.category,
                "fabric": g.model.material.fabric.name(),
                "drop_order": g.index,
                "visible_area_px": frame.visible_px[g.index],
                "footprint_cells": g.footprint_cells(),
                "covered_by": frame.covered_by[g.index],
            })
        })
        .collect();
    serde_json::json!({
        "pile": pile.index,
        "width": pile.width,
        "height": pile.height,
        "camera_distance_mm": pile.scene.distance_mm,
        "table_tilt_deg": pile.scene.tilt.to_degrees(),
        "instances": "0 = no garment, i + 1 = garment i on top",
        "garments": garments,
    })
}

fn write_pile(out: &Path, pile: &Pile, frame: &PileFrame) -> Result<Vec<Row>> {
    let stem = format!("pile_{:02}", pile.index);
    let text = serde_json::to_string_pretty(&pile_json(pile, frame)).expect("JSON serialises");
    let crest = frame.crest.map(|&c| if c { 255u8 } else { 0 });
    let mut rows = Vec::new();
    for (sensor, depth) in &frame.depth {
        let dir = out.join(sensor.name());
        let file = |what: &str| dir.join(format!("{stem}{what}"));
        let files = [
            file("_depth.png"),
            file("_mask.png"),
            file("_instances.png"),
            file("_crest.png"),
            file(".json"),
        ];
        write_png_gray16(&files[0], depth)?;
        write_png_gray8(&files[1], &frame.mask)?;
        write_png_gray8(&files[2], &frame.instances)?;
        write_png_gray8(&files[3], &crest)?;
        write_atomic(&files[4], |w| writeln!(w, "{text}"))?;
        rows.push(Row { pile: pile.index, files, sensor: sensor.name() });
    }
    Ok(rows)
}

fn write_index<'a>(path: &Path, rows: impl Iterator<Item = &'a Row>) -> Result<()> {
    let base = path.parent().unwrap_or(Path::new("."));
    let rel = |p: &Path| p.strip_prefix(base).unwrap_or(p).to_string_lossy().into_owned();
    let mut w = csv::Writer::from_writer(Vec::new());
    let io = |e: csv::Error| Error::input(format!("cannot write {}: {e}", path.display()));
    w.write_record(PILES_COLUMNS).map_err(io)?;
    for r in rows {
        let mut record = vec![r.pile.to_string()];
        record.extend(r.files.iter().map(|f| rel(f)));
        record.push(r.sensor.to_string());
        record.push((DEPTH_UNIT_MM as f32).to_string());
        w.write_record(&record).map_err(io)?;
    }
    let bytes = w.into_inner().map_err(|e| Error::io(path, e.into_error()))?;
    write_atomic(path, |out| out.write_all(&bytes))
}
