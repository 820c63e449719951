use super::*;
use crate::synth::random::stream;

/// A towel lying flat, unrotated, its centre at the table's origin.
fn flat_towel() -> (Item, Configuration) {
    let item = Item::draw("towel", &mut stream(4, 1, 2, 3));
    let b = item.silhouette.bounds();
    let mut cfg = Configuration {
        rotation: (0.0, 1.0),
        shift: [0.0, 0.0],
        centre_uv: [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0],
        folds: Vec::new(),
        wrinkles: Vec::new(),
        heaps: Vec::new(),
        bounds: [0.0; 4],
    };
    cfg.bounds = bounds_of(&cfg.footprint_samples(&item));
    (item, cfg)
}

/// Table point of cell `(x, y)`.
fn point(c: &ClothHeights, x: usize, y: usize) -> [f64; 2] {
    [c.origin[0] + x as f64 * c.cell_mm, c.origin[1] + y as f64 * c.cell_mm]
}

#[test]
fn heights_keep_their_grid_and_skip_crests_unless_asked() {
    let (item, cfg) = flat_towel();
    let plain = cfg.heights(&item, 2.0);
    let on = cfg.heights_on(&item, cfg.grid(&item, 2.0), true);
    assert!(plain.crest.is_none());
    assert_eq!((plain.origin, plain.cell_mm), (on.origin, on.cell_mm));
    assert_eq!(plain.height, on.height);
    assert_eq!(plain.garment, on.garment);
    // Flat cloth without wrinkles or folds has no crest.
    assert_eq!(on.crest.as_ref().map(|m| m.count()), Some(0));
}

#[test]
fn a_known_wrinkle_has_its_crest_on_its_ridge_line() {
    let (item, mut cfg) = flat_towel();
    let t = item.material.thickness_mm;
    cfg.wrinkles.push(Wrinkle {
        centre: [0.0, 0.0],
        direction: [1.0, 0.0],
        half_length: 100.0,
        half_width: 12.0,
        height: 10.0 * t,
        bend: 0.0,
    });
    let c = cfg.heights_on(&item, cfg.grid(&item, 1.0), true);
    let crest = c.crest.as_ref().unwrap();
    assert!(crest.count() > 500, "{} crest cells", crest.count());
    for y in 0..crest.height() {
        for x in 0..crest.width() {
            let [a, b] = point(&c, x, y);
            // Half a half-width across the ridge, the middle half of its length.
            let expected = b.abs() <= 6.0 && a.abs() <= 50.0;
            let clear = (b.abs() - 6.0).abs() > 0.01 && (a.abs() - 50.0).abs() > 0.01;
            if clear {
                assert_eq!(crest[(x, y)], expected, "cell at ({a:.1}, {b:.1})");
            }
            if crest[(x, y)] {
                // Higher than the cloth a half-width either side, on average.
                let sides = (c.height_at(a, b + 12.0) + c.height_at(a, b - 12.0)) / 2.0;
                assert!(c.height_at(a, b) > sides, "({a:.1}, {b:.1})");
            }
        }
    }
}

#[test]
fn a_fold_creases_the_cloth_along_its_line() {
    let (item, mut cfg) = flat_towel();
    // Fold the right half over the left across the line a = 0.
    cfg.folds.push(Fold { point: [0.0, 0.0], normal: [1.0, 0.0] });
    let mut points = cfg.footprint_samples(&item);
    for p in points.iter_mut() {
        if cfg.folds[0].side(*p) > 0.0 {
            *p = cfg.folds[0].reflect(*p);
        }
    }
    cfg.bounds = bounds_of(&points);
    let band = 0.5 * item.material.wrinkle_half_width_mm();
    let c = cfg.heights_on(&item, cfg.grid(&item, 2.0), true);
    let crest = c.crest.as_ref().unwrap();
    let half_length = (cfg.bounds[3] - cfg.bounds[1]) / 2.0;
    let mut inside = 0;
    for y in 0..crest.height() {
        let mut in_row = 0;
        for x in 0..crest.width() {
            let [a, b] = point(&c, x, y);
            if crest[(x, y)] {
                assert!(c.garment[(x, y)] && a <= 0.0 && a >= -band, "crest at {a:.1}");
                // The rim: the upper part of the rounded edge (away from the corners).
                let stack = c.height_at(-band - 50.0, b);
                let away = b.abs() < half_length - 40.0;
                assert!(
                    !away || c.height[(x, y)] as f64 > 0.4 * stack,
                    "({a:.1}, {b:.1}): {} of {stack}, half length {half_length}, band {band}",
                    c.height[(x, y)]
                );
                in_row += 1;
            }
        }
        let b = point(&c, 0, y)[1];
        if b.abs() < half_length - 40.0 {
            assert!(in_row > 0, "no crest along the fold at b = {b:.1}");
        }
        inside += in_row;
    }
    assert!(inside > 100, "{inside} crease cells");
}
