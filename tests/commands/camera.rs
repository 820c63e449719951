//! Cameras a user cannot get wrong: `--camera` / `--fov-deg`, manifest `fx,fy,cx,cy`, the
//! intrinsics recorded in every frame's JSON, the once-per-run note when a lens was assumed,
//! and `classify`'s note when a frame's pixel footprint is far from the model's.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");
const DEFAULT_NOTE: &str = "note: no camera stated for ";

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).env("RUST_BACKTRACE", "1").output().expect("the binary runs")
}

fn ok(args: &[&str]) -> Output {
    let o = run(args);
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    o
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

/// The stderr lines starting with `prefix`.
fn lines_with(o: &Output, prefix: &str) -> Vec<String> {
    stderr(o).lines().filter(|l| l.starts_with(prefix)).map(str::to_string).collect()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `clothsort synth` of 2 categories x 2 items x 1 configuration at `w x h` (a 58 degree
/// camera, like the default): the manifest.
fn synth(dir: &Path, w: usize, h: usize) -> PathBuf {
    let out = dir.join(format!("data{w}"));
    let (w, h) = (w.to_string(), h.to_string());
    ok(&[
        "synth",
        "--out",
        s(&out),
        "--items-per-class",
        "2",
        "--configs-per-item",
        "1",
        "--width",
        &w,
        "--height",
        &h,
        "--categories",
        "shirt,towel",
        "--seed",
        "1",
    ]);
    let manifest = out.join("manifest.csv");
    strip_camera_columns(&manifest);
    manifest
}

/// The generator states its camera (`fx,fy,cx,cy`); these tests are about frames whose camera
/// nobody stated, so the columns go (paths hold no commas).
fn strip_camera_columns(manifest: &Path) {
    let text = std::fs::read_to_string(manifest).unwrap();
    assert!(text.starts_with("depth,mask,item,category,sensor,depth_scale_mm,fx,fy,cx,cy\n"));
    let kept: Vec<String> =
        text.lines().map(|l| l.split(',').take(6).collect::<Vec<_>>().join(",")).collect();
    std::fs::write(manifest, kept.join("\n") + "\n").unwrap();
}

/// Every frame JSON of an `extract --out` folder, in key order.
fn frame_jsons(out: &Path) -> Vec<Value> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(out.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap())
        .collect()
}

fn camera_of(v: &Value) -> [f64; 4] {
    ["fx", "fy", "cx", "cy"].map(|k| v["camera"][k].as_f64().unwrap())
}

fn extract(manifest: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["extract", "--manifest", s(manifest), "--out", s(out), "--jobs", "2"];
    args.extend_from_slice(&["--backend", "cpu"]);
    args.extend_from_slice(extra);
    ok(&args)
}

fn computed(o: &Output) -> usize {
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let line = text.lines().find(|l| l.trim_start().starts_with("computed")).unwrap().to_string();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// 80 / tan(29 deg): the 58 degree default lens on a 160 px wide frame.
const FX_58_AT_160: f64 = 144.323_820_421_713_9;

#[test]
fn extract_notes_an_assumed_lens_once_and_records_every_camera() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = synth(dir.path(), 160, 120);
    let out = dir.path().join("features");

    // Nothing stated: one note for the four frames (two workers), each JSON saying so.
    let o = extract(&manifest, &out, &[]);
    let notes = lines_with(&o, DEFAULT_NOTE);
    assert_eq!(notes.len(), 1, "{}", stderr(&o));
    assert_eq!(
        notes[0],
        "note: no camera stated for 4 of 4 frames; assumed a 58 degree horizontal field of view \
         (fx = fy = 144.3 px at 160x120); state it with --camera, --fov-deg, manifest columns \
         fx,fy,cx,cy or [camera] in --params"
    );
    for v in frame_jsons(&out) {
        assert_eq!(v["camera_source"], "default");
        let [fx, fy, cx, cy] = camera_of(&v);
        assert!((fx - FX_58_AT_160).abs() < 1e-9 && fx == fy, "{fx}");
        assert_eq!((cx, cy), (79.5, 59.5));
    }
    // A rerun reuses the frames, and still notes their assumed lens once.
    let o = extract(&manifest, &out, &[]);
    assert_eq!(computed(&o), 0);
    assert_eq!(lines_with(&o, DEFAULT_NOTE).len(), 1);

    // Another camera: every frame is recomputed with it, never reused; no note.
    let o = extract(&manifest, &out, &["--camera", "150,151,80,60"]);
    assert_eq!(computed(&o), 4);
    assert!(lines_with(&o, DEFAULT_NOTE).is_empty(), "{}", stderr(&o));
    let before: Vec<f64> =
        frame_jsons(&out).iter().map(|v| v["pixel_mm"].as_f64().unwrap()).collect();
    for v in frame_jsons(&out) {
        assert_eq!(v["camera_source"], "flag");
        assert_eq!(camera_of(&v), [150.0, 151.0, 80.0, 60.0]);
    }
    // --fov-deg 29 doubles fx to about 2 x 144.3 (tan 14.5 deg = 0.2586, tan 29 deg = 0.5543:
    // fx = 80 / 0.2586 = 309.3), so the footprint shrinks by 150 / 309.3.
    let o = extract(&manifest, &out, &["--fov-deg", "29"]);
    assert_eq!(computed(&o), 4);
    for (v, was) in frame_jsons(&out).iter().zip(&before) {
        let fx = camera_of(v)[0];
        assert!((fx - 80.0 / 14.5f64.to_radians().tan()).abs() < 1e-9, "{fx}");
        let ratio = v["pixel_mm"].as_f64().unwrap() / was;
        assert!((ratio - 150.0 / fx).abs() < 1e-9, "{ratio}");
    }
}

#[test]
fn a_manifest_rows_camera_wins_per_frame() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = synth(dir.path(), 160, 120);
    // Camera columns on the first three rows, the fourth left empty.
    let text = std::fs::read_to_string(&manifest).unwrap();
    let mut rows: Vec<String> = text.lines().map(str::to_string).collect();
    rows[0].push_str(",fx,fy,cx,cy");
    for row in &mut rows[1..4] {
        row.push_str(",200,200,79.5,59.5");
    }
    rows[4].push_str(",,,,");
    std::fs::write(&manifest, rows.join("\n") + "\n").unwrap();

    let out = dir.path().join("with-flag");
    let o = extract(&manifest, &out, &["--fov-deg", "90"]);
    assert!(lines_with(&o, DEFAULT_NOTE).is_empty(), "{}", stderr(&o));
    let sources: Vec<String> =
        frame_jsons(&out).iter().map(|v| v["camera_source"].as_str().unwrap().into()).collect();
    assert_eq!(sources, ["manifest", "manifest", "manifest", "flag"]);
    let frames = frame_jsons(&out);
    assert_eq!(camera_of(&frames[0]), [200.0, 200.0, 79.5, 59.5]);
    // 90 degrees on 160 px: fx = 80 / tan(45 deg) = 80.
    assert!((camera_of(&frames[3])[0] - 80.0).abs() < 1e-9);

    // Without the flag only the fourth frame is assumed, and recomputed.
    let o = extract(&manifest, &out, &[]);
    assert_eq!(computed(&o), 1);
    let notes = lines_with(&o, DEFAULT_NOTE);
    assert_eq!(notes.len(), 1);
    assert!(notes[0].starts_with("note: no camera stated for 1 of 4 frames;"), "{}", notes[0]);
}

#[test]
fn features_records_the_camera_and_fov_scales_with_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    for (w, h) in [(160usize, 120usize), (320, 240)] {
        let manifest = synth(dir.path(), w, h);
        let row = std::fs::read_to_string(&manifest).unwrap();
        let row: Vec<&str> = row.lines().nth(1).unwrap().split(',').collect();
        let base = manifest.parent().unwrap();
        let (depth, mask) = (base.join(row[0]), base.join(row[1]));
        let args = ["features", s(&depth), "--mask", s(&mask), "--depth-scale", "0.1"];
        let run_with = |extra: &[&str]| {
            let o = ok(&[&args[..], &["--backend", "cpu"], extra].concat());
            let v: Value = serde_json::from_slice(&o.stdout).unwrap();
            (o, v)
        };
        let (o, v) = run_with(&["--fov-deg", "90"]);
        assert!(lines_with(&o, DEFAULT_NOTE).is_empty());
        assert_eq!(v["camera_source"], "flag");
        // fx = (w / 2) / tan(45 deg) = w / 2, per frame width.
        let [fx, fy, cx, cy] = camera_of(&v);
        assert!((fx - w as f64 / 2.0).abs() < 1e-9 && fx == fy, "{fx} at {w}");
        assert_eq!((cx, cy), ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0));
        let (o, v) = run_with(&[]);
        assert_eq!(lines_with(&o, DEFAULT_NOTE).len(), 1);
        assert_eq!(v["camera_source"], "default");
        // A [camera] in --params is the next source down.
        let params = dir.path().join("cam.toml");
        std::fs::write(&params, "[camera]\nfx = 300.0\nfy = 300.0\ncx = 10.0\ncy = 20.0\n")
            .unwrap();
        let (o, v) = run_with(&["--params", s(&params)]);
        assert!(lines_with(&o, DEFAULT_NOTE).is_empty());
        assert_eq!(
            (v["camera_source"].as_str(), camera_of(&v)),
            (Some("params"), [300.0, 300.0, 10.0, 20.0])
        );
        let (_, v) = run_with(&["--params", s(&params), "--camera", "310,310,11,21"]);
        assert_eq!(
            (v["camera_source"].as_str(), camera_of(&v)),
            (Some("flag"), [310.0, 310.0, 11.0, 21.0])
        );
    }
}

