use super::*;
use crate::classifier::choice::{ClassifierKind, ClassifierSettings, Fusion};
use crate::classifier::{Classifier, Samples};
use crate::scaler::MinMaxScaler;
use kernels_ref::rng::SplitMix64;

/// `n` rows of 3 classes: block `I` (4 columns) carries the class in its mean with noise of
/// width `spread`, block `N` (40 columns) is pure (binary) noise.
fn informative_and_noise(seed: u64, n: usize, spread: f64) -> (Samples, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let mut rows = Vec::new();
    let y: Vec<usize> = (0..n).map(|r| r % 3).collect();
    for &c in &y {
        let mut row: Vec<f64> =
            (0..4).map(|k| ((c + k) % 3) as f64 + spread * (rng.next_f64() - 0.5)).collect();
        // Binary noise: random neighbours by Hamming distance, which an RBF kernel follows.
        row.extend((0..40).map(|_| (rng.next_f64() < 0.5) as u8 as f64));
        rows.push(row);
    }
    (Samples::from_rows(&rows), y)
}

fn layout() -> Vec<(String, usize)> {
    vec![("I".to_string(), 4), ("N".to_string(), 40)]
}

/// The concatenated RBF SVM of the paper (C = 10, gamma = 10 / D).
fn concatenated() -> ClassifierSettings {
    ClassifierSettings { fusion: Fusion::Concatenate, ..Default::default() }
}

/// `f` on the tuning problem of rows `x` and labels `y` (3 classes, the [`layout`] blocks),
/// every row its own item, no outer test item.
fn on_problem<R>(x: &Samples, y: &[usize], f: impl FnOnce(&TuneProblem) -> R) -> R {
    let items: Vec<String> = (0..x.rows()).map(|r| format!("row{r}")).collect();
    let items: Vec<&str> = items.iter().map(String::as_str).collect();
    let (none, layout) = (BTreeSet::new(), layout());
    f(&TuneProblem { x, layout: &layout, y, n_classes: 3, items: &items, outer_test_items: &none })
}

/// Test accuracy of an SVM RBF (`base`) trained on `train` with `choice` applied (or as it
/// is); `cols` picks the columns, whose blocks are `lengths` long.
fn accuracy(
    base: &ClassifierSettings,
    train: (&Samples, &[usize]),
    test: (&Samples, &[usize]),
    (cols, lengths): (Range<usize>, &[usize]),
    choice: Option<&TuneChoice>,
) -> f64 {
    let pick = |x: &Samples| {
        let rows: Vec<Vec<f64>> = (0..x.rows()).map(|r| x.row(r)[cols.clone()].to_vec()).collect();
        Samples::from_rows(&rows)
    };
    let (xt, xv) = (pick(train.0), pick(test.0));
    let scaler = MinMaxScaler::fit(&xt).unwrap();
    let (mut xt, mut xv) = (scaler.transform(&xt).unwrap(), scaler.transform(&xv).unwrap());
    let mut settings = base.clone();
    if let Some(c) = choice {
        if TuneChoice::weights_rows(base) {
            (xt, xv) = (c.weights.apply(&xt), c.weights.apply(&xv));
        }
        settings = c.apply(base);
    }
    let model = settings.fit(&xt, lengths, train.1, 3).unwrap();
    let hits = (0..xv.rows()).filter(|&r| model.predict(xv.row(r)) == test.1[r]).count();
    hits as f64 / xv.rows() as f64
}

use std::ops::Range;

#[test]
fn tuning_weights_the_informative_block_up_and_matches_it_alone() {
    let (x, y) = informative_and_noise(5, 240, 3.0);
    let (xt, yt) = informative_and_noise(6, 600, 3.0);
    on_problem(&x, &y, |p| {
        for base in [concatenated(), ClassifierSettings::default()] {
            let choice = tune(p, &base, &TuneSettings::default(), 9).unwrap();
            assert!(choice.inner_accuracy >= choice.default_accuracy);
            let (train, test) = ((&x, &y[..]), (&xt, &yt[..]));
            let tuned = accuracy(&base, train, test, (0..44, &[4, 40]), Some(&choice));
            let fused = accuracy(&base, train, test, (0..44, &[4, 40]), None);
            let alone = accuracy(&base, train, test, (0..4, &[4]), None);
            let noise = accuracy(&base, train, test, (4..44, &[40]), None);
            eprintln!("{base:?}: tuned {tuned} fused {fused} informative {alone} noise {noise}");
            let w = &choice.weights.weights;
            if base.averages_kernels() {
                // The noise block's kernel is near-constant (every pair about as far apart), so
                // averaging it in costs little even untuned.
                assert!(fused >= alone - 0.05, "averaged {fused} vs the informative block {alone}");
                assert!(w[0] >= w[1], "informative {} vs noise {}", w[0], w[1]);
            } else {
                assert!(
                    fused < alone - 0.1,
                    "the noise block must hurt the concatenation: {fused}"
                );
                assert!(w[0] > w[1], "informative {} vs noise {}", w[0], w[1]);
            }
            assert!(tuned >= alone.max(noise) - 0.01, "tuned {tuned}, best single block {alone}");
        }
    })
}

