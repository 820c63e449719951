//! The `clothsort` binary: its JSON, its `--maps` files, its parameters and its errors.

use crate::common;

use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const POLO: &str = "tests/data/cloD01158.png";

/// Runs the binary in the package root with a backtrace requested, so a panic would show.
fn clothsort(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_clothsort"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("the binary runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Asserts success and parses stdout as exactly one JSON object.
fn json_of(out: &Output) -> Value {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}, stderr: {stderr}", out.status.code());
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    assert_eq!(text.trim_end().lines().count(), 1, "one line of JSON");
    let v: Value = serde_json::from_str(&text).expect("stdout is JSON");
    assert!(v.is_object());
    v
}

/// Asserts the failure contract: exit code `code`, empty stdout, one stderr line starting
/// with `clothsort: error:`, no panic and no backtrace. Returns the line. (`note:` lines, such
/// as `--backend auto` saying that it runs on the CPU, may come before it.)
fn assert_fails(args: &[&str], code: i32) -> String {
    let out = clothsort(args);
    let stderr = String::from_utf8(out.stderr).unwrap();
    let stderr: String =
        stderr.split_inclusive('\n').filter(|line| !line.starts_with("note: ")).collect();
    assert_eq!(out.status.code(), Some(code), "{args:?}: stderr {stderr}");
    assert!(out.stdout.is_empty(), "{args:?}: stdout {:?}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(stderr.lines().count(), 1, "{args:?}: stderr {stderr:?}");
    assert!(stderr.ends_with('\n'));
    assert!(stderr.starts_with("clothsort: error: "), "{args:?}: {stderr}");
    for bad in ["panicked", "backtrace", "RUST_BACKTRACE", "stack"] {
        assert!(!stderr.contains(bad), "{args:?}: {stderr}");
    }
    stderr
}

fn len_of(v: &Value, key: &str) -> usize {
    v.pointer(key).and_then(Value::as_array).unwrap_or_else(|| panic!("{key} is an array")).len()
}

#[test]
fn features_prints_one_json_object() {
    let v = json_of(&clothsort(&["features", POLO]));
    assert_eq!(v["width"], 640);
    assert_eq!(v["height"], 480);
    assert_eq!(v["backend"], "cpu");
    for key in
        ["garment_pixels", "invalid_pixels", "filled_pixels", "ridge_pixels", "contour_pixels"]
    {
        assert!(v[key].is_u64(), "{key}: {}", v[key]);
    }
    assert!(v["garment_pixels"].as_u64().unwrap() > 20_000);
    assert_eq!(len_of(&v, "/plane/normal"), 3);
    assert!(v["plane"]["offset_mm"].is_f64());
    assert!(v["plane"]["rms_mm"].as_f64().unwrap() < 3.0);
    assert_eq!(len_of(&v, "/blocks/si"), 9);
    assert_eq!(len_of(&v, "/blocks/lbp"), 232);
    assert_eq!(len_of(&v, "/blocks/tsd"), 100);
    assert!(v["bsp"]["count"].as_u64().unwrap() > 0);
    assert_eq!(v["bsp"]["dims"], 25);
    let timings = v["timings_ms"].as_object().expect("timings_ms is an object");
    assert!(timings.contains_key("height_map") && timings.contains_key("bsp"));
    assert!(timings.values().all(|ms| ms.as_f64().is_some_and(|t| t >= 0.0)));
    // The FINDDD baseline only when asked for; nothing else changes.
    assert_eq!(v["finddd"]["computed"], false);
    assert_eq!(v["finddd"]["count"], 0);
    let with = json_of(&clothsort(&["features", POLO, "--finddd"]));
    assert_eq!(with["finddd"]["computed"], true);
    assert!(with["finddd"]["count"].as_u64().unwrap() > 0);
    assert_eq!(with["finddd"]["dims"], 208);
    for key in ["blocks", "bsp", "plane", "ridge_pixels", "tsd_pairs"] {
        assert_eq!(with[key], v[key], "{key}");
    }
}

#[test]
fn no_stray_stderr_lines_without_xdg_runtime_dir() {
    // Every systemd service and CI job runs without XDG_RUNTIME_DIR; the Vulkan driver then
    // complains unless we give it a folder. Only our documented `note:` lines may remain.
    let o = Command::new(env!("CARGO_BIN_EXE_clothsort"))
        .args(["features", POLO, "--backend", "auto"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    for line in stderr.lines() {
        assert!(line.starts_with("note: "), "stray stderr line: {line:?}");
    }
}

/// Parses a `.npy` v1/v2 header: (descr, shape).
fn npy_header(path: &Path) -> (String, Vec<usize>) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..6], b"\x93NUMPY", "{}", path.display());
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        _ => (u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, 12),
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    let field = |name: &str| {
        let at = header.find(name).unwrap_or_else(|| panic!("{header}")) + name.len();
        header[at..].trim_start_matches([':', ' ', '\'']).to_string()
    };
    let descr = field("'descr'").split('\'').next().unwrap().to_string();
    let shape = field("'shape'");
    let inner = &shape[shape.find('(').unwrap() + 1..shape.find(')').unwrap()];
    let dims = inner.split(',').filter(|d| !d.trim().is_empty()).map(|d| d.trim().parse().unwrap());
    (descr, dims.collect())
}

