//! The accelerated seeding, assignment and distance kernels give the plain algorithm's
//! results bit for bit.

use super::{bits, clustered_rows, grid_rows, low_rank_histograms, normal, plain};
use super::{random_rows, sparse_histograms, PORTABLE_ONLY};
use crate::encoding::kmeans::distance::{
    block_distances, block_distances_portable, pair_distances, squared_distance, GROUP, PAIRS,
};
use crate::encoding::kmeans::groups::CentreGroups;
use crate::encoding::kmeans::lloyd::{add_drift, assign, assign_screened, update_centres, Round};
use crate::encoding::kmeans::screen::Projection;
use crate::encoding::kmeans::seeding::{seed, seed_centres, Seeded};
use crate::encoding::kmeans::{fit_codebook, KMeansParams, CHUNK_ROWS};
use kernels_ref::rng::SplitMix64;

/// FNV-1a over a sequence of words (bit patterns), for fingerprints.
fn fnv(words: impl IntoIterator<Item = u64>) -> u64 {
    words.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, w| (h ^ w).wrapping_mul(0x100_0000_01b3))
}

/// Fingerprint of a seeding and of a fitted codebook: (seeding hash, iterations, inertia
/// bits, atoms hash, populations hash).
fn fingerprint(data: &[f32], dim: usize, params: KMeansParams) -> (u64, usize, u64, u64, u64) {
    let params = params.check().unwrap();
    let seeding = seed_centres(&params, data, dim).unwrap();
    let codebook = fit_codebook(&params, data, dim).unwrap();
    (
        fnv(seeding.iter().map(|v| v.to_bits() as u64)),
        codebook.iterations(),
        codebook.inertia().to_bits(),
        fnv(codebook.atoms().iter().map(|v| v.to_bits() as u64)),
        fnv(codebook.populations().iter().copied()),
    )
}

/// Recorded with the plain (unaccelerated) k-means++ and Lloyd code: the accelerated code
/// must give bit-identical codebooks.
#[test]
fn codebooks_match_the_recorded_fingerprints() {
    let dense = clustered_rows(5000, 25, 21);
    let sparse = sparse_histograms(3000, 22);
    let got = [
        fingerprint(&dense, 25, KMeansParams::new(64).seed(3)),
        // No tolerance: Lloyd runs to convergence, through many small updates.
        fingerprint(&dense, 25, KMeansParams::new(64).seed(5).tol(0.0)),
        fingerprint(&sparse, 208, KMeansParams::new(32).seed(4)),
        fingerprint(&sparse, 208, KMeansParams::new(32).seed(6).tol(0.0).max_iter(40)),
    ];
    let expected = [
        (
            0x7f72_1ac8_8b11_7064,
            15,
            0x413e_8083_1acd_0000,
            0xb8b8_e0b7_c41a_ac33,
            0x52b2_5a68_389c_4575,
        ),
        (
            0x66f1_6840_39e8_e3a7,
            23,
            0x413e_7d67_e038_8000,
            0xb541_03a7_5b50_566e,
            0x298a_9cd7_4074_4c99,
        ),
        (
            0xa7a7_f8f2_2b90_4c2b,
            13,
            0x4048_ef3e_1438_0000,
            0xcce7_623a_6ad3_22d9,
            0x349f_1a17_9ab2_cbc1,
        ),
        (
            0x3497_7568_8048_d85f,
            16,
            0x4048_e54e_a600_0000,
            0xf268_01b3_b9ca_9e33,
            0xfa9d_f10e_953c_020b,
        ),
    ];
    assert_eq!(got, expected);
}

/// Asserts that the accelerated fit gives the plain fit's codebook, bit for bit.
fn assert_fit_matches_plain(data: &[f32], dim: usize, params: KMeansParams) {
    let params = params.check().unwrap();
    let want = plain::fit(&params, data, dim).expect("plain fit");
    let got = fit_codebook(&params, data, dim).expect("accelerated fit");
    assert_eq!(bits(got.atoms()), bits(want.atoms()), "atoms");
    assert_eq!(got.populations(), want.populations(), "populations");
    assert_eq!(got.inertia().to_bits(), want.inertia().to_bits(), "inertia");
    assert_eq!(got.iterations(), want.iterations(), "iterations");
}

