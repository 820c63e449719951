//! Stacking: each garment, in drop order, lies on the pile surface below it.
//!
//! Where garment `i` covers the table, its base is the surface below, draped: cloth rests on
//! the crests under it and bridges the valleys between them that are narrower than about
//! two bending lengths (Peirce's bending length: how far cloth overhangs before it droops),
//! instead of following every wrinkle. The drape is the morphological closing of the
//! surface below by a square of one bending length's radius (which fills such valleys but
//! neither raises nor widens crests), smoothed by half a bending length, and never below the
//! surface itself; it eases back to that surface within one bending length of the
//! garment's edge, where the cloth hangs down onto what lies below. On the base goes the
//! garment's own height field (its layers, folds, wrinkles, heaps and texture), which is
//! never thinner than half its cloth, so the garment dropped later is always the visible
//! one where it covers.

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
    /// Per tile of [`SLOPE_TILE`] cells, the steepest slope of the tiles around it.
    tile_slope: Grid<f32>,
}

/// Side (cells) of the tiles over which [`PileSurface`] bounds its slope.
const SLOPE_TILE: usize = 8;

/// Per tile of `SLOPE_TILE` cells, the steepest slope (height per mm) of the bilinear
/// surface over the tile and its 8 neighbours: both partial derivatives of a bilinear cell
/// are bounded by the largest step between neighbouring cells, so its gradient by sqrt(2)
/// times that.
fn tile_slopes(height: &Grid<f32>, cell_mm: f64) -> Grid<f32> {
    let (w, h) = (height.width(), height.height());
    let (tw, th) = (w.div_ceil(SLOPE_TILE), h.div_ceil(SLOPE_TILE));
    let own = Grid::par_from_fn(tw, th, |tx, ty| {
        let mut steepest = 0.0f32;
        for y in ty * SLOPE_TILE..((ty + 1) * SLOPE_TILE).min(h) {
            for x in tx * SLOPE_TILE..((tx + 1) * SLOPE_TILE).min(w) {
                let here = height[(x, y)];
                if x + 1 < w {
                    steepest = steepest.max((height[(x + 1, y)] - here).abs());
                }
                if y + 1 < h {
                    steepest = steepest.max((height[(x, y + 1)] - here).abs());
                }
                // The step to the cell before, which bounds the bilinear cell on that side.
                if x > 0 {
                    steepest = steepest.max((height[(x - 1, y)] - here).abs());
                }
                if y > 0 {
                    steepest = steepest.max((height[(x, y - 1)] - here).abs());
                }
            }
        }
        (std::f64::consts::SQRT_2 * f64::from(steepest) / cell_mm) as f32
    });
    max_filter(&own, 1)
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

    /// The steepest the bilinear surface gets (height per mm across the table).
    pub fn max_slope(&self) -> f64 {
        f64::from(self.tile_slope.data().iter().fold(0.0f32, |m, &s| m.max(s)))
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

    fn slope_near(&self, a: f64, b: f64) -> Option<(f64, f64)> {
        let CellGrid { origin, cell_mm, width, height } = self.grid;
        let x = (a - origin[0]) / cell_mm;
        let y = (b - origin[1]) / cell_mm;
        // Off the grid the surface is the bare table up to the grid's edge.
        let outside = (-x).max(x - (width - 1) as f64).max((-y).max(y - (height - 1) as f64));
        if outside > 0.0 {
            return Some((0.0, outside * cell_mm));
        }
        let t = |v: f64, n: usize| ((v / SLOPE_TILE as f64) as usize).min(n - 1);
        let tile = (t(x, self.tile_slope.width()), t(y, self.tile_slope.height()));
        // The 3x3 tiles around the point's reach at least one tile beyond it every way.
        Some((f64::from(self.tile_slope[tile]), SLOPE_TILE as f64 * cell_mm))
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
        let sigma = g.model.material.bending_length_mm() / grid.cell_mm;
        let drape = drape(&below, sigma);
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
    let tile_slope = tile_slopes(&height, grid.cell_mm);
    PileSurface { grid: *grid, height, top, crest, tile_slope }
}

/// The closing of `below` by a square of radius `sigma` cells, blurred by `sigma / 2`,
/// computed on cells of about `sigma / 3` (the result is smooth at that scale; each coarse
/// cell takes its highest fine cell, so the drape does not drop below the crests).
fn drape(below: &Grid<f32>, sigma: f64) -> Grid<f32> {
    let f = ((sigma / 3.0).floor() as usize).max(1);
    let (w, h) = (below.width(), below.height());
    let (cw, ch) = (w.div_ceil(f), h.div_ceil(f));
    let coarse = Grid::par_from_fn(cw, ch, |cx, cy| {
        let mut m = f32::MIN;
        for y in cy * f..((cy + 1) * f).min(h) {
            for x in cx * f..((cx + 1) * f).min(w) {
                m = m.max(below[(x, y)]);
            }
        }
        m
    });
    let s = sigma / f as f64;
    let r = s.ceil() as usize;
    let closed = rank_filter(&rank_filter(&coarse, r, f32::max), r, f32::min);
    let smooth = gaussian_blur(&closed, 0.5 * s);
    if f == 1 {
        return smooth;
    }
    // Coarse cell (cx, cy) is centred on fine cell ((cx + 0.5) f - 0.5, ...).
    let at = |v: usize, n: usize| {
        let c = ((v as f64 + 0.5) / f as f64 - 0.5).clamp(0.0, (n - 1) as f64);
        let c0 = (c as usize).min(n.saturating_sub(2));
        (c0, (c - c0 as f64) as f32)
    };
    Grid::par_from_fn(w, h, |x, y| {
        let ((x0, fx), (y0, fy)) = (at(x, cw), at(y, ch));
        let g = |dx: usize, dy: usize| smooth[((x0 + dx).min(cw - 1), (y0 + dy).min(ch - 1))];
        let top = g(0, 0) + (g(1, 0) - g(0, 0)) * fx;
        let bottom = g(0, 1) + (g(1, 1) - g(0, 1)) * fx;
        top + (bottom - top) * fy
    })
}

/// How much of the drape each cell of a garment takes: 0 at its edge, where the cloth hangs
/// down onto the surface below, rising to 1 over one bending length.
pub(super) fn hang(cloth: &ClothHeights, bending_mm: f64) -> Grid<f32> {
    let edge = nearest_feature(&cloth.garment.map(|&c| !c));
    edge.dist2.map(|&d2| smoothstep((d2 as f64).sqrt() * cloth.cell_mm / bending_mm) as f32)
}

/// Maximum over the (2r+1)^2 square around each cell (clamped at the edges).
fn max_filter(g: &Grid<f32>, r: usize) -> Grid<f32> {
    rank_filter(g, r, f32::max)
}

/// `pick` (max: dilation, min: erosion) over the (2r+1)^2 square around each cell
/// (clamped at the edges).
fn rank_filter(g: &Grid<f32>, r: usize, pick: fn(f32, f32) -> f32) -> Grid<f32> {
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
                .reduce(pick)
                .unwrap_or(src[(x, y)])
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
