//! finddd.wgsl against `kernels_ref::finddd::finddd_descriptors`.

use crate::support::{ctu_depth_maps, engine_or_skip, float_diff, resize_nearest, FloatDiff};
use crate::support::{MAP_ABSOLUTE, MAP_RELATIVE};
use clothsort::error::Error;
use clothsort::gpu::finddd;
use clothsort::gpu::GpuEngine;
use kernels_ref::bspline_surface::{BSplineSurface, SurfaceParams};
use kernels_ref::finddd::{finddd_descriptors, finddd_regions, FindddParams, FINDDD_BINS};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMapParams};
use kernels_ref::plane::Intrinsics;
use kernels_ref::rng::SplitMix64;
use std::time::Instant;

/// One test input: slopes (per mm) and garment mask.
struct Slopes {
    name: String,
    zx: Grid<f32>,
    zy: Grid<f32>,
    garment: Mask,
}

/// Runs both twins, prints the differences, requires the tolerance and the same regions.
fn check(engine: &GpuEngine, s: &Slopes, p: &FindddParams) -> Vec<[f32; 208]> {
    let gpu = finddd::run(engine, &s.zx, &s.zy, &s.garment, p).unwrap();
    let cpu = finddd_descriptors(&s.zx, &s.zy, &s.garment, p);
    assert_eq!(gpu.len(), cpu.len(), "{}: kept regions differ", s.name);
    let d: FloatDiff = float_diff(&gpu.concat(), &cpu.concat());
    println!(
        "{} {}x{} region {} stride {}: {} regions, {d:?}",
        s.name,
        s.zx.width(),
        s.zx.height(),
        p.region_px,
        p.stride_px,
        cpu.len()
    );
    assert_eq!(d.nan_mismatches, 0, "{}: NaN values", s.name);
    assert!(
        d.scaled <= MAP_RELATIVE,
        "{}: beyond {MAP_RELATIVE} relative / {MAP_ABSOLUTE} absolute: {d:?}",
        s.name
    );
    gpu
}

fn random_slopes(w: usize, h: usize, seed: u64) -> Slopes {
    let mut rng = SplitMix64::new(seed);
    let mut slope = move || {
        let u = rng.next_f64();
        match u {
            u if u < 0.01 => f32::NAN,
            u if u < 0.02 => 0.0,
            // Steep walls too: up to 1e3 in magnitude.
            u => (10f64.powf(rng.next_f64() * 6.0 - 3.0) * (u - 0.51).signum()) as f32,
        }
    };
    let zx = Grid::from_fn(w, h, |_, _| slope());
    let zy = Grid::from_fn(w, h, |_, _| slope());
    let garment = Grid::from_fn(w, h, |x, y| (x / 37 + y / 29) % 4 != 0);
    Slopes { name: format!("random seed {seed}"), zx, zy, garment }
}

/// Slopes of `z(x, y)` in mm with 1 px = `mm` mm, garment everywhere.
fn analytic(name: &str, w: usize, h: usize, slopes: impl Fn(f64, f64) -> (f64, f64)) -> Slopes {
    let s: Vec<(f64, f64)> = (0..w * h)
        .map(|i| slopes((i % w) as f64 - w as f64 / 2.0, (i / w) as f64 - h as f64 / 2.0))
        .collect();
    Slopes {
        name: name.into(),
        zx: Grid::from_fn(w, h, |x, y| s[y * w + x].0 as f32),
        zy: Grid::from_fn(w, h, |x, y| s[y * w + x].1 as f32),
        garment: Mask::new(w, h, true),
    }
}

/// Sum of each bin over the cells of a descriptor.
fn bin_mass(d: &[f32; 208]) -> [f64; FINDDD_BINS] {
    let mut m = [0.0; FINDDD_BINS];
    for (i, &v) in d.iter().enumerate() {
        m[i % FINDDD_BINS] += v as f64;
    }
    m
}

#[test]
fn finddd_matches_cpu_on_random_slopes() {
    let Some(engine) = engine_or_skip() else { return };
    println!("adapter: {}", engine.adapter_name());
    let dense = FindddParams {
        region_px: 16,
        stride_px: 3,
        min_garment_fraction: 0.0,
        ..Default::default()
    };
    for (seed, p) in [(1, FindddParams::default()), (2, FindddParams::robot_head()), (3, dense)] {
        check(&engine, &random_slopes(320, 240, seed), &p);
    }
}

#[test]
fn finddd_matches_cpu_on_analytic_surfaces() {
    let Some(engine) = engine_or_skip() else { return };
    let p = FindddParams::default();
    let flat = analytic("plane", 320, 240, |_, _| (0.0, 0.0));
    let tilted = analytic("tilted plane", 320, 240, |_, _| (-1.0, 0.0));
    // z = sqrt(R^2 - x^2 - y^2), R = 200 px (1 px = 1 mm).
    let cap = analytic("sphere cap", 320, 240, |x, y| {
        let z = (200.0f64 * 200.0 - x * x - y * y).sqrt();
        (-x / z, -y / z)
    });
    for (s, bin) in [(&flat, Some(12)), (&tilted, Some(8)), (&cap, None)] {
        let gpu = check(&engine, s, &p);
        assert!(!gpu.is_empty());
        // And the GPU gets the analytic answer itself.
        if let Some(bin) = bin {
            for d in &gpu {
                assert!(bin_mass(d)[bin] > 1.0 - 1e-5, "{}: {:?}", s.name, bin_mass(d));
            }
        }
    }
}

