//! Gaussian pyramid (Burt & Adelson 1983) for the multi-scale LBP descriptor (paper III-C-2).
//!
//! Each level blurs the previous one with the separable 5-tap kernel `BURT_ADELSON` (a = 0.375)
//! and keeps the even pixels. The arithmetic order is fixed (horizontal pass, then vertical, taps
//! k = -2..=2, `acc = acc + w * v` starting from 0.0) so that the GPU twin can match it exactly.

use crate::grid::{Grid, Mask};
use rayon::prelude::*;

/// The Burt-Adelson 5-tap generating kernel with a = 0.375: `[1/16, 1/4, 3/8, 1/4, 1/16]`.
///
/// ```
/// use kernels_ref::pyramid::BURT_ADELSON;
/// assert_eq!(BURT_ADELSON.iter().sum::<f32>(), 1.0);
/// ```
pub const BURT_ADELSON: [f32; 5] = [0.0625, 0.25, 0.375, 0.25, 0.0625];

/// Mirror index `i` into `0..n` without repeating the edge (`-1 -> 1`, `n -> n - 2`).
///
/// Folding by the period `2 (n - 1)` keeps it correct for tiny `n` where one reflection is not
/// enough (n = 2: `-2 -> 0`, `3 -> 1`); with `n == 1` every index is 0. `n` must be >= 1.
fn reflect(i: isize, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let period = 2 * (n as isize - 1);
    let m = i.rem_euclid(period);
    if m >= n as isize {
        (period - m) as usize
    } else {
        m as usize
    }
}

/// One 5-tap dot product over `sample(k)` for k = -2..=2, in that order.
fn blur_taps<F: Fn(isize) -> f32>(sample: F) -> f32 {
    let mut acc = 0.0f32;
    for (t, &w) in BURT_ADELSON.iter().enumerate() {
        acc += w * sample(t as isize - 2);
    }
    acc
}

/// Blurs `src` with `BURT_ADELSON` (separable, mirror borders) and keeps the even pixels.
///
/// The output is `((w + 1) / 2, (h + 1) / 2)`. Only the columns and rows that survive the
/// subsampling are computed; the values are the same as blurring fully and then subsampling.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::pyramid::reduce;
/// let r = reduce(&Grid::new(5, 4, 2.0f32));
/// assert_eq!((r.width(), r.height()), (3, 2));
/// assert!(r.data().iter().all(|&v| v == 2.0));
/// ```
pub fn reduce(src: &Grid<f32>) -> Grid<f32> {
    let (w, h) = (src.width(), src.height());
    let (ow, oh) = (w.div_ceil(2), h.div_ceil(2));
    if ow == 0 || oh == 0 {
        return Grid::from_vec(ow, oh, Vec::new());
    }
    // Horizontal pass on every row, even columns only. Away from the borders the taps index
    // the row directly (no reflection); the sums are the same either way.
    let mut horizontal = Grid::new(ow, h, 0.0f32);
    horizontal.data_mut().par_chunks_mut(ow).enumerate().for_each(|(y, out)| {
        let row = src.row(y);
        for (ox, o) in out.iter_mut().enumerate() {
            let x = 2 * ox;
            *o = if x >= 2 && x + 2 < w {
                blur_taps(|k| row[(x as isize + k) as usize])
            } else {
                blur_taps(|k| row[reflect(x as isize + k, w)])
            };
        }
    });
    // Vertical pass on the even rows: five whole rows of the horizontal pass per output row.
    let mut out = Grid::new(ow, oh, 0.0f32);
    out.data_mut().par_chunks_mut(ow).enumerate().for_each(|(oy, out)| {
        let y = 2 * oy as isize;
        let rows = [-2, -1, 0, 1, 2].map(|k| horizontal.row(reflect(y + k, h)));
        for (ox, o) in out.iter_mut().enumerate() {
            *o = blur_taps(|k| rows[(k + 2) as usize][ox]);
        }
    });
    out
}

