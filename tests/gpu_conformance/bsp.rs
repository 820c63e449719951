//! bsp.wgsl against `kernels_ref::bsp::bsp_descriptors`.

use crate::support::{
    assert_maps_close, ctu_depth_maps, engine_or_skip, float_diff, resize_nearest,
};
use clothsort::gpu::bsp;
use clothsort::gpu::{GpuEngine, PatchStatus};
use kernels_ref::bsp::{
    bsp_descriptors, clamped_cubic_basis, BspDescriptors, BspParams, IncompletePatch,
};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::ridges::{ridges, RidgeParams};
use kernels_ref::rng::SplitMix64;
use std::collections::HashMap;
use std::sync::OnceLock;
use std::time::Instant;

/// Weighted windows whose keep/refuse decision may flip between f32 and f64 (a pivot ratio
/// near 1e-10 is below what f32 resolves): at most this fraction of the fitted centres.
const MAX_FLIP_FRACTION: f64 = 0.01;

/// How a GPU result compares with the CPU one.
#[derive(Debug, Default)]
struct Comparison {
    kept_both: usize,
    weighted_both: usize,
    /// Kept by exactly one side.
    flips: usize,
    max_abs: f32,
    max_scaled: f32,
}

/// Same candidates and centre order; descriptors within the map tolerance where both keep
/// the patch; flips within MAX_FLIP_FRACTION. Prints the numbers.
fn compare(name: &str, gpu: &BspDescriptors, cpu: &BspDescriptors) -> Comparison {
    assert_eq!(gpu.candidates, cpu.candidates, "{name}: candidates");
    let fitted = cpu.descriptors.len() + cpu.skipped;
    assert_eq!(gpu.descriptors.len() + gpu.skipped, fitted, "{name}: fitted centres");
    let mut c = Comparison::default();
    // Centres are unique; match them by position.
    let cpu_at: HashMap<(u32, u32), &[f32; 25]> =
        cpu.centres.iter().copied().zip(&cpu.descriptors).collect();
    let (mut gv, mut cv) = (Vec::new(), Vec::new());
    for (centre, d) in gpu.centres.iter().zip(&gpu.descriptors) {
        if let Some(cd) = cpu_at.get(centre) {
            gv.extend_from_slice(d);
            cv.extend_from_slice(*cd);
            c.kept_both += 1;
        }
    }
    c.flips = gpu.centres.len() + cpu.centres.len() - 2 * c.kept_both;
    c.weighted_both = gpu.weighted.min(cpu.weighted);
    let d = float_diff(&gv, &cv);
    (c.max_abs, c.max_scaled) = (d.absolute, d.scaled);
    println!(
        "{name}: {} fitted, cpu kept {} ({} weighted), gpu kept {} ({} weighted), flips {} \
         ({:.3}%), max |diff| {:.3e}, scaled {:.3e}",
        fitted,
        cpu.descriptors.len(),
        cpu.weighted,
        gpu.descriptors.len(),
        gpu.weighted,
        c.flips,
        100.0 * c.flips as f64 / fitted.max(1) as f64,
        d.absolute,
        d.scaled
    );
    assert_maps_close(name, &gv, &cv);
    assert!(
        c.flips as f64 <= MAX_FLIP_FRACTION * fitted as f64,
        "{name}: {} keep/refuse flips of {fitted}",
        c.flips
    );
    c
}

fn check(
    engine: &GpuEngine,
    name: &str,
    h: &Grid<f32>,
    u: &Mask,
    r: &Mask,
    p: &BspParams,
) -> Comparison {
    let gpu = bsp::descriptors(engine, h, u, r, p).unwrap();
    let cpu = bsp_descriptors(h, u, r, p);
    compare(name, &gpu, &cpu)
}

