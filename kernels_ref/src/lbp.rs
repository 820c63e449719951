//! VLFeat-style 58-pattern local binary patterns on the height map (paper III-C-2).
//!
//! Each interior pixel gets an 8-bit code from its 3x3 neighbourhood (bit order E, SE, S, SW, W,
//! NW, N, NE with y down; a bit is set when the neighbour exceeds the centre by more than a
//! tolerance `t` in mm, `neighbour > centre + t`; `t = 0` is VLFeat's strict `>`).
//! Codes map to 58 bins: the 56 uniform patterns with 1..=7 ones, one bin for all-zeros and
//! all-ones, one bin for the 198 non-uniform patterns. The descriptor is one histogram per level
//! of a Gaussian pyramid (by default levels 0, 1, 2, 3), each normalised on its own: 58 x 4 =
//! 232 values (the paper's 3 levels give 174).
//!
//! Why a tolerance rather than quantising the image first: with strict `>` a sensor's noise
//! decides every near-tie, so a flat patch gives random codes. `neighbour > centre + t` clears
//! the bits of differences up to `t` wherever they fall, while quantising to steps of `t` would
//! make the same difference set or clear a bit depending on where the two values sit relative
//! to the step boundaries. The tolerance is one f32 addition and one comparison, so the GPU twin
//! reproduces the codes exactly.

use crate::grid::{Grid, Mask};
use crate::pyramid::{reduce, reduce_mask};
use rayon::prelude::*;
use std::borrow::Cow;

/// Neighbour offsets `(dx, dy)` for bits 0..7: E, SE, S, SW, W, NW, N, NE (y points down).
///
/// ```
/// use kernels_ref::lbp::LBP_OFFSETS;
/// assert_eq!(LBP_OFFSETS[0], (1, 0)); // bit 0 = east
/// assert_eq!(LBP_OFFSETS[2], (0, 1)); // bit 2 = south (y down)
/// ```
pub const LBP_OFFSETS: [(isize, isize); 8] =
    [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)];

/// Number of LBP bins: 56 uniform patterns, 1 for flat (0x00 / 0xFF), 1 for non-uniform.
///
/// ```
/// assert_eq!(kernels_ref::lbp::LBP_BINS, 58);
/// ```
pub const LBP_BINS: usize = 58;

/// Bin shared by the all-zeros and all-ones codes.
const FLAT_BIN: u8 = 56;
/// Bin of the 198 codes that are not one circular run of ones.
const NON_UNIFORM_BIN: u8 = 57;

/// The LBP code at `(x, y)` with comparison tolerance `tolerance_mm`, or `None` on the 1-pixel
/// border (and outside the image).
///
/// Bit `b` is set when the neighbour `n` at `LBP_OFFSETS[b]` satisfies `n > c + t`, where
/// `c + t` is one f32 addition (rounded to nearest) of the centre and the tolerance, compared
/// as f32; `t = 0.0` is exactly the strict `n > c`. Any comparison with NaN is false, so a NaN
/// centre gives code 0 and a NaN neighbour a clear bit. `tolerance_mm` should be finite and
/// >= 0 (`LbpParams::validate`).
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::lbp::lbp_code;
/// let mut g = Grid::new(3, 3, 0.0f32);
/// g[(2, 1)] = 0.5; // east neighbour of the centre, 0.5 mm higher
/// assert_eq!(lbp_code(&g, 1, 1, 0.0), Some(1));
/// assert_eq!(lbp_code(&g, 1, 1, 0.25), Some(1)); // 0.5 > 0 + 0.25
/// assert_eq!(lbp_code(&g, 1, 1, 0.5), Some(0)); // 0.5 > 0 + 0.5 is false
/// assert_eq!(lbp_code(&g, 0, 1, 0.0), None);
/// ```
pub fn lbp_code(img: &Grid<f32>, x: usize, y: usize, tolerance_mm: f32) -> Option<u8> {
    if x == 0 || y == 0 || x + 1 >= img.width() || y + 1 >= img.height() {
        return None;
    }
    // `c + 0.0` equals `c` under `>` for every f32 (including -0.0, infinities and NaN), so the
    // default tolerance changes no code.
    let threshold = img[(x, y)] + tolerance_mm;
    let at = |dx: isize, dy: isize| img[((x as isize + dx) as usize, (y as isize + dy) as usize)];
    Some(code_above(threshold, at))
}

