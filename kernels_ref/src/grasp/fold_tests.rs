use super::*;
use crate::bspline_surface::{BSplineSurface, SurfaceParams};
use crate::contours::{contours, laplacian, ContourParams};
use crate::curvature::curvature_maps;
use crate::ridges::{coarse_level_k2, ridge_candidates, ridges, RidgeParams};
use crate::rng::SplitMix64;
use crate::shape_index::{filtered_classes, shape_index_maps, ShapeIndexParams};

const W: usize = 160;
const H: usize = 120;
const PIXEL_MM: f64 = 1.5;
/// Control spacing of the test fits (px): 6 mm resolves the 8 mm Gaussian folds below (the
/// pipeline's default 16 px is meant for wrinkles a few centimetres wide).
const SPACING_PX: f64 = 4.0;

/// What the CPU pipeline gives the grasp stage.
struct Stages {
    surface: SurfaceMaps,
    ridges: Mask,
    contours: Mask,
}

/// The stages of `src/pipeline.rs` from the height map to ridges and contours, default
/// parameters except the control spacing.
fn run_stages(height: &Grid<f32>, has_data: &Mask, garment: &Mask, spacing: f64) -> Stages {
    let sp = SurfaceParams { control_spacing_px: spacing, ..SurfaceParams::default() };
    let (sip, rp) = (ShapeIndexParams::default(), RidgeParams::default());
    let fit = BSplineSurface::fit_weighted(height, has_data, &sp).unwrap();
    let surface = fit.maps(PIXEL_MM);
    let (k1, k2) = curvature_maps(&surface, garment);
    let (_, raw) = shape_index_maps(&k1, &k2, garment, sip.planar_tolerance);
    let classes = filtered_classes(&raw, &sip);
    let candidates = ridge_candidates(&classes, garment, &rp);
    let mut levels = vec![k2];
    levels.extend(coarse_level_k2(height, has_data, &candidates, &sp, &rp, PIXEL_MM));
    let ridge_map = ridges(&levels, &candidates, &rp);
    let lap = laplacian(&surface.zxx, &surface.zyy);
    let contour_map = contours(&lap, garment, &ContourParams::default());
    Stages { surface, ridges: ridge_map, contours: contour_map }
}

/// A straight fold through `(x0, y0)` at `angle_deg` from the x axis.
#[derive(Clone, Copy)]
struct Fold {
    x0: f64,
    y0: f64,
    angle_deg: f64,
    amplitude_mm: f64,
    sigma_mm: f64,
}

impl Fold {
    /// Signed distance (px) of pixel `(x, y)` from the crest line.
    fn offset_px(&self, x: f64, y: f64) -> f64 {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        -(x - self.x0) * s + (y - self.y0) * c
    }

    fn height(&self, x: f64, y: f64) -> f64 {
        let d = self.offset_px(x, y) * PIXEL_MM;
        self.amplitude_mm * (-d * d / (2.0 * self.sigma_mm * self.sigma_mm)).exp()
    }

    /// Analytic triplet measures: width `2 s`, height `A (1 - e^-1/2)`.
    fn width_height(&self) -> (f64, f64) {
        (2.0 * self.sigma_mm, self.amplitude_mm * (1.0 - (-0.5f64).exp()))
    }
}

fn folds_height(folds: &[Fold]) -> Grid<f32> {
    Grid::from_fn(W, H, |x, y| {
        folds.iter().map(|f| f.height(x as f64, y as f64)).sum::<f64>() as f32
    })
}

fn all() -> Mask {
    Mask::new(W, H, true)
}

/// Low limits, so the tests see every triplet the geometry gives.
pub(super) fn permissive() -> GraspParams {
    GraspParams { min_width_mm: 0.0, min_height_mm: 1e-3, ..GraspParams::default() }
}

fn candidates_of(
    height: &Grid<f32>,
    region: &Mask,
    p: &GraspParams,
) -> (Stages, Vec<GraspCandidate>) {
    let st = run_stages(height, &all(), &all(), SPACING_PX);
    let c = grasp_candidates(&st.surface, height, &st.ridges, &st.contours, region, PIXEL_MM, p)
        .unwrap();
    (st, c)
}

