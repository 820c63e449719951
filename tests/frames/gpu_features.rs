//! `features --backend gpu` against `--backend cpu` on the real CTU depth maps: the same
//! blocks within the conformance tolerances, through the library and through the binary.
//!
//! Needs a wgpu adapter (lavapipe); without one the tests fail unless
//! `CLOTHSORT_SKIP_GPU_TESTS=1` (then they print a note and pass).

use crate::common;

use clothsort::features::{features_of_files, Backend, FrameFeatures, STAGES};
use clothsort::gpu_check::{compare_frames, l1_distance, DENSE_BLOCK_L1};
use clothsort::io::DepthReadOptions;
use clothsort::params::CheckedParams;
use std::path::{Path, PathBuf};
use std::process::Command;

fn frame(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data").join(format!("{name}.png"))
}

fn features(backend: &Backend, name: &str, keep_maps: bool) -> FrameFeatures {
    let (read, params) = (DepthReadOptions::default(), CheckedParams::default());
    features_of_files(backend, &frame(name), None, &read, &params, keep_maps)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn gpu_and_cpu_agree_on_the_ctu_frames() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let cpu = Backend::cpu();
    for name in ["cloD00023", "cloD01158", "cloD02321"] {
        let (g, c) = (features(&gpu, name, true), features(&cpu, name, true));
        assert_eq!((g.backend, c.backend), ("gpu", "cpu"));
        let checks = compare_frames(&g, &c);
        // Maps, blocks, BSP and FINDDD: what `check-gpu` reports.
        assert_eq!(checks.len(), 14, "{checks:?}");
        for check in &checks {
            println!("{name}: {} {:.2e} (limit {:.0e})", check.name, check.value, check.limit);
            assert!(check.passed(), "{name}: {check:?}");
        }
        assert!(!c.finddd.is_empty(), "{name}: no FINDDD region");
    }
}

#[test]
fn both_backends_time_every_stage_in_the_stage_lists_order() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    for backend in [gpu, Backend::cpu()] {
        let f = features(&backend, "cloD01158", false);
        let keys: Vec<&str> = f.timings_ms.iter().map(|(k, _)| *k).collect();
        assert_eq!(keys, STAGES.map(|s| s.name()), "{}", f.backend);
        assert!(f.timings_ms.iter().all(|(_, ms)| ms.is_finite() && *ms >= 0.0));
        // Some stage took measurable time: the laps are clock readings, not placeholders.
        assert!(f.timings_ms.iter().any(|(_, ms)| *ms > 0.0), "{}", f.backend);
    }
}

#[test]
fn gpu_frame_honours_the_lbp_tolerance_and_first_level() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let mut p = clothsort::params::FeatureParams::default();
    p.lbp.tolerance_mm = 0.3;
    p.lbp.first_level = 1;
    let params = p.check().unwrap();
    let read = DepthReadOptions::default();
    let run = |backend: &Backend| {
        features_of_files(backend, &frame("cloD01158"), None, &read, &params, false).unwrap()
    };
    let (g, c) = (run(&gpu), run(&Backend::cpu()));
    // Each backend codes its own height map, equal within check-gpu's tolerance: the LBP
    // block within check-gpu's limit.
    let d = l1_distance(&g.blocks.lbp, &c.blocks.lbp);
    // The parameters reached both frames: far from the default descriptor.
    let default = features(&Backend::cpu(), "cloD01158", false).blocks.lbp;
    let moved = l1_distance(&c.blocks.lbp, &default);
    println!("LBP t 0.3 mm from level 1: GPU-CPU L1 {d:e}, from the default {moved:.3}");
    assert!(d <= 3.0 * DENSE_BLOCK_L1, "LBP block L1 {d}");
    assert!(moved > 100.0 * DENSE_BLOCK_L1, "tolerance and first level change nothing: {moved}");
}

