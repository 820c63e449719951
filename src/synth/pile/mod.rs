//! Piles of garments on the table, for the robot's sorting task: the robot segments the
//! pile, picks the top garment, recognises it, grasps it on a fold and removes it; the scene
//! is then rendered again with the garments that are left, until the table is empty.
//!
//! A [`Pile`] draws `K` items from the generator's own items ([`super::draw_item`], so item
//! `shirt-12` is the same item here as in a dataset), crumples each anew
//! ([`Configuration::draw`]) and drops them one after the other near the table's centre:
//! the drop order is the stacking order. [`Pile::render`] stacks the garments still present
//! (see [`stack`]) and renders the result with the dataset's camera and sensor models, with
//! the ground truth a simulation needs: which garment is seen at each pixel, where its
//! folds' crests are, and which garments lie on which.

mod stack;
mod views;
mod write;

#[cfg(test)]
mod tests;

use super::crumple::{CellGrid, ClothHeights, Configuration};
use super::garment::{Item, CATEGORIES};
use super::random::{stream, uniform, Rng};
use super::sensor::{march, measure, Hit, Readout, Scene};
use super::{draw_item, item_id, Sensor};
use crate::error::{Error, Result};
use crate::io::{MASK_BACKGROUND, MASK_GARMENT, MASK_TABLE};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::plane::Intrinsics;
use rayon::prelude::*;

pub use stack::PileSurface;
pub use views::{synthesize_pile_views, PileViewsSummary};
pub use write::{pile_json, synthesize_piles, PileSummary, PILES_COLUMNS};

/// The most garments one pile holds (instance labels are 8-bit; piles stay manageable).
pub const MAX_PILE_GARMENTS: usize = 32;

/// What piles to generate; [`PileParams::check`] validates it once.
#[derive(Clone, Debug)]
pub struct PileParams {
    /// Garments per pile.
    pub garments: usize,
    /// Categories the garments are drawn from.
    pub categories: Vec<String>,
    /// Items `item_offset .. item_offset + items_per_class` of each category make the pool
    /// a pile draws from, without repeats. A dataset with `items_per_class = n` uses items
    /// `0..n`, so `item_offset = n` gives piles of items never seen in training.
    pub items_per_class: usize,
    pub item_offset: usize,
    pub width: usize,
    pub height: usize,
    /// Each rendering is measured by every sensor listed.
    pub sensors: Vec<Sensor>,
    pub seed: u64,
    /// How many piles [`synthesize_piles`] writes (piles `0..piles`).
    pub piles: usize,
}

impl Default for PileParams {
    /// 5 garments from items 10..19 of every category (unseen by a default dataset), VGA,
    /// stereo, 10 piles.
    fn default() -> Self {
        PileParams {
            garments: 5,
            categories: CATEGORIES.iter().map(|c| c.to_string()).collect(),
            items_per_class: 10,
            item_offset: 10,
            width: 640,
            height: 480,
            sensors: vec![Sensor::Stereo],
            seed: 0,
            piles: 10,
        }
    }
}

/// Parameters that passed [`PileParams::check`].
#[derive(Clone, Debug)]
pub struct CheckedPileParams(PileParams);

impl PileParams {
    pub fn check(self) -> Result<CheckedPileParams> {
        if !(1..=MAX_PILE_GARMENTS).contains(&self.garments) {
            return Err(Error::parameter(format!(
                "`garments` {} must be in 1..={MAX_PILE_GARMENTS}",
                self.garments
            )));
        }
        if self.piles == 0 {
            return Err(Error::parameter("`piles` must be at least 1"));
        }
        super::check_frames(self.width, self.height, &self.categories)?;
        if self.sensors.is_empty() || self.categories.is_empty() {
            return Err(Error::parameter("need at least one sensor and one category"));
        }
        if self.item_offset.checked_add(self.items_per_class).is_none_or(|end| end > 1_000_000) {
            return Err(Error::parameter(format!(
                "`item_offset` {} + `items_per_class` {} must stay below 1000000",
                self.item_offset, self.items_per_class
            )));
        }
        let pool = self.categories.len() * self.items_per_class;
        if self.garments > pool {
            return Err(Error::parameter(format!(
                "`garments` {} is more than the {pool} items available ({} categories x \
                 `items_per_class` {})",
                self.garments,
                self.categories.len(),
                self.items_per_class
            )));
        }
        Ok(CheckedPileParams(self))
    }
}

