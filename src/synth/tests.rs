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
