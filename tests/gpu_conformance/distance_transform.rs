//! distance_transform.wgsl against `kernels_ref::distance_transform`: the nearest feature index
//! of every pixel must be identical (ties included), on random, thin, real and huge masks.

use crate::ridges::{ctu_chains, full_frame_chain, Chain};
use crate::support::engine_or_skip;
use clothsort::error::Error;
use clothsort::gpu::distance_transform;
use clothsort::gpu::GpuEngine;
use kernels_ref::contours::{contours, laplacian, ContourParams};
use kernels_ref::distance_transform::{nearest_feature, nearest_feature_for};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::ridges::{ridges, RidgeParams};
use kernels_ref::rng::SplitMix64;
use kernels_ref::thinning::thin;
use std::time::Instant;

/// Runs both twins of `nearest_feature_for` and requires every pixel's index to be identical
/// (not only query pixels: the CPU's values inside the box and u32::MAX outside it too).
fn check_for(engine: &GpuEngine, name: &str, features: &Mask, queries: &Mask, quiet: bool) {
    let gpu = distance_transform::nearest_feature_for(engine, features, queries).unwrap();
    let cpu = nearest_feature_for(features, queries);
    assert!(gpu.same_shape(&cpu), "{name}: shape");
    let differ = gpu.data().iter().zip(cpu.data()).filter(|(g, c)| g != c).count();
    let query_px = queries.count();
    let query_differ =
        (0..gpu.len()).filter(|&i| queries.data()[i] && gpu.data()[i] != cpu.data()[i]).count();
    if !quiet || differ > 0 {
        println!(
            "{name} {}x{}: {} features, {query_px} queries, {query_differ} query pixels differ \
             ({:.4}% agree), {differ} of all pixels differ",
            features.width(),
            features.height(),
            features.count(),
            100.0 * (query_px - query_differ) as f64 / query_px.max(1) as f64
        );
    }
    assert_eq!(differ, 0, "{name}: nearest feature indices differ");
}

/// Runs both twins of `nearest_feature` (whole image, with dist2).
fn check_full(engine: &GpuEngine, name: &str, features: &Mask) {
    let gpu = distance_transform::nearest_feature(engine, features).unwrap();
    let cpu = nearest_feature(features);
    assert_eq!(gpu.nearest.data(), cpu.nearest.data(), "{name}: nearest");
    assert_eq!(gpu.dist2.data(), cpu.dist2.data(), "{name}: dist2");
}

fn random_mask(rng: &mut SplitMix64, w: usize, h: usize, density: f64) -> Mask {
    Mask::from_fn(w, h, |_, _| rng.next_f64() < density)
}

/// Unions of discs and rectangles (ridge / contour bands before thinning).
fn blobs(rng: &mut SplitMix64, w: usize, h: usize) -> Mask {
    let shapes: Vec<_> = (0..1 + rng.below(6))
        .map(|_| (rng.below(w), rng.below(h), 1 + rng.below(w / 3 + 1), 1 + rng.below(h / 3 + 1)))
        .collect();
    let disc = rng.below(2) == 0;
    Mask::from_fn(w, h, |x, y| {
        shapes.iter().any(|&(cx, cy, a, b)| {
            let (dx, dy) = (x.abs_diff(cx), y.abs_diff(cy));
            if disc {
                (dx * dx * b * b + dy * dy * a * a) <= a * a * b * b
            } else {
                dx <= a && dy <= b
            }
        })
    })
}

#[test]
fn nearest_feature_matches_cpu_on_random_masks() {
    let Some(engine) = engine_or_skip() else { return };
    let mut rng = SplitMix64::new(0xd157);
    let mut cases = 0;
    for density in [0.0, 0.0005, 0.01, 0.1, 0.5, 0.95, 1.0] {
        for _ in 0..6 {
            let (w, h) = (1 + rng.below(90), 1 + rng.below(90));
            let f = random_mask(&mut rng, w, h, density);
            let q_density = [0.0, 0.05, 0.3, 1.0][rng.below(4)];
            let q = random_mask(&mut rng, w, h, q_density);
            check_for(&engine, &format!("random p={density}"), &f, &q, true);
            check_full(&engine, "random full", &f);
            cases += 1;
        }
    }
    // Odd sizes: one row, one column, one pixel.
    for (w, h) in [(1, 1), (1, 300), (300, 1), (2, 517), (517, 2)] {
        for density in [0.0, 0.01, 0.3] {
            let f = random_mask(&mut rng, w, h, density);
            let q = random_mask(&mut rng, w, h, 0.2);
            check_for(&engine, &format!("{w}x{h} p={density}"), &f, &q, true);
            check_full(&engine, "odd size full", &f);
            cases += 1;
        }
    }
    println!("random and odd-size masks: {cases} cases, all indices identical");
}

