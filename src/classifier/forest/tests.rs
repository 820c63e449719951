//! Tests of the random forest: accuracy on known problems, determinism, scores, parameter
//! errors, serde, a fingerprint of the trees, and the growth helpers (both layouts agree).

use proptest::prelude::*;

use super::grow::{grow_trees_with, midpoint, Settings};
use super::ranks::{Narrow, Wide};
use super::*;
use crate::classifier::test_data::{accuracy, blobs};

fn three_blobs(seed: u64) -> (Samples, Vec<usize>) {
    let centres =
        vec![vec![0.0, 0.0, 0.0, 0.0], vec![5.0, 5.0, 0.0, 0.0], vec![0.0, 5.0, 5.0, 5.0]];
    blobs(&centres, 30, 1.0, seed)
}

/// Label = sign(x0) xor sign(x1), plus two noise features.
fn xor(n: usize, seed: u64) -> (Samples, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for _ in 0..n {
        let row: Vec<f64> = (0..4).map(|_| 2.0 * rng.next_f64() - 1.0).collect();
        labels.push(((row[0] > 0.0) != (row[1] > 0.0)) as usize);
        rows.push(row);
    }
    (Samples::from_rows(&rows), labels)
}

#[test]
fn recovers_well_separated_classes() {
    let (x, y) = three_blobs(1);
    let forest =
        RandomForestParams::new().n_trees(60).seed(3).check().unwrap().fit(&x, &y, 3).unwrap();
    assert_eq!(accuracy(&forest, &x, &y), 1.0);
    let (x_test, y_test) = three_blobs(2);
    assert_eq!(accuracy(&forest, &x_test, &y_test), 1.0);
    assert!(forest.oob_accuracy().unwrap() > 0.95);
}

#[test]
fn learns_xor_that_stumps_cannot() {
    let (x, y) = xor(400, 5);
    let (x_test, y_test) = xor(400, 6);
    let deep =
        RandomForestParams::new().n_trees(100).max_features(MaxFeatures::Count(2)).check().unwrap();
    let deep = deep.fit(&x, &y, 2).unwrap();
    assert!(accuracy(&deep, &x_test, &y_test) > 0.9, "{}", accuracy(&deep, &x_test, &y_test));
    let stumps = RandomForestParams::new().n_trees(100).max_depth(Some(1)).check().unwrap();
    let stumps = stumps.fit(&x, &y, 2).unwrap();
    assert!(accuracy(&stumps, &x_test, &y_test) < 0.75);
}

#[test]
fn same_forest_for_any_thread_count() {
    let (x, y) = xor(200, 8);
    let params = RandomForestParams::new()
        .n_trees(40)
        .max_features(MaxFeatures::Count(2))
        .seed(11)
        .check()
        .unwrap();
    let grow = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| params.fit(&x, &y, 2).unwrap())
    };
    let one = grow(1);
    let two = grow(2);
    assert_eq!(one, two);
}

#[test]
fn different_seeds_give_different_forests() {
    let (x, y) = three_blobs(4);
    let fit_with = |seed| {
        RandomForestParams::new().n_trees(10).seed(seed).check().unwrap().fit(&x, &y, 3).unwrap()
    };
    assert_eq!(fit_with(1), fit_with(1));
    assert_ne!(fit_with(1), fit_with(2));
}