/// The code whose bit `i` is set when the neighbour at `LBP_OFFSETS[i]` (`neighbour(dx, dy)`)
/// is above `threshold`.
#[inline(always)]
fn code_above(threshold: f32, neighbour: impl Fn(isize, isize) -> f32) -> u8 {
    let mut code = 0u8;
    for (bit, &(dx, dy)) in LBP_OFFSETS.iter().enumerate() {
        if neighbour(dx, dy) > threshold {
            code |= 1 << bit;
        }
    }
    code
}

/// The 58-bin index of one code, as a compile-time computation (see `lbp_bin`).
const fn bin_of(code: u8) -> u8 {
    if code == 0x00 || code == 0xFF {
        return FLAT_BIN;
    }
    // A uniform pattern has exactly one run start: a set bit whose circular predecessor is clear.
    let starts = code & !code.rotate_left(1);
    if starts.count_ones() != 1 {
        return NON_UNIFORM_BIN;
    }
    let i = starts.trailing_zeros() as u8;
    let j = code.count_ones() as u8;
    i * 7 + (j - 1)
}

const fn build_bin_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut c = 0usize;
    while c < 256 {
        table[c] = bin_of(c as u8);
        c += 1;
    }
    table
}

/// The code-to-bin table, built at compile time.
static BIN_TABLE: [u8; 256] = build_bin_table();

/// The 58-pattern bin of an LBP code.
///
/// A uniform pattern (one circular run of ones) of `j` ones (1..=7) whose run starts at bit `i`
/// (bit `i` set, bit `i - 1 mod 8` clear) goes to `i * 7 + (j - 1)`, i.e. 0..=55; 0x00 and 0xFF
/// go to 56; the 198 other codes go to 57.
///
/// ```
/// use kernels_ref::lbp::lbp_bin;
/// assert_eq!(lbp_bin(0b0000_0001), 0); // E alone: run at bit 0, one 1
/// assert_eq!(lbp_bin(0x81), 50); // NE + E wrap around: run at bit 7, two 1s
/// assert_eq!(lbp_bin(0x00), 56);
/// assert_eq!(lbp_bin(0b0000_0101), 57);
/// ```
pub fn lbp_bin(code: u8) -> u8 {
    BIN_TABLE[code as usize]
}

/// The full 256-entry code-to-bin table (what the GPU twin uploads).
///
/// ```
/// use kernels_ref::lbp::{lbp_bin, lbp_bin_table};
/// let t = lbp_bin_table();
/// assert_eq!(t[7], lbp_bin(7));
/// ```
pub fn lbp_bin_table() -> [u8; 256] {
    BIN_TABLE
}

/// 58-bin counts of `lbp_code(img, x, y, tolerance_mm)` over the pixels where `mask` is true,
/// skipping the 1-pixel image border.
///
/// `mask` should have the shape of `img`; mask pixels outside it count as false.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::lbp::lbp_histogram;
/// let h = lbp_histogram(&Grid::new(4, 4, 1.0f32), &Grid::new(4, 4, true), 0.0);
/// assert_eq!(h[56], 4); // the 2x2 interior is flat
/// ```
pub fn lbp_histogram(img: &Grid<f32>, mask: &Mask, tolerance_mm: f32) -> [u32; LBP_BINS] {
    debug_assert!(img.same_shape(mask), "LBP mask must match the image shape");
    // Rows in parallel; integer counts add up the same in any order.
    let on_slices = mask.same_shape(img);
    (0..img.height())
        .into_par_iter()
        .fold(
            || [0u32; LBP_BINS],
            |mut hist, y| {
                if on_slices && y > 0 && y + 1 < img.height() {
                    interior_row_counts(img, mask.row(y), y, tolerance_mm, &mut hist);
                    return hist;
                }
                for x in 0..img.width() {
                    if mask.get(x, y) != Some(&true) {
                        continue;
                    }
                    if let Some(code) = lbp_code(img, x, y, tolerance_mm) {
                        hist[lbp_bin(code) as usize] += 1;
                    }
                }
                hist
            },
        )
        .reduce(
            || [0u32; LBP_BINS],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        )
}