/// The B-spline surface of `controls` (row-major 5 x 5, 5 * v + u) sampled on a `size` patch.
fn surface_patch(controls: &[f64; 25], size: usize) -> Vec<f32> {
    let axis: Vec<[f64; 5]> =
        (0..size).map(|i| clamped_cubic_basis(i as f64 / (size - 1) as f64)).collect();
    let mut patch = Vec::with_capacity(size * size);
    for j in 0..size {
        for i in 0..size {
            let h: f64 = (0..25).map(|c| axis[i][c % 5] * axis[j][c / 5] * controls[c]).sum();
            patch.push(h as f32);
        }
    }
    patch
}

fn every(w: usize, h: usize, step: usize) -> Mask {
    Mask::from_fn(w, h, |x, y| x % step == 0 && y % step == 0)
}

#[test]
fn bsp_matches_cpu_on_random_maps() {
    let Some(engine) = engine_or_skip() else { return };
    println!("adapter: {}", engine.adapter_name());
    let (w, h) = (160, 120);
    for seed in 1..=3u64 {
        let mut rng = SplitMix64::new(seed);
        // Smooth relief plus noise, 300 mm above the table so that centring matters.
        let height = Grid::from_fn(w, h, |x, y| {
            300.0
                + 20.0 * ((x as f32) * 0.07).sin() * ((y as f32) * 0.05).cos()
                + rng.next_f64() as f32
        });
        let ridges = Mask::from_fn(w, h, |x, y| (x * 7 + y * 13 + seed as usize) % 17 == 0);
        let full = Mask::new(w, h, true);
        let p = BspParams { patch_size: 21, ..Default::default() };
        check(&engine, &format!("random {seed} complete"), &height, &full, &ridges, &p);
        // Holes: scattered NaN heights and unusable discs of several sizes.
        let mut holed = height.clone();
        let mut usable = full.clone();
        for _ in 0..200 {
            let (x, y) =
                ((rng.next_f64() * w as f64) as usize, (rng.next_f64() * h as f64) as usize);
            holed[(x, y)] = f32::NAN;
        }
        for _ in 0..12 {
            let (cx, cy) = (rng.next_f64() * w as f64, rng.next_f64() * h as f64);
            let r = 2.0 + rng.next_f64() * 10.0;
            for y in 0..h {
                for x in 0..w {
                    if (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) < r * r {
                        usable[(x, y)] = false;
                    }
                }
            }
        }
        for size in [21, 35] {
            let p = BspParams { patch_size: size, stride: 1, ..Default::default() };
            let c = check(
                &engine,
                &format!("random {seed} holes P={size}"),
                &holed,
                &usable,
                &ridges,
                &p,
            );
            assert!(c.weighted_both > 0);
        }
        let skip =
            BspParams { patch_size: 21, incomplete: IncompletePatch::Skip, ..Default::default() };
        check(&engine, &format!("random {seed} holes skip"), &holed, &usable, &ridges, &skip);
    }
}