/// Subsamples a mask to the grid of `reduce`: `out(x, y) = mask(2x, 2y)`.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::pyramid::reduce_mask;
/// let m = Grid::from_fn(3, 3, |x, y| x == 2 && y == 0);
/// assert_eq!(reduce_mask(&m).data(), &[false, true, false, false]);
/// ```
pub fn reduce_mask(mask: &Mask) -> Mask {
    let (ow, oh) = (mask.width().div_ceil(2), mask.height().div_ceil(2));
    Grid::par_from_fn(ow, oh, |x, y| mask[(2 * x, 2 * y)])
}

/// `levels` pyramid levels: level 0 is a copy of `src`, level i + 1 is `reduce(level i)`.
/// `levels == 0` gives an empty vector.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::pyramid::gaussian_pyramid;
/// let p = gaussian_pyramid(&Grid::new(8, 6, 1.0f32), 3);
/// let sizes: Vec<_> = p.iter().map(|g| (g.width(), g.height())).collect();
/// assert_eq!(sizes, [(8, 6), (4, 3), (2, 2)]);
/// ```
pub fn gaussian_pyramid(src: &Grid<f32>, levels: usize) -> Vec<Grid<f32>> {
    build_pyramid(src, levels, reduce)
}

/// The mask pyramid matching `gaussian_pyramid`: level i + 1 is `reduce_mask(level i)`.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::pyramid::mask_pyramid;
/// let p = mask_pyramid(&Grid::new(5, 5, true), 3);
/// assert_eq!(p[2].width(), 2);
/// assert_eq!(p[2].count(), 4);
/// ```
pub fn mask_pyramid(mask: &Mask, levels: usize) -> Vec<Mask> {
    build_pyramid(mask, levels, reduce_mask)
}