#[test]
fn gaussian_fold_triplets_sit_on_the_crest_and_inflection_lines() {
    for angle in [0.0, 30.0, 45.0, 90.0] {
        let fold = Fold { x0: 80.0, y0: 60.0, angle_deg: angle, amplitude_mm: 15.0, sigma_mm: 8.0 };
        let height = folds_height(&[fold]);
        let (st, c) = candidates_of(&height, &all(), &GraspParams::default());
        let (want_w, want_h) = fold.width_height();
        let s_px = fold.sigma_mm / PIXEL_MM;
        // The crest crosses the image over ~120-185 px; thinning and the walks' image-edge
        // ends shorten it by about 10 px each end.
        assert!(c.len() >= 80, "{angle} deg: {} candidates", c.len());
        let (mut max_crest, mut max_side, mut max_dw, mut max_dh) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for g in &c {
            assert!(st.ridges[(g.ridge[0], g.ridge[1])]);
            let crest = fold.offset_px(g.ridge[0] as f64, g.ridge[1] as f64);
            let sides = g.contours.map(|q| fold.offset_px(q[0] as f64, q[1] as f64));
            assert!(
                crest.abs() <= 2.0,
                "{angle} deg: ridge {:?} {crest} px off the crest",
                g.ridge
            );
            assert!(sides[0] * sides[1] < 0.0, "{angle} deg: contours on one side: {g:?}");
            for side in sides {
                assert!(
                    (side.abs() - s_px).abs() <= 2.0,
                    "{angle} deg: contour {side} px from the crest, want {s_px}: {g:?}"
                );
                max_side = max_side.max((side.abs() - s_px).abs());
            }
            assert!((g.width_mm - want_w).abs() <= 3.0, "{angle} deg: width {}", g.width_mm);
            assert!((g.height_mm - want_h).abs() <= 1.5, "{angle} deg: height {}", g.height_mm);
            assert!((g.flatness - g.width_mm / g.height_mm).abs() < 1e-12);
            max_crest = max_crest.max(crest.abs());
            max_dw = max_dw.max((g.width_mm - want_w).abs());
            max_dh = max_dh.max((g.height_mm - want_h).abs());
        }
        println!(
            "{angle} deg: {} candidates, worst: crest {max_crest:.2} px, contour {max_side:.2} px, \
             width {max_dw:.2} mm, height {max_dh:.2} mm",
            c.len()
        );
    }
}

#[test]
fn candidates_stay_in_the_region() {
    for angle in [0.0, 45.0] {
        let fold = Fold { x0: 80.0, y0: 60.0, angle_deg: angle, amplitude_mm: 15.0, sigma_mm: 8.0 };
        let height = folds_height(&[fold]);
        let left = Mask::from_fn(W, H, |x, _| x < W / 2);
        let (st, c) = candidates_of(&height, &left, &GraspParams::default());
        let (_, everywhere) = candidates_of(&height, &all(), &GraspParams::default());
        assert!(!c.is_empty());
        assert!(everywhere.iter().any(|g| g.ridge[0] >= W / 2), "the right half has candidates");
        for g in &c {
            assert!(st.ridges[(g.ridge[0], g.ridge[1])]);
            assert!(left[(g.ridge[0], g.ridge[1])]);
            assert!(g.contours.iter().all(|q| left[(q[0], q[1])]), "{g:?}");
        }
        // The region only removes candidates: the kept ones are the same triplets.
        for g in &c {
            assert!(everywhere.contains(g));
        }
    }
}

