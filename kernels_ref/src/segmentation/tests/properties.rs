//! Properties on random small height maps.

use super::super::*;
use crate::rng::SplitMix64;
use proptest::prelude::*;

/// A random small pile: a few raised rectangles on a 2 mm base with noise; with `dirty`, also
/// pixels without a reading and pile pixels below `min_height_mm`.
fn random_pile(w: usize, h: usize, seed: u64, dirty: bool) -> (Grid<f32>, Mask) {
    let mut rng = SplitMix64::new(seed);
    let rects: Vec<(usize, usize, usize, usize, f32)> = (0..1 + rng.below(4))
        .map(|_| {
            let (x0, y0) = (rng.below(w), rng.below(h));
            (
                x0,
                y0,
                x0 + 1 + rng.below(w),
                y0 + 1 + rng.below(h),
                2.0 + 18.0 * rng.next_f64() as f32,
            )
        })
        .collect();
    let pile = Mask::from_fn(w, h, |_, _| rng.next_f64() < 0.85);
    let height = Grid::from_fn(w, h, |x, y| {
        let raised: f32 = rects
            .iter()
            .filter(|r| (r.0..r.2).contains(&x) && (r.1..r.3).contains(&y))
            .map(|r| r.4)
            .sum();
        let u = rng.next_f64();
        if dirty && u < 0.1 {
            f32::NAN
        } else if dirty && u < 0.15 {
            0.3
        } else {
            2.0 + raised + rng.next_f64() as f32
        }
    });
    (height, pile)
}

/// Pile pixels without a reading connected (4-neighbours, through such pixels) to a valid one.
fn reachable_unread(height: &Grid<f32>, pile: &Mask, valid: &Mask) -> Mask {
    let (w, h) = (height.width(), height.height());
    let mut reach = valid.clone();
    let mut changed = true;
    while changed {
        changed = false;
        for y in 0..h {
            for x in 0..w {
                if reach[(x, y)] || !pile[(x, y)] || !height[(x, y)].is_nan() {
                    continue;
                }
                let n = [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)];
                if n.iter().any(|&(a, b)| reach.get(a, b) == Some(&true)) {
                    reach[(x, y)] = true;
                    changed = true;
                }
            }
        }
    }
    reach
}

fn check(
    height: &Grid<f32>,
    pile: &Mask,
    p: &SegmentParams,
    dirty: bool,
) -> Result<(), TestCaseError> {
    let s = segment_pile(height, pile, 1.3, p).unwrap();
    prop_assert_eq!(&s, &segment_pile(height, pile, 1.3, p).unwrap(), "deterministic");
    let (w, h) = (height.width(), height.height());
    let valid = valid_pixels(height, pile, p);
    let labelled = reachable_unread(height, pile, &valid);
    let n = s.count() as u32;
    for y in 0..h {
        for x in 0..w {
            let l = s.labels[(x, y)];
            prop_assert!(l <= n);
            prop_assert_eq!(l != 0, labelled[(x, y)], "label at ({}, {})", x, y);
            if !dirty {
                prop_assert_eq!(l != 0, pile[(x, y)]);
            }
        }
    }
    // Ids 1..=n in raster order of first pixels; areas and boxes match the labels.
    let mut first = vec![usize::MAX; n as usize];
    let mut area = vec![0usize; n as usize];
    for (i, &l) in s.labels.data().iter().enumerate() {
        if l != 0 {
            first[l as usize - 1] = first[l as usize - 1].min(i);
            area[l as usize - 1] += 1;
        }
    }
    prop_assert!(first.windows(2).all(|f| f[0] < f[1]));
    let total: usize = s.segments.iter().map(|g| g.area).sum();
    prop_assert_eq!(total, labelled.count());
    if !dirty {
        prop_assert_eq!(total, pile.count());
    }
    for (i, g) in s.segments.iter().enumerate() {
        prop_assert_eq!(g.id, i as u32 + 1);
        prop_assert_eq!(g.area, area[i]);
        let [x0, y0, x1, y1] = g.bbox;
        for y in 0..h {
            for x in 0..w {
                if s.labels[(x, y)] == g.id {
                    prop_assert!((x0..=x1).contains(&x) && (y0..=y1).contains(&y));
                }
            }
        }
    }
    // A segment with fewer than min_size valid pixels has no edge to another segment.
    let mut valid_area = vec![0usize; n as usize];
    for (&l, &v) in s.labels.data().iter().zip(valid.data()) {
        if v {
            valid_area[l as usize - 1] += 1;
        }
    }
    for y in 0..h {
        for x in 0..w {
            if !valid[(x, y)] || valid_area[s.labels[(x, y)] as usize - 1] >= p.min_size {
                continue;
            }
            for (dx, dy) in
                [(1isize, 0isize), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
            {
                let (qx, qy) = (x as isize + dx, y as isize + dy);
                if let (Some(&true), Some(&l)) =
                    (valid.get_signed(qx, qy), s.labels.get_signed(qx, qy))
                {
                    prop_assert_eq!(l, s.labels[(x, y)], "small segment touches another");
                }
            }
        }
    }
    // The on-top decision agrees with the covers, and the target with both.
    let op = OcclusionParams { min_pairs: 1, ..Default::default() };
    let occ = occlusion(&s, height, &op).unwrap();
    prop_assert_eq!(occ.on_top.len(), s.count());
    for (i, &top) in occ.on_top.iter().enumerate() {
        prop_assert_eq!(top, !occ.covers.iter().any(|c| c.under == i as u32 + 1));
    }
    for c in &occ.covers {
        prop_assert!(c.over != c.under && c.step_mm > op.cover_mm && c.pairs >= 1);
    }
    match target(&s, &occ) {
        Some(id) => {
            prop_assert!(occ.on_top[id as usize - 1]);
            let a = s.segments[id as usize - 1].area;
            for g in &s.segments {
                if occ.on_top[g.id as usize - 1] {
                    prop_assert!(g.area < a || (g.area == a && g.id >= id));
                }
            }
        }
        None => prop_assert!(occ.on_top.iter().all(|&t| !t)),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn segmentation_properties(
        w in 1usize..14,
        h in 1usize..14,
        seed in any::<u64>(),
        dirty in any::<bool>(),
        k in 0.5f64..400.0,
        min_size in 0usize..30,
        sigma in prop_oneof![Just(0.0), Just(0.8), Just(1.5)],
        normal_weight in 0.0f64..30.0,
        strip_px in prop_oneof![Just(0.0), Just(1.5), Just(2.5)],
    ) {
        let (height, pile) = random_pile(w, h, seed, dirty);
        let p = SegmentParams { k, min_size, strip_px, sigma, normal_weight, ..Default::default() };
        check(&height, &pile, &p, dirty)?;
    }
}
