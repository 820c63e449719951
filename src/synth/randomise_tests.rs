//! Domain randomisation: off it leaves the default model alone, on it is seeded, physical,
//! and draws every new kind.

use super::randomise::{TableSurface, Texture};
use super::*;

fn params(randomise: bool) -> CheckedSynthParams {
    SynthParams {
        categories: vec!["shirt".into(), "jeans".into(), "towel".into()],
        items_per_class: 4,
        configs_per_item: 4,
        width: 320,
        height: 240,
        seed: 21,
        randomise,
        ..SynthParams::default()
    }
    .check()
    .unwrap()
}

#[test]
fn a_randomised_frame_differs_and_is_the_same_every_time_on_any_thread_count() {
    let (plain, random) = (params(false), params(true));
    let a = synth_frame(&random, 2, 1, 3);
    let b = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| synth_frame(&random, 2, 1, 3));
    assert_eq!(a.depth[0].1, b.depth[0].1);
    assert_eq!(a.mask, b.mask);
    assert_ne!(a.depth[0].1, synth_frame(&plain, 2, 1, 3).depth[0].1);
}

#[test]
fn randomised_garments_stay_physical() {
    let cond = Condition { randomise: true, width: 320, height: 240, ..Condition::default() };
    let p = params(true);
    for class in 0..3 {
        let mut tops = Vec::new();
        for item in 0..4 {
            for config in 0..4 {
                let c = frame_cloth(p.get(), &cond, class, item, config);
                let h = c.cloth.height.data();
                assert!(h.iter().all(|v| v.is_finite() && *v >= 0.0), "{class}/{item}/{config}");
                tops.push(f64::from(h.iter().fold(0.0f32, |m, &v| m.max(v))));
            }
        }
        tops.sort_by(f64::total_cmp);
        // As the default model (under 300 mm, never flat), with the wider sizes.
        let (low, high) = (tops[0], tops[tops.len() - 1]);
        assert!(low > 8.0 && high < 300.0, "class {class}: tops {tops:?}");
    }
}

#[test]
fn every_new_wrinkle_fold_and_texture_kind_is_drawn() {
    let p = params(true);
    let cond = &p.conditions()[0];
    let (mut kinds, mut hard, mut soft) = ([0usize; 4], 0, 0);
    for class in 0..3 {
        for item in 0..4 {
            for config in 0..4 {
                let c = frame_cloth(p.get(), cond, class, item, config);
                let n = c.configuration.profile_counts();
                (0..4).for_each(|k| kinds[k] += n[k]);
                if c.configuration.hard_edges() {
                    hard += 1;
                } else {
                    soft += 1;
                }
            }
        }
    }
    // Gaussian, sharp, ripple, buckle: about 40/20/20/20% of the wrinkles.
    let total: usize = kinds.iter().sum();
    eprintln!("profiles {kinds:?}, {hard} hard-edged configurations of 48");
    for (k, &n) in kinds.iter().enumerate() {
        let share = n as f64 / total as f64;
        let expected = if k == 0 { 0.4 } else { 0.2 };
        assert!((share - expected).abs() < 0.08, "kind {k}: {n} of {total}");
    }
    assert!(hard >= 12 && soft >= 12, "{hard} hard, {soft} soft of 48");
    // Textures: 60% of items get one of the four; the rest keep the fabric's.
    let mut names = std::collections::BTreeMap::new();
    for category in CATEGORIES {
        for i in 0..20 {
            let key = item_key(category, 0, i);
            let mut it = Item::draw(category, &mut stream(21, 1, key, 0));
            it.randomise(&mut stream(21, 40, key, 0));
            let name = it.material.texture.as_ref().map_or("fabric", Texture::name);
            *names.entry(name).or_insert(0) += 1;
        }
    }
    let seen: Vec<_> = names.keys().copied().collect();
    assert_eq!(seen, ["fabric", "random-phase", "ribbed", "smooth", "waffle"], "{names:?}");
    assert!((25..=55).contains(&names["fabric"]), "{names:?}");
    // Without randomisation no item has a texture of its own.
    assert!(draw_item(21, "towel", 3).material.texture.is_none());
}

#[test]
fn tables_bow_a_little() {
    let mut rng = stream(5, 42, 0, 0);
    let limit = TableSurface::MAX_BOW_MM + TableSurface::MAX_GRAIN_MM;
    let mut largest = 0.0f64;
    for _ in 0..50 {
        let t = TableSurface::draw(&mut rng);
        for k in 0..36 {
            let phi = k as f64 * 10.0f64.to_radians();
            let h = t.height_at(500.0 * phi.cos(), 500.0 * phi.sin());
            assert!(h.abs() <= limit, "{h} mm at 500 mm");
            largest = largest.max(h.abs());
        }
        assert!(t.height_at(0.0, 0.0).abs() <= TableSurface::MAX_GRAIN_MM);
    }
    assert!(largest > 1.0, "the bow shows: {largest} mm");
}
