//! `sort-sim`: the sorting loop on generated piles, scored against the generator's truth.
//!
//! Per pile, until the table is empty: render the garments still there, run [`sort_scene`],
//! and score the iteration:
//! - the target's true garment is the one that shows on most of the target's pixels; the
//!   segmentation quality is the IoU of the target with that garment's visible pixels;
//! - the robot tries the ranked grasps in order (the paper's tactile feedback) up to
//!   `max_tries`; a grasp succeeds when its pixel shows the true garment and lies within
//!   `crest_tolerance_px` of one of that garment's real crests (wrinkle ridge or fold);
//! - the garment counts as correctly sorted when a grasp succeeded and the predicted category
//!   is its own. Then the garment leaves the table (when every grasp failed, a person takes
//!   it away: unsorted), and the pile is rendered again.
//!
//! When the frame gives no target while garments remain (segmentation found nothing, or the
//! pipeline refused the target), the most visible garment is taken away unsorted, so every
//! iteration empties the table by one garment.

use super::scene::{sort_scene, SceneInput, SceneResult, SortParams};
use crate::error::Result;
use crate::io::write_png_rgb8;
use crate::params::CheckedParams;
use crate::progress::progress_bar;
use crate::recogniser::Recogniser;
use crate::synth::pile::{CheckedPileParams, Pile, PileFrame};
use crate::synth::sensor::DEPTH_UNIT_MM;
use kernels_ref::grid::Grid;
use serde::Serialize;
use std::path::PathBuf;

/// What to simulate and how to score it.
#[derive(Clone, Debug)]
pub struct SimSettings {
    /// The piles (their first sensor is the one the robot sees with).
    pub piles: CheckedPileParams,
    pub sort: SortParams,
    /// Grasps tried per garment before a person takes it away.
    pub max_tries: usize,
    /// How far (px) from a true crest a grasp may land and still hold the fold.
    pub crest_tolerance_px: usize,
    pub show_progress: bool,
    /// Write every iteration's scene (segments, target, grasps, the target garment's true
    /// crests) as `pile_PP_step_S.png` into this folder.
    pub viz_dir: Option<PathBuf>,
}

/// One pick.
#[derive(Clone, Debug, Serialize)]
pub struct Iteration {
    pub pile: usize,
    pub step: usize,
    /// The garment taken away (drop-order index), its item and true category.
    pub garment: usize,
    pub item: String,
    pub category: String,
    pub predicted: Option<String>,
    /// IoU of the target segment with the garment's visible pixels (0 without a target).
    pub iou: f64,
    /// Which ranked grasp held (1 = the first), `None` when none did.
    pub grasp_rank: Option<usize>,
    pub sorted: bool,
    /// Frame to grasp: the whole [`sort_scene`] (ms).
    pub ms: f64,
    /// [`sort_scene`]'s own stage timings (ms), in order.
    pub stages_ms: Vec<(String, f64)>,
    /// Why there was no target, when there was none.
    pub error: Option<String>,
}

/// Everything a run measured.
#[derive(Clone, Debug, Serialize)]
pub struct SimReport {
    pub backend: String,
    pub categories: Vec<String>,
    /// Per category (in `categories` order): correctly sorted, total garments.
    pub per_category: Vec<(usize, usize)>,
    pub iterations: Vec<Iteration>,
}

impl SimReport {
    pub fn sorted(&self) -> (usize, usize) {
        self.per_category.iter().fold((0, 0), |(s, t), &(a, b)| (s + a, t + b))
    }

    pub fn mean_iou(&self) -> f64 {
        mean(self.iterations.iter().map(|i| i.iou))
    }

    /// Share of garments held by their first-ranked grasp, and by any tried grasp.
    pub fn grasp_success(&self) -> (f64, f64) {
        let first = mean(self.iterations.iter().map(|i| f64::from(i.grasp_rank == Some(1))));
        let any = mean(self.iterations.iter().map(|i| f64::from(i.grasp_rank.is_some())));
        (first, any)
    }

    /// Share of iterations whose prediction is right (whatever the grasp).
    pub fn recognition_accuracy(&self) -> f64 {
        mean(self.iterations.iter().map(|i| f64::from(i.predicted.as_ref() == Some(&i.category))))
    }

