//! Known-answer tests of the segmentation and the on-top decision.

mod properties;
mod scenes;
mod timing;

use super::*;
use scenes::*;

/// Segmentation and occlusion of a scene with the default parameters.
fn segment_and_occlusion(scene: &Scene) -> (Segmentation, Occlusion) {
    let s = scene.segment();
    let occ = occlusion(&s, &scene.height, &OcclusionParams::default()).unwrap();
    (s, occ)
}

#[test]
fn two_separate_garments_give_two_matching_segments() {
    for (noise, seed) in [(0.0, 0), (0.5, 1), (1.0, 2)] {
        let scene = two_apart(noise, seed);
        let (s, occ) = segment_and_occlusion(&scene);
        assert_eq!(s.count(), 2, "noise {noise}");
        for (g, iou) in best_ious(&s, &scene).into_iter().enumerate() {
            assert!(iou > 0.95, "garment {g}: IoU {iou:.3} (noise {noise})");
        }
        // They do not touch: nothing covers anything, both are on top.
        assert!(occ.covers.is_empty());
        assert_eq!(occ.on_top, vec![true, true]);
        let larger = if s.segments[0].area >= s.segments[1].area { 1 } else { 2 };
        assert_eq!(target(&s, &occ), Some(larger));
    }
}

#[test]
fn garment_partly_on_another_is_on_top_and_the_target() {
    for (noise, seed) in [(0.0, 0), (0.5, 3), (1.0, 4)] {
        let scene = overlap(noise, seed);
        let (s, occ) = segment_and_occlusion(&scene);
        assert_eq!(s.count(), 2, "noise {noise}");
        let ious = best_ious(&s, &scene);
        assert!(ious.iter().all(|&v| v > 0.9), "IoUs {ious:?} (noise {noise})");
        let (lower, upper) = (segment_of(&s, &scene, 0), segment_of(&s, &scene, 1));
        assert_ne!(lower, upper);
        assert!(occ.on_top[upper as usize - 1] && !occ.on_top[lower as usize - 1]);
        assert_eq!(occ.covers.len(), 1);
        let c = &occ.covers[0];
        assert_eq!((c.over, c.under), (upper, lower));
        // The step is the upper garment's cloth (5 mm) plus its wrinkles where it meets.
        assert!(c.step_mm > 3.0, "step {:.2} mm", c.step_mm);
        // The lower garment is the larger segment, yet the upper one is picked.
        assert!(s.segments[lower as usize - 1].area > s.segments[upper as usize - 1].area);
        assert_eq!(target(&s, &occ), Some(upper));
    }
}

#[test]
fn stack_of_three_has_only_the_top_one_on_top() {
    for (noise, seed) in [(0.0, 0), (0.5, 5), (1.0, 6)] {
        let scene = chain(noise, seed);
        let (s, occ) = segment_and_occlusion(&scene);
        for g in &s.segments {
            println!("{g:?}");
        }
        assert_eq!(s.count(), 3, "noise {noise}");
        let ious = best_ious(&s, &scene);
        assert!(ious.iter().all(|&v| v > 0.9), "IoUs {ious:?} (noise {noise})");
        let [c, b, a] = [0, 1, 2].map(|g| segment_of(&s, &scene, g));
        let mut expected = vec![false; 3];
        expected[a as usize - 1] = true;
        assert_eq!(occ.on_top, expected);
        let pairs: Vec<(u32, u32)> = occ.covers.iter().map(|c| (c.over, c.under)).collect();
        assert!(pairs.contains(&(a, b)) && pairs.contains(&(b, c)), "{pairs:?}");
        assert_eq!(target(&s, &occ), Some(a));
    }
}

#[test]
fn wrinkled_garment_is_not_over_segmented() {
    // Amplitudes 5-15 mm (crest to trough 10-30 mm), wavelengths 60-120 mm: slopes up to 50
    // degrees on the steepest. (15 mm at 60 mm, 57 degrees, splits in two at the default
    // normal weight of 40 mm/rad, tuned on generated piles; it stays one at 20.)
    for (amp, wavelength) in [(5.0, 60.0), (10.0, 70.0), (15.0, 80.0), (12.0, 120.0)] {
        for (noise, seed) in [(0.0, 0), (1.0, 7)] {
            let scene = wrinkled(amp, wavelength, noise, seed);
            let s = scene.segment();
            let largest = s.segments.iter().map(|g| g.area).max().unwrap();
            let share = largest as f64 / scene.pile.count() as f64;
            assert!(
                s.count() == 1 || share > 0.9,
                "amp {amp} mm, wavelength {wavelength} mm, noise {noise}: {} segments, \
                 largest {share:.3}",
                s.count()
            );
        }
    }
}

