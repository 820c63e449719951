//! Which garment lies on which, and the one to pick.
//!
//! Garments are dropped onto the pile one after another, so where two of them meet, the one
//! that came later lies on the other and is higher by its own thickness at their shared
//! boundary, wherever the boundary runs (on a crest or in a trough of the lower garment, the
//! upper one follows it). Two garments that only touch side by side meet at about the same
//! height. So "A covers B" is decided on the boundary alone: the median of `h(A) - h(B)` over
//! the pixel pairs that straddle it. The median needs more than half of the boundary to agree,
//! so a wrinkle of the lower garment that rises beside the upper one along part of the
//! boundary does not flip the decision. A segment nothing covers can be lifted without
//! dragging another garment with it; the robot takes the largest such one (the easiest grasp,
//! and the most cloth cleared per pick).
//!
//! Known limitation: a much thicker garment beside a thin one (say a folded sweater next to a
//! T-shirt) also looks like a cover. That errs on the safe side: the thick one is on top and
//! gets picked first.

use super::Segmentation;
use crate::grid::Grid;
use std::collections::BTreeMap;

/// Parameters of [`occlusion`].
///
/// ```
/// use kernels_ref::segmentation::OcclusionParams;
/// assert!(OcclusionParams::default().validate().is_ok());
/// assert!(OcclusionParams { cover_mm: -1.0, ..Default::default() }.validate().is_err());
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OcclusionParams {
    /// A covers B when the median height difference across their boundary exceeds this (mm).
    /// Default 1.5 mm: half the thinnest garment layer (3 mm), several times the noise of a
    /// median over tens of pairs.
    pub cover_mm: f64,
    /// Each side of a boundary pair is sampled up to this many pixels away from the boundary,
    /// perpendicular to it, staying in its segment (px). The segmentation smooths a step over a
    /// pixel or two and the band goes to either side; sampling beyond it measures the step's
    /// full height. Default 3 px (4 mm at 1.3 mm/px: a wrinkle's slope changes the difference
    /// by a few mm at most, and the median removes what does not agree).
    pub offset_px: usize,
    /// Boundaries with fewer pixel pairs than this decide nothing (a corner contact). Default
    /// 10 pairs (13 mm of boundary at 1.3 mm/px).
    pub min_pairs: usize,
}

impl Default for OcclusionParams {
    fn default() -> Self {
        OcclusionParams { cover_mm: 1.5, offset_px: 3, min_pairs: 10 }
    }
}

impl OcclusionParams {
    /// Ok when `cover_mm` is finite and `>= 0`.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.cover_mm.is_finite() && self.cover_mm >= 0.0) {
            return Err(format!(
                "occlusion cover_mm must be >= 0 and finite, got {}",
                self.cover_mm
            ));
        }
        Ok(())
    }
}

/// Segment `over` lies on segment `under`.
#[derive(Clone, Debug, PartialEq)]
pub struct Cover {
    pub over: u32,
    pub under: u32,
    /// Median of `h(over) - h(under)` across their boundary (mm), `> cover_mm`.
    pub step_mm: f64,
    /// Boundary pairs that had a reading on both sides.
    pub pairs: usize,
}

/// The on-top decision for every segment.
#[derive(Clone, Debug, PartialEq)]
pub struct Occlusion {
    /// `on_top[id - 1]`: no segment covers `id`.
    pub on_top: Vec<bool>,
    /// Every cover, sorted by `(over, under)`.
    pub covers: Vec<Cover>,
}

/// Walks from `(x, y)` up to `steps` pixels along `(dx, dy)` while the label stays `label`;
/// returns the last such pixel.
fn inward(
    labels: &Grid<u32>,
    x: usize,
    y: usize,
    (dx, dy): (isize, isize),
    steps: usize,
) -> (usize, usize) {
    let (mut px, mut py) = (x, y);
    for _ in 0..steps {
        let (nx, ny) = (px as isize + dx, py as isize + dy);
        match labels.get_signed(nx, ny) {
            Some(&l) if l == labels[(x, y)] => (px, py) = (nx as usize, ny as usize),
            _ => break,
        }
    }
    (px, py)
}

/// Median of a non-empty slice (mean of the two middle values for an even count).
fn median(v: &mut [f32]) -> f64 {
    v.sort_unstable_by(f32::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m] as f64
    } else {
        (v[m - 1] as f64 + v[m] as f64) / 2.0
    }
}

