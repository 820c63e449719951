//! What every conformance module needs: the engine (or a skip outside CI), comparisons with
//! the stated tolerances, and the real CTU frames.
#![allow(dead_code)] // each module uses its own subset

use clothsort::gpu::GpuEngine;
use kernels_ref::grid::Grid;
use std::path::{Path, PathBuf};

use clothsort::gpu_check::{CLASS_DISAGREEMENT, DENSE_BLOCK_L1, FLOAT_ABSOLUTE, FLOAT_RELATIVE};

// The tolerances are `check-gpu`'s own (`clothsort::gpu_check`), in the forms these tests use.

/// Float maps agree when within this relative difference...
pub const MAP_RELATIVE: f32 = FLOAT_RELATIVE as f32;
/// ...or this absolute one.
pub const MAP_ABSOLUTE: f32 = FLOAT_ABSOLUTE as f32;
/// Class maps: at least this fraction of pixels identical.
pub const CLASS_AGREEMENT: f64 = 1.0 - CLASS_DISAGREEMENT;
/// Normalised histograms: at most this L1 distance.
pub const HISTOGRAM_L1: f64 = DENSE_BLOCK_L1;

/// The engine; a missing adapter fails the test unless `CLOTHSORT_SKIP_GPU_TESTS=1`
/// ([`clothsort::gpu::engine_for_tests`]).
pub fn engine_or_skip() -> Option<GpuEngine> {
    clothsort::gpu::engine_for_tests()
}

/// How far a GPU float map is from its CPU twin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloatDiff {
    /// max |gpu - cpu| / max(|cpu|, MAP_ABSOLUTE / MAP_RELATIVE): <= MAP_RELATIVE means
    /// "within MAP_RELATIVE relative or MAP_ABSOLUTE absolute" at every pixel.
    pub scaled: f32,
    /// max |gpu - cpu|.
    pub absolute: f32,
    /// Pixels where exactly one side is NaN.
    pub nan_mismatches: usize,
}

/// Compares two float maps of the same length.
pub fn float_diff(gpu: &[f32], cpu: &[f32]) -> FloatDiff {
    assert_eq!(gpu.len(), cpu.len(), "maps of different sizes");
    let floor = MAP_ABSOLUTE / MAP_RELATIVE;
    let mut d = FloatDiff { scaled: 0.0, absolute: 0.0, nan_mismatches: 0 };
    for (&g, &c) in gpu.iter().zip(cpu) {
        if g.is_nan() || c.is_nan() {
            d.nan_mismatches += (g.is_nan() != c.is_nan()) as usize;
            continue;
        }
        let diff = (g - c).abs();
        d.absolute = d.absolute.max(diff);
        d.scaled = d.scaled.max(diff / c.abs().max(floor));
    }
    d
}

/// Asserts the float-map tolerance (and equal NaN pixels), printing the differences.
pub fn assert_maps_close(name: &str, gpu: &[f32], cpu: &[f32]) {
    let d = float_diff(gpu, cpu);
    println!("{name}: {d:?}");
    assert_eq!(d.nan_mismatches, 0, "{name}: NaN pixels differ: {d:?}");
    assert!(d.scaled <= MAP_RELATIVE, "{name}: values differ beyond tolerance: {d:?}");
}

/// Fraction of equal elements.
pub fn agreement<T: PartialEq>(gpu: &[T], cpu: &[T]) -> f64 {
    assert_eq!(gpu.len(), cpu.len(), "maps of different sizes");
    let same = gpu.iter().zip(cpu).filter(|(g, c)| g == c).count();
    same as f64 / cpu.len().max(1) as f64
}

/// Sum of absolute differences.
pub fn l1(gpu: &[f32], cpu: &[f32]) -> f64 {
    assert_eq!(gpu.len(), cpu.len(), "histograms of different lengths");
    gpu.iter().zip(cpu).map(|(&g, &c)| (g as f64 - c as f64).abs()).sum()
}

/// `tests/data`.
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data")
}

/// The three real CTU depth maps (mm, NaN = no reading), by name.
pub fn ctu_depth_maps() -> Vec<(&'static str, Grid<f32>)> {
    ["cloD00023", "cloD01158", "cloD02321"]
        .into_iter()
        .map(|name| {
            let path = data_dir().join(format!("{name}.png"));
            // 16-bit PNGs in mm, 0 = no reading (what clothsort::io::read_depth gives; read
            // here with `image` so that a stage's tests need only the GPU engine).
            let png = image::open(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
                .into_luma16();
            let (w, h) = (png.width() as usize, png.height() as usize);
            let depth = Grid::from_fn(w, h, |x, y| match png.get_pixel(x as u32, y as u32).0[0] {
                0 => f32::NAN,
                mm => mm as f32,
            });
            (name, depth)
        })
        .collect()
}

/// `grid` scaled to `width x height` by nearest neighbour: a full-size 1632x2464 frame from
/// a 640x480 CTU map, keeping its NaN holes and its real texture.
pub fn resize_nearest(grid: &Grid<f32>, width: usize, height: usize) -> Grid<f32> {
    Grid::from_fn(width, height, |x, y| {
        grid[(x * grid.width() / width, y * grid.height() / height)]
    })
}

/// Height maps (mm) of the analytic surfaces at 0.5 mm per pixel, centred on the image:
/// plane, sphere cap (R 300), cylinder (R 250), saddle and sine wrinkles.
pub fn analytic_height_maps(w: usize, h: usize) -> Vec<(&'static str, Grid<f32>)> {
    let at =
        |x: usize, y: usize| ((x as f64 - w as f64 / 2.0) * 0.5, (y as f64 - h as f64 / 2.0) * 0.5);
    let map = |f: &dyn Fn(f64, f64) -> f64| {
        Grid::from_fn(w, h, |x, y| {
            let (u, v) = at(x, y);
            f(u, v) as f32
        })
    };
    vec![
        ("plane", Grid::from_fn(w, h, |x, y| (3.0 + 0.25 * x as f64 - 0.125 * y as f64) as f32)),
        ("sphere cap", map(&|u, v| (300.0f64 * 300.0 - u * u - v * v).sqrt())),
        ("cylinder", map(&|u, _| (250.0f64 * 250.0 - u * u).sqrt())),
        ("saddle", map(&|u, v| (u * u - v * v) / 800.0)),
        ("sine wrinkles", map(&|u, v| 20.0 + 6.0 * (u / 9.0).sin() * (v / 23.0).cos())),
    ]
}
