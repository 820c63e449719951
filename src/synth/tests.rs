use super::*;

/// Highest point (mm) of each of the default dataset's first `configs` configurations of
/// its first `items` items of `category`.
fn tallest_points(category: &str, items: usize, configs: usize) -> Vec<f64> {
    tallest_points_under(&Condition::default(), category, items, configs)
}

/// [`tallest_points`] under condition `cond`.
fn tallest_points_under(
    cond: &Condition,
    category: &str,
    items: usize,
    configs: usize,
) -> Vec<f64> {
    let p = SynthParams::default();
    let class = p.categories.iter().position(|c| c == category).unwrap();
    let mut out = Vec::new();
    for item in 0..items {
        for config in 0..configs {
            let c = frame_cloth(&p, cond, class, item, config);
            out.push(f64::from(c.cloth.height.data().iter().fold(0.0f32, |m, &h| m.max(h))));
        }
    }
    out.sort_by(f64::total_cmp);
    out
}

/// A garment dropped on a table is a few wrinkles and layers tall. The first generator
/// stacked wrinkles where folds stacked layers and reached 655 mm (sweaters, median
/// 259 mm); the whole default dataset now stays under 250 mm (median 43-119 mm by class).
#[test]
fn crumpled_garments_are_as_tall_as_cloth_on_a_table() {
    for category in CATEGORIES {
        let tops = tallest_points(category, 3, 4);
        let median = tops[tops.len() / 2];
        let max = tops[tops.len() - 1];
        assert!((15.0..150.0).contains(&median), "{category}: median top {median:.0} mm");
        assert!(max < 300.0, "{category}: {max:.0} mm tall");
        // Never flat either: every configuration has some relief above its layers.
        assert!(tops[0] > 10.0, "{category}: {:.0} mm", tops[0]);
    }
}

/// Small parameters for the knob tests: t-shirts and towels at 320x240, stereo, seed 9.
fn knobs(f: impl FnOnce(&mut SynthParams)) -> CheckedSynthParams {
    let mut p = SynthParams {
        categories: vec!["tshirt".into(), "towel".into()],
        items_per_class: 2,
        configs_per_item: 2,
        width: 320,
        height: 240,
        seed: 9,
        ..SynthParams::default()
    };
    f(&mut p);
    p.check().unwrap()
}

/// The noise-free depth (mm) of a frame under the knobs of `p`.
fn true_depth(p: &CheckedSynthParams, class: usize, item: usize, config: usize) -> Grid<f32> {
    let cond = &p.conditions()[0];
    let cloth = frame_cloth(p.get(), cond, class, item, config);
    render_cloth(&cloth, cond.width, cond.height).0
}

#[test]
fn noise_scale_0_gives_the_true_depth_quantised() {
    let p = knobs(|p| p.noise_scale = 0.0);
    let z = true_depth(&p, 1, 0, 1);
    let f = synth_frame(&p, 1, 0, 1);
    let expected = z.map(|&d| (f64::from(d) / 0.1).round() as u16);
    assert_eq!(f.depth[0].1, expected);
    // The default noise changes most pixels; half of it changes fewer.
    let changed = |q: &CheckedSynthParams| {
        let g = synth_frame(q, 1, 0, 1);
        g.depth[0].1.data().iter().zip(expected.data()).filter(|(a, b)| a != b).count()
    };
    let (full, half) = (changed(&knobs(|_| ())), changed(&knobs(|p| p.noise_scale = 0.5)));
    let n = expected.data().len();
    assert!(full > n / 2 && half < full, "{full} and {half} of {n} pixels changed");
}

#[test]
fn depth_unit_mm_sets_the_quantisation() {
    let exact = knobs(|p| {
        p.noise_scale = 0.0;
        p.depth_unit_mm = 1.0;
    });
    let z = true_depth(&exact, 0, 1, 0);
    let f = synth_frame(&exact, 0, 1, 0);
    // Whole millimetres of the true depth.
    assert_eq!(f.depth[0].1, z.map(|&d| f64::from(d).round() as u16));
    // With noise, the same readings as at 0.1 mm, rounded to 1 mm.
    let coarse = synth_frame(&knobs(|p| p.depth_unit_mm = 1.0), 0, 1, 0);
    let fine = synth_frame(&knobs(|_| ()), 0, 1, 0);
    for (&c, &f) in coarse.depth[0].1.data().iter().zip(fine.depth[0].1.data()) {
        assert!((i32::from(c) * 10 - i32::from(f)).abs() <= 5, "{c} mm vs {f} x 0.1 mm");
    }
}