#[test]
fn maps_directory_holds_every_map() {
    let dir = tempfile::tempdir().unwrap();
    let maps = dir.path().join("maps");
    let v = json_of(&clothsort(&["features", POLO, "--maps", s(&maps)]));
    let names = [
        "height.npy",
        "shape_index.npy",
        "si_class.png",
        "si_class_viz.png",
        "height_viz.png",
        "ridges.png",
        "contours.png",
        "overlay.png",
        "bsp.npy",
    ];
    for name in names {
        assert!(maps.join(name).is_file(), "{name} missing");
    }
    assert_eq!(npy_header(&maps.join("height.npy")).1, vec![480, 640]);
    assert_eq!(npy_header(&maps.join("shape_index.npy")).1, vec![480, 640]);
    let (descr, shape) = npy_header(&maps.join("bsp.npy"));
    assert_eq!(descr, "<f4");
    assert_eq!(shape, vec![v["bsp"]["count"].as_u64().unwrap() as usize, 25]);
    let (w, h, classes) = read_gray8(&maps.join("si_class.png"));
    assert_eq!((w, h), (640, 480));
    assert!(classes.iter().all(|&c| c <= 9));
    assert!(classes.contains(&7), "some ridge class on a wrinkled polo");
    let (_, _, ridges) = read_gray8(&maps.join("ridges.png"));
    assert!(ridges.iter().all(|&r| r == 0 || r == 255));
    let on = ridges.iter().filter(|&&r| r == 255).count();
    assert_eq!(on as u64, v["ridge_pixels"].as_u64().unwrap());
    let viz = image::open(maps.join("si_class_viz.png")).unwrap();
    assert_eq!((viz.width(), viz.height()), (640, 480));
}

/// A synthetic frame for mask tests: a 30 mm box on a table at 1000 mm; returns the depth
/// PNG and the box as a mask PNG (1 table, 2 garment).
fn box_frame(dir: &Path, w: u32, h: u32) -> (PathBuf, PathBuf) {
    let on = |x: u32, y: u32| (40..120).contains(&x) && (30..90).contains(&y);
    let depth = (0..w * h).map(|i| if on(i % w, i / w) { 970 } else { 1000 }).collect();
    let mask = (0..w * h).map(|i| if on(i % w, i / w) { 2 } else { 1 }).collect();
    let d = write_file(dir, &format!("box{w}x{h}.png"), &png_l16(w, h, depth));
    let m = write_file(dir, &format!("mask{w}x{h}.png"), &png_l8(w, h, mask));
    (d, m)
}

#[test]
fn mask_is_used_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let (depth, mask) = box_frame(dir.path(), 160, 120);
    let v = json_of(&clothsort(&["features", s(&depth), "--mask", s(&mask)]));
    assert_eq!(v["garment_pixels"], 80 * 60);
    let (_, small) = box_frame(dir.path(), 150, 120);
    let line = assert_fails(&["features", s(&depth), "--mask", s(&small)], 1);
    assert!(line.contains("150") && line.contains("160"), "{line}");
}

