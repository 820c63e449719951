//! What the codebook does: clusters recovered, determinism, empty clusters, errors, serde and
//! the descriptor sample.

use std::collections::HashSet;

use kernels_ref::rng::SplitMix64;
use proptest::prelude::*;

use super::{normal, random_rows};
use crate::encoding::kmeans::lloyd::update_centres;
use crate::encoding::kmeans::seeding::{sample_by_potential, seed_centres};
use crate::encoding::kmeans::{
    fit_codebook, sample_descriptors, squared_distance, Codebook, KMeansParams, CHUNK_ROWS,
};
use crate::error::{Error, Result};

/// `per_cluster` rows around each of `centres`, noise `spread`, rows grouped by cluster.
fn gaussian_blobs(centres: &[&[f32]], per_cluster: usize, spread: f64, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let mut data = Vec::new();
    for centre in centres {
        for _ in 0..per_cluster {
            data.extend(centre.iter().map(|&c| c + (spread * normal(&mut rng)) as f32));
        }
    }
    data
}

#[test]
fn recovers_well_separated_gaussian_clusters() {
    let truth: [&[f32]; 4] =
        [&[0.0, 0.0, 0.0], &[10.0, 0.0, 0.0], &[0.0, 10.0, 0.0], &[0.0, 0.0, 10.0]];
    let data = gaussian_blobs(&truth, 50, 0.3, 11);
    let params = KMeansParams::new(4).seed(5).check().unwrap();
    let codebook = fit_codebook(&params, &data, 3).unwrap();
    for (c, centre) in truth.iter().enumerate() {
        let j = codebook.nearest(centre);
        // The mean of 50 points with sigma 0.3 is within ~0.04 per axis; 0.15 is > 3 sigma.
        for (a, t) in codebook.atom(j).iter().zip(centre.iter()) {
            assert!((a - t).abs() < 0.15, "atom {j} = {:?}, centre {centre:?}", codebook.atom(j));
        }
        assert_eq!(codebook.populations()[j], 50);
        for row in data[c * 150..(c + 1) * 150].chunks_exact(3) {
            assert_eq!(codebook.nearest(row), j);
        }
    }
    let recomputed: f64 = data
        .chunks_exact(3)
        .map(|row| squared_distance(row, codebook.atom(codebook.nearest(row))) as f64)
        .sum();
    assert!((codebook.inertia() - recomputed).abs() <= 1e-9 * recomputed);
}

#[test]
fn same_seed_same_codebook_whatever_the_thread_count() {
    // Several chunks of rows, so that the parallel split matters.
    let data = random_rows(3 * CHUNK_ROWS + 17, 5, 1);
    let params = KMeansParams::new(20).seed(9).check().unwrap();
    let fit_with = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| fit_codebook(&params, &data, 5).unwrap())
    };
    let one = fit_with(1);
    assert_eq!(one, fit_with(2));
    assert_eq!(one, fit_with(3));
    assert_eq!(one, fit_codebook(&params, &data, 5).unwrap());
    assert!(one.iterations() >= 1);
}

#[test]
fn different_seeds_give_different_seedings() {
    let data = random_rows(500, 4, 2);
    let seeding = |seed| seed_centres(&KMeansParams::new(8).seed(seed).check().unwrap(), &data, 4);
    assert_eq!(seeding(1).unwrap(), seeding(1).unwrap());
    assert_ne!(seeding(1).unwrap(), seeding(2).unwrap());
}

#[test]
fn seeding_picks_distinct_rows_and_plain_d2_works() {
    let data = random_rows(300, 2, 3);
    for trials in [1, 4] {
        let params = KMeansParams::new(30).local_trials(trials).seed(4).check().unwrap();
        let centres = seed_centres(&params, &data, 2).unwrap();
        let rows: HashSet<Vec<u32>> = centres
            .chunks_exact(2)
            .map(|c| {
                assert!(data.chunks_exact(2).any(|row| row == c), "a centre is not a row");
                c.iter().map(|v| v.to_bits()).collect()
            })
            .collect();
        assert_eq!(rows.len(), 30);
    }
}