#[test]
fn thin_garment_on_another_is_separated_without_noise() {
    // 3 mm of cloth is the thinnest layer we expect; with 1 mm noise the defaults merge it
    // in a few percent of seeds (see `default_robustness`), without noise never.
    let scene = thin_top(0.0, 0);
    let (s, occ) = segment_and_occlusion(&scene);
    assert_eq!(s.count(), 2);
    let upper = segment_of(&s, &scene, 1);
    assert_eq!(target(&s, &occ), Some(upper));
}

/// A flat 8 mm garment (60 x 60 px) with four sharp 4 x 4 px bumps 10 mm high, and a 3 x 3 px
/// blob on its own on the table.
fn bumps() -> (Grid<f32>, Mask) {
    let h = Grid::from_fn(80, 64, |x, y| {
        let on_garment = (2..62).contains(&x) && (2..62).contains(&y);
        let bump = [(10, 10), (40, 12), (15, 45), (45, 45)]
            .iter()
            .any(|&(bx, by)| (bx..bx + 4).contains(&x) && (by..by + 4).contains(&y));
        let blob = (70..73).contains(&x) && (30..33).contains(&y);
        match (on_garment, bump, blob) {
            (true, true, _) => 18.0f32,
            (true, false, _) => 8.0,
            (false, _, true) => 6.0,
            _ => 0.0,
        }
    });
    let pile = h.map(|&v| v > 0.0);
    (h, pile)
}

#[test]
fn small_components_merge_into_a_neighbour() {
    let (h, pile) = bumps();
    // The normal term at 20 mm/rad: at the default 40 the bumps' rims split off as well.
    let p = SegmentParams { min_size: 1000, normal_weight: 20.0, ..Default::default() };
    let loose = SegmentParams { min_size: 1, strip_px: 0.0, ..p.clone() };
    let s = segment_pile(&h, &pile, PIXEL_MM, &loose).unwrap();
    // Without the merge passes each bump is its own segment (a 10 mm step), and so is the blob.
    assert_eq!(s.count(), 6);
    // The strip pass alone also takes them (4 x 4 px: mean border distance 1.25).
    let strips = SegmentParams { min_size: 1, ..p.clone() };
    assert_eq!(segment_pile(&h, &pile, PIXEL_MM, &strips).unwrap().count(), 2);
    let s = segment_pile(&h, &pile, PIXEL_MM, &p).unwrap();
    // With it the bumps join the garment; the blob has no neighbour and stays, small as it is.
    assert_eq!(s.count(), 2);
    assert_eq!(s.segments[0].area, 60 * 60);
    assert_eq!(s.segments[1].area, 9);
    assert_eq!(s.segments[1].bbox, [70, 30, 72, 32]);
    for seg in &s.segments {
        assert!(seg.area >= p.min_size || seg.id == 2);
    }
}

#[test]
fn same_result_twice_and_on_one_thread() {
    let scene = chain(1.0, 11);
    let a = scene.segment();
    assert_eq!(a, scene.segment());
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    assert_eq!(a, pool.install(|| scene.segment()));
}