#[test]
fn the_linear_svm_is_tuned_without_gamma_and_forests_are_refused() {
    let (x, y) = informative_and_noise(7, 90, 1.5);
    on_problem(&x, &y, |p| {
        let linear = ClassifierSettings { kind: ClassifierKind::SvmLinear, ..Default::default() };
        let s = TuneSettings { sweeps: 1, ..TuneSettings::default() };
        let choice = tune(p, &linear, &s, 1).unwrap();
        assert_eq!(choice.gamma, None);
        assert!(s.c_steps.iter().any(|&e| choice.c == 10.0 * 2f64.powi(e)), "{}", choice.c);
        let rf = ClassifierSettings { kind: ClassifierKind::Rf, ..Default::default() };
        let e = tune(p, &rf, &s, 1).unwrap_err().to_string();
        assert!(e.contains("`tune`") && e.contains("rf"), "{e}");
    })
}

#[test]
fn a_leaking_inner_split_is_refused() {
    let test: BTreeSet<&str> = ["t1", "t2"].into();
    // A fair split: items a, b, c, d over 2 folds.
    let items = ["a", "a", "b", "c", "d", "d"];
    assert!(check_inner_folds(&items, &[0, 0, 1, 0, 1, 1], 2, &test).is_ok());
    // An outer test item put into inner fold 1: it is in fold 0's training part.
    let leaking = ["a", "a", "b", "t2", "d", "d"];
    let e = check_inner_folds(&leaking, &[0, 0, 1, 1, 0, 0], 2, &test).unwrap_err();
    assert!(e.to_string().contains("outer test item `t2`"), "{e}");
    // An item split across an inner split.
    let e = check_inner_folds(&items, &[0, 1, 1, 0, 1, 1], 2, &test).unwrap_err();
    assert!(e.to_string().contains("both sides"), "{e}");
    // `tune` itself refuses training rows that hold a test item.
    let (x, y) = informative_and_noise(3, 36, 1.0);
    let names: Vec<String> =
        (0..36).map(|r| if r == 5 { "t1".to_string() } else { format!("i{r}") }).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let p = TuneProblem {
        x: &x,
        layout: &layout(),
        y: &y,
        n_classes: 3,
        items: &names,
        outer_test_items: &test,
    };
    let e = tune(&p, &ClassifierSettings::default(), &TuneSettings::default(), 0).unwrap_err();
    assert!(e.to_string().contains("tuning leak"), "{e}");
}

#[test]
fn the_weighted_block_kernel_is_the_rbf_of_the_weighted_vectors() {
    let (x, _) = informative_and_noise(2, 12, 1.0);
    let x = MinMaxScaler::fit_transform(&x).unwrap().1;
    let ranges = [0..4, 4..44];
    let (train, val) = (x.select(&(0..8).collect::<Vec<_>>()), x.select(&[8, 9, 10, 11]));
    let (gamma, w) = (0.3, [1.5, 0.25]);
    let weights = BlockWeights {
        names: vec!["I".into(), "N".into()],
        lengths: vec![4, 40],
        weights: w.to_vec(),
    };
    let (wt, wv) = (weights.apply(&train), weights.apply(&val));
    let w2 = [w[0] * w[0], w[1] * w[1]];
    let rbf = FoldKernels::new(KernelKind::Rbf, &train, &val, &ranges);
    let lin = FoldKernels::new(KernelKind::Linear, &train, &val, &ranges);
    let concatenated = Candidate::Concatenated { gamma, w2: &w2 };
    let (kt, kv) = (rbf.train_kernel(&concatenated), rbf.val_kernel(&concatenated));
    let linear = Candidate::Concatenated { gamma: 0.0, w2: &w2 };
    let (lt, lv) = (lin.train_kernel(&linear), lin.val_kernel(&linear));
    // The averaged kernels: each block's width from its variance on the training rows.
    let averaged = Candidate::Averaged { width: 0.5, w: &w };
    let (at, av) = (rbf.train_kernel(&averaged), rbf.val_kernel(&averaged));
    let unit = |range: Range<usize>| {
        let n = train.rows() as f64;
        let var: f64 = range
            .map(|c| {
                let m = (0..8).map(|r| train.row(r)[c]).sum::<f64>() / n;
                (0..8).map(|r| (train.row(r)[c] - m).powi(2)).sum::<f64>() / n
            })
            .sum();
        0.5 / (2.0 * var)
    };
    let (g0, g1) = (unit(0..4), unit(4..44));
    let sq = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>();
    let avg = |a: &[f64], b: &[f64]| {
        let (d0, d1) = (sq(&a[0..4], &b[0..4]), sq(&a[4..44], &b[4..44]));
        (w[0] * (-g0 * d0).exp() + w[1] * (-g1 * d1).exp()) / (w[0] + w[1])
    };
    let d2 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
    for j in 0..8 {
        for i in 0..8 {
            let want = (-gamma * d2(wt.row(i), wt.row(j))).exp();
            assert!((kt.get(i, j) - want).abs() < 1e-12);
            assert!((lt.get(i, j) - dot(wt.row(i), wt.row(j))).abs() < 1e-12);
            assert!((at.get(i, j) - avg(train.row(i), train.row(j))).abs() < 1e-12);
        }
        for v in 0..4 {
            assert!((kv[v][j] - (-gamma * d2(wv.row(v), wt.row(j))).exp()).abs() < 1e-12);
            assert!((lv[v][j] - dot(wv.row(v), wt.row(j))).abs() < 1e-12);
            assert!((av[v][j] - avg(val.row(v), train.row(j))).abs() < 1e-12);
        }
    }
}

