//! FINDDD (Fast Integral Normal 3D descriptor; Ramisa, Alenyà, Moreno-Noguer, Torras, IROS
//! 2013): the baseline the paper compares against. Histograms of surface-normal orientations
//! over a 4 x 4 grid of cells in square regions laid on a regular grid over the garment, made
//! fast with one summed-area table per orientation bin.
//!
//! What the sources fix, and what this module chooses where they leave room:
//! - Normals are those of the fitted surface: `n = (-zx, -zy, 1) / |.|` from its derivatives
//!   (per mm). A height field's normal always has z > 0, so every normal is on the upper
//!   hemisphere and needs no flipping; [`soft_votes`] mirrors a z < 0 vector onto it
//!   (`z -> |z|`) for callers with other normals.
//! - 13 orientation bins ([`orientation_bins`]): 8 on the equator at azimuths 0, 45, ..., 315
//!   degrees, 4 at 45 degrees elevation at azimuths 0, 90, 180, 270 degrees (on the image axes,
//!   so that surfaces sloping along x or y, the common case, hit one bin rather than split
//!   between two diagonals), and the zenith. Azimuth is measured from +x towards +y (y points
//!   down the image). Neighbouring bins are 45 degrees apart.
//! - Soft voting (FINDDD's "distances between the normals and a discrete set of normal
//!   directions"): a normal votes for every bin within 45 degrees (the bin spacing), in
//!   proportion to `cos(angle) - cos(45 deg)`, and its votes are scaled to sum to 1. A normal on
//!   a bin's axis votes for that bin alone; every direction of the hemisphere is within 45
//!   degrees of some bin, so every normal votes. The cosine form (rather than one linear in the
//!   angle) needs no `acos`, whose f32 error near 0 would be far above the GPU tolerance.
//! - Only garment pixels with finite derivatives vote. Regions are `region_px` squares whose
//!   top-left corners lie on a `stride_px` grid from (0, 0), wholly inside the image, kept
//!   (row-major order, y outer) when at least `min_garment_fraction` of their pixels are
//!   garment. Cell `k` of `cells` along an axis covers `[k r / cells, (k + 1) r / cells)`
//!   (integer division, `r = region_px`): 43 px split as 10, 11, 11, 11; 85 as 21, 21, 21, 22.
//! - Descriptor layout `[cell_y][cell_x][bin]`; the whole 208-vector is L1-normalised (sums to
//!   1), so each voting pixel weighs the same and a cell with few garment pixels is not
//!   amplified; a region without voting pixels gives all zeros.

use crate::bspline_surface::SurfaceMaps;
use crate::grid::{Grid, Mask};
use rayon::prelude::*;
use std::f64::consts::FRAC_1_SQRT_2;

/// Orientation bins per cell.
///
/// ```
/// assert_eq!(kernels_ref::finddd::FINDDD_BINS, 13);
/// ```
pub const FINDDD_BINS: usize = 13;
/// Spatial cells per side of a region (the descriptor needs exactly this many).
pub const FINDDD_CELLS: usize = 4;
/// Values per descriptor: 4 x 4 cells x 13 bins.
///
/// ```
/// use kernels_ref::finddd::{FINDDD_BINS, FINDDD_CELLS, FINDDD_DIMS};
/// assert_eq!(FINDDD_DIMS, FINDDD_CELLS * FINDDD_CELLS * FINDDD_BINS);
/// ```
pub const FINDDD_DIMS: usize = 208;
/// A normal votes for the bins with `cos(angle) > VOTE_COS` (angle below 45 degrees).
pub const VOTE_COS: f64 = FRAC_1_SQRT_2;