#[test]
fn check_gpu_command_passes_on_this_adapter() {
    let Some(_) = common::gpu_or_skip() else { return };
    // A tiny model, so that the classification side is compared too (LLC and SVM kernel).
    let dir = tempfile::tempdir().unwrap();
    let (_, frames) = common::synth_frames(dir.path(), &common::tiny_synth_params());
    let model = common::save_model(&frames, "B,L,S,T", 8, &dir.path().join("tiny.model"));
    let out = Command::new(env!("CARGO_BIN_EXE_clothsort"))
        .args(["check-gpu", "--json", "--model"])
        .arg(&model)
        .arg(frame("cloD02321"))
        .output()
        .expect("the binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("check-gpu prints JSON");
    assert_eq!(v["passed"], true, "{v}");
    assert!(v["adapter"].as_str().is_some_and(|a| !a.is_empty()), "{v}");
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 1);
    let checks = frames[0]["checks"].as_array().unwrap();
    // 14 on the features, then the category and the scores.
    assert_eq!(checks.len(), 16, "{v}");
    assert_eq!(checks[15]["name"], "class scores", "{v}");
    assert!(checks.iter().all(|c| c["passed"] == true && c["value"].as_f64().is_some()), "{v}");
}

#[test]
fn features_command_reports_its_backend_and_adapter() {
    let Some(_) = common::gpu_or_skip() else { return };
    let run_with_stderr = |backend: &str| -> (serde_json::Value, String) {
        let out = Command::new(env!("CARGO_BIN_EXE_clothsort"))
            .args(["features", "--backend", backend])
            .arg(frame("cloD01158"))
            .output()
            .expect("the binary runs");
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{stderr}");
        (serde_json::from_slice(&out.stdout).expect("features prints JSON"), stderr)
    };
    let run = |backend: &str| run_with_stderr(backend).0;
    let (g, c) = (run("gpu"), run("cpu"));
    assert_eq!(g["backend"], "gpu");
    assert!(g["adapter"].as_str().is_some_and(|a| !a.is_empty()), "{}", g["adapter"]);
    assert_eq!(c["backend"], "cpu");
    assert!(c["adapter"].is_null());
    let block = |v: &serde_json::Value, b: &str| -> Vec<f32> {
        v["blocks"][b].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
    };
    assert!(l1_distance(&block(&g, "si"), &block(&c, "si")) <= DENSE_BLOCK_L1);
    // Both backends time the one stage list, under the same keys.
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v["timings_ms"].as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    let mut stages: Vec<String> = STAGES.iter().map(|s| s.name().to_string()).collect();
    stages.sort();
    assert_eq!((keys(&g), keys(&c)), (stages.clone(), stages));
    // auto takes a hardware GPU, never a software renderer such as lavapipe's llvmpipe.
    let software = clothsort::gpu::GpuEngine::new().unwrap().is_software();
    let (auto, stderr) = run_with_stderr("auto");
    assert_eq!(auto["backend"], if software { "cpu" } else { "gpu" });
    if software {
        let note = format!(
            "note: running on the CPU: the GPU adapter {} is a software renderer",
            g["adapter"].as_str().unwrap()
        );
        assert!(stderr.starts_with(&note), "{stderr}");
        assert!(clothsort::gpu::GpuEngine::new_hardware().is_err());
    }
}

/// The binary with `args` where wgpu finds no adapter: a backend this build does not compile
/// in.
fn without_an_adapter(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_clothsort"))
        .args(args)
        .env("WGPU_BACKEND", "metal")
        .output()
        .expect("the binary runs")
}