/// Height map, B-spline fit and slopes of a CTU depth frame (the pipeline's CPU chain).
fn ctu_slopes(name: &str, depth: &Grid<f32>) -> Slopes {
    let cam = Intrinsics::default_for(depth.width(), depth.height());
    let hm = height_map(depth, None, &cam, &HeightMapParams::default()).unwrap();
    let mut z: Vec<f32> = (0..depth.len())
        .filter(|&i| hm.garment.data()[i] && depth.data()[i].is_finite())
        .map(|i| depth.data()[i])
        .collect();
    let mid = z.len() / 2;
    let pixel_mm = *z.select_nth_unstable_by(mid, f32::total_cmp).1 as f64 / cam.fx;
    let fit =
        BSplineSurface::fit_weighted(&hm.height, &hm.has_data, &SurfaceParams::default()).unwrap();
    let maps = fit.maps(pixel_mm);
    Slopes { name: name.into(), zx: maps.zx, zy: maps.zy, garment: hm.garment }
}

#[test]
fn finddd_matches_cpu_on_ctu_frames() {
    let Some(engine) = engine_or_skip() else { return };
    for (name, depth) in ctu_depth_maps() {
        let s = ctu_slopes(name, &depth);
        let gpu = check(&engine, &s, &FindddParams::default());
        assert!(!gpu.is_empty(), "{name}: no region on the garment");
        check(&engine, &s, &FindddParams { min_garment_fraction: 1.0, ..Default::default() });
    }
}

/// Median of `runs` timings of `f`, in ms.
fn time_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

#[test]
fn finddd_matches_cpu_on_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let (name, small) = &ctu_depth_maps()[0];
    let vga = ctu_slopes(name, small);
    let full = ctu_slopes(name, &resize_nearest(small, 1632, 2464));
    for (s, p) in [(&vga, FindddParams::default()), (&full, FindddParams::robot_head())] {
        check(&engine, s, &p);
        let gpu_ms = time_ms(3, || {
            finddd::run(&engine, &s.zx, &s.zy, &s.garment, &p).unwrap();
        });
        let cpu_ms = time_ms(3, || {
            finddd_descriptors(&s.zx, &s.zy, &s.garment, &p);
        });
        println!(
            "timing finddd {}x{} region {}: GPU ({}) {gpu_ms:.1} ms incl. upload and read-back, \
             CPU twin {cpu_ms:.1} ms",
            s.zx.width(),
            s.zx.height(),
            p.region_px,
            engine.adapter_name()
        );
    }
}

#[test]
fn chunked_dispatches_and_selection_match() {
    let Some(engine) = engine_or_skip() else { return };
    // Regions with a garment fraction on either side of the threshold, one exactly on it.
    let mut s = random_slopes(200, 120, 9);
    s.garment = Grid::from_fn(200, 120, |x, _| x < 100);
    let p = FindddParams {
        region_px: 20,
        stride_px: 5,
        min_garment_fraction: 0.5,
        ..Default::default()
    };
    let whole = check(&engine, &s, &p);
    assert_eq!(whole.len(), finddd_regions(&s.garment, &p).len());
    // x0 = 90: 10 of 20 columns garment, exactly 0.5: kept.
    assert!(finddd_regions(&s.garment, &p).contains(&(90, 0)));
    // 50 regions per dispatch: 9 chunks over the 37 x 21 grid, the last one partial.
    let chunked = engine.with_max_chunk_pixels(208 * 50);
    let parts = finddd::run(&chunked, &s.zx, &s.zy, &s.garment, &p).unwrap();
    let bits = |v: &[[f32; 208]]| v.concat().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&whole), bits(&parts));
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let s = random_slopes(50, 40, 5);
    let p = FindddParams::default();
    let short = Grid::new(50, 39, 0.0f32);
    let e = finddd::run(&engine, &short, &s.zy, &s.garment, &p).unwrap_err();
    assert!(matches!(e, Error::Input { .. }), "{e}");
    let e = finddd::run(&engine, &s.zx, &s.zy, &Mask::new(49, 40, true), &p).unwrap_err();
    assert!(matches!(e, Error::Input { .. }), "{e}");
    for bad in [
        FindddParams { cells: 5, ..p.clone() },
        FindddParams { stride_px: 0, ..p.clone() },
        FindddParams { region_px: 2, ..p.clone() },
        FindddParams { min_garment_fraction: -0.1, ..p.clone() },
    ] {
        let e = finddd::run(&engine, &s.zx, &s.zy, &s.garment, &bad).unwrap_err();
        assert!(matches!(e, Error::Parameter { .. }), "{e}");
    }
    // Smaller than one region, and empty: no descriptors, no error.
    let tiny = random_slopes(42, 60, 6);
    assert!(finddd::run(&engine, &tiny.zx, &tiny.zy, &tiny.garment, &p).unwrap().is_empty());
    let empty = Grid::new(0, 0, 0.0f32);
    let none = finddd::run(&engine, &empty, &empty, &Mask::new(0, 0, true), &p).unwrap();
    assert!(none.is_empty());
    // One region exactly the image.
    let one = random_slopes(43, 43, 7);
    let all = FindddParams { min_garment_fraction: 0.0, ..p };
    check(&engine, &one, &all);
}