/// Parameters of [`finddd_descriptors`].
///
/// ```
/// use kernels_ref::finddd::FindddParams;
/// let p = FindddParams::default();
/// assert_eq!((p.region_px, p.stride_px, p.cells), (43, 21, 4));
/// assert!(p.validate().is_ok());
/// assert_eq!(FindddParams::robot_head().region_px, 85);
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FindddParams {
    /// Side of a square region (px). Paper: 43 for the Xtion (VGA), 85 for the robot head.
    pub region_px: usize,
    /// Distance between the top-left corners of neighbouring regions (px).
    pub stride_px: usize,
    /// Cells per region side; must be [`FINDDD_CELLS`] (4) for 208-value descriptors.
    pub cells: usize,
    /// Regions are kept when at least this fraction of their pixels is garment, in [0, 1].
    pub min_garment_fraction: f64,
}

impl Default for FindddParams {
    /// The Xtion setting: 43 px regions, half-overlapping (stride 21), kept when half garment.
    fn default() -> Self {
        FindddParams {
            region_px: 43,
            stride_px: 21,
            cells: FINDDD_CELLS,
            min_garment_fraction: 0.5,
        }
    }
}

impl FindddParams {
    /// The robot-head setting: the paper's 85 px regions (about twice the Xtion's 43 px, for
    /// frames of twice the resolution of the same garment), half-overlapping (stride 42); select
    /// it in a config file with `region_px = 85, stride_px = 42`.
    pub fn robot_head() -> Self {
        FindddParams { region_px: 85, stride_px: 42, ..Self::default() }
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.cells != FINDDD_CELLS {
            return Err(format!("finddd.cells must be {FINDDD_CELLS}, got {}", self.cells));
        }
        if !(self.cells..=4096).contains(&self.region_px) {
            return Err(format!(
                "finddd.region_px must be {}..=4096 (one pixel per cell at least), got {}",
                self.cells, self.region_px
            ));
        }
        if !(1..=4096).contains(&self.stride_px) {
            return Err(format!("finddd.stride_px must be 1..=4096, got {}", self.stride_px));
        }
        if !(0.0..=1.0).contains(&self.min_garment_fraction) {
            return Err(format!(
                "finddd.min_garment_fraction must be in [0, 1], got {}",
                self.min_garment_fraction
            ));
        }
        Ok(())
    }

    /// Garment pixels a region needs: the least integer `c` with `c >= fraction * area`.
    ///
    /// ```
    /// use kernels_ref::finddd::FindddParams;
    /// assert_eq!(FindddParams::default().min_garment_pixels(), 925); // ceil(0.5 * 43 * 43)
    /// ```
    pub fn min_garment_pixels(&self) -> usize {
        (self.min_garment_fraction * (self.region_px * self.region_px) as f64).ceil() as usize
    }

    /// Cell edges along one axis, relative to the region: `cells + 1` values from 0 to
    /// `region_px`.
    ///
    /// ```
    /// use kernels_ref::finddd::FindddParams;
    /// assert_eq!(FindddParams::default().cell_edges(), vec![0, 10, 21, 32, 43]);
    /// ```
    pub fn cell_edges(&self) -> Vec<usize> {
        (0..=self.cells).map(|k| k * self.region_px / self.cells).collect()
    }

    /// Region corners per axis of an image side of `len` px (0 when it does not fit).
    ///
    /// ```
    /// use kernels_ref::finddd::FindddParams;
    /// assert_eq!(FindddParams::default().regions_along(640), 29); // (640 - 43) / 21 + 1
    /// ```
    pub fn regions_along(&self, len: usize) -> usize {
        if len < self.region_px {
            0
        } else {
            (len - self.region_px) / self.stride_px + 1
        }
    }
}

/// The 13 bin directions (unit vectors, index order): equator at azimuth `45 k` degrees
/// (k = 0..8), 45 degrees elevation at azimuth `90 k` (k = 0..4, bins 8..12), zenith (12).
///
/// ```
/// use kernels_ref::finddd::orientation_bins;
/// let b = orientation_bins();
/// assert_eq!(b[0], [1.0, 0.0, 0.0]);
/// assert_eq!(b[12], [0.0, 0.0, 1.0]);
/// for v in b {
///     assert!((v.iter().map(|c| c * c).sum::<f64>() - 1.0).abs() < 1e-15);
/// }
/// ```
pub fn orientation_bins() -> [[f64; 3]; FINDDD_BINS] {
    let s = FRAC_1_SQRT_2;
    [
        [1.0, 0.0, 0.0],
        [s, s, 0.0],
        [0.0, 1.0, 0.0],
        [-s, s, 0.0],
        [-1.0, 0.0, 0.0],
        [-s, -s, 0.0],
        [0.0, -1.0, 0.0],
        [s, -s, 0.0],
        [s, 0.0, s],
        [0.0, s, s],
        [-s, 0.0, s],
        [0.0, -s, s],
        [0.0, 0.0, 1.0],
    ]
}