    /// Mean, median and 95th percentile of the time per iteration (ms).
    pub fn timing(&self) -> (f64, f64, f64) {
        let mut t: Vec<f64> = self.iterations.iter().map(|i| i.ms).collect();
        if t.is_empty() {
            return (0.0, 0.0, 0.0);
        }
        t.sort_by(f64::total_cmp);
        let at = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize];
        (mean(t.iter().copied()), at(0.5), at(0.95))
    }

    /// Mean time of each [`sort_scene`] stage over the iterations that ran it (ms), in the
    /// order the stages first appear.
    pub fn stage_means(&self) -> Vec<(String, f64)> {
        let mut sums: Vec<(String, f64, usize)> = Vec::new();
        for (stage, ms) in self.iterations.iter().flat_map(|i| &i.stages_ms) {
            match sums.iter_mut().find(|s| s.0 == *stage) {
                Some(s) => (s.1, s.2) = (s.1 + ms, s.2 + 1),
                None => sums.push((stage.clone(), *ms, 1)),
            }
        }
        sums.into_iter().map(|(s, t, n)| (s, t / n as f64)).collect()
    }

    /// The paper's Table IV layout (per category: sorted / total), then the perception's
    /// scores, as Markdown.
    pub fn markdown(&self) -> String {
        let mut md = String::from("| Category |");
        self.categories.iter().for_each(|c| md += &format!(" {c} |"));
        md += " Overall |\n|---|";
        md += &"---|".repeat(self.categories.len() + 1);
        md += "\n| Sorted |";
        for &(s, t) in &self.per_category {
            md += &format!(" {s}/{t} |");
        }
        let (s, t) = self.sorted();
        md += &format!(" {s}/{t} |\n\n");
        let (first, any) = self.grasp_success();
        let (mean_ms, p50, p95) = self.timing();
        md += &format!(
            "- recognition accuracy on the targets: {:.1}%\n- segmentation: mean IoU of the \
             target with its garment {:.3}\n- grasp success: {:.1}% at the first grasp, {:.1}% \
             within the tries\n- time per iteration (frame to grasp, {}): mean {mean_ms:.0} \
             ms, median {p50:.0} ms, p95 {p95:.0} ms\n",
            100.0 * self.recognition_accuracy(),
            self.mean_iou(),
            100.0 * first,
            100.0 * any,
            self.backend
        );
        let stages: Vec<String> =
            self.stage_means().iter().map(|(s, t)| format!("{s} {t:.1}")).collect();
        md += &format!("- mean per stage (ms): {}\n", stages.join(", "));
        md
    }
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// Runs the loop on every pile of `settings.piles`.
pub fn run_sim(
    recogniser: &Recogniser,
    params: &CheckedParams,
    settings: &SimSettings,
) -> Result<SimReport> {
    let p = settings.piles.get();
    let categories = p.categories.clone();
    let bar = progress_bar(p.piles * p.garments, "picks", settings.show_progress);
    let mut report = SimReport {
        backend: recogniser.backend().name().to_string(),
        per_category: vec![(0, 0); categories.len()],
        categories,
        iterations: Vec::new(),
    };
    for index in 0..p.piles {
        let pile = Pile::draw(&settings.piles, index);
        let mut present = vec![true; pile.garments.len()];
        for step in 0..pile.garments.len() {
            let frame = pile.render(&present)?;
            let it = pick(recogniser, params, settings, &pile, &frame, &present, index, step)?;
            present[it.garment] = false;
            let class = report.categories.iter().position(|c| *c == it.category);
            if let Some(c) = class {
                report.per_category[c].0 += usize::from(it.sorted);
                report.per_category[c].1 += 1;
            }
            report.iterations.push(it);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    Ok(report)
}

/// One iteration on `frame`: sort the scene, score it, and say which garment leaves.
#[allow(clippy::too_many_arguments)]
fn pick(
    recogniser: &Recogniser,
    params: &CheckedParams,
    settings: &SimSettings,
    pile: &Pile,
    frame: &PileFrame,
    present: &[bool],
    index: usize,
    step: usize,
) -> Result<Iteration> {
    let depth = depth_mm(&frame.depth[0].1);
    let start = std::time::Instant::now();
    let scene = sort_scene(
        recogniser,
        params,
        &settings.sort,
        &SceneInput { depth: &depth, table_area: None },
    );
    let ms = start.elapsed().as_secs_f64() * 1e3;
    let (result, error) = match scene {
        Ok(r) if r.target.is_some() => (Some(r), None),
        Ok(_) => (None, Some("no target segment".to_string())),
        Err(e) => (None, Some(e.to_string())),
    };
    let garment = match &result {
        Some(r) => true_garment(r, &frame.instances),
        None => None,
    }
    .unwrap_or_else(|| most_visible(frame, present));
    let g = &pile.garments[garment];
    let mut it = Iteration {
        pile: index,
        step,
        garment,
        item: g.item.clone(),
        category: g.category.clone(),
        predicted: None,
        iou: 0.0,
        grasp_rank: None,
        sorted: false,
        ms,
        stages_ms: result.as_ref().map_or_else(Vec::new, |r| r.timings_ms.clone()),
        error,
    };
    if let Some(r) = &result {
        it.predicted = r.category.clone();
        it.iou = iou(r, &frame.instances, garment);
        it.grasp_rank = r
            .grasps
            .iter()
            .take(settings.max_tries)
            .position(|gr| grasp_holds(frame, garment, gr.pixel, settings.crest_tolerance_px))
            .map(|i| i + 1);
        it.sorted = it.grasp_rank.is_some() && it.predicted.as_ref() == Some(&it.category);
        if let Some(dir) = &settings.viz_dir {
            let id = garment as u8 + 1;
            let crest = Grid::from_fn(depth.width(), depth.height(), |x, y| {
                frame.crest[(x, y)] && frame.instances[(x, y)] == id
            });
            let rgb = super::viz::scene_with_crests_rgb(&depth, r, &crest);
            let path = dir.join(format!("pile_{index:02}_step_{step}.png"));
            write_png_rgb8(&path, depth.width(), depth.height(), &rgb)?;
        }
    }
    Ok(it)
}

/// A sensor's depth PNG units as millimetres, 0 (no reading) as NaN.
pub fn depth_mm(units: &Grid<u16>) -> Grid<f32> {
    units.map(|&v| if v == 0 { f32::NAN } else { (f64::from(v) * DEPTH_UNIT_MM) as f32 })
}

/// The garment that shows on most of the target's pixels.
fn true_garment(r: &SceneResult, instances: &Grid<u8>) -> Option<usize> {
    let target = r.target?;
    let mut votes = [0usize; 256];
    for (&l, &i) in r.labels.data().iter().zip(instances.data()) {
        if l == target && i > 0 {
            votes[i as usize] += 1;
        }
    }
    let (best, &n) = votes.iter().enumerate().max_by_key(|&(i, &n)| (n, std::cmp::Reverse(i)))?;
    (n > 0).then(|| best - 1)
}

fn most_visible(frame: &PileFrame, present: &[bool]) -> usize {
    (0..present.len())
        .filter(|&i| present[i])
        .max_by_key(|&i| (frame.visible_px[i], std::cmp::Reverse(i)))
        .expect("a garment is still on the table")
}

fn iou(r: &SceneResult, instances: &Grid<u8>, garment: usize) -> f64 {
    let t = r.target.unwrap_or(0);
    let id = garment as u8 + 1;
    let (mut both, mut either) = (0usize, 0usize);
    for (&l, &i) in r.labels.data().iter().zip(instances.data()) {
        let (a, b) = (t != 0 && l == t, i == id);
        both += usize::from(a && b);
        either += usize::from(a || b);
    }
    if either == 0 {
        0.0
    } else {
        both as f64 / either as f64
    }
}

/// The grasp pixel shows `garment` and a crest of it lies within `tolerance` pixels.
fn grasp_holds(frame: &PileFrame, garment: usize, [x, y]: [usize; 2], tolerance: usize) -> bool {
    let id = garment as u8 + 1;
    if frame.instances.get(x, y) != Some(&id) {
        return false;
    }
    let t = tolerance as isize;
    (-t..=t).any(|dy| {
        (-t..=t).any(|dx| {
            let (u, v) = (x as isize + dx, y as isize + dy);
            frame.crest.get_signed(u, v) == Some(&true)
                && frame.instances.get_signed(u, v) == Some(&id)
        })
    })
}

/// The scoring rule on hand-made 4 x 3 scenes, answers worked out by hand.
#[cfg(test)]
mod tests {
    use super::*;

    /// Segment labels (0 = not pile) and the chosen target.
    fn scene(labels: [u32; 12], target: Option<u32>) -> SceneResult {
        SceneResult {
            width: 4,
            height: 3,
            segments: Vec::new(),
            target,
            category: None,
            scores: Vec::new(),
            grasps: Vec::new(),
            backend: "cpu",
            timings_ms: Vec::new(),
            labels: Grid::from_vec(4, 3, labels.to_vec()),
            ridges: Grid::new(4, 3, false),
            contours: Grid::new(4, 3, false),
        }
    }

    /// Instances: 0 = no garment, i + 1 = garment i.
    fn instances(ids: [u8; 12]) -> Grid<u8> {
        Grid::from_vec(4, 3, ids.to_vec())
    }

    fn frame(ids: [u8; 12], crest: [bool; 12]) -> PileFrame {
        PileFrame {
            depth: Vec::new(),
            true_depth_mm: Grid::new(4, 3, 800.0),
            mask: Grid::from_vec(4, 3, ids.iter().map(|&i| if i > 0 { 2 } else { 1 }).collect()),
            instances: instances(ids),
            crest: Grid::from_vec(4, 3, crest.to_vec()),
            covered_by: vec![Vec::new(); 2],
            visible_px: vec![ids.iter().filter(|&&i| i == 1).count(), 0],
        }
    }

    const IDS: [u8; 12] = [1, 1, 2, 0, 1, 2, 2, 0, 0, 2, 2, 0];

    #[test]
    fn the_true_garment_is_the_majority_under_the_target_segment() {
        // Segment 5 covers pixels 0, 1, 2, 4, 5: garment ids 1, 1, 2, 1, 2 -> garment 0 (3 votes).
        let labels = [5, 5, 5, 0, 5, 5, 3, 0, 0, 3, 3, 0];
        assert_eq!(true_garment(&scene(labels, Some(5)), &instances(IDS)), Some(0));
        // Segment 3 covers pixels 6, 9, 10: all garment 2 -> index 1.
        assert_eq!(true_garment(&scene(labels, Some(3)), &instances(IDS)), Some(1));
        // Ties go to the lower garment: pixels 0 (id 1) and 2 (id 2).
        let tie = [7, 0, 7, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert_eq!(true_garment(&scene(tie, Some(7)), &instances(IDS)), Some(0));
        // A segment over no garment pixel, and no target at all.
        let bare = [0, 0, 0, 4, 0, 0, 0, 0, 0, 0, 0, 0];
        assert_eq!(true_garment(&scene(bare, Some(4)), &instances(IDS)), None);
        assert_eq!(true_garment(&scene(bare, None), &instances(IDS)), None);
    }

    #[test]
    fn iou_counts_the_target_segment_against_one_garment() {
        let labels = [5, 5, 5, 0, 5, 5, 3, 0, 0, 3, 3, 0];
        // Segment 5 = {0, 1, 2, 4, 5}; garment 0 = {0, 1, 4}: 3 / 5.
        assert_eq!(iou(&scene(labels, Some(5)), &instances(IDS), 0), 0.6);
        // Garment 1 = {2, 5, 6, 9, 10}: both {2, 5} = 2, either {0,1,2,4,5,6,9,10} = 8.
        assert_eq!(iou(&scene(labels, Some(5)), &instances(IDS), 1), 0.25);
        // Segment 3 = {6, 9, 10} against garment 1: 3 / 5.
        assert_eq!(iou(&scene(labels, Some(3)), &instances(IDS), 1), 0.6);
        // No target: only the garment's pixels, nothing shared.
        assert_eq!(iou(&scene(labels, None), &instances(IDS), 1), 0.0);
    }

    #[test]
    fn a_grasp_holds_on_its_garment_near_its_crest() {
        // One crest pixel of garment 0 at (1, 1) (pixel 5 is garment 1's; pixel 4 garment 0's).
        let mut crest = [false; 12];
        crest[4] = true; // (0, 1), garment 0
        crest[6] = true; // (2, 1), garment 1
        let f = frame(IDS, crest);
        // On garment 0, its crest within 1 px: holds; exactly on it too.
        assert!(grasp_holds(&f, 0, [1, 0], 1));
        assert!(grasp_holds(&f, 0, [0, 1], 0));
        // On garment 0 but its crest 1 px away with tolerance 0: fails.
        assert!(!grasp_holds(&f, 0, [1, 0], 0));
        // The grasp pixel shows garment 1, not garment 0: fails whatever the crest.
        assert!(!grasp_holds(&f, 0, [2, 0], 2));
        // Garment 1 at (1, 1): garment 1's crest (2, 1) is 1 px away; garment 0's crest at
        // (0, 1) must not count for it.
        assert!(grasp_holds(&f, 1, [1, 1], 1));
        let mut only_other = [false; 12];
        only_other[4] = true;
        assert!(!grasp_holds(&frame(IDS, only_other), 1, [1, 1], 1));
        // Off the table's garments altogether.
        assert!(!grasp_holds(&f, 0, [3, 0], 3));
    }
}