#[test]
fn bad_settings_are_refused() {
    assert!(TuneSettings::default().check().is_ok());
    assert!(TuneSettings { folds: 1, ..Default::default() }.check().is_err());
    assert!(TuneSettings { c_steps: vec![1, 2], ..Default::default() }.check().is_err());
    assert!(TuneSettings { weights: vec![0.5, 2.0], ..Default::default() }.check().is_err());
    assert!(TuneSettings { weights: vec![1.0, -1.0], ..Default::default() }.check().is_err());
}

/// `items` items of each of 3 classes, `per_item` frames each: LBP carries the class, SI and
/// TSD are noise.
pub(crate) fn synthetic_frames(items: usize, per_item: usize, seed: u64) -> Vec<FrameRecord> {
    let mut rng = SplitMix64::new(seed);
    let mut frames = Vec::new();
    for c in 0..3 {
        for i in 0..items {
            let offset = rng.next_f64();
            for _ in 0..per_item {
                let mut noise =
                    |n: usize| (0..n).map(|_| rng.next_f64() as f32).collect::<Vec<f32>>();
                let (si, tsd) = (noise(9), noise(100));
                let lbp = (0..174)
                    .map(|k| {
                        ((k % 3 == c) as u8 as f64 + 0.8 * rng.next_f64() + 0.2 * offset) as f32
                    })
                    .collect();
                frames.push(FrameRecord {
                    item: format!("c{c}-i{i}"),
                    category: format!("class{c}"),
                    sensor: "s".into(),
                    si,
                    lbp,
                    tsd,
                    bsp: Vec::new(),
                    finddd: Vec::new(),
                    pixel_mm: 1.0,
                });
            }
        }
    }
    frames
}

use crate::dataset::FrameRecord;
use crate::fusion::{BlockSet, CodebookSettings};
use crate::model::Model;

#[test]
fn a_tuned_averaged_model_round_trips_with_its_weights_in_the_classifier() {
    let frames = synthetic_frames(6, 3, 4);
    let tuned = ClassifierSettings { tune: Some(TuneSettings::default()), ..Default::default() };
    let blocks: BlockSet = "L,S,T".parse().unwrap();
    let codebook = CodebookSettings::default();
    let model = Model::train(&frames, Default::default(), &blocks, &codebook, &tuned, 2).unwrap();
    let choice = model.tuning.clone().expect("a tuned model carries its choice");
    assert_eq!(choice.weights.lengths, [174, 9, 100]);
    // The weights weigh the kernels, not the rows.
    assert!(model.encoder.block_weights.is_none());
    let want = Fusion::AverageKernels {
        width: choice.gamma.unwrap(),
        weights: Some(choice.weights.weights.clone()),
    };
    assert_eq!(model.settings.fusion, want);
    let crate::classifier::choice::TrainedClassifier::BlockSvm(svm) = &model.classifier else {
        panic!("an averaged-kernel SVM")
    };
    assert_eq!(svm.kernel().weights, choice.weights.weights);
    assert_eq!(svm.kernel().width, choice.gamma.unwrap());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.model");
    model.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    assert_eq!(back.tuning, model.tuning);
    assert_eq!(back.settings, model.settings);
    for f in &frames {
        assert_eq!(back.classify(f).unwrap(), model.classify(f).unwrap());
    }
}