fn build_pyramid<T: Clone>(
    src: &Grid<T>,
    levels: usize,
    step: fn(&Grid<T>) -> Grid<T>,
) -> Vec<Grid<T>> {
    let mut out: Vec<Grid<T>> = Vec::with_capacity(levels);
    for _ in 0..levels {
        let next = match out.last() {
            None => src.clone(),
            Some(prev) => step(prev),
        };
        out.push(next);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_sums_to_one_and_is_symmetric() {
        assert_eq!(BURT_ADELSON.iter().sum::<f32>(), 1.0);
        assert_eq!(BURT_ADELSON[0], BURT_ADELSON[4]);
        assert_eq!(BURT_ADELSON[1], BURT_ADELSON[3]);
        // a = 0.375 and the Burt-Adelson constraint: 1/4 and 1/4 - a/2.
        assert_eq!(BURT_ADELSON[2], 0.375);
        assert_eq!(BURT_ADELSON[1], 0.25);
        assert_eq!(BURT_ADELSON[0], 0.25 - 0.375 / 2.0);
    }

    #[test]
    fn reflect_mirrors_without_repeating_the_edge() {
        assert_eq!(reflect(-1, 5), 1);
        assert_eq!(reflect(-2, 5), 2);
        assert_eq!(reflect(5, 5), 3);
        assert_eq!(reflect(6, 5), 2);
        assert_eq!(reflect(2, 5), 2);
        // n = 2 needs more than one fold.
        assert_eq!(reflect(-2, 2), 0);
        assert_eq!(reflect(-1, 2), 1);
        assert_eq!(reflect(2, 2), 0);
        assert_eq!(reflect(3, 2), 1);
        for i in -2..=2 {
            assert_eq!(reflect(i, 1), 0);
        }
    }

    #[test]
    fn reduce_sizes_odd_and_even() {
        for (w, h, ow, oh) in
            [(1, 1, 1, 1), (2, 2, 1, 1), (3, 2, 2, 1), (4, 5, 2, 3), (7, 8, 4, 4), (0, 3, 0, 2)]
        {
            let r = reduce(&Grid::new(w, h, 0.5f32));
            assert_eq!((r.width(), r.height()), (ow, oh), "input {w}x{h}");
            let m = reduce_mask(&Grid::new(w, h, true));
            assert_eq!((m.width(), m.height()), (ow, oh), "mask input {w}x{h}");
        }
    }

    #[test]
    fn constant_image_stays_constant() {
        // Dyadic kernel weights make the constant exact for a value like 3.25.
        for (w, h) in [(1, 1), (2, 3), (9, 7), (16, 16)] {
            let p = gaussian_pyramid(&Grid::new(w, h, 3.25f32), 4);
            assert_eq!(p.len(), 4);
            for level in &p {
                assert!(level.data().iter().all(|&v| v == 3.25), "size {w}x{h}");
            }
        }
    }

    #[test]
    fn linear_ramp_stays_a_ramp_in_the_interior() {
        // A symmetric kernel summing to 1 reproduces linear functions away from the border:
        // out(ox, oy) = src(2 ox, 2 oy) = 2 ox * 1.5 + 2 oy * 0.5.
        let src = Grid::from_fn(20, 18, |x, y| 1.5 * x as f32 + 0.5 * y as f32);
        let r = reduce(&src);
        for oy in 1..r.height() - 1 {
            for ox in 1..r.width() - 1 {
                let want = 3.0 * ox as f32 + oy as f32;
                assert!(
                    (r[(ox, oy)] - want).abs() < 1e-4,
                    "({ox},{oy}): {} vs {want}",
                    r[(ox, oy)]
                );
            }
        }
    }

    #[test]
    fn reduce_matches_a_hand_computed_impulse() {
        // 5x1 impulse at x = 2. Output x = 0 reads indices [2, 1, 0, 1, 2] (mirror): the impulse
        // is hit by taps k = -2 and k = 2 -> 2/16; x = 2 hits it with the centre tap 3/8; x = 4
        // reads [2, 3, 4, 3, 2] -> 2/16. With h = 1 every vertical tap reads row 0 and the
        // weights sum to 1.
        let src = Grid::from_vec(5, 1, vec![0.0, 0.0, 1.0, 0.0, 0.0]);
        let r = reduce(&src);
        assert_eq!(r.data(), &[0.125, 0.375, 0.125]);
    }

    #[test]
    fn border_uses_mirror_reflection() {
        // 3x1 [a, b, c], x = 0 taps at -2..=2 read indices [2, 1, 0, 1, 2].
        let src = Grid::from_vec(3, 1, vec![1.0, 2.0, 4.0]);
        let r = reduce(&src);
        let x0 = 0.0625 * 4.0 + 0.25 * 2.0 + 0.375 * 1.0 + 0.25 * 2.0 + 0.0625 * 4.0;
        // x = 2 taps read indices [0, 1, 2, 1, 0].
        let x2 = 0.0625 * 1.0 + 0.25 * 2.0 + 0.375 * 4.0 + 0.25 * 2.0 + 0.0625 * 1.0;
        assert_eq!(r.data(), &[x0, x2]);
    }

    #[test]
    fn reduce_mask_keeps_even_pixels() {
        let m = Grid::from_fn(5, 4, |x, y| (x + 3 * y) % 4 == 0);
        let r = reduce_mask(&m);
        assert_eq!((r.width(), r.height()), (3, 2));
        for oy in 0..2 {
            for ox in 0..3 {
                assert_eq!(r[(ox, oy)], m[(2 * ox, 2 * oy)]);
            }
        }
    }

    #[test]
    fn pyramid_levels() {
        let src = Grid::from_fn(9, 5, |x, y| (x * y) as f32);
        assert!(gaussian_pyramid(&src, 0).is_empty());
        let p = gaussian_pyramid(&src, 3);
        assert_eq!(p[0], src);
        assert_eq!(p[1], reduce(&src));
        assert_eq!(p[2], reduce(&p[1]));
        let m = mask_pyramid(&Grid::new(9, 5, true), 3);
        let sizes: Vec<_> = m.iter().map(|g| (g.width(), g.height())).collect();
        assert_eq!(sizes, [(9, 5), (5, 3), (3, 2)]);
    }
}
