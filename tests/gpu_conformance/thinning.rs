//! thinning.wgsl (Guo-Hall on the device, 2x2 cleanup on the host) against
//! `kernels_ref::thinning::thin`: identical pixels required. Also times thinning and the
//! distance transform of the TSD stage on realistic masks, for the CPU/GPU decision.

use crate::ridges::{ctu_chains, full_frame_chain, mask_differences, strong_ridges_cpu, Chain};
use crate::support::engine_or_skip;
use clothsort::gpu::thinning;
use clothsort::gpu::GpuEngine;
use kernels_ref::contours::{laplacian, zero_crossings, ContourParams};
use kernels_ref::distance_transform::nearest_feature_for;
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::ridges::RidgeParams;
use kernels_ref::rng::SplitMix64;
use kernels_ref::thinning::thin;
use std::time::Instant;

/// Thins on both sides and requires identical pixels; prints the counts unless `quiet`.
fn check_thin(engine: &GpuEngine, name: &str, mask: &Mask, quiet: bool) {
    let gpu = thinning::run(engine, mask).unwrap();
    let cpu = thin(mask);
    let diff = mask_differences(&gpu, &cpu);
    if !quiet || diff > 0 {
        println!(
            "{name} {}x{}: {} set -> {} thinned (CPU {}), {diff} differ",
            mask.width(),
            mask.height(),
            mask.count(),
            gpu.count(),
            cpu.count()
        );
    }
    assert_eq!(diff, 0, "{name}: thinned pixels differ");
}

/// The unthinned ridge and contour masks of a frame, as `ridges` and `contours` thin them.
fn unthinned(chain: &Chain) -> (Mask, Mask) {
    let ridge = strong_ridges_cpu(&chain.k2_levels, &chain.candidates, &RidgeParams::default());
    let lap = laplacian(&chain.surface.zxx, &chain.surface.zyy);
    let z = zero_crossings(&lap, ContourParams::default().min_contrast);
    let contour = Grid::from_fn(z.width(), z.height(), |x, y| z[(x, y)] && chain.garment[(x, y)]);
    (ridge, contour)
}

/// Unions of rectangles and discs plus salt noise (kernels_ref's proptest shapes).
fn random_blobs(rng: &mut SplitMix64, max_side: usize) -> Mask {
    let (w, h) = (1 + rng.below(max_side), 1 + rng.below(max_side));
    let shapes: Vec<_> = (0..rng.below(5))
        .map(|_| {
            (
                rng.below(w),
                rng.below(h),
                rng.below(w / 2 + 1),
                rng.below(h / 2 + 1),
                rng.below(2) == 0,
            )
        })
        .collect();
    let noise = rng.next_f64() * 0.4;
    Mask::from_fn(w, h, |x, y| {
        rng.next_f64() < noise
            || shapes.iter().any(|&(cx, cy, a, b, disc)| {
                let (dx, dy) = (x.abs_diff(cx), y.abs_diff(cy));
                if disc {
                    dx * dx + dy * dy <= a * a
                } else {
                    dx <= a && dy <= b
                }
            })
    })
}

#[test]
fn thinning_matches_cpu_on_random_masks() {
    let Some(engine) = engine_or_skip() else { return };
    let mut rng = SplitMix64::new(17);
    for case in 0..300 {
        let max_side = if case < 200 { 16 } else { 70 };
        check_thin(&engine, &format!("blobs {case}"), &random_blobs(&mut rng, max_side), true);
    }
    println!("300 random blob masks: identical");
    for density in [0.1, 0.3, 0.5, 0.7, 0.9] {
        let mask = Grid::from_fn(640, 480, |_, _| rng.next_f64() < density);
        check_thin(&engine, &format!("noise {density}"), &mask, false);
    }
}

#[test]
fn thinning_matches_cpu_on_shapes() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (640, 480);
    // Thick shapes: many Guo-Hall iterations (several batches), borders of the image.
    check_thin(&engine, "full image", &Mask::new(w, h, true), false);
    let disc =
        Mask::from_fn(w, h, |x, y| x.abs_diff(320).pow(2) + y.abs_diff(240).pow(2) <= 200 * 200);
    check_thin(&engine, "disc", &disc, false);
    let bars = Mask::from_fn(w, h, |x, y| (x / 9) % 3 == 0 || (y % 37) < 4);
    check_thin(&engine, "bars", &bars, false);
    // Crossing one-pixel diagonals: one full 2x2 block without a simple pixel per tile, more
    // blocks than the device lists (16384), so the host cleans the whole mask.
    let lattice = Mask::from_fn(780, 780, |x, y| (x % 6 == y % 6) || (x % 6 + y % 6 == 5));
    check_thin(&engine, "crossing diagonals", &lattice, false);
    let few = Mask::from_fn(60, 60, |x, y| (x % 6 == y % 6) || (x % 6 + y % 6 == 5));
    check_thin(&engine, "crossing diagonals, few", &few, false);
    for (cw, ch) in [(1, 1), (2, 2), (1, 9), (9, 1), (3, 2)] {
        check_thin(&engine, "tiny", &Mask::new(cw, ch, true), false);
    }
    assert_eq!(thinning::run(&engine, &Mask::new(0, 5, true)).unwrap().len(), 0);
    assert_eq!(thinning::run(&engine, &Mask::new(5, 0, true)).unwrap().width(), 5);
}

#[test]
fn thinning_matches_cpu_on_ctu_masks() {
    let Some(engine) = engine_or_skip() else { return };
    for chain in ctu_chains() {
        let (ridge, contour) = unthinned(chain);
        check_thin(&engine, &format!("{} ridges", chain.name), &ridge, false);
        check_thin(&engine, &format!("{} contours", chain.name), &contour, false);
        check_thin(&engine, &format!("{} garment", chain.name), &chain.garment, false);
    }
}

/// Milliseconds per call of `f`, over `runs` calls after one warm-up.
fn time_ms<T>(runs: usize, mut f: impl FnMut() -> T) -> f64 {
    f();
    let start = Instant::now();
    for _ in 0..runs {
        f();
    }
    start.elapsed().as_secs_f64() * 1e3 / runs as f64
}

#[test]
fn thinning_matches_cpu_on_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let small = &ctu_chains()[0];
    let full = full_frame_chain();
    for chain in [small, full] {
        let (ridge, contour) = unthinned(chain);
        check_thin(&engine, &format!("{} ridges", chain.name), &ridge, false);
        check_thin(&engine, &format!("{} contours", chain.name), &contour, false);
        let runs = 3;
        let size = format!("{}x{}", ridge.width(), ridge.height());
        for (what, mask) in [("ridges", &ridge), ("contours", &contour)] {
            let gpu = time_ms(runs, || thinning::run(&engine, mask).unwrap());
            let cpu = time_ms(runs, || thin(mask));
            println!(
                "timing thin {what} {size} ({} px set): GPU ({}) {gpu:.1} ms incl. upload and \
                 read-back, CPU {cpu:.1} ms",
                mask.count(),
                engine.adapter_name()
            );
        }
        let (ridges, contours) = (thin(&ridge), thin(&contour));
        let dt = time_ms(runs, || nearest_feature_for(&contours, &ridges));
        println!(
            "timing nearest_feature_for {size} ({} contour, {} ridge px): CPU {dt:.1} ms",
            contours.count(),
            ridges.count()
        );
    }
}
