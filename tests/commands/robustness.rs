//! `clothsort robustness` on a tiny two-condition dataset (`synth --sensor both`): the
//! matrices have the right shape and names, a diagonal cell equals `eval` on that
//! condition's frames and an off-diagonal cell equals a split-by-split recomputation with the
//! library's encoder and classifier on the same folds, the report and PNGs are written, and a
//! rerun (fewer block sets, conditions reordered) reads everything from the cache.

use clothsort::classifier::choice::ClassifierSettings;
use clothsort::classifier::Classifier;
use clothsort::dataset::{load_frames, FrameRecord};
use clothsort::eval::{evaluate_frames, label_indices, split_seed, EvalSettings, SharedFolds};
use clothsort::features::Backend;
use clothsort::fusion::{BlockSet, CodebookSettings, FeatureEncoder};
use clothsort::io::Manifest;
use clothsort::params::CheckedParams;
use clothsort::robustness::condition_split;
use clothsort::synth::{synthesize, Sensor, SynthParams};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");
const FOLDS: usize = 3;
const REPEATS: usize = 2;
const SEED: u64 = 1;

/// 3 categories x 3 items x 2 configurations, each rendered by both sensors, at 320x240.
fn dataset(dir: &Path) -> PathBuf {
    let p = SynthParams {
        sensors: vec![Sensor::Stereo, Sensor::Xtion],
        seed: 4,
        ..crate::common::tiny_synth_params()
    };
    synthesize(&p.check().unwrap(), &dir.join("data"), false).unwrap().manifest
}

fn robustness(manifest: &Path, out: &Path, extra: &[&str]) -> Output {
    let (folds, repeats, seed) = (FOLDS.to_string(), REPEATS.to_string(), SEED.to_string());
    let mut args = vec!["robustness", "--manifest", manifest.to_str().unwrap()];
    args.extend(["--out", out.to_str().unwrap(), "--folds", &folds, "--repeats", &repeats]);
    args.extend(["--seed", &seed, "--codebook-size", "8", "--codebook-sample", "2000"]);
    args.extend(["--backend", "cpu", "--jobs", "2"]);
    args.extend(extra);
    Command::new(BIN).args(&args).output().unwrap()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn codebook() -> CodebookSettings {
    CodebookSettings { atoms: 8, sample: 2000, ..CodebookSettings::default() }
}

/// The cell (train, test) of `blocks` in report.json.
fn cell<'a>(json: &'a Value, blocks: &str, train: &str, test: &str) -> &'a Value {
    let m = json["matrices"].as_array().unwrap().iter().find(|m| m["blocks"] == blocks).unwrap();
    let cells = m["cells"].as_array().unwrap().iter().flat_map(|r| r.as_array().unwrap());
    cells.into_iter().find(|c| c["train"] == train && c["test"] == test).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn assert_close(a: &[f64], b: &[f64], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: {a:?} vs {b:?}");
    assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12), "{what}: {a:?} vs {b:?}");
}

/// Split accuracies of training on condition `train` and testing on `test`, recomputed split
/// by split with `FeatureEncoder` and `ClassifierSettings::fit` on the shared folds.
fn recompute(all: &[FrameRecord], blocks: &BlockSet, train: &str, test: &str) -> Vec<f64> {
    recompute_adapted(all, blocks, train, test, false)
}

/// [`recompute`]; with `adapt`, the encoder is first adapted (`FeatureEncoder::adapt_to`) to
/// the test condition's frames of the training items.
fn recompute_adapted(
    all: &[FrameRecord],
    blocks: &BlockSet,
    train: &str,
    test: &str,
    adapt: bool,
) -> Vec<f64> {
    let folds = SharedFolds::new(all, FOLDS, REPEATS, SEED).unwrap();
    let (labels, y) = label_indices(all.iter().map(|f| f.category.as_str()));
    let mut accuracies = Vec::new();
    for r in 0..REPEATS {
        let fold_of = folds.of_frames(all, r);
        for k in 0..FOLDS {
            let seed = split_seed(SEED, r, Some(k));
            let on = |cond: &str, in_fold: bool| -> Vec<usize> {
                (0..all.len())
                    .filter(|&i| all[i].sensor == cond && (fold_of[i] == k) == in_fold)
                    .collect()
            };
            let (tr, te) = (on(train, false), on(test, true));
            let frames = |idx: &[usize]| idx.iter().map(|&i| &all[i]).collect::<Vec<_>>();
            let (mut encoder, x_train) =
                FeatureEncoder::fit(&frames(&tr), blocks, &codebook(), seed).unwrap();
            if adapt {
                encoder.adapt_to(&frames(&on(test, false))).unwrap();
            }
            let y_train: Vec<usize> = tr.iter().map(|&i| y[i]).collect();
            let classifier = ClassifierSettings { seed, ..ClassifierSettings::default() };
            let lengths: Vec<usize> =
                encoder.layout(frames(&tr)[0]).iter().map(|(_, l)| *l).collect();
            let model = classifier.fit(&x_train, &lengths, &y_train, labels.len()).unwrap();
            let x_test = encoder.encode(&frames(&te)).unwrap();
            let correct = (0..te.len()).filter(|&j| model.predict(x_test.row(j)) == y[te[j]]);
            accuracies.push(correct.count() as f64 / te.len() as f64);
        }
    }
    accuracies
}

