//! contours.wgsl (+ thinning.wgsl) against `contours(&laplacian(zxx, zyy), garment, p)`.

use crate::ridges::{ctu_chains, full_frame_chain, mask_differences};
use crate::support::{agreement, engine_or_skip};
use clothsort::error::Error;
use clothsort::gpu::contours;
use clothsort::gpu::GpuEngine;
use kernels_ref::bspline_surface::{BSplineSurface, SurfaceParams};
use kernels_ref::contours::{contours, laplacian, ContourParams};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::rng::SplitMix64;
use std::time::Instant;

/// Runs both twins, prints the differences and requires identical pixels.
fn check_contours(
    engine: &GpuEngine,
    name: &str,
    zxx: &Grid<f32>,
    zyy: &Grid<f32>,
    garment: &Mask,
    p: &ContourParams,
) -> Mask {
    let gpu = contours::run(engine, zxx, zyy, garment, p).unwrap();
    let cpu = contours(&laplacian(zxx, zyy), garment, p);
    let diff = mask_differences(&gpu, &cpu);
    println!(
        "{name} {}x{} (min_contrast {}): {} contour pixels (CPU {}), {diff} differ, agreement {}",
        cpu.width(),
        cpu.height(),
        p.min_contrast,
        gpu.count(),
        cpu.count(),
        agreement(gpu.data(), cpu.data())
    );
    assert_eq!(diff, 0, "{name}: contour pixels differ");
    gpu
}

/// Random second derivatives: small values of both signs with ties (|a| = |b| of opposite
/// signs), exact zeros, -0, NaN, infinities and contrasts exactly at `edge` (values of
/// order 1e-3 when `edge` is 0).
fn random_derivatives(w: usize, h: usize, edge: f32, seed: u64) -> (Grid<f32>, Grid<f32>) {
    let mut rng = SplitMix64::new(seed);
    let scale = if edge > 0.0 { edge } else { 1e-3 };
    let mut value = move || match (rng.next_f64() * 100.0) as u32 {
        0 => f32::NAN,
        1 => 0.0,
        2 => -0.0,
        3 => f32::INFINITY,
        4..=13 => [edge / 2.0, -edge / 2.0, edge, -edge][rng.below(4)],
        14..=23 => [0.25, -0.25, 0.5, -0.5][rng.below(4)] * scale * 8.0,
        _ => (rng.next_f64() * 2.0 - 1.0) as f32 * scale * 10.0,
    };
    let zxx = Grid::from_fn(w, h, |_, _| value());
    // zyy mostly 0 so that the Laplacian keeps the crafted values, sometimes a NaN of its own.
    let zyy = Grid::from_fn(w, h, |x, y| if (x * 7 + y * 13) % 97 == 0 { f32::NAN } else { 0.0 });
    (zxx, zyy)
}

#[test]
fn contours_match_cpu_on_random_maps() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (640, 480);
    let garment = Grid::from_fn(w, h, |x, y| (x / 50 + y / 40) % 4 != 0);
    for (seed, min_contrast) in [(1, 2e-3), (2, 0.0), (3, 1.0 / 3.0)] {
        let p = ContourParams { min_contrast };
        let (zxx, zyy) = random_derivatives(w, h, min_contrast as f32, seed);
        check_contours(&engine, "random", &zxx, &zyy, &garment, &p);
        check_contours(&engine, "random, whole image", &zxx, &zyy, &Mask::new(w, h, true), &p);
    }
    // Both maps random (the sum rounds), odd size.
    let mut rng = SplitMix64::new(4);
    let mut r = move || (rng.next_f64() * 2.0 - 1.0) as f32 * 0.01;
    let (zxx, zyy) = (Grid::from_fn(33, 17, |_, _| r()), Grid::from_fn(33, 17, |_, _| r()));
    check_contours(
        &engine,
        "random sum",
        &zxx,
        &zyy,
        &Mask::new(33, 17, true),
        &ContourParams::default(),
    );
    let (zxx, zyy) = random_derivatives(7, 3, 2e-3, 5);
    check_contours(
        &engine,
        "random 7x3",
        &zxx,
        &zyy,
        &Mask::new(7, 3, true),
        &ContourParams::default(),
    );
}