/// The bin weights of one normal (need not be unit length): `max(0, n.b - cos 45 deg)` per bin
/// `b`, scaled to sum to 1. A vector with z < 0 is mirrored to z > 0 first; a zero or
/// non-finite vector votes nothing (all zeros).
///
/// ```
/// use kernels_ref::finddd::soft_votes;
/// let up = soft_votes([0.0, 0.0, 1.0]);
/// assert_eq!(up[12], 1.0);
/// assert_eq!(up.iter().sum::<f64>(), 1.0);
/// // Halfway between the zenith and the mid bin at azimuth 0: an even split.
/// let a = 22.5f64.to_radians();
/// let half = soft_votes([a.sin(), 0.0, a.cos()]);
/// assert!((half[8] - 0.5).abs() < 1e-12 && (half[12] - 0.5).abs() < 1e-12);
/// ```
pub fn soft_votes(normal: [f64; 3]) -> [f64; FINDDD_BINS] {
    let mut out = [0.0; FINDDD_BINS];
    let length = normal.iter().map(|c| c * c).sum::<f64>().sqrt();
    if !(length.is_finite() && length > 0.0) {
        return out;
    }
    let n = [normal[0] / length, normal[1] / length, normal[2].abs() / length];
    let mut sum = 0.0;
    for (o, b) in out.iter_mut().zip(orientation_bins()) {
        *o = (n[0] * b[0] + n[1] * b[1] + n[2] * b[2] - VOTE_COS).max(0.0);
        sum += *o;
    }
    // sum > 0: every direction of the hemisphere is within 45 degrees of a bin.
    for o in &mut out {
        *o /= sum;
    }
    out
}

/// The unit normal `(-zx, -zy, 1) / |.|` of a height field with slopes `zx, zy`; `None` when
/// a slope is not finite.
///
/// ```
/// use kernels_ref::finddd::surface_normal;
/// let n = surface_normal(-1.0, 0.0).unwrap(); // rising along +x: the normal leans to +x
/// assert!((n[0] - n[2]).abs() < 1e-15 && n[1] == 0.0);
/// assert_eq!(surface_normal(f32::NAN, 0.0), None);
/// ```
pub fn surface_normal(zx: f32, zy: f32) -> Option<[f64; 3]> {
    if !(zx.is_finite() && zy.is_finite()) {
        return None;
    }
    let (zx, zy) = (zx as f64, zy as f64);
    let length = (zx * zx + zy * zy + 1.0).sqrt();
    Some([-zx / length, -zy / length, 1.0 / length])
}

/// Unit normals of a fitted surface at every pixel (NaN where a slope is not finite).
///
/// ```
/// use kernels_ref::{bspline_surface::BSplineSurface, finddd::normal_maps, grid::Grid};
/// let flat = Grid::new(40, 30, 5.0f32);
/// let maps = BSplineSurface::fit(&flat, 8.0).unwrap().maps(1.0);
/// let n = normal_maps(&maps)[(10, 10)];
/// assert!((n[2] - 1.0).abs() < 1e-6);
/// ```
pub fn normal_maps(surface: &SurfaceMaps) -> Grid<[f32; 3]> {
    let (zx, zy) = (&surface.zx, &surface.zy);
    Grid::par_from_fn(zx.width(), zx.height(), |x, y| {
        match surface_normal(zx[(x, y)], zy[(x, y)]) {
            Some(n) => n.map(|c| c as f32),
            None => [f32::NAN; 3],
        }
    })
}