/// Runs `iterations` Lloyd steps with the accelerated assignment (starting, as the fit
/// does, from what the seeding found), checking after each that labels, distances, the
/// changed count and the inertia equal the plain assignment's on the same centres.
fn check_assignment_against_plain(data: &[f32], dim: usize, k: usize, iterations: usize) {
    let n = data.len() / dim;
    let params = KMeansParams::new(k).seed(0).check().unwrap();
    let Seeded { mut centres, mut labels, mut distances, chunk_sums } =
        seed(&params, data, dim).unwrap();
    assert_eq!(bits(&centres), bits(&plain::seed(&params, data, dim).unwrap()), "seeds");
    let (mut plain_labels, mut plain_distances) = (vec![0usize; n], vec![0f32; n]);
    let (_, inertia) = plain::assign(data, dim, &centres, &mut plain_labels, &mut plain_distances);
    assert_eq!(chunk_sums.iter().fold(0.0, |s, &c| s + c).to_bits(), inertia.to_bits());
    assert_eq!(labels, plain_labels, "labels after seeding");
    assert_eq!(bits(&distances), bits(&plain_distances), "distances after seeding");
    let grouping = CentreGroups::new(&centres, dim);
    let groups = grouping.members.len();
    let mut bounds = vec![0f32; n * groups];
    let mut travel = vec![0f64; groups];
    let first = Round::new(&centres, dim, &grouping, &travel);
    for ((bounds, &label), &d) in bounds.chunks_exact_mut(groups).zip(&labels).zip(&distances) {
        first.initial_bounds(label, d, bounds);
    }
    for iteration in 1..iterations {
        let mut plain_moved = labels.clone();
        let want_centres = plain::update_centres(data, dim, k, &mut plain_moved, &distances);
        let (updated, moved) = update_centres(data, dim, k, &mut labels, &distances);
        assert_eq!(bits(&updated), bits(&want_centres), "centres, iteration {iteration}");
        assert_eq!(labels, plain_moved, "empty-cluster moves, iteration {iteration}");
        for i in moved {
            bounds[i * groups..(i + 1) * groups].fill(0.0);
        }
        add_drift(&centres, &updated, dim, &grouping, &mut travel);
        centres = updated;
        let round = Round::new(&centres, dim, &grouping, &travel);
        plain_labels.copy_from_slice(&labels);
        let got = assign(data, &round, &mut labels, &mut distances, &mut bounds);
        let want = plain::assign(data, dim, &centres, &mut plain_labels, &mut plain_distances);
        assert_eq!(got.0, want.0, "changed count, iteration {iteration}");
        assert_eq!(got.1.to_bits(), want.1.to_bits(), "inertia, iteration {iteration}");
        assert_eq!(labels, plain_labels, "labels, iteration {iteration}");
        assert_eq!(bits(&distances), bits(&plain_distances), "iteration {iteration}");
    }
}

#[test]
fn projected_seeding_equals_the_plain_one() {
    let data = low_rank_histograms(2500, 71);
    assert!(Projection::new(&data, 208).is_some(), "the projection is used");
    for (k, trials) in [(60, None), (20, Some(1))] {
        let mut params = KMeansParams::new(k).seed(k as u64);
        if let Some(trials) = trials {
            params = params.local_trials(trials);
        }
        let params = params.check().unwrap();
        let want = plain::seed(&params, &data, 208).unwrap();
        assert_eq!(bits(&seed_centres(&params, &data, 208).unwrap()), bits(&want));
    }
    assert_fit_matches_plain(&data, 208, KMeansParams::new(30).seed(9));
    // Large values: the bounds' margins scale with them.
    let large: Vec<f32> = data.iter().map(|v| v * 1e15).collect();
    assert_fit_matches_plain(&large, 208, KMeansParams::new(16).seed(10).max_iter(10));
}

#[test]
fn accelerated_assignment_equals_the_plain_one() {
    check_assignment_against_plain(&random_rows(2000, 3, 31), 3, 20, 10);
    check_assignment_against_plain(&clustered_rows(2500, 25, 32), 25, 48, 10);
    check_assignment_against_plain(&sparse_histograms(1200, 33), 208, 24, 8);
    check_assignment_against_plain(&random_rows(CHUNK_ROWS + 5, 11, 34), 11, 100, 8);
    // Ties everywhere (and duplicate rows), so that the lowest-index rule matters.
    let mut grid = grid_rows(2000, 2, 35);
    grid.extend_from_within(..200);
    check_assignment_against_plain(&grid, 2, 9, 10);
}

/// Runs `iterations` Lloyd steps with the screened assignment, checking after each that
/// labels, distances, the changed count and the inertia equal the plain assignment's.
fn check_screened_assignment_against_plain(data: &[f32], dim: usize, k: usize, iterations: usize) {
    let n = data.len() / dim;
    let params = KMeansParams::new(k).seed(1).check().unwrap();
    let Seeded { mut labels, mut distances, .. } = seed(&params, data, dim).unwrap();
    let (mut plain_labels, mut plain_distances) = (labels.clone(), distances.clone());
    for iteration in 1..iterations {
        let (centres, _) = update_centres(data, dim, k, &mut labels, &distances);
        plain_labels.copy_from_slice(&labels);
        let got = assign_screened(data, &centres, dim, &mut labels, &mut distances);
        let want = plain::assign(data, dim, &centres, &mut plain_labels, &mut plain_distances);
        assert_eq!(got.0, want.0, "changed count, iteration {iteration}");
        assert_eq!(got.1.to_bits(), want.1.to_bits(), "inertia, iteration {iteration}");
        assert_eq!(labels, plain_labels, "labels, iteration {iteration}");
        assert_eq!(bits(&distances), bits(&plain_distances), "iteration {iteration}");
    }
    assert_eq!(labels.len(), n);
}

