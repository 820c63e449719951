//! Domain randomisation (`synth --randomise`): garments and tables drawn beyond what the
//! default model draws, so that a recogniser trained on them meets fewer surprises on data
//! from elsewhere.
//!
//! - **Items** ([`Item::randomise`]): sizes scaled by 0.75-1.3 (wider than any category's
//!   own spread), cloth 0.7-1.5 times as thick, and for 60% of items a texture of
//!   [`Texture`] (ribbed, waffle, smooth, random-phase) with a period of 0.5-8 mm and an
//!   amplitude of 0.01-1.2 mm (both log-uniform) in place of the fabric's own.
//! - **Configurations** (`Configuration::randomise`): each wrinkle gets a profile of
//!   [`Profile`] (Gaussian ridge as by default, sharp V crease, ripple train, asymmetric
//!   buckle), and half the configurations fold with hard edges (steps at fold lines instead
//!   of the smooth roll-off).
//! - **Tables** ([`TableSurface`]): a slight bow and twist (up to 3 mm at 0.5 m from the
//!   centre) and a wood-grain-like texture of up to 0.3 mm.
//!
//! Every draw comes from streams of its own (40: items, 41: configurations and tables), so
//! without randomisation nothing is drawn and the output is the default model's, byte for
//! byte.

use super::crumple::ClothHeights;
use super::garment::Item;
use super::random::{uniform, value_noise, Rng};
use super::sensor::Surface;
use std::f64::consts::{PI, TAU};

pub use super::crumple::Profile;

/// Textures beyond the five fabrics' own, in the fabric's (period, amplitude) units.
#[derive(Clone, Debug, PartialEq)]
pub enum Texture {
    /// Sharp triangular ribs across the cloth (rib knits, corduroy).
    Ribbed,
    /// Raised lines both ways with square pockets between them (waffle weave).
    Waffle,
    /// Almost no texture (satin, poplin, coated cloth).
    Smooth,
    /// A sum of four waves of random direction, frequency and phase: `[fa, fb, phase]`.
    RandomPhase([[f64; 3]; 4]),
}

impl Texture {
    /// Height at texture coordinates `(a, b)` (periods), `amp` the peak amplitude, `noise` a
    /// smooth noise value there in [-1, 1].
    pub fn height(&self, amp: f64, a: f64, b: f64, noise: f64) -> f64 {
        let triangle = |t: f64| 1.0 - 4.0 * (t - t.floor() - 0.5).abs();
        match self {
            Texture::Ribbed => amp * (triangle(a) + 0.1 * noise),
            Texture::Waffle => amp * ((TAU * a).cos().max((TAU * b).cos()) + 0.1 * noise),
            Texture::Smooth => 0.1 * amp * noise,
            Texture::RandomPhase(waves) => {
                let sum: f64 =
                    waves.iter().map(|w| (TAU * (w[0] * a + w[1] * b) + w[2]).cos()).sum();
                amp * sum / 2.0
            }
        }
    }

    /// The name used in the README and in tests.
    pub fn name(&self) -> &'static str {
        match self {
            Texture::Ribbed => "ribbed",
            Texture::Waffle => "waffle",
            Texture::Smooth => "smooth",
            Texture::RandomPhase(_) => "random-phase",
        }
    }
}

fn log_uniform(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    uniform(rng, lo.ln(), hi.ln()).exp()
}

impl Item {
    /// Randomises the item's size, thickness and texture (see the module docs).
    pub fn randomise(&mut self, rng: &mut Rng) {
        self.silhouette.scale(uniform(rng, 0.75, 1.3));
        let m = &mut self.material;
        m.thickness_mm *= uniform(rng, 0.7, 1.5);
        if rng.next_f64() < 0.6 {
            m.texture = Some(match rng.below(4) {
                0 => Texture::Ribbed,
                1 => Texture::Waffle,
                2 => Texture::Smooth,
                _ => {
                    let mut waves = [[0.0; 3]; 4];
                    for w in &mut waves {
                        let (phi, f) = (uniform(rng, 0.0, PI), uniform(rng, 0.5, 1.5));
                        *w = [f * phi.cos(), f * phi.sin(), uniform(rng, 0.0, TAU)];
                    }
                    Texture::RandomPhase(waves)
                }
            });
            m.texture_period_mm = log_uniform(rng, 0.5, 8.0);
            m.texture_amplitude_mm = log_uniform(rng, 0.01, 1.2);
        }
    }
}

/// The table top's own shape: a slight bow (a quadratic in table coordinates) and a grain.
#[derive(Clone, Debug)]
pub struct TableSurface {
    /// Height (mm) = `bow[0] a^2 + bow[1] a b + bow[2] b^2` (mm per mm^2).
    pub bow: [f64; 3],
    /// Grain amplitude (mm), its period along and across the grain (mm), and direction.
    pub grain_mm: f64,
    pub grain_period_mm: [f64; 2],
    grain_rotation: (f64, f64),
    grain_seed: u64,
}

impl TableSurface {
    /// The largest bow (mm) at 500 mm from the table's centre.
    pub const MAX_BOW_MM: f64 = 3.0;
    /// The largest grain amplitude (mm).
    pub const MAX_GRAIN_MM: f64 = 0.3;

    pub fn draw(rng: &mut Rng) -> TableSurface {
        let r2 = 500.0f64 * 500.0;
        let mut c = || uniform(rng, -1.0, 1.0) * Self::MAX_BOW_MM / r2;
        // |a^2 x + a b y + b^2 z| <= (|x| + |y| / 2 + |z|) max(a^2 + b^2): the bow stays
        // within MAX_BOW_MM at 500 mm once scaled by 2.5 at most.
        let bow = [c() / 2.5, c() / 2.5, c() / 2.5];
        TableSurface {
            bow,
            grain_mm: uniform(rng, 0.0, Self::MAX_GRAIN_MM),
            grain_period_mm: [uniform(rng, 10.0, 60.0), uniform(rng, 1.0, 5.0)],
            grain_rotation: uniform(rng, 0.0, PI).sin_cos(),
            grain_seed: rng.next_u64(),
        }
    }

    /// Height (mm) of the table top at table point `(a, b)`.
    pub fn height_at(&self, a: f64, b: f64) -> f64 {
        self.bow_at(a, b) + self.grain_at(a, b)
    }

    /// The bow (mm) at `(a, b)`.
    pub fn bow_at(&self, a: f64, b: f64) -> f64 {
        let [x, y, z] = self.bow;
        x * a * a + y * a * b + z * b * b
    }

    /// The grain (mm) at `(a, b)`.
    pub fn grain_at(&self, a: f64, b: f64) -> f64 {
        let (s, c) = self.grain_rotation;
        let along = (c * a + s * b) / self.grain_period_mm[0];
        let across = (-s * a + c * b) / self.grain_period_mm[1];
        self.grain_mm * value_noise(self.grain_seed, along, across)
    }
}

/// A garment lying on a [`TableSurface`]: the cloth follows the table's bow and covers its
/// grain.
pub struct OnTable<'a> {
    pub cloth: &'a ClothHeights,
    pub table: &'a TableSurface,
}

impl Surface for OnTable<'_> {
    fn height_at(&self, a: f64, b: f64) -> f64 {
        self.table.bow_at(a, b) + self.cloth.height_at(a, b)
    }

    fn garment_at(&self, a: f64, b: f64) -> bool {
        self.cloth.garment_at(a, b)
    }

    fn detail_at(&self, a: f64, b: f64) -> Option<f64> {
        (!self.cloth.garment_at(a, b)).then(|| self.table.grain_at(a, b))
    }
}
