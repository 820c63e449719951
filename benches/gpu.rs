//! GPU (whatever adapter wgpu finds: lavapipe here) against the CPU reference, per stage and
//! for a whole frame, at 640x480 and 1632x2464, on the frame of `benches/features.rs`.
//! `cargo bench --bench gpu`. Each `<stage>/gpu` is the stage's public host-level call, so it
//! includes its uploads and read-backs; `whole_frame/{gpu,cpu}` is what `features --backend`
//! runs (there the maps stay on the device between stages). Without an adapter the GPU rows
//! are skipped with a note.

use clothsort::features::{Backend, BackendChoice};
use clothsort::gpu::{DerivativeMaps, GpuEngine};
use clothsort::params::CheckedParams;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use kernels_ref::bsp::bsp_descriptors;
use kernels_ref::bspline_surface::BSplineSurface;
use kernels_ref::contours::{contours, laplacian, zero_crossings};
use kernels_ref::curvature::curvature_maps;
use kernels_ref::grid::Grid;
use kernels_ref::height_map::height_map;
use kernels_ref::lbp::lbp_features;
use kernels_ref::plane::{height_above_plane, Intrinsics};
use kernels_ref::ridges::{coarse_level_k2, ridge_candidates, ridges};
use kernels_ref::shape_index::{filtered_classes, shape_index_maps};
use kernels_ref::thinning::thin;
use std::hint::black_box;

#[path = "common/frame.rs"]
mod frame;
use clothsort::gpu::{
    bsp, bspline_surface, contours, height_map, lbp, majority_filter, ridges, shape_index, thinning,
};
use frame::{stage_group, synthetic_frame};

fn gpu_vs_cpu(c: &mut Criterion) {
    let engine = match GpuEngine::new() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("note: no GPU adapter, GPU benches skipped: {e}");
            return;
        }
    };
    eprintln!("adapter: {}", engine.adapter_name());
    let p = CheckedParams::default();
    let gpu = Backend::open(BackendChoice::Gpu).expect("an adapter was found above");
    let cpu = Backend::cpu();
    let mut group = stage_group(c, "gpu");
    for (w, h) in [(640usize, 480usize), (1632, 2464)] {
        let size = format!("{w}x{h}");
        // Inputs of every stage, from the CPU chain on the whole frame.
        let depth = synthetic_frame(w, h, 1);
        let cam = Intrinsics::default_for(w, h);
        let pixel_mm = 1000.0 / cam.fx;
        let hm = height_map(&depth, None, &cam, &p.height).unwrap();
        let plane = hm.plane.plane;
        let fit = || BSplineSurface::fit_weighted(&hm.height, &hm.has_data, &p.surface).unwrap();
        let surface = fit().maps(pixel_mm);
        let (k1, k2) = curvature_maps(&surface, &hm.garment);
        let tol = p.shape_index.planar_tolerance;
        let (_, raw_classes) = shape_index_maps(&k1, &k2, &hm.garment, tol);
        let classes = filtered_classes(&raw_classes, &p.shape_index);
        let candidates = ridge_candidates(&classes, &hm.garment, &p.ridges);
        let mut levels = vec![k2.clone()];
        levels.extend(coarse_level_k2(
            &hm.height,
            &hm.has_data,
            &candidates,
            &p.surface,
            &p.ridges,
            pixel_mm,
        ));
        let ridge_map = ridges(&levels, &candidates, &p.ridges);
        let lap = laplacian(&surface.zxx, &surface.zyy);
        let unthinned = {
            let z = zero_crossings(&lap, p.contours.min_contrast);
            Grid::from_fn(w, h, |x, y| z[(x, y)] && hm.garment[(x, y)])
        };
        let maps = DerivativeMaps {
            width: w,
            height: h,
            zx: surface.zx.data(),
            zy: surface.zy.data(),
            zxx: surface.zxx.data(),
            zxy: surface.zxy.data(),
            zyy: surface.zyy.data(),
        };
        let mut pair = |stage: &str, on_gpu: &mut dyn FnMut(), on_cpu: &mut dyn FnMut()| {
            group.bench_function(BenchmarkId::new(format!("{stage}/gpu"), &size), |b| {
                b.iter(&mut *on_gpu)
            });
            group.bench_function(BenchmarkId::new(format!("{stage}/cpu"), &size), |b| {
                b.iter(&mut *on_cpu)
            });
        };
        pair(
            "height_map",
            &mut || {
                drop(black_box(
                    height_map::height_above_plane(&engine, &depth, &plane, &cam).unwrap(),
                ))
            },
            &mut || drop(black_box(height_above_plane(&depth, &plane, &cam))),
        );
        pair(
            "bspline_surface",
            &mut || {
                let s =
                    bspline_surface::fit(&engine, &hm.height, &hm.has_data, &p.surface, pixel_mm);
                drop(black_box(s.unwrap()))
            },
            &mut || drop(black_box(fit().maps(pixel_mm))),
        );
        pair(
            "shape_index",
            &mut || drop(black_box(shape_index::run(&engine, &maps, tol).unwrap())),
            &mut || {
                let (k1, k2) = curvature_maps(&surface, &hm.garment);
                drop(black_box(shape_index_maps(&k1, &k2, &hm.garment, tol)))
            },
        );
        let radius = p.shape_index.majority_radius;
        pair(
            "majority_filter",
            &mut || drop(black_box(majority_filter::run(&engine, &raw_classes, radius).unwrap())),
            &mut || drop(black_box(filtered_classes(&raw_classes, &p.shape_index))),
        );
        pair(
            "lbp",
            &mut || drop(black_box(lbp::run(&engine, &hm.height, &hm.garment, &p.lbp).unwrap())),
            &mut || drop(black_box(lbp_features(&hm.height, &hm.garment, &p.lbp))),
        );
        pair(
            "ridges",
            &mut || drop(black_box(ridges::run(&engine, &levels, &candidates, &p.ridges).unwrap())),
            &mut || drop(black_box(ridges(&levels, &candidates, &p.ridges))),
        );
        pair(
            "contours",
            &mut || {
                let c =
                    contours::run(&engine, &surface.zxx, &surface.zyy, &hm.garment, &p.contours);
                drop(black_box(c.unwrap()))
            },
            &mut || drop(black_box(contours(&lap, &hm.garment, &p.contours))),
        );
        pair(
            "thinning",
            &mut || drop(black_box(thinning::run(&engine, &unthinned).unwrap())),
            &mut || drop(black_box(thin(&unthinned))),
        );
        pair(
            "bsp",
            &mut || {
                let d = bsp::descriptors(&engine, &hm.height, &hm.garment, &ridge_map, &p.bsp);
                drop(black_box(d.unwrap()))
            },
            &mut || drop(black_box(bsp_descriptors(&hm.height, &hm.garment, &ridge_map, &p.bsp))),
        );
        pair(
            "whole_frame",
            &mut || drop(black_box(gpu.extract_features(&depth, None, &p, false).unwrap())),
            &mut || drop(black_box(cpu.extract_features(&depth, None, &p, false).unwrap())),
        );
    }
    group.finish();
}

criterion_group!(benches, gpu_vs_cpu);
criterion_main!(benches);