#[test]
fn nearest_feature_matches_cpu_on_ties_and_corner_cases() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (41, 37);
    let all = Mask::new(w, h, true);
    let none = Mask::new(w, h, false);
    check_for(&engine, "no features", &none, &all, false);
    check_for(&engine, "no queries, no features", &none, &none, false);
    check_for(&engine, "all features", &all, &all, false);
    check_full(&engine, "empty full", &none);
    // One pixel; queries elsewhere (the box spans both masks).
    let mut one = none.clone();
    one[(30, 5)] = true;
    let mut q = none.clone();
    q[(2, 33)] = true;
    check_for(&engine, "one pixel", &one, &q, false);
    check_for(&engine, "one pixel, queries everywhere", &one, &all, false);
    // Equal distances: symmetric pairs in a row, a column, a diagonal; a regular lattice
    // (every pixel between lattice points has several nearest features).
    let mut pairs = none.clone();
    for (a, b) in [((5, 10), (15, 10)), ((20, 2), (20, 22)), ((30, 20), (36, 26))] {
        pairs[a] = true;
        pairs[b] = true;
    }
    check_for(&engine, "tied pairs", &pairs, &all, false);
    check_full(&engine, "tied pairs full", &pairs);
    let lattice = Mask::from_fn(w, h, |x, y| x % 6 == 1 && y % 4 == 3);
    check_for(&engine, "lattice", &lattice, &all, false);
    let ring = Mask::from_fn(w, h, |x, y| {
        let d2 = (x as i64 - 20).pow(2) + (y as i64 - 18).pow(2);
        (144..=160).contains(&d2)
    });
    check_for(&engine, "ring (centre tied)", &ring, &all, false);
    // Features only in the corners: long parabolas, big envelopes of few entries.
    let corners = Mask::from_fn(w, h, |x, y| (x == 0 || x == w - 1) && (y == 0 || y == h - 1));
    check_for(&engine, "corners", &corners, &all, false);
}

#[test]
fn nearest_feature_matches_cpu_on_wide_sparse_masks() {
    // Few features far apart on long sides: the envelope's cross products exceed 2^31 (the
    // shader's two-limb products must get them right, a plain i32 product would wrap).
    let Some(engine) = engine_or_skip() else { return };
    let mut rng = SplitMix64::new(4242);
    let cases = [(8192, 64, 30), (64, 8192, 30), (8192, 16, 6), (2900, 2900, 40), (8192, 2, 4)];
    for (w, h, n) in cases {
        let mut f = Mask::new(w, h, false);
        for _ in 0..n {
            f[(rng.below(w), rng.below(h))] = true;
        }
        let q = random_mask(&mut rng, w, h, 0.05);
        check_for(&engine, "wide sparse", &f, &q, false);
        check_full(&engine, "wide sparse full", &f);
    }
    // The longest sides a software adapter takes, with features in most columns (the most
    // loop iterations per invocation: lavapipe caps them).
    for (w, h) in [(8192, 3), (3, 8192)] {
        let f = random_mask(&mut rng, w, h, 0.5);
        check_for(&engine, "long dense", &f, &Mask::new(w, h, true), false);
    }
}

#[test]
fn nearest_feature_matches_cpu_on_thin_curves() {
    let Some(engine) = engine_or_skip() else { return };
    let mut rng = SplitMix64::new(77);
    for i in 0..12 {
        let (w, h) = (20 + rng.below(160), 20 + rng.below(160));
        let contour = thin(&blobs(&mut rng, w, h));
        let ridge = thin(&blobs(&mut rng, w, h));
        check_for(&engine, &format!("thin curves {i}"), &contour, &ridge, i > 2);
        check_full(&engine, "thin curves full", &contour);
    }
}

