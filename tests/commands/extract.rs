//! `clothsort extract` on a small dataset made of the real CTU frames: outputs, resume after
//! an interrupted run, shards, and a bad frame that must not stop the others.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");

/// Four frames, two items in each of two categories, plus the manifest.
fn dataset(dir: &Path, extra_row: Option<&str>) -> PathBuf {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    for (name, src) in
        [("t1", "cloD01158"), ("t2", "cloD01158"), ("j1", "cloD00023"), ("j2", "cloD02321")]
    {
        std::fs::copy(data.join(format!("{src}.png")), dir.join(format!("{name}.png"))).unwrap();
    }
    let mut text = String::from("depth,mask,item,category,sensor,depth_scale_mm\n");
    text += "t1.png,,p1,polo,xtion,1\nt2.png,,p2,polo,xtion,1\nj1.png,,tr1,trousers,xtion,1\nj2.png,,tr2,trousers,xtion,1\n";
    if let Some(row) = extra_row {
        text += row;
    }
    let path = dir.join("manifest.csv");
    std::fs::write(&path, text).unwrap();
    path
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(BIN).args(args).output().unwrap()
}

/// Every output file's bytes, by name relative to `out`.
fn outputs(out: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    for entry in std::fs::read_dir(out.join("frames")).unwrap() {
        let p = entry.unwrap().path();
        files.insert(
            format!("frames/{}", p.file_name().unwrap().to_string_lossy()),
            std::fs::read(&p).unwrap(),
        );
    }
    files.insert("index.csv".into(), std::fs::read(out.join("index.csv")).unwrap());
    files
}