/// The counts of [`lbp_histogram`] on one row `y` away from the top and bottom borders, on
/// the three row slices: the same codes as [`lbp_code`] without its per-pixel bounds checks.
fn interior_row_counts(
    img: &Grid<f32>,
    mask_row: &[bool],
    y: usize,
    tolerance_mm: f32,
    hist: &mut [u32; LBP_BINS],
) {
    let w = img.width();
    let rows = [img.row(y - 1), img.row(y), img.row(y + 1)];
    for x in 1..w.saturating_sub(1) {
        if !mask_row[x] {
            continue;
        }
        let at = |dx: isize, dy: isize| rows[(1 + dy) as usize][(x as isize + dx) as usize];
        hist[lbp_bin(code_above(rows[1][x] + tolerance_mm, at)) as usize] += 1;
    }
}

/// How each pyramid level's histogram is normalised.
///
/// ```
/// use kernels_ref::lbp::HistogramNorm;
/// assert_eq!(HistogramNorm::default(), HistogramNorm::L1);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HistogramNorm {
    /// Divide by the sum of the counts (a level sums to 1).
    #[default]
    L1,
    /// Divide by the Euclidean norm of the counts (a level has unit length).
    L2,
}

/// Parameters of `lbp_features`.
///
/// ```
/// use kernels_ref::lbp::{HistogramNorm, LbpParams};
/// let p = LbpParams::default();
/// assert_eq!((p.levels, p.norm, p.tolerance_mm, p.first_level), (4, HistogramNorm::L1, 0.05, 0));
/// assert!(LbpParams { tolerance_mm: -0.1, ..p.clone() }.validate().is_err());
/// assert!(LbpParams { first_level: 5, ..p }.validate().is_err()); // 5 + 4 levels > 8
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LbpParams {
    /// Pyramid levels histogrammed, each contributing 58 values (paper: 3; default 4, see
    /// `Default`).
    pub levels: usize,
    /// Per-level normalisation.
    pub norm: HistogramNorm,
    /// Comparison tolerance in mm: a bit is set when `neighbour > centre + tolerance_mm`
    /// (0 = the paper's strict `>`). The same tolerance applies at every pyramid level; the
    /// levels are blurred height maps, still in mm. Finite, 0..=`MAX_TOLERANCE_MM`.
    pub tolerance_mm: f32,
    /// The first pyramid level histogrammed: the descriptor reads levels `first_level ..
    /// first_level + levels` (level 0 is the height map itself, each further level one
    /// Burt-Adelson `reduce`), so 1 starts on a once-smoothed, half-size image. The garment
    /// mask follows the same levels. `first_level + levels <= 8`.
    pub first_level: usize,
}

/// The largest accepted `LbpParams::tolerance_mm`: a height step of 10 cm between neighbouring
/// pixels is no longer texture.
pub const MAX_TOLERANCE_MM: f32 = 100.0;

/// Pyramid levels that `LbpParams::first_level + levels` may reach.
pub const MAX_PYRAMID_LEVELS: usize = 8;

impl Default for LbpParams {
    /// Four levels from the height map itself, tolerance 0.05 mm: chosen (2026-12-22) by the
    /// `robustness` matrix on 12 generated sensor conditions (stereo and Xtion-like models,
    /// noise x0.5/x1/x3, 58 and 40 degree lenses; 180 frames each, 5 folds by item x 2
    /// repeats, LBP alone, SVM RBF). Mean same-condition accuracy 55.3% (worst 46.1%)
    /// against 51.9% (worst 38.9%) for the paper's 3 levels with strict `>`: the fourth,
    /// coarsest level carries the shape that noisy or smoothed sensors keep, and 0.05 mm
    /// stops sub-noise differences from deciding the finest level's codes. Larger tolerances
    /// (0.1 mm) lose on the smoothed Xtion-like frames; see docs/robustness.md.
    fn default() -> Self {
        LbpParams { levels: 4, norm: HistogramNorm::L1, tolerance_mm: 0.05, first_level: 0 }
    }
}

