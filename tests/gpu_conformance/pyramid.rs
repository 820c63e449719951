//! pyramid.wgsl against `reduce` and `reduce_mask`.
//!
//! `reduce` must be bit-identical to the CPU (the LBP codes of the next stage compare
//! neighbouring values), so beyond the float-map tolerance every value is compared by bits.

use crate::support::{
    analytic_height_maps, assert_maps_close, ctu_depth_maps, engine_or_skip, resize_nearest,
};
use clothsort::gpu::pyramid;
use clothsort::gpu::GpuEngine;
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMapParams};
use kernels_ref::plane::Intrinsics;
use kernels_ref::pyramid::{reduce, reduce_mask};
use kernels_ref::rng::SplitMix64;
use std::time::Instant;

/// Values whose bits differ (NaN counts as equal to any NaN).
fn bit_mismatches(gpu: &[f32], cpu: &[f32]) -> usize {
    let same = |g: &f32, c: &f32| g.to_bits() == c.to_bits() || (g.is_nan() && c.is_nan());
    gpu.iter().zip(cpu).filter(|(g, c)| !same(g, c)).count()
}

/// One reduction on both sides: same size, within tolerance, identical bits.
fn check_reduce(engine: &GpuEngine, name: &str, src: &Grid<f32>) -> Grid<f32> {
    let gpu = pyramid::reduce(engine, src).unwrap();
    let cpu = reduce(src);
    assert_eq!((gpu.width(), gpu.height()), (cpu.width(), cpu.height()), "{name}: size");
    let label = format!("{name} {}x{}", src.width(), src.height());
    assert_maps_close(&label, gpu.data(), cpu.data());
    let mismatches = bit_mismatches(gpu.data(), cpu.data());
    println!("{label}: {mismatches} values with other bits");
    assert_eq!(mismatches, 0, "{label}: not bit-identical");
    cpu
}

/// `levels` successive reductions, each from the CPU's previous level.
fn check_levels(engine: &GpuEngine, name: &str, src: &Grid<f32>, levels: usize) {
    let mut level = src.clone();
    for k in 1..levels {
        level = check_reduce(engine, &format!("{name} level {k}"), &level);
    }
}

/// Uniform values in [lo, hi) with NaN, exact zeros, -0.0 and repeated values mixed in.
fn random_map(w: usize, h: usize, lo: f64, hi: f64, seed: u64) -> Grid<f32> {
    let mut rng = SplitMix64::new(seed);
    Grid::from_fn(w, h, |_, _| {
        let kind = rng.next_f64();
        let v = lo + (hi - lo) * rng.next_f64();
        match kind {
            k if k < 0.02 => f32::NAN,
            k if k < 0.03 => 0.0,
            k if k < 0.04 => -0.0,
            k if k < 0.10 => (v as f32).round(),
            _ => v as f32,
        }
    })
}

#[test]
fn reduce_matches_cpu_bit_for_bit_on_random_maps() {
    let Some(engine) = engine_or_skip() else { return };
    println!("adapter: {}", engine.adapter_name());
    let sizes = [(1, 1), (2, 2), (3, 2), (5, 1), (1, 5), (2, 7), (7, 9), (33, 17), (641, 479)];
    for (k, &(w, h)) in sizes.iter().enumerate() {
        check_levels(&engine, "random mm", &random_map(w, h, 400.0, 1500.0, k as u64), 4);
        check_levels(&engine, "random signed", &random_map(w, h, -3.0, 3.0, 50 + k as u64), 3);
        check_levels(&engine, "random tiny", &random_map(w, h, -1e-3, 1e-3, 90 + k as u64), 2);
    }
}

#[test]
fn reduce_matches_cpu_on_analytic_surfaces() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (641, 479);
    let surfaces = analytic_height_maps(w, h);
    for (name, z) in &surfaces {
        check_levels(&engine, name, z, 4);
    }
}

