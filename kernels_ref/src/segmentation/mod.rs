//! Sorting perception (Sun et al., IROS 2017): split the garment pile into garment regions by
//! Felzenszwalb-Huttenlocher graph-based segmentation of the height map, then decide which
//! regions lie on top and pick the largest of them.
//!
//! The stage runs in four steps, each its own function:
//!
//! 1. [`edge_weights`]: masked Gaussian pre-smoothing of the height map (`sigma` px), unit
//!    normals from the smoothed heights, and one weight per (pixel, forward direction) of the
//!    8-neighbourhood, `w = |h_p - h_q| + normal_weight * angle(n_p, n_q)` (mm). This is the
//!    per-pixel, data-parallel part: a GPU pass may replace it later.
//! 2. [`felzenszwalb`]: Kruskal over the edges sorted by weight with the `k / |C|` merge rule,
//!    then the small-component pass (`min_size`), labels in raster order.
//! 3. [`segment_pile`]: 1 and 2, then pixels without a reading take a neighbouring segment's
//!    label, and per-segment statistics.
//! 4. [`occlusion`] and [`target`]: which segment covers which along their shared boundary, and
//!    the largest segment nothing covers.

mod edges;
mod fh;
mod occlusion;
#[cfg(test)]
mod tests;

pub use edges::{edge_weights, smooth_heights, valid_pixels, EdgeWeights, DIRECTIONS};
pub use fh::felzenszwalb;
pub use occlusion::{occlusion, target, Cover, Occlusion, OcclusionParams};

use crate::grid::{Grid, Mask};
use std::collections::VecDeque;