/// The votes of pixel `(x, y)`: soft votes of its normal on garment pixels with finite slopes,
/// `None` elsewhere.
fn pixel_votes(
    zx: &Grid<f32>,
    zy: &Grid<f32>,
    garment: &Mask,
    x: usize,
    y: usize,
) -> Option<[f64; FINDDD_BINS]> {
    if !garment[(x, y)] {
        return None;
    }
    surface_normal(zx[(x, y)], zy[(x, y)]).map(soft_votes)
}

fn check_inputs(zx: &Grid<f32>, zy: &Grid<f32>, garment: &Mask, p: &FindddParams) {
    assert!(zx.same_shape(zy) && zx.same_shape(garment), "FINDDD inputs must have one shape");
    if let Err(e) = p.validate() {
        panic!("invalid FINDDD parameters: {e}");
    }
}

/// Top-left corners `(x, y)` of the kept regions, in descriptor order (row-major, y outer).
///
/// ```
/// use kernels_ref::finddd::{finddd_regions, FindddParams};
/// use kernels_ref::grid::Grid;
/// let p = FindddParams { region_px: 4, stride_px: 2, ..FindddParams::default() };
/// let garment = Grid::from_fn(10, 4, |x, _| x < 5);
/// // Corners x = 0, 2, 4, 6 (6 + 4 <= 10); garment fractions 1, 3/4, 1/4, 0.
/// assert_eq!(finddd_regions(&garment, &p), vec![(0, 0), (2, 0)]);
/// ```
pub fn finddd_regions(garment: &Mask, p: &FindddParams) -> Vec<(usize, usize)> {
    if let Err(e) = p.validate() {
        panic!("invalid FINDDD parameters: {e}");
    }
    let (w, h) = (garment.width(), garment.height());
    // Garment pixel counts by a summed-area table.
    let mut sat = vec![0u32; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut run = 0u32;
        for x in 0..w {
            run += garment[(x, y)] as u32;
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + run;
        }
    }
    let at = |x: usize, y: usize| sat[y * (w + 1) + x] as i64;
    let (r, need) = (p.region_px, p.min_garment_pixels() as i64);
    let mut out = Vec::new();
    for ry in 0..p.regions_along(h) {
        for rx in 0..p.regions_along(w) {
            let (x0, y0) = (rx * p.stride_px, ry * p.stride_px);
            let count = at(x0 + r, y0 + r) - at(x0, y0 + r) - at(x0 + r, y0) + at(x0, y0);
            if count >= need {
                out.push((x0, y0));
            }
        }
    }
    out
}

/// L1-normalises cell sums (f64, layout `[cell_y][cell_x][bin]`) into a descriptor; all
/// zeros when no pixel voted. Each voter's votes sum to 1, so a region with voters totals at
/// least 1 and the summed-area tables' rounding (~1e-12, which may leave a sum slightly
/// negative) stays negligible after the division; negative residues are cleared.
fn normalise(sums: &[f64; FINDDD_DIMS], voters: bool) -> [f32; FINDDD_DIMS] {
    let total: f64 = sums.iter().map(|s| s.max(0.0)).sum();
    let mut out = [0.0f32; FINDDD_DIMS];
    if voters && total > 0.0 {
        for (o, &s) in out.iter_mut().zip(sums) {
            *o = (s.max(0.0) / total) as f32;
        }
    }
    out
}

/// Values per pixel of the summed-area tables: the 13 bins and the count of voting pixels.
const TABLES: usize = FINDDD_BINS + 1;

