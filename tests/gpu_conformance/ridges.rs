//! ridges.wgsl (+ thinning.wgsl) against `ridge_candidates` and `ridges`; also the CPU chain
//! that gives the other topology modules their realistic inputs from the CTU frames.

use crate::support::{agreement, ctu_depth_maps, engine_or_skip, resize_nearest};
use clothsort::error::Error;
use clothsort::gpu::ridges;
use clothsort::gpu::GpuEngine;
use kernels_ref::bspline_surface::{BSplineSurface, SurfaceMaps, SurfaceParams};
use kernels_ref::curvature::curvature_maps;
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMapParams};
use kernels_ref::plane::Intrinsics;
use kernels_ref::ridges::{coarse_level_k2, ridge_candidates, ridges, RidgeParams};
use kernels_ref::rng::SplitMix64;
use kernels_ref::shape_index::{filtered_classes, shape_index_maps, ShapeIndexParams};
use std::sync::OnceLock;
use std::time::Instant;

/// What the CPU pipeline holds when it reaches the topology stages, for one frame.
pub struct Chain {
    pub name: String,
    /// The height map (mm, holes filled) and where it is measured.
    pub height: Grid<f32>,
    pub has_data: Mask,
    pub garment: Mask,
    pub surface: SurfaceMaps,
    pub classes: Grid<u8>,
    pub candidates: Mask,
    /// k2 of level 0 (the frame's fit) and of the coarser levels.
    pub k2_levels: Vec<Grid<f32>>,
}

/// The CPU chain of src/pipeline.rs (height map, B-spline fit, curvature, shape index,
/// majority filter, ridge candidates, coarse levels) on a whole frame, default parameters.
pub fn cpu_chain(name: &str, depth: &Grid<f32>) -> Chain {
    let (w, h) = (depth.width(), depth.height());
    let cam = Intrinsics::default_for(w, h);
    let hm = height_map(depth, None, &cam, &HeightMapParams::default()).expect("height map");
    // The pipeline's pixel footprint: median garment depth / fx.
    let mut z: Vec<f32> = depth
        .data()
        .iter()
        .zip(hm.garment.data())
        .filter(|(d, g)| **g && d.is_finite())
        .map(|(d, _)| *d)
        .collect();
    let mid = z.len() / 2;
    let pixel_mm = *z.select_nth_unstable_by(mid, f32::total_cmp).1 as f64 / cam.fx;
    let sp = SurfaceParams::default();
    let (si, rp) = (ShapeIndexParams::default(), RidgeParams::default());
    let fit = BSplineSurface::fit_weighted(&hm.height, &hm.has_data, &sp).expect("fit");
    let surface = fit.maps(pixel_mm);
    let (k1, k2) = curvature_maps(&surface, &hm.garment);
    let (_, raw) = shape_index_maps(&k1, &k2, &hm.garment, si.planar_tolerance);
    let classes = filtered_classes(&raw, &si);
    let candidates = ridge_candidates(&classes, &hm.garment, &rp);
    let mut k2_levels = vec![k2];
    k2_levels.extend(coarse_level_k2(&hm.height, &hm.has_data, &candidates, &sp, &rp, pixel_mm));
    Chain {
        name: name.into(),
        height: hm.height,
        has_data: hm.has_data,
        garment: hm.garment,
        surface,
        classes,
        candidates,
        k2_levels,
    }
}

/// The chains of the three CTU frames (640x480), computed once for all tests.
pub fn ctu_chains() -> &'static [Chain] {
    static CHAINS: OnceLock<Vec<Chain>> = OnceLock::new();
    CHAINS.get_or_init(|| ctu_depth_maps().iter().map(|(n, d)| cpu_chain(n, d)).collect())
}

/// The chain of the first CTU frame scaled to a full 1632x2464 frame, computed once.
pub fn full_frame_chain() -> &'static Chain {
    static CHAIN: OnceLock<Chain> = OnceLock::new();
    CHAIN.get_or_init(|| {
        let (name, depth) = &ctu_depth_maps()[0];
        cpu_chain(&format!("{name} 1632x2464"), &resize_nearest(depth, 1632, 2464))
    })
}

/// The ridge mask before thinning, as `ridges` builds it.
pub fn strong_ridges_cpu(k2_levels: &[Grid<f32>], candidates: &Mask, p: &RidgeParams) -> Mask {
    Grid::from_fn(candidates.width(), candidates.height(), |x, y| {
        candidates[(x, y)]
            && k2_levels.iter().zip(&p.thresholds).any(|(k2, &t)| (-k2[(x, y)] as f64) > t)
    })
}

/// Pixels that differ between two masks.
pub fn mask_differences(gpu: &Mask, cpu: &Mask) -> usize {
    gpu.data().iter().zip(cpu.data()).filter(|(g, c)| g != c).count()
}