#[test]
fn gpu_backend_without_an_adapter_is_a_one_line_error() {
    let polo = frame("cloD01158");
    let polo = polo.to_str().unwrap();
    // check-gpu needs the GPU as much as --backend gpu does.
    for args in [&["features", "--backend", "gpu", polo][..], &["check-gpu"]] {
        let out = without_an_adapter(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains("no GPU adapter"), "{args:?}: {stderr}");
    }
    // auto falls back to the CPU and says so once.
    let out = without_an_adapter(&["features", "--backend", "auto", polo]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(stderr.matches("running on the CPU").count(), 1, "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["backend"], "cpu");
}

#[test]
fn a_second_frame_reuses_the_first_frames_buffers() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let engine = gpu.engine().expect("a GPU backend has an engine");
    let first = features(&gpu, "cloD01158", false);
    let pooled = engine.pooled_buffers();
    assert!(pooled > 10, "only {pooled} buffers back in the pool after a frame");
    let second = features(&gpu, "cloD01158", false);
    // Same frame, same buffers: nothing new was allocated, nothing was lost.
    assert_eq!(engine.pooled_buffers(), pooled);
    assert_eq!(first.blocks, second.blocks);
    assert_eq!(first.bsp, second.bsp);
}

#[test]
fn a_gpu_frame_counts_its_dispatches_round_trips_and_bytes() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let first = features(&gpu, "cloD01158", false);
    let t = first.gpu_traffic.expect("a GPU frame has a traffic profile");
    let frame_bytes = 4 * (first.width * first.height) as u64;
    // The depth goes up and the height above the plane comes back (f32 each), among others.
    assert!(t.bytes_uploaded >= frame_bytes, "{t:?}");
    assert!(t.bytes_read_back >= frame_bytes, "{t:?}");
    assert!(t.dispatches >= STAGES.len() as u64, "{t:?}");
    assert!(t.submissions >= t.round_trips && t.round_trips >= 2, "{t:?}");
    // Counted per frame, not since the engine opened: a second frame counts the same.
    assert_eq!(features(&gpu, "cloD01158", false).gpu_traffic, Some(t));
    assert_eq!(features(&Backend::cpu(), "cloD01158", false).gpu_traffic, None);
    let profile = |backend: &str| -> serde_json::Value {
        let out = Command::new(env!("CARGO_BIN_EXE_clothsort"))
            // FINDDD on, as in the library's default parameters above.
            .args(["features", "--profile", "--finddd", "--backend", backend])
            .arg(frame("cloD01158"))
            .output()
            .expect("the binary runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()["gpu_traffic"].clone()
    };
    let g = profile("gpu");
    assert_eq!(g["dispatches"], t.dispatches, "{g}");
    assert_eq!(g["round_trips"], t.round_trips, "{g}");
    assert_eq!(g["bytes_read_back"], t.bytes_read_back, "{g}");
    assert!(profile("cpu").is_null());
}

#[test]
fn a_timed_gpu_frame_gives_each_stage_its_passes_and_device_time() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let engine = gpu.engine().expect("the GPU backend has an engine");
    let untimed = features(&gpu, "cloD01158", false);
    assert_eq!(untimed.gpu_pass_times, None, "timing is off until asked for");
    let on = engine.set_pass_timing(true);
    let timed = features(&gpu, "cloD01158", false);
    engine.set_pass_timing(false);
    if !on {
        // An adapter without timestamp queries cannot time passes: no times, not zeros.
        assert_eq!(timed.gpu_pass_times, None);
        return;
    }
    let times = timed.gpu_pass_times.expect("a timed frame has pass times");
    let traffic = timed.gpu_traffic.expect("a GPU frame has a traffic profile");
    // One timed pass per dispatch, and timing adds nothing to the frame's own traffic.
    let passes: u64 = times.by_label.values().map(|t| t.passes).sum();
    assert_eq!(passes, traffic.dispatches, "{times:?}");
    assert_eq!(Some(traffic), untimed.gpu_traffic);
    for label in ["height_map", "bsp", "thinning"] {
        assert!(times.by_label.contains_key(label), "{label} missing from {times:?}");
    }
    assert!(times.by_label.values().all(|t| t.device_ms >= 0.0 && t.device_ms.is_finite()));
    assert!(times.total_ms() > 0.0, "{times:?}");
    let out = Command::new(env!("CARGO_BIN_EXE_clothsort"))
        .args(["features", "--profile", "--backend", "gpu"])
        .arg(frame("cloD01158"))
        .output()
        .expect("the binary runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let by_stage = v["gpu_pass_ms"].as_object().expect("gpu_pass_ms is an object");
    let cli_passes: u64 = by_stage.values().map(|t| t["passes"].as_u64().unwrap()).sum();
    assert_eq!(cli_passes, v["gpu_traffic"]["dispatches"].as_u64().unwrap(), "{v}");
    assert!(by_stage["bsp"]["device_ms"].as_f64().is_some_and(|ms| ms > 0.0), "{v}");
}
