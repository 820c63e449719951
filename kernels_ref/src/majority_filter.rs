//! Majority (mode) filter on the shape-index class map (paper III-C-1).
//!
//! Label 0 means "no class" (planar, or outside the garment): it never votes and stays 0. Every
//! other pixel takes the most frequent non-zero label of its `(2r + 1) x (2r + 1)` window,
//! clipped at the image edges, ties going to the lowest label. Labels are 1..=9 in practice;
//! up to 15 are supported (`MAX_LABELS`).
//!
//! The fast version keeps one label histogram per column over the window's rows and slides a
//! window histogram along each row, so each pixel costs O(labels) rather than O(r^2); bands of
//! rows run in parallel with rayon. `majority_filter_naive` is the direct definition.

use crate::grid::Grid;
use rayon::prelude::*;

/// Labels must be below this (0 = no class, 1..=15 = classes).
///
/// ```
/// assert_eq!(kernels_ref::majority_filter::MAX_LABELS, 16);
/// ```
pub const MAX_LABELS: usize = 16;

/// Rows per parallel task: large enough that rebuilding the column histograms at the top of a
/// band (O(w r)) is small next to the band's own work.
const BAND_ROWS: usize = 32;

type Hist = [u32; MAX_LABELS];

/// Does `label` vote? 0 does not; labels >= `MAX_LABELS` are outside the contract and are
/// ignored (rather than indexing out of bounds) in release builds.
fn votes(label: u8) -> bool {
    label != 0 && (label as usize) < MAX_LABELS
}

/// The lowest label with the highest count among 1..`MAX_LABELS`, or `None` if nothing voted.
fn mode(hist: &Hist) -> Option<u8> {
    let mut best: Option<(u8, u32)> = None;
    for (label, &count) in hist.iter().enumerate().skip(1) {
        // Strictly greater keeps the first (lowest) label on ties.
        if count > 0 && best.is_none_or(|(_, c)| count > c) {
            best = Some((label as u8, count));
        }
    }
    best.map(|(label, _)| label)
}

/// The output value of one pixel given its window histogram.
fn filtered(label: u8, hist: &Hist) -> u8 {
    if !votes(label) {
        // 0 stays 0; an out-of-contract label is left alone.
        return label;
    }
    // The pixel votes for itself, so `mode` always finds something here.
    mode(hist).unwrap_or(label)
}

/// Mode filter: every pixel with a label >= 1 becomes the most frequent non-zero label in the
/// `(2 radius + 1)^2` window clipped at the image edges (ties to the lowest label); 0 pixels
/// stay 0 and do not vote. `radius == 0` is the identity.
///
/// Labels must be below `MAX_LABELS` (16); debug builds assert it, release builds leave such
/// pixels unchanged and do not count them.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::majority_filter::majority_filter;
/// let classes = Grid::from_vec(3, 1, vec![2, 5, 2]);
/// assert_eq!(majority_filter(&classes, 1).data(), &[2, 2, 2]);
/// ```
pub fn majority_filter(classes: &Grid<u8>, radius: usize) -> Grid<u8> {
    debug_assert!(
        classes.data().iter().all(|&l| (l as usize) < MAX_LABELS),
        "class labels must be < {MAX_LABELS}"
    );
    let (w, h) = (classes.width(), classes.height());
    if radius == 0 || w == 0 || h == 0 {
        return classes.clone();
    }
    let mut out = Grid::new(w, h, 0u8);
    out.data_mut().par_chunks_mut(BAND_ROWS * w).enumerate().for_each(|(band, rows)| {
        filter_band(classes, radius, band * BAND_ROWS, rows);
    });
    out
}

/// Adds (`add`) or removes one image row into the per-column histograms.
fn update_columns(cols: &mut [Hist], row: &[u8], add: bool) {
    for (hist, &label) in cols.iter_mut().zip(row) {
        if votes(label) {
            let c = &mut hist[label as usize];
            // Removal only ever undoes an earlier addition, so this never underflows.
            *c = if add { *c + 1 } else { *c - 1 };
        }
    }
}

fn add_hist(acc: &mut Hist, h: &Hist, add: bool) {
    for (a, &c) in acc.iter_mut().zip(h) {
        *a = if add { *a + c } else { *a - c };
    }
}

/// Filters output rows `y0..y0 + out_rows.len() / w` into `out_rows`.
fn filter_band(classes: &Grid<u8>, r: usize, y0: usize, out_rows: &mut [u8]) {
    let (w, h) = (classes.width(), classes.height());
    let band_h = out_rows.len() / w;
    // cols[x] counts the labels of column x over the window rows of the current output row.
    let mut cols = vec![[0u32; MAX_LABELS]; w];
    for y in y0.saturating_sub(r)..(y0 + r + 1).min(h) {
        update_columns(&mut cols, classes.row(y), true);
    }
    for dy in 0..band_h {
        let y = y0 + dy;
        if dy > 0 {
            // Slide the window down one row: row y + r enters, row y - r - 1 leaves.
            if y + r < h {
                update_columns(&mut cols, classes.row(y + r), true);
            }
            if y > r {
                update_columns(&mut cols, classes.row(y - r - 1), false);
            }
        }
        filter_row(classes.row(y), &cols, r, &mut out_rows[dy * w..(dy + 1) * w]);
    }
}

/// One output row from the column histograms, sliding the window histogram left to right.
fn filter_row(labels: &[u8], cols: &[Hist], r: usize, out: &mut [u8]) {
    let w = labels.len();
    let mut win = [0u32; MAX_LABELS];
    for col in &cols[..(r + 1).min(w)] {
        add_hist(&mut win, col, true);
    }
    for x in 0..w {
        if x > 0 {
            if x + r < w {
                add_hist(&mut win, &cols[x + r], true);
            }
            if x > r {
                add_hist(&mut win, &cols[x - r - 1], false);
            }
        }
        out[x] = filtered(labels[x], &win);
    }
}

