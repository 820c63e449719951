//! The whole pipeline on noise-free analytic surfaces over a flat table at 1000 mm, 1 px = 1 mm:
//! each shape must get its shape-index class, curvatures, ridges, contours and TSD bin.

use crate::common;

use common::*;
use kernels_ref::grid::Grid;
use kernels_ref::shape_index::SI_CLASS_NAMES;
use std::f64::consts::TAU;

const W: usize = 200;
const H: usize = 160;
const CX: f64 = 100.0;
const CY: f64 = 80.0;

/// Class at `(x, y)` with a readable message when it is not `want`.
fn assert_class(classes: &Grid<u8>, x: usize, y: usize, want: u8) {
    let got = classes[(x, y)];
    let name = |c: u8| if c == 0 { "none" } else { SI_CLASS_NAMES[c as usize - 1] };
    assert_eq!(
        got,
        want,
        "class at ({x}, {y}) is {got} ({}), want {want} ({})",
        name(got),
        name(want)
    );
}

/// `|a - b| <= tol * |b|`.
fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs()
}

#[test]
fn flat_table_has_no_shape_class() {
    let depth = depth_frame(W, H, |_, _| 0.0);
    let labels = label_mask(W, H, |x, y| inside(x, 40, 160) && inside(y, 30, 130));
    let f = run(&depth, Some(&labels), &analytic_params(8.0));
    assert_eq!(f.heights.garment.count(), 120 * 100);
    assert!(f.heights.plane.rms_mm < 1e-6, "rms {}", f.heights.plane.rms_mm);
    let m = maps(&f);
    assert_eq!(m.classes.data().iter().filter(|&&c| c != 0).count(), 0);
    assert!(m.shape_index.data().iter().all(|s| s.is_nan()));
    assert_eq!(f.blocks.si, vec![0.0; 9]);
    assert_eq!((f.ridge_pixels, f.tsd_pairs), (0, 0));
    assert!(f.bsp.is_empty());
    // Without a mask nothing stands above the threshold: the frame has no garment.
    let err = clothsort::features::extract_features(&depth, None, &analytic_params(8.0), false)
        .expect_err("a bare table has no garment");
    assert!(err.to_string().contains("no garment"), "{err}");
}

const R: f64 = 60.0;
const CAP: f64 = 25.0;

/// A sphere cap of radius R and height CAP (sign `s`: +1 bump, -1 dent) at `(cx, cy)`, exact
/// within 25 px of the apex and joined C2 to the table by 70 px (see `smooth_cap`).
fn cap_at(x: f64, y: f64, (cx, cy): (f64, f64), s: f64) -> f64 {
    s * smooth_cap((x - cx).hypot(y - cy), R, CAP, 25.0, 70.0)
}
fn cap(x: f64, y: f64, s: f64) -> f64 {
    cap_at(x, y, (CX, CY), s)
}

/// A larger frame for shapes raised on a plateau: the plateau's C2 walls (30 mm over 30 px)
/// stay 100 px from the centre, out of reach of the spline's ringing.
const PW: usize = 300;
const PH: usize = 280;
const PC: (f64, f64) = (150.0, 140.0);
const RECT: (f64, f64, f64, f64) = (10.0, 290.0, 10.0, 270.0);
fn on_rect(x: usize, y: usize) -> bool {
    inside(x, 10, 290) && inside(y, 10, 270)
}

#[test]
fn sphere_cap_is_a_cap_with_curvature_one_over_r() {
    // Garment found by the height threshold (no mask).
    let depth = depth_frame(W, H, |x, y| cap(x, y, 1.0));
    let f = run(&depth, None, &analytic_params(8.0));
    // The threshold (3 mm) finds a disc of radius 45..60 px (52 px: 8502 px measured).
    let found = f.heights.garment.count() as f64;
    let disc_of = |r: f64| std::f64::consts::PI * r * r;
    assert!(found > disc_of(45.0) && found < disc_of(60.0), "garment {found} px");
    let m = maps(&f);
    assert_class(&m.classes, 100, 80, 9);
    // In a disc of 15 px around the apex both curvatures are -1/R within 5%, class cap.
    let mut worst = 0.0f64;
    for (x, y) in disc(CX, CY, 15.0, W, H) {
        let (k1, k2) = curvatures(m, x, y);
        worst = worst.max((k1 * R + 1.0).abs()).max((k2 * R + 1.0).abs());
        assert!(close(k1, -1.0 / R, 0.05) && close(k2, -1.0 / R, 0.05), "({x},{y}) {k1} {k2}");
        assert_class(&m.classes, x, y, 9);
    }
    eprintln!("sphere cap: worst relative curvature error {worst:.4}");
    // The cap dominates the histogram.
    let top = (0..9).max_by(|&a, &b| f.blocks.si[a].total_cmp(&f.blocks.si[b])).unwrap();
    assert_eq!(top + 1, 9, "si block {:?}", f.blocks.si);
}

