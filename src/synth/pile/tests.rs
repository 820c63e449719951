use super::*;
use crate::io::{MASK_GARMENT, MASK_TABLE};

fn small(garments: usize, seed: u64) -> CheckedPileParams {
    PileParams {
        garments,
        categories: vec!["tshirt".into(), "jeans".into(), "towel".into()],
        items_per_class: 3,
        item_offset: 10,
        width: 160,
        height: 120,
        sensors: vec![Sensor::Stereo, Sensor::Xtion],
        seed,
        piles: 1,
    }
    .check()
    .unwrap()
}

fn all(pile: &Pile) -> Vec<bool> {
    vec![true; pile.len()]
}

/// Pixels within `r` of a pixel where `f` holds.
fn dilate(w: usize, h: usize, r: usize, f: impl Fn(usize, usize) -> bool) -> Mask {
    let hit = Grid::from_fn(w, h, f);
    Grid::from_fn(w, h, |x, y| {
        (y.saturating_sub(r)..=(y + r).min(h - 1))
            .any(|yy| (x.saturating_sub(r)..=(x + r).min(w - 1)).any(|xx| hit[(xx, yy)]))
    })
}

#[test]
fn bad_parameters_are_one_line_parameter_errors() {
    let good = small(3, 0).get().clone();
    let cases: Vec<(&str, PileParams)> = vec![
        ("`garments`", PileParams { garments: 0, ..good.clone() }),
        ("more than the 9 items", PileParams { garments: 10, ..good.clone() }),
        ("`garments`", PileParams { garments: MAX_PILE_GARMENTS + 1, ..good.clone() }),
        ("`piles`", PileParams { piles: 0, ..good.clone() }),
        ("`width`", PileParams { width: 10, ..good.clone() }),
        ("socks", PileParams { categories: vec!["socks".into()], ..good.clone() }),
        ("sensor", PileParams { sensors: vec![], ..good.clone() }),
    ];
    for (what, p) in cases {
        let e = p.check().unwrap_err();
        assert_eq!(e.exit_code(), 2, "{e}");
        let text = e.to_string();
        assert!(text.contains(what) && !text.contains('\n'), "{what}: {text}");
    }
    assert!(PileParams { garments: 9, ..good }.check().is_ok());
}

#[test]
fn piles_draw_distinct_items_of_the_pool_as_the_dataset_draws_them() {
    let p = small(5, 3);
    let pile = Pile::draw(&p, 2);
    let mut ids: Vec<&str> = pile.garments.iter().map(|g| g.item.as_str()).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 5);
    for g in &pile.garments {
        assert!((10..13).contains(&g.item_index), "{}", g.item);
        assert_eq!(g.item, item_id(&g.category, g.item_index));
        let same = draw_item(3, &g.category, g.item_index);
        assert_eq!(format!("{:?}", g.model), format!("{same:?}"));
    }
}

#[test]
fn same_seed_same_pile_and_another_seed_differs() {
    let render = |seed: u64, index: usize| {
        let pile = Pile::draw(&small(3, seed), index);
        pile.render(&all(&pile)).unwrap()
    };
    let (a, b, c, d) = (render(5, 0), render(5, 0), render(6, 0), render(5, 1));
    assert_eq!(a.depth, b.depth);
    assert_eq!((&a.mask, &a.instances, &a.crest), (&b.mask, &b.instances, &b.crest));
    assert_eq!((&a.covered_by, &a.visible_px), (&b.covered_by, &b.visible_px));
    assert_ne!(a.depth[0].1, c.depth[0].1, "another seed");
    assert_ne!(a.depth[0].1, d.depth[0].1, "another pile");
    assert_ne!(a.depth[0].1, a.depth[1].1, "sensors differ");
}

#[test]
fn instances_agree_with_the_mask_and_with_visible_areas() {
    for seed in 0..3 {
        let pile = Pile::draw(&small(4, seed), 0);
        let f = pile.render(&all(&pile)).unwrap();
        let mut count = vec![0; pile.len()];
        for (&m, &i) in f.mask.data().iter().zip(f.instances.data()) {
            assert_eq!(m == MASK_GARMENT, i > 0, "mask {m}, instance {i}");
            assert!(usize::from(i) <= pile.len());
            if i > 0 {
                count[usize::from(i) - 1] += 1;
            }
        }
        assert_eq!(count, f.visible_px);
        assert!(f.mask.data().contains(&MASK_TABLE), "the table shows around the pile");
        // The last garment dropped lies on top of everything: nothing covers it.
        assert!(f.covered_by[pile.len() - 1].is_empty());
        for (i, c) in f.covered_by.iter().enumerate() {
            assert!(c.iter().all(|&j| j > i && pile.overlaps(i, j)), "{i}: {c:?}");
            assert!(f.visible_px[i] > 0 || !c.is_empty(), "garment {i} is hidden by nothing");
        }
    }
}

#[test]
fn most_garments_touch_another() {
    let (mut touching, mut total) = (0, 0);
    for seed in 0..4 {
        let pile = Pile::draw(&small(5, seed), 0);
        for i in 0..pile.len() {
            total += 1;
            touching += usize::from((0..pile.len()).any(|j| pile.overlaps(i, j)));
        }
    }
    eprintln!("{touching}/{total} garments overlap another");
    assert!(touching as f64 >= 0.9 * total as f64, "{touching}/{total}");
}

/// A pile of two whose footprints overlap, with the second partly visible over the first.
fn overlapping_pair() -> Pile {
    (0..20)
        .map(|seed| Pile::draw(&small(2, seed), 0))
        .find(|p| p.overlaps(0, 1))
        .expect("some seed overlaps")
}

