//! lbp.wgsl (with the device pyramid of pyramid.wgsl) against `lbp_features`.
//!
//! The bound is 1e-3 L1 per descriptor; with a bit-identical pyramid the counts, and so
//! the features, are expected to be identical, and the tests print whether they are. With a
//! comparison tolerance (`tolerance_mm`) or a `first_level` the features must be identical: the
//! threshold is one f32 addition on both sides.

use crate::support::{
    analytic_height_maps, ctu_depth_maps, engine_or_skip, l1, resize_nearest, HISTOGRAM_L1,
};
use clothsort::error::Error;
use clothsort::gpu::lbp;
use clothsort::gpu::GpuEngine;
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMapParams};
use kernels_ref::lbp::{lbp_bin, lbp_features, HistogramNorm, LbpParams, LBP_BINS, LBP_OFFSETS};
use kernels_ref::plane::Intrinsics;
use kernels_ref::rng::SplitMix64;
use std::time::Instant;

/// Descriptors on both sides; prints and checks the L1 distance, returns whether identical.
fn check_features(
    engine: &GpuEngine,
    name: &str,
    height: &Grid<f32>,
    garment: &Mask,
    p: &LbpParams,
) -> bool {
    let gpu = lbp::run(engine, height, garment, p).unwrap();
    let cpu = lbp_features(height, garment, p);
    assert_eq!(gpu.len(), cpu.len(), "{name}: descriptor length");
    let d = l1(&gpu, &cpu);
    let identical = gpu == cpu;
    println!(
        "{name} {}x{} levels {} from {} {:?} tolerance {} mm: L1 {d:e}, identical {identical}",
        height.width(),
        height.height(),
        p.levels,
        p.first_level,
        p.norm,
        p.tolerance_mm
    );
    assert!(d <= HISTOGRAM_L1, "{name}: descriptors differ by {d}");
    identical
}

fn params(levels: usize, norm: HistogramNorm) -> LbpParams {
    LbpParams { levels, norm, ..LbpParams::default() }
}

/// The tolerances and first levels checked beside the defaults: (tolerance_mm, first_level).
const TOLERANT: [(f32, usize); 4] = [(0.05, 0), (0.3, 0), (0.05, 1), (0.3, 1)];

fn tolerant(
    levels: usize,
    norm: HistogramNorm,
    tolerance_mm: f32,
    first_level: usize,
) -> LbpParams {
    LbpParams { levels, norm, tolerance_mm, first_level }
}

#[test]
fn every_code_goes_to_the_cpus_bin() {
    let Some(engine) = engine_or_skip() else { return };
    // One 3x3 image per code: centre 1, neighbour b = 2 when bit b is set, else 0 (or NaN for
    // every third code: a NaN neighbour clears its bit). Only the centre has a code.
    let one_level = params(1, HistogramNorm::L1);
    for code in 0..=255u8 {
        let mut g = Grid::new(3, 3, 1.0f32);
        for (bit, &(dx, dy)) in LBP_OFFSETS.iter().enumerate() {
            let set = code & (1 << bit) != 0;
            let clear = if code % 3 == 0 { f32::NAN } else { 0.0 };
            g[((1 + dx) as usize, (1 + dy) as usize)] = if set { 2.0 } else { clear };
        }
        let f = lbp::run(&engine, &g, &Mask::new(3, 3, true), &one_level).unwrap();
        let mut want = vec![0.0f32; LBP_BINS];
        want[lbp_bin(code) as usize] = 1.0;
        assert_eq!(f, want, "code {code:#04x}");
    }
    // A NaN centre compares false with everything: code 0, the flat bin.
    let mut g = Grid::new(3, 3, 9.0f32);
    g[(1, 1)] = f32::NAN;
    let f = lbp::run(&engine, &g, &Mask::new(3, 3, true), &one_level).unwrap();
    assert_eq!(f[56], 1.0);
}

