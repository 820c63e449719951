//! Stacking: each garment, in drop order, lies on the pile surface below it.
//!
//! Where garment `i` covers the table, its base is the surface below, draped: cloth bridges
//! the valleys between the crests under it instead of following every wrinkle. The drape
//! is the surface below dilated by two bending lengths and blurred by one (Peirce's bending
//! length: how far cloth overhangs before it droops), never below the surface itself; it
//! eases back to that surface within one bending length of the garment's edge, where the
//! cloth hangs down onto what lies below. On the base goes the garment's own height field
//! (its layers, folds, wrinkles, heaps and texture), which is never thinner than half its
//! cloth, so the garment dropped later is always the visible one where it covers.

use super::PileGarment;
use crate::synth::crumple::{gaussian_blur, CellGrid, ClothHeights};
use crate::synth::sensor::Surface;
use kernels_ref::distance_transform::nearest_feature;
use kernels_ref::grid::{Grid, Mask};

/// The stacked pile as a height field over table coordinates (mm), with which garment is
/// on top of each cell and whether that garment has a crest there.
pub struct PileSurface {
    pub grid: CellGrid,
    /// Height above the table (mm).
    pub height: Grid<f32>,
    /// 0 where the table is bare, `i + 1` where garment `i` is on top.
    pub top: Grid<u8>,
    /// Crest cells of the garment on top.
    pub crest: Mask,
}

impl PileSurface {
    /// Cell nearest to table point `(a, b)`, if on the grid.
    fn cell(&self, a: f64, b: f64) -> Option<(usize, usize)> {
        let x = ((a - self.grid.origin[0]) / self.grid.cell_mm).round();
        let y = ((b - self.grid.origin[1]) / self.grid.cell_mm).round();
        let ok = x >= 0.0 && y >= 0.0 && x < self.grid.width as f64 && y < self.grid.height as f64;
        ok.then_some((x as usize, y as usize))
    }

    /// A little above the highest point of the pile (mm).
    pub fn top_mm(&self) -> f64 {
        f64::from(self.height.data().iter().fold(0.0f32, |m, &h| m.max(h))) + 1.0
    }

    /// The garment on top at table point `(a, b)` (0: none) and whether it has a crest there.
    pub fn top_at(&self, a: f64, b: f64) -> (u8, bool) {
        self.cell(a, b).map_or((0, false), |c| (self.top[c], self.crest[c]))
    }
}

impl Surface for PileSurface {
    fn height_at(&self, a: f64, b: f64) -> f64 {
        crate::synth::crumple::bilinear(&self.height, self.grid.origin, self.grid.cell_mm, a, b)
    }

    fn garment_at(&self, a: f64, b: f64) -> bool {
        self.top_at(a, b).0 > 0
    }
}

/// Stacks the garments present, in drop order, on the table grid `grid`.
pub(super) fn stack(grid: &CellGrid, garments: &[PileGarment], present: &[bool]) -> PileSurface {
    let (w, h) = (grid.width, grid.height);
    let mut height = Grid::new(w, h, 0.0f32);
    let mut top = Grid::new(w, h, 0u8);
    let mut crest = Grid::new(w, h, false);
    for (g, _) in garments.iter().zip(present).filter(|(_, p)| **p) {
        let cloth = &g.cloth;
        let (gw, gh) = (cloth.garment.width(), cloth.garment.height());
        let [x0, y0] = g.offset;
        let below = height.crop(x0, y0, gw, gh);
        let bending_mm = g.model.material.bending_length_mm();
        let sigma = bending_mm / grid.cell_mm;
        let drape = gaussian_blur(&max_filter(&below, (2.0 * sigma).round() as usize), sigma);
        let crests = cloth.crest.as_ref();
        for y in 0..gh {
            for x in 0..gw {
                if !cloth.garment[(x, y)] {
                    continue;
                }
                let under = below[(x, y)];
                let base = under + g.hang[(x, y)] * (drape[(x, y)] - under).max(0.0);
                let c = (x0 + x, y0 + y);
                height[c] = base + cloth.height[(x, y)];
                top[c] = (g.index + 1) as u8;
                crest[c] = crests.is_some_and(|m| m[(x, y)]);
            }
        }
    }
    PileSurface { grid: *grid, height, top, crest }
}

/// How much of the drape each cell of a garment takes: 0 at its edge, where the cloth hangs
/// down onto the surface below, rising to 1 over one bending length.
pub(super) fn hang(cloth: &ClothHeights, bending_mm: f64) -> Grid<f32> {
    let edge = nearest_feature(&cloth.garment.map(|&c| !c));
    edge.dist2.map(|&d2| smoothstep((d2 as f64).sqrt() * cloth.cell_mm / bending_mm) as f32)
}

/// Maximum over the (2r+1)^2 square around each cell (clamped at the edges).
fn max_filter(g: &Grid<f32>, r: usize) -> Grid<f32> {
    if r == 0 {
        return g.clone();
    }
    let (w, h) = (g.width(), g.height());
    let pass = |src: &Grid<f32>, horizontal: bool| {
        Grid::par_from_fn(w, h, |x, y| {
            let (c, n) = if horizontal { (x, w) } else { (y, h) };
            let (lo, hi) = (c.saturating_sub(r), (c + r).min(n - 1));
            (lo..=hi)
                .map(|i| if horizontal { src[(i, y)] } else { src[(x, i)] })
                .fold(f32::MIN, f32::max)
        })
    };
    pass(&pass(g, true), false)
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_filter_spreads_a_peak_over_a_square() {
        let mut g = Grid::new(9, 7, 0.0f32);
        g[(4, 3)] = 2.0;
        let m = max_filter(&g, 2);
        for y in 0..7usize {
            for x in 0..9usize {
                let inside = x.abs_diff(4) <= 2 && y.abs_diff(3) <= 2;
                assert_eq!(m[(x, y)], if inside { 2.0 } else { 0.0 }, "({x}, {y})");
            }
        }
    }
}
