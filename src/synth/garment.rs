//! Garment items: a category, a material and a flat silhouette, drawn once per item.
//!
//! Sizes and materials come from overlapping per-category distributions (a thick cotton
//! t-shirt is thicker than a thin wool sweater), so no single statistic separates classes.

use super::random::{normal, uniform, Rng};
use super::randomise::Texture;
use std::f64::consts::PI;

/// The five garment categories of the paper, in their usual order.
pub const CATEGORIES: [&str; 5] = ["tshirt", "shirt", "sweater", "jeans", "towel"];

/// Fabric families; each brings its texture and its ranges of physical properties.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fabric {
    /// Single jersey knit of t-shirts: fine, almost smooth.
    Cotton,
    /// Light plain-woven shirt cotton: smooth, thin, crisp small wrinkles.
    Jaconet,
    /// Knitted wool: thick, soft, ribbed stitches.
    Wool,
    /// Denim twill: stiff, diagonal twill lines.
    Denim,
    /// Terry cloth: thick, loops all over.
    Terry,
}

impl Fabric {
    pub fn name(self) -> &'static str {
        match self {
            Fabric::Cotton => "cotton",
            Fabric::Jaconet => "jaconet",
            Fabric::Wool => "wool",
            Fabric::Denim => "denim",
            Fabric::Terry => "terry",
        }
    }
}

/// One item's fabric, in physical units.
#[derive(Clone, Debug)]
pub struct Material {
    pub fabric: Fabric,
    /// Cloth thickness (mm).
    pub thickness_mm: f64,
    /// Areal density (g/m^2).
    pub density_gsm: f64,
    /// Bending rigidity (uN m).
    pub bending_unm: f64,
    /// Texture period (mm) and peak amplitude (mm), orientation in the cloth (rad).
    pub texture_period_mm: f64,
    pub texture_amplitude_mm: f64,
    pub texture_angle: f64,
    /// A texture in place of the fabric's own ([`crate::synth::randomise`]); `None`: the
    /// fabric's.
    pub texture: Option<Texture>,
}

impl Material {
    /// Peirce's bending length (B / (w g))^(1/3) in mm: how far cloth overhangs before it
    /// droops, which sets how tight its folds can be.
    pub fn bending_length_mm(&self) -> f64 {
        let b = self.bending_unm * 1e-6; // N m
        let wg = self.density_gsm * 1e-3 * 9.81; // N / m^2
        (b / wg).cbrt() * 1e3
    }

    /// Half-width (mm) of this cloth's wrinkles: the bending length, widened by thickness
    /// (a fold cannot be tighter than a few thicknesses of its cloth).
    pub fn wrinkle_half_width_mm(&self) -> f64 {
        let from_bending = 0.8 * self.bending_length_mm();
        let from_thickness = 8.0 * self.thickness_mm;
        (from_bending * from_bending + from_thickness * from_thickness).sqrt()
    }

    fn draw(fabric: Fabric, rng: &mut Rng) -> Material {
        // (thickness mm, density g/m^2, rigidity uN m, texture period mm, amplitude mm)
        let (t, w, b, p, a) = match fabric {
            Fabric::Cotton => ((0.5, 0.9), (140.0, 200.0), (2.0, 6.0), (0.8, 1.5), (0.02, 0.06)),
            Fabric::Jaconet => ((0.25, 0.45), (70.0, 110.0), (1.5, 4.0), (0.6, 1.2), (0.01, 0.04)),
            Fabric::Wool => ((2.0, 4.5), (250.0, 400.0), (5.0, 15.0), (3.0, 6.0), (0.5, 1.0)),
            Fabric::Denim => ((0.9, 1.4), (350.0, 480.0), (20.0, 45.0), (1.5, 2.5), (0.08, 0.18)),
            Fabric::Terry => ((3.0, 6.0), (350.0, 550.0), (10.0, 25.0), (2.0, 4.0), (0.5, 1.2)),
        };
        Material {
            fabric,
            thickness_mm: uniform(rng, t.0, t.1),
            density_gsm: uniform(rng, w.0, w.1),
            bending_unm: uniform(rng, b.0, b.1),
            texture_period_mm: uniform(rng, p.0, p.1),
            texture_amplitude_mm: uniform(rng, a.0, a.1),
            texture_angle: uniform(rng, 0.0, PI),
            texture: None,
        }
    }
}