#[test]
fn robustness_matrices_match_eval_on_shared_folds_and_reuse_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = dataset(dir.path());
    let out = dir.path().join("rob");
    let run = robustness(&manifest, &out, &[]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let json = read_json(&out.join("report.json"));

    // Shape and names: six block sets in the default order, 2 x 2 cells, rows = train.
    assert_eq!(json["conditions"], serde_json::json!(["stereo", "xtion"]));
    let names: Vec<&str> = json["matrices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["blocks"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["L-S-T-B", "L-S-T", "B", "L", "S", "T"]);
    for m in json["matrices"].as_array().unwrap() {
        let rows = m["cells"].as_array().unwrap();
        assert_eq!(rows.len(), 2);
        for (i, row) in rows.iter().enumerate() {
            let row = row.as_array().unwrap();
            assert_eq!(row.len(), 2);
            for (j, c) in row.iter().enumerate() {
                assert_eq!(
                    (&c["train"], &c["test"]),
                    (&json["conditions"][i], &json["conditions"][j])
                );
                // 3 folds per repeat; each split tests the 3 items x 2 configurations of a fold.
                assert_eq!(c["split_accuracies"].as_array().unwrap().len(), FOLDS * REPEATS);
                let tested: u64 = c["confusion"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .flat_map(|r| r.as_array().unwrap())
                    .map(|v| v.as_u64().unwrap())
                    .sum();
                assert_eq!(
                    tested,
                    18 * REPEATS as u64,
                    "every frame of the test condition once a repeat"
                );
            }
        }
    }
    assert_eq!(json["run"]["computed_tasks"], REPEATS * FOLDS * 2);

    // The diagonal is `eval` on that condition's frames: the folds are the same because they
    // are dealt by item, and the items are the same under every condition.
    let m = Manifest::read(&manifest).unwrap();
    let data = manifest.parent().unwrap();
    let features = out.join("features");
    let all =
        load_frames(&m, data, &features, &CheckedParams::default(), &Backend::cpu(), 2, 1 << 26)
            .unwrap();
    let xtion: Vec<FrameRecord> = all.iter().filter(|f| f.sensor == "xtion").cloned().collect();
    let settings = EvalSettings {
        codebook: codebook(),
        folds: FOLDS,
        repeats: REPEATS,
        seed: SEED,
        ..EvalSettings::default()
    };
    let direct = evaluate_frames(&xtion, &settings, false).unwrap();
    let diagonal = cell(&json, "L-S-T-B", "xtion", "xtion");
    assert_close(&floats(&diagonal["split_accuracies"]), &direct.split_accuracies, "xtion->xtion");
    let (mean, _) = direct.accuracy();
    assert!((diagonal["accuracy_mean"].as_f64().unwrap() - 100.0 * mean).abs() < 1e-9);

    // An off-diagonal cell, recomputed split by split; its test frames never share an item
    // with its training frames.
    let all_blocks = BlockSet::all();
    let cross = recompute(&all, &all_blocks, "stereo", "xtion");
    let off = cell(&json, "L-S-T-B", "stereo", "xtion");
    assert_close(&floats(&off["split_accuracies"]), &cross, "stereo->xtion");
    let lbp = recompute(&all, &"L".parse().unwrap(), "xtion", "stereo");
    assert_close(&floats(&cell(&json, "L", "xtion", "stereo")["split_accuracies"]), &lbp, "L");
    let folds = SharedFolds::new(&all, FOLDS, REPEATS, SEED).unwrap();
    let items: Vec<String> = all.iter().map(|f| f.item.clone()).collect();
    let sensors: Vec<String> = all.iter().map(|f| f.sensor.clone()).collect();
    let names = ["stereo".to_string(), "xtion".to_string()];
    for r in 0..REPEATS {
        let s = condition_split(&items, &sensors, &folds.of_frames(&all, r), 0, &names);
        for train in s.train.iter().flatten() {
            assert!(s.test.iter().flatten().all(|t| items[*t] != items[*train]));
        }
    }

    // report.md: a table per block set, the summary, a check line per cell.
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## L-S-T-B (",
        "## T (100 dims)",
        "| train \\ test | stereo | xtion |",
        "| Blocks | Train condition | Same-condition (%) | Mean cross-condition (%) | Drop",
        "Mean drop from same-condition to cross-condition",
        "- stereo -> stereo: L-S-T-B",
        "- xtion -> stereo: L-S-T-B",
        "Holds in ",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
    }
    let check = json["check"]["cells"].as_array().unwrap();
    assert_eq!(check.len(), 4);
    for c in check {
        let fused =
            cell(&json, "L-S-T-B", c["train"].as_str().unwrap(), c["test"].as_str().unwrap());
        let beaten = c["rivals"]
            .as_object()
            .unwrap()
            .values()
            .any(|v| v.as_f64().unwrap() > fused["accuracy_mean"].as_f64().unwrap());
        assert_eq!(c["holds"], !beaten);
    }

    // The heat map: decodes, sized from its text, each cell coloured by its accuracy.
    let png = image::open(out.join("robustness_L-S-T-B.png")).unwrap().to_rgb8();
    // Title "L-S-T-B + svm-rbf: accuracy (%)": 31 glyphs of 6 px at scale 2, less the last
    // gap, plus 16 px margins. Row names: "stereo" 70 px, so cells start at x = 86; column
    // names read upwards (70 px over a 6 px gap): cells start at y = 6 + 2 * 22 + 76 + 4.
    let wide = json["matrices"][0]["cells"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap())
        .any(|c| c["accuracy_mean"].as_f64().unwrap() >= 99.95);
    let side = if wide { 68 } else { 56 };
    assert_eq!(png.width(), (30 * 6 + 5) * 2 + 16);
    assert_eq!(png.height() as usize, 130 + 2 * side + 16 + 16);
    for (i, train) in ["stereo", "xtion"].iter().enumerate() {
        for (j, test) in ["stereo", "xtion"].iter().enumerate() {
            let t = cell(&json, "L-S-T-B", train, test)["accuracy_mean"].as_f64().unwrap() / 100.0;
            let want = [255.0 - 247.0 * t, 255.0 - 207.0 * t, 255.0 - 115.0 * t];
            let px = png.get_pixel((86 + j * side + 2) as u32, (130 + i * side + 2) as u32);
            for (got, want) in px.0.iter().zip(want) {
                assert!((*got as f64 - want).abs() <= 1.0, "cell {train}->{test}: {px:?}");
            }
        }
    }
    for blocks in ["L-S-T", "B", "L", "S", "T"] {
        assert!(image::open(out.join(format!("robustness_{blocks}.png"))).is_ok(), "{blocks}");
    }

    // A rerun with fewer block sets and the conditions swapped computes nothing.
    let again = robustness(
        &manifest,
        &out,
        &["--blocks-list", "B,L-S-T-B", "--conditions", "xtion,stereo"],
    );
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    let second = read_json(&out.join("report.json"));
    assert_eq!(second["run"]["computed_tasks"], 0);
    assert_eq!(second["conditions"], serde_json::json!(["xtion", "stereo"]));
    assert_eq!(second["matrices"][0]["blocks"], "B");
    for (train, test) in [("stereo", "xtion"), ("xtion", "xtion")] {
        assert_eq!(
            cell(&second, "L-S-T-B", train, test)["split_accuracies"],
            cell(&json, "L-S-T-B", train, test)["split_accuracies"]
        );
    }

    // One condition is no matrix; an unknown one is named.
    let one = robustness(&manifest, &out, &["--conditions", "xtion"]);
    assert_eq!(one.status.code(), Some(2));
    let unknown = robustness(&manifest, &out, &["--conditions", "xtion,kinect"]);
    assert_eq!(unknown.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("`kinect` is not in the manifest"));
}

#[test]
fn adapted_cells_are_the_encoders_adaptation_and_the_diagonal_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = dataset(dir.path());
    let (plain, adapted) = (dir.path().join("plain"), dir.path().join("adapted"));
    let sets = ["--blocks-list", "L-S-T-B,L"];
    for (out, extra) in [(&plain, &sets[..]), (&adapted, &[&sets[..], &["--adapt"]].concat()[..])] {
        let run = robustness(&manifest, out, extra);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    }
    let (p, a) = (read_json(&plain.join("report.json")), read_json(&adapted.join("report.json")));
    assert_eq!((&p["protocol"]["adapt"], &a["protocol"]["adapt"]), (&false.into(), &true.into()));
    let md = std::fs::read_to_string(adapted.join("report.md")).unwrap();
    assert!(md.contains("Sensor adaptation on"), "{md}");
    // A model meeting its own condition is not adapted.
    for c in ["stereo", "xtion"] {
        for blocks in ["L-S-T-B", "L"] {
            let acc = |j: &Value| cell(j, blocks, c, c)["split_accuracies"].clone();
            assert_eq!(acc(&p), acc(&a), "{blocks} {c} -> {c}");
        }
    }
    // Across conditions: the library encoder adapted to the test condition's frames of the
    // training items, split by split.
    let m = Manifest::read(&manifest).unwrap();
    let all = load_frames(
        &m,
        manifest.parent().unwrap(),
        &adapted.join("features"),
        &CheckedParams::default(),
        &Backend::cpu(),
        2,
        1 << 26,
    )
    .unwrap();
    for (blocks, train, test) in [("L-S-T-B", "stereo", "xtion"), ("L", "xtion", "stereo")] {
        let want = recompute_adapted(&all, &blocks.parse().unwrap(), train, test, true);
        let got = floats(&cell(&a, blocks, train, test)["split_accuracies"]);
        assert_close(&got, &want, &format!("adapted {blocks} {train} -> {test}"));
    }
}