#[test]
fn screened_assignment_equals_the_plain_one() {
    check_screened_assignment_against_plain(&sparse_histograms(1500, 36), 208, 48, 8);
    check_screened_assignment_against_plain(&low_rank_histograms(CHUNK_ROWS + 300, 37), 208, 20, 6);
    check_screened_assignment_against_plain(&clustered_rows(2500, 25, 38), 25, 64, 8);
    // Ties everywhere (and duplicate rows), so that the lowest-index rule matters.
    let mut grid = grid_rows(2000, 2, 39);
    grid.extend_from_within(..200);
    check_screened_assignment_against_plain(&grid, 2, 16, 8);
}

#[test]
fn seeding_equals_the_plain_seeding() {
    let cases: [(Vec<f32>, usize, usize); 5] = [
        (random_rows(1500, 2, 41), 2, 40),
        (clustered_rows(2000, 25, 42), 25, 70),
        (sparse_histograms(1100, 43), 208, 20),
        (grid_rows(2000, 3, 44), 3, 40),
        (random_rows(2 * CHUNK_ROWS, 1, 45), 1, 50),
    ];
    for (data, dim, k) in &cases {
        for trials in [None, Some(1), Some(3)] {
            let mut params = KMeansParams::new(*k).seed(*k as u64);
            if let Some(trials) = trials {
                params = params.local_trials(trials);
            }
            let params = params.check().unwrap();
            let want = plain::seed(&params, data, *dim).unwrap();
            assert_eq!(bits(&seed_centres(&params, data, *dim).unwrap()), bits(&want));
        }
    }
}

#[test]
fn fits_equal_the_plain_fits() {
    assert_fit_matches_plain(&clustered_rows(2000, 25, 51), 25, KMeansParams::new(40).seed(2));
    assert_fit_matches_plain(&sparse_histograms(1100, 52), 208, KMeansParams::new(16).seed(3));
    assert_fit_matches_plain(&grid_rows(1500, 2, 53), 2, KMeansParams::new(12).tol(0.0));
    // Very large values: squared distances overflow f32.
    let huge: Vec<f32> = random_rows(600, 4, 54).iter().map(|v| v * 3e19).collect();
    assert_fit_matches_plain(&huge, 4, KMeansParams::new(6).max_iter(5));
    // Tiny values: squared distances in the subnormal range.
    let tiny: Vec<f32> = random_rows(600, 4, 55).iter().map(|v| v * 1e-21).collect();
    assert_fit_matches_plain(&tiny, 4, KMeansParams::new(6).max_iter(20));
}

#[test]
fn portable_kernel_fits_equal_the_plain_fits() {
    PORTABLE_ONLY.store(true, std::sync::atomic::Ordering::Relaxed);
    assert_fit_matches_plain(&clustered_rows(1500, 25, 56), 25, KMeansParams::new(30).seed(4));
    assert_fit_matches_plain(&sparse_histograms(800, 57), 208, KMeansParams::new(12).seed(5));
    PORTABLE_ONLY.store(false, std::sync::atomic::Ordering::Relaxed);
}

#[test]
fn block_distances_equal_squared_distance() {
    let mut rng = SplitMix64::new(61);
    for dim in (1..=40).chain([63, 64, 65, 208]) {
        let atoms: Vec<f32> = (0..3 * GROUP * dim)
            .map(|i| if i % 7 == 0 { 0.0 } else { (10.0 * normal(&mut rng)) as f32 })
            .collect();
        let x: Vec<f32> = (0..dim).map(|_| normal(&mut rng) as f32).collect();
        let mut blocked = vec![0f32; atoms.len()];
        for (j, atom) in atoms.chunks_exact(dim).enumerate() {
            for (i, &v) in atom.iter().enumerate() {
                blocked[(j / GROUP * dim + i) * GROUP + j % GROUP] = v;
            }
        }
        let want: Vec<f32> = atoms.chunks_exact(dim).map(|a| squared_distance(a, &x)).collect();
        let mut got = vec![0f32; 3 * GROUP];
        block_distances(&blocked, &x, &mut got);
        assert_eq!(bits(&got), bits(&want), "dim {dim}");
        block_distances_portable(&blocked, &x, &mut got);
        assert_eq!(bits(&got), bits(&want), "portable, dim {dim}");
        // The same pairs, row-major, several at once.
        for count in [1, 3, PAIRS] {
            let pairs: Vec<(&[f32], &[f32])> =
                atoms.chunks_exact(dim).take(count).map(|a| (a, &x[..])).collect();
            let mut got = [0f32; PAIRS];
            pair_distances(&pairs, &mut got);
            assert_eq!(bits(&got[..count]), bits(&want[..count]), "pairs, dim {dim}");
        }
    }
}