impl LbpParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=MAX_PYRAMID_LEVELS).contains(&self.levels) {
            return Err(format!(
                "lbp.levels must be 1..={MAX_PYRAMID_LEVELS}, got {}",
                self.levels
            ));
        }
        if !(self.tolerance_mm.is_finite() && (0.0..=MAX_TOLERANCE_MM).contains(&self.tolerance_mm))
        {
            return Err(format!(
                "lbp.tolerance_mm must be a finite number of mm in 0..={MAX_TOLERANCE_MM}, got {}",
                self.tolerance_mm
            ));
        }
        if self.first_level.saturating_add(self.levels) > MAX_PYRAMID_LEVELS {
            return Err(format!(
                "lbp.first_level + lbp.levels must be at most {MAX_PYRAMID_LEVELS}, got {} + {}",
                self.first_level, self.levels
            ));
        }
        Ok(())
    }

    /// Pyramid levels to build: `first_level + levels` (saturating; `validate` bounds it).
    ///
    /// ```
    /// use kernels_ref::lbp::LbpParams;
    /// assert_eq!(LbpParams { first_level: 1, levels: 3, ..LbpParams::default() }.pyramid_levels(), 4);
    /// ```
    pub fn pyramid_levels(&self) -> usize {
        self.first_level.saturating_add(self.levels)
    }
}

/// Normalises one level; a level with no counts stays all zero instead of dividing by zero.
fn normalise(hist: &[u32; LBP_BINS], norm: HistogramNorm) -> [f32; LBP_BINS] {
    // Sum in f64 so large garments do not lose counts to f32 rounding before the division.
    let scale = match norm {
        HistogramNorm::L1 => hist.iter().map(|&c| c as f64).sum::<f64>(),
        HistogramNorm::L2 => hist.iter().map(|&c| (c as f64) * (c as f64)).sum::<f64>().sqrt(),
    };
    let mut out = [0.0f32; LBP_BINS];
    if scale > 0.0 {
        for (o, &c) in out.iter_mut().zip(hist) {
            *o = (c as f64 / scale) as f32;
        }
    }
    out
}

/// The multi-scale LBP descriptor: per pyramid level `first_level .. first_level + levels`
/// (`reduce` on the height map, `reduce_mask` on the garment mask) the 58-bin histogram of
/// codes with tolerance `tolerance_mm` inside the garment, normalised per level, concatenated
/// lowest level first: `58 * levels` values (232 for the default 4 levels).
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::lbp::{lbp_features, LbpParams};
/// let f = lbp_features(&Grid::new(16, 16, 0.0f32), &Grid::new(16, 16, true), &LbpParams::default());
/// assert_eq!(f.len(), 232);
/// assert_eq!(f[56], 1.0); // flat image: everything in the flat bin
/// ```
pub fn lbp_features(height: &Grid<f32>, garment: &Mask, p: &LbpParams) -> Vec<f32> {
    // The levels of `gaussian_pyramid` and `mask_pyramid`, one at a time: level 0 is the
    // height map itself, not a copy, and a level is dropped once the next is reduced.
    let mut img = Cow::Borrowed(height);
    let mut mask = Cow::Borrowed(garment);
    let mut out = Vec::with_capacity(LBP_BINS * p.levels);
    for level in 0..p.pyramid_levels() {
        if level > 0 {
            img = Cow::Owned(reduce(&img));
            mask = Cow::Owned(reduce_mask(&mask));
        }
        if level >= p.first_level {
            out.extend_from_slice(&normalise(&lbp_histogram(&img, &mask, p.tolerance_mm), p.norm));
        }
    }
    out
}

#[cfg(test)]
mod tests;