#[test]
fn spherical_cup_is_a_cup() {
    // A plateau 30 mm above the table with the mirrored cap pressed 25 mm into it.
    let depth =
        depth_frame(PW, PH, |x, y| 30.0 * window(x, y, RECT, 30.0) + cap_at(x, y, PC, -1.0));
    let labels = label_mask(PW, PH, on_rect);
    let f = run(&depth, Some(&labels), &analytic_params(8.0));
    let m = maps(&f);
    let mut worst = 0.0f64;
    for (x, y) in disc(PC.0, PC.1, 15.0, PW, PH) {
        assert_class(&m.classes, x, y, 1);
        let (k1, k2) = curvatures(m, x, y);
        worst = worst.max((k1 * R - 1.0).abs()).max((k2 * R - 1.0).abs());
        assert!(close(k1, 1.0 / R, 0.05) && close(k2, 1.0 / R, 0.05), "({x},{y}) {k1} {k2}");
    }
    eprintln!("cup: worst relative curvature error {worst:.4}");
}

#[test]
fn cylinder_ridge_is_a_ridge() {
    // A cylinder of radius R along y, 25 mm high, over the full frame height, joined to the
    // table like the cap (a whole half-cylinder would meet it with a vertical wall).
    let depth = depth_frame(W, H, |x, _| smooth_cap((x - CX).abs(), R, CAP, 25.0, 70.0));
    let labels = label_mask(W, H, |x, _| x.abs_diff(100) < 70);
    // Ridge strength -k2 = 1/R = 0.0167 1/mm is below the default thresholds (0.03, 0.025,
    // 0.02, tuned for real wrinkles); 0.01 at every level lets the crest through.
    let mut p = (*analytic_params(8.0)).clone();
    p.ridges.thresholds = vec![0.01; 3];
    let f = run(&depth, Some(&labels), &p.check().unwrap());
    let m = maps(&f);
    let mut worst = (0.0f64, 0.0f64);
    for y in 0..H {
        for x in 95..=105 {
            assert_class(&m.classes, x, y, 7);
        }
        let (k1, k2) = curvatures(m, 100, y);
        worst = (worst.0.max(k1.abs() * R), worst.1.max((k2 * R + 1.0).abs()));
        assert!(k1.abs() < 0.05 / R, "row {y}: k1 {k1}");
        assert!(close(k2, -1.0 / R, 0.05), "row {y}: k2 {k2}");
    }
    eprintln!("cylinder: max |k1| R {:.4}, max |k2 R + 1| {:.4}", worst.0, worst.1);
    // The crest is a ridge line at x = 100.
    assert!(f.ridge_pixels > 0);
    let r = &m.ridges;
    for y in 0..H {
        for x in 0..W {
            if r[(x, y)] {
                assert!(x.abs_diff(100) <= 1, "ridge pixel ({x}, {y}) off the crest");
            }
        }
    }
}

#[test]
fn saddle_is_a_saddle() {
    // h = 40 + (x^2 - y^2) / (2 a) about the centre, a = 100 mm: k = +-1/a there.
    let a = 100.0;
    let depth = depth_frame(PW, PH, |x, y| {
        let (u, v) = (x - PC.0, y - PC.1);
        window(x, y, RECT, 30.0) * (40.0 + (u * u - v * v) / (2.0 * a))
    });
    let labels = label_mask(PW, PH, on_rect);
    let f = run(&depth, Some(&labels), &analytic_params(8.0));
    let m = maps(&f);
    for (x, y) in disc(PC.0, PC.1, 10.0, PW, PH) {
        assert_class(&m.classes, x, y, 5);
    }
    let (k1, k2) = curvatures(m, 150, 140);
    eprintln!("saddle: k1 a {:.4}, k2 a {:.4}", k1 * a, k2 * a);
    assert!(close(k1, 1.0 / a, 0.05) && close(k2, -1.0 / a, 0.05), "{k1} {k2}");
}

/// Sine wrinkles along x, A = 10 mm, L = 80 px, 20 mm above the table, over the full frame
/// width and rows `SINE_Y0..SINE_Y1` (C2 walls 24 px wide); table above and below.
const SW: usize = 240;
const SH: usize = 240;
const SINE_Y0: usize = 20;
const SINE_Y1: usize = 220;
const A: f64 = 10.0;
const L: f64 = 80.0;

fn sine_frame() -> (Grid<f32>, Grid<u8>) {
    let (y0, y1) = (SINE_Y0 as f64, SINE_Y1 as f64 - 1.0);
    let depth = depth_frame(SW, SH, |x, y| {
        smoothstep((y - y0).min(y1 - y) / 24.0) * (A * (TAU * x / L).sin() + 20.0)
    });
    (depth, label_mask(SW, SH, |_, y| inside(y, SINE_Y0, SINE_Y1)))
}

/// Distance (px) of `x` from the nearest of `x0 + k period`.
fn off_lines(x: usize, x0: f64, period: f64) -> f64 {
    let phase = (x as f64 - x0).rem_euclid(period);
    phase.min(period - phase)
}