#[test]
fn pixels_without_reading_take_a_neighbours_label() {
    let scene = overlap(0.5, 3);
    let mut h = scene.height.clone();
    // A hole of 7 x 7 px in the lower garment, and a row of holes across the boundary.
    for y in 60..67 {
        for x in 40..47 {
            h[(x, y)] = f32::NAN;
        }
    }
    for x in 110..140 {
        h[(x, 80)] = f32::NAN;
    }
    let s = segment_pile(&h, &scene.pile, PIXEL_MM, &SegmentParams::default()).unwrap();
    assert_eq!(s.count(), 2);
    // Every pile pixel has a label (but the few at the garments' very edges that are below
    // min_height_mm), the hole that of the garment around it.
    for (i, &l) in s.labels.data().iter().enumerate() {
        let v = h.data()[i];
        assert_eq!(l != 0, scene.pile.data()[i] && (v.is_nan() || v >= 1.0));
    }
    let lower = s.labels[(30, 63)];
    assert!((40..47).all(|x| s.labels[(x, 63)] == lower));
    // Heights skip the holes.
    assert!(s.segments.iter().all(|g| g.mean_height_mm.is_finite()));
    // A pile component with no reading at all gets no segment.
    let mut h2 = Grid::new(6, 6, f32::NAN);
    h2[(0, 0)] = 5.0;
    let mut pile2 = Mask::new(6, 6, false);
    for (x, y) in [(0, 0), (1, 0), (4, 4), (5, 4), (4, 5)] {
        pile2[(x, y)] = true;
    }
    let s2 = segment_pile(&h2, &pile2, PIXEL_MM, &SegmentParams::default()).unwrap();
    assert_eq!(s2.count(), 1);
    assert_eq!((s2.labels[(0, 0)], s2.labels[(1, 0)], s2.labels[(4, 4)]), (1, 1, 0));
    assert_eq!(s2.segments[0].area, 2);
}

#[test]
fn empty_and_tiny_inputs() {
    let p = SegmentParams::default();
    // Empty pile.
    let s = segment_pile(&Grid::new(5, 4, 3.0), &Mask::new(5, 4, false), 1.3, &p).unwrap();
    assert_eq!(s.count(), 0);
    assert!(s.labels.data().iter().all(|&l| l == 0));
    let occ = occlusion(&s, &Grid::new(5, 4, 3.0), &OcclusionParams::default()).unwrap();
    assert_eq!(target(&s, &occ), None);
    // 0 x 0, 1 x 1, 2 x 2, 1 x 5.
    assert_eq!(
        segment_pile(&Grid::new(0, 0, 0.0), &Mask::new(0, 0, true), 1.3, &p).unwrap().count(),
        0
    );
    let s = segment_pile(&Grid::new(1, 1, 5.0), &Mask::new(1, 1, true), 1.3, &p).unwrap();
    assert_eq!((s.count(), s.segments[0].area, s.segments[0].bbox), (1, 1, [0, 0, 0, 0]));
    let h = Grid::from_vec(2, 2, vec![5.0, 25.0, 5.0, f32::NAN]);
    let s = segment_pile(&h, &Mask::new(2, 2, true), 1.3, &p).unwrap();
    assert_eq!(s.labels.data(), &[1, 1, 1, 1]);
    assert_eq!(s.segments[0].max_height_mm, 25.0);
    let s = segment_pile(&Grid::new(1, 5, 5.0), &Mask::new(1, 5, true), 1.3, &p).unwrap();
    assert_eq!(s.count(), 1);
}

#[test]
fn bad_input_is_an_error() {
    let p = SegmentParams::default();
    let h = Grid::new(4, 4, 5.0f32);
    assert!(segment_pile(&h, &Mask::new(4, 3, true), 1.3, &p).is_err());
    assert!(segment_pile(&h, &Mask::new(4, 4, true), 0.0, &p).is_err());
    assert!(segment_pile(&h, &Mask::new(4, 4, true), f64::NAN, &p).is_err());
    let bad = SegmentParams { sigma: -1.0, ..Default::default() };
    assert!(segment_pile(&h, &Mask::new(4, 4, true), 1.3, &bad).is_err());
    let s = segment_pile(&h, &Mask::new(4, 4, true), 1.3, &p).unwrap();
    assert!(occlusion(&s, &Grid::new(3, 4, 5.0), &OcclusionParams::default()).is_err());
    let e = edge_weights(&h, &Mask::new(4, 4, true), 1.3, &p).unwrap();
    assert!(felzenszwalb(&e, &Mask::new(2, 2, true), 1.0, 0, 0.0).is_err());
    // Infinite heights are not readings.
    let mut h = h;
    h[(1, 1)] = f32::INFINITY;
    let s = segment_pile(&h, &Mask::new(4, 4, true), 1.3, &p).unwrap();
    assert_eq!(s.count(), 1);
    assert_eq!(s.labels[(1, 1)], 0);
}