/// A rounded rectangle of cloth in the garment's flat (u, v) frame, mm. `layers` is how many
/// cloth layers it adds there (a sleeve or a leg is a front and a back).
#[derive(Clone, Debug)]
pub struct Piece {
    pub centre: [f64; 2],
    pub half: [f64; 2],
    /// Sine and cosine of its rotation, kept because `contains` runs for every cell.
    sin_cos: (f64, f64),
    pub corner_mm: f64,
    pub layers: u32,
}

impl Piece {
    fn new(centre: [f64; 2], size: [f64; 2], angle: f64, layers: u32) -> Piece {
        let half = [size[0] / 2.0, size[1] / 2.0];
        let corner_mm = 0.15 * half[0].min(half[1]);
        Piece { centre, half, sin_cos: angle.sin_cos(), corner_mm, layers }
    }

    /// The piece `factor` times as large about the garment's origin.
    fn scale(&mut self, factor: f64) {
        for v in self.centre.iter_mut().chain(self.half.iter_mut()) {
            *v *= factor;
        }
        self.corner_mm *= factor;
    }

    fn contains(&self, p: [f64; 2]) -> bool {
        let (s, c) = self.sin_cos;
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let (x, y) = ((c * dx + s * dy).abs(), (-s * dx + c * dy).abs());
        let r = self.corner_mm;
        let (qx, qy) = (x - (self.half[0] - r), y - (self.half[1] - r));
        if qx > r || qy > r {
            return false;
        }
        qx <= 0.0 || qy <= 0.0 || qx * qx + qy * qy <= r * r
    }
}

/// The flat garment: the union of its pieces; where pieces overlap, the most layers count.
#[derive(Clone, Debug)]
pub struct Silhouette {
    pub pieces: Vec<Piece>,
}

impl Silhouette {
    /// Cloth layers at `p` of the flat garment (0 outside it).
    pub fn layers_at(&self, p: [f64; 2]) -> u32 {
        self.pieces.iter().filter(|q| q.contains(p)).map(|q| q.layers).max().unwrap_or(0)
    }

    /// Makes the garment `factor` times as large (its layers unchanged).
    pub fn scale(&mut self, factor: f64) {
        self.pieces.iter_mut().for_each(|q| q.scale(factor));
    }

    /// Axis-aligned bounds `[umin, vmin, umax, vmax]`, a little generous.
    pub fn bounds(&self) -> [f64; 4] {
        let mut b = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
        for q in &self.pieces {
            let r = q.half[0].hypot(q.half[1]);
            b[0] = b[0].min(q.centre[0] - r);
            b[1] = b[1].min(q.centre[1] - r);
            b[2] = b[2].max(q.centre[0] + r);
            b[3] = b[3].max(q.centre[1] + r);
        }
        b
    }
}

/// One garment: what every configuration of it shares.
#[derive(Clone, Debug)]
pub struct Item {
    pub category: String,
    pub material: Material,
    pub silhouette: Silhouette,
    /// Seed of the item's texture noise.
    pub texture_seed: u64,
}

impl Item {
    /// Draws an item of `category` (one of [`CATEGORIES`]).
    pub fn draw(category: &str, rng: &mut Rng) -> Item {
        let pick = |rng: &mut Rng, choices: &[(Fabric, f64)]| {
            let mut x = rng.next_f64();
            for &(f, p) in choices {
                if x < p {
                    return f;
                }
                x -= p;
            }
            choices[choices.len() - 1].0
        };
        use Fabric::*;
        let fabric = match category {
            "tshirt" => pick(rng, &[(Cotton, 0.75), (Jaconet, 0.15), (Wool, 0.10)]),
            "shirt" => pick(rng, &[(Jaconet, 0.55), (Cotton, 0.30), (Denim, 0.15)]),
            "sweater" => pick(rng, &[(Wool, 0.80), (Cotton, 0.20)]),
            "jeans" => pick(rng, &[(Denim, 0.85), (Cotton, 0.15)]),
            _ => pick(rng, &[(Terry, 0.85), (Cotton, 0.15)]),
        };
        let mut material = Material::draw(fabric, rng);
        if category == "sweater" && fabric == Cotton {
            // A sweatshirt: cotton, but fleece-thick.
            material.thickness_mm *= 2.5;
        }
        let silhouette = silhouette(category, rng);
        Item { category: category.to_string(), material, silhouette, texture_seed: rng.next_u64() }
    }
}