#[test]
fn d2_sampling_follows_the_running_sum() {
    // Potentials 0, 1, 0, 3: targets in [0, 1) pick row 1, in [1, 4) row 3.
    let closest = [0.0, 1.0, 0.0, 3.0];
    let chunks = [4.0];
    assert_eq!(sample_by_potential(&closest, &chunks, 0.0), 1);
    assert_eq!(sample_by_potential(&closest, &chunks, 0.99), 1);
    assert_eq!(sample_by_potential(&closest, &chunks, 1.0), 3);
    assert_eq!(sample_by_potential(&closest, &chunks, 3.99), 3);
    assert_eq!(sample_by_potential(&closest, &chunks, 4.5), 3);
}

#[test]
fn empty_cluster_takes_the_farthest_row() {
    // Rows 0, 1, 2, 9 all in cluster 0; cluster 1 empty. Row 3 (value 9) is farthest.
    let data = [0.0, 1.0, 2.0, 9.0];
    let mut labels = vec![0, 0, 0, 0];
    let distances = [4.0, 1.0, 0.0, 49.0];
    let (centres, moved) = update_centres(&data, 1, 2, &mut labels, &distances);
    assert_eq!(labels, [0, 0, 0, 1]);
    assert_eq!(centres, [1.0, 9.0]);
    assert_eq!(moved, [3]);
}

#[test]
fn stops_at_max_iter_and_populations_match_nearest() {
    let data = random_rows(2000, 3, 4);
    let params = KMeansParams::new(16).max_iter(1).check().unwrap();
    let codebook = fit_codebook(&params, &data, 3).unwrap();
    assert_eq!(codebook.iterations(), 1);
    let mut counts = [0u64; 16];
    for row in data.chunks_exact(3) {
        counts[codebook.nearest(row)] += 1;
    }
    assert_eq!(codebook.populations(), &counts[..]);
    assert_eq!(codebook.training_size(), 2000);
}

#[test]
fn data_errors_are_input_errors() {
    let params = KMeansParams::new(3).check().unwrap();
    let input_err = |r: Result<Codebook>| matches!(r, Err(Error::Input { .. }));
    assert!(input_err(fit_codebook(&params, &[0.0, 1.0, 2.0, 3.0], 2)), "k > n");
    assert!(input_err(fit_codebook(&params, &[0.0, 1.0, f32::NAN, 3.0, 4.0, 5.0], 2)));
    assert!(input_err(fit_codebook(&params, &[0.0, 1.0, f32::INFINITY], 1)));
    assert!(input_err(fit_codebook(&params, &[0.0; 7], 2)), "length not a multiple");
    assert!(input_err(fit_codebook(&params, &[0.0; 6], 0)), "dim 0");
    // Six rows but only two distinct values.
    assert!(input_err(fit_codebook(&params, &[1.0, 1.0, 1.0, 2.0, 2.0, 2.0], 1)));
}

#[test]
fn bad_parameters_are_parameter_errors() {
    let param_err = |p: KMeansParams| matches!(p.check(), Err(Error::Parameter { .. }));
    assert!(param_err(KMeansParams::new(0)));
    assert!(param_err(KMeansParams::new(2).max_iter(0)));
    assert!(param_err(KMeansParams::new(2).tol(-1e-3)));
    assert!(param_err(KMeansParams::new(2).tol(f64::NAN)));
    assert!(param_err(KMeansParams::new(2).local_trials(0)));
    assert!(KMeansParams::new(2).tol(0.0).local_trials(1).check().is_ok());
    assert_eq!(KMeansParams::new(1).check().unwrap().local_trials(), 2);
    assert_eq!(KMeansParams::new(512).check().unwrap().local_trials(), 8);
}

#[test]
fn nearest_breaks_ties_to_the_lowest_index() {
    let codebook = Codebook::new(1, vec![-1.0, 1.0, 3.0], vec![1, 1, 1]).unwrap();
    assert_eq!(codebook.nearest(&[0.0]), 0);
    assert_eq!(codebook.nearest(&[2.0]), 1);
    assert_eq!(codebook.nearest(&[2.5]), 2);
    assert!(Codebook::new(2, vec![0.0; 3], vec![1]).is_err());
    assert!(Codebook::new(1, vec![0.0; 3], vec![1, 2]).is_err());
    assert!(Codebook::new(1, vec![f32::NAN], vec![1]).is_err());
}