/// The direct definition of `majority_filter`, O(w h r^2): the reference the fast version is
/// tested against.
///
/// ```
/// use kernels_ref::grid::Grid;
/// use kernels_ref::majority_filter::{majority_filter, majority_filter_naive};
/// let g = Grid::from_fn(7, 5, |x, y| ((x * 3 + y) % 4) as u8);
/// assert_eq!(majority_filter_naive(&g, 2), majority_filter(&g, 2));
/// ```
#[doc(hidden)]
pub fn majority_filter_naive(classes: &Grid<u8>, radius: usize) -> Grid<u8> {
    let (w, h) = (classes.width(), classes.height());
    Grid::from_fn(w, h, |x, y| {
        let mut hist = [0u32; MAX_LABELS];
        for wy in y.saturating_sub(radius)..(y + radius + 1).min(h) {
            for wx in x.saturating_sub(radius)..(x + radius + 1).min(w) {
                let l = classes[(wx, wy)];
                if votes(l) {
                    hist[l as usize] += 1;
                }
            }
        }
        filtered(classes[(x, y)], &hist)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn radius_zero_is_identity() {
        let g = Grid::from_fn(5, 4, |x, y| ((x + 2 * y) % 10) as u8);
        assert_eq!(majority_filter(&g, 0), g);
        assert_eq!(majority_filter_naive(&g, 0), g);
    }

    #[test]
    fn ties_go_to_the_lowest_label() {
        // 3 3 0
        // 0 5 5    centre (1,1) with r = 1 sees 3 x2, 5 x2 (the 0s do not vote): tie -> 3.
        // 0 0 0
        let g = Grid::from_vec(3, 3, vec![3, 3, 0, 0, 5, 5, 0, 0, 0]);
        let out = majority_filter(&g, 1);
        assert_eq!(out[(1, 1)], 3);
        // (2,1) sees (1..=2, 0..=2): 3, 0, 5, 5, 0, 0 -> 5 wins 2 to 1.
        assert_eq!(out[(2, 1)], 5);
        assert_eq!(out, majority_filter_naive(&g, 1));

        // Reversed order of appearance must not matter: 7 x1 vs 2 x1 -> 2.
        let g = Grid::from_vec(2, 1, vec![7, 2]);
        assert_eq!(majority_filter(&g, 1).data(), &[2, 2]);
    }

    #[test]
    fn zero_pixels_stay_zero_and_do_not_vote() {
        // 0 0 0
        // 0 4 0    the 4 is alone among 0s: it stays 4 (0 cannot win), the 0s stay 0.
        // 0 0 0
        let mut g = Grid::new(3, 3, 0u8);
        g[(1, 1)] = 4;
        assert_eq!(majority_filter(&g, 1), g);
        assert_eq!(majority_filter(&g, 3), g);

        // 1 2 2 / 0 2 0: the 0s stay 0 although the 2s surround them; the 1 becomes 2.
        let g = Grid::from_vec(3, 2, vec![1, 2, 2, 0, 2, 0]);
        assert_eq!(majority_filter(&g, 1).data(), &[2, 2, 2, 0, 2, 0]);
    }

    #[test]
    fn window_is_clipped_at_edges() {
        // 1D row, r = 1: x = 0 sees [1, 2] -> tie -> 1; x = 1 sees [1, 2, 2] -> 2.
        let g = Grid::from_vec(4, 1, vec![1, 2, 2, 1]);
        assert_eq!(majority_filter(&g, 1).data(), &[1, 2, 2, 1]);
        // Radius much larger than the image: every non-zero pixel gets the global mode.
        let g = Grid::from_vec(3, 2, vec![9, 9, 1, 0, 1, 1]);
        assert_eq!(majority_filter(&g, 50).data(), &[1, 1, 1, 0, 1, 1]);
    }

    #[test]
    fn label_fifteen_supported() {
        // x = 0 sees [15, 15]; x = 1 sees [15, 15, 14]; x = 2 sees [15, 14]: a tie -> 14.
        let g = Grid::from_vec(3, 1, vec![15, 15, 14]);
        assert_eq!(majority_filter(&g, 1).data(), &[15, 15, 14]);
    }

    #[test]
    fn empty_grids() {
        for (w, h) in [(0, 0), (0, 3), (4, 0)] {
            let g = Grid::new(w, h, 0u8);
            assert_eq!(majority_filter(&g, 2), g);
        }
    }

    #[test]
    fn several_bands_match_naive() {
        // Taller than BAND_ROWS so band seams are exercised.
        let g = Grid::from_fn(13, 3 * BAND_ROWS + 5, |x, y| ((x * 7 + y * 3 + x * y) % 10) as u8);
        for r in [1, 3, 7] {
            assert_eq!(majority_filter(&g, r), majority_filter_naive(&g, r), "radius {r}");
        }
    }

    fn grid_strategy() -> impl Strategy<Value = Grid<u8>> {
        (1usize..=30, 1usize..=30).prop_flat_map(|(w, h)| {
            proptest::collection::vec(0u8..=9, w * h).prop_map(move |d| Grid::from_vec(w, h, d))
        })
    }

    proptest! {
        #[test]
        fn fast_matches_naive(g in grid_strategy(), r in 0usize..=4) {
            prop_assert_eq!(majority_filter(&g, r), majority_filter_naive(&g, r));
        }
    }
}