#[test]
fn bsp_matches_cpu_on_analytic_surfaces() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (120, 100);
    let full = Mask::new(w, h, true);
    let centres = every(w, h, 9);
    let p = BspParams { patch_size: 35, ..Default::default() };
    let gpu = |z: &Grid<f32>, u: &Mask| bsp::descriptors(&engine, z, u, &centres, &p).unwrap();

    // A level plane: every control equals the height, nothing is left after centring.
    let level = Grid::new(w, h, 512.25f32);
    check(&engine, "level plane", &level, &full, &centres, &p);
    let max = gpu(&level, &full).descriptors.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
    println!("level plane: max |descriptor| {max:.3e}");
    assert!(max < 1e-5);

    // A tilted plane: B-splines reproduce linear functions with controls at the Greville
    // abscissae (0, 1/6, 1/2, 5/6, 1) of the window, so the descriptor is a known ramp.
    let (sx, sy) = (0.8f64, -0.35f64);
    let tilted = Grid::from_fn(w, h, |x, y| (200.0 + sx * x as f64 + sy * y as f64) as f32);
    check(&engine, "tilted plane", &tilted, &full, &centres, &p);
    let greville = [0.0, 1.0 / 6.0, 0.5, 5.0 / 6.0, 1.0];
    let span = (p.patch_size - 1) as f64;
    let ramp: Vec<f64> =
        (0..25).map(|c| span * (sx * greville[c % 5] + sy * greville[c / 5])).collect();
    let mean = ramp.iter().sum::<f64>() / 25.0;
    let mut worst = 0.0f64;
    for d in &gpu(&tilted, &full).descriptors {
        for (g, r) in d.iter().zip(&ramp) {
            worst = worst.max((*g as f64 - (r - mean)).abs());
        }
    }
    println!("tilted plane: max |gpu - Greville ramp| {worst:.3e}");
    assert!(worst < 1e-4);

    // A bicubic patch is reproduced exactly, also with holes (weighted fit).
    let mut rng = SplitMix64::new(42);
    let controls: [f64; 25] = std::array::from_fn(|_| rng.next_f64() * 20.0 - 10.0);
    let patch = surface_patch(&controls, 35);
    let (cx, cy) = (60, 50);
    let embedded = Grid::from_fn(w, h, |x, y| {
        let (i, j) = (x as isize - cx + 17, y as isize - cy + 17);
        if (0..35).contains(&i) && (0..35).contains(&j) {
            patch[j as usize * 35 + i as usize]
        } else {
            0.0
        }
    });
    let one = Mask::from_fn(w, h, |x, y| (x as isize, y as isize) == (cx, cy));
    let mut holes = full.clone();
    for k in 0..w * h {
        if rng.next_f64() < 0.2 {
            holes.data_mut()[k] = false;
        }
    }
    let mean = controls.iter().sum::<f64>() / 25.0;
    for (name, usable, weighted) in [("bicubic", &full, 0), ("bicubic with holes", &holes, 1)] {
        check(&engine, name, &embedded, usable, &one, &p);
        let out = bsp::descriptors(&engine, &embedded, usable, &one, &p).unwrap();
        assert_eq!((out.descriptors.len(), out.weighted), (1, weighted), "{name}");
        let err = out.descriptors[0]
            .iter()
            .zip(&controls)
            .fold(0.0f64, |m, (g, c)| m.max((*g as f64 - (c - mean)).abs()));
        println!("{name}: max |gpu - true controls| {err:.3e}");
        assert!(err < 1e-4, "{name}: {err}");
    }

    // Sphere cap (R = 150 px) and sine wrinkles, complete and with a hole band.
    let sphere = Grid::from_fn(w, h, |x, y| {
        let r2 = (x as f64 - 60.0).powi(2) + (y as f64 - 50.0).powi(2);
        (150f64 * 150.0 - r2).sqrt() as f32
    });
    let wrinkles = Grid::from_fn(w, h, |x, y| {
        (40.0 + 6.0 * (x as f64 * 0.3 + y as f64 * 0.1).sin() + 2.0 * (y as f64 * 0.45).cos())
            as f32
    });
    let band = Mask::from_fn(w, h, |x, y| !(40..47).contains(&x) || y < 20);
    let dense = every(w, h, 3);
    for (name, z) in [("sphere cap", &sphere), ("sine wrinkles", &wrinkles)] {
        check(&engine, name, z, &full, &dense, &p);
        check(&engine, &format!("{name} with hole band"), z, &band, &dense, &p);
    }
}

/// A CTU frame taken through the CPU chain up to the ridges (as src/pipeline.rs, without its
/// crop to the garment): height, usable = has_data & garment, ridge map.
struct Frame {
    name: &'static str,
    height: Grid<f32>,
    usable: Mask,
    ridges: Mask,
}

/// The CPU chain of src/pipeline.rs on a whole frame, up to the ridges.
fn frame_of(name: &'static str, depth: &Grid<f32>, usable_is_garment: bool) -> Frame {
    let c = crate::ridges::cpu_chain(name, depth);
    let ridges = ridges(&c.k2_levels, &c.candidates, &RidgeParams::default());
    let usable = match usable_is_garment {
        true => c.garment.clone(),
        false => Mask::from_fn(c.garment.width(), c.garment.height(), |x, y| {
            c.has_data[(x, y)] && c.garment[(x, y)]
        }),
    };
    Frame { name, height: c.height, usable, ridges }
}