#[test]
fn the_garment_dropped_later_is_on_top_and_nearer_the_camera() {
    let pile = overlapping_pair();
    let both = pile.render(&[true, true]).unwrap();
    let lower = pile.render(&[true, false]).unwrap();
    assert_eq!(both.covered_by, vec![vec![1], vec![]]);
    let (mut shared, mut nearer, mut gain, mut through) = (0, 0, 0.0, 0);
    for k in 0..both.instances.len() {
        // Where the lower garment alone is seen and the upper one is seen with it.
        if lower.instances.data()[k] == 1 && both.instances.data()[k] == 2 {
            shared += 1;
            let dz = lower.true_depth_mm.data()[k] - both.true_depth_mm.data()[k];
            nearer += usize::from(dz > 0.0);
            gain += f64::from(dz);
        }
        // Adding garment 1 on top never makes garment 0 appear where it was not seen.
        through += usize::from(both.instances.data()[k] == 1 && lower.instances.data()[k] != 1);
    }
    assert!(through <= both.visible_px[0] / 100, "{through} pixels");
    assert!(shared > 20, "only {shared} pixels where both are seen");
    assert!(nearer as f64 > 0.99 * shared as f64, "{nearer}/{shared} nearer");
    eprintln!("upper garment {:.1} mm nearer on average over {shared} px", gain / shared as f64);
    assert!(gain / shared as f64 > 1.0);
}

#[test]
fn removing_the_top_garment_reveals_the_one_below_and_removing_all_empties_the_table() {
    let pile = Pile::draw(&small(4, 1), 0);
    let k = pile.len();
    let full = pile.render(&all(&pile)).unwrap();
    let mut present = all(&pile);
    present[k - 1] = false;
    let rest = pile.render(&present).unwrap();
    let (w, h) = (pile.width, pile.height);
    let was_top = dilate(w, h, 2, |x, y| full.instances[(x, y)] == k as u8);
    let mut changed = 0;
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (full.instances[(x, y)], rest.instances[(x, y)]);
            assert_ne!(b, k as u8, "the removed garment is gone");
            if a != b {
                changed += 1;
                assert!(was_top[(x, y)], "({x}, {y}) changed from {a} to {b}");
            }
        }
    }
    assert!(changed > 0 && full.visible_px[k - 1] > 0);
    assert_eq!(rest.visible_px[k - 1], 0);
    assert!(rest.covered_by.iter().all(|c| !c.contains(&(k - 1))));
    let empty = pile.render(&vec![false; k]).unwrap();
    assert!(!empty.mask.data().contains(&MASK_GARMENT));
    assert!(empty.instances.data().iter().all(|&i| i == 0));
    assert!(!empty.crest.data().contains(&true));
    assert!(empty.covered_by.iter().all(|c| c.is_empty()));
}

#[test]
fn removing_a_lower_garment_lets_the_upper_ones_drop() {
    let pile = overlapping_pair();
    let both = pile.surface(&[true, true]).unwrap();
    let upper = pile.surface(&[false, true]).unwrap();
    let (mut dropped, mut cells) = (0, 0);
    for k in 0..both.top.len() {
        if both.top.data()[k] == 2 {
            cells += 1;
            let (hb, hu) = (both.height.data()[k], upper.height.data()[k]);
            assert!(hu <= hb + 1e-4, "the upper garment never rises: {hu} > {hb}");
            dropped += usize::from(hu < hb - 0.1);
        }
    }
    assert!(dropped > 0 && cells > 0, "{dropped}/{cells} cells dropped");
    assert!(pile.surface(&[true]).is_err(), "wrong length");
    assert!(pile.render(&[true, true, true]).is_err());
}

#[test]
fn crest_pixels_lie_on_the_visible_garment_higher_than_either_side() {
    let (mut crest_px, mut higher, mut sum) = (0usize, 0usize, 0.0f64);
    for seed in 0..3 {
        let pile = Pile::draw(&small(3, seed), 0);
        let f = pile.render(&all(&pile)).unwrap();
        let (w, h) = (pile.width, pile.height);
        let cell = pile.grid.cell_mm;
        for y in 0..h {
            for x in 0..w {
                if !f.crest[(x, y)] {
                    continue;
                }
                assert_eq!(f.mask[(x, y)], MASK_GARMENT);
                let g = &pile.garments[usize::from(f.instances[(x, y)]) - 1];
                // Half a wrinkle half-width away, in pixels, at least one.
                let r = (0.5 * g.model.material.wrinkle_half_width_mm() / cell).round().max(1.0);
                let r = r as isize;
                let ring: Vec<f32> =
                    [(r, 0), (-r, 0), (0, r), (0, -r), (r, r), (-r, -r), (r, -r), (-r, r)]
                        .iter()
                        .filter_map(|&(dx, dy)| {
                            f.true_depth_mm.get_signed(x as isize + dx, y as isize + dy)
                        })
                        .copied()
                        .collect();
                if ring.len() < 8 {
                    continue;
                }
                let mean = ring.iter().sum::<f32>() / 8.0;
                let dz = f64::from(mean - f.true_depth_mm[(x, y)]);
                crest_px += 1;
                higher += usize::from(dz > 0.0);
                sum += dz;
            }
        }
    }
    eprintln!(
        "{crest_px} crest px, {higher} above their surroundings, by {:.2} mm on average",
        sum / crest_px as f64
    );
    assert!(crest_px > 30, "{crest_px} crest pixels");
    assert!(sum / crest_px as f64 > 0.3);
    assert!(higher as f64 > 0.7 * crest_px as f64, "{higher}/{crest_px}");
}
