//! From features to categories: the evaluation protocol, models on disk and `classify`.

use crate::common;

use clothsort::classifier::choice::ClassifierSettings;
use clothsort::dataset::{read_feature_table, FrameRecord};
use clothsort::eval::{evaluate_frames, evaluate_table, EvalSettings};
use clothsort::features::Backend;
use clothsort::fusion::{BlockSet, CodebookSettings};
use clothsort::io::Manifest;
use clothsort::model::Model;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");

fn tabular(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tabular").join(name)
}

/// A tiny synthetic dataset: 3 categories x 3 items x 2 configurations at 320x240.
fn tiny_dataset(dir: &Path) -> (PathBuf, Vec<FrameRecord>) {
    common::synth_frames(dir, &common::tiny_synth_params())
}

fn small_codebook() -> CodebookSettings {
    CodebookSettings { atoms: 8, sample: 4000, ..CodebookSettings::default() }
}

#[test]
fn table_folds_are_honoured_and_match_libsvm() {
    let t = read_feature_table(&tabular("wine.csv")).unwrap();
    assert_eq!(t.folds.as_ref().map(|f| f.len()), Some(178));
    let settings = EvalSettings {
        classifier: ClassifierSettings { gamma: Some(1.0 / 13.0), ..ClassifierSettings::default() },
        ..EvalSettings::default()
    };
    let r = evaluate_table(&t, &settings, false).unwrap();
    // LIBSVM on the same folds (tests/data/tabular/README.md): 0.9830.
    let (mean, _) = r.accuracy();
    assert!((mean - 0.9830).abs() < 0.005, "{mean}");
    assert_eq!(r.split_accuracies.len(), 5, "the table's own 5 folds, one repeat");
    assert_eq!(r.confusion.iter().flatten().sum::<u64>(), 178);
}