#[test]
fn every_feature_command_takes_the_lens_flags_and_checks_them_once() {
    for cmd in [
        "features",
        "extract",
        "eval",
        "train",
        "classify",
        "adapt",
        "experiments",
        "sort-scene",
        "serve",
    ] {
        let help = String::from_utf8(ok(&[cmd, "--help"]).stdout).unwrap();
        assert!(help.contains("--camera <FX,FY,CX,CY>"), "{cmd}: {help}");
        assert!(help.contains("--fov-deg <DEG>"), "{cmd}");
    }
    let dir = tempfile::tempdir().unwrap();
    let manifest = synth(dir.path(), 160, 120);
    let out = dir.path().join("f");
    let base = ["extract", "--manifest", s(&manifest), "--out", s(&out), "--backend", "cpu"];
    for (extra, flag) in [
        (&["--camera", "570,570,320"][..], "--camera `570,570,320`"),
        (&["--camera", "0,570,320,240"][..], "--camera"),
        (&["--fov-deg", "180"][..], "--fov-deg 180"),
    ] {
        let o = run(&[&base[..], extra].concat());
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
        let err = stderr(&o);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.starts_with("clothsort: error: invalid parameter: ") && err.contains(flag),
            "{err}"
        );
    }
    let o = run(&[&base[..], &["--camera", "1,1,1,1", "--fov-deg", "50"]].concat());
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cannot be used with"), "{}", stderr(&o));
    // sort-scene's own --fx .. --cy stay, and do not mix with the shared flags.
    let o = run(&["sort-scene", "x.png", "--model", "m", "--fx", "500", "--fov-deg", "50"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn classify_notes_an_assumed_lens_once_and_a_footprint_far_from_the_models() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = synth(dir.path(), 160, 120);
    let (model, cache) = (dir.path().join("m.model"), dir.path().join("cache"));
    let o = ok(&[
        "train",
        "--manifest",
        s(&manifest),
        "--out",
        s(&model),
        "--blocks",
        "L,S,T",
        "--cache",
        s(&cache),
        "--backend",
        "cpu",
    ]);
    assert_eq!(lines_with(&o, DEFAULT_NOTE).len(), 1, "{}", stderr(&o));

    // The header states the training footprint: the nearest-rank median and p10-p90 of the
    // four frames' pixel_mm (ranks round(0.5 * 3) = 2, round(0.1 * 3) = 0, round(0.9 * 3) = 3).
    let mut mm: Vec<f64> =
        frame_jsons(&cache).iter().map(|v| v["pixel_mm"].as_f64().unwrap()).collect();
    mm.sort_by(f64::total_cmp);
    let bytes = std::fs::read(&model).unwrap();
    let header: Value =
        serde_json::from_slice(bytes.split(|&b| b == b'\n').nth(1).unwrap()).unwrap();
    let fp = &header["pixel_footprint"];
    assert_eq!(
        [&fp["median_mm"], &fp["p10_mm"], &fp["p90_mm"]].map(|v| v.as_f64().unwrap()),
        [mm[2], mm[0], mm[3]]
    );

    let (base, rows) = manifest_rows(&manifest);
    let (d0, d3) = (base.join(&rows[0][0]), base.join(&rows[3][0]));
    let (m0, m3) = (base.join(&rows[0][1]), base.join(&rows[3][1]));
    let classify = |extra: &[&str]| {
        let args = [
            "classify",
            "--model",
            s(&model),
            s(&d0),
            s(&d3),
            "--mask",
            s(&m0),
            "--mask",
            s(&m3),
            "--depth-scale",
            "0.1",
            "--backend",
            "cpu",
        ];
        let o = ok(&[&args[..], extra].concat());
        assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 2);
        o
    };
    let footprint_notes = |o: &Output| -> Vec<String> {
        stderr(o)
            .lines()
            .filter(|l| l.contains("the model's training footprint"))
            .map(str::to_string)
            .collect()
    };

    // Two frames, no camera: one note for both; same lens as training, so no footprint note.
    let o = classify(&[]);
    let notes = lines_with(&o, DEFAULT_NOTE);
    assert_eq!(notes.len(), 1, "{}", stderr(&o));
    assert!(notes[0].starts_with("note: no camera stated for 2 of 2 frames;"), "{}", notes[0]);
    assert!(footprint_notes(&o).is_empty(), "{}", stderr(&o));

    // The right lens stated: nothing to say.
    let o = classify(&["--fov-deg", "58"]);
    assert!(
        stderr(&o).lines().all(|l| !l.starts_with("note: no camera") && !l.contains("footprint")),
        "{}",
        stderr(&o)
    );

    // A 15 degree lens claims fx 3.9x the training one: footprints about 0.26x, each frame
    // named with both footprints.
    let o = classify(&["--fov-deg", "15"]);
    assert!(lines_with(&o, DEFAULT_NOTE).is_empty());
    let notes = footprint_notes(&o);
    assert_eq!(notes.len(), 2, "{}", stderr(&o));
    let median = format!("{:.3} mm", mm[2]);
    for (note, depth) in notes.iter().zip([&d0, &d3]) {
        assert!(
            note.starts_with(&format!("note: {}: pixel footprint ", depth.display())),
            "{note}"
        );
        assert!(note.contains(&median) && note.contains("--camera / --fov-deg"), "{note}");
        let ratio: f64 =
            note.split("mm, ").nth(1).unwrap().split('x').next().unwrap().parse().unwrap();
        let expected = 7.5f64.to_radians().tan() / 29f64.to_radians().tan();
        assert!((ratio - expected).abs() < 0.06, "{ratio} vs {expected}");
    }
}