#[test]
fn a_tall_narrow_fold_ranks_before_a_low_wide_one() {
    let narrow = Fold { x0: 80.0, y0: 32.0, angle_deg: 10.0, amplitude_mm: 20.0, sigma_mm: 6.0 };
    let wide = Fold { x0: 80.0, y0: 88.0, angle_deg: 10.0, amplitude_mm: 12.0, sigma_mm: 15.0 };
    let height = folds_height(&[narrow, wide]);
    let (_, c) = candidates_of(&height, &all(), &permissive());
    let off = |f: &Fold, g: &GraspCandidate| f.offset_px(g.ridge[0] as f64, g.ridge[1] as f64);
    let on_narrow = |g: &GraspCandidate| off(&narrow, g).abs() < off(&wide, g).abs();
    for g in &c {
        // The wide fold's crest (s = 10 px) bends by up to 5 px where it meets the image
        // border, the fit's edge effect.
        let (d, tol) = if on_narrow(g) { (off(&narrow, g), 2.0) } else { (off(&wide, g), 5.0) };
        assert!(d.abs() <= tol, "{g:?} is {d} px off its crest");
    }
    let n_narrow = c.iter().filter(|g| on_narrow(g)).count();
    let n_wide = c.len() - n_narrow;
    assert!(n_narrow >= 50 && n_wide >= 50, "{n_narrow} narrow, {n_wide} wide");
    // Sorted, and every narrow-fold candidate before every wide-fold one.
    assert!(c.windows(2).all(|p| p[0].flatness <= p[1].flatness));
    assert!(c[..n_narrow].iter().all(on_narrow));
    let (wn, hn) = narrow.width_height();
    let (ww, hw) = wide.width_height();
    println!(
        "narrow: flatness {:.2}..{:.2} (analytic {:.2}); wide: {:.2}..{:.2} (analytic {:.2})",
        c[0].flatness,
        c[n_narrow - 1].flatness,
        wn / hn,
        c[n_narrow].flatness,
        c.last().unwrap().flatness,
        ww / hw
    );
}

#[test]
fn a_plane_gives_no_candidates() {
    let tilted = Grid::from_fn(W, H, |x, y| (0.2 * x as f64 - 0.1 * y as f64 + 30.0) as f32);
    let (st, c) = candidates_of(&tilted, &all(), &permissive());
    assert_eq!(st.ridges.count(), 0);
    assert!(c.is_empty());
    let flat = Grid::new(W, H, 0.0f32);
    assert!(candidates_of(&flat, &all(), &permissive()).1.is_empty());
}

#[test]
fn nan_holes_do_not_panic_and_stop_the_walks() {
    let fold = Fold { x0: 80.0, y0: 60.0, angle_deg: 30.0, amplitude_mm: 15.0, sigma_mm: 8.0 };
    let clean = folds_height(&[fold]);
    // Holes of radius 4 px on the crest, on a flank and on the flat cloth.
    let holes = [(60.0, 48.0), (100.0, 78.0), (120.0, 20.0)];
    let in_hole = |x: usize, y: usize| {
        holes.iter().any(|&(hx, hy)| (x as f64 - hx).hypot(y as f64 - hy) <= 4.0)
    };
    let has_data = Mask::from_fn(W, H, |x, y| !in_hole(x, y));
    let holed = Grid::from_fn(W, H, |x, y| if in_hole(x, y) { f32::NAN } else { clean[(x, y)] });
    // The fit sees the holes as missing data seeded with 0, as a filled height map would be.
    let seeded = Grid::from_fn(W, H, |x, y| if in_hole(x, y) { 0.0 } else { clean[(x, y)] });
    let st = run_stages(&seeded, &has_data, &all(), SPACING_PX);
    let p = GraspParams::default();
    let c = grasp_candidates(&st.surface, &holed, &st.ridges, &st.contours, &all(), PIXEL_MM, &p)
        .unwrap();
    assert!(c.len() >= 40, "{}", c.len());
    println!("with holes: {} candidates", c.len());
    for g in &c {
        assert!(g.width_mm.is_finite() && g.height_mm.is_finite() && g.flatness.is_finite());
        // No walk went through a hole: the straight segments ridge-contour avoid them.
        for q in g.contours {
            for k in 0..=20 {
                let t = k as f64 / 20.0;
                let x = g.ridge[0] as f64 + t * (q[0] as f64 - g.ridge[0] as f64);
                let y = g.ridge[1] as f64 + t * (q[1] as f64 - g.ridge[1] as f64);
                assert!(!in_hole(x.round() as usize, y.round() as usize), "{g:?}");
            }
        }
    }
    // NaN in the surface maps themselves is skipped too.
    let mut s = st.surface;
    s.zxx.data_mut().iter_mut().step_by(3).for_each(|v| *v = f32::NAN);
    let c2 = grasp_candidates(&s, &holed, &st.ridges, &st.contours, &all(), PIXEL_MM, &p).unwrap();
    assert!(c2.len() < c.len());
}