/// Which segments cover which, from `height` (mm above the table, NaN = no reading; the same
/// map that was segmented, unsmoothed).
///
/// The boundary of segments A and B is every pair of 4-adjacent pixels `p` in A, `q` in B.
/// For each pair, `p'` is the pixel up to `offset_px` steps from `p` away from `q` (staying in
/// A), `q'` likewise from `q` away from `p`; pairs where `h(p')` or `h(q')` is NaN are
/// skipped. With at least `min_pairs` pairs, `m = median(h(p') - h(q'))`; A covers B when
/// `m > cover_mm`, B covers A when `m < -cover_mm`. A segment is on top when nothing covers
/// it. Errors when the shapes differ or the parameters are invalid.
///
/// ```
/// use kernels_ref::grid::{Grid, Mask};
/// use kernels_ref::segmentation::{occlusion, segment_pile, OcclusionParams, SegmentParams};
/// // A 6 mm garment lying on the right half of a 4 mm one.
/// let h = Grid::from_fn(160, 60, |x, _| if x < 80 { 4.0f32 } else { 10.0 });
/// let s = segment_pile(&h, &Mask::new(160, 60, true), 1.3, &SegmentParams::default()).unwrap();
/// let occ = occlusion(&s, &h, &OcclusionParams::default()).unwrap();
/// assert_eq!(occ.on_top, vec![false, true]);
/// assert_eq!((occ.covers[0].over, occ.covers[0].under, occ.covers[0].step_mm), (2, 1, 6.0));
/// ```
pub fn occlusion(
    seg: &Segmentation,
    height: &Grid<f32>,
    p: &OcclusionParams,
) -> Result<Occlusion, String> {
    p.validate()?;
    let labels = &seg.labels;
    if !labels.same_shape(height) {
        return Err(format!(
            "occlusion: labels are {}x{} but the height map is {}x{}",
            labels.width(),
            labels.height(),
            height.width(),
            height.height()
        ));
    }
    // (lower id, higher id) -> h(lower id side) - h(higher id side), one per boundary pair.
    let mut steps: BTreeMap<(u32, u32), Vec<f32>> = BTreeMap::new();
    for y in 0..labels.height() {
        for x in 0..labels.width() {
            let a = labels[(x, y)];
            if a == 0 {
                continue;
            }
            for (dx, dy) in [(1isize, 0isize), (0, 1)] {
                let (qx, qy) = (x + dx as usize, y + dy as usize);
                let b = match labels.get(qx, qy) {
                    Some(&b) if b != 0 && b != a => b,
                    _ => continue,
                };
                let pa = inward(labels, x, y, (-dx, -dy), p.offset_px);
                let pb = inward(labels, qx, qy, (dx, dy), p.offset_px);
                let d = height[pa] - height[pb];
                if d.is_nan() {
                    continue;
                }
                if a < b {
                    steps.entry((a, b)).or_default().push(d);
                } else {
                    steps.entry((b, a)).or_default().push(-d);
                }
            }
        }
    }
    let mut covers = Vec::new();
    for ((a, b), mut d) in steps {
        if d.len() < p.min_pairs.max(1) {
            continue;
        }
        let pairs = d.len();
        let m = median(&mut d);
        if m > p.cover_mm {
            covers.push(Cover { over: a, under: b, step_mm: m, pairs });
        } else if m < -p.cover_mm {
            covers.push(Cover { over: b, under: a, step_mm: -m, pairs });
        }
    }
    covers.sort_by_key(|c| (c.over, c.under));
    let mut on_top = vec![true; seg.segments.len()];
    for c in &covers {
        on_top[c.under as usize - 1] = false;
    }
    Ok(Occlusion { on_top, covers })
}

/// The segment to pick: the largest on-top segment (ties to the lower id); `None` when there
/// is no segment, or every one is covered (a cycle of covers, which only noise can make; the
/// caller may then fall back to the highest segment).
///
/// ```
/// use kernels_ref::grid::{Grid, Mask};
/// use kernels_ref::segmentation::{
///     occlusion, segment_pile, target, OcclusionParams, SegmentParams,
/// };
/// // The larger garment (x < 120) lies under the smaller one.
/// let h = Grid::from_fn(200, 60, |x, _| if x < 120 { 4.0f32 } else { 10.0 });
/// let s = segment_pile(&h, &Mask::new(200, 60, true), 1.3, &SegmentParams::default()).unwrap();
/// let occ = occlusion(&s, &h, &OcclusionParams::default()).unwrap();
/// assert_eq!(target(&s, &occ), Some(2));
/// ```
pub fn target(seg: &Segmentation, occ: &Occlusion) -> Option<u32> {
    let mut best: Option<&super::Segment> = None;
    for s in &seg.segments {
        let on_top = occ.on_top.get(s.id as usize - 1).copied().unwrap_or(false);
        // Strictly larger keeps the lower id on ties (segments are in id order).
        if on_top && best.is_none_or(|b| s.area > b.area) {
            best = Some(s);
        }
    }
    best.map(|s| s.id)
}
