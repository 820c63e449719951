//! majority_filter.wgsl against `majority_filter` (= `filtered_classes`) and `si_histogram`.
//!
//! The filter is an integer stage: every test requires all pixels identical (tolerance 0).

use crate::support::{agreement, ctu_depth_maps, engine_or_skip, l1, HISTOGRAM_L1};
use clothsort::gpu::majority_filter;
use clothsort::gpu::{GpuEngine, MAX_MAJORITY_RADIUS};
use kernels_ref::bspline_surface::{BSplineSurface, SurfaceParams};
use kernels_ref::curvature::{curvature_maps, principal_curvatures};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{height_map, HeightMapParams};
use kernels_ref::majority_filter::majority_filter;
use kernels_ref::plane::Intrinsics;
use kernels_ref::rng::SplitMix64;
use kernels_ref::shape_index::{
    filtered_classes, shape_class, shape_index, si_histogram, ShapeIndexParams,
};
use std::time::Instant;

/// Filters on both sides, prints the agreement and requires identical maps.
fn check_filter(engine: &GpuEngine, name: &str, classes: &Grid<u8>, radius: usize) {
    let gpu = majority_filter::run(engine, classes, radius).unwrap();
    let cpu = majority_filter(classes, radius);
    let same = agreement(gpu.data(), cpu.data());
    println!("{name} {}x{} r={radius}: agreement {same}", classes.width(), classes.height());
    assert_eq!(gpu, cpu, "{name} r={radius}: filtered classes differ");
}

/// SI histograms of `classes` inside `garment` on both sides; returns the L1 distance.
fn check_si_histogram(engine: &GpuEngine, name: &str, classes: &Grid<u8>, garment: &Mask) -> f64 {
    let gpu = majority_filter::si_histogram(engine, classes, garment).unwrap();
    let cpu = si_histogram(classes, garment);
    let d = l1(&gpu, &cpu);
    println!("{name}: SI histogram L1 {d:e}, identical {}", gpu == cpu);
    assert!(d <= HISTOGRAM_L1, "{name}: SI histograms differ: {gpu:?} vs {cpu:?}");
    d
}

/// I.i.d. labels 0..=max_label with 0 at `zero_fraction`: many ties, which tests tie-breaking.
fn random_classes(w: usize, h: usize, max_label: u8, zero_fraction: f64, seed: u64) -> Grid<u8> {
    let mut rng = SplitMix64::new(seed);
    Grid::from_fn(w, h, |_, _| {
        if rng.next_f64() < zero_fraction {
            0
        } else {
            1 + rng.below(max_label as usize) as u8
        }
    })
}

#[test]
fn majority_filter_matches_cpu_on_random_class_maps() {
    let Some(engine) = engine_or_skip() else { return };
    println!("adapter: {}", engine.adapter_name());
    let sizes = [(1, 1), (1, 9), (9, 1), (7, 3), (33, 65), (97, 31), (641, 479)];
    for (k, &(w, h)) in sizes.iter().enumerate() {
        let nine = random_classes(w, h, 9, 0.2, k as u64);
        let fifteen = random_classes(w, h, 15, 0.05, 100 + k as u64);
        for radius in [0, 1, 2, 3, 7] {
            check_filter(&engine, "random 0..9", &nine, radius);
            check_filter(&engine, "random 0..15", &fifteen, radius);
        }
    }
    // Large radii, up to the GPU's limit (column counts up to 255 per label).
    let big = random_classes(300, 290, 3, 0.1, 7);
    for radius in [31, 64, MAX_MAJORITY_RADIUS] {
        check_filter(&engine, "random 0..3", &big, radius);
    }
    // A single label everywhere: window counts reach 255^2, the top of the 16-bit lanes.
    check_filter(&engine, "all 15", &Grid::new(300, 300, 15u8), MAX_MAJORITY_RADIUS);
}