/// Parameters of [`segment_pile`] (and of [`edge_weights`]).
///
/// The defaults are tuned for 640x480 depth frames of a pile 0.7-0.9 m below the camera, about
/// 1.3 mm per pixel at the table; see each field for how it scales with the resolution.
///
/// `normal_weight` and `min_size` were chosen on 12 generated piles of 5 garments
/// (`clothsort::synth::pile`, stereo sensor, seeds 1000 and 1001; `tests/segment_piles.rs`
/// `tune`), scored by whether the target is a garment nothing lies on, its IoU with that
/// garment's visible pixels, and how many visible garments get a segment of their own.
/// With 20 mm/rad and 1000 px: 8/12 targets uncovered, mean IoU 0.47, 19/49 garments matched;
/// with 40 mm/rad and 4000 px: 11/12, 0.76, 31/49. The generator's garments are 40-250 mm
/// tall heaps whose flanks have larger height differences per pixel pair than the step
/// where one garment lies on another (a median of 2-13 mm, 1-5 mm on a third of the
/// boundaries), so the boundary shows mostly as a turn of the normals.
///
/// ```
/// use kernels_ref::segmentation::SegmentParams;
/// let p = SegmentParams::default();
/// assert!(p.validate().is_ok());
/// assert!(SegmentParams { k: -1.0, ..p }.validate().is_err());
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentParams {
    /// FH scale `k` (mm x px): two components merge across an edge of weight `w` when
    /// `w <= min(Int(C1) + k / |C1|, Int(C2) + k / |C2|)`, `Int` the largest edge of the
    /// component's spanning tree. Default 150: a 100 px fragment still accepts 1.5 mm above
    /// its own variation, a garment (5000 px and more) under 0.03 mm, so its boundary is where
    /// the weights jump. Lower values split steep wrinkles (15 mm amplitude, 60 mm
    /// wavelength) in noisy frames, higher ones let a thin garment (3 mm) leak into the one
    /// below. `k / |C|` counts pixels: at a resolution `s` times finer (pixels per mm) scale
    /// `k` by `s^2` to keep the same physical behaviour.
    pub k: f64,
    /// Smallest segment (px) after the FH merge pass: a smaller component merges with the
    /// neighbour across its cheapest edge, as in FH's implementation. Default 4000 px (about
    /// 6800 mm^2 at 1.3 mm/px, an 82 mm square): the flanks and crests of a heap come out of
    /// the FH pass as fragments of a few thousand px; merging them into a neighbour lifted the
    /// mean target IoU on the tuning piles from 0.58 (1000 px) to 0.71 (3000) and 0.76 (4000;
    /// 5000: 0.76 with fewer garments matched). A visible part smaller than this cannot be a
    /// segment of its own (a sock lying flat is about 8000 px). Scale by `s^2` like `k`.
    pub min_size: usize,
    /// Strips left over by the merge pass join the neighbour across their cheapest edge: a
    /// strip is a segment whose pixels lie on average at most this far from its border
    /// (chessboard px, border pixels count 1; a strip `w` px wide has about `w / 4 + 1 / 2`,
    /// a disc of radius `r` about `r / 3`); 0 = off. Default 2.5 px (strips up to about 8 px,
    /// 10 mm at 1.3 mm/px): the rim of a garment, where its edge falls to the table or to the
    /// garment below, has steep and turning normals and can come out as a ring around it, too
    /// large for `min_size`. A garment's visible part is much wider (a mean of 5 px or more
    /// is a 30 px wide sliver). Scale by `s`.
    pub strip_px: f64,
    /// Gaussian pre-smoothing of the heights (px, standard deviation; 0 = none), over valid
    /// pile pixels only. Default 0.8 px (FH's value for images): it cuts uncorrelated sensor
    /// noise about threefold and steadies the normals, and still leaves about half of a step
    /// between the two pixels that straddle it. 0.5 and 1.0-1.5 did worse on the test piles.
    pub sigma: f64,
    /// Weight of the normals (mm per radian of angle between neighbouring unit normals).
    /// Default 40 mm/rad. On the tuning piles (with `min_size` 4000) 30 gave 11/12 uncovered
    /// targets but a mean IoU of 0.66 (garments merged), 45 and 50 split heaps and picked
    /// fragments (9/12 and 8/12 uncovered); with 1000 px, 0 (heights only) gave an IoU of
    /// 0.24 and 20 one of 0.47. At a garment's edge both terms add up: a 5 mm step smoothed
    /// by 0.8 px gives 2.3 mm of height difference on the straddling pair and a 0.4-0.5 rad
    /// turn of the normals on the pairs beside it. The angle per pixel pair does not depend on
    /// the resolution, but it grows with curvature x pixel size: at finer pixels, wrinkles
    /// weigh less.
    pub normal_weight: f64,
    /// Pile pixels lower than this above the table (mm) are treated as table: label 0, no
    /// edges. Default 1 mm: below any garment, above the residue of a table-plane fit.
    pub min_height_mm: f64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams {
            k: 150.0,
            min_size: 4000,
            strip_px: 2.5,
            sigma: 0.8,
            normal_weight: 40.0,
            min_height_mm: 1.0,
        }
    }
}

impl SegmentParams {
    /// The same physical behaviour at a resolution `s` times finer (pixels per mm): `k` and
    /// `min_size` scale by `s^2` (they count pixels), `strip_px` by `s`; `sigma` stays, as it
    /// acts on each pixel's own sensor noise.
    ///
    /// ```
    /// use kernels_ref::segmentation::SegmentParams;
    /// let half = SegmentParams::default().scaled(0.5);
    /// assert_eq!((half.k, half.min_size, half.strip_px), (37.5, 1000, 1.25));
    /// ```
    pub fn scaled(&self, s: f64) -> SegmentParams {
        SegmentParams {
            k: self.k * s * s,
            min_size: (self.min_size as f64 * s * s).round() as usize,
            strip_px: self.strip_px * s,
            ..self.clone()
        }
    }