/// 13 summed-area tables of the pixel votes and one of the voting pixels, interleaved: entry
/// `(y * (w + 1) + x) * 14 + b` is bin `b`'s vote total over pixels `[0, x) x [0, y)` (b = 13:
/// the voters there, an exact integer). f64: at 4 MP the totals reach 4e6 and region sums are
/// differences of them, which f32 would leave with ~0.5 of error.
fn vote_tables(zx: &Grid<f32>, zy: &Grid<f32>, garment: &Mask) -> Vec<f64> {
    let (w, h) = (zx.width(), zx.height());
    let row_len = (w + 1) * TABLES;
    let mut sat = vec![0.0f64; row_len * (h + 1)];
    // Horizontal prefix sums of each row in parallel (row y goes to table row y + 1)...
    sat[row_len..].par_chunks_mut(row_len).enumerate().for_each(|(y, row)| {
        for x in 0..w {
            let votes = pixel_votes(zx, zy, garment, x, y);
            let mut values = [0.0; TABLES];
            if let Some(v) = votes {
                values[..FINDDD_BINS].copy_from_slice(&v);
                values[FINDDD_BINS] = 1.0;
            }
            for (b, value) in values.iter().enumerate() {
                row[(x + 1) * TABLES + b] = row[x * TABLES + b] + value;
            }
        }
    });
    // ...then down the columns: bands of columns in parallel, each walking the rows in order
    // (every entry adds the same values in the same order as a row-by-row pass).
    const BAND: usize = 1024;
    let mut columns: Vec<Vec<&mut [f64]>> =
        (0..row_len.div_ceil(BAND)).map(|_| Vec::new()).collect();
    for row in sat.chunks_mut(row_len) {
        for (band, piece) in columns.iter_mut().zip(row.chunks_mut(BAND)) {
            band.push(piece);
        }
    }
    columns.par_iter_mut().for_each(|band| {
        for y in 1..band.len() {
            let (above, rest) = band.split_at_mut(y);
            for (v, a) in rest[0].iter_mut().zip(above[y - 1].iter()) {
                *v += a;
            }
        }
    });
    sat
}

/// FINDDD descriptors of the kept regions ([`finddd_regions`] order) from the fitted surface's
/// slopes (per mm) and the garment mask, all of one shape, by 13 summed-area tables: each
/// cell's bin sums cost four look-ups, whatever the region size.
///
/// Panics when the shapes differ or `p` is invalid ([`FindddParams::validate`]).
///
/// ```
/// use kernels_ref::finddd::{finddd_descriptors, FindddParams};
/// use kernels_ref::grid::Grid;
/// let (zx, zy) = (Grid::new(64, 48, 0.0f32), Grid::new(64, 48, 0.0f32));
/// let d = finddd_descriptors(&zx, &zy, &Grid::new(64, 48, true), &FindddParams::default());
/// assert_eq!(d.len(), 2); // corners (0, 0) and (21, 0): 21 + 43 <= 64; 43 + 21 > 48
/// // A flat surface: all mass in the zenith bins; the first cell holds 10 x 10 of 43 x 43 px.
/// assert_eq!(d[0][12], (100.0 / 1849.0) as f32);
/// assert!((d[0].iter().sum::<f32>() - 1.0).abs() < 1e-6);
/// ```
pub fn finddd_descriptors(
    zx: &Grid<f32>,
    zy: &Grid<f32>,
    garment: &Mask,
    p: &FindddParams,
) -> Vec<[f32; FINDDD_DIMS]> {
    check_inputs(zx, zy, garment, p);
    let regions = finddd_regions(garment, p);
    if regions.is_empty() {
        return Vec::new();
    }
    let w = zx.width();
    let sat = vote_tables(zx, zy, garment);
    let at = |x: usize, y: usize, b: usize| sat[(y * (w + 1) + x) * TABLES + b];
    let box_sum = |xa: usize, ya: usize, xb: usize, yb: usize, b: usize| {
        at(xb, yb, b) - at(xa, yb, b) - at(xb, ya, b) + at(xa, ya, b)
    };
    let edges = p.cell_edges();
    let r = p.region_px;
    regions
        .par_iter()
        .map(|&(x0, y0)| {
            let voters = box_sum(x0, y0, x0 + r, y0 + r, FINDDD_BINS) > 0.5;
            let mut sums = [0.0f64; FINDDD_DIMS];
            for cy in 0..p.cells {
                let (ya, yb) = (y0 + edges[cy], y0 + edges[cy + 1]);
                for cx in 0..p.cells {
                    let (xa, xb) = (x0 + edges[cx], x0 + edges[cx + 1]);
                    let cell = (cy * p.cells + cx) * FINDDD_BINS;
                    for b in 0..FINDDD_BINS {
                        sums[cell + b] = box_sum(xa, ya, xb, yb, b);
                    }
                }
            }
            normalise(&sums, voters)
        })
        .collect()
}