#[test]
fn bands_give_the_same_map() {
    let Some(engine) = engine_or_skip() else { return };
    let classes = random_classes(641, 479, 9, 0.2, 21);
    // 100_000 pixels per band: 156 rows, 4 bands, the last one partial.
    let banded = engine.with_max_chunk_pixels(100_000);
    for radius in [1, 3, 40] {
        let gpu = majority_filter::run(&banded, &classes, radius).unwrap();
        assert_eq!(gpu, majority_filter(&classes, radius), "r={radius}");
    }
}

/// `[zx, zy, zxx, zxy, zyy]` of a surface at (x, y) in mm.
type Derivatives = dyn Fn(f64, f64) -> [f64; 5];

/// Classes of `z(x, y)` given as `[zx, zy, zxx, zxy, zyy]` per pixel (mm, 0.5 mm pixels),
/// with the default planar tolerance (0 where flat) and the garment = an ellipse inside.
fn analytic_classes(
    w: usize,
    h: usize,
    derivatives: impl Fn(f64, f64) -> [f64; 5],
) -> (Grid<u8>, Mask) {
    let tolerance = ShapeIndexParams::default().planar_tolerance;
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let classes = Grid::from_fn(w, h, |px, py| {
        let d = derivatives((px as f64 - cx) * 0.5, (py as f64 - cy) * 0.5);
        let (k1, k2) = principal_curvatures(d[0], d[1], d[2], d[3], d[4]);
        if k1.abs() < tolerance && k2.abs() < tolerance {
            0
        } else {
            shape_class(shape_index(k1, k2))
        }
    });
    let garment = Grid::from_fn(w, h, |x, y| {
        let (u, v) = ((x as f64 - cx) / (0.45 * w as f64), (y as f64 - cy) / (0.45 * h as f64));
        u * u + v * v <= 1.0
    });
    (classes, garment)
}

#[test]
fn majority_filter_matches_cpu_on_analytic_surfaces() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h) = (641, 479);
    let sphere = |x: f64, y: f64| {
        let r2 = 300.0f64 * 300.0;
        let z = (r2 - x * x - y * y).sqrt();
        let z3 = z * z * z;
        [-x / z, -y / z, -(r2 - y * y) / z3, -x * y / z3, -(r2 - x * x) / z3]
    };
    let cylinder = |x: f64, _y: f64| {
        let z = (250.0f64 * 250.0 - x * x).sqrt();
        [-x / z, 0.0, -250.0 * 250.0 / (z * z * z), 0.0, 0.0]
    };
    let saddle = |x: f64, y: f64| [x / 40.0, -y / 40.0, 1.0 / 40.0, 0.0, -1.0 / 40.0];
    // Sine wrinkles z = A sin(x / L) cos(y / M): every class, bands of planar 0s between.
    let wrinkles = |x: f64, y: f64| {
        let (a, l, m) = (6.0, 9.0, 23.0);
        let (sx, cx, sy, cy) = ((x / l).sin(), (x / l).cos(), (y / m).sin(), (y / m).cos());
        [
            a / l * cx * cy,
            -a / m * sx * sy,
            -a / (l * l) * sx * cy,
            -a / (l * m) * cx * sy,
            -a / (m * m) * sx * cy,
        ]
    };
    let surfaces: [(&str, &Derivatives); 4] = [
        ("sphere cap", &sphere),
        ("cylinder", &cylinder),
        ("saddle", &saddle),
        ("wrinkles", &wrinkles),
    ];
    for (name, f) in surfaces {
        let (classes, garment) = analytic_classes(w, h, f);
        for radius in [1, 3, 7] {
            check_filter(&engine, name, &classes, radius);
        }
        let filtered = majority_filter(&classes, 3);
        check_si_histogram(&engine, name, &filtered, &garment);
    }
}