fn ctu_frames() -> &'static [Frame] {
    static FRAMES: OnceLock<Vec<Frame>> = OnceLock::new();
    FRAMES.get_or_init(|| {
        ctu_depth_maps().into_iter().map(|(name, depth)| frame_of(name, &depth, false)).collect()
    })
}

#[test]
fn bsp_matches_cpu_on_ctu_frames() {
    let Some(engine) = engine_or_skip() else { return };
    let p = BspParams::default();
    for f in ctu_frames() {
        let c = check(&engine, f.name, &f.height, &f.usable, &f.ridges, &p);
        // Where the decisions differ, how close the GPU was to its thresholds.
        let cpu = bsp_descriptors(&f.height, &f.usable, &f.ridges, &p);
        let gpu_fits = bsp::patch_fits(&engine, &f.height, &f.usable, &cpu.centres, &p).unwrap();
        let mut worst: Vec<(f32, &clothsort::gpu::PatchFit)> = gpu_fits
            .iter()
            .zip(&cpu.descriptors)
            .filter(|(g, _)| g.status.is_kept())
            .map(|(g, c)| (float_diff(&g.descriptor, c).scaled, g))
            .collect();
        worst.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (d, g) in worst.iter().take(3) {
            println!("  worst: scaled {d:.2e} {:?} pivot ratio {:.2e}", g.status, g.pivot_ratio);
        }
        for (fit, centre) in gpu_fits.iter().zip(&cpu.centres).filter(|(f, _)| !f.status.is_kept())
        {
            println!(
                "  {}: CPU keeps {centre:?}, GPU {:?} (pivot ratio {:.2e}, overshoot {:.4})",
                f.name, fit.status, fit.pivot_ratio, fit.overshoot
            );
        }
        // With holes in NaN form as well as in the mask (the real height map fills them).
        let nan_holes = Grid::from_fn(f.height.width(), f.height.height(), |x, y| {
            if f.usable[(x, y)] {
                f.height[(x, y)]
            } else {
                f32::NAN
            }
        });
        let everywhere = Mask::new(f.height.width(), f.height.height(), true);
        check(&engine, &format!("{} NaN holes", f.name), &nan_holes, &everywhere, &f.ridges, &p);
        assert!(c.kept_both > 20);
    }
}

#[test]
fn bsp_matches_cpu_on_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let p = BspParams::default();
    let f = &ctu_frames()[0];
    let (w, h) = (1632, 2464);
    let grow = |m: &Mask| {
        let g = resize_nearest(&m.map(|&b| b as u8 as f32), w, h);
        g.map(|&v| v > 0.5)
    };
    let height = resize_nearest(&f.height, w, h);
    let usable = grow(&f.usable);
    // The 640 px ridge map grown to 1632 px is several pixels wide; stride 2 and the cap
    // keep max_patches centres, as a real full-size frame would.
    let ridge_map = grow(&f.ridges);
    check(&engine, "full frame", &height, &usable, &ridge_map, &p);
    for (label, height, usable, ridge_map) in
        [("640x480", &f.height, &f.usable, &f.ridges), ("1632x2464", &height, &usable, &ridge_map)]
    {
        let runs = 3;
        let start = Instant::now();
        let mut gpu = BspDescriptors::default();
        for _ in 0..runs {
            gpu = bsp::descriptors(&engine, height, usable, ridge_map, &p).unwrap();
        }
        let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        let start = Instant::now();
        for _ in 0..runs {
            bsp_descriptors(height, usable, ridge_map, &p);
        }
        let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        println!(
            "timing {label}: {} patches ({} weighted): GPU ({}) {gpu_ms:.1} ms incl. upload and \
             read-back, CPU twin {cpu_ms:.1} ms",
            gpu.descriptors.len() + gpu.skipped,
            gpu.weighted,
            engine.adapter_name()
        );
    }
}

