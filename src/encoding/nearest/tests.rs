use super::*;
use crate::encoding::kmeans::tests::normal;
use crate::encoding::llc::{AtomWeighting, AUTHORS_CODE_SIGMA, PAPER_SIGMA};
use kernels_ref::rng::SplitMix64;
use proptest::prelude::*;

/// Values `offset + spread * N(0, 1)`, rounded to multiples of `spread / 64` (a power of
/// two when `spread` is), so that reflections `2 x - a` of grid values are exact.
fn grid_values(n: usize, spread: f32, offset: f32, rng: &mut SplitMix64) -> Vec<f32> {
    let step = spread / 64.0;
    (0..n).map(|_| ((offset + spread * normal(rng) as f32) / step).round() * step).collect()
}

/// A test case: atoms and rows with duplicates, rows on atoms and exact ties.
struct Case {
    dim: usize,
    atoms: Vec<f32>,
    populations: Vec<u64>,
    rows: Vec<f32>,
}

/// `k` atoms and `n` rows of `dim` values around `offset` with spread `spread`. Atom 1
/// duplicates atom 0 (when k >= 3, and the last atom duplicates atom 1), one row in four
/// is an atom, and one row in four is the midpoint of an atom and an atom made for it:
/// the two are equidistant from it, bit for bit (every difference is negated exactly).
fn case(seed: u64, k: usize, dim: usize, n: usize, spread: f32, offset: f32) -> Case {
    let mut rng = SplitMix64::new(seed);
    let mut atoms = grid_values(k * dim, spread, offset, &mut rng);
    let populations: Vec<u64> = (0..k).map(|_| 20 + rng.below(800) as u64).collect();
    let mut populations = populations;
    if k >= 3 {
        atoms.copy_within(0..dim, dim);
        atoms.copy_within(dim..2 * dim, (k - 1) * dim);
        populations[1] = populations[0];
    }
    let mut rows = grid_values(n * dim, spread, offset, &mut rng);
    for r in 0..n {
        let row = r * dim..(r + 1) * dim;
        match r % 4 {
            1 => {
                let j = rng.below(k);
                rows[row].copy_from_slice(&atoms[j * dim..(j + 1) * dim]);
            }
            // Row x = a + delta near atom a, and atom b = 2 x - a = a + 2 delta, b taking a
            // slot other than a's (above or below it) with a's population.
            3 if k >= 4 => {
                let (a, b) = (rng.below(k), rng.below(k));
                if a == b {
                    continue;
                }
                let step = spread / 64.0;
                for i in 0..dim {
                    let delta = step * (rng.below(5) as f32 - 2.0);
                    let x = atoms[a * dim + i] + delta;
                    rows[r * dim + i] = x;
                    atoms[b * dim + i] = 2.0 * x - atoms[a * dim + i];
                }
                populations[b] = populations[a];
            }
            _ => {}
        }
    }
    // A later tie may move an atom an earlier row was copied from or tied to: that row is
    // then an ordinary search.
    Case { dim, atoms, populations, rows }
}

fn weightings() -> [AtomWeighting; 4] {
    [
        AtomWeighting::None,
        AtomWeighting::Paper { sigma: PAPER_SIGMA },
        AtomWeighting::AuthorsCode { sigma: AUTHORS_CODE_SIGMA },
        AtomWeighting::Paper { sigma: 0.05 },
    ]
}

/// Screened and full scans agree bit for bit on `case`, for the nearest atom and for the
/// k smallest keys under every weighting.
fn assert_screen_matches(case: &Case, k_values: &[usize]) {
    let dim = case.dim;
    let screened = AtomTable::with_screening(&case.atoms, dim, Screening::Always);
    let plain = AtomTable::with_screening(&case.atoms, dim, Screening::Never);
    let nearest = screened.nearest(&case.rows);
    let reference: Vec<(usize, f32)> =
        case.rows.chunks_exact(dim).map(|x| nearest_atom(&case.atoms, dim, x)).collect();
    assert_eq!(plain.nearest(&case.rows), reference);
    for (got, want) in nearest.iter().zip(&reference) {
        assert!(got.0 == want.0 && got.1.to_bits() == want.1.to_bits(), "{got:?} vs {want:?}");
    }
    for weighting in weightings() {
        let scales = weighting.selection_scales(&case.populations);
        for &k in k_values.iter().filter(|&&k| k <= screened.k()) {
            let got = screened.k_smallest_keys(&case.rows, &scales, k);
            let want: Vec<usize> = case
                .rows
                .chunks_exact(dim)
                .flat_map(|x| k_smallest_scan(&case.atoms, dim, &scales, k, x))
                .collect();
            assert_eq!(plain.k_smallest_keys(&case.rows, &scales, k), want);
            assert_eq!(got, want, "{weighting:?}, k = {k}");
        }
    }
}

#[test]
fn screened_searches_match_the_scans_on_hand_made_ties() {
    // 1-D: atoms 0, 2, 2, 4 (a duplicate); rows on atoms, at midpoints (exact ties), beyond.
    let atoms = [0.0, 2.0, 2.0, 4.0];
    let rows = [1.0, 3.0, 2.0, 0.0, 4.0, -1.0, 5.0, 1.5];
    let table = AtomTable::with_screening(&atoms, 1, Screening::Always);
    let got: Vec<usize> = table.nearest(&rows).iter().map(|&(j, _)| j).collect();
    assert_eq!(got, [0, 1, 1, 0, 3, 0, 3, 1]);
    // Two nearest at equal keys keep the lower index first: row 1.0 -> 0 (1), 1 (1).
    let two = table.k_smallest_keys(&rows, &[1.0; 4], 2);
    assert_eq!(&two[..6], &[0, 1, 1, 2, 1, 2]);
    let case = Case { dim: 1, atoms: atoms.to_vec(), populations: vec![5; 4], rows: rows.to_vec() };
    assert_screen_matches(&case, &[1, 2, 3, 4]);
}

