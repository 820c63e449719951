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
        hard_edges: false,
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
        profile: Profile::Gaussian,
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

#[test]
fn profiles_have_their_hand_computed_shapes() {
    let hw = 10.0;
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(Profile::Gaussian.shape(10.0, hw), (-0.5f64).exp()));
    // The V: half at one half-width, nothing from two on, a kink on the ridge.
    assert!(close(Profile::Sharp.shape(10.0, hw), 0.5));
    assert!(close(Profile::Sharp.shape(-20.0, hw), 0.0));
    assert!(close(Profile::Sharp.shape(1.0, hw) - Profile::Sharp.shape(0.0, hw), -0.05));
    // The ripple: a trough half a wavelength out, a crest a wavelength out.
    let ripple = Profile::Ripple { wavelength: 30.0 };
    let envelope = |x: f64| (-x * x / (2.0 * 25.0 * 25.0)).exp();
    assert!(close(ripple.shape(15.0, hw), -envelope(15.0)));
    assert!(close(ripple.shape(30.0, hw), envelope(30.0)));
    // The buckle: sigma 5 mm on the steep (positive) side, 15 mm on the other.
    let buckle = Profile::Buckle { asymmetry: 0.5 };
    assert!(close(buckle.shape(5.0, hw), (-0.5f64).exp()));
    assert!(close(buckle.shape(-15.0, hw), (-0.5f64).exp()));
    assert_eq!(Profile::Gaussian.reach(), 4.0);
    assert_eq!(buckle.reach(), 6.0);
}

#[test]
fn hard_fold_edges_are_steps() {
    let (mut item, mut cfg) = flat_towel();
    // No texture: only the layers make the height.
    item.material.texture = Some(crate::synth::randomise::Texture::Smooth);
    let mut points = cfg.footprint_samples(&item);
    let fold = fold_through(&points, 0.3, 0.4);
    for p in points.iter_mut() {
        if fold.side(*p) > 0.0 {
            *p = fold.reflect(*p);
        }
    }
    cfg.folds.push(fold);
    cfg.bounds = bounds_of(&points);
    // The steepest rise between two garment cells, per cell of 1 mm.
    let steepest = |cfg: &Configuration| {
        let c = cfg.heights(&item, 1.0);
        let (h, g) = (&c.height, &c.garment);
        let mut m = 0.0f32;
        for y in 0..h.height() {
            for x in 1..h.width() {
                if g[(x, y)] && g[(x - 1, y)] {
                    m = m.max((h[(x, y)] - h[(x - 1, y)]).abs());
                }
            }
        }
        f64::from(m)
    };
    let soft = steepest(&cfg);
    cfg.hard_edges = true;
    let hard = steepest(&cfg);
    // A flap of 1.3 t on the cloth below, blurred over t / 2 instead of half a wrinkle.
    let t = item.material.thickness_mm;
    assert!(hard > 0.3 * t && hard > 3.0 * soft, "hard {hard}, soft {soft} mm per mm, t {t}");
}