#[test]
fn bad_inputs_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let junk: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
    let real = std::fs::read(POLO).unwrap();
    let mut files = vec![
        d.join("missing.png"),
        write_file(d, "empty.png", b""),
        write_file(d, "truncated.png", &real[..real.len() / 3]),
        write_file(d, "eight_bit.png", &png_l8(64, 64, vec![100; 64 * 64])),
        write_file(d, "zeros.png", &png_l16(64, 64, vec![0; 64 * 64])),
        write_file(d, "tiny.png", &png_l16(8, 8, vec![1000; 64])),
    ];
    for ext in ["png", "npy", "tiff", "pfm"] {
        files.push(write_file(d, &format!("junk.{ext}"), &junk));
    }
    for f in &files {
        let line = assert_fails(&["features", s(f)], 1);
        let name = f.file_name().unwrap().to_str().unwrap();
        assert!(line.contains(name), "{line}");
    }
    assert_fails(&["features", POLO, "--max-pixels", "1000"], 1);
    assert_fails(&["features", POLO, "--depth-scale", "0"], 2);
    let unknown = write_file(d, "unknown.toml", b"[surface]\nspacing = 8.0\n");
    assert_fails(&["features", POLO, "--params", s(&unknown)], 2);
    let bad = write_file(d, "bad.toml", b"[surface]\ncontrol_spacing_px = 0.5\n");
    let line = assert_fails(&["features", POLO, "--params", s(&bad)], 2);
    assert!(line.contains("control_spacing_px"), "{line}");
}

#[test]
fn params_round_trip_and_change_the_output() {
    let out = clothsort(&["params"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let parsed: clothsort::params::FeatureParams = toml::from_str(&text).expect("TOML parses");
    assert_eq!(parsed, clothsort::params::FeatureParams::default());
    let out = clothsort(&["params", "--json"]);
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON parses");
    assert_eq!(v["surface"]["control_spacing_px"], 16.0);

    let dir = tempfile::tempdir().unwrap();
    let file = write_file(dir.path(), "coarse.toml", b"[surface]\ncontrol_spacing_px = 20.0\n");
    let base = json_of(&clothsort(&["features", POLO]));
    let coarse = json_of(&clothsort(&["features", POLO, "--params", s(&file)]));
    assert_ne!(base["blocks"]["si"], coarse["blocks"]["si"]);
    assert_ne!(base["ridge_pixels"], coarse["ridge_pixels"]);
    // Stages before the surface fit are untouched.
    assert_eq!(base["garment_pixels"], coarse["garment_pixels"]);
    let json =
        write_file(dir.path(), "coarse.json", br#"{"surface": {"control_spacing_px": 20.0}}"#);
    let same = json_of(&clothsort(&["features", POLO, "--params", s(&json)]));
    assert_eq!(same["blocks"], coarse["blocks"]);
}

#[test]
fn demo_runs_the_main_job() {
    let dir = tempfile::tempdir().unwrap();
    let out = clothsort(&["demo", "--out", s(dir.path())]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The cross-validation table: a headline, then one row per category.
    assert!(
        stdout.lines().next().unwrap().starts_with("L-S-T-B with svm-rbf (597 dims)"),
        "{stdout}"
    );
    for category in ["tshirt", "shirt", "sweater", "jeans", "towel"] {
        assert!(
            stdout.lines().any(|l| l.trim_start().starts_with(category)),
            "{category}:\n{stdout}"
        );
    }
    assert!(stdout.contains("L-S-T (global blocks only)"));
    for name in ["cloD01158", "cloD00023", "cloD02321"] {
        assert!(stdout.lines().any(|l| l.starts_with(name)), "{name} row missing:\n{stdout}");
        assert!(dir.path().join(name).join("si_class_viz.png").is_file());
    }
    assert_eq!(&std::fs::read(dir.path().join("confusion.png")).unwrap()[1..4], b"PNG");
    assert!(clothsort::model::Model::load(&dir.path().join("demo.model")).is_ok());
}