/// Runs both twins of `ridges`, prints the differences and requires identical pixels.
fn check_ridges(
    engine: &GpuEngine,
    name: &str,
    levels: &[Grid<f32>],
    candidates: &Mask,
    p: &RidgeParams,
) {
    let gpu = ridges::run(engine, levels, candidates, p).unwrap();
    let cpu = ridges(levels, candidates, p);
    let diff = mask_differences(&gpu, &cpu);
    println!(
        "{name} {}x{}, {} levels: {} ridge pixels (CPU {}), {diff} differ, agreement {}",
        cpu.width(),
        cpu.height(),
        levels.len(),
        gpu.count(),
        cpu.count(),
        agreement(gpu.data(), cpu.data())
    );
    assert_eq!(diff, 0, "{name}: ridge pixels differ");
}

/// Random k2 around the thresholds, with NaN, exact zeros, -0, infinities and values one
/// f32 step either side of each threshold (where the f64 comparison decides).
fn random_levels(w: usize, h: usize, p: &RidgeParams, seed: u64) -> Vec<Grid<f32>> {
    let mut rng = SplitMix64::new(seed);
    p.thresholds
        .iter()
        .map(|&t| {
            let edge = -(t as f32);
            Grid::from_fn(w, h, |_, _| match (rng.next_f64() * 100.0) as u32 {
                0 => f32::NAN,
                1 => 0.0,
                2 => -0.0,
                3 => f32::NEG_INFINITY,
                4 => f32::INFINITY,
                5..=9 => edge,
                10..=14 => f32::from_bits(edge.to_bits() + 1),
                15..=19 => f32::from_bits(edge.to_bits() - 1),
                _ => (rng.next_f64() * 0.12 - 0.08) as f32,
            })
        })
        .collect()
}

#[test]
fn ridges_match_cpu_on_random_levels() {
    let Some(engine) = engine_or_skip() else { return };
    println!("adapter: {}", engine.adapter_name());
    let (w, h) = (640, 480);
    let p = RidgeParams::default();
    let mut rng = SplitMix64::new(3);
    let classes = Grid::from_fn(w, h, |_, _| (rng.next_f64() * 10.0) as u8);
    let garment = Grid::from_fn(w, h, |x, y| (x / 40 + y / 30) % 5 != 0);
    let gpu = ridges::candidates(&engine, &classes, &garment, &p).unwrap();
    let cpu = ridge_candidates(&classes, &garment, &p);
    println!("random candidates: {} differ of {}", mask_differences(&gpu, &cpu), cpu.count());
    assert_eq!(gpu, cpu);
    let levels = random_levels(w, h, &p, 5);
    // Every candidate: the thresholds alone decide.
    let everywhere = Mask::new(w, h, true);
    for n in 0..=levels.len() {
        check_ridges(&engine, "random, all candidates", &levels[..n], &everywhere, &p);
    }
    check_ridges(&engine, "random", &levels, &cpu, &p);
    // Six levels, odd thresholds, other classes.
    let p6 = RidgeParams {
        thresholds: vec![0.0, 1.0 / 3.0, 0.01, 1e-3, 0.07, 0.045],
        scale_factor: 1.2,
        classes: vec![1, 5, 9],
    };
    let levels6 = random_levels(w, h, &p6, 8);
    let candidates6 = ridge_candidates(&classes, &garment, &p6);
    assert_eq!(ridges::candidates(&engine, &classes, &garment, &p6).unwrap(), candidates6);
    check_ridges(&engine, "random, 6 levels", &levels6, &candidates6, &p6);
    // Odd size, smaller than a workgroup.
    let small = random_levels(7, 3, &p, 9);
    check_ridges(&engine, "random 7x3", &small, &Mask::new(7, 3, true), &p);
}