/// The manifest's folder and its rows, split at commas.
fn manifest_rows(manifest: &Path) -> (&Path, Vec<Vec<String>>) {
    let rows = std::fs::read_to_string(manifest)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (manifest.parent().unwrap(), rows)
}

/// The scores of every frame `classify` printed.
fn scores_of(o: &Output) -> Vec<Vec<f64>> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            let scores = v["scores"].as_object().unwrap();
            scores.values().map(|x| x.as_f64().unwrap()).collect()
        })
        .collect()
}

#[test]
fn a_model_adapted_to_its_own_training_frames_scores_as_before() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = synth(dir.path(), 160, 120);
    let (model, adapted) = (dir.path().join("m.model"), dir.path().join("a.model"));
    let cache = dir.path().join("cache");
    // One-versus-rest: the scores are decision values, which any change of the inputs moves
    // (one-versus-one scores are votes).
    let learn =
        ["--blocks", "L,S,T", "--multiclass", "ovr", "--cache", s(&cache), "--backend", "cpu"];
    ok(&[&["train", "--manifest", s(&manifest), "--out", s(&model)][..], &learn[..]].concat());
    let (base, rows) = manifest_rows(&manifest);
    assert_eq!(rows.len(), 4);
    let paths: Vec<PathBuf> =
        rows.iter().flat_map(|r| [base.join(&r[0]), base.join(&r[1])]).collect();
    let mut frames: Vec<&str> = Vec::new();
    for pair in paths.chunks(2) {
        frames.extend([s(&pair[0]), "--mask", s(&pair[1])]);
    }
    let read = ["--depth-scale", "0.1", "--backend", "cpu"];
    let o =
        ok(&[&["adapt", "--model", s(&model), "--out", s(&adapted)][..], &frames, &read].concat());
    assert!(stderr(&o).contains("on 4 unlabeled frames"), "{}", stderr(&o));
    // The training frames' own moments: the alignment is the identity, the scores unchanged.
    let classify = |m: &Path| ok(&[&["classify", "--model", s(m)][..], &frames, &read].concat());
    let (before, after) = (scores_of(&classify(&model)), scores_of(&classify(&adapted)));
    assert_eq!(before.len(), 4);
    for (b, a) in before.iter().zip(&after) {
        assert!(b.iter().zip(a).all(|(x, y)| (x - y).abs() < 1e-9), "{b:?} vs {a:?}");
    }
    // Adapted to two other frames' moments the model is no longer the identity: the first
    // frame's scores move.
    let two = &frames[..6];
    ok(&[&["adapt", "--model", s(&model), "--out", s(&adapted)][..], two, &read].concat());
    let moved = scores_of(&classify(&adapted));
    assert!(before[0].iter().zip(&moved[0]).any(|(x, y)| (x - y).abs() > 1e-6));
    // One frame cannot measure a sensor: a one-line input error naming why.
    let one =
        run(&[&["adapt", "--model", s(&model), "--out", s(&adapted)][..], &frames[..3], &read]
            .concat());
    assert_eq!(one.status.code(), Some(2));
    let err = stderr(&one);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("at least 2 depth maps"), "{err}");
}
