//! Inputs with known answers shared by the unit tests of several stages.

use crate::grid::{Grid, Mask};

/// Sine wrinkles `h = a sin(2 pi x / l)` (mm) running along y, on a `w x h` grid.
pub fn sine_wrinkles(w: usize, h: usize, a: f64, l: f64) -> Grid<f32> {
    let tau = std::f64::consts::TAU;
    Grid::from_fn(w, h, |x, _| (a * (tau * x as f64 / l).sin()) as f32)
}

/// A mask drawn as text rows, `#` = set.
pub fn mask_from(rows: &[&str]) -> Mask {
    let h = rows.len();
    let w = rows.first().map_or(0, |r| r.len());
    Mask::from_fn(w, h, |x, y| rows[y].as_bytes()[x] == b'#')
}