#[test]
fn ridges_match_cpu_on_sine_wrinkles() {
    let Some(engine) = engine_or_skip() else { return };
    // As kernels_ref's unit test: h = 10 sin(2 pi x / 80) mm, 1 px = 1 mm, crests at
    // x = 20 + 80 k; 8 px control spacing so every level resolves the wavelength.
    let (w, h, a, l) = (240usize, 80usize, 10.0f64, 80.0f64);
    let tau = std::f64::consts::TAU;
    let height = Grid::from_fn(w, h, |x, _| (a * (tau * x as f64 / l).sin()) as f32);
    let everywhere = Mask::new(w, h, true);
    let sp = SurfaceParams { control_spacing_px: 8.0, ..SurfaceParams::default() };
    let rp = RidgeParams::default();
    let fit = BSplineSurface::fit_weighted(&height, &everywhere, &sp).unwrap();
    let (k1, k2) = curvature_maps(&fit.maps(1.0), &everywhere);
    let (_, classes) = shape_index_maps(&k1, &k2, &everywhere, 0.0);
    let candidates = ridges::candidates(&engine, &classes, &everywhere, &rp).unwrap();
    assert_eq!(candidates, ridge_candidates(&classes, &everywhere, &rp));
    let mut levels = vec![k2];
    levels.extend(coarse_level_k2(&height, &everywhere, &candidates, &sp, &rp, 1.0));
    assert_eq!(levels.len(), 3);
    check_ridges(&engine, "sine wrinkles", &levels, &candidates, &rp);
    let r = ridges::run(&engine, &levels, &candidates, &rp).unwrap();
    for crest in [20usize, 100, 180] {
        for y in 20..h - 20 {
            assert!((crest - 1..=crest + 1).any(|x| r[(x, y)]), "crest {crest} row {y}");
        }
    }
    for y in 20..h - 20 {
        for x in (0..w).filter(|&x| r[(x, y)]) {
            let phase = (x as f64 - l / 4.0).rem_euclid(l);
            assert!(phase.min(l - phase) <= 1.0, "ridge pixel ({x}, {y}) off a crest");
        }
    }
}

#[test]
fn ridges_match_cpu_on_ctu_frames() {
    let Some(engine) = engine_or_skip() else { return };
    let p = RidgeParams::default();
    for chain in ctu_chains() {
        let gpu = ridges::candidates(&engine, &chain.classes, &chain.garment, &p).unwrap();
        assert_eq!(gpu, chain.candidates, "{}: candidates differ", chain.name);
        check_ridges(&engine, &chain.name, &chain.k2_levels, &chain.candidates, &p);
        // A level dropped (too coarse for the image), as coarse_level_k2 may.
        check_ridges(&engine, &chain.name, &chain.k2_levels[..1], &chain.candidates, &p);
    }
}

#[test]
fn ridges_match_cpu_on_a_full_frame_and_time_it() {
    let Some(engine) = engine_or_skip() else { return };
    let p = RidgeParams::default();
    let chain = full_frame_chain();
    assert_eq!(
        ridges::candidates(&engine, &chain.classes, &chain.garment, &p).unwrap(),
        chain.candidates
    );
    check_ridges(&engine, &chain.name, &chain.k2_levels, &chain.candidates, &p);
    let runs = 3;
    let start = Instant::now();
    for _ in 0..runs {
        ridges::run(&engine, &chain.k2_levels, &chain.candidates, &p).unwrap();
    }
    let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    let start = Instant::now();
    for _ in 0..runs {
        ridges(&chain.k2_levels, &chain.candidates, &p);
    }
    let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    println!(
        "timing ridges 1632x2464 (3 levels + thinning): GPU ({}) {gpu_ms:.1} ms incl. upload and \
         read-back, CPU twin {cpu_ms:.1} ms",
        engine.adapter_name()
    );
}

#[test]
fn bad_ridge_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let p = RidgeParams::default();
    let (w, h) = (8, 4);
    let levels = random_levels(w, h, &p, 1);
    let candidates = Mask::new(w, h, true);
    let input = |e: Error| assert!(matches!(e, Error::Input { .. }), "{e}");
    let parameter = |e: Error| assert!(matches!(e, Error::Parameter { .. }), "{e}");
    // A level of the wrong size, more levels than thresholds.
    let mut wrong = levels.clone();
    wrong[1] = Grid::new(w, h + 1, 0.0);
    input(ridges::run(&engine, &wrong, &candidates, &p).unwrap_err());
    let mut four = levels.clone();
    four.push(levels[0].clone());
    input(ridges::run(&engine, &four, &candidates, &p).unwrap_err());
    // Classes and garment of different sizes.
    let classes = Grid::new(w, h, 7u8);
    input(ridges::candidates(&engine, &classes, &Mask::new(w + 1, h, true), &p).unwrap_err());
    // Bad parameters.
    for bad in [
        RidgeParams { thresholds: vec![], ..p.clone() },
        RidgeParams { thresholds: vec![0.03, -1.0], ..p.clone() },
        RidgeParams { thresholds: vec![f64::NAN], ..p.clone() },
        RidgeParams { classes: vec![0], ..p.clone() },
        RidgeParams { scale_factor: 0.5, ..p.clone() },
    ] {
        parameter(ridges::run(&engine, &levels[..1], &candidates, &bad).unwrap_err());
        parameter(ridges::candidates(&engine, &classes, &candidates, &bad).unwrap_err());
    }
    // Empty images are fine.
    assert_eq!(
        ridges::run(&engine, &[Grid::new(0, 3, 0.0)], &Mask::new(0, 3, true), &p).unwrap().len(),
        0
    );
    let empty =
        ridges::candidates(&engine, &Grid::new(5, 0, 7), &Mask::new(5, 0, true), &p).unwrap();
    assert_eq!((empty.width(), empty.height()), (5, 0));
}
