//! Shape index (Koenderink and van Doorn), its nine classes and their histogram.
//!
//! On the height map, `S = (2/pi) atan2(-(k1 + k2), k1 - k2)` with `k1 >= k2` (upward normal):
//! a bump toward the camera is a cap, S = +1. This equals the authors' code
//! `(2/pi) atan((k2 + k1) / (k2 - k1))` wherever that is defined, and atan2 keeps umbilic
//! points (k1 = k2, a sphere's apex) at exactly +1 or -1 instead of 0/0.
//! Points where both curvatures are below `planar_tolerance` are planar: they get no shape
//! index (NaN), no class (0), and do not count in the histogram.

use crate::grid::{Grid, Mask};
use crate::majority_filter::majority_filter;

/// Class names, index = class - 1.
pub const SI_CLASS_NAMES: [&str; 9] =
    ["cup", "trough", "rut", "saddle rut", "saddle", "saddle ridge", "ridge", "dome", "cap"];
pub const SI_CLASSES: usize = 9;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShapeIndexParams {
    /// Curvature magnitude (1/mm) below which both curvatures count as flat.
    pub planar_tolerance: f64,
    /// Radius of the majority (mode) filter on the class map; 0 disables it.
    pub majority_radius: usize,
}

/// The largest majority-filter radius, on every backend: a 129-pixel window side is far
/// beyond any garment's wrinkle scale, and the GPU filter's 8-bit column counts hold up to
/// 255 pixels.
pub const MAX_MAJORITY_RADIUS: usize = 64;

impl Default for ShapeIndexParams {
    fn default() -> Self {
        ShapeIndexParams { planar_tolerance: 1e-2, majority_radius: 3 }
    }
}

impl ShapeIndexParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.planar_tolerance.is_finite() && self.planar_tolerance >= 0.0) {
            return Err("shape_index.planar_tolerance must be a number >= 0".into());
        }
        if self.majority_radius > MAX_MAJORITY_RADIUS {
            return Err(format!(
                "shape_index.majority_radius must be at most {MAX_MAJORITY_RADIUS}"
            ));
        }
        Ok(())
    }
}

/// Shape index in [-1, 1] of principal curvatures `k1 >= k2`.
///
/// ```
/// use kernels_ref::shape_index::{shape_class, shape_index};
/// assert_eq!(shape_index(-0.1, -0.1), 1.0); // cap (umbilic)
/// assert_eq!(shape_class(shape_index(0.0, -0.1)), 7); // ridge
/// assert_eq!(shape_class(shape_index(0.1, -0.1)), 5); // saddle
/// ```
pub fn shape_index(k1: f64, k2: f64) -> f64 {
    std::f64::consts::FRAC_2_PI * (-(k1 + k2)).atan2(k1 - k2)
}

/// Class 1 (cup) .. 9 (cap) of a shape index; edges at +-1/8, +-3/8, +-5/8, +-7/8, each class
/// closed below and open above (S = 1 is a cap).
pub fn shape_class(s: f64) -> u8 {
    ((4.0 * s + 4.5).floor() as i64 + 1).clamp(1, 9) as u8
}

/// Shape index (NaN where planar or outside `garment`) and class maps (0 there).
pub fn shape_index_maps(
    k1: &Grid<f32>,
    k2: &Grid<f32>,
    garment: &Mask,
    planar_tolerance: f64,
) -> (Grid<f32>, Grid<u8>) {
    let in_garment = k1.zip_map(garment, |&a, &g| g.then_some(a));
    let si = in_garment.zip_map(k2, |&a, &b| {
        let (Some(a), b) = (a.map(f64::from), b as f64) else { return f32::NAN };
        if a.abs() < planar_tolerance && b.abs() < planar_tolerance {
            f32::NAN
        } else {
            shape_index(a, b) as f32
        }
    });
    let classes = si.map(|&s| if s.is_nan() { 0 } else { shape_class(s as f64) });
    (si, classes)
}

/// Classes after the majority filter.
pub fn filtered_classes(classes: &Grid<u8>, p: &ShapeIndexParams) -> Grid<u8> {
    majority_filter(classes, p.majority_radius)
}

/// L2-normalised counts of classes 1..9 over garment pixels (all zeros when none has a class).
pub fn si_histogram(classes: &Grid<u8>, garment: &Mask) -> [f32; SI_CLASSES] {
    let mut counts = [0f64; SI_CLASSES];
    for (&c, &g) in classes.data().iter().zip(garment.data()) {
        if g && c >= 1 {
            counts[c as usize - 1] += 1.0;
        }
    }
    let norm = counts.iter().map(|c| c * c).sum::<f64>().sqrt();
    counts.map(|c| if norm > 0.0 { (c / norm) as f32 } else { 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_edges() {
        assert_eq!(shape_class(-1.0), 1);
        assert_eq!(shape_class(-0.875), 2);
        assert_eq!(shape_class(-0.126), 4);
        assert_eq!(shape_class(-0.125), 5);
        assert_eq!(shape_class(0.0), 5);
        assert_eq!(shape_class(0.125), 6);
        assert_eq!(shape_class(0.5), 7);
        assert_eq!(shape_class(0.874), 8);
        assert_eq!(shape_class(0.875), 9);
        assert_eq!(shape_class(1.0), 9);
    }

    #[test]
    fn umbilics_and_signs() {
        assert_eq!(shape_index(0.2, 0.2), -1.0); // cup
        assert_eq!(shape_index(-0.2, -0.2), 1.0); // cap
        assert_eq!(shape_index(0.1, 0.0), -0.5); // rut (a trough-like valley)
        assert_eq!(shape_class(shape_index(0.1, 0.0)), 3);
    }

    #[test]
    fn planar_points_get_no_class_and_histogram_is_l2() {
        let k1 = Grid::from_vec(3, 1, vec![0.0f32, -0.1, 0.1]);
        let k2 = Grid::from_vec(3, 1, vec![0.0f32, -0.1, 0.1]);
        let garment = Mask::new(3, 1, true);
        let (si, cls) = shape_index_maps(&k1, &k2, &garment, 1e-3);
        assert!(si[(0, 0)].is_nan());
        assert_eq!(cls.data(), &[0, 9, 1]);
        let h = si_histogram(&cls, &garment);
        let r = std::f32::consts::FRAC_1_SQRT_2;
        assert!((h[0] - r).abs() < 1e-6 && (h[8] - r).abs() < 1e-6);
        assert_eq!(si_histogram(&Grid::new(2, 2, 0), &Mask::new(2, 2, true)), [0.0; 9]);
    }
}
