//! Hand-computed codes, bins and histograms of `lbp` (3x3 grids drawn as rows, y down).

use super::*;
use crate::pyramid::{gaussian_pyramid, mask_pyramid};

/// A 3x3 grid from rows written top to bottom, as the comments draw them.
fn grid3(rows: [[f32; 3]; 3]) -> Grid<f32> {
    Grid::from_fn(3, 3, |x, y| rows[y][x])
}

/// Code and bin of the centre of `rows` with tolerance `t` mm.
fn code_and_bin_at(rows: [[f32; 3]; 3], t: f32) -> (u8, u8) {
    let code = lbp_code(&grid3(rows), 1, 1, t).expect("centre of a 3x3 grid is interior");
    (code, lbp_bin(code))
}

/// Code and bin with the strict `>` (tolerance 0).
fn code_and_bin(rows: [[f32; 3]; 3]) -> (u8, u8) {
    code_and_bin_at(rows, 0.0)
}

fn params(levels: usize, norm: HistogramNorm) -> LbpParams {
    LbpParams { levels, norm, ..LbpParams::default() }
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
        assert_eq!(lbp_code(&g, x, y, 0.0), None, "({x},{y})");
    }
    assert_eq!(lbp_code(&g, 1, 1, 0.0), Some(0));
    assert_eq!(lbp_code(&g, 2, 1, 0.0), Some(0));
    // Too small for any interior.
    assert_eq!(lbp_code(&Grid::new(2, 2, 0.0f32), 1, 1, 0.0), None);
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
    let h = lbp_histogram(&img, &all, 0.0);
    let mut want = [0u32; LBP_BINS];
    for b in [0, 56, 28, 43, 36, 35] {
        want[b] += 1;
    }
    assert_eq!(h, want);

    // Mask out (2,1) and (3,2); the border pixels in the mask never count.
    let mut mask = all.clone();
    mask[(2, 1)] = false;
    mask[(3, 2)] = false;
    let h = lbp_histogram(&img, &mask, 0.0);
    want[56] -= 1;
    want[35] -= 1;
    assert_eq!(h, want);
    assert_eq!(h.iter().sum::<u32>(), 4);

    assert_eq!(lbp_histogram(&img, &Grid::new(5, 4, false), 0.0), [0; LBP_BINS]);
}