#[test]
fn extracts_resumes_and_shards_to_identical_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = dataset(dir.path(), None);
    let m = manifest.to_str().unwrap();
    let full = dir.path().join("full");
    let o = run(&["extract", "--manifest", m, "--out", full.to_str().unwrap(), "--jobs", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = outputs(&full);
    // Per frame its JSON, BSP and FINDDD descriptors; then the index.
    assert_eq!(first.len(), 4 * 3 + 1);
    assert!(first.contains_key("frames/j1.png.finddd.npy"));
    let index = String::from_utf8(first["index.csv"].clone()).unwrap();
    assert_eq!(index.lines().count(), 5);
    assert!(index.contains("t2.png,t2.png,p2,polo,xtion"));
    let frame: serde_json::Value = serde_json::from_slice(&first["frames/j1.png.json"]).unwrap();
    assert_eq!(frame["frame"]["category"], "trousers");
    assert_eq!(frame["blocks"]["lbp"].as_array().unwrap().len(), 232);
    assert!(frame.get("timings_ms").is_none());

    // An interrupted run: two frames never finished, one left a temporary file behind.
    std::fs::remove_file(full.join("frames/t1.png.json")).unwrap();
    std::fs::remove_file(full.join("frames/j2.png.json")).unwrap();
    std::fs::remove_file(full.join("frames/j2.png.bsp.npy")).unwrap();
    let stray = full.join("frames/.tmpXYZ");
    std::fs::write(&stray, b"half").unwrap();
    let o = run(&["extract", "--manifest", m, "--out", full.to_str().unwrap()]);
    assert!(o.status.success());
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(
        summary.contains("already done        2") && summary.contains("computed            2"),
        "{summary}"
    );
    std::fs::remove_file(&stray).unwrap();
    assert_eq!(outputs(&full), first, "a resumed run must give the same bytes");

    // Two shards into one folder give the same outputs as one run.
    let sharded = dir.path().join("sharded");
    for shard in ["0/2", "1/2"] {
        let o = run(&[
            "extract",
            "--manifest",
            m,
            "--out",
            sharded.to_str().unwrap(),
            "--shard",
            shard,
        ]);
        assert!(o.status.success());
    }
    assert_eq!(outputs(&sharded), first);
}

#[test]
fn a_bad_frame_fails_alone_and_bad_options_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.png"), b"not a png").unwrap();
    let manifest = dataset(dir.path(), Some("broken.png,,p3,polo,xtion,1\n"));
    let out = dir.path().join("out");
    let o =
        run(&["extract", "--manifest", manifest.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("failed              1") && stdout.contains("broken.png"), "{stdout}");
    assert_eq!(std::fs::read_to_string(out.join("index.csv")).unwrap().lines().count(), 5);
    let o = run(&[
        "extract",
        "--manifest",
        manifest.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shard",
        "3/2",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let missing =
        run(&["extract", "--manifest", "/nonexistent/m.csv", "--out", out.to_str().unwrap()]);
    assert_eq!(missing.status.code(), Some(1));
    let err = String::from_utf8_lossy(&missing.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn extract_killed_midway_resumes_to_identical_outputs() {
    use clothsort::synth::{synthesize, Sensor, SynthParams};
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir_all(&data).unwrap();
    let p = SynthParams {
        categories: vec!["shirt".into(), "jeans".into()],
        items_per_class: 2,
        configs_per_item: 4,
        width: 800,
        height: 600,
        sensors: vec![Sensor::Stereo],
        seed: 1,
        ..SynthParams::default()
    };
    synthesize(&p.check().unwrap(), &data, false).unwrap();
    let manifest = data.join("manifest.csv");
    let m = manifest.to_str().unwrap();
    let (full, killed) = (dir.path().join("full"), dir.path().join("killed"));
    let o = run(&["extract", "--manifest", m, "--out", full.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // Kill the second run (SIGKILL: no clean-up) once a few frames are done.
    let mut child = Command::new(BIN)
        .args(["extract", "--manifest", m, "--out", killed.to_str().unwrap(), "--jobs", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let done = |dir: &Path| {
        std::fs::read_dir(dir.join("frames")).map_or(0, |it| {
            it.filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "json"))
                .count()
        })
    };
    while done(&killed) < 3 && child.try_wait().unwrap().is_none() {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let finished = done(&killed);
    assert!(finished < 16, "the run ended before it could be killed");
    assert!(!killed.join("index.csv").exists(), "the index is written at the end only");

    let o = run(&["extract", "--manifest", m, "--out", killed.to_str().unwrap()]);
    assert!(o.status.success());
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(summary.contains(&format!("already done {:>8}", finished)), "{summary}");
    let leftovers: Vec<_> = std::fs::read_dir(killed.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    for name in &leftovers {
        std::fs::remove_file(killed.join("frames").join(name)).unwrap();
    }
    assert_eq!(outputs(&killed), outputs(&full), "resumed output must equal an uninterrupted run");
}

#[test]
fn gpu_extraction_with_workers_sharing_the_device_matches_one_worker() {
    // Two workers share one GPU engine: one frame's host stages overlap the other's device
    // work. The outputs must not depend on that interleaving.
    if clothsort::gpu::engine_for_tests().is_none() {
        return; // CLOTHSORT_SKIP_GPU_TESTS=1 on a machine without an adapter.
    }
    let dir = tempfile::tempdir().unwrap();
    let manifest = dataset(dir.path(), None);
    let m = manifest.to_str().unwrap();
    let mut results = Vec::new();
    for jobs in ["1", "2"] {
        let out = dir.path().join(format!("gpu{jobs}"));
        let o = run(&[
            "extract",
            "--manifest",
            m,
            "--out",
            out.to_str().unwrap(),
            "--jobs",
            jobs,
            "--backend",
            "gpu",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        results.push(outputs(&out));
    }
    assert_eq!(results[0], results[1]);
    let frame: serde_json::Value =
        serde_json::from_slice(&results[0]["frames/t1.png.json"]).unwrap();
    assert_eq!(frame["backend"], "gpu");
    assert!(frame["adapter"].as_str().is_some_and(|a| !a.is_empty()));
}