#[test]
fn codebook_serde_round_trip() {
    let data = random_rows(200, 3, 6);
    let codebook = fit_codebook(&KMeansParams::new(5).check().unwrap(), &data, 3).unwrap();
    let json = serde_json::to_string(&codebook).unwrap();
    let back: Codebook = serde_json::from_str(&json).unwrap();
    assert_eq!(back, codebook);
    let broken = json.replace("\"dim\":3", "\"dim\":4");
    assert!(serde_json::from_str::<Codebook>(&broken).is_err());
}

#[test]
fn sample_is_distinct_bounded_and_deterministic() {
    // Every row distinct: frame f, row r holds [f, r]. Frame 3 is empty.
    let rows_in = |f: u32| if f == 3 { 0 } else { 100 + 13 * f };
    let frames: Vec<Vec<f32>> =
        (0..7).map(|f| (0..rows_in(f)).flat_map(|r| [f as f32, r as f32]).collect()).collect();
    let views: Vec<&[f32]> = frames.iter().map(Vec::as_slice).collect();
    let sample = sample_descriptors(&views, 2, 250, 42).unwrap();
    assert_eq!(sample.len(), 250 * 2);
    let keys: Vec<(u32, u32)> =
        sample.chunks_exact(2).map(|r| (r[0] as u32, r[1] as u32)).collect();
    assert!(keys.iter().all(|&(f, r)| f < 7 && r < rows_in(f)));
    // Distinct, and in frame order: strictly increasing keys.
    assert!(keys.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(sample, sample_descriptors(&views, 2, 250, 42).unwrap());
    assert_ne!(sample, sample_descriptors(&views, 2, 250, 43).unwrap());
    // Uniform over all rows: every non-empty frame is represented.
    let frames_hit: HashSet<u32> = keys.iter().map(|&(f, _)| f).collect();
    assert_eq!(frames_hit, HashSet::from([0, 1, 2, 4, 5, 6]));
    // No more rows than max_total: everything, in order.
    assert_eq!(sample_descriptors(&views[..4], 2, 10_000, 1).unwrap(), views[..4].concat());
    let total: usize = views.iter().map(|v| v.len() / 2).sum();
    assert_eq!(sample_descriptors(&views, 2, total, 1).unwrap(), views.concat());
    // One fewer than all: exactly one row left out.
    assert_eq!(sample_descriptors(&views, 2, total - 1, 1).unwrap().len(), (total - 1) * 2);
}

#[test]
fn sample_errors() {
    let frame: &[f32] = &[0.0; 6];
    assert!(matches!(sample_descriptors(&[frame], 2, 0, 1), Err(Error::Parameter { .. })));
    assert!(matches!(sample_descriptors(&[frame], 4, 5, 1), Err(Error::Input { .. })));
    assert!(matches!(sample_descriptors(&[frame], 0, 5, 1), Err(Error::Input { .. })));
}

#[test]
fn squared_distance_matches_the_plain_sum() {
    let a: Vec<f32> = (0..25).map(|i| i as f32 * 0.5).collect();
    let b: Vec<f32> = (0..25).map(|i| (i * i) as f32 * 0.01).collect();
    let plain: f64 = a.iter().zip(&b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    assert!((squared_distance(&a, &b) as f64 - plain).abs() <= 1e-6 * plain);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn populations_count_nearest_rows(seed in 0u64..1000, n in 10usize..200, k in 1usize..8) {
        let data = random_rows(n, 2, seed);
        let params = KMeansParams::new(k).seed(seed).check().unwrap();
        let codebook = fit_codebook(&params, &data, 2).unwrap();
        let mut counts = vec![0u64; k];
        for row in data.chunks_exact(2) {
            counts[codebook.nearest(row)] += 1;
        }
        prop_assert_eq!(codebook.populations(), &counts[..]);
    }
}