#[test]
fn tolerance_codes_are_the_cpus_at_below_and_above_the_tolerance() {
    let Some(engine) = engine_or_skip() else { return };
    // kernels_ref's hand-computed grid (centre 1.0; E +0.125, SE +0.25, S +0.5, SW +1.0,
    // W +0.5, NW 0, N +0.25, NE -0.125; every sum exact in f32): bins 57, 57, 16, 21, 56.
    let rows = [[1.0f32, 1.25, 0.875], [1.5, 1.0, 1.125], [2.0, 1.5, 1.25]];
    let g = Grid::from_fn(3, 3, |x, y| rows[y][x]);
    for (t, bin) in [(0.0, 57), (0.125, 57), (0.25, 16), (0.5, 21), (1.0, 56)] {
        let f =
            lbp::run(&engine, &g, &Mask::new(3, 3, true), &tolerant(1, HistogramNorm::L1, t, 0));
        let mut want = vec![0.0f32; LBP_BINS];
        want[bin] = 1.0;
        assert_eq!(f.unwrap(), want, "t = {t}");
    }
    // The rounding of `centre + t`: 1.0f32 + 0.1f32 == 1.1f32, so an east neighbour of 1.1 is
    // not above (flat bin), and the next f32 after it is (bin 0).
    for (east, bin) in [(1.1f32, 56), (f32::from_bits(1.1f32.to_bits() + 1), 0)] {
        let mut g = Grid::new(3, 3, 0.0f32);
        g[(1, 1)] = 1.0;
        g[(2, 1)] = east;
        let f =
            lbp::run(&engine, &g, &Mask::new(3, 3, true), &tolerant(1, HistogramNorm::L1, 0.1, 0));
        assert_eq!(f.unwrap()[bin], 1.0, "east {east}");
    }
    // A NaN centre with a tolerance: still code 0.
    let mut g = Grid::new(3, 3, 9.0f32);
    g[(1, 1)] = f32::NAN;
    let f = lbp::run(&engine, &g, &Mask::new(3, 3, true), &tolerant(1, HistogramNorm::L1, 0.25, 0));
    assert_eq!(f.unwrap()[56], 1.0);
}

#[test]
fn hand_made_histogram() {
    let Some(engine) = engine_or_skip() else { return };
    // kernels_ref's 5x4 case: six interior pixels with bins 0, 56, 28, 43, 36, 35; the border
    // never counts; masked-out pixels do not either.
    let mut img = Grid::new(5, 4, 0.0f32);
    img[(1, 1)] = 5.0;
    img[(2, 1)] = 9.0;
    let mut mask = Grid::new(5, 4, true);
    let l2 = params(1, HistogramNorm::L2);
    let f = lbp::run(&engine, &img, &mask, &params(1, HistogramNorm::L1)).unwrap();
    for b in [0, 56, 28, 43, 36, 35] {
        assert_eq!(f[b], (1.0f64 / 6.0) as f32, "bin {b}");
    }
    mask[(2, 1)] = false;
    mask[(3, 2)] = false;
    assert_eq!(lbp::run(&engine, &img, &mask, &l2).unwrap(), lbp_features(&img, &mask, &l2));
    // No garment, or no interior: every level stays zero.
    let none = lbp::run(&engine, &img, &Mask::new(5, 4, false), &l2).unwrap();
    assert!(none.iter().all(|&v| v == 0.0));
    for (w, h) in [(0, 0), (2, 2), (1, 7), (7, 2)] {
        let f = lbp::run(&engine, &Grid::new(w, h, 1.0f32), &Mask::new(w, h, true), &l2);
        assert_eq!(f.unwrap(), vec![0.0; LBP_BINS], "{w}x{h}");
    }
}

/// Heights in [lo, hi) with NaN and runs of equal values (flat and NaN-neighbour codes).
fn random_height(w: usize, h: usize, lo: f64, hi: f64, seed: u64) -> Grid<f32> {
    let mut rng = SplitMix64::new(seed);
    Grid::from_fn(w, h, |_, _| match rng.next_f64() {
        k if k < 0.03 => f32::NAN,
        k if k < 0.15 => 1.0,
        _ => (lo + (hi - lo) * rng.next_f64()) as f32,
    })
}

#[test]
fn lbp_matches_cpu_on_random_maps() {
    let Some(engine) = engine_or_skip() else { return };
    println!("adapter: {}", engine.adapter_name());
    let mut rng = SplitMix64::new(77);
    let mut all_identical = true;
    for (k, &(w, h)) in [(3, 3), (4, 7), (17, 9), (64, 33), (641, 479)].iter().enumerate() {
        let height = random_height(w, h, -5.0, 5.0, k as u64);
        let garment: Mask = Grid::from_fn(w, h, |_, _| rng.next_f64() < 0.7);
        for levels in [1, 3, 4] {
            for norm in [HistogramNorm::L1, HistogramNorm::L2] {
                let p = params(levels, norm);
                all_identical &= check_features(&engine, "random", &height, &garment, &p);
            }
        }
    }
    assert!(all_identical, "with a bit-identical pyramid the descriptors should be identical");
}

/// Heights on a 0.05 mm grid (`k as f32 * 0.05`), so that many differences sit at, or one
/// rounding away from, the tolerances 0.05 and 0.3; with NaN holes.
fn quantised_height(w: usize, h: usize, seed: u64) -> Grid<f32> {
    let mut rng = SplitMix64::new(seed);
    Grid::from_fn(w, h, |_, _| match rng.next_f64() {
        k if k < 0.02 => f32::NAN,
        k => (k * 40.0).floor() as f32 * 0.05,
    })
}

