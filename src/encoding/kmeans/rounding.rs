//! Margins for the rounding of computed distances, which turn bounds on exact distances
//! (triangle inequality) into proofs about computed values.

#[cfg(doc)]
use super::squared_distance;

/// How far a computed [`squared_distance`] can be from the exact squared distance `e` of its
/// two (f32) points: within `rel * e + abs`. The accelerated seeding and assignment use it to
/// turn exact-distance bounds (triangle inequality) into proofs about computed values. It is
/// generous, 4 times the classic bound on recursive summation of non-negative terms plus 1e-9
/// for the f64 arithmetic of the bounds, so that near ties always fall back to computing.
#[derive(Clone, Copy, Debug)]
pub(super) struct RoundingBound {
    pub(super) rel: f64,
    pub(super) abs: f64,
}

impl RoundingBound {
    pub(super) fn new(dim: usize) -> Self {
        // Longest chain of roundings behind one term: its difference and square, its lane
        // (dim / 8 additions), the 8-lane sum, the tail's additions and the final one.
        let chain = (dim / 8 + dim % 8 + 12) as f64;
        let unit = f64::from(f32::EPSILON) / 2.0;
        // Results in the subnormal range round with an absolute error up to 2^-150 each.
        RoundingBound { rel: 4.0 * chain * unit + 1e-9, abs: (chain + 8.0) * 2f64.powi(-140) }
    }

    /// An upper bound on the exact distance (not squared) behind a computed squared distance.
    pub(super) fn upper(&self, squared: f32) -> f64 {
        ((f64::from(squared) + self.abs) / (1.0 - self.rel)).sqrt()
    }

    /// A lower bound on the exact distance behind a computed squared distance (0 when that
    /// overflowed).
    pub(super) fn lower(&self, squared: f32) -> f64 {
        if squared.is_finite() {
            ((f64::from(squared) - self.abs).max(0.0) / (1.0 + self.rel)).sqrt()
        } else {
            0.0
        }
    }

    /// Whether every point at exact distance at least `distance` from a row has a computed
    /// squared distance to it strictly above `squared`.
    pub(super) fn beyond(&self, distance: f64, squared: f32) -> bool {
        distance > 0.0 && distance * distance * (1.0 - self.rel) - self.abs > f64::from(squared)
    }

    /// A value c such that any centre with a lower bound on its exact distance from a row
    /// above c, that lower bound being an f32 within a relative 2^-24 of its exact value (a
    /// correctly rounded difference), has a computed squared distance strictly above the
    /// squared distance `squared` whose [`upper`](Self::upper) bound is `upper`.
    pub(super) fn clearance(&self, upper: f64) -> f32 {
        // Exact distance e > upper = sqrt((squared + abs) / (1 - rel)) gives a computed
        // squared distance above e² (1 - rel) - abs > squared; the factor covers the
        // roundings of the bound and of the f64 root.
        round_up(upper * (1.0 + 2f64.powi(-22)))
    }
}

/// A lower bound on the exact value of a correctly rounded f32 difference (within a relative
/// 2^-24 of it).
pub(super) fn unrounded(v: f32) -> f64 {
    let v = f64::from(v);
    v - v.abs() * f64::from(f32::EPSILON)
}

/// The largest f32 not above `v`.
pub(super) fn round_down(v: f64) -> f32 {
    let f = v as f32;
    if f64::from(f) <= v {
        f
    } else if f > 0.0 {
        f32::from_bits(f.to_bits() - 1)
    } else if f == 0.0 {
        -f32::from_bits(1)
    } else {
        f32::from_bits(f.to_bits() + 1)
    }
}

/// The smallest f32 not below `v >= 0`.
pub(super) fn round_up(v: f64) -> f32 {
    debug_assert!(v >= 0.0);
    let f = v as f32;
    if f64::from(f) >= v {
        f
    } else {
        f32::from_bits(f.to_bits() + 1)
    }
}