#[test]
fn screened_searches_match_the_scans_over_several_blocks() {
    // More rows than one block, in 25-D with values ~1 and in 208-D with values ~1e-3.
    let bsp = case(11, 64, 25, 2 * SCREEN_ROWS + 77, 1.0, 0.0);
    assert_screen_matches(&bsp, &[1, 5]);
    let finddd = case(12, 40, 208, SCREEN_ROWS + 5, 2f32.powi(-10), 2f32.powi(-8));
    assert_screen_matches(&finddd, &[1, 5]);
}

#[test]
fn huge_values_and_empty_inputs_fall_back_to_the_scan() {
    let atoms = [1e19f32, -1e19, 0.0, 3e18];
    let table = AtomTable::with_screening(&atoms, 1, Screening::Always);
    let rows = [2e19f32, -5e18, 1.0];
    let want: Vec<(usize, f32)> = rows.iter().map(|x| nearest_atom(&atoms, 1, &[*x])).collect();
    assert_eq!(table.nearest_counted(&rows), (want, 12));
    assert_eq!(table.nearest(&[]), vec![]);
    assert_eq!(table.k_smallest_keys(&[], &[1.0; 4], 2), Vec::<usize>::new());
    // A NaN scale: every key is scanned, as the reference does.
    let scales = [1.0, f64::NAN, 0.5, 1.0];
    let (got, evaluated) = table.k_smallest_counted(&[1.0, 2.0], &scales, 2);
    assert_eq!(evaluated, 8);
    let want: Vec<usize> =
        [1.0f32, 2.0].iter().flat_map(|x| k_smallest_scan(&atoms, 1, &scales, 2, &[*x])).collect();
    assert_eq!(got, want);
}

#[test]
fn bounds_hold_the_exact_kernel_values() {
    // Every pair: lo <= e <= hi, with room to spare (the bound doubles the worst case),
    // including rows far from the origin relative to their distances (cancellation).
    for (dim, spread, offset) in [(25, 1.0, 0.0), (25, 2f32.powi(-10), 1e3), (208, 2e-3, 5e-3)] {
        let c = case(21, 48, dim, 120, spread, offset);
        let table = AtomTable::with_screening(&c.atoms, dim, Screening::Always);
        let screen = table.screen.as_ref().unwrap();
        let (dots, row_norms) = table.products(&c.rows).unwrap();
        let stride = screen.atom_low.len();
        let mut worst = 0f64;
        for ((x, dots), &row_norm) in
            c.rows.chunks_exact(dim).zip(dots.chunks_exact(stride)).zip(&row_norms)
        {
            let (row_low, row_high) = screen.bound.row_terms(row_norm);
            for (j, &dot) in dots[..48].iter().enumerate() {
                let e = squared_distance(table.atom(j), x) as f64;
                let lo = screen.bound.low(screen.atom_low[j], dot) + row_low;
                let hi = screen.bound.high(screen.atom_high[j], dot) + row_high;
                assert!(lo <= e && e <= hi, "{lo} <= {e} <= {hi}");
                worst = worst.max((e - (lo + hi) / 2.0).abs() / ((hi - lo) / 2.0));
            }
        }
        assert!(worst < 0.5, "an error reached {worst} of the bound");
    }
}

#[test]
fn the_screen_leaves_few_candidates() {
    // Gaussian atoms and rows, 25-D, K = 256: the bound is tight enough that most rows have
    // one candidate for the nearest atom and a handful for the 5 smallest keys.
    let c = case(31, 256, 25, 1000, 1.0, 0.0);
    let table = AtomTable::with_screening(&c.atoms, 25, Screening::Always);
    let rows = c.rows.len() / 25;
    let (_, nearest) = table.nearest_counted(&c.rows);
    let scales = AtomWeighting::default().selection_scales(&c.populations);
    let (_, five) = table.k_smallest_counted(&c.rows, &scales, 5);
    let (nearest, five) = (nearest as f64 / rows as f64, five as f64 / rows as f64);
    assert!(nearest < 1.5, "{nearest} candidates a row for the nearest atom");
    assert!(five < 8.0, "{five} candidates a row for the 5 smallest keys");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn screened_searches_match_the_scans(
        seed in 0u64..1_000_000,
        dim_choice in 0usize..4,
        k in 1usize..70,
        n in 1usize..90,
        scale_choice in 0usize..4,
    ) {
        let dim = [1, 7, 25, 208][dim_choice];
        // Values ~1e-3, ~1, ~1e3, and ~1e3 with spread ~1e-3 (strong cancellation).
        let (spread, offset) = [
            (2f32.powi(-10), 0.0),
            (1.0, 0.0),
            (1024.0, 0.0),
            (2f32.powi(-10), 1000.0),
        ][scale_choice];
        let c = case(seed, k, dim, n, spread, offset);
        assert_screen_matches(&c, &[1, 2, 5]);
    }
}