#[test]
fn edge_weights_layout_and_plane() {
    // A tilted plane, 0.65 mm per px along x (slope 0.5): every normal is the same, so the
    // weights are the height differences, whatever `normal_weight`.
    let h = Grid::from_fn(5, 4, |x, y| 10.0 + 0.65 * x as f32 + 0.0 * y as f32);
    let p = SegmentParams { sigma: 0.0, ..Default::default() };
    let e = edge_weights(&h, &Mask::new(5, 4, true), 1.3, &p).unwrap();
    assert_eq!(e.data().len(), 4 * 20);
    for y in 0..4 {
        for x in 0..5 {
            for (d, &(dx, dy)) in DIRECTIONS.iter().enumerate() {
                let w = e.weight(x, y, d);
                assert_eq!(w, e.data()[d * 20 + y * 5 + x]);
                let (qx, qy) = (x as isize + dx, y as isize + dy);
                if h.get_signed(qx, qy).is_none() {
                    assert_eq!(w, f32::INFINITY);
                } else {
                    assert!((w - 0.65 * dx.unsigned_abs() as f32).abs() < 1e-4, "{x},{y},{d}: {w}");
                }
            }
        }
    }
}

#[test]
fn edge_weights_normal_term_at_a_crease() {
    // A roof: slope -1 then +1 (45 degrees), apex at x = 3. The apex's normal (central
    // difference) is vertical, its neighbours' are 45 degrees off: the E edge 2 -> 3 weighs
    // 1.3 mm of height plus normal_weight * pi / 4.
    let h = Grid::from_fn(7, 3, |x, _| 20.0 - 1.3 * (x as f32 - 3.0).abs());
    let p = SegmentParams { sigma: 0.0, normal_weight: 10.0, ..Default::default() };
    let e = edge_weights(&h, &Mask::new(7, 3, true), 1.3, &p).unwrap();
    let expected = 1.3 + 10.0 * std::f32::consts::FRAC_PI_4;
    assert!((e.weight(2, 1, 0) - expected).abs() < 1e-4, "{}", e.weight(2, 1, 0));
    // On the flanks the normals agree: height only.
    assert!((e.weight(0, 1, 0) - 1.3).abs() < 1e-4);
    // Along the ridge nothing changes.
    assert!(e.weight(3, 0, 1).abs() < 1e-6);
}

#[test]
fn edge_weights_ignore_the_table_and_invalid_pixels() {
    let h = Grid::from_vec(3, 1, vec![5.0, 0.2, 5.0]);
    let pile = Mask::new(3, 1, true);
    let e = edge_weights(&h, &pile, 1.3, &SegmentParams::default()).unwrap();
    // The middle pixel is below min_height_mm: no edges.
    assert_eq!((e.weight(0, 0, 0), e.weight(1, 0, 0)), (f32::INFINITY, f32::INFINITY));
}

#[test]
fn smoothing_is_masked() {
    // A constant garment beside a wall of 100 mm that is not valid: the smoothing must not
    // see the wall.
    let h = Grid::from_fn(8, 6, |x, _| if x < 5 { 7.0f32 } else { 100.0 });
    let valid = h.map(|&v| v < 50.0);
    let s = smooth_heights(&h, &valid, 1.5);
    for y in 0..6 {
        for x in 0..8 {
            if x < 5 {
                assert!((s[(x, y)] - 7.0).abs() < 1e-5);
            } else {
                assert!(s[(x, y)].is_nan());
            }
        }
    }
    // A spike is spread out, its total kept in the interior.
    let mut spike = Grid::new(15, 15, 0.0f32);
    spike[(7, 7)] = 1.0;
    let s = smooth_heights(&spike, &Mask::new(15, 15, true), 1.0);
    let total: f32 = s.data().iter().sum();
    assert!((total - 1.0).abs() < 1e-3 && s[(7, 7)] < 0.2 && s[(7, 7)] > s[(8, 7)]);
}

/// A segmentation from hand-drawn labels (for testing `occlusion` alone).
fn from_labels(labels: Grid<u32>, height: &Grid<f32>) -> Segmentation {
    let segments = segment_stats(&labels, height);
    Segmentation { labels, segments }
}