impl CheckedPileParams {
    pub fn get(&self) -> &PileParams {
        &self.0
    }
}

/// One garment of a pile: which item, how it lies, and its own height field (with its
/// crests) on the pile's table grid.
pub struct PileGarment {
    /// Position in the drop order: garment `i` was dropped `i`-th, onto garments `0..i`.
    pub index: usize,
    pub category: String,
    /// Item id ([`item_id`]) and index within its category.
    pub item: String,
    pub item_index: usize,
    pub model: Item,
    pub configuration: Configuration,
    /// The garment alone on the table, on a window of the pile's grid.
    cloth: ClothHeights,
    /// Cell of the pile grid where the window's cell (0, 0) lies.
    offset: [usize; 2],
    /// Per cell of the window, how much of the drape over the garments below it takes.
    hang: Grid<f32>,
}

impl PileGarment {
    /// Whether cell `(x, y)` of the pile grid holds this garment.
    fn covers(&self, x: usize, y: usize) -> bool {
        let (Some(wx), Some(wy)) = (x.checked_sub(self.offset[0]), y.checked_sub(self.offset[1]))
        else {
            return false;
        };
        self.cloth.garment.get(wx, wy).copied().unwrap_or(false)
    }

    /// The garment's own highest point above what it lies on (mm).
    pub fn own_height_mm(&self) -> f64 {
        f64::from(self.cloth.height.data().iter().fold(0.0f32, |m, &h| m.max(h)))
    }

    /// Footprint cells on the pile grid.
    pub fn footprint_cells(&self) -> usize {
        self.cloth.garment.count()
    }
}

/// A pile: `K` garments dropped in order on one table, seen by one camera.
pub struct Pile {
    /// The pile's number in its run: it keys every draw.
    pub index: usize,
    pub scene: Scene,
    pub camera: Intrinsics,
    pub width: usize,
    pub height: usize,
    sensors: Vec<Sensor>,
    seed: u64,
    pub garments: Vec<PileGarment>,
    /// The table grid every garment's window lies on.
    grid: CellGrid,
    /// `overlaps[i][j]`: the footprints of garments `i` and `j` share a cell.
    overlaps: Vec<Vec<bool>>,
}

/// What the sensors saw of a pile, with its ground truth.
pub struct PileFrame {
    /// Depth in units of [`super::sensor::DEPTH_UNIT_MM`] (0 = no reading), per sensor.
    pub depth: Vec<(Sensor, Grid<u16>)>,
    /// Noise-free depth (mm) along each pixel's ray.
    pub true_depth_mm: Grid<f32>,
    /// 0 background, 1 table, 2 garment: the dataset's convention.
    pub mask: Grid<u8>,
    /// 0 where no garment is seen, `i + 1` where garment `i` is the visible top surface.
    pub instances: Grid<u8>,
    /// Pixels on a crest of the visible garment: a wrinkle's ridge or a fold's crease (see
    /// [`Configuration::heights_on`]).
    pub crest: Mask,
    /// For each garment, the present garments dropped after it whose footprints overlap
    /// it, in drop order; empty for a removed garment.
    pub covered_by: Vec<Vec<usize>>,
    /// For each garment, how many pixels show it.
    pub visible_px: Vec<usize>,
}

