//! Ground-truth crests of a configuration: where its wrinkles' ridges and its folds' rims
//! lie on the cloth on top (see [`Configuration::heights_on`]).

use super::{CellGrid, Configuration, Fold, Wrinkle};
use crate::synth::garment::Item;
use kernels_ref::grid::{Grid, Mask};
use std::f64::consts::PI;

impl Configuration {
    /// Cells on a wrinkle's ridge line (see [`Configuration::heights_on`]); `wrinkles` is the
    /// summed wrinkle relief on `grid`, `fade` the relief's fade-out towards the edge.
    pub(super) fn wrinkle_crests(
        &self,
        item: &Item,
        grid: CellGrid,
        wrinkles: &Grid<f32>,
        fade: impl Fn(usize, usize) -> f64 + Sync,
    ) -> Mask {
        let CellGrid { origin, cell_mm, width: w, height: h } = grid;
        let min_height = 2.0 * item.material.thickness_mm;
        Grid::par_from_fn(w, h, |x, y| {
            let p = [origin[0] + x as f64 * cell_mm, origin[1] + y as f64 * cell_mm];
            let total = f64::from(wrinkles[(x, y)]);
            self.wrinkles.iter().any(|k| {
                let Some((across, taper)) = k.ridge_coordinates(p) else {
                    return false;
                };
                let own = k.height * taper;
                k.height > 0.0
                    && across.abs() <= 0.5 * k.half_width
                    && taper >= 0.5
                    && fade(x, y) >= 0.5
                    && own * fade(x, y) >= min_height
                    && total >= 0.5 * own
            })
        })
    }

    /// Cells on the rim of a fold edge: the top layer lies within `band_mm` of a line it
    /// was folded across, on the upper part of the rounded edge (higher than the mean of
    /// `height` at `band_mm` around it), not where it rolls down to what lies below.
    pub(super) fn crease_cells(
        &self,
        item: &Item,
        grid: CellGrid,
        band_mm: f64,
        height: &Grid<f32>,
    ) -> Mask {
        let CellGrid { origin, cell_mm, width: w, height: h } = grid;
        let r = ((band_mm / cell_mm).round() as isize).max(1);
        let ring = [(r, 0), (-r, 0), (0, r), (0, -r), (r, r), (-r, -r), (r, -r), (-r, r)];
        Grid::par_from_fn(w, h, |x, y| {
            let (xi, yi) = (x as isize, y as isize);
            let around: f32 = ring
                .iter()
                .map(|&(dx, dy)| height.get_signed(xi + dx, yi + dy).copied().unwrap_or(0.0))
                .sum();
            if height[(x, y)] <= around / ring.len() as f32 {
                return false;
            }
            let mut stack = Vec::with_capacity(1 << self.folds.len());
            let p = [origin[0] + x as f64 * cell_mm, origin[1] + y as f64 * cell_mm];
            self.layers_with_bends(p, &mut stack);
            // The last layer with cloth is the one on top.
            stack
                .iter()
                .rev()
                .find(|(q, _)| item.silhouette.layers_at(self.unplace(*q)) > 0)
                .is_some_and(|&(_, bend)| bend <= band_mm)
        })
    }

    /// [`Configuration::layers_above`], with each layer's distance (mm) to the nearest fold
    /// line it lies on the way through (infinite when no fold touches it).
    fn layers_with_bends(&self, y: [f64; 2], out: &mut Vec<([f64; 2], f64)>) {
        fn walk(folds: &[Fold], y: [f64; 2], bend: f64, out: &mut Vec<([f64; 2], f64)>) {
            let Some((last, rest)) = folds.split_last() else {
                out.push((y, bend));
                return;
            };
            let side = last.side(y);
            if side > 0.0 {
                return;
            }
            let bend = bend.min(-side);
            walk(rest, y, bend, out);
            let start = out.len();
            walk(rest, last.reflect(y), bend, out);
            out[start..].reverse();
        }
        out.clear();
        walk(&self.folds, [y[0] - self.shift[0], y[1] - self.shift[1]], f64::INFINITY, out);
    }
}

impl Wrinkle {
    /// Distance across the ridge line (mm) and the taper at `p`, where the wrinkle reaches.
    fn ridge_coordinates(&self, p: [f64; 2]) -> Option<(f64, f64)> {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let along = dx * self.direction[0] + dy * self.direction[1];
        if along.abs() >= self.half_length {
            return None;
        }
        let across = -dx * self.direction[1] + dy * self.direction[0] - self.bend * along * along;
        Some((across, 0.5 + 0.5 * (PI * along / self.half_length).cos()))
    }
}