    /// Ok when every value is finite and in range (`k > 0`, `sigma` in [0, 50] px,
    /// `normal_weight >= 0`).
    ///
    /// ```
    /// use kernels_ref::segmentation::SegmentParams;
    /// assert!(SegmentParams { sigma: f64::NAN, ..Default::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<(), String> {
        if !(self.k.is_finite() && self.k > 0.0) {
            return Err(format!("segmentation k must be positive and finite, got {}", self.k));
        }
        if !(self.sigma.is_finite() && (0.0..=50.0).contains(&self.sigma)) {
            return Err(format!("segmentation sigma must be in [0, 50] px, got {}", self.sigma));
        }
        if !(self.strip_px.is_finite() && self.strip_px >= 0.0) {
            return Err(format!(
                "segmentation strip_px must be >= 0 and finite, got {}",
                self.strip_px
            ));
        }
        if !(self.normal_weight.is_finite() && self.normal_weight >= 0.0) {
            return Err(format!(
                "segmentation normal_weight must be >= 0 and finite, got {}",
                self.normal_weight
            ));
        }
        if !self.min_height_mm.is_finite() {
            return Err(format!(
                "segmentation min_height_mm must be finite, got {}",
                self.min_height_mm
            ));
        }
        Ok(())
    }
}

/// One garment region.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// Its label in [`Segmentation::labels`], `1..=n`.
    pub id: u32,
    /// Pixels, including those without a reading that took this label.
    pub area: usize,
    /// Inclusive bounding box `[x0, y0, x1, y1]` (px).
    pub bbox: [usize; 4],
    /// Mean pixel position `[x, y]` (px).
    pub centroid: [f64; 2],
    /// Mean and largest height above the table over the pixels with a reading (mm).
    pub mean_height_mm: f64,
    pub max_height_mm: f64,
}

/// The garment regions of a pile.
#[derive(Clone, Debug, PartialEq)]
pub struct Segmentation {
    /// 0 = not pile (off the mask, below `min_height_mm`, or no reading and no labelled pixel
    /// reachable through other pixels without one); otherwise `1..=n`, numbered in raster
    /// order of each segment's first pixel.
    pub labels: Grid<u32>,
    /// `segments[i].id == i + 1`.
    pub segments: Vec<Segment>,
}

impl Segmentation {
    /// Number of segments.
    pub fn count(&self) -> usize {
        self.segments.len()
    }

    /// The pixels of segment `id` (all false for an unknown id).
    ///
    /// ```
    /// use kernels_ref::grid::{Grid, Mask};
    /// use kernels_ref::segmentation::{segment_pile, SegmentParams};
    /// let h = Grid::new(3, 3, 5.0f32);
    /// let s = segment_pile(&h, &Mask::new(3, 3, true), 1.3, &SegmentParams::default()).unwrap();
    /// assert_eq!(s.mask_of(1).count(), 9);
    /// assert_eq!(s.mask_of(2).count(), 0);
    /// ```
    pub fn mask_of(&self, id: u32) -> Mask {
        self.labels.map(|&l| l == id && id != 0)
    }
}

/// Splits the pile into garment regions.
///
/// `height` is mm above the table (NaN = no reading), `pile` the pixels the caller considers
/// not table, `pixel_mm` the size of a pixel at the table (for the normals). Pixels of `pile`
/// with a reading of at least `min_height_mm` are segmented by [`edge_weights`] and
/// [`felzenszwalb`] (with `k`, `min_size`, `strip_px`); pile pixels without a reading then
/// take the label of the nearest labelled pixel reached through other such pixels
/// (breadth-first, 4-neighbours, seeded in raster order), or stay 0 when none is reachable.
///
/// ```
/// use kernels_ref::grid::{Grid, Mask};
/// use kernels_ref::segmentation::{segment_pile, SegmentParams};
/// // Two flat 8 mm garments side by side, separated by a strip of table.
/// let h = Grid::from_fn(90, 40, |x, _| if x == 45 { 0.0f32 } else { 8.0 });
/// let pile = h.map(|&v| v > 0.0);
/// let s = segment_pile(&h, &pile, 1.3, &SegmentParams::default()).unwrap();
/// assert_eq!(s.count(), 2);
/// assert_eq!((s.labels[(0, 0)], s.labels[(45, 0)], s.labels[(89, 39)]), (1, 0, 2));
/// assert_eq!(s.segments[1].area, 44 * 40);
/// ```
pub fn segment_pile(
    height: &Grid<f32>,
    pile: &Mask,
    pixel_mm: f64,
    p: &SegmentParams,
) -> Result<Segmentation, String> {
    let weights = edge_weights(height, pile, pixel_mm, p)?;
    let valid = valid_pixels(height, pile, p);
    let mut labels = felzenszwalb(&weights, &valid, p.k, p.min_size, p.strip_px)?;
    fill_unread(&mut labels, height, pile);
    renumber(&mut labels);
    let segments = segment_stats(&labels, height);
    Ok(Segmentation { labels, segments })
}

