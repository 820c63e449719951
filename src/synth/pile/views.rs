//! `clothsort synth --scene pile-views`: garments as the sorting robot sees them, for training.
//!
//! A model learnt on single garments meets, in a pile, only the part of a garment that shows,
//! lying on other cloth. This writes such views as an ordinary dataset: every pile is taken
//! apart as the robot would (the last-dropped garment first, rendering again after each), and
//! in every frame each garment that shows at least `min_visible_px` pixels becomes one row of
//! `manifest.csv`: the frame's depth, and a mask with that garment's visible pixels as the
//! garment (2), the table as the table (1) and the rest of the pile as background (0), as
//! `sort-scene` hands its target to the recognition pipeline.

use super::write::start_pile_run;
use super::{CheckedPileParams, Pile};
use crate::error::{Error, Result};
use crate::io::{write_png_gray16, write_png_gray8, Manifest, ManifestFrame};
use crate::synth::sensor::DEPTH_UNIT_MM;
use kernels_ref::grid::Grid;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// What [`synthesize_pile_views`] wrote.
pub struct PileViewsSummary {
    pub manifest: PathBuf,
    pub views: usize,
    pub seconds: f64,
}

/// Writes the views of piles `0..p.piles` into `out` (`<sensor>/pile_NN_sS_gG_depth.png` and
/// `_mask.png` for garment `G` at step `S`, then `manifest.csv` last, every file atomically).
pub fn synthesize_pile_views(
    p: &CheckedPileParams,
    min_visible_px: usize,
    out: &Path,
    progress: bool,
) -> Result<PileViewsSummary> {
    let start = std::time::Instant::now();
    let q = p.get();
    let bar = start_pile_run(p, out, progress)?;
    let frames: Vec<Vec<ManifestFrame>> = (0..q.piles)
        .into_par_iter()
        .map(|n| {
            let views = pile_views(&Pile::draw(p, n), min_visible_px, out);
            bar.inc(1);
            views
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let manifest = Manifest { frames: frames.into_iter().flatten().collect() };
    if manifest.frames.is_empty() {
        return Err(Error::parameter(format!(
            "no garment showed {min_visible_px} px or more: nothing to write"
        )));
    }
    let path = out.join("manifest.csv");
    manifest.write(&path)?;
    Ok(PileViewsSummary {
        manifest: path,
        views: manifest.frames.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Takes `pile` apart, last-dropped garment first, writing every frame and its views.
fn pile_views(pile: &Pile, min_visible_px: usize, out: &Path) -> Result<Vec<ManifestFrame>> {
    let mut present = vec![true; pile.len()];
    let mut rows = Vec::new();
    for step in 0..pile.len() {
        let frame = pile.render(&present)?;
        let shown: Vec<usize> = (0..pile.len())
            .filter(|&g| present[g] && frame.visible_px[g] >= min_visible_px)
            .collect();
        for (sensor, depth) in frame.depth.iter().filter(|_| !shown.is_empty()) {
            let dir = out.join(sensor.name());
            let stem = format!("pile_{:02}_s{step}", pile.index);
            // One depth file per view, as a dataset lists each depth once; the views of a
            // frame share its bytes through hard links where the file system has them.
            let first = dir.join(format!("{stem}_g{}_depth.png", shown[0]));
            write_png_gray16(&first, depth)?;
            for &g in &shown {
                let depth_path = dir.join(format!("{stem}_g{g}_depth.png"));
                if depth_path != first {
                    let _ = std::fs::remove_file(&depth_path);
                    std::fs::hard_link(&first, &depth_path)
                        .or_else(|_| std::fs::copy(&first, &depth_path).map(drop))
                        .map_err(|e| Error::io(&depth_path, e))?;
                }
                let id = g as u8 + 1;
                let mask = Grid::from_fn(pile.width, pile.height, |x, y| {
                    match (frame.instances[(x, y)], frame.mask[(x, y)]) {
                        (i, _) if i == id => 2u8,
                        (0, 1) => 1,
                        _ => 0,
                    }
                });
                let mask_path = dir.join(format!("{stem}_g{g}_mask.png"));
                write_png_gray8(&mask_path, &mask)?;
                let garment = &pile.garments[g];
                rows.push(ManifestFrame {
                    depth: depth_path,
                    mask: Some(mask_path),
                    item: garment.item.clone(),
                    category: garment.category.clone(),
                    sensor: sensor.name().to_string(),
                    depth_scale_mm: DEPTH_UNIT_MM as f32,
                    camera: Some(pile.camera),
                });
            }
        }
        // The robot takes the garment dropped last among those still there.
        if let Some(top) = (0..pile.len()).rev().find(|&g| present[g]) {
            present[top] = false;
        }
    }
    Ok(rows)
}