#[test]
fn chunked_dispatches_give_the_same_descriptors() {
    let Some(engine) = engine_or_skip() else { return };
    let f = &ctu_frames()[1];
    let p = BspParams { max_patches: 300, ..Default::default() };
    let whole = bsp::descriptors(&engine, &f.height, &f.usable, &f.ridges, &p).unwrap();
    // 7 patches of 25 controls per dispatch: 43 dispatches, the last one partial.
    let chunked = engine.with_max_chunk_pixels(7 * 25);
    let chunked = bsp::descriptors(&chunked, &f.height, &f.usable, &f.ridges, &p).unwrap();
    assert_eq!(whole, chunked);
    assert_eq!(whole.descriptors.len() + whole.skipped, 300);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (30, 20);
    let height = Grid::from_fn(w, h, |x, y| (x * y) as f32 * 0.1);
    let full = Mask::new(w, h, true);
    let p = BspParams { patch_size: 11, stride: 1, ..Default::default() };
    // A patch larger than the image: every centre is skipped, as on the CPU.
    let big = BspParams { patch_size: 35, ..p.clone() };
    let out = bsp::descriptors(&engine, &height, &full, &full, &big).unwrap();
    assert_eq!(out, bsp_descriptors(&height, &full, &full, &big));
    assert_eq!((out.descriptors.len(), out.skipped), (0, w * h));
    // Masks of another size.
    let e = bsp::descriptors(&engine, &height, &Mask::new(w, h - 1, true), &full, &p).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Input { .. }), "{e}");
    let e = bsp::descriptors(&engine, &height, &full, &Mask::new(w + 1, h, true), &p).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Input { .. }), "{e}");
    // Invalid parameters.
    for bad in [
        BspParams { patch_size: 10, ..p.clone() },
        BspParams { stride: 0, ..p.clone() },
        BspParams { min_valid_fraction: 0.0, ..p.clone() },
    ] {
        let e = bsp::descriptors(&engine, &height, &full, &full, &bad).unwrap_err();
        assert!(matches!(e, clothsort::error::Error::Parameter { .. }), "{e}");
    }
    // A centre outside the image.
    let e = bsp::patch_fits(&engine, &height, &full, &[(30, 0)], &p).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Input { .. }), "{e}");
    // Empty image and no ridges.
    let empty = Grid::new(0, 0, 0.0f32);
    let none = Mask::new(0, 0, false);
    assert_eq!(
        bsp::descriptors(&engine, &empty, &none, &none, &p).unwrap(),
        BspDescriptors::default()
    );
    // Border centres, a window all NaN, and one with too few usable pixels.
    let mut holed = height.clone();
    for y in 0..h {
        for x in 0..w {
            if x < 12 {
                holed[(x, y)] = f32::NAN;
            }
        }
    }
    let fits = bsp::patch_fits(&engine, &holed, &full, &[(0, 0), (5, 10), (12, 10), (20, 10)], &p)
        .unwrap();
    let status: Vec<_> = fits.iter().map(|f| f.status).collect();
    assert_eq!(status[..3], [PatchStatus::Outside, PatchStatus::TooFew, PatchStatus::TooFew]);
    assert_eq!(status[3], PatchStatus::Complete);
    check(&engine, "holed small", &holed, &full, &full, &p);
}

#[path = "../../benches/common/frame.rs"]
#[allow(dead_code)]
mod bench_frame;

#[test]
fn bsp_matches_cpu_on_the_bench_frame() {
    // The frame of benches/gpu.rs at full size, garment as the usable mask: thousands of
    // centres, many windows with unusable pixels (a faster shader once left some unfitted).
    let Some(engine) = engine_or_skip() else { return };
    let depth = bench_frame::synthetic_frame(1632, 2464, 1);
    let f = frame_of("bench frame", &depth, true);
    check(&engine, f.name, &f.height, &f.usable, &f.ridges, &BspParams::default());
}