impl Pile {
    /// Draws pile number `index`: its items (distinct, from the pool of `p`), the scene, and
    /// each garment's configuration.
    pub fn draw(p: &CheckedPileParams, index: usize) -> Pile {
        let q = p.get();
        let key = index as u64;
        let mut rng = stream(q.seed, 20, key, 0);
        let chosen = choose_items(q, &mut rng);
        let scene = Scene::draw(&mut rng);
        let camera = Intrinsics::default_for(q.width, q.height);
        let view = scene.view_mm(&camera, q.width, q.height);
        let side = view[0].min(view[1]);
        let centre =
            [uniform(&mut rng, -0.08, 0.08) * view[0], uniform(&mut rng, -0.08, 0.08) * view[1]];
        // Cells as large as a pixel's footprint at the table's centre, as for one garment.
        let cell_mm = scene.distance_mm / camera.fx;
        let drawn: Vec<(usize, usize, Item, Configuration)> = chosen
            .into_iter()
            .enumerate()
            .map(|(g, (class, item))| {
                let model = draw_item(q.seed, &q.categories[class], item);
                let mut rng = stream(q.seed, 21, key, g as u64);
                // Dropped garments land within a small disc, so they pile up.
                let (r, phi) = (0.16 * side * rng.next_f64().sqrt(), uniform(&mut rng, 0.0, TAU));
                let at = [centre[0] + r * phi.cos(), centre[1] + r * phi.sin()];
                // Folded as much as a dataset frame's garment (to fit 0.6 of the view).
                let cfg = Configuration::draw(&model, 0.6 * side, at, &mut rng);
                (class, item, model, cfg)
            })
            .collect();
        // Each garment's own grid, moved onto the lattice of cells at multiples of cell_mm.
        let windows: Vec<([i64; 2], CellGrid)> = drawn
            .iter()
            .map(|(_, _, model, cfg)| {
                let g = cfg.grid(model, cell_mm);
                let at = [
                    (g.origin[0] / cell_mm).floor() as i64,
                    (g.origin[1] / cell_mm).floor() as i64,
                ];
                let snapped = CellGrid {
                    origin: [at[0] as f64 * cell_mm, at[1] as f64 * cell_mm],
                    cell_mm,
                    width: g.width + 2,
                    height: g.height + 2,
                };
                (at, snapped)
            })
            .collect();
        let lo = [
            windows.iter().map(|w| w.0[0]).min().unwrap_or(0),
            windows.iter().map(|w| w.0[1]).min().unwrap_or(0),
        ];
        let hi = [
            windows.iter().map(|w| w.0[0] + w.1.width as i64).max().unwrap_or(2),
            windows.iter().map(|w| w.0[1] + w.1.height as i64).max().unwrap_or(2),
        ];
        let grid = CellGrid {
            origin: [lo[0] as f64 * cell_mm, lo[1] as f64 * cell_mm],
            cell_mm,
            width: (hi[0] - lo[0]) as usize,
            height: (hi[1] - lo[1]) as usize,
        };
        let garments: Vec<PileGarment> = drawn
            .into_par_iter()
            .zip(windows)
            .enumerate()
            .map(|(g, ((class, item, model, configuration), (at, window)))| {
                let category = q.categories[class].clone();
                let cloth = configuration.heights_on(&model, window, true);
                let hang = stack::hang(&cloth, model.material.bending_length_mm());
                PileGarment {
                    hang,
                    index: g,
                    item: item_id(&category, item),
                    category,
                    item_index: item,
                    model,
                    configuration,
                    cloth,
                    offset: [(at[0] - lo[0]) as usize, (at[1] - lo[1]) as usize],
                }
            })
            .collect();
        let overlaps = (0..garments.len())
            .map(|i| {
                (0..garments.len()).map(|j| i != j && overlap(&garments[i], &garments[j])).collect()
            })
            .collect();
        Pile {
            index,
            scene,
            camera,
            width: q.width,
            height: q.height,
            sensors: q.sensors.clone(),
            seed: q.seed,
            garments,
            grid,
            overlaps,
        }
    }

    /// Number of garments dropped (present or not).
    pub fn len(&self) -> usize {
        self.garments.len()
    }

    pub fn is_empty(&self) -> bool {
        self.garments.is_empty()
    }