#[test]
fn features_length_and_normalisation() {
    let img = Grid::from_fn(24, 20, |x, y| ((x * 7 + y * 13) % 11) as f32);
    let mask = Grid::from_fn(24, 20, |x, y| x > 2 && y > 3);
    for levels in [1, 2, 3] {
        for norm in [HistogramNorm::L1, HistogramNorm::L2] {
            let f = lbp_features(&img, &mask, &params(levels, norm));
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
    assert_eq!(lbp_features(&img, &mask, &params(0, HistogramNorm::L1)).len(), 0);
}

#[test]
fn features_level_zero_is_the_normalised_histogram() {
    let img = Grid::from_fn(12, 10, |x, y| ((x * 3 + y * y) % 5) as f32);
    let mask = Grid::from_fn(12, 10, |x, _| x < 8);
    let f = lbp_features(&img, &mask, &LbpParams::default());
    let h = lbp_histogram(&img, &mask, 0.0);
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
    let f = lbp_features(&img, &mask, &params(3, HistogramNorm::L2));
    assert_eq!(f[..LBP_BINS].iter().sum::<f32>(), 1.0);
    assert!(f[LBP_BINS..].iter().all(|&v| v == 0.0));
    assert!(f.iter().all(|v| v.is_finite()));
}

#[test]
fn ties_never_set_a_bit_with_or_without_tolerance() {
    // 2 2 2
    // 2 2 2   every neighbour equals the centre: `2 > 2 + t` is false for t = 0 and t > 0
    // 2 2 2   -> 0x00 -> bin 56
    let flat = [[2.0; 3]; 3];
    for t in [0.0, 0.25, 1.0] {
        assert_eq!(code_and_bin_at(flat, t), (0x00, 56), "t = {t}");
    }
    // 1 1 3
    // 1 1 3   E, SE, NE are 2 mm higher (bits 0, 1, 7: 0x83, run at 7 of length 3 -> bin 51);
    // 1 1 3   the five ties stay clear at t = 0 and t = 0.25
    let step = [[1., 1., 3.], [1., 1., 3.], [1., 1., 3.]];
    assert_eq!(code_and_bin_at(step, 0.0), (0x83, 51));
    assert_eq!(code_and_bin_at(step, 0.25), (0x83, 51));
    // t = 2: `3 > 1 + 2` is false, a difference exactly at the tolerance -> 0x00
    assert_eq!(code_and_bin_at(step, 2.0), (0x00, 56));
}

#[test]
fn differences_below_at_and_above_the_tolerance() {
    // Every value and every sum below is exact in f32, so "at the tolerance" is unambiguous.
    //   NW 1.0    N 1.25     NE 0.875      differences from the centre 1.0:
    //   W  1.5    c 1.0      E  1.125      E +0.125, SE +0.25, S +0.5, SW +1.0,
    //   SW 2.0    S 1.5      SE 1.25       W +0.5, NW 0 (tie), N +0.25, NE -0.125
    let rows = [[1.0, 1.25, 0.875], [1.5, 1.0, 1.125], [2.0, 1.5, 1.25]];
    // t = 0: every positive difference sets its bit: E, SE, S, SW, W, N = bits 0-4 and 6
    // -> 0x5F, two runs -> bin 57.
    assert_eq!(code_and_bin_at(rows, 0.0), (0x5F, 57));
    // t = 0.125: threshold 1.125. E (+0.125) is at the tolerance: clear. SE, N (+0.25) above:
    // set -> bits 1-4 and 6 = 0x5E, two runs -> bin 57.
    assert_eq!(code_and_bin_at(rows, 0.125), (0x5E, 57));
    // t = 0.25: threshold 1.25. E (+0.125) below: clear; SE, N (+0.25) at: clear; S, W (+0.5)
    // and SW (+1.0) above: set -> bits 2, 3, 4 = 0x1C, run at 2 of length 3 -> bin 2*7 + 2 = 16.
    assert_eq!(code_and_bin_at(rows, 0.25), (0x1C, 16));
    // t = 0.5: threshold 1.5. S, W (+0.5) at: clear; only SW (+1.0) -> bit 3 = 0x08 -> bin 21.
    assert_eq!(code_and_bin_at(rows, 0.5), (0x08, 21));
    // t = 1.0: SW is at the tolerance too -> 0x00.
    assert_eq!(code_and_bin_at(rows, 1.0), (0x00, 56));
}

#[test]
fn tolerance_is_one_f32_addition_then_the_comparison() {
    // 0   0   0
    // 0   1.0 1.1   with t = 0.1 (both f32): 1.0f32 + 0.1f32 rounds to 1.1f32 exactly, so
    // 0   0   0     `1.1 > 1.0 + 0.1` is false. The difference 1.1f32 - 1.0f32 = 0.10000002 is
    //               above 0.1f32, so `n - c > t` (in f32 or f64) would set the bit: the rule is
    //               the addition, which the GPU computes the same way.
    let rows = [[0., 0., 0.], [0., 1.0, 1.1], [0., 0., 0.]];
    let (centre, east, t) = (rows[1][1], rows[1][2], 0.1f32);
    assert_eq!(centre + t, east);
    assert!(east - centre > t && (east as f64 - centre as f64) > t as f64);
    assert_eq!(code_and_bin_at(rows, 0.1), (0x00, 56));
    // Just above: the next f32 after 1.1 sets the bit.
    let above = f32::from_bits(1.1f32.to_bits() + 1);
    assert_eq!(code_and_bin_at([[0., 0., 0.], [0., 1.0, above], [0., 0., 0.]], 0.1), (1, 0));
}

#[test]
fn nan_compares_false_with_a_tolerance() {
    // 9 9 9
    // 9 N 9   NaN centre: NaN + 0.25 is NaN, `9 > NaN` is false -> code 0.
    // 9 9 9
    let nan_centre = [[9., 9., 9.], [9., f32::NAN, 9.], [9., 9., 9.]];
    assert_eq!(code_and_bin_at(nan_centre, 0.25), (0, 56));
    // 9 9 9
    // 9 1 N   NaN east neighbour: bit 0 clear; 9 > 1.25 for the rest -> 0xFE -> bin 13.
    // 9 9 9
    let nan_east = [[9., 9., 9.], [9., 1., f32::NAN], [9., 9., 9.]];
    assert_eq!(code_and_bin_at(nan_east, 0.25), (0xFE, 13));
    // 1.25 1.5 1.25
    // N    1   1.5    NaN west neighbour and two neighbours at the tolerance (1.25):
    // 1.25 1.5 1.25   only E, S, N (+0.5) are set -> bits 0, 2, 6 = 0x45 -> bin 57.
    let mixed = [[1.25, 1.5, 1.25], [f32::NAN, 1.0, 1.5], [1.25, 1.5, 1.25]];
    assert_eq!(code_and_bin_at(mixed, 0.25), (0x45, 57));
}

#[test]
fn histogram_uses_the_tolerance() {
    // The 5x4 image of `histogram_counts_masked_interior_pixels` with values 0, 0.25, 0.5:
    // 0 0    0   0 0
    // 0 0.25 0.5 0 0    t = 0.25: (1,1): E = 0.5 > 0.5? no -> 0x00; (2,1): nothing -> 0x00;
    // 0 0    0   0 0    (3,1): W = 0.5 > 0.25 -> 0x10 -> bin 28; (1,2): NE = 0.5 > 0.25, N at
    // 0 0    0   0 0    the tolerance -> 0x80 -> bin 49; (2,2): N = 0.5 -> 0x40 -> bin 42;
    //                   (3,2): NW = 0.5 -> 0x20 -> bin 35.
    let mut img = Grid::new(5, 4, 0.0f32);
    img[(1, 1)] = 0.25;
    img[(2, 1)] = 0.5;
    let mut want = [0u32; LBP_BINS];
    for b in [56, 56, 28, 49, 42, 35] {
        want[b] += 1;
    }
    assert_eq!(lbp_histogram(&img, &Grid::new(5, 4, true), 0.25), want);
}

#[test]
fn first_level_reads_the_levels_above_it() {
    let img = Grid::from_fn(40, 36, |x, y| ((x * 7 + y * 13) % 11) as f32 * 0.5);
    let mask = Grid::from_fn(40, 36, |x, y| x > 3 && y > 1 && x + y < 66);
    let images = gaussian_pyramid(&img, 4);
    let masks = mask_pyramid(&mask, 4);
    for t in [0.0, 0.25] {
        let p = LbpParams { tolerance_mm: t, first_level: 1, levels: 3, ..LbpParams::default() };
        p.validate().unwrap();
        let f = lbp_features(&img, &mask, &p);
        assert_eq!(f.len(), 3 * LBP_BINS);
        for (k, level) in (1..4).enumerate() {
            let h = lbp_histogram(&images[level], &masks[level], t);
            let total: u32 = h.iter().sum();
            assert!(total > 0, "level {level} has garment pixels");
            let want: Vec<f32> = h.iter().map(|&c| (c as f64 / total as f64) as f32).collect();
            assert_eq!(&f[k * LBP_BINS..(k + 1) * LBP_BINS], &want[..], "t {t} level {level}");
        }
        // The default reads level 0 first, which differs here.
        let p0 = LbpParams { tolerance_mm: t, levels: 3, ..LbpParams::default() };
        assert_ne!(lbp_features(&img, &mask, &p0)[..LBP_BINS], f[..LBP_BINS]);
        assert_eq!(lbp_features(&img, &mask, &p0)[LBP_BINS..], f[..2 * LBP_BINS]);
    }
}

#[test]
fn tolerance_applies_at_every_level() {
    // Small ripples (0.1 mm steps) survive at level 0 with t = 0 but not with t = 0.5, and the
    // blurred levels only shrink them, so every level becomes flat with t = 0.5.
    let img = Grid::from_fn(32, 32, |x, y| ((x + 2 * y) % 3) as f32 * 0.1);
    let mask = Grid::new(32, 32, true);
    let paper = LbpParams { levels: 3, tolerance_mm: 0.0, ..LbpParams::default() };
    let strict = lbp_features(&img, &mask, &paper);
    for level in 0..3 {
        assert!(strict[level * LBP_BINS + 56] < 1.0, "ripples give non-flat codes at {level}");
    }
    let tolerant = lbp_features(&img, &mask, &LbpParams { tolerance_mm: 0.5, ..paper });
    for level in 0..3 {
        assert_eq!(tolerant[level * LBP_BINS + 56], 1.0, "level {level} is flat");
    }
}

#[test]
fn validate_tolerance_and_first_level() {
    let ok = |tolerance_mm, first_level, levels| {
        LbpParams { levels, tolerance_mm, first_level, ..LbpParams::default() }.validate()
    };
    for (t, first, levels) in [(0.0, 0, 3), (0.05, 1, 3), (MAX_TOLERANCE_MM, 5, 3), (0.3, 0, 8)] {
        assert_eq!(ok(t, first, levels), Ok(()), "t {t} first {first} levels {levels}");
    }
    for t in [-0.01, -0.0 - 1e-30, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 100.5] {
        let e = ok(t, 0, 3).unwrap_err();
        assert!(e.starts_with("lbp.tolerance_mm must be"), "{t}: {e}");
    }
    for (first, levels) in [(6, 3), (1, 8), (usize::MAX, 3)] {
        let e = ok(0.0, first, levels).unwrap_err();
        assert!(e.starts_with("lbp.first_level + lbp.levels must be at most 8"), "{e}");
    }
    // -0.0 is zero: accepted, and gives the strict codes.
    assert_eq!(ok(-0.0, 0, 3), Ok(()));
}