/// Flat shapes, mm, v pointing from the collar (or waist) down. Front and back lie on each
/// other, so a garment is 2 layers; collars, plackets, waistbands and hems add more.
fn silhouette(category: &str, rng: &mut Rng) -> Silhouette {
    let mut pieces = Vec::new();
    let sizes = |rng: &mut Rng, w: (f64, f64), l: (f64, f64), sl: (f64, f64), sw: (f64, f64)| {
        let (w, l) = (normal(rng, w.0, w.1), normal(rng, l.0, l.1));
        (w, l, uniform(rng, sl.0, sl.1), uniform(rng, sw.0, sw.1))
    };
    match category {
        "tshirt" => {
            let (w, l, sl, sw) =
                sizes(rng, (520.0, 45.0), (700.0, 50.0), (170.0, 260.0), (160.0, 210.0));
            torso(&mut pieces, rng, [w, l], [sl, sw], 0.6);
            pieces.push(Piece::new([0.0, l - 15.0], [w, 30.0], 0.0, 4)); // hem
        }
        "shirt" => {
            let (w, l, sl, sw) =
                sizes(rng, (540.0, 45.0), (780.0, 55.0), (560.0, 650.0), (180.0, 230.0));
            torso(&mut pieces, rng, [w, l], [sl, sw], 0.35);
            pieces.push(Piece::new([0.0, 25.0], [uniform(rng, 180.0, 230.0), 50.0], 0.0, 4));
            pieces.push(Piece::new([0.0, l / 2.0], [35.0, l], 0.0, 4)); // button placket
        }
        "sweater" => {
            let (w, l, sl, sw) =
                sizes(rng, (550.0, 50.0), (670.0, 45.0), (540.0, 640.0), (190.0, 240.0));
            torso(&mut pieces, rng, [w, l], [sl, sw], 0.3);
            pieces.push(Piece::new([0.0, l - 30.0], [w, 60.0], 0.0, 4)); // ribbed waistband
        }
        "jeans" => {
            let waist = normal(rng, 410.0, 35.0);
            let leg_len = normal(rng, 1020.0, 60.0);
            let leg_w = waist * uniform(rng, 0.5, 0.6);
            pieces.push(Piece::new([0.0, 30.0], [waist, 60.0], 0.0, 4)); // waistband
            for side in [-1.0, 1.0] {
                let a = side * uniform(rng, 0.03, 0.12);
                let (s, c) = a.sin_cos();
                let top = [side * (waist / 2.0 - leg_w / 2.0), 40.0];
                let centre = [top[0] + s * leg_len / 2.0, top[1] + c * leg_len / 2.0];
                pieces.push(Piece::new(centre, [leg_w, leg_len], -a, 2));
            }
        }
        _ => {
            // Towels range from hand towels to bath sheets; hemmed at both short ends.
            let w = uniform(rng, 350.0, 900.0);
            let l = w * uniform(rng, 1.3, 1.9);
            pieces.push(Piece::new([0.0, l / 2.0], [w, l], 0.0, 1));
            pieces.push(Piece::new([0.0, 12.0], [w, 24.0], 0.0, 2));
            pieces.push(Piece::new([0.0, l - 12.0], [w, 24.0], 0.0, 2));
        }
    }
    Silhouette { pieces }
}

/// A torso of `size` (width, length) with two sleeves of `sleeve` (length, width) hanging
/// from the shoulders, `droop` radians below horizontal.
fn torso(pieces: &mut Vec<Piece>, rng: &mut Rng, size: [f64; 2], sleeve: [f64; 2], droop: f64) {
    let [w, l] = size;
    let [sleeve_len, sleeve_w] = sleeve;
    pieces.push(Piece::new([0.0, l / 2.0], [w, l], 0.0, 2));
    for side in [-1.0, 1.0] {
        let a = side * (PI / 2.0 - droop + normal(rng, 0.0, 0.08));
        let (s, c) = a.sin_cos();
        let shoulder = [side * w / 2.0 * 0.92, sleeve_w * 0.5];
        let centre = [shoulder[0] + s * sleeve_len / 2.0, shoulder[1] + c * sleeve_len / 2.0];
        pieces.push(Piece::new(centre, [sleeve_w, sleeve_len], -a, 2));
    }
}
