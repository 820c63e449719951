//! The pipeline on the three real CTU depth maps (ASUS Xtion, 640x480, 16-bit PNG in mm, no
//! mask) with the default parameters: cloD01158 wrinkled polo, cloD00023 flat trousers,
//! cloD02321 folded trousers.

use crate::common;

use clothsort::features::Backend;
use clothsort::features::{features_of_files, FrameFeatures};
use clothsort::io::DepthReadOptions;
use clothsort::params::CheckedParams;
use common::*;
use std::sync::OnceLock;

const POLO: &str = "cloD01158";
const FLAT: &str = "cloD00023";
const FOLDED: &str = "cloD02321";
const FRAMES: [&str; 3] = [POLO, FLAT, FOLDED];

fn read() -> DepthReadOptions {
    DepthReadOptions::default()
}

fn extract(name: &str) -> FrameFeatures {
    let cpu = Backend::cpu();
    features_of_files(&cpu, &real_frame(name), None, &read(), &CheckedParams::default(), true)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Each frame extracted once for all tests of this file (the runs are deterministic, which
/// `pipeline_is_deterministic` checks on its own runs).
fn frame(name: &str) -> &'static FrameFeatures {
    static ALL: OnceLock<Vec<FrameFeatures>> = OnceLock::new();
    let all = ALL.get_or_init(|| FRAMES.iter().map(|n| extract(n)).collect());
    &all[FRAMES.iter().position(|n| *n == name).unwrap()]
}

/// Bounding box `(x0, y0, x1, y1)` (inclusive) of the garment.
fn garment_box(f: &FrameFeatures) -> (usize, usize, usize, usize) {
    let g = &f.heights.garment;
    let mut b = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..g.height() {
        for x in 0..g.width() {
            if g[(x, y)] {
                b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
            }
        }
    }
    b
}

/// Share of each shape class among the classified garment pixels (from the L2 block: the
/// normalisation keeps the counts' proportions).
fn class_shares(si: &[f32]) -> Vec<f64> {
    let sum: f64 = si.iter().map(|&v| v as f64).sum();
    si.iter().map(|&v| v as f64 / sum).collect()
}

#[test]
fn table_plane_fits_and_garment_is_found() {
    for name in FRAMES {
        let f = frame(name);
        let (n, b) = (f.heights.garment.count(), garment_box(f));
        eprintln!(
            "{name}: rms {:.3} mm, inliers {}, garment {n} px, box {b:?}, invalid {}, filled {}",
            f.heights.plane.rms_mm,
            f.heights.plane.inliers,
            f.heights.invalid_pixels,
            f.heights.filled_garment_pixels
        );
        assert_eq!((f.width, f.height), (640, 480));
        assert!(f.heights.plane.rms_mm < 3.0, "{name}: rms {}", f.heights.plane.rms_mm);
        assert!((20_000..150_000).contains(&n), "{name}: garment {n} px");
        // The sensor's warped table edge on the left must not be taken for garment.
        assert!(b.0 >= 40, "{name}: garment box {b:?} reaches the left edge");
        assert!(b.2 < 640 && b.3 < 480 && b.0 < b.2 && b.1 < b.3, "{name}: box {b:?}");
        // The table is most of the frame.
        assert!(
            f.heights.plane.inliers > 640 * 480 / 4,
            "{name}: {} inliers",
            f.heights.plane.inliers
        );
    }
}

/// Share of the garment pixels without a shape class (planar within the tolerance).
fn planar_share(f: &FrameFeatures) -> f64 {
    let (g, c) = (&f.heights.garment, &f.maps.as_ref().unwrap().classes);
    let planar = g.data().iter().zip(c.data()).filter(|(&g, &c)| g && c == 0).count();
    planar as f64 / g.count() as f64
}

#[test]
fn wrinkled_polo_and_flat_trousers_differ_in_shape_index() {
    let (polo, flat) = (frame(POLO), frame(FLAT));
    let l1: f64 =
        polo.blocks.si.iter().zip(&flat.blocks.si).map(|(a, b)| (a - b).abs() as f64).sum();
    let (sp, sf) = (class_shares(&polo.blocks.si), class_shares(&flat.blocks.si));
    let concave = |s: &[f64]| s[..4].iter().sum::<f64>();
    let (pp, pf) = (planar_share(polo), planar_share(flat));
    eprintln!("L1 {l1:.3}; concave share polo {:.3} flat {:.3}", concave(&sp), concave(&sf));
    eprintln!("planar share polo {pp:.3} flat {pf:.3}");
    for name in FRAMES {
        assert!((l2(&frame(name).blocks.si) - 1.0).abs() < 1e-5, "{name}: si not unit length");
    }
    // Measured: L1 0.746; concave (cup..saddle rut) shares 0.395 vs 0.256; planar shares
    // 0.109 vs 0.333. Thresholds keep about half of each margin.
    assert!(l1 > 0.4, "si L1 distance {l1}");
    assert!(concave(&sp) > concave(&sf) + 0.07, "concave {sp:?} vs {sf:?}");
    assert!(pf > 2.0 * pp, "planar share flat {pf} vs polo {pp}");
}

#[test]
fn polo_has_wrinkle_features() {
    let f = frame(POLO);
    eprintln!(
        "polo: ridges {}, contours {}, tsd pairs {}, bsp {}",
        f.ridge_pixels,
        f.contour_pixels,
        f.tsd_pairs,
        f.bsp.len()
    );
    assert!(f.tsd_pairs > 0);
    assert!((l2(&f.blocks.tsd) - 1.0).abs() < 1e-5, "tsd norm {}", l2(&f.blocks.tsd));
    assert!(!f.bsp.is_empty());
    for d in &f.bsp {
        assert!(d.iter().all(|v| v.is_finite()));
        assert!(d.iter().map(|&v| v as f64).sum::<f64>().abs() < 1e-2, "descriptor {d:?}");
    }
    // The polo's wrinkles give more ridge pixels per garment pixel than the flat trousers
    // (measured 1559 / 73272 = 0.021 vs 395 / 46570 = 0.0085).
    let flat = frame(FLAT);
    let density = |f: &FrameFeatures| f.ridge_pixels as f64 / f.heights.garment.count() as f64;
    eprintln!("ridge density polo {:.4} flat {:.4}", density(f), density(flat));
    assert!(density(f) > 1.5 * density(flat));
}

#[test]
fn pipeline_is_deterministic() {
    for name in [POLO, FOLDED] {
        let (a, b) = (extract(name), extract(name));
        assert_eq!(a.blocks, b.blocks, "{name}: blocks differ between runs");
        assert_eq!(a.bsp, b.bsp, "{name}: bsp differs between runs");
        assert_eq!(a.heights.garment, b.heights.garment);
        assert_eq!(a.heights.plane.plane, b.heights.plane.plane);
        assert_eq!(
            (a.ridge_pixels, a.contour_pixels, a.tsd_pairs),
            (b.ridge_pixels, b.contour_pixels, b.tsd_pairs)
        );
    }
}

#[test]
fn skipping_finddd_changes_nothing_else() {
    let params = CheckedParams::default().with_finddd(false);
    let skipped =
        features_of_files(&Backend::cpu(), &real_frame(POLO), None, &read(), &params, false)
            .unwrap();
    let full = frame(POLO);
    assert!(skipped.finddd.is_empty());
    assert!(!full.finddd.is_empty());
    assert_eq!(skipped.blocks, full.blocks);
    assert_eq!(skipped.bsp, full.bsp);
    assert_eq!(skipped.heights.plane.plane, full.heights.plane.plane);
    assert_eq!(
        (skipped.ridge_pixels, skipped.contour_pixels),
        (full.ridge_pixels, full.contour_pixels)
    );
}