/// Gives every labelled-0 pile pixel without a reading the label of a labelled pixel reached
/// through such pixels: multi-source breadth-first search, sources in raster order.
fn fill_unread(labels: &mut Grid<u32>, height: &Grid<f32>, pile: &Mask) {
    let (w, h) = (labels.width(), labels.height());
    let unread = |i: usize| pile.data()[i] && height.data()[i].is_nan();
    let mut queue: VecDeque<usize> = (0..w * h).filter(|&i| labels.data()[i] != 0).collect();
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % w, i / w);
        let label = labels.data()[i];
        let neighbours = [
            (x > 0).then(|| i - 1),
            (x + 1 < w).then(|| i + 1),
            (y > 0).then(|| i - w),
            (y + 1 < h).then(|| i + w),
        ];
        for j in neighbours.into_iter().flatten() {
            if labels.data()[j] == 0 && unread(j) {
                labels.data_mut()[j] = label;
                queue.push_back(j);
            }
        }
    }
}

/// Renumbers labels `1..=n` in raster order of each one's first pixel (filling pixels without
/// a reading can give a segment an earlier first pixel).
fn renumber(labels: &mut Grid<u32>) {
    let n = labels.data().iter().copied().max().unwrap_or(0) as usize;
    let mut new = vec![0u32; n + 1];
    let mut next = 0;
    for l in labels.data_mut() {
        if *l != 0 {
            if new[*l as usize] == 0 {
                next += 1;
                new[*l as usize] = next;
            }
            *l = new[*l as usize];
        }
    }
}

/// Area, bounding box, centroid and heights of every label `1..=n` (labels are dense).
fn segment_stats(labels: &Grid<u32>, height: &Grid<f32>) -> Vec<Segment> {
    let n = labels.data().iter().copied().max().unwrap_or(0) as usize;
    let mut segs: Vec<Segment> = (1..=n as u32)
        .map(|id| Segment {
            id,
            area: 0,
            bbox: [usize::MAX, usize::MAX, 0, 0],
            centroid: [0.0, 0.0],
            mean_height_mm: 0.0,
            max_height_mm: f64::NEG_INFINITY,
        })
        .collect();
    let mut read = vec![0usize; n];
    for y in 0..labels.height() {
        for x in 0..labels.width() {
            let l = labels[(x, y)] as usize;
            if l == 0 {
                continue;
            }
            let s = &mut segs[l - 1];
            s.area += 1;
            s.bbox = [s.bbox[0].min(x), s.bbox[1].min(y), s.bbox[2].max(x), s.bbox[3].max(y)];
            s.centroid[0] += x as f64;
            s.centroid[1] += y as f64;
            let v = height[(x, y)];
            if !v.is_nan() {
                read[l - 1] += 1;
                s.mean_height_mm += v as f64;
                s.max_height_mm = s.max_height_mm.max(v as f64);
            }
        }
    }
    for (s, &r) in segs.iter_mut().zip(&read) {
        s.centroid = [s.centroid[0] / s.area as f64, s.centroid[1] / s.area as f64];
        // Every segment grows from pixels with a reading, so `r >= 1`.
        s.mean_height_mm /= r.max(1) as f64;
    }
    segs
}