#[test]
fn eval_json_has_the_documented_keys_and_a_plot() {
    let dir = tempfile::tempdir().unwrap();
    let plot = dir.path().join("c.png");
    let o = Command::new(BIN)
        .args(["eval", "--features"])
        .arg(tabular("wine.csv"))
        .args(["--gamma", "0.0769", "--json", "--plot"])
        .arg(&plot)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["accuracy_mean", "accuracy_std", "per_class", "labels", "confusion"] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["labels"].as_array().unwrap().len(), 3);
    // A feature table runs no per-frame stage.
    assert!(v["backend"].is_null() && v["adapter"].is_null(), "{v}");
    assert_eq!(&std::fs::read(&plot).unwrap()[1..4], b"PNG");
    let bad = Command::new(BIN)
        .args(["eval", "--features"])
        .arg(tabular("wine.csv"))
        .args(["--classifier", "knn"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn item_level_cross_validation_never_leaks_and_counts_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (_, frames) = tiny_dataset(dir.path());
    assert_eq!(frames.len(), 18);
    let settings = EvalSettings {
        codebook: small_codebook(),
        folds: 3,
        repeats: 2,
        ..EvalSettings::default()
    };
    let r = evaluate_frames(&frames, &settings, false).unwrap();
    assert_eq!(r.labels, vec!["jeans", "shirt", "towel"]);
    assert_eq!(r.dims, 8 + 232 + 9 + 100);
    assert_eq!(
        r.confusion.iter().flatten().sum::<u64>(),
        2 * 18,
        "each frame tested once a repeat"
    );
    assert_eq!(r.split_accuracies.len(), 6);
    // Global blocks only: no codebook, 341 dims (LBP 232, SI 9, TSD 100).
    let global = EvalSettings { blocks: "L,S,T".parse::<BlockSet>().unwrap(), ..settings.clone() };
    assert_eq!(evaluate_frames(&frames, &global, false).unwrap().dims, 341);
    // More folds than items per class cannot split by item.
    let too_many = EvalSettings { folds: 4, ..settings };
    assert!(evaluate_frames(&frames, &too_many, false).is_err());
}

#[test]
fn models_round_trip_and_damaged_ones_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (manifest, frames) = tiny_dataset(dir.path());
    let model = Model::train(
        &frames,
        Default::default(),
        &BlockSet::all(),
        &small_codebook(),
        &ClassifierSettings::default(),
        0,
    )
    .unwrap();
    let path = dir.path().join("m.model");
    model.save(&path).unwrap();
    let loaded = Model::load(&path).unwrap();
    for f in &frames {
        assert_eq!(model.classify(f).unwrap(), loaded.classify(f).unwrap());
    }
    // Only a model with the F block has the pipeline compute FINDDD descriptors (the CLI
    // answers below are this model's without them).
    assert!(!loaded.frame_params().unwrap().computes_finddd());
    let with_f: BlockSet = "L,F".parse().unwrap();
    let codebook = CodebookSettings { finddd_atoms: 8, finddd_sample: 400, ..small_codebook() };
    let settings = ClassifierSettings::default();
    let f_model = Model::train(&frames, Default::default(), &with_f, &codebook, &settings, 0);
    assert!(f_model.unwrap().frame_params().unwrap().computes_finddd());
    let bytes = std::fs::read(&path).unwrap();
    let header_end = bytes.iter().enumerate().filter(|(_, &b)| b == b'\n').nth(1).unwrap().0;
    let damaged = dir.path().join("damaged.model");
    let mut flipped = bytes.clone();
    flipped[header_end + 100] ^= 0x10;
    std::fs::write(&damaged, &flipped).unwrap();
    assert!(Model::load(&damaged).unwrap_err().to_string().contains("checksum"));
    std::fs::write(&damaged, &bytes[..bytes.len() - 10]).unwrap();
    assert!(Model::load(&damaged).unwrap_err().to_string().contains("truncated"));
    let text =
        String::from_utf8_lossy(&bytes[..header_end]).replace("\"version\":1", "\"version\":99");
    let mut other = text.into_bytes();
    other.extend_from_slice(&bytes[header_end..]);
    std::fs::write(&damaged, &other).unwrap();
    let e = Model::load(&damaged).unwrap_err().to_string();
    assert!(e.contains("version 99"), "{e}");

    // The CLI: one JSON line per frame, and a clear one-line error for the damaged model.
    let m = Manifest::read(&manifest).unwrap();
    let o = Command::new(BIN)
        .args(["classify", "--model"])
        .arg(&path)
        .arg(&m.frames[0].depth)
        .arg(&m.frames[7].depth)
        .args(["--mask"])
        .arg(m.frames[0].mask.as_ref().unwrap())
        .args(["--mask"])
        .arg(m.frames[7].mask.as_ref().unwrap())
        .args(["--depth-scale", "0.1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    for (v, k) in lines.iter().zip([0, 7]) {
        let expected = model.classify(&frames[k]).unwrap().0;
        assert_eq!(v["category"], expected.as_str());
        assert_eq!(v["scores"].as_object().unwrap().len(), 3);
        assert!(v["timings_ms"]["total"].as_f64().unwrap() > 0.0);
        // auto: the GPU only when it is a hardware one, and then the adapter is named.
        assert_eq!(v["backend"] == "gpu", v["adapter"].is_string(), "{v}");
    }
    let o = Command::new(BIN)
        .args(["classify", "--model"])
        .arg(&damaged)
        .arg(&m.frames[0].depth)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(String::from_utf8_lossy(&o.stderr).lines().count(), 1);
}

#[test]
fn gpu_recogniser_classifies_like_the_cpu() {
    use clothsort::classifier::choice::ClassifierKind;
    use clothsort::fusion::BspEncoding;
    use clothsort::recogniser::Recogniser;
    let Some(gpu) = common::gpu_or_skip() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (_, frames) = tiny_dataset(dir.path());
    let refs: Vec<&FrameRecord> = frames.iter().collect();
    use clothsort::classifier::choice::Fusion;
    // The averaged kernels (one device pass per block), the paper's concatenation (one pass),
    // the linear SVM and a forest (scores on the CPU).
    let settings = [
        (ClassifierKind::SvmRbf, Fusion::average(), BspEncoding::Llc),
        (ClassifierKind::SvmRbf, Fusion::Concatenate, BspEncoding::Llc),
        (ClassifierKind::SvmLinear, Fusion::average(), BspEncoding::Bof),
        (ClassifierKind::Rf, Fusion::average(), BspEncoding::Llc),
    ];
    for (kind, fusion, encoding) in settings {
        let classifier =
            ClassifierSettings { kind, fusion: fusion.clone(), trees: 50, ..Default::default() };
        let codebook = CodebookSettings { encoding, ..small_codebook() };
        let model =
            Model::train(&frames, Default::default(), &BlockSet::all(), &codebook, &classifier, 0)
                .unwrap();
        let on_cpu = Recogniser::new(model.clone(), Backend::cpu()).unwrap();
        let on_gpu = Recogniser::new(model, gpu.clone()).unwrap();
        let (mut same, mut equal_scores) = (0, 0);
        for f in &refs {
            let (c, cs) = on_cpu.classify(f).unwrap();
            let (g, gs) = on_gpu.classify(f).unwrap();
            same += (c == g) as usize;
            let worst = cs.iter().zip(&gs).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            equal_scores += (worst <= 1e-6) as usize;
        }
        println!("{kind:?} {fusion:?} {encoding:?}: {same}/{} frames the same", refs.len());
        // Scores are votes (OvO SVM) or tree fractions: equal unless a decision value sits
        // within f32 rounding of zero, which one frame in the set may do, not more.
        assert!(equal_scores + 1 >= refs.len(), "{kind:?} {fusion:?}: {equal_scores} equal");
        assert_eq!(same, refs.len(), "{kind:?} {fusion:?} {encoding:?}");
    }
}
