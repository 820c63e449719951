//! bspline_surface.wgsl against `BSplineSurface::fit_weighted(..).maps(pixel_mm)`.

use crate::support::{assert_maps_close, ctu_depth_maps, engine_or_skip, resize_nearest};
use clothsort::gpu::bspline_surface;
use clothsort::gpu::GpuEngine;
use kernels_ref::bspline_surface::{BSplineSurface, SurfaceMaps, SurfaceParams};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMapParams};
use kernels_ref::plane::Intrinsics;
use kernels_ref::rng::SplitMix64;
use std::time::Instant;

/// The default spacing and the ridge stage's coarser refits (16 * 1.5^l).
const SPACINGS: [f64; 3] = [16.0, 24.0, 36.0];

fn params(spacing: f64) -> SurfaceParams {
    SurfaceParams { control_spacing_px: spacing, ..SurfaceParams::default() }
}

fn named(m: &SurfaceMaps) -> [(&'static str, &Grid<f32>); 6] {
    [("z", &m.z), ("zx", &m.zx), ("zy", &m.zy), ("zxx", &m.zxx), ("zxy", &m.zxy), ("zyy", &m.zyy)]
}

fn cpu_maps(z: &Grid<f32>, has: &Mask, p: &SurfaceParams, pixel_mm: f64) -> Option<SurfaceMaps> {
    BSplineSurface::fit_weighted(z, has, p).map(|s| s.maps(pixel_mm))
}

/// Runs both twins, prints the differences of the six maps and checks the tolerance.
fn check(
    engine: &GpuEngine,
    name: &str,
    z: &Grid<f32>,
    has: &Mask,
    p: &SurfaceParams,
    pixel_mm: f64,
) -> SurfaceMaps {
    let gpu = bspline_surface::fit(engine, z, has, p, pixel_mm).unwrap();
    let cpu = cpu_maps(z, has, p, pixel_mm);
    let (Some(gpu), Some(cpu)) = (gpu, cpu) else { panic!("{name}: one fit is None") };
    let label = format!("{name} {}x{} spacing {}", z.width(), z.height(), p.control_spacing_px);
    for ((map, g), (_, c)) in named(&gpu).into_iter().zip(named(&cpu)) {
        assert_maps_close(&format!("{label} {map}"), g.data(), c.data());
    }
    gpu
}

/// Random heights (mm) with random holes whose values are garbage (finite).
fn random_heights(w: usize, h: usize, seed: u64) -> (Grid<f32>, Mask) {
    let mut rng = SplitMix64::new(seed);
    let mut has = Mask::new(w, h, true);
    let z = Grid::from_fn(w, h, |x, y| {
        if rng.next_f64() < 0.1 {
            has[(x, y)] = false;
            return (500.0 * rng.next_f64()) as f32;
        }
        (60.0 * rng.next_f64() - 5.0) as f32
    });
    (z, has)
}

#[test]
fn surface_matches_cpu_on_random_heights_with_holes() {
    let Some(engine) = engine_or_skip() else { return };
    for (k, &spacing) in SPACINGS.iter().enumerate() {
        let (z, has) = random_heights(320, 240, k as u64);
        check(&engine, "random", &z, &has, &params(spacing), 1.39);
    }
    // Odd sizes, no fill rounds, and a frame with every pixel measured.
    let (z, has) = random_heights(53, 37, 7);
    check(
        &engine,
        "random",
        &z,
        &has,
        &SurfaceParams { control_spacing_px: 5.0, fill_iterations: 0 },
        0.7,
    );
    let (z, _) = random_heights(100, 61, 8);
    check(&engine, "all data", &z, &Mask::new(100, 61, true), &params(16.0), 1.0);
}

/// `f(x, y)` (pixels -> mm) with holes: about 5% of pixels at random plus a band of rows carry
/// no data and a garbage (finite) height.
fn with_holes(w: usize, h: usize, seed: u64, f: impl Fn(f64, f64) -> f64) -> (Grid<f32>, Mask) {
    let mut rng = SplitMix64::new(seed);
    let mut has = Mask::new(w, h, true);
    let z = Grid::from_fn(w, h, |x, y| {
        let band = (h / 3..h / 3 + 6).contains(&y) && x > w / 4 && x < w / 2;
        if band || rng.next_f64() < 0.05 {
            has[(x, y)] = false;
            return 200.0;
        }
        f(x as f64, y as f64) as f32
    });
    (z, has)
}

#[test]
fn surface_matches_cpu_on_analytic_surfaces() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h, mm) = (640usize, 480usize, 1.39);
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let plane = |x: f64, y: f64| 20.0 + 0.05 * x - 0.03 * y;
    // Degree 3 in x and in y: a cubic B-spline reproduces it exactly.
    let bicubic = |x: f64, y: f64| {
        let (u, v) = (x / w as f64, y / h as f64);
        40.0 * (1.0 + 0.5 * u - 0.7 * u * u + 0.3 * u * u * u) * (0.5 - 0.4 * v + 0.6 * v * v * v)
    };
    let cap = |x: f64, y: f64| {
        let r2 = ((x - cx) * mm).powi(2) + ((y - cy) * mm).powi(2);
        ((250.0f64 * 250.0 - r2).max(0.0).sqrt() - 190.0).max(0.0)
    };
    let cylinder = |x: f64, _: f64| {
        ((180.0f64.powi(2) - ((x - cx) * mm).powi(2)).max(0.0).sqrt() - 120.0).max(0.0)
    };
    let saddle =
        |x: f64, y: f64| 40.0 + (((x - cx) * mm).powi(2) - ((y - cy) * mm).powi(2)) / 800.0;
    let wrinkles = |x: f64, y: f64| {
        use std::f64::consts::TAU;
        20.0 + 5.0 * (TAU * x / 40.0).sin() * (TAU * y / 55.0).sin()
            + 3.0 * (TAU * (x + y) / 90.0).cos()
    };
    type Surface<'a> = (&'a str, &'a dyn Fn(f64, f64) -> f64);
    let surfaces: [Surface; 6] = [
        ("plane", &plane),
        ("bicubic", &bicubic),
        ("sphere cap", &cap),
        ("cylinder", &cylinder),
        ("saddle", &saddle),
        ("sine wrinkles", &wrinkles),
    ];
    for (k, (name, f)) in surfaces.iter().enumerate() {
        let (z, has) = with_holes(w, h, k as u64, f);
        let spacing = SPACINGS[k % 3];
        check(&engine, name, &z, &has, &params(spacing), mm);
    }
    // Without holes the GPU reproduces both exactly (up to the f32 rounding of the samples).
    for (name, f) in [("plane", &plane as &dyn Fn(f64, f64) -> f64), ("bicubic", &bicubic)] {
        let z = Grid::from_fn(w, h, |x, y| f(x as f64, y as f64) as f32);
        let all = Mask::new(w, h, true);
        let gpu = check(&engine, &format!("{name}, no holes"), &z, &all, &params(16.0), mm);
        let err = (0..w * h)
            .map(|i| (gpu.z.data()[i] as f64 - f((i % w) as f64, (i / w) as f64)).abs())
            .fold(0.0, f64::max);
        println!("{name}: max |gpu z - exact| {err:.3e}");
        assert!(err < 1e-4, "{name}: {err}");
    }
    let z = Grid::from_fn(w, h, |x, y| plane(x as f64, y as f64) as f32);
    let gpu = bspline_surface::fit(&engine, &z, &Mask::new(w, h, true), &params(16.0), mm)
        .unwrap()
        .unwrap();
    let slope = gpu.zx.data().iter().map(|&v| (v as f64 - 0.05 / mm).abs()).fold(0.0, f64::max);
    println!("plane: max |gpu zx - exact| {slope:.3e}");
    assert!(slope < 1e-6, "{slope}");
}

