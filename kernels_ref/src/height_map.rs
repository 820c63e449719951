//! Height map: depth -> table plane -> height above it, the garment region, and the filling of
//! pixels without depth.
//!
//! With a label mask (0 background, 1 table, 2 garment) the plane is fitted to the table
//! pixels and the garment is label 2. Without one, the plane is fitted robustly to every valid
//! pixel and the garment is what stands more than `garment_threshold_mm` above it, cleaned of
//! components smaller than `min_garment_area` and with its holes filled. Pixels without data
//! (invalid depth, or background) take the height of their nearest pixel with data (exact
//! Euclidean nearest, from the distance transform), and, without a mask, its garment label.

use crate::components::{component_runs, fill_holes, Connectivity};
use crate::distance_transform::nearest_feature;
use crate::grid::{Grid, Mask};
use crate::plane::{fit_table_plane, height_above_plane, Intrinsics, PlaneFit, PlaneParams};

pub const LABEL_BACKGROUND: u8 = 0;
pub const LABEL_TABLE: u8 = 1;
pub const LABEL_GARMENT: u8 = 2;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeightMapParams {
    pub plane: PlaneParams,
    /// Without a mask, a pixel is garment when it stands higher than this above the table (mm).
    pub garment_threshold_mm: f64,
    /// Without a mask, garment components smaller than this many pixels are noise.
    pub min_garment_area: usize,
    /// Without a mask, components smaller than this fraction of the largest one are dropped
    /// too: a warped table edge or sensor distortion at the image border also rises above the
    /// threshold, but never as much as the garment itself. 0 keeps every component.
    pub min_relative_area: f64,
}

impl Default for HeightMapParams {
    fn default() -> Self {
        HeightMapParams {
            plane: PlaneParams::default(),
            garment_threshold_mm: 3.0,
            min_garment_area: 400,
            min_relative_area: 0.4,
        }
    }
}

impl HeightMapParams {
    pub fn validate(&self) -> Result<(), String> {
        self.plane.validate()?;
        if !(self.garment_threshold_mm.is_finite() && self.garment_threshold_mm >= 0.0) {
            return Err("height.garment_threshold_mm must be a number >= 0".into());
        }
        if !(0.0..=1.0).contains(&self.min_relative_area) {
            return Err("height.min_relative_area must be in [0, 1]".into());
        }
        Ok(())
    }
}

#[derive(Clone, Debug)]
pub struct HeightMap {
    /// Height above the table (mm) at every pixel, pixels without data filled.
    pub height: Grid<f32>,
    /// Pixels whose height is measured (valid depth, not background).
    pub has_data: Mask,
    pub garment: Mask,
    pub plane: PlaneFit,
    /// Pixels of the frame without valid depth.
    pub invalid_pixels: usize,
    /// Garment pixels whose height was filled because their depth was invalid.
    pub filled_garment_pixels: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub enum HeightMapError {
    NoValidDepth,
    /// The label mask has no table pixel with depth, or the plane fit failed.
    NoTable,
    NoGarment,
}

impl std::fmt::Display for HeightMapError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            HeightMapError::NoValidDepth => "no valid depth pixel",
            HeightMapError::NoTable => {
                "no table plane could be fitted (too few table pixels with depth)"
            }
            HeightMapError::NoGarment => "no garment found above the table",
        })
    }
}

/// Builds the height map of a depth frame (mm, NaN = invalid), with an optional label mask of
/// the same size (checked by the caller).
pub fn height_map(
    depth: &Grid<f32>,
    labels: Option<&Grid<u8>>,
    cam: &Intrinsics,
    p: &HeightMapParams,
) -> Result<HeightMap, HeightMapError> {
    let plane = table_plane(depth, labels, cam, p)?;
    let raw = height_above_plane(depth, &plane.plane, cam);
    height_map_from_plane(depth, labels, plane, raw, p)
}

/// The table plane of a frame: RANSAC on the table pixels of `labels`, or on every valid
/// pixel without a mask. The first half of [`height_map`].
pub fn table_plane(
    depth: &Grid<f32>,
    labels: Option<&Grid<u8>>,
    cam: &Intrinsics,
    p: &HeightMapParams,
) -> Result<PlaneFit, HeightMapError> {
    let valid = depth.map(|z| z.is_finite());
    if valid.count() == 0 {
        return Err(HeightMapError::NoValidDepth);
    }
    let table;
    let candidates = match labels {
        Some(l) => {
            table = l.map(|&v| v == LABEL_TABLE);
            &table
        }
        None => &valid,
    };
    fit_table_plane(depth, candidates, cam, &p.plane).ok_or(HeightMapError::NoTable)
}

/// The second half of [`height_map`]: masks, fill and garment from the fitted `plane` and
/// `raw`, the height of every pixel above it (`height_above_plane`, computed wherever the
/// caller likes: the GPU engine computes it on the device).
pub fn height_map_from_plane(
    depth: &Grid<f32>,
    labels: Option<&Grid<u8>>,
    plane: PlaneFit,
    raw: Grid<f32>,
    p: &HeightMapParams,
) -> Result<HeightMap, HeightMapError> {
    let valid = depth.map(|z| z.is_finite());
    let invalid_pixels = valid.len() - valid.count();
    if invalid_pixels == valid.len() {
        return Err(HeightMapError::NoValidDepth);
    }
    let has_data = match labels {
        Some(l) => valid.zip_map(l, |&v, &l| v && l != LABEL_BACKGROUND),
        None => valid.clone(),
    };
    // Every pixel is its own nearest when nothing is missing: no distance transform, no fill.
    let nearest = (has_data.count() < has_data.len()).then(|| nearest_feature(&has_data).nearest);
    let garment = match labels {
        Some(l) => l.map(|&v| v == LABEL_GARMENT),
        None => {
            let above = has_data.zip_map(&raw, |&d, &r| d && r as f64 > p.garment_threshold_mm);
            let above = largest_components(&above, p.min_garment_area, p.min_relative_area);
            // An invalid pixel belongs to the garment when its nearest measured pixel does.
            match &nearest {
                Some(n) => fill_holes(&n.map(|&i| above.data()[i as usize])),
                None => fill_holes(&above),
            }
        }
    };
    if garment.count() == 0 {
        return Err(HeightMapError::NoGarment);
    }
    let height = match &nearest {
        Some(n) => n.map(|&i| raw.data()[i as usize]),
        None => raw,
    };
    let filled_garment_pixels =
        garment.data().iter().zip(valid.data()).filter(|(&g, &v)| g && !v).count();
    Ok(HeightMap { height, has_data, garment, plane, invalid_pixels, filled_garment_pixels })
}

/// The components of `mask` (8-connected) with at least `min_area` pixels and at least
/// `min_relative` of the largest component's area.
pub fn largest_components(mask: &Mask, min_area: usize, min_relative: f64) -> Mask {
    let c = component_runs(mask, Connectivity::Eight);
    let largest = c.sizes.iter().copied().max().unwrap_or(0);
    let keep: Vec<bool> = c
        .sizes
        .iter()
        .map(|&s| s >= min_area && s as f64 >= min_relative * largest as f64)
        .collect();
    c.mask_where(mask.width(), mask.height(), |l| keep[l as usize - 1])
}