#[test]
fn scores_are_distributions() {
    // Random labels leave impure leaves only where rows coincide, so duplicate some rows.
    let mut rng = SplitMix64::new(9);
    let mut rows: Vec<Vec<f64>> =
        (0..60).map(|_| (0..3).map(|_| rng.next_f64()).collect()).collect();
    rows.extend(rows.clone());
    let y: Vec<usize> = (0..rows.len()).map(|i| if i < 4 { i % 4 } else { rng.below(4) }).collect();
    let x = Samples::from_rows(&rows);
    let forest = RandomForestParams::new().n_trees(30).check().unwrap().fit(&x, &y, 4).unwrap();
    assert!(forest.trees.iter().any(|t| !t.leaf_counts.is_empty()), "no impure leaf exercised");
    for _ in 0..50 {
        let probe: Vec<f64> = (0..3).map(|_| 1.2 * rng.next_f64() - 0.1).collect();
        let s = forest.scores(&probe);
        assert_eq!(s.len(), 4);
        assert!(s.iter().all(|&p| (0.0..=1.0).contains(&p)));
        assert!((s.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
    assert_eq!(forest.scores_many(&x)[7], forest.scores(x.row(7)));
}

#[test]
fn bad_parameters_are_parameter_errors() {
    let bad = [
        RandomForestParams::new().n_trees(0),
        RandomForestParams::new().max_features(MaxFeatures::Fraction(0.0)),
        RandomForestParams::new().max_features(MaxFeatures::Fraction(1.5)),
        RandomForestParams::new().max_features(MaxFeatures::Fraction(f64::NAN)),
        RandomForestParams::new().max_features(MaxFeatures::Count(0)),
        RandomForestParams::new().max_depth(Some(0)),
        RandomForestParams::new().min_samples_leaf(0),
    ];
    for p in bad {
        assert!(matches!(p.check(), Err(Error::Parameter { .. })), "{p:?}");
    }
    let (x, y) = three_blobs(1);
    let too_many = RandomForestParams::new().max_features(MaxFeatures::Count(5)).check().unwrap();
    assert!(matches!(too_many.fit(&x, &y, 3), Err(Error::Parameter { .. })));
    let ok = RandomForestParams::new().n_trees(2).check().unwrap();
    assert!(matches!(ok.fit(&x, &y, 2), Err(Error::Input { .. })));
    assert!(matches!(ok.fit(&x, &y[1..], 3), Err(Error::Input { .. })));
}

#[test]
fn max_features_resolution() {
    assert_eq!(MaxFeatures::Fraction(0.2).resolve(539).unwrap(), 107);
    assert_eq!(MaxFeatures::Fraction(0.2).resolve(3).unwrap(), 1);
    assert_eq!(MaxFeatures::Sqrt.resolve(539).unwrap(), 23);
    assert_eq!(MaxFeatures::All.resolve(7).unwrap(), 7);
}

#[test]
fn serde_round_trip_predicts_identically() {
    let (x, y) = three_blobs(5);
    let forest = RandomForestParams::new()
        .n_trees(20)
        .max_depth(Some(3))
        .check()
        .unwrap()
        .fit(&x, &y, 3)
        .unwrap();
    let text = serde_json::to_string(&forest).unwrap();
    let back: RandomForest = serde_json::from_str(&text).unwrap();
    let (probe, _) = three_blobs(6);
    for i in 0..probe.rows() {
        assert_eq!(back.scores(probe.row(i)), forest.scores(probe.row(i)));
    }
    assert_eq!(back.n_nodes(), forest.n_nodes());
    // serde_json may round a float's last bit unless its `float_roundtrip` feature is on.
    let (a, b) = (back.oob_accuracy().unwrap(), forest.oob_accuracy().unwrap());
    assert!((a - b).abs() < 1e-12);
}

#[test]
fn corrupt_forest_fails_to_load() {
    let (x, y) = three_blobs(5);
    let forest = RandomForestParams::new().n_trees(2).check().unwrap().fit(&x, &y, 3).unwrap();
    let mut value = serde_json::to_value(&forest).unwrap();
    // Point the root's left child back at the root: a walk would never end.
    value["trees"][0]["nodes"][0][2] = serde_json::json!(0);
    assert!(serde_json::from_value::<RandomForest>(value.clone()).is_err());
    value["trees"][0]["nodes"][0][2] = serde_json::json!(1);
    value["trees"][0]["nodes"][0][0] = serde_json::json!(4);
    assert!(serde_json::from_value::<RandomForest>(value).is_err());
}

/// A seeded data set with ties and partly constant features: 4 noisy classes in 40
/// features, some of them rounded to a few levels and some mostly zero.
fn fingerprint_data(n: usize, seed: u64) -> (Samples, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for i in 0..n {
        let c = i % 4;
        let row: Vec<f64> = (0..40)
            .map(|f| {
                let v = (c * (f % 5)) as f64 * 0.3 + 2.0 * rng.next_f64();
                match f % 4 {
                    0 => (v * 2.0).round(),
                    1 if rng.next_f64() < 0.7 => 0.0,
                    _ => v,
                }
            })
            .collect();
        rows.push(row);
        labels.push(c);
    }
    (Samples::from_rows(&rows), labels)
}

/// n_nodes, the out-of-bag accuracy's bits and an FNV-1a hash of the bits of every score
/// of `probe`, with their weighted sum for a readable check.
fn fingerprint(forest: &RandomForest, probe: &Samples) -> (usize, u64, u64, f64) {
    let scores = forest.scores_many(probe);
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    let mut sum = 0.0;
    for (i, row) in scores.iter().enumerate() {
        for (c, &s) in row.iter().enumerate() {
            for b in s.to_bits().to_le_bytes() {
                hash = (hash ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
            sum += (i + 1) as f64 * (c + 1) as f64 * s;
        }
    }
    (forest.n_nodes(), forest.oob_accuracy().map_or(0, f64::to_bits), hash, sum)
}

/// Pins the forest grown on a fixed data set, so that speed-ups cannot change a tree: the
/// values were computed by the straightforward per-node sorting implementation.
#[test]
fn forest_fingerprint_is_unchanged() {
    let (x, y) = fingerprint_data(300, 21);
    let (probe, _) = fingerprint_data(100, 22);
    let full = RandomForestParams::new()
        .n_trees(50)
        .max_features(MaxFeatures::Count(8))
        .seed(5)
        .check()
        .unwrap()
        .fit(&x, &y, 4)
        .unwrap();
    let limited = RandomForestParams::new()
        .n_trees(50)
        .max_features(MaxFeatures::Sqrt)
        .max_depth(Some(6))
        .min_samples_leaf(3)
        .seed(6)
        .check()
        .unwrap()
        .fit(&x, &y, 4)
        .unwrap();
    let no_bootstrap = RandomForestParams::new()
        .n_trees(10)
        .bootstrap(false)
        .min_samples_leaf(2)
        .seed(7)
        .check()
        .unwrap()
        .fit(&x, &y, 4)
        .unwrap();
    let got = [
        fingerprint(&full, &probe),
        fingerprint(&limited, &probe),
        fingerprint(&no_bootstrap, &probe),
    ];
    println!("{got:?}");
    let want = [
        (1710, 4607152394802501605, 5142176765441910629, 12848.800000000001),
        (1586, 4607122370804985801, 2815208584408232713, 12791.598922253634),
        (382, 0, 15059783195428787937, 12806.45),
    ];
    assert_eq!(got, want);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Fully grown bagging-free trees that see every feature fit distinct rows exactly.
    #[test]
    fn full_trees_fit_distinct_training_rows(
        rows in prop::collection::vec(prop::collection::vec(-10i32..10, 3), 2..40),
        seed in any::<u64>(),
    ) {
        let mut rows: Vec<Vec<f64>> =
            rows.into_iter().map(|r| r.into_iter().map(f64::from).collect()).collect();
        rows.sort_by(|a, b| a.partial_cmp(b).unwrap());
        rows.dedup();
        prop_assume!(rows.len() >= 2);
        let y: Vec<usize> = (0..rows.len()).map(|i| (i * 7 + seed as usize) % 2).collect();
        prop_assume!(y.contains(&0) && y.contains(&1));
        let x = Samples::from_rows(&rows);
        let params = RandomForestParams::new()
            .n_trees(3)
            .bootstrap(false)
            .max_features(MaxFeatures::All)
            .seed(seed);
        let forest = params.check().unwrap().fit(&x, &y, 2).unwrap();
        prop_assert!(forest.oob_accuracy().is_none());
        for (i, &label) in y.iter().enumerate() {
            prop_assert_eq!(forest.predict(x.row(i)), label);
        }
    }
}

#[test]
fn midpoint_separates() {
    assert_eq!(midpoint(1.0, 2.0), 1.5);
    let a = 1.0f64;
    let b = f64::from_bits(a.to_bits() + 1);
    assert_eq!(midpoint(a, b), a);
    assert!(midpoint(-f64::MAX, f64::MAX).is_finite());
}

/// Both layouts grow the same trees.
#[test]
fn narrow_and_wide_layouts_agree() {
    let mut rng = SplitMix64::new(3);
    let rows: Vec<Vec<f64>> = (0..150)
        .map(|i| {
            (0..6)
                .map(|f| ((i % 3) as f64 * (f % 2) as f64 + rng.next_f64() * 2.0).round())
                .collect()
        })
        .collect();
    let y: Vec<usize> = (0..150).map(|i| i % 3).collect();
    let x = Samples::from_rows(&rows);
    for params in [
        RandomForestParams::new().n_trees(8).max_features(MaxFeatures::Count(2)).seed(1),
        RandomForestParams::new().n_trees(8).min_samples_leaf(4).max_depth(Some(5)),
    ] {
        let settings = Settings { params: &params, n_classes: 3, max_features: 2 };
        let narrow = grow_trees_with::<Narrow>(&x, &y, &settings);
        let wide = grow_trees_with::<Wide>(&x, &y, &settings);
        assert_eq!(narrow, wide);
    }
}