#[test]
fn lbp_with_a_tolerance_and_a_first_level_is_identical_to_the_cpu() {
    let Some(engine) = engine_or_skip() else { return };
    let mut rng = SplitMix64::new(78);
    for (k, &(w, h)) in [(3, 3), (5, 6), (17, 9), (64, 33), (641, 479)].iter().enumerate() {
        let garment: Mask = Grid::from_fn(w, h, |_, _| rng.next_f64() < 0.8);
        let maps = [
            ("random", random_height(w, h, -5.0, 5.0, 100 + k as u64)),
            ("quantised", quantised_height(w, h, 200 + k as u64)),
        ];
        for (name, height) in &maps {
            for (t, first) in TOLERANT {
                for (levels, norm) in [(3, HistogramNorm::L1), (2, HistogramNorm::L2)] {
                    let p = tolerant(levels, norm, t, first);
                    assert!(check_features(&engine, name, height, &garment, &p), "{name} {p:?}");
                }
            }
        }
    }
}

#[test]
fn lbp_matches_cpu_on_analytic_surfaces() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (641, 479);
    let at =
        |x: usize, y: usize| ((x as f64 - w as f64 / 2.0) * 0.5, (y as f64 - h as f64 / 2.0) * 0.5);
    let garment = Grid::from_fn(w, h, |x, y| {
        let (u, v) = at(x, y);
        (u / 150.0).powi(2) + (v / 110.0).powi(2) <= 1.0
    });
    // Every analytic surface but the cylinder.
    let surfaces: Vec<_> =
        analytic_height_maps(w, h).into_iter().filter(|(name, _)| *name != "cylinder").collect();
    for (name, z) in &surfaces {
        assert!(check_features(&engine, name, z, &garment, &LbpParams::default()));
    }
}

#[test]
fn lbp_matches_cpu_on_ctu_frames_and_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let p = LbpParams::default();
    let mut frames = Vec::new();
    for (name, depth) in ctu_depth_maps() {
        let cam = Intrinsics::default_for(depth.width(), depth.height());
        let hm = height_map(&depth, None, &cam, &HeightMapParams::default()).unwrap();
        // The pipeline's input (filled height map, garment) and the raw depth with its holes.
        check_features(&engine, name, &hm.height, &hm.garment, &p);
        let valid = depth.map(|d| d.is_finite());
        let l2 = params(4, HistogramNorm::L2);
        check_features(&engine, &format!("{name} raw depth"), &depth, &valid, &l2);
        for (t, first) in TOLERANT {
            let p = tolerant(3, HistogramNorm::L1, t, first);
            assert!(check_features(&engine, name, &hm.height, &hm.garment, &p), "{name} {p:?}");
            let raw = format!("{name} raw depth");
            let p = tolerant(4, HistogramNorm::L2, t, first);
            assert!(check_features(&engine, &raw, &depth, &valid, &p), "{raw} {p:?}");
        }
        frames.push((hm.height, hm.garment));
    }
    let (height, garment) = &frames[0];
    let big = resize_nearest(height, 1632, 2464);
    let big_garment = Grid::from_fn(1632, 2464, |x, y| garment[(x * 640 / 1632, y * 480 / 2464)]);
    check_features(&engine, "CTU full frame", &big, &big_garment, &p);
    // Timings for the report, not assertions (warm: pipelines built above).
    for (size, height, garment) in [("640x480", height, garment), ("1632x2464", &big, &big_garment)]
    {
        let runs = 3;
        let start = Instant::now();
        for _ in 0..runs {
            lbp::run(&engine, height, garment, &p).unwrap();
        }
        let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        let start = Instant::now();
        for _ in 0..runs {
            lbp_features(height, garment, &p);
        }
        let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        println!(
            "timing lbp_features {size} (3 levels): GPU ({}) {gpu_ms:.1} ms incl. upload and \
             read-back, CPU twin {cpu_ms:.1} ms",
            engine.adapter_name()
        );
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let height = Grid::new(8, 6, 1.0f32);
    let e = lbp::run(&engine, &height, &Mask::new(6, 8, true), &LbpParams::default()).unwrap_err();
    assert!(matches!(e, Error::Input { .. }), "{e}");
    for levels in [0, 9] {
        let e =
            lbp::run(&engine, &height, &Mask::new(8, 6, true), &params(levels, HistogramNorm::L1))
                .unwrap_err();
        assert!(matches!(e, Error::Parameter { .. }), "{e}");
    }
    for (t, first) in [(-0.5, 0), (f32::NAN, 0), (f32::INFINITY, 0), (0.05, 6)] {
        let p = tolerant(3, HistogramNorm::L1, t, first);
        let e = lbp::run(&engine, &height, &Mask::new(8, 6, true), &p).unwrap_err();
        assert!(matches!(e, Error::Parameter { .. }), "{p:?}: {e}");
    }
}