#[test]
fn occlusion_from_hand_labels() {
    let labels = Grid::from_fn(20, 10, |x, _| if x < 12 { 1 } else { 2 });
    let p = OcclusionParams::default();
    // Side by side at the same height: no cover; the larger one is the target.
    let flat = Grid::new(20, 10, 5.0f32);
    let s = from_labels(labels.clone(), &flat);
    let occ = occlusion(&s, &flat, &p).unwrap();
    assert_eq!((occ.on_top.clone(), occ.covers.len()), (vec![true, true], 0));
    assert_eq!(target(&s, &occ), Some(1));
    // Segment 2 is 4 mm higher except on 3 of its 10 boundary rows (a wrinkle of segment 1
    // rising to meet it): the median still says it covers 1.
    let h = Grid::from_fn(20, 10, |x, y| match (x < 12, y < 3) {
        (true, true) => 12.0f32,
        (true, false) => 5.0,
        (false, _) => 9.0,
    });
    let s = from_labels(labels.clone(), &h);
    let occ = occlusion(&s, &h, &p).unwrap();
    assert_eq!(occ.on_top, vec![false, true]);
    assert_eq!((occ.covers[0].over, occ.covers[0].under, occ.covers[0].pairs), (2, 1, 10));
    assert_eq!(occ.covers[0].step_mm, 4.0);
    assert_eq!(target(&s, &occ), Some(2));
    // Too short a boundary decides nothing.
    let few = OcclusionParams { min_pairs: 11, ..p.clone() };
    assert!(occlusion(&s, &h, &few).unwrap().covers.is_empty());
    // Samples are taken offset_px inside each segment: a one-pixel ramp at the boundary
    // (segment 1's last column already half way up) does not halve the step.
    let ramp = Grid::from_fn(20, 10, |x, _| match x {
        0..=10 => 5.0f32,
        11 => 7.0,
        _ => 9.0,
    });
    let s = from_labels(labels.clone(), &ramp);
    assert_eq!(occlusion(&s, &ramp, &p).unwrap().covers[0].step_mm, 4.0);
    // Missing readings where a side is sampled (3 px into segment 2) skip the pair.
    let mut holes = h.clone();
    for y in 0..5 {
        holes[(15, y)] = f32::NAN;
    }
    let s = from_labels(labels, &holes);
    let five = OcclusionParams { min_pairs: 5, ..p };
    let c = &occlusion(&s, &holes, &five).unwrap().covers[0];
    assert_eq!((c.over, c.pairs, c.step_mm), (2, 5, 4.0));
}

#[test]
fn a_cycle_of_covers_leaves_no_target() {
    // 1 | 2 side by side under a bar of 3 that also runs down the right: 1 is higher than 2,
    // 2 than 3, 3 than 1 (only noise makes such a thing), so nothing is on top.
    let labels = Grid::from_fn(30, 20, |x, y| match (y < 5, x) {
        (true, _) | (false, 20..) => 3,
        (false, 0..=9) => 1,
        _ => 2,
    });
    let h = Grid::from_fn(30, 20, |x, y| match (labels[(x, y)], y, x) {
        (1, 5, _) => 1.0f32,
        (1, _, _) => 10.0,
        (2, _, _) => 5.0,
        (_, 0..=4, 0..=9) => 8.0,
        _ => 2.0,
    });
    let s = from_labels(labels, &h);
    let occ = occlusion(&s, &h, &OcclusionParams { offset_px: 0, ..Default::default() }).unwrap();
    let pairs: Vec<(u32, u32)> = occ.covers.iter().map(|c| (c.over, c.under)).collect();
    assert_eq!(pairs, vec![(1, 2), (2, 3), (3, 1)]);
    assert_eq!(occ.on_top, vec![false, false, false]);
    assert_eq!(target(&s, &occ), None);
}

