//! VLFeat-style 58-pattern local binary patterns on the height map (paper III-C-2).
//!
//! Each interior pixel gets an 8-bit code from its 3x3 neighbourhood (bit order E, SE, S, SW, W,
//! NW, N, NE with y down; a bit is set when the neighbour is strictly greater than the centre).
//! Codes map to 58 bins: the 56 uniform patterns with 1..=7 ones, one bin for all-zeros and
//! all-ones, one bin for the 198 non-uniform patterns. The descriptor is one histogram per level
//! of a 3-level Gaussian pyramid, each normalised on its own: 58 x 3 = 174 values.

use crate::grid::{Grid, Mask};
use crate::pyramid::{gaussian_pyramid, mask_pyramid};
use rayon::prelude::*;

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

/// The LBP code at `(x, y)`, or `None` on the 1-pixel border (and outside the image).
///
/// Bit `b` is set when the neighbour at `LBP_OFFSETS[b]` is strictly greater than the centre.
/// Any comparison with NaN is false, so a NaN centre gives code 0 and a NaN neighbour a clear bit.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::lbp::lbp_code;
/// let mut g = Grid::new(3, 3, 0.0f32);
/// g[(2, 1)] = 1.0; // east neighbour of the centre
/// assert_eq!(lbp_code(&g, 1, 1), Some(1));
/// assert_eq!(lbp_code(&g, 0, 1), None);
/// ```
pub fn lbp_code(img: &Grid<f32>, x: usize, y: usize) -> Option<u8> {
    if x == 0 || y == 0 || x + 1 >= img.width() || y + 1 >= img.height() {
        return None;
    }
    let centre = img[(x, y)];
    let mut code = 0u8;
    for (bit, &(dx, dy)) in LBP_OFFSETS.iter().enumerate() {
        let nx = (x as isize + dx) as usize;
        let ny = (y as isize + dy) as usize;
        if img[(nx, ny)] > centre {
            code |= 1 << bit;
        }
    }
    Some(code)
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

/// 58-bin LBP counts over the pixels where `mask` is true, skipping the 1-pixel image border.
///
/// `mask` should have the shape of `img`; mask pixels outside it count as false.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::lbp::lbp_histogram;
/// let h = lbp_histogram(&Grid::new(4, 4, 1.0f32), &Grid::new(4, 4, true));
/// assert_eq!(h[56], 4); // the 2x2 interior is flat
/// ```
pub fn lbp_histogram(img: &Grid<f32>, mask: &Mask) -> [u32; LBP_BINS] {
    debug_assert!(img.same_shape(mask), "LBP mask must match the image shape");
    // Rows in parallel; integer counts add up the same in any order.
    (0..img.height())
        .into_par_iter()
        .fold(
            || [0u32; LBP_BINS],
            |mut hist, y| {
                for x in 0..img.width() {
                    if mask.get(x, y) != Some(&true) {
                        continue;
                    }
                    if let Some(code) = lbp_code(img, x, y) {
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
/// assert_eq!((p.levels, p.norm), (3, HistogramNorm::L1));
/// ```
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LbpParams {
    /// Pyramid levels, each contributing 58 values (paper: 3).
    pub levels: usize,
    /// Per-level normalisation.
    pub norm: HistogramNorm,
}

impl Default for LbpParams {
    fn default() -> Self {
        LbpParams { levels: 3, norm: HistogramNorm::L1 }
    }
}

impl LbpParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=8).contains(&self.levels) {
            return Err(format!("lbp.levels must be 1..=8, got {}", self.levels));
        }
        Ok(())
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

/// The multi-scale LBP descriptor: per pyramid level (`reduce` on the height map,
/// `reduce_mask` on the garment mask) the 58-bin histogram inside the garment, normalised per
/// level, concatenated level 0 first: `58 * levels` values (174 for the default 3 levels).
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::lbp::{lbp_features, LbpParams};
/// let f = lbp_features(&Grid::new(16, 16, 0.0f32), &Grid::new(16, 16, true), &LbpParams::default());
/// assert_eq!(f.len(), 174);
/// assert_eq!(f[56], 1.0); // flat image: everything in the flat bin
/// ```
pub fn lbp_features(height: &Grid<f32>, garment: &Mask, p: &LbpParams) -> Vec<f32> {
    let images = gaussian_pyramid(height, p.levels);
    let masks = mask_pyramid(garment, p.levels);
    let mut out = Vec::with_capacity(LBP_BINS * p.levels);
    for (img, mask) in images.iter().zip(&masks) {
        out.extend_from_slice(&normalise(&lbp_histogram(img, mask), p.norm));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3x3 grid from rows written top to bottom, as the comments draw them.
    fn grid3(rows: [[f32; 3]; 3]) -> Grid<f32> {
        Grid::from_fn(3, 3, |x, y| rows[y][x])
    }

    fn code_and_bin(rows: [[f32; 3]; 3]) -> (u8, u8) {
        let code = lbp_code(&grid3(rows), 1, 1).expect("centre of a 3x3 grid is interior");
        (code, lbp_bin(code))
    }

    #[test]
    fn only_east_greater() {
        // 0 0 0
        // 0 5 9   E > centre: bit 0 -> code 1; run at bit 0 of length 1 -> bin 0*7 + 0 = 0
        // 0 0 0
        assert_eq!(code_and_bin([[0., 0., 0.], [0., 5., 9.], [0., 0., 0.]]), (1, 0));
    }

    #[test]
    fn east_southeast_south() {
        // 0 0 0
        // 0 5 6   E (bit 0), SE (bit 1), S (bit 2) -> code 0b111 = 7
        // 0 6 6   run at bit 0 of length 3 -> bin 0*7 + 2 = 2
        assert_eq!(code_and_bin([[0., 0., 0.], [0., 5., 6.], [0., 6., 6.]]), (7, 2));
    }

    #[test]
    fn run_wrapping_from_northeast_to_east() {
        // 0 0 8   NE (bit 7) and E (bit 0) -> code 0x81
        // 0 5 8   run starts at bit 7 (bit 6 clear), length 2 -> bin 7*7 + 1 = 50
        // 0 0 0
        assert_eq!(code_and_bin([[0., 0., 8.], [0., 5., 8.], [0., 0., 0.]]), (0x81, 50));
    }

    #[test]
    fn run_in_the_middle() {
        // 9 9 0   W (bit 4), NW (bit 5), N (bit 6) -> code 0b0111_0000 = 0x70
        // 9 5 0   run at bit 4 of length 3 -> bin 4*7 + 2 = 30
        // 0 0 0
        assert_eq!(code_and_bin([[9., 9., 0.], [9., 5., 0.], [0., 0., 0.]]), (0x70, 30));
    }

    #[test]
    fn seven_ones() {
        // 6 6 6   every neighbour but S (bit 2) -> code 0xFB
        // 6 5 6   run starts at bit 3 (bit 2 clear), length 7 -> bin 3*7 + 6 = 27
        // 6 5 6   (S equals the centre: not strictly greater)
        assert_eq!(code_and_bin([[6., 6., 6.], [6., 5., 6.], [6., 5., 6.]]), (0xFB, 27));
    }

    #[test]
    fn flat_patterns() {
        // All equal: no neighbour strictly greater -> 0x00 -> bin 56.
        assert_eq!(code_and_bin([[3.; 3]; 3]), (0x00, 56));
        // 9 9 9
        // 9 1 9   all neighbours greater -> 0xFF -> bin 56
        // 9 9 9
        assert_eq!(code_and_bin([[9., 9., 9.], [9., 1., 9.], [9., 9., 9.]]), (0xFF, 56));
    }

    #[test]
    fn non_uniform_pattern() {
        // 0 0 0
        // 0 5 7   E (bit 0) and S (bit 2), SE (bit 1) lower -> code 0b101 = 5
        // 0 7 0   two runs -> bin 57
        assert_eq!(code_and_bin([[0., 0., 0.], [0., 5., 7.], [0., 7., 0.]]), (5, 57));
    }

    #[test]
    fn nan_compares_false() {
        // NaN centre: every `neighbour > NaN` is false -> code 0.
        assert_eq!(code_and_bin([[9., 9., 9.], [9., f32::NAN, 9.], [9., 9., 9.]]), (0, 56));
        // NaN east neighbour: bit 0 clear, the rest greater -> 0xFE, run at 1 of length 7 -> 13.
        assert_eq!(code_and_bin([[9., 9., 9.], [9., 1., f32::NAN], [9., 9., 9.]]), (0xFE, 13));
    }

    #[test]
    fn border_has_no_code() {
        let g = Grid::new(4, 3, 0.0f32);
        for (x, y) in [(0, 0), (0, 1), (3, 1), (1, 0), (2, 2), (4, 1), (1, 3)] {
            assert_eq!(lbp_code(&g, x, y), None, "({x},{y})");
        }
        assert_eq!(lbp_code(&g, 1, 1), Some(0));
        assert_eq!(lbp_code(&g, 2, 1), Some(0));
        // Too small for any interior.
        assert_eq!(lbp_code(&Grid::new(2, 2, 0.0f32), 1, 1), None);
    }

    #[test]
    fn bin_counts() {
        let t = lbp_bin_table();
        let mut per_bin = [0usize; LBP_BINS];
        for &b in &t {
            per_bin[b as usize] += 1;
        }
        assert!(per_bin[..56].iter().all(|&n| n == 1), "each uniform bin exactly once");
        assert_eq!(per_bin[56], 2);
        assert_eq!(per_bin[57], 198);
        assert_eq!(per_bin.iter().sum::<usize>(), 256);
        for c in 0..=255u8 {
            assert_eq!(t[c as usize], lbp_bin(c));
        }
    }

    #[test]
    fn uniform_bins_round_trip() {
        // Building the pattern from (i, j) must give back bin i*7 + j-1.
        for i in 0..8u32 {
            for j in 1..=7u32 {
                let run = ((1u32 << j) - 1) as u8;
                let code = run.rotate_left(i);
                assert_eq!(lbp_bin(code) as u32, i * 7 + (j - 1), "i={i} j={j} code={code:#04x}");
            }
        }
    }

    #[test]
    fn histogram_counts_masked_interior_pixels() {
        // 5x4 image, interior is x in 1..=3, y in 1..=2 (6 pixels).
        // 0 0 0 0 0
        // 0 5 9 0 0    (1,1): E=9 > 5 -> code 1 -> bin 0
        // 0 0 0 0 0    (2,1): centre 9, nothing greater -> bin 56
        // 0 0 0 0 0    (3,1): W=9 > 0 only -> code 0x10 -> bin 4*7 = 28
        //              (1,2): NE=9 > 0 and N=5 > 0 -> bits 7, 6 -> 0xC0, run at 6, len 2 -> 43
        //              (2,2): N=9 and NW=5 > 0 -> bits 6, 5 -> 0x60, run at 5, len 2 -> 36
        //              (3,2): NW=9 > 0 -> bit 5 -> 0x20 -> bin 35
        let mut img = Grid::new(5, 4, 0.0f32);
        img[(1, 1)] = 5.0;
        img[(2, 1)] = 9.0;
        let all = Grid::new(5, 4, true);
        let h = lbp_histogram(&img, &all);
        let mut want = [0u32; LBP_BINS];
        for b in [0, 56, 28, 43, 36, 35] {
            want[b] += 1;
        }
        assert_eq!(h, want);

        // Mask out (2,1) and (3,2); the border pixels in the mask never count.
        let mut mask = all.clone();
        mask[(2, 1)] = false;
        mask[(3, 2)] = false;
        let h = lbp_histogram(&img, &mask);
        want[56] -= 1;
        want[35] -= 1;
        assert_eq!(h, want);
        assert_eq!(h.iter().sum::<u32>(), 4);

        assert_eq!(lbp_histogram(&img, &Grid::new(5, 4, false)), [0; LBP_BINS]);
    }

    #[test]
    fn features_length_and_normalisation() {
        let img = Grid::from_fn(24, 20, |x, y| ((x * 7 + y * 13) % 11) as f32);
        let mask = Grid::from_fn(24, 20, |x, y| x > 2 && y > 3);
        for levels in [1, 2, 3] {
            for norm in [HistogramNorm::L1, HistogramNorm::L2] {
                let f = lbp_features(&img, &mask, &LbpParams { levels, norm });
                assert_eq!(f.len(), LBP_BINS * levels);
                for level in f.chunks(LBP_BINS) {
                    let n = match norm {
                        HistogramNorm::L1 => level.iter().sum::<f32>(),
                        HistogramNorm::L2 => level.iter().map(|v| v * v).sum::<f32>().sqrt(),
                    };
                    assert!((n - 1.0).abs() < 1e-5, "levels {levels} {norm:?}: {n}");
                    assert!(level.iter().all(|&v| v >= 0.0));
                }
            }
        }
        assert_eq!(
            lbp_features(&img, &mask, &LbpParams { levels: 0, norm: HistogramNorm::L1 }).len(),
            0
        );
    }

    #[test]
    fn features_level_zero_is_the_normalised_histogram() {
        let img = Grid::from_fn(12, 10, |x, y| ((x * 3 + y * y) % 5) as f32);
        let mask = Grid::from_fn(12, 10, |x, _| x < 8);
        let f = lbp_features(&img, &mask, &LbpParams::default());
        let h = lbp_histogram(&img, &mask);
        let total: u32 = h.iter().sum();
        for b in 0..LBP_BINS {
            assert_eq!(f[b], (h[b] as f64 / total as f64) as f32);
        }
    }

    #[test]
    fn empty_level_stays_zero() {
        // Only pixel (1,1) is in the mask: level 0 has one count, level 1 maps (1,1) nowhere
        // (it keeps mask(2x, 2y) = mask(0|2.., ..)), so levels 1 and 2 are all zero.
        let img = Grid::from_fn(8, 8, |x, y| (x + y) as f32);
        let mut mask = Grid::new(8, 8, false);
        mask[(1, 1)] = true;
        let f = lbp_features(&img, &mask, &LbpParams { levels: 3, norm: HistogramNorm::L2 });
        assert_eq!(f[..LBP_BINS].iter().sum::<f32>(), 1.0);
        assert!(f[LBP_BINS..].iter().all(|&v| v == 0.0));
        assert!(f.iter().all(|v| v.is_finite()));
    }
}