/// The window the pipeline fits: the garment's bounding box grown by `margin`, clipped.
fn garment_window(garment: &Mask, margin: usize) -> (usize, usize, usize, usize) {
    let (w, h) = (garment.width(), garment.height());
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for i in (0..w * h).filter(|&i| garment.data()[i]) {
        let (x, y) = (i % w, i / w);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
    }
    let (x0, y0) = (x0.saturating_sub(margin) & !1, y0.saturating_sub(margin) & !1);
    (x0, y0, (x1 + margin).min(w) - x0, (y1 + margin).min(h) - y0)
}

/// Height map, has_data, garment and pixel size (median garment depth / fx) of a depth frame.
fn heights_of(depth: &Grid<f32>) -> (Grid<f32>, Mask, Mask, f64) {
    let cam = Intrinsics::default_for(depth.width(), depth.height());
    let hm = height_map(depth, None, &cam, &HeightMapParams::default()).unwrap();
    let mut d: Vec<f32> = (0..depth.len())
        .filter(|&i| hm.garment.data()[i] && depth.data()[i].is_finite())
        .map(|i| depth.data()[i])
        .collect();
    d.sort_by(f32::total_cmp);
    let pixel_mm = d[d.len() / 2] as f64 / cam.fx;
    (hm.height, hm.has_data, hm.garment, pixel_mm)
}