/// The raw class map and garment of a CTU frame: the CPU pipeline chain with default params
/// (height map, B-spline surface, curvature, shape index), without the garment crop.
fn ctu_classes(depth: &Grid<f32>) -> (Grid<u8>, Mask) {
    let cam = Intrinsics::default_for(depth.width(), depth.height());
    let hm = height_map(depth, None, &cam, &HeightMapParams::default()).unwrap();
    let mut z: Vec<f32> = (depth.data().iter().zip(hm.garment.data()))
        .filter(|(d, &g)| g && d.is_finite())
        .map(|(&d, _)| d)
        .collect();
    z.sort_by(f32::total_cmp);
    let pixel_mm = z[z.len() / 2] as f64 / cam.fx;
    let fit =
        BSplineSurface::fit_weighted(&hm.height, &hm.has_data, &SurfaceParams::default()).unwrap();
    let (k1, k2) = curvature_maps(&fit.maps(pixel_mm), &hm.garment);
    let tolerance = ShapeIndexParams::default().planar_tolerance;
    let (_, classes) = kernels_ref::shape_index::shape_index_maps(&k1, &k2, &hm.garment, tolerance);
    (classes, hm.garment)
}

/// `grid` scaled to `w x h` by nearest neighbour.
fn resize<T: Clone>(grid: &Grid<T>, w: usize, h: usize) -> Grid<T> {
    Grid::from_fn(w, h, |x, y| grid[(x * grid.width() / w, y * grid.height() / h)].clone())
}

/// Mean milliseconds of `f` over `runs` calls.
fn time_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    for _ in 0..runs {
        f();
    }
    start.elapsed().as_secs_f64() * 1e3 / runs as f64
}

#[test]
fn majority_filter_matches_cpu_on_ctu_frames_and_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let p = ShapeIndexParams::default();
    let mut frames = Vec::new();
    for (name, depth) in ctu_depth_maps() {
        let (classes, garment) = ctu_classes(&depth);
        for radius in [1, p.majority_radius, 7] {
            check_filter(&engine, name, &classes, radius);
        }
        // The pipeline's histogram: of the filtered classes, inside the garment.
        let gpu_filtered = majority_filter::run(&engine, &classes, p.majority_radius).unwrap();
        let cpu_filtered = filtered_classes(&classes, &p);
        let gpu = majority_filter::si_histogram(&engine, &gpu_filtered, &garment).unwrap();
        let cpu = si_histogram(&cpu_filtered, &garment);
        println!("{name}: pipeline SI histogram L1 {:e}, identical {}", l1(&gpu, &cpu), gpu == cpu);
        assert_eq!(gpu, cpu, "{name}: SI histograms differ");
        frames.push((name, classes, garment));
    }
    let (_, classes, garment) = &frames[0];
    let (big_classes, big_garment) = (resize(classes, 1632, 2464), resize(garment, 1632, 2464));
    check_filter(&engine, "CTU full frame", &big_classes, p.majority_radius);
    check_filter(&engine, "CTU full frame", &big_classes, 64);
    check_si_histogram(&engine, "CTU full frame", &big_classes, &big_garment);
    // Timings for the report, not assertions (warm: pipelines built above).
    for (size, classes, garment) in
        [("640x480", classes, garment), ("1632x2464", &big_classes, &big_garment)]
    {
        for radius in [p.majority_radius, 64] {
            let gpu_ms =
                time_ms(3, || drop(majority_filter::run(&engine, classes, radius).unwrap()));
            let cpu_ms = time_ms(3, || drop(majority_filter(classes, radius)));
            println!(
                "timing majority filter {size} r={radius}: GPU ({}) {gpu_ms:.1} ms incl. upload \
                 and read-back, CPU twin {cpu_ms:.1} ms",
                engine.adapter_name()
            );
        }
        let gpu_ms = time_ms(3, || {
            majority_filter::si_histogram(&engine, classes, garment).unwrap();
        });
        let cpu_ms = time_ms(3, || {
            si_histogram(classes, garment);
        });
        println!(
            "timing si_histogram {size}: GPU {gpu_ms:.1} ms incl. transfers, CPU {cpu_ms:.1} ms"
        );
    }
}