#[test]
fn felzenszwalb_merges_exactly_by_the_k_over_size_rule() {
    // One row of four pixels, raw heights: the only edges are E, of weights 1, 2 and 3 in
    // that order. With `Int` the largest merged edge:
    // - 1 joins {0} and {1} when 1 <= k;
    // - 2 joins {0, 1} (Int 1) and {2} when 2 <= min(1 + k / 2, k), i.e. k >= 2;
    // - 3 joins {0, 1, 2} (Int 2) and {3} when 3 <= min(2 + k / 3, k), i.e. k >= 3.
    let h = Grid::from_vec(4, 1, vec![10.0f32, 11.0, 13.0, 16.0]);
    let pile = Mask::new(4, 1, true);
    let p = SegmentParams { sigma: 0.0, normal_weight: 0.0, ..Default::default() };
    let e = edge_weights(&h, &pile, PIXEL_MM, &p).unwrap();
    assert_eq!([0, 1, 2].map(|x| e.weight(x, 0, 0)), [1.0, 2.0, 3.0]);
    let valid = valid_pixels(&h, &pile, &p);
    let labels = |k: f64| felzenszwalb(&e, &valid, k, 1, 0.0).unwrap().data().to_vec();
    assert_eq!(labels(0.99), [1, 2, 3, 4]);
    assert_eq!(labels(1.0), [1, 1, 2, 3]);
    assert_eq!(labels(1.99), [1, 1, 2, 3]);
    assert_eq!(labels(2.0), [1, 1, 1, 2]);
    assert_eq!(labels(2.9), [1, 1, 1, 2]);
    assert_eq!(labels(3.0), [1, 1, 1, 1]);
    // The order matters, not only the weights: with the heavy edge first (3, 2, 1 from the
    // left), k = 2 joins 2-3 (1 <= 2), then 1 (2 <= min(1 + 2 / 2, 2)), and keeps
    // {0} apart (3 > min(2 + 2 / 3, 2)).
    let h = Grid::from_vec(4, 1, vec![16.0f32, 13.0, 11.0, 10.0]);
    let e = edge_weights(&h, &pile, PIXEL_MM, &p).unwrap();
    assert_eq!(felzenszwalb(&e, &valid, 2.0, 1, 0.0).unwrap().data(), &[1, 2, 2, 2]);
    // min_size then joins a component below it to its neighbour across the cheapest edge.
    assert_eq!(felzenszwalb(&e, &valid, 2.0, 2, 0.0).unwrap().data(), &[1, 1, 1, 1]);
}

#[test]
fn edge_weights_of_a_flat_garment_are_zero_and_of_a_step_the_step() {
    // With the default smoothing and normal term, a flat garment has no weight anywhere.
    let flat = Grid::new(12, 10, 6.0f32);
    let e =
        edge_weights(&flat, &Mask::new(12, 10, true), PIXEL_MM, &SegmentParams::default()).unwrap();
    // (Up to rounding: the one-sided slopes at the border differ in the last bits.)
    assert!(e.data().iter().all(|&w| w.abs() < 1e-4 || w == f32::INFINITY));
    // A 7 mm step along x = 5 | 6, unsmoothed, heights only: the E, SE and SW edges that
    // cross it weigh 7, all others 0.
    let step = Grid::from_fn(12, 10, |x, _| if x <= 5 { 4.0f32 } else { 11.0 });
    let p = SegmentParams { sigma: 0.0, normal_weight: 0.0, ..Default::default() };
    let e = edge_weights(&step, &Mask::new(12, 10, true), PIXEL_MM, &p).unwrap();
    for y in 0..9 {
        for x in 1..11 {
            for (d, &(dx, _)) in DIRECTIONS.iter().enumerate() {
                let crosses = (x <= 5) != (x as isize + dx <= 5);
                assert_eq!(e.weight(x, y, d), if crosses { 7.0 } else { 0.0 }, "{x},{y},{d}");
            }
        }
    }
    // Smoothing spreads the step over a few pairs, but their sum along a row is the step.
    let e = edge_weights(
        &step,
        &Mask::new(12, 10, true),
        PIXEL_MM,
        &SegmentParams { normal_weight: 0.0, ..Default::default() },
    )
    .unwrap();
    let along: f32 = (0..11).map(|x| e.weight(x, 4, 0)).sum();
    assert!((along - 7.0).abs() < 1e-4, "{along}");
    assert!(e.weight(5, 4, 0) > 2.0 && e.weight(5, 4, 0) < 7.0);
}