/// The TSD stage's masks of a frame: the contour and ridge maps of the CPU pipeline.
fn tsd_masks(chain: &Chain) -> (Mask, Mask) {
    let s = &chain.surface;
    let contour = contours(&laplacian(&s.zxx, &s.zyy), &chain.garment, &ContourParams::default());
    let ridge = ridges(&chain.k2_levels, &chain.candidates, &RidgeParams::default());
    (contour, ridge)
}

#[test]
fn nearest_feature_matches_cpu_on_ctu_frames() {
    let Some(engine) = engine_or_skip() else { return };
    for chain in ctu_chains() {
        let (contour, ridge) = tsd_masks(chain);
        check_for(&engine, &chain.name, &contour, &ridge, false);
        check_full(&engine, &chain.name, &contour);
    }
}

/// Milliseconds per call of `f`, averaged over `runs`.
fn time_ms<T>(runs: usize, mut f: impl FnMut() -> T) -> f64 {
    let start = Instant::now();
    for _ in 0..runs {
        std::hint::black_box(f());
    }
    start.elapsed().as_secs_f64() * 1e3 / runs as f64
}

#[test]
fn nearest_feature_matches_cpu_on_a_full_frame_and_time_it() {
    let Some(engine) = engine_or_skip() else { return };
    let chain = full_frame_chain();
    let (contour, ridge) = tsd_masks(chain);
    check_for(&engine, &chain.name, &contour, &ridge, false);
    let runs = 3;
    let gpu_ms = time_ms(runs, || {
        distance_transform::nearest_feature_for(&engine, &contour, &ridge).unwrap()
    });
    let cpu_ms = time_ms(runs, || nearest_feature_for(&contour, &ridge));
    println!(
        "timing nearest_feature_for 1632x2464: GPU ({}) {gpu_ms:.1} ms incl. upload and \
         read-back, CPU twin {cpu_ms:.1} ms",
        engine.adapter_name()
    );
    let (contour, ridge) = tsd_masks(&ctu_chains()[0]);
    let gpu_ms = time_ms(runs, || {
        distance_transform::nearest_feature_for(&engine, &contour, &ridge).unwrap()
    });
    let cpu_ms = time_ms(runs, || nearest_feature_for(&contour, &ridge));
    println!(
        "timing nearest_feature_for 640x480: GPU ({}) {gpu_ms:.1} ms incl. upload and \
         read-back, CPU twin {cpu_ms:.1} ms",
        engine.adapter_name()
    );
}

#[test]
fn bad_distance_transform_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let e = distance_transform::nearest_feature_for(
        &engine,
        &Mask::new(8, 4, true),
        &Mask::new(8, 5, true),
    );
    assert!(matches!(e, Err(Error::Input { .. })), "{e:?}");
    let e = distance_transform::nearest_feature_for(
        &engine,
        &Mask::new(8, 4, true),
        &Mask::new(4, 8, true),
    );
    assert!(matches!(e, Err(Error::Input { .. })), "{e:?}");
    // Empty images give empty results, as on the CPU.
    for (w, h) in [(0, 0), (0, 5), (5, 0)] {
        let out = distance_transform::nearest_feature_for(
            &engine,
            &Mask::new(w, h, false),
            &Mask::new(w, h, false),
        );
        assert_eq!(out.unwrap(), Grid::new(w, h, u32::MAX));
        let full = distance_transform::nearest_feature(&engine, &Mask::new(w, h, false)).unwrap();
        assert_eq!(full, nearest_feature(&Mask::new(w, h, false)));
    }
    // Too long a side for the shader's exact i32 arithmetic: Limits, not a wrong answer.
    let e = distance_transform::nearest_feature(&engine, &Mask::new(20000, 1, true)).unwrap_err();
    assert!(matches!(e, Error::Limits { .. }), "{e}");
    if engine.is_software() {
        let m = Mask::new(1, 8193, true);
        let e = distance_transform::nearest_feature_for(&engine, &m, &m).unwrap_err();
        assert!(matches!(e, Error::Limits { .. }), "{e}");
    }
}