#[test]
fn a_unit_that_overflows_16_bits_is_refused() {
    let err = |unit: f64, distance: Option<[f64; 2]>| {
        let p =
            SynthParams { depth_unit_mm: unit, distance_mm: distance, ..SynthParams::default() };
        p.check().err().map(|e| e.to_string())
    };
    // The table lies up to 900 + 1000 sin 20 deg + 700 (floor) = 1942 mm away.
    assert!((sensor::deepest_reading_mm(900.0) - 1942.02).abs() < 0.01);
    assert_eq!(err(0.03, None), None);
    let e = err(0.029, None).unwrap();
    assert!(e.contains("`depth_unit_mm` 0.029 overflows 16 bits"), "{e}");
    assert!(err(0.03, Some([700.0, 2000.0])).is_some());
}

/// Garment pixels of the first configurations of `p`.
fn garment_pixels(p: &CheckedSynthParams) -> usize {
    let mut n = 0;
    for (class, item) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        n += synth_frame(p, class, item, 0).mask.data().iter().filter(|&&m| m == 2).count();
    }
    n
}

#[test]
fn a_narrower_lens_zooms_in_only_at_a_fixed_distance() {
    let cam = Condition { fov_deg: 40.0, ..Condition::default() }.camera();
    let f = 320.0 / 20.0f64.to_radians().tan();
    assert_eq!((cam.fx, cam.fy, cam.cx, cam.cy), (f, f, 319.5, 239.5));
    assert_eq!(Condition::default().camera(), Intrinsics::default_for(640, 480));

    let fixed = Some([800.0, 800.0]);
    let at = |fov: f64, distance: Option<[f64; 2]>| {
        garment_pixels(&knobs(|p| {
            p.fov_deg = fov;
            p.distance_mm = distance;
        })) as f64
    };
    // (tan 29 / tan 20)^2 = 2.3 times the pixels, less what falls out of the view.
    let zoom = at(40.0, fixed) / at(58.0, fixed);
    assert!((1.6..2.4).contains(&zoom), "{zoom}");
    // Stepping back by tan 29 / tan 20 keeps the garment's size in pixels.
    let same = at(40.0, None) / at(58.0, None);
    eprintln!("garment pixels at 40 / 58 degrees: {zoom:.3} at 800 mm, {same:.3} lens-scaled");
    assert!((0.95..1.05).contains(&same), "{same}");
}

#[test]
fn every_condition_of_one_aspect_sees_the_same_cloth() {
    let p = knobs(|_| ());
    let base = Condition::default();
    let others = [
        Condition { fov_deg: 40.0, ..base.clone() },
        Condition { distance_mm: Some([1000.0, 1200.0]), ..base.clone() },
        Condition { width: 320, height: 240, sensor: Sensor::Xtion, ..base.clone() },
        Condition { noise_scale: 3.0, depth_unit_mm: 1.0, ..base.clone() },
    ];
    for (class, item, config) in [(0, 1, 0), (1, 0, 1)] {
        let a = frame_cloth(p.get(), &base, class, item, config);
        for c in &others {
            let b = frame_cloth(p.get(), c, class, item, config);
            assert_eq!(format!("{:?}", a.configuration), format!("{:?}", b.configuration));
            assert_eq!(format!("{:?}", a.item), format!("{:?}", b.item));
            assert_eq!((a.scene.tilt, a.scene.azimuth), (b.scene.tilt, b.scene.azimuth));
        }
    }
    // The lens-scaled distance: 700-900 mm times tan 29 / tan 20.
    let [lo, hi] = others[0].distance_range_mm();
    let k = 29.0f64.to_radians().tan() / 20.0f64.to_radians().tan();
    assert!((lo - 700.0 * k).abs() < 1e-9 && (hi - 900.0 * k).abs() < 1e-9);
}