#[test]
fn hand_made_cases() {
    let Some(engine) = engine_or_skip() else { return };
    // kernels_ref's own unit cases: ties to the lowest label, 0 neither votes nor changes,
    // windows clipped at the edges, label 15.
    // (width, height, classes, radius, filtered)
    type Case = (usize, usize, Vec<u8>, usize, Vec<u8>);
    let cases: [Case; 6] = [
        (3, 1, vec![2, 5, 2], 1, vec![2, 2, 2]),
        (2, 1, vec![7, 2], 1, vec![2, 2]),
        (3, 2, vec![1, 2, 2, 0, 2, 0], 1, vec![2, 2, 2, 0, 2, 0]),
        (4, 1, vec![1, 2, 2, 1], 1, vec![1, 2, 2, 1]),
        (3, 2, vec![9, 9, 1, 0, 1, 1], 50, vec![1, 1, 1, 0, 1, 1]),
        (3, 1, vec![15, 15, 14], 1, vec![15, 15, 14]),
    ];
    for (w, h, data, radius, want) in cases {
        let g = Grid::from_vec(w, h, data);
        assert_eq!(majority_filter::run(&engine, &g, radius).unwrap().data(), &want[..], "{g:?}");
    }
    let tie = Grid::from_vec(3, 3, vec![3, 3, 0, 0, 5, 5, 0, 0, 0]);
    let out = majority_filter::run(&engine, &tie, 1).unwrap();
    assert_eq!((out[(1, 1)], out[(2, 1)]), (3, 5));
    // Labels >= 16 are outside the contract: like the CPU's release build, they neither vote
    // nor change (the CPU's debug build asserts, so compare with 0 in their place).
    let mut odd = random_classes(40, 30, 9, 0.1, 3);
    for k in (0..odd.len()).step_by(7) {
        odd.data_mut()[k] = 16 + (k % 200) as u8;
    }
    let zeroed = odd.map(|&c| if c >= 16 { 0 } else { c });
    let gpu = majority_filter::run(&engine, &odd, 2).unwrap();
    let mut want = majority_filter(&zeroed, 2);
    for (w, &c) in want.data_mut().iter_mut().zip(odd.data()) {
        if c >= 16 {
            *w = c;
        }
    }
    assert_eq!(gpu, want);
    // SI histogram: L2 of the counts of classes 1..9 inside the garment.
    let classes = Grid::from_vec(4, 1, vec![0, 9, 1, 9]);
    let garment = Grid::from_vec(4, 1, vec![true, true, true, false]);
    let h = majority_filter::si_histogram(&engine, &classes, &garment).unwrap();
    assert_eq!(h, si_histogram(&classes, &garment));
    let r = std::f32::consts::FRAC_1_SQRT_2;
    assert!((h[0] - r).abs() < 1e-6 && (h[8] - r).abs() < 1e-6);
    let nothing =
        majority_filter::si_histogram(&engine, &Grid::new(5, 5, 0), &Mask::new(5, 5, true))
            .unwrap();
    assert_eq!(nothing, [0.0; 9]);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let classes = random_classes(8, 5, 9, 0.2, 1);
    let e = majority_filter::run(&engine, &classes, MAX_MAJORITY_RADIUS + 1).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Parameter { .. }), "{e}");
    let e = majority_filter::si_histogram(&engine, &classes, &Mask::new(8, 4, true)).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Input { .. }), "{e}");
    for (w, h) in [(0, 0), (0, 3), (4, 0)] {
        let empty = Grid::new(w, h, 0u8);
        assert_eq!(majority_filter::run(&engine, &empty, 3).unwrap(), empty);
        assert_eq!(
            majority_filter::si_histogram(&engine, &empty, &Mask::new(w, h, true)).unwrap(),
            [0.0; 9]
        );
    }
}