#[test]
fn contours_match_cpu_on_sine_wrinkles() {
    let Some(engine) = engine_or_skip() else { return };
    // h = 10 sin(2 pi x / 80) mm, 1 px = 1 mm: inflection lines at x = 40 k.
    let (w, h, a, l) = (240usize, 40usize, 10.0f64, 80.0f64);
    let tau = std::f64::consts::TAU;
    let height = Grid::from_fn(w, h, |x, _| (a * (tau * x as f64 / l).sin()) as f32);
    let everywhere = Mask::new(w, h, true);
    let fit =
        BSplineSurface::fit_weighted(&height, &everywhere, &SurfaceParams::default()).unwrap();
    let m = fit.maps(1.0);
    let c = check_contours(
        &engine,
        "sine wrinkles",
        &m.zxx,
        &m.zyy,
        &everywhere,
        &ContourParams::default(),
    );
    assert!(c.count() > 0);
    for y in 0..h {
        for x in (0..w).filter(|&x| c[(x, y)]) {
            let phase = (x as f64).rem_euclid(l / 2.0);
            assert!(
                phase.min(l / 2.0 - phase) <= 1.0,
                "contour pixel ({x}, {y}) off an inflection"
            );
        }
    }
    for line in [40usize, 80, 120, 160, 200] {
        assert!((line - 1..=line + 1).any(|x| c[(x, h / 2)]), "inflection {line}");
    }
}

#[test]
fn contours_match_cpu_on_ctu_frames() {
    let Some(engine) = engine_or_skip() else { return };
    for chain in ctu_chains() {
        let s = &chain.surface;
        for min_contrast in [2e-3, 0.0, 1e-2] {
            let p = ContourParams { min_contrast };
            check_contours(&engine, &chain.name, &s.zxx, &s.zyy, &chain.garment, &p);
        }
    }
}

#[test]
fn contours_match_cpu_on_a_full_frame_and_time_it() {
    let Some(engine) = engine_or_skip() else { return };
    let chain = full_frame_chain();
    let (s, p) = (&chain.surface, ContourParams::default());
    check_contours(&engine, &chain.name, &s.zxx, &s.zyy, &chain.garment, &p);
    let runs = 3;
    let start = Instant::now();
    for _ in 0..runs {
        contours::run(&engine, &s.zxx, &s.zyy, &chain.garment, &p).unwrap();
    }
    let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    let start = Instant::now();
    for _ in 0..runs {
        contours(&laplacian(&s.zxx, &s.zyy), &chain.garment, &p);
    }
    let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    println!(
        "timing contours 1632x2464 (incl. thinning): GPU ({}) {gpu_ms:.1} ms incl. upload and \
         read-back, CPU twin {cpu_ms:.1} ms",
        engine.adapter_name()
    );
}

#[test]
fn bad_contour_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let p = ContourParams::default();
    let (zxx, zyy) = random_derivatives(8, 4, 2e-3, 1);
    let garment = Mask::new(8, 4, true);
    let e = contours::run(&engine, &zxx, &Grid::new(8, 5, 0.0), &garment, &p).unwrap_err();
    assert!(matches!(e, Error::Input { .. }), "{e}");
    let e = contours::run(&engine, &zxx, &zyy, &Mask::new(4, 8, true), &p).unwrap_err();
    assert!(matches!(e, Error::Input { .. }), "{e}");
    for min_contrast in [-1e-3, f64::NAN, f64::INFINITY] {
        let e = contours::run(&engine, &zxx, &zyy, &garment, &ContourParams { min_contrast })
            .unwrap_err();
        assert!(matches!(e, Error::Parameter { .. }), "{e}");
    }
    let empty = Grid::new(0, 4, 0.0f32);
    assert_eq!(
        contours::run(&engine, &empty, &empty, &Mask::new(0, 4, true), &p).unwrap().len(),
        0
    );
}