#[test]
fn a_tuned_model_round_trips_and_applies_its_weights() {
    let frames = synthetic_frames(6, 3, 4);
    let tuned = ClassifierSettings { tune: Some(TuneSettings::default()), ..concatenated() };
    let blocks: BlockSet = "L,S,T".parse().unwrap();
    let codebook = CodebookSettings::default();
    let model = Model::train(&frames, Default::default(), &blocks, &codebook, &tuned, 2).unwrap();
    let choice = model.tuning.clone().expect("a tuned model carries its choice");
    assert_eq!(choice.weights.names, ["L", "S", "T"]);
    assert_eq!(choice.weights.lengths, [174, 9, 100]);
    assert_eq!(model.encoder.block_weights.as_ref(), Some(&choice.weights));
    assert_eq!((model.settings.c, model.settings.gamma), (choice.c, choice.gamma));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.model");
    model.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    assert_eq!(back.tuning, model.tuning);
    for f in &frames {
        assert_eq!(back.classify(f).unwrap(), model.classify(f).unwrap());
    }
    // The weights are applied at classify time: the encoder's rows are the weighted ones.
    let plain =
        Model::train(&frames, Default::default(), &blocks, &codebook, &concatenated(), 2).unwrap();
    assert!(plain.tuning.is_none() && plain.encoder.block_weights.is_none());
    let (a, b) = (
        model.encoder.encode(&[&frames[0]]).unwrap(),
        plain.encoder.encode(&[&frames[0]]).unwrap(),
    );
    let mut want = b.row(0).to_vec();
    choice.weights.apply_row(&mut want);
    assert_eq!(a.row(0), &want[..]);
    // An untuned model file has no tuning field and loads as before.
    plain.save(&path).unwrap();
    assert!(Model::load(&path).unwrap().tuning.is_none());
    // Forests are refused at once.
    let rf = ClassifierSettings { kind: ClassifierKind::Rf, ..tuned };
    let e = Model::train(&frames, Default::default(), &blocks, &codebook, &rf, 2).unwrap_err();
    assert!(e.to_string().contains("`tune`"), "{e}");
}

#[test]
fn eval_with_tune_reports_a_choice_per_split_on_item_folds() {
    let frames = synthetic_frames(6, 3, 8);
    let base = crate::eval::EvalSettings {
        blocks: "L,S,T".parse().unwrap(),
        folds: 3,
        repeats: 1,
        ..Default::default()
    };
    let plain = crate::eval::evaluate_frames(&frames, &base, false).unwrap();
    assert!(plain.tuned.is_empty() && !plain.to_text().contains("tuned"));
    assert!(plain.to_json().get("tuning").is_none());
    let mut s = base.clone();
    s.classifier.tune = Some(TuneSettings { sweeps: 1, ..Default::default() });
    let r = crate::eval::evaluate_frames(&frames, &s, false).unwrap();
    assert_eq!(r.tuned.len(), 3, "one choice per split");
    assert!(r.to_text().contains("block weights: L "), "{}", r.to_text());
    assert_eq!(r.to_json()["tuning"].as_array().unwrap().len(), 3);
    // 4 items per class train each outer split: 3 inner folds fit, 5 do not.
    s.classifier.tune = Some(TuneSettings { folds: 5, ..Default::default() });
    let e = crate::eval::evaluate_frames(&frames, &s, false).unwrap_err().to_string();
    assert!(e.contains("`tune_folds` 5"), "{e}");
}

#[test]
fn the_defaults_are_kept_unless_clearly_beaten() {
    let (x, y) = informative_and_noise(5, 120, 3.0);
    on_problem(&x, &y, |p| {
        let base = concatenated();
        // No gain is enough: the defaults, exactly.
        let strict = TuneSettings { min_gain_se: 1e9, ..TuneSettings::default() };
        let kept = tune(p, &base, &strict, 9).unwrap();
        assert!(kept.kept_defaults);
        assert_eq!((kept.c, kept.gamma), (10.0, Some(10.0 / 44.0)));
        assert_eq!(kept.weights.weights, [1.0, 1.0]);
        assert_eq!(kept.inner_accuracy, kept.default_accuracy);
        // Any gain is enough: the search's best point, which beats the defaults here by far
        // more than one standard error (the noise block dominates the concatenation).
        let eager = TuneSettings { min_gain_se: 0.0, ..TuneSettings::default() };
        let best = tune(p, &base, &eager, 9).unwrap();
        let one_se = tune(p, &base, &TuneSettings::default(), 9).unwrap();
        assert!(!best.kept_defaults && !one_se.kept_defaults);
        let se = (best.default_accuracy * (1.0 - best.default_accuracy) / 120.0).sqrt();
        assert!(best.inner_accuracy - best.default_accuracy >= se, "{best:?}");
        assert_eq!((one_se.c, one_se.gamma, &one_se.weights), (best.c, best.gamma, &best.weights));
        assert!(TuneSettings { min_gain_se: -1.0, ..TuneSettings::default() }.check().is_err());
    })
}
