//! Pictures people would rather look at than arrays: shaded relief, shape-index class colours,
//! ridge and contour overlays. Each returns packed RGB8 rows.

use kernels_ref::bspline_surface::SurfaceMaps;
use kernels_ref::grid::{Grid, Mask};

/// Colours of shape-index classes 1 (cup) .. 9 (cap): blue for concave, yellow for saddles,
/// red for convex, as in Koenderink's figures. Index = class - 1.
pub const SI_CLASS_COLOURS: [[u8; 3]; 9] = [
    [0, 0, 160],     // 1 cup
    [0, 90, 255],    // 2 trough
    [0, 190, 255],   // 3 rut
    [100, 230, 180], // 4 saddle rut
    [240, 240, 60],  // 5 saddle
    [255, 190, 0],   // 6 saddle ridge
    [255, 110, 0],   // 7 ridge
    [225, 30, 0],    // 8 dome
    [130, 0, 40],    // 9 cap
];
/// Garment pixels that are planar (no class).
pub const PLANAR_COLOUR: [u8; 3] = [235, 235, 235];
/// Everything outside the garment.
pub const OUTSIDE_COLOUR: [u8; 3] = [40, 40, 40];

/// Class map in [`SI_CLASS_COLOURS`].
pub fn si_class_rgb(classes: &Grid<u8>, garment: &Mask) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(classes.len() * 3);
    for (&c, &g) in classes.data().iter().zip(garment.data()) {
        let colour = match (g, c) {
            (false, _) => OUTSIDE_COLOUR,
            (true, 0) => PLANAR_COLOUR,
            (true, c) => SI_CLASS_COLOURS[(c as usize - 1).min(8)],
        };
        rgb.extend_from_slice(&colour);
    }
    rgb
}

/// Shaded relief of the fitted surface, lit from the upper left; height tints the garment
/// from dark blue-grey (table level) to warm white (the highest point), outside is dimmed.
pub fn height_relief_rgb(s: &SurfaceMaps, garment: &Mask) -> Vec<u8> {
    let top =
        s.z.data()
            .iter()
            .zip(garment.data())
            .filter(|(_, g)| **g)
            .map(|(z, _)| *z)
            .fold(1.0f32, f32::max);
    let light = normalise([-1.0, -1.0, 1.5]);
    let mut rgb = Vec::with_capacity(s.z.len() * 3);
    for i in 0..s.z.len() {
        let n = normalise([-s.zx.data()[i], -s.zy.data()[i], 1.0]);
        let shade = 0.35 + 0.65 * (n[0] * light[0] + n[1] * light[1] + n[2] * light[2]).max(0.0);
        let t = (s.z.data()[i] / top).clamp(0.0, 1.0);
        let tint = [0.45 + 0.55 * t, 0.5 + 0.45 * t, 0.6 + 0.3 * t];
        let dim = if garment.data()[i] { 1.0 } else { 0.45 };
        for c in tint {
            rgb.push((255.0 * (c * shade * dim).clamp(0.0, 1.0)) as u8);
        }
    }
    rgb
}

/// `base` with `ridges` in red and `contours` in green painted over it.
pub fn overlay_rgb(base: &[u8], ridges: &Mask, contours: &Mask) -> Vec<u8> {
    let mut rgb = base.to_vec();
    for i in 0..ridges.len() {
        let colour = if ridges.data()[i] {
            [255, 0, 0]
        } else if contours.data()[i] {
            [0, 220, 0]
        } else {
            continue;
        };
        rgb[3 * i..3 * i + 3].copy_from_slice(&colour);
    }
    rgb
}

fn normalise(v: [f32; 3]) -> [f32; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_colours_follow_the_table() {
        let classes = Grid::from_vec(3, 1, vec![9u8, 0, 1]);
        let garment = Grid::from_vec(3, 1, vec![true, true, false]);
        let rgb = si_class_rgb(&classes, &garment);
        assert_eq!(&rgb[0..3], &SI_CLASS_COLOURS[8]);
        assert_eq!(&rgb[3..6], &PLANAR_COLOUR);
        assert_eq!(&rgb[6..9], &OUTSIDE_COLOUR);
    }

    #[test]
    fn overlay_paints_ridges_over_contours() {
        let base = vec![7u8; 6];
        let r = Grid::from_vec(2, 1, vec![true, false]);
        let c = Grid::from_vec(2, 1, vec![true, true]);
        assert_eq!(overlay_rgb(&base, &r, &c), vec![255, 0, 0, 0, 220, 0]);
    }
}
