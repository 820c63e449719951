//! `clothsort experiments` on a tiny two-sensor synthetic dataset: the tables are filled, every
//! row shares the folds, a row equals `eval` of the same settings, and reruns use the cache.

use clothsort::classifier::choice::{ClassifierKind, ClassifierSettings};
use clothsort::dataset::load_frames;
use clothsort::eval::{evaluate_frames, EvalSettings};
use clothsort::experiments::plan::PlanAtoms;
use clothsort::experiments::{check_same_folds, run_experiments, ExperimentSettings};
use clothsort::features::Backend;
use clothsort::fusion::{BlockSet, CodebookSettings};
use clothsort::io::Manifest;
use clothsort::params::CheckedParams;
use clothsort::synth::{synthesize, Sensor, SynthParams};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");

/// 3 categories x 5 items x 2 configurations, each rendered by both sensors, at 320x240.
fn two_sensor_dataset(dir: &Path) -> PathBuf {
    let p = SynthParams {
        items_per_class: 5,
        sensors: vec![Sensor::Stereo, Sensor::Xtion],
        seed: 5,
        ..crate::common::tiny_synth_params()
    };
    synthesize(&p.check().unwrap(), &dir.join("data"), false).unwrap().manifest
}

fn settings(out: &Path, repeats: usize) -> ExperimentSettings {
    ExperimentSettings {
        out: out.to_path_buf(),
        folds: 5,
        repeats,
        seed: 3,
        classifier: ClassifierSettings { trees: 20, ..ClassifierSettings::default() },
        codebook: CodebookSettings { sample: 3000, ..CodebookSettings::default() },
        jobs: 2,
        max_pixels: 1 << 24,
        show_progress: false,
        atoms: PlanAtoms { bsp: 8, finddd: 8, curve: vec![6, 8] },
    }
}

#[test]
fn experiments_fill_every_table_on_shared_folds_and_reuse_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = two_sensor_dataset(dir.path());
    let out = dir.path().join("exp");
    let params = CheckedParams::default();
    let first = run_experiments(&manifest, &params, &Backend::cpu(), &settings(&out, 1)).unwrap();

    // Tables I (6 lines and the paper's fusion of L-S-T and L-S-T-B), II (7), III (7 x 2
    // sensors), the curve (2 sizes x 3 series).
    let plan = &first.plan;
    assert_eq!((plan.primary.as_str(), plan.sensors.len()), ("stereo", 2));
    assert_eq!((plan.table1.len(), plan.table2.len(), plan.table3.len()), (8, 7, 7));
    assert_eq!(plan.curve.len(), 6);
    assert!(first.results.iter().all(|r| r.computed_repeats == 1));
    check_same_folds(&first.results).unwrap();
    let fingerprints: Vec<&Vec<u32>> = first.results.iter().map(|r| &r.folds).collect();
    assert!(fingerprints.windows(2).all(|w| w[0] == w[1]), "one set of folds for every row");

    for file in ["report.md", "report.json", "codebook_curve.png"] {
        assert!(out.join(file).is_file(), "{file}");
    }
    let json: Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    for line in json["table1"].as_array().unwrap() {
        assert!(out.join(line["confusion_png"].as_str().unwrap()).is_file());
        assert_eq!(line["per_class"].as_object().unwrap().len(), 3);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for heading in
        ["Table I.", "Table II.", "Table III.", "Codebook size", "83.2", "| Improvement |"]
    {
        assert!(md.contains(heading), "report.md lacks {heading}");
    }

    // A row is exactly `eval` with the same settings on that sensor's frames.
    let m = Manifest::read(&manifest).unwrap();
    let cache = out.join("features");
    let all =
        load_frames(&m, manifest.parent().unwrap(), &cache, &params, &Backend::cpu(), 2, 1 << 24)
            .unwrap();
    let xtion: Vec<_> = all.into_iter().filter(|f| f.sensor == "xtion").collect();
    let s = settings(&out, 1);
    let eval = EvalSettings {
        blocks: "B,L,S,T".parse::<BlockSet>().unwrap(),
        classifier: ClassifierSettings { kind: ClassifierKind::SvmRbf, ..s.classifier.clone() },
        codebook: CodebookSettings { atoms: 8, finddd_atoms: 8, ..s.codebook.clone() },
        folds: 5,
        repeats: 1,
        seed: 3,
    };
    let direct = evaluate_frames(&xtion, &eval, false).unwrap();
    let row = first.result("L-S-T-B_svm-rbf_b8llc", "xtion").unwrap();
    assert_eq!(row.report.confusion, direct.confusion);

    // A rerun computes nothing; one more repeat computes only that repeat.
    let again = run_experiments(&manifest, &params, &Backend::cpu(), &settings(&out, 1)).unwrap();
    assert!(again.results.iter().all(|r| r.computed_repeats == 0));
    assert_eq!(again.result(&row.id, "xtion").unwrap().report.confusion, row.report.confusion);
    let more = run_experiments(&manifest, &params, &Backend::cpu(), &settings(&out, 2)).unwrap();
    assert!(more.results.iter().all(|r| r.computed_repeats == 1 && r.folds.len() == 2));
    check_same_folds(&more.results).unwrap();
    assert_ne!(more.results[0].folds[0], more.results[0].folds[1], "repeats draw new folds");

    // Rows on different folds are refused.
    let mut mixed = more.results;
    mixed[1].folds.reverse();
    let err = check_same_folds(&mixed).unwrap_err().to_string();
    assert!(err.contains("other folds"), "{err}");

    // The command line: bad sizes are one-line errors; a cached run prints where the report is.
    let run = |extra: &[&str]| {
        let mut args = vec!["experiments", "--manifest", manifest.to_str().unwrap()];
        args.extend(["--out", out.to_str().unwrap(), "--repeats", "1", "--backend", "cpu"]);
        args.extend(["--codebook-size", "8", "--finddd-codebook-size", "8"]);
        args.extend(["--codebook-sample", "3000", "--trees", "20", "--seed", "3"]);
        args.extend(extra);
        Command::new(BIN).args(&args).output().unwrap()
    };
    let bad = run(&["--curve-atoms", "1,8"]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.trim().lines().count() == 1, "{stderr}");
    assert!(stderr.contains("codebook size 1"), "{stderr}");
    let cached = run(&["--curve-atoms", "6,8"]);
    let stderr = String::from_utf8_lossy(&cached.stderr);
    assert!(cached.status.success(), "{stderr}");
    assert!(stderr.contains("0 repeats computed"), "{stderr}");
}