    /// Whether the footprints of garments `i` and `j` share a table cell.
    pub fn overlaps(&self, i: usize, j: usize) -> bool {
        self.overlaps.get(i).and_then(|r| r.get(j)).copied().unwrap_or(false)
    }

    fn check_present(&self, present: &[bool]) -> Result<()> {
        if present.len() != self.garments.len() {
            return Err(Error::input(format!(
                "pile {} has {} garments, not {} (the length of `present`)",
                self.index,
                self.garments.len(),
                present.len()
            )));
        }
        Ok(())
    }

    /// The table surface with the garments still present (`present[i]` for garment `i`),
    /// stacked in drop order.
    pub fn surface(&self, present: &[bool]) -> Result<PileSurface> {
        self.check_present(present)?;
        Ok(stack::stack(&self.grid, &self.garments, present))
    }

    /// Renders the pile with the garments still present: garments above a removed one have
    /// dropped onto what lies below. Every sensor's noise is drawn from a stream keyed by
    /// the pile and the set present, so a rendering is the same for the same inputs.
    pub fn render(&self, present: &[bool]) -> Result<PileFrame> {
        let surface = self.surface(present)?;
        let (z, labels) = march(
            &self.scene,
            &self.camera,
            self.width,
            self.height,
            &surface,
            Hit::FirstCrossing { top_mm: surface.top_mm(), max_slope: surface.max_slope() },
            (MASK_BACKGROUND, 0u8, false),
            |a, b| {
                let (top, crest) = surface.top_at(a, b);
                (if top > 0 { MASK_GARMENT } else { MASK_TABLE }, top, crest)
            },
        );
        let mask = labels.map(|l| l.0);
        let instances = labels.map(|l| l.1);
        let crest = labels.map(|l| l.2);
        let present_key = present.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
            (h ^ u64::from(b) ^ 0x10).wrapping_mul(0x0100_0000_01b3)
        });
        let depth = self
            .sensors
            .iter()
            .map(|&s| {
                let mut noise = stream(self.seed, 30 + s as u64, self.index as u64, present_key);
                (s, measure(s, &z, &self.camera, &mut noise, Readout::default()))
            })
            .collect();
        let mut visible_px = vec![0usize; self.garments.len()];
        for &t in instances.data() {
            if t > 0 {
                visible_px[usize::from(t) - 1] += 1;
            }
        }
        let covered_by = (0..self.garments.len())
            .map(|i| {
                if !present[i] {
                    return Vec::new();
                }
                (i + 1..self.garments.len())
                    .filter(|&j| present[j] && self.overlaps[i][j])
                    .collect()
            })
            .collect();
        Ok(PileFrame { depth, true_depth_mm: z, mask, instances, crest, covered_by, visible_px })
    }
}

/// Draws `p.garments` distinct (category, item) pairs from the pool (a partial shuffle).
fn choose_items(p: &PileParams, rng: &mut Rng) -> Vec<(usize, usize)> {
    let mut pool: Vec<(usize, usize)> = (0..p.categories.len())
        .flat_map(|c| (0..p.items_per_class).map(move |i| (c, p.item_offset + i)))
        .collect();
    for k in 0..p.garments.min(pool.len()) {
        let j = k + rng.below(pool.len() - k);
        pool.swap(k, j);
    }
    pool.truncate(p.garments);
    pool
}

fn overlap(a: &PileGarment, b: &PileGarment) -> bool {
    let (ga, gb) = (&a.cloth.garment, &b.cloth.garment);
    let x0 = a.offset[0].max(b.offset[0]);
    let y0 = a.offset[1].max(b.offset[1]);
    let x1 = (a.offset[0] + ga.width()).min(b.offset[0] + gb.width());
    let y1 = (a.offset[1] + ga.height()).min(b.offset[1] + gb.height());
    (y0..y1).any(|y| (x0..x1).any(|x| a.covers(x, y) && b.covers(x, y)))
}

use std::f64::consts::TAU;