#[test]
fn reduce_mask_matches_cpu() {
    let Some(engine) = engine_or_skip() else { return };
    let mut rng = SplitMix64::new(3);
    for (w, h) in [(1, 1), (2, 3), (3, 2), (9, 1), (1, 9), (65, 33), (641, 479)] {
        let mask: Mask = Grid::from_fn(w, h, |_, _| rng.next_f64() < 0.6);
        let mut level = mask;
        for _ in 0..3 {
            let gpu = pyramid::reduce_mask(&engine, &level).unwrap();
            let cpu = reduce_mask(&level);
            assert_eq!(gpu, cpu, "{}x{}", level.width(), level.height());
            level = cpu;
        }
    }
}

#[test]
fn reduce_matches_cpu_on_ctu_frames_and_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let maps = ctu_depth_maps();
    for (name, depth) in &maps {
        // The raw depth (NaN holes) and the pipeline's filled height map with its garment.
        check_levels(&engine, &format!("{name} depth"), depth, 3);
        let cam = Intrinsics::default_for(depth.width(), depth.height());
        let hm = height_map(depth, None, &cam, &HeightMapParams::default()).unwrap();
        check_levels(&engine, &format!("{name} height"), &hm.height, 3);
        assert_eq!(pyramid::reduce_mask(&engine, &hm.garment).unwrap(), reduce_mask(&hm.garment));
    }
    let small = &maps[0].1;
    let big = resize_nearest(small, 1632, 2464);
    check_levels(&engine, "CTU full frame depth", &big, 3);
    // Timings for the report, not assertions (warm: pipeline built above).
    for (size, src) in [("640x480", small), ("1632x2464", &big)] {
        let runs = 3;
        let start = Instant::now();
        for _ in 0..runs {
            pyramid::reduce(&engine, src).unwrap();
        }
        let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        let start = Instant::now();
        for _ in 0..runs {
            reduce(src);
        }
        let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        println!(
            "timing reduce {size}: GPU ({}) {gpu_ms:.1} ms incl. upload and read-back, CPU twin \
             {cpu_ms:.1} ms",
            engine.adapter_name()
        );
    }
}

#[test]
fn hand_made_and_degenerate_inputs() {
    let Some(engine) = engine_or_skip() else { return };
    // kernels_ref's unit cases: an impulse and the mirror border.
    let impulse = Grid::from_vec(5, 1, vec![0.0, 0.0, 1.0, 0.0, 0.0]);
    assert_eq!(pyramid::reduce(&engine, &impulse).unwrap().data(), &[0.125, 0.375, 0.125]);
    let edge = Grid::from_vec(3, 1, vec![1.0f32, 2.0, 4.0]);
    assert_eq!(pyramid::reduce(&engine, &edge).unwrap(), reduce(&edge));
    // A constant stays exactly constant; a NaN spreads over its 5x5 footprint only.
    let flat = Grid::new(9, 7, 3.25f32);
    assert!(pyramid::reduce(&engine, &flat).unwrap().data().iter().all(|&v| v == 3.25));
    let mut hole = Grid::new(12, 12, 1.0f32);
    hole[(6, 6)] = f32::NAN;
    let gpu = pyramid::reduce(&engine, &hole).unwrap();
    assert_eq!(gpu.data().iter().filter(|v| v.is_nan()).count(), 9);
    assert_eq!(bit_mismatches(gpu.data(), reduce(&hole).data()), 0);
    // Empty inputs give empty outputs of the CPU's shape.
    for (w, h) in [(0, 0), (0, 3), (4, 0)] {
        let g = pyramid::reduce(&engine, &Grid::new(w, h, 1.0f32)).unwrap();
        assert_eq!((g.width(), g.height()), (w.div_ceil(2), h.div_ceil(2)));
        let m = pyramid::reduce_mask(&engine, &Grid::new(w, h, true)).unwrap();
        assert_eq!(m, reduce_mask(&Grid::new(w, h, true)));
    }
}