#[test]
fn surface_matches_cpu_on_ctu_frames() {
    let Some(engine) = engine_or_skip() else { return };
    for (name, depth) in ctu_depth_maps() {
        let (height, has, garment, mm) = heights_of(&depth);
        for spacing in SPACINGS {
            // The window src/pipeline.rs fits (three coarsest spacings plus half a BSP patch).
            let (x0, y0, cw, ch) = garment_window(&garment, 3 * 36 + 17);
            let (z, m) = (height.crop(x0, y0, cw, ch), has.crop(x0, y0, cw, ch));
            check(&engine, &format!("{name} garment window"), &z, &m, &params(spacing), mm);
        }
        check(&engine, &format!("{name} whole frame"), &height, &has, &params(16.0), mm);
    }
}

#[test]
fn surface_matches_cpu_on_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let (_, small) = &ctu_depth_maps()[1];
    let full = resize_nearest(small, 1632, 2464);
    let (height, has, _, mm) = heights_of(&full);
    for spacing in SPACINGS {
        check(&engine, "full frame", &height, &has, &params(spacing), mm);
    }
    // A quick timing for the report, not an assertion (warm: pipelines built above).
    let (small_height, small_has, _, small_mm) = heights_of(small);
    for (z, m, mm) in [(&small_height, &small_has, small_mm), (&height, &has, mm)] {
        let p = SurfaceParams::default();
        let runs = 3;
        let start = Instant::now();
        for _ in 0..runs {
            bspline_surface::fit(&engine, z, m, &p, mm).unwrap().unwrap();
        }
        let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        let start = Instant::now();
        for _ in 0..runs {
            cpu_maps(z, m, &p, mm).unwrap();
        }
        let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        println!(
            "timing {}x{}: GPU ({}) {gpu_ms:.1} ms incl. upload and read-back of the six maps, \
             CPU twin {cpu_ms:.1} ms",
            z.width(),
            z.height(),
            engine.adapter_name()
        );
    }
}

#[test]
fn surface_bad_inputs_are_errors_or_none_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let (z, has) = random_heights(40, 30, 3);
    let e =
        bspline_surface::fit(&engine, &z, &Mask::new(40, 29, true), &params(8.0), 1.0).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Input { .. }), "{e}");
    for bad in [1.0, f64::NAN] {
        let e = bspline_surface::fit(&engine, &z, &has, &params(bad), 1.0).unwrap_err();
        assert!(matches!(e, clothsort::error::Error::Parameter { .. }), "{e}");
    }
    for bad in [0.0, -1.0, f64::INFINITY] {
        let e = bspline_surface::fit(&engine, &z, &has, &params(8.0), bad).unwrap_err();
        assert!(matches!(e, clothsort::error::Error::Parameter { .. }), "{e}");
    }
    // Too small for the spacing: None on both sides (as BSplineSurface's own test has it).
    for (w, h) in [(3, 9), (0, 0), (0, 5), (40, 3)] {
        let (z, m) = (Grid::new(w, h, 1.0f32), Mask::new(w, h, true));
        assert!(cpu_maps(&z, &m, &params(8.0), 1.0).is_none());
        assert!(
            bspline_surface::fit(&engine, &z, &m, &params(8.0), 1.0).unwrap().is_none(),
            "{w}x{h}"
        );
    }
    // The smallest accepted size, and no data at all (the fill keeps the seed's fit).
    let (z, m) = (Grid::from_fn(5, 5, |x, y| (x * y) as f32), Mask::new(5, 5, false));
    check(&engine, "5x5 without data", &z, &m, &params(8.0), 1.0);
}
