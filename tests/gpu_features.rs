//! `features --backend gpu` against `--backend cpu` on the real CTU depth maps: the same
//! blocks within the conformance tolerances, through the library and through the binary.
//!
//! Needs a wgpu adapter (lavapipe); without one the tests print a note and pass, except under
//! `CI=true`, where a missing adapter is a failure.

mod common;

use clothsort::backend::{Backend, BackendChoice};
use clothsort::cli::{features_of_file, InputArgs};
use clothsort::io::DEFAULT_MAX_PIXELS;
use clothsort::params::CheckedParams;
use clothsort::pipeline::FrameFeatures;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Normalised SI and LBP histograms: at most this L1 distance per block.
const DENSE_BLOCK_L1: f64 = 1e-3;
/// TSD: ridge and contour pixel sets may differ in a few pixels (thresholds met to within
/// f32 rounding), each moving one pair between neighbouring bins.
const TSD_L1: f64 = 2e-2;
/// BSP descriptor values: 1e-4 relative or 1e-5 absolute, like every float map.
const BSP_RELATIVE: f32 = 1e-4;
const BSP_ABSOLUTE: f32 = 1e-5;
/// BSP descriptors are sampled on the ridges, so their count may differ by as much.
const BSP_COUNT_RELATIVE: f64 = 0.02;

fn frame(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data").join(format!("{name}.png"))
}

fn features(backend: &Backend, name: &str) -> FrameFeatures {
    let input = InputArgs {
        depth_scale: 1.0,
        max_pixels: DEFAULT_MAX_PIXELS,
        params: None,
        backend: BackendChoice::Auto,
    };
    features_of_file(backend, &frame(name), None, &input, &CheckedParams::default(), false)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn l1(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y as f64).abs()).sum()
}

#[test]
fn gpu_and_cpu_blocks_agree_on_the_ctu_frames() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let cpu = Backend::cpu();
    for name in ["cloD00023", "cloD01158", "cloD02321"] {
        let (g, c) = (features(&gpu, name), features(&cpu, name));
        assert_eq!((g.backend, c.backend), ("gpu", "cpu"));
        let (si, lbp, tsd) = (
            l1(&g.blocks.si, &c.blocks.si),
            l1(&g.blocks.lbp, &c.blocks.lbp),
            l1(&g.blocks.tsd, &c.blocks.tsd),
        );
        let bsp = (g.bsp.len() as f64 - c.bsp.len() as f64).abs() / c.bsp.len().max(1) as f64;
        println!(
            "{name}: L1 si {si:.2e} lbp {lbp:.2e} tsd {tsd:.2e}; ridges {} vs {}, contours {} \
             vs {}, bsp {} vs {}",
            g.ridge_pixels,
            c.ridge_pixels,
            g.contour_pixels,
            c.contour_pixels,
            g.bsp.len(),
            c.bsp.len()
        );
        assert_eq!(g.heights.garment, c.heights.garment, "{name}: garment masks differ");
        assert!(si <= DENSE_BLOCK_L1, "{name}: SI blocks differ by {si}");
        assert!(lbp <= DENSE_BLOCK_L1 * 3.0, "{name}: LBP blocks (3 levels) differ by {lbp}");
        assert!(tsd <= TSD_L1, "{name}: TSD blocks differ by {tsd}");
        assert!(bsp <= BSP_COUNT_RELATIVE, "{name}: BSP counts differ by {bsp}");
        if g.bsp.len() == c.bsp.len() {
            // Same centres: the descriptors themselves within the float-map tolerance.
            let worst =
                g.bsp.iter().flatten().zip(c.bsp.iter().flatten()).fold(0f32, |m, (a, b)| {
                    m.max((a - b).abs() / b.abs().max(BSP_ABSOLUTE / BSP_RELATIVE))
                });
            println!("{name}: BSP descriptors max scaled difference {worst:.2e}");
            assert!(worst <= BSP_RELATIVE, "{name}: BSP descriptors differ by {worst}");
        }
        // FINDDD: the same regions (one garment mask), each descriptor within the
        // conformance tolerance (1e-4 relative or 1e-5 absolute per value).
        assert_eq!(g.finddd.len(), c.finddd.len(), "{name}: FINDDD region counts differ");
        assert!(!c.finddd.is_empty(), "{name}: no FINDDD region");
        let worst = g
            .finddd
            .iter()
            .flatten()
            .zip(c.finddd.iter().flatten())
            .fold(0f32, |m, (a, b)| m.max((a - b).abs() / b.abs().max(0.1)));
        println!(
            "{name}: {} FINDDD descriptors, max scaled difference {worst:.2e}",
            c.finddd.len()
        );
        assert!(worst <= 1e-4, "{name}: FINDDD descriptors differ by {worst}");
    }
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
    assert!(l1(&block(&g, "si"), &block(&c, "si")) <= DENSE_BLOCK_L1);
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

#[test]
fn gpu_backend_without_an_adapter_is_a_one_line_error() {
    // A backend this build does not compile in: wgpu then finds no adapter.
    let out = Command::new(env!("CARGO_BIN_EXE_clothsort"))
        .args(["features", "--backend", "gpu"])
        .arg(frame("cloD01158"))
        .env("WGPU_BACKEND", "metal")
        .output()
        .expect("the binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("no GPU adapter"), "{stderr}");
    // auto falls back to the CPU and says so once.
    let out = Command::new(env!("CARGO_BIN_EXE_clothsort"))
        .args(["features", "--backend", "auto"])
        .arg(frame("cloD01158"))
        .env("WGPU_BACKEND", "metal")
        .output()
        .expect("the binary runs");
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
    let first = features(&gpu, "cloD01158");
    let pooled = engine.pooled_buffers();
    assert!(pooled > 10, "only {pooled} buffers back in the pool after a frame");
    let second = features(&gpu, "cloD01158");
    // Same frame, same buffers: nothing new was allocated, nothing was lost.
    assert_eq!(engine.pooled_buffers(), pooled);
    assert_eq!(first.blocks, second.blocks);
    assert_eq!(first.bsp, second.bsp);
}
