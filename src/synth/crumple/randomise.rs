//! Randomised wrinkle profiles and fold edges of a configuration (see
//! [`crate::synth::randomise`]).

use super::Configuration;
use crate::synth::random::{uniform, Rng};
use std::f64::consts::TAU;

/// The cross-section of a wrinkle, across its ridge line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Profile {
    /// The default model's Gaussian ridge (a crease when the height is negative).
    Gaussian,
    /// A sharp crease: a V (tent) of half-base two half-widths, kinked on the ridge line.
    Sharp,
    /// A ripple train: parallel crests `wavelength` (mm) apart under a Gaussian envelope of
    /// 2.5 half-widths, as cloth compressed along its length ripples.
    Ripple { wavelength: f64 },
    /// A buckle: one flank steep (half-width x (1 - |a|)), the other long (x (1 + |a|)),
    /// the steep one on the side of the sign of `asymmetry`.
    Buckle { asymmetry: f64 },
}

impl Profile {
    /// How far across (in half-widths) the profile reaches.
    pub fn reach(&self) -> f64 {
        match self {
            Profile::Gaussian => 4.0,
            Profile::Sharp => 2.0,
            Profile::Ripple { .. } => 8.0,
            Profile::Buckle { asymmetry } => 4.0 * (1.0 + asymmetry.abs()),
        }
    }

    /// The profile at `across` mm from the ridge line, 1 on it, for half-width `hw`.
    pub fn shape(&self, across: f64, hw: f64) -> f64 {
        match *self {
            Profile::Gaussian => (-across * across / (2.0 * hw.powi(2))).exp(),
            Profile::Sharp => (1.0 - across.abs() / (2.0 * hw)).max(0.0),
            Profile::Ripple { wavelength } => {
                let envelope = 2.5 * hw;
                (TAU * across / wavelength).cos()
                    * (-across * across / (2.0 * envelope * envelope)).exp()
            }
            Profile::Buckle { asymmetry } => {
                let steep_side = across * asymmetry > 0.0;
                let sigma =
                    hw * if steep_side { 1.0 - asymmetry.abs() } else { 1.0 + asymmetry.abs() };
                (-across * across / (2.0 * sigma * sigma)).exp()
            }
        }
    }

    /// 0 Gaussian, 1 sharp, 2 ripple, 3 buckle: an index for counting kinds.
    pub fn kind(&self) -> usize {
        match self {
            Profile::Gaussian => 0,
            Profile::Sharp => 1,
            Profile::Ripple { .. } => 2,
            Profile::Buckle { .. } => 3,
        }
    }
}

impl Configuration {
    /// Draws the randomised extras from `rng` (a stream of their own): a profile per wrinkle
    /// (40% Gaussian, 20% each sharp, ripple, buckle) and, for half the configurations,
    /// hard fold edges.
    pub fn randomise(&mut self, rng: &mut Rng) {
        self.hard_edges = rng.next_f64() < 0.5;
        for k in &mut self.wrinkles {
            let x = rng.next_f64();
            k.profile = if x < 0.4 {
                Profile::Gaussian
            } else if x < 0.6 {
                // Sharp creases are mostly valleys, pressed in.
                if rng.next_f64() < 0.5 {
                    k.height = -k.height.abs() * 0.6;
                }
                Profile::Sharp
            } else if x < 0.8 {
                // Several crests in a row: each lower than a single ridge.
                k.height *= 0.5;
                Profile::Ripple { wavelength: k.half_width * uniform(rng, 2.5, 4.0) }
            } else {
                let a = uniform(rng, 0.3, 0.7);
                Profile::Buckle { asymmetry: if rng.next_f64() < 0.5 { -a } else { a } }
            };
        }
    }

    /// How many wrinkles have each profile, by [`Profile::kind`].
    pub fn profile_counts(&self) -> [usize; 4] {
        let mut n = [0; 4];
        for k in &self.wrinkles {
            n[k.profile.kind()] += 1;
        }
        n
    }

    /// Whether the folds end in steps (randomised configurations only).
    pub fn hard_edges(&self) -> bool {
        self.hard_edges
    }

    /// How many times the item is folded.
    pub fn fold_count(&self) -> usize {
        self.folds.len()
    }
}
