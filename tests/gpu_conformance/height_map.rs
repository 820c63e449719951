//! height_map.wgsl against `kernels_ref::plane::height_above_plane`.

use crate::support::{assert_maps_close, ctu_depth_maps, engine_or_skip, resize_nearest};
use clothsort::gpu::height_map;
use clothsort::gpu::GpuEngine;
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::plane::{fit_table_plane, height_above_plane, Intrinsics, Plane, PlaneParams};
use kernels_ref::rng::SplitMix64;
use std::time::Instant;

/// The unit normal along `v`, pointing toward the camera, and the offset of the plane through
/// the point at `distance` mm on the optical axis.
fn plane(v: [f64; 3], distance: f64) -> Plane {
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let normal = v.map(|c| c / len);
    Plane { normal, offset: normal[2] * distance }
}

/// Depth of `plane` seen through `cam`, lifted by random heights of up to `lift` mm (and some
/// exactly on the table), with NaN and infinite readings sprinkled in.
fn scene(w: usize, h: usize, plane: &Plane, cam: &Intrinsics, lift: f64, seed: u64) -> Grid<f32> {
    let mut rng = SplitMix64::new(seed);
    let n = plane.normal;
    Grid::from_fn(w, h, |x, y| {
        let u = rng.next_f64();
        let ray = [(x as f64 - cam.cx) / cam.fx, (y as f64 - cam.cy) / cam.fy, 1.0];
        let dot = n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2];
        let height = if u < 0.3 { 0.0 } else { lift * rng.next_f64() };
        match u {
            u if u < 0.01 => f32::NAN,
            u if u < 0.012 => f32::INFINITY,
            _ => ((plane.offset + height) / dot) as f32,
        }
    })
}

fn check(engine: &GpuEngine, name: &str, depth: &Grid<f32>, plane: &Plane, cam: &Intrinsics) {
    let gpu = height_map::height_above_plane(engine, depth, plane, cam).unwrap();
    let cpu = height_above_plane(depth, plane, cam);
    assert_eq!((gpu.width(), gpu.height()), (cpu.width(), cpu.height()));
    assert_maps_close(
        &format!("{name} {}x{}", depth.width(), depth.height()),
        gpu.data(),
        cpu.data(),
    );
}

#[test]
fn height_matches_cpu_on_random_scenes() {
    let Some(engine) = engine_or_skip() else { return };
    let cam = Intrinsics::default_for(640, 480);
    let planes = [
        plane([0.0, 0.0, -1.0], 800.0),
        plane([0.2, -0.3, -1.0], 800.0),
        plane([-0.05, 0.12, -1.0], 1234.5),
        plane([0.4, 0.3, -1.0], 650.0),
    ];
    for (k, p) in planes.iter().enumerate() {
        let depth = scene(640, 480, p, &cam, 80.0, k as u64);
        check(&engine, &format!("random plane {k}"), &depth, p, &cam);
    }
    // An off-centre camera and an odd size, smaller than one workgroup in x.
    let cam = Intrinsics { fx: 400.0, fy: 420.0, cx: 3.0, cy: 50.0 };
    let p = plane([0.1, 0.1, -1.0], 900.0);
    check(&engine, "odd camera", &scene(13, 97, &p, &cam, 30.0, 9), &p, &cam);
}

#[test]
fn height_matches_cpu_on_ctu_frames_and_a_full_frame() {
    let Some(engine) = engine_or_skip() else { return };
    for (name, depth) in ctu_depth_maps() {
        let (w, h) = (depth.width(), depth.height());
        let cam = Intrinsics::default_for(w, h);
        let valid = depth.map(|z| z.is_finite());
        let fit = fit_table_plane(&depth, &valid, &cam, &PlaneParams::default()).unwrap();
        check(&engine, name, &depth, &fit.plane, &cam);
    }
    let (_, small) = &ctu_depth_maps()[0];
    let (w, h) = (1632, 2464);
    let full = resize_nearest(small, w, h);
    let cam = Intrinsics::default_for(w, h);
    let fit =
        fit_table_plane(&full, &Mask::new(w, h, true), &cam, &PlaneParams::default()).unwrap();
    check(&engine, "full frame", &full, &fit.plane, &cam);
    // A quick timing for the report, not an assertion (warm: pipeline built above).
    for depth in [small, &full] {
        let (w, h) = (depth.width(), depth.height());
        let cam = Intrinsics::default_for(w, h);
        let runs = 3;
        let start = Instant::now();
        for _ in 0..runs {
            height_map::height_above_plane(&engine, depth, &fit.plane, &cam).unwrap();
        }
        let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        let start = Instant::now();
        for _ in 0..runs {
            height_above_plane(depth, &fit.plane, &cam);
        }
        let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
        println!(
            "timing {w}x{h}: GPU ({}) {gpu_ms:.1} ms incl. upload and read-back, CPU twin {cpu_ms:.1} ms",
            engine.adapter_name()
        );
    }
}

#[test]
fn height_bad_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let cam = Intrinsics::default_for(8, 4);
    let depth = Grid::new(8, 4, 800.0f32);
    let mut bad = plane([0.0, 0.0, -1.0], 800.0);
    bad.offset = f64::NAN;
    let e = height_map::height_above_plane(&engine, &depth, &bad, &cam).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Parameter { .. }), "{e}");
    let flat = plane([0.0, 0.0, -1.0], 800.0);
    let e = height_map::height_above_plane(&engine, &depth, &flat, &Intrinsics { fx: 0.0, ..cam })
        .unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Parameter { .. }), "{e}");
    let empty =
        height_map::height_above_plane(&engine, &Grid::new(0, 3, 1.0f32), &flat, &cam).unwrap();
    assert!(empty.is_empty());
    // All invalid: all NaN, as on the CPU.
    let none =
        height_map::height_above_plane(&engine, &Grid::new(5, 3, f32::NAN), &flat, &cam).unwrap();
    assert!(none.data().iter().all(|h| h.is_nan()));
    let exact = height_map::height_above_plane(&engine, &depth, &flat, &cam).unwrap();
    assert!(exact.data().iter().all(|&h| h == 0.0), "{:?}", exact.data());
}