/// A 640 x 480 frame of random Gaussian folds (lengths limited by a Gaussian envelope along
/// the crest), for timings: `cargo test --release -p kernels_ref grasp_timing -- --ignored
/// --nocapture`.
#[test]
#[ignore]
fn grasp_timing_on_a_wrinkled_frame() {
    use std::time::Instant;
    let (w, h) = (640usize, 480usize);
    let mut rng = SplitMix64::new(2017);
    let folds: Vec<[f64; 6]> = (0..14)
        .map(|_| {
            let mut u = || rng.next_f64();
            [
                u() * w as f64,
                u() * h as f64,
                u() * std::f64::consts::PI,
                10.0 + 25.0 * u(),  // amplitude mm
                8.0 + 14.0 * u(),   // sigma mm
                60.0 + 120.0 * u(), // half-length px
            ]
        })
        .collect();
    let height = Grid::par_from_fn(w, h, |x, y| {
        let mut z = 0.0f64;
        for f in &folds {
            let (s, c) = f[2].sin_cos();
            let (dx, dy) = (x as f64 - f[0], y as f64 - f[1]);
            let (across, along) = ((-dx * s + dy * c) * PIXEL_MM, dx * c + dy * s);
            z += f[3]
                * (-across * across / (2.0 * f[4] * f[4])).exp()
                * (-along * along / (2.0 * f[5] * f[5])).exp();
        }
        z as f32
    });
    let full = Mask::new(w, h, true);
    let t0 = Instant::now();
    let st = run_stages(&height, &full, &full, 8.0);
    let stages_ms = t0.elapsed().as_secs_f64() * 1e3;
    let p = GraspParams::default();
    let run = |p: &GraspParams| {
        grasp_candidates(&st.surface, &st.surface.z, &st.ridges, &st.contours, &full, PIXEL_MM, p)
            .unwrap()
    };
    let reps = 20;
    let t1 = Instant::now();
    let mut c = Vec::new();
    for _ in 0..reps {
        c = run(&p);
    }
    let grasp_ms = t1.elapsed().as_secs_f64() * 1e3 / reps as f64;
    println!(
        "640x480, {} ridge px, {} contour px: stages up to contours {stages_ms:.0} ms; \
         grasp_candidates {grasp_ms:.2} ms, {} candidates (default params)",
        st.ridges.count(),
        st.contours.count(),
        c.len()
    );
    if let (Some(a), Some(b)) = (c.first(), c.last()) {
        println!("  flatness {:.2} .. {:.2}", a.flatness, b.flatness);
    }
    let variants: [(&str, GraspParams); 9] = [
        ("max_search_px 30", GraspParams { max_search_px: 30.0, ..p.clone() }),
        ("max_search_px 120", GraspParams { max_search_px: 120.0, ..p.clone() }),
        ("max_width_mm 40", GraspParams { max_width_mm: 40.0, ..p.clone() }),
        ("max_width_mm 160", GraspParams { max_width_mm: 160.0, ..p.clone() }),
        ("min_width_mm 0", GraspParams { min_width_mm: 0.0, ..p.clone() }),
        ("min_width_mm 20", GraspParams { min_width_mm: 20.0, ..p.clone() }),
        ("min_height_mm 2", GraspParams { min_height_mm: 2.0, ..p.clone() }),
        ("min_height_mm 10", GraspParams { min_height_mm: 10.0, ..p.clone() }),
        (
            "no limits",
            GraspParams {
                max_search_px: 1e5,
                min_width_mm: 0.0,
                max_width_mm: f64::INFINITY,
                min_height_mm: 1e-9,
                max_height_mm: f64::INFINITY,
            },
        ),
    ];
    for (name, q) in &variants {
        println!("  {name}: {} candidates", run(q).len());
    }
}