#[test]
fn sine_wrinkles_ridges_contours_and_tsd() {
    let (depth, labels) = sine_frame();
    let f = run(&depth, Some(&labels), &analytic_params(8.0));
    let m = maps(&f);
    // Rows inside the walls, plus three control spacings.
    let (y0, y1) = (SINE_Y0 + 48, SINE_Y1 - 48);
    for y in y0..y1 {
        for x in 0..SW {
            if m.ridges[(x, y)] {
                assert!(off_lines(x, L / 4.0, L) <= 1.0, "ridge pixel ({x}, {y}) off a crest");
            }
            if m.contours[(x, y)] && (8..SW - 8).contains(&x) {
                assert!(off_lines(x, 0.0, L / 2.0) <= 1.0, "contour ({x}, {y}) off an inflection");
            }
        }
    }
    // Every crest (20, 100, 180) and inner inflection line (40 .. 200) is found on every row.
    for y in y0..y1 {
        for c in [20usize, 100, 180] {
            assert!((c - 1..=c + 1).any(|x| m.ridges[(x, y)]), "crest {c} row {y}");
        }
        for c in [40usize, 80, 120, 160, 200] {
            assert!((c - 1..=c + 1).any(|x| m.contours[(x, y)]), "inflection {c} row {y}");
        }
    }
    // TSD: width L/4 = 20 px -> bin floor((20 - 5) / 4.5) = 3, height A = 10 mm -> bin 1.
    let t = &f.blocks.tsd;
    assert_eq!(t.len(), 100);
    assert!((l2(t) - 1.0).abs() < 1e-5);
    let top = (0..100).max_by(|&a, &b| t[a].total_cmp(&t[b])).unwrap();
    let nonzero: Vec<(usize, f32)> = (0..100).filter(|&i| t[i] > 0.0).map(|i| (i, t[i])).collect();
    eprintln!(
        "sine: {} ridge / {} contour px, {} tsd pairs; tsd {nonzero:?}",
        f.ridge_pixels, f.contour_pixels, f.tsd_pairs
    );
    assert_eq!(top, 10 * 3 + 1, "tsd block {nonzero:?}");
}

#[test]
fn sine_wrinkles_give_centred_bsp_descriptors() {
    let (depth, labels) = sine_frame();
    let f = run(&depth, Some(&labels), &analytic_params(8.0));
    assert!(!f.bsp.is_empty());
    let mut spread = 0.0f64;
    for d in &f.bsp {
        let sum: f64 = d.iter().map(|&v| v as f64).sum();
        assert!(sum.abs() < 1e-3, "descriptor sums to {sum}: {d:?}");
        spread = spread.max(d.iter().map(|v| v.abs() as f64).fold(0.0, f64::max));
    }
    // Patches around crests are curved, not flat: the descriptors carry the shape.
    eprintln!("bsp: {} descriptors, largest |control| {spread:.3} mm", f.bsp.len());
    assert!(spread > 1.0, "largest |control| {spread}");
}

#[test]
fn invalid_pixels_are_filled_and_classes_survive() {
    let labels = label_mask(W, H, |x, y| cap(x as f64, y as f64, 1.0) > 0.0);
    let clean = depth_frame(W, H, |x, y| cap(x, y, 1.0));
    let mut punched = clean.clone();
    let mut holes = 0;
    // A 5x5 hole on the apex, a 3x3 hole on the flank and a scatter of single pixels.
    let mut punch = |x: usize, y: usize| {
        if labels[(x, y)] == LABEL_GARMENT && !punched[(x, y)].is_nan() {
            punched[(x, y)] = f32::NAN;
            holes += 1;
        }
    };
    (98..103).for_each(|x| (78..83).for_each(|y| punch(x, y)));
    (120..123).for_each(|x| (70..73).for_each(|y| punch(x, y)));
    (0..40).for_each(|k| punch(70 + (k * 7) % 60, 55 + (k * 11) % 50));
    let p = analytic_params(8.0);
    let a = run(&clean, Some(&labels), &p);
    let b = run(&punched, Some(&labels), &p);
    assert!(holes > 60, "{holes}");
    assert_eq!(b.heights.filled_garment_pixels, holes);
    assert_eq!(b.heights.invalid_pixels, holes);
    assert_eq!(a.heights.filled_garment_pixels, 0);
    let (ca, cb) = (&maps(&a).classes, &maps(&b).classes);
    for (x, y) in disc(CX, CY, 15.0, W, H) {
        assert_class(cb, x, y, 9);
    }
    let garment = &b.heights.garment;
    let n = garment.count();
    let same = (0..ca.len()).filter(|&i| garment.data()[i] && ca.data()[i] == cb.data()[i]).count();
    eprintln!("punched {holes}: {same} / {n} garment classes unchanged");
    assert!(same as f64 >= 0.99 * n as f64, "{same} / {n}");
}