/// [`finddd_descriptors`] by direct summation of every cell's pixel votes: slow, obviously
/// right, the check of the summed-area tables.
///
/// ```
/// use kernels_ref::finddd::{finddd_descriptors, finddd_direct, FindddParams};
/// use kernels_ref::grid::Grid;
/// let zx = Grid::from_fn(50, 50, |x, y| ((x * 7 + y * 3) % 5) as f32 - 2.0);
/// let zy = Grid::from_fn(50, 50, |x, y| ((x + y * 11) % 7) as f32 - 3.0);
/// let g = Grid::new(50, 50, true);
/// let p = FindddParams::default();
/// let (a, b) = (finddd_descriptors(&zx, &zy, &g, &p), finddd_direct(&zx, &zy, &g, &p));
/// assert!(a.iter().flatten().zip(b.iter().flatten()).all(|(u, v)| (u - v).abs() < 1e-6));
/// ```
pub fn finddd_direct(
    zx: &Grid<f32>,
    zy: &Grid<f32>,
    garment: &Mask,
    p: &FindddParams,
) -> Vec<[f32; FINDDD_DIMS]> {
    check_inputs(zx, zy, garment, p);
    let edges = p.cell_edges();
    finddd_regions(garment, p)
        .par_iter()
        .map(|&(x0, y0)| {
            let mut sums = [0.0f64; FINDDD_DIMS];
            let mut voters = false;
            for cy in 0..p.cells {
                for cx in 0..p.cells {
                    let cell = (cy * p.cells + cx) * FINDDD_BINS;
                    for y in y0 + edges[cy]..y0 + edges[cy + 1] {
                        for x in x0 + edges[cx]..x0 + edges[cx + 1] {
                            if let Some(v) = pixel_votes(zx, zy, garment, x, y) {
                                voters = true;
                                for b in 0..FINDDD_BINS {
                                    sums[cell + b] += v[b];
                                }
                            }
                        }
                    }
                }
            }
            normalise(&sums, voters)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn plane(w: usize, h: usize, zx: f32, zy: f32) -> (Grid<f32>, Grid<f32>) {
        (Grid::new(w, h, zx), Grid::new(w, h, zy))
    }

    /// Sum of each bin over the 16 cells.
    fn bin_mass(d: &[f32; FINDDD_DIMS]) -> [f64; FINDDD_BINS] {
        let mut m = [0.0; FINDDD_BINS];
        for (i, &v) in d.iter().enumerate() {
            m[i % FINDDD_BINS] += v as f64;
        }
        m
    }

    #[test]
    fn plane_facing_the_camera_is_all_zenith() {
        let (zx, zy) = plane(100, 90, 0.0, 0.0);
        let d = finddd_descriptors(&zx, &zy, &Grid::new(100, 90, true), &FindddParams::default());
        assert_eq!(d.len(), 3 * 3);
        for desc in &d {
            assert!((bin_mass(desc)[12] - 1.0).abs() < 1e-6);
            assert!(desc.iter().enumerate().all(|(i, &v)| i % FINDDD_BINS == 12 || v == 0.0));
        }
    }

    #[test]
    fn plane_tilted_45_degrees_is_in_the_matching_mid_bin() {
        // z falling along +x (zx = -1): normal (1, 0, 1)/sqrt 2, the mid bin at azimuth 0 (8);
        // zy = -1: normal (0, 1, 1)/sqrt 2, azimuth 90 (bin 9); and so on round.
        for (zx, zy, bin) in [(-1.0, 0.0, 8), (0.0, -1.0, 9), (1.0, 0.0, 10), (0.0, 1.0, 11)] {
            let (gx, gy) = plane(60, 60, zx, zy);
            let d =
                finddd_descriptors(&gx, &gy, &Grid::new(60, 60, true), &FindddParams::default());
            assert!(!d.is_empty());
            for desc in &d {
                let m = bin_mass(desc);
                assert!(m[bin] > 1.0 - 1e-6, "slope ({zx}, {zy}): {m:?}");
            }
        }
        // A wall-like slope (80 degrees) along a diagonal is mostly in equator bin 1 (45 deg).
        let t = 80f64.to_radians().tan() as f32 / std::f32::consts::SQRT_2;
        let (gx, gy) = plane(60, 60, -t, -t);
        let d = finddd_descriptors(&gx, &gy, &Grid::new(60, 60, true), &FindddParams::default());
        let m = bin_mass(&d[0]);
        assert!(m[1] > 0.5 && m.iter().all(|&v| v <= m[1]), "{m:?}");
    }

    #[test]
    fn soft_votes_sum_to_one_and_stay_near() {
        let bins = orientation_bins();
        let mut rng = SplitMix64::new(3);
        for _ in 0..10_000 {
            // Random direction on the upper hemisphere.
            let (a, z) = (rng.next_f64() * std::f64::consts::TAU, rng.next_f64());
            let r = (1.0 - z * z).sqrt();
            let n = [r * a.cos(), r * a.sin(), z];
            let v = soft_votes(n);
            assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            for (w, b) in v.iter().zip(&bins) {
                let cos = n[0] * b[0] + n[1] * b[1] + n[2] * b[2];
                assert!(*w >= 0.0 && (*w == 0.0 || cos > VOTE_COS));
            }
        }
        // Mirroring, scale invariance, and nothing for a zero or NaN vector.
        assert_eq!(soft_votes([0.3, 0.1, -0.8]), soft_votes([0.3, 0.1, 0.8]));
        assert_eq!(soft_votes([0.0, 0.0, 5.0])[12], 1.0);
        assert_eq!(soft_votes([0.0; 3]), [0.0; FINDDD_BINS]);
        assert_eq!(soft_votes([f64::NAN, 0.0, 1.0]), [0.0; FINDDD_BINS]);
    }

    fn random_inputs(w: usize, h: usize, seed: u64) -> (Grid<f32>, Grid<f32>, Mask) {
        let mut rng = SplitMix64::new(seed);
        let mut slope = move || {
            let u = rng.next_f64();
            if u < 0.01 {
                f32::NAN
            } else {
                ((u - 0.5) * 6.0) as f32
            }
        };
        let zx = Grid::from_fn(w, h, |_, _| slope());
        let zy = Grid::from_fn(w, h, |_, _| slope());
        let garment = Grid::from_fn(w, h, |x, y| (x / 13 + y / 17) % 3 != 0);
        (zx, zy, garment)
    }

    #[test]
    fn integral_images_equal_direct_sums() {
        for (seed, p) in [
            (1, FindddParams::default()),
            // Every region, those without any garment too (all zeros, no rounding residue).
            (
                2,
                FindddParams {
                    region_px: 17,
                    stride_px: 5,
                    min_garment_fraction: 0.0,
                    ..Default::default()
                },
            ),
            (
                4,
                FindddParams {
                    region_px: 16,
                    stride_px: 3,
                    min_garment_fraction: 0.0,
                    ..Default::default()
                },
            ),
            (
                3,
                FindddParams {
                    region_px: 85,
                    stride_px: 42,
                    min_garment_fraction: 0.2,
                    ..Default::default()
                },
            ),
        ] {
            let (zx, zy, g) = random_inputs(203, 171, seed);
            let fast = finddd_descriptors(&zx, &zy, &g, &p);
            let slow = finddd_direct(&zx, &zy, &g, &p);
            assert_eq!(fast.len(), slow.len());
            assert!(!fast.is_empty());
            let worst = fast
                .iter()
                .flatten()
                .zip(slow.iter().flatten())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-7, "seed {seed}: {worst}");
            for d in &fast {
                let total: f64 = d.iter().map(|&v| v as f64).sum();
                assert!(total == 0.0 || (total - 1.0).abs() < 1e-5, "{total}");
                assert!(d.iter().all(|&v| v >= 0.0));
            }
        }
    }

    #[test]
    fn region_grid_and_garment_selection() {
        let p = FindddParams {
            region_px: 8,
            stride_px: 4,
            min_garment_fraction: 0.5,
            ..Default::default()
        };
        // 20 x 12: corners x in {0, 4, 8, 12}, y in {0, 4}. Garment: x < 10.
        let g = Grid::from_fn(20, 12, |x, _| x < 10);
        // Fractions per column of regions: 1, 1, 2/8, 0 -> kept x = 0, 4.
        assert_eq!(finddd_regions(&g, &p), vec![(0, 0), (4, 0), (0, 4), (4, 4)]);
        let p_all = FindddParams { min_garment_fraction: 0.0, ..p.clone() };
        assert_eq!(finddd_regions(&g, &p_all).len(), 8);
        let p_full = FindddParams { min_garment_fraction: 1.0, ..p.clone() };
        assert_eq!(finddd_regions(&g, &p_full), vec![(0, 0), (0, 4)]);
        // Too small for one region.
        assert!(finddd_regions(&Grid::new(7, 30, true), &p).is_empty());
        // Non-garment pixels do not vote: a region half table (tilted) is still all zenith.
        let (zx, zy) =
            (Grid::from_fn(20, 12, |x, _| if x < 10 { 0.0 } else { 3.0 }), Grid::new(20, 12, 0.0));
        let d = finddd_descriptors(&zx, &zy, &g, &p_all);
        let regions = finddd_regions(&g, &p_all);
        for (desc, &(x0, _)) in d.iter().zip(&regions) {
            let m = bin_mass(desc);
            if x0 < 10 {
                assert!((m[12] - 1.0).abs() < 1e-6, "{x0}: {m:?}");
            } else {
                assert_eq!(desc, &[0.0; FINDDD_DIMS]); // no garment pixel: all zeros
            }
        }
    }

    #[test]
    fn cells_follow_the_layout() {
        // Slope only in the bottom-right quarter of one 43 px region: cells (2..4, 2..4) hold
        // the mid bin 8, the others the zenith.
        let p = FindddParams::default();
        let zx = Grid::from_fn(43, 43, |x, y| if x >= 21 && y >= 21 { -1.0 } else { 0.0 });
        let zy = Grid::new(43, 43, 0.0);
        let d = finddd_descriptors(&zx, &zy, &Grid::new(43, 43, true), &p);
        assert_eq!(d.len(), 1);
        for cy in 0..4 {
            for cx in 0..4 {
                let cell = &d[0][(cy * 4 + cx) * FINDDD_BINS..][..FINDDD_BINS];
                let bin = if cx >= 2 && cy >= 2 { 8 } else { 12 };
                let pixels = [10.0, 11.0, 11.0, 11.0][cx] * [10.0, 11.0, 11.0, 11.0][cy];
                assert!((cell[bin] as f64 - pixels / (43.0 * 43.0)).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn bad_params_are_rejected() {
        let ok = FindddParams::default();
        assert!(ok.validate().is_ok() && FindddParams::robot_head().validate().is_ok());
        for bad in [
            FindddParams { cells: 3, ..ok.clone() },
            FindddParams { region_px: 3, ..ok.clone() },
            FindddParams { stride_px: 0, ..ok.clone() },
            FindddParams { min_garment_fraction: 1.5, ..ok.clone() },
            FindddParams { min_garment_fraction: f64::NAN, ..ok.clone() },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    #[should_panic(expected = "invalid FINDDD parameters")]
    fn descriptors_panic_on_bad_params() {
        let (zx, zy) = plane(50, 50, 0.0, 0.0);
        let p = FindddParams { stride_px: 0, ..FindddParams::default() };
        finddd_descriptors(&zx, &zy, &Grid::new(50, 50, true), &p);
    }
}
