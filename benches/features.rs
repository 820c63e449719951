//! Per-stage CPU timings of the per-frame pipeline at 640x480 (Xtion) and 1632x2464 (robot
//! head, 4 MP), on a synthetic frame made here: a tilted table at ~1 m and an elliptic
//! garment crumpled by 40 random elongated folds. `cargo bench --bench features`.
//! Each `stage/*` runs on the whole frame; `dense_stages` (height map to LBP) and
//! `whole_frame` are the pipeline as `features` runs it, on the garment's fit window.

use clothsort::features::{dense_features, extract_features, on_pool_thread};
use clothsort::params::CheckedParams;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use kernels_ref::bsp::bsp_descriptors;
use kernels_ref::bspline_surface::BSplineSurface;
use kernels_ref::contours::{contours, laplacian};
use kernels_ref::curvature::curvature_maps;
use kernels_ref::distance_transform::nearest_feature_at;
use kernels_ref::finddd::finddd_descriptors;
use kernels_ref::height_map::height_map;
use kernels_ref::lbp::lbp_features;
use kernels_ref::plane::Intrinsics;
use kernels_ref::ridges::{coarse_level_k2, ridge_candidates, ridges};
use kernels_ref::shape_index::{filtered_classes, shape_index_maps};
use kernels_ref::tsd::tsd_histogram;
use std::hint::black_box;

#[path = "common/frame.rs"]
mod frame;
use frame::{stage_group, synthetic_frame};

fn stages(c: &mut Criterion) {
    let p = CheckedParams::default();
    // The frame as `features` runs it: FINDDD (the baseline) only when asked, timed apart.
    let frame_params = CheckedParams::default().with_finddd(false);
    let mut group = stage_group(c, "stage");
    for (w, h) in [(640usize, 480usize), (1632, 2464)] {
        let size = format!("{w}x{h}");
        let depth = synthetic_frame(w, h, 1);
        let cam = Intrinsics::default_for(w, h);
        let pixel_mm = 1000.0 / cam.fx;
        group.bench_with_input(BenchmarkId::new("height_map", &size), &depth, |b, d| {
            b.iter(|| height_map(black_box(d), None, &cam, &p.height).unwrap())
        });
        let hm = height_map(&depth, None, &cam, &p.height).unwrap();
        group.bench_function(BenchmarkId::new("bspline_surface", &size), |b| {
            b.iter(|| {
                BSplineSurface::fit_weighted(&hm.height, &hm.has_data, &p.surface)
                    .unwrap()
                    .maps(pixel_mm)
            })
        });
        let surface = BSplineSurface::fit_weighted(&hm.height, &hm.has_data, &p.surface)
            .unwrap()
            .maps(pixel_mm);
        group.bench_function(BenchmarkId::new("curvature", &size), |b| {
            b.iter(|| curvature_maps(&surface, &hm.garment))
        });
        let (k1, k2) = curvature_maps(&surface, &hm.garment);
        let tol = p.shape_index.planar_tolerance;
        group.bench_function(BenchmarkId::new("shape_index", &size), |b| {
            b.iter(|| shape_index_maps(&k1, &k2, &hm.garment, tol))
        });
        let (_, raw_classes) = shape_index_maps(&k1, &k2, &hm.garment, tol);
        group.bench_function(BenchmarkId::new("majority_filter", &size), |b| {
            b.iter(|| filtered_classes(&raw_classes, &p.shape_index))
        });
        let classes = filtered_classes(&raw_classes, &p.shape_index);
        group.bench_function(BenchmarkId::new("lbp", &size), |b| {
            b.iter(|| lbp_features(&hm.height, &hm.garment, &p.lbp))
        });
        group.bench_function(BenchmarkId::new("finddd", &size), |b| {
            b.iter(|| finddd_descriptors(&surface.zx, &surface.zy, &hm.garment, &p.finddd))
        });
        let candidates = ridge_candidates(&classes, &hm.garment, &p.ridges);
        let coarse = || {
            coarse_level_k2(&hm.height, &hm.has_data, &candidates, &p.surface, &p.ridges, pixel_mm)
        };
        group.bench_function(BenchmarkId::new("ridge_levels", &size), |b| b.iter(coarse));
        let mut levels = vec![k2.clone()];
        levels.extend(coarse());
        group.bench_function(BenchmarkId::new("ridges", &size), |b| {
            b.iter(|| ridges(&levels, &candidates, &p.ridges))
        });
        let ridge_map = ridges(&levels, &candidates, &p.ridges);
        let lap = laplacian(&surface.zxx, &surface.zyy);
        group.bench_function(BenchmarkId::new("contours", &size), |b| {
            b.iter(|| contours(&lap, &hm.garment, &p.contours))
        });
        let contour_map = contours(&lap, &hm.garment, &p.contours);
        group.bench_function(BenchmarkId::new("tsd", &size), |b| {
            b.iter(|| {
                tsd_histogram(
                    &ridge_map,
                    &nearest_feature_at(&contour_map, &ridge_map),
                    &surface.z,
                    &p.tsd,
                )
            })
        });
        group.bench_function(BenchmarkId::new("bsp", &size), |b| {
            b.iter(|| bsp_descriptors(&hm.height, &hm.garment, &ridge_map, &p.bsp))
        });
        group.bench_with_input(BenchmarkId::new("dense_stages", &size), &depth, |b, d| {
            b.iter(|| on_pool_thread(|| dense_features(black_box(d), None, &frame_params).unwrap()))
        });
        group.bench_with_input(BenchmarkId::new("whole_frame", &size), &depth, |b, d| {
            b.iter(|| {
                on_pool_thread(|| {
                    extract_features(black_box(d), None, &frame_params, false).unwrap()
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, stages);
criterion_main!(benches);
