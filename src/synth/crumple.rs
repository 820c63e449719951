//! One configuration of an item: placed on the table, folded over itself a few times, then
//! wrinkled and heaped, as a height field over table-plane coordinates.
//!
//! Folds are reflections across lines, so a table point has up to 2^folds cloth points above
//! it (the layers); wrinkles are ridges whose half-width and height follow from the cloth's
//! bending length and thickness; heaps are broad bumps. All of it fades out towards the
//! garment's edge, where cloth lies flat on the table.

use super::garment::{Fabric, Item};
use super::random::{normal, uniform, value_noise, Rng};
use kernels_ref::distance_transform::nearest_feature;
use kernels_ref::grid::{Grid, Mask};
use rayon::prelude::*;
use std::f64::consts::{PI, TAU};

mod crest;
mod randomise;
#[cfg(test)]
mod tests;

pub use randomise::Profile;

/// The most folds a configuration gets (each doubles the preimages to test per point). Four
/// folds make up to 16 layers, as tall as a towel folded for a shelf: more stack into towers
/// nobody drops on a table, so a garment still too big stays partly spread instead.
const MAX_FOLDS: usize = 4;

/// Folding across a line: points with `(y - point) . normal > 0` land mirrored on the other
/// side, on top of the cloth already there.
#[derive(Clone, Debug)]
struct Fold {
    point: [f64; 2],
    normal: [f64; 2],
}

impl Fold {
    fn side(&self, y: [f64; 2]) -> f64 {
        (y[0] - self.point[0]) * self.normal[0] + (y[1] - self.point[1]) * self.normal[1]
    }

    fn reflect(&self, y: [f64; 2]) -> [f64; 2] {
        let s = 2.0 * self.side(y);
        [y[0] - s * self.normal[0], y[1] - s * self.normal[1]]
    }
}

/// A wrinkle: a slightly bent ridge (or, with a negative height, a crease) of Gaussian
/// cross-section, tapering to nothing at its ends.
#[derive(Clone, Debug)]
struct Wrinkle {
    centre: [f64; 2],
    direction: [f64; 2],
    half_length: f64,
    half_width: f64,
    height: f64,
    bend: f64,
    profile: Profile,
}

/// A heap: a broad Gaussian bump of cloth piled up.
#[derive(Clone, Debug)]
struct Heap {
    centre: [f64; 2],
    sigma: f64,
    height: f64,
}

/// Where the cells of a height field lie on the table: cell `(x, y)`'s centre is at
/// `origin + cell_mm * (x, y)` (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellGrid {
    pub origin: [f64; 2],
    pub cell_mm: f64,
    pub width: usize,
    pub height: usize,
}

/// The height field of one configuration over table coordinates (mm), on a square grid.
pub struct ClothHeights {
    /// Table coordinates of cell (0, 0)'s centre, and the cell size (mm).
    pub origin: [f64; 2],
    pub cell_mm: f64,
    /// Height above the table (mm) and whether cloth lies there.
    pub height: Grid<f32>,
    pub garment: Mask,
    /// Cells on a crest of the top layer, when asked for ([`Configuration::heights_on`]).
    pub crest: Option<Mask>,
}

impl ClothHeights {
    /// Bilinear height at table point `(a, b)`; 0 off the grid.
    pub fn height_at(&self, a: f64, b: f64) -> f64 {
        bilinear(&self.height, self.origin, self.cell_mm, a, b)
    }

    /// Whether the cell nearest to `(a, b)` holds cloth.
    pub fn garment_at(&self, a: f64, b: f64) -> bool {
        let x = ((a - self.origin[0]) / self.cell_mm).round();
        let y = ((b - self.origin[1]) / self.cell_mm).round();
        x >= 0.0 && y >= 0.0 && self.garment.get(x as usize, y as usize).copied().unwrap_or(false)
    }
}

/// Bilinear value of `height` (cell (0, 0) at `origin`, cells of `cell_mm`) at table point
/// `(a, b)`; 0 off the grid.
pub fn bilinear(height: &Grid<f32>, origin: [f64; 2], cell_mm: f64, a: f64, b: f64) -> f64 {
    let x = (a - origin[0]) / cell_mm;
    let y = (b - origin[1]) / cell_mm;
    let (w, h) = (height.width(), height.height());
    if !(x >= 0.0 && y >= 0.0 && x < (w - 1) as f64 && y < (h - 1) as f64) {
        return 0.0;
    }
    let (x0, y0) = (x as usize, y as usize);
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let g = |dx, dy| height[(x0 + dx, y0 + dy)];
    let top = g(0, 0) + (g(1, 0) - g(0, 0)) * fx;
    let bottom = g(0, 1) + (g(1, 1) - g(0, 1)) * fx;
    f64::from(top + (bottom - top) * fy)
}

/// How one configuration lies: where the item is put, how it is folded, wrinkled and heaped.
#[derive(Clone, Debug)]
pub struct Configuration {
    /// Rotation of the flat garment, and the shift that puts the folded footprint's centre
    /// where the configuration wants it.
    rotation: (f64, f64),
    shift: [f64; 2],
    centre_uv: [f64; 2],
    folds: Vec<Fold>,
    /// Fold edges as steps (no roll-off): only drawn by `randomise`.
    hard_edges: bool,
    wrinkles: Vec<Wrinkle>,
    heaps: Vec<Heap>,
    /// Footprint bounds on the table `[amin, bmin, amax, bmax]`.
    bounds: [f64; 4],
}

impl Configuration {
    /// Crumples `item` anew: 1-3 random folds, more while the footprint is wider than
    /// `max_extent_mm`, then wrinkles and heaps over the folded footprint.
    pub fn draw(item: &Item, max_extent_mm: f64, offset_mm: [f64; 2], rng: &mut Rng) -> Self {
        let b = item.silhouette.bounds();
        let centre_uv = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
        let mut cfg = Configuration {
            rotation: uniform(rng, 0.0, TAU).sin_cos(),
            shift: [0.0, 0.0],
            centre_uv,
            folds: Vec::new(),
            hard_edges: false,
            wrinkles: Vec::new(),
            heaps: Vec::new(),
            bounds: [0.0; 4],
        };
        let mut points = cfg.footprint_samples(item);
        let wanted = 1 + rng.below(3);
        while cfg.folds.len() < MAX_FOLDS {
            let extent = extent_of(&points);
            let too_big = extent[0].max(extent[1]) > max_extent_mm;
            if cfg.folds.len() >= wanted && !too_big {
                break;
            }
            // Folding across the longer side shrinks the footprint fastest; people do that.
            let along = if extent[0] >= extent[1] { 0.0 } else { PI / 2.0 };
            let phi = if too_big { along + normal(rng, 0.0, 0.25) } else { uniform(rng, 0.0, TAU) };
            let fold = fold_through(&points, phi, uniform(rng, -0.3, 0.3));
            for p in points.iter_mut() {
                if fold.side(*p) > 0.0 {
                    *p = fold.reflect(*p);
                }
            }
            cfg.folds.push(fold);
        }
        // Folding keeps the larger side wherever it lay; move the result to where it belongs.
        let b = bounds_of(&points);
        cfg.shift = [offset_mm[0] - (b[0] + b[2]) / 2.0, offset_mm[1] - (b[1] + b[3]) / 2.0];
        for p in points.iter_mut() {
            *p = [p[0] + cfg.shift[0], p[1] + cfg.shift[1]];
        }
        cfg.bounds = bounds_of(&points);
        cfg.add_relief(item, &points, rng);
        cfg
    }

    /// Flat-garment points on a 15 mm lattice, placed on the table.
    fn footprint_samples(&self, item: &Item) -> Vec<[f64; 2]> {
        let b = item.silhouette.bounds();
        let step = 15.0;
        let mut out = Vec::new();
        let mut v = b[1];
        while v <= b[3] {
            let mut u = b[0];
            while u <= b[2] {
                if item.silhouette.layers_at([u, v]) > 0 {
                    out.push(self.place([u, v]));
                }
                u += step;
            }
            v += step;
        }
        out
    }

    fn place(&self, uv: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.rotation;
        let (du, dv) = (uv[0] - self.centre_uv[0], uv[1] - self.centre_uv[1]);
        [c * du - s * dv, s * du + c * dv]
    }

    fn unplace(&self, y: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.rotation;
        let (dx, dy) = (y[0], y[1]);
        [c * dx + s * dy + self.centre_uv[0], -s * dx + c * dy + self.centre_uv[1]]
    }

    fn add_relief(&mut self, item: &Item, points: &[[f64; 2]], rng: &mut Rng) {
        let m = &item.material;
        let s = m.wrinkle_half_width_mm();
        // Crumpling intensity of this configuration: how densely and how high it wrinkles.
        let crumple = uniform(rng, 0.6, 1.4);
        // Wrinkles lie on the cloth people see, so they are spread over the folded footprint,
        // once per table cell: drawn per flat-garment point they would pile up where folds
        // stack layers, and their heights add to towers half a metre tall.
        let points = &footprint_cells(points, 15.0);
        let area = points.len() as f64 * 15.0 * 15.0;
        let spacing = 8.0 * s;
        let count = ((crumple * area / (spacing * spacing)) as usize).clamp(6, 120);
        for _ in 0..count {
            let centre = points[rng.below(points.len())];
            let phi = uniform(rng, 0.0, PI);
            let sign = if rng.next_f64() < 0.25 { -0.6 } else { 1.0 };
            let half_width = s * uniform(rng, 0.7, 1.3);
            self.wrinkles.push(Wrinkle {
                centre: [centre[0] + uniform(rng, -7.5, 7.5), centre[1] + uniform(rng, -7.5, 7.5)],
                direction: [phi.cos(), phi.sin()],
                half_length: half_width * uniform(rng, 5.0, 12.0),
                half_width,
                // Cloth wrinkles are about as tall as half wide; taller ones fall over.
                height: sign * half_width * crumple * uniform(rng, 0.5, 1.1),
                bend: uniform(rng, -1.0, 1.0) / (half_width * 12.0),
                profile: Profile::Gaussian,
            });
        }
        for _ in 0..2 + rng.below(4) {
            let centre = points[rng.below(points.len())];
            self.heaps.push(Heap {
                centre,
                sigma: uniform(rng, 40.0, 120.0),
                height: crumple * uniform(rng, 5.0, 30.0),
            });
        }
    }

    /// The cloth layers above table point `y`, bottom to top, as flat-garment points: the
    /// layers folded over last lie on top, in reversed order.
    fn layers_above(&self, y: [f64; 2], out: &mut Vec<[f64; 2]>) {
        fn walk(folds: &[Fold], y: [f64; 2], out: &mut Vec<[f64; 2]>) {
            let Some((last, rest)) = folds.split_last() else {
                out.push(y);
                return;
            };
            if last.side(y) > 0.0 {
                return; // folded away: nothing lies here any more
            }
            walk(rest, y, out);
            // The flap turned over by this fold lies on top, upside down.
            let start = out.len();
            walk(rest, last.reflect(y), out);
            out[start..].reverse();
        }
        out.clear();
        walk(&self.folds, [y[0] - self.shift[0], y[1] - self.shift[1]], out);
    }

    /// The grid [`Configuration::heights`] uses: cells of `cell_mm` over the footprint and a
    /// margin of four wrinkles around it.
    pub fn grid(&self, item: &Item, cell_mm: f64) -> CellGrid {
        let s = item.material.wrinkle_half_width_mm();
        let margin = 4.0 * s + 20.0;
        let b = self.bounds;
        CellGrid {
            origin: [b[0] - margin, b[1] - margin],
            cell_mm,
            width: (((b[2] - b[0] + 2.0 * margin) / cell_mm) as usize).max(2),
            height: (((b[3] - b[1] + 2.0 * margin) / cell_mm) as usize).max(2),
        }
    }

    /// The height field on cells of `cell_mm`: stacked layers of cloth (rounded at fold
    /// edges), heaps and wrinkles fading out at the garment's edge, and the fabric texture
    /// of the top layer.
    pub fn heights(&self, item: &Item, cell_mm: f64) -> ClothHeights {
        self.heights_on(item, self.grid(item, cell_mm), false)
    }

    /// [`Configuration::heights`] on the cells of `grid` (which should hold the footprint
    /// and [`Configuration::grid`]'s margin), and with `crest`, the cells on a crest of the
    /// cloth on top:
    /// - a wrinkle's ridge: within half its half-width of a ridge line (positive wrinkles
    ///   only), over the middle of its length where its taper keeps at least half its height,
    ///   away from the garment's edge where relief fades out, and not cancelled by creases
    ///   crossing it;
    /// - a fold's crease: the top layer's cloth lies within half a wrinkle half-width of a
    ///   line it was folded across, i.e. the cloth there is bent over onto itself (a fold
    ///   edge where the layer count changes).
    ///
    /// Heaps are broad bumps, not crests: their tops are not marked.
    pub fn heights_on(&self, item: &Item, grid: CellGrid, crest: bool) -> ClothHeights {
        let m = &item.material;
        let s = m.wrinkle_half_width_mm();
        let CellGrid { origin, cell_mm, width: w, height: h } = grid;
        let at =
            |x: usize, y: usize| [origin[0] + x as f64 * cell_mm, origin[1] + y as f64 * cell_mm];

        // Layers and the top layer's flat-garment point, per cell.
        let mut layers = Grid::new(w, h, 0u32);
        let mut top = Grid::new(w, h, [0.0f64; 2]);
        layers
            .data_mut()
            .par_chunks_mut(w)
            .zip(top.data_mut().par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (l_row, t_row))| {
                let mut stack = Vec::with_capacity(1 << self.folds.len());
                for x in 0..w {
                    self.layers_above(at(x, y), &mut stack);
                    for &p in &stack {
                        let uv = self.unplace(p);
                        let n = item.silhouette.layers_at(uv);
                        if n > 0 {
                            l_row[x] += n;
                            t_row[x] = uv;
                        }
                    }
                }
            });
        let garment = layers.map(|&n| n > 0);

        // Cloth stacks with a little air between layers; the blur rounds fold edges over a
        // few thicknesses, as bent cloth does.
        let stack = layers.map(|&n| (n as f64 * m.thickness_mm * 1.3) as f32);
        // Hard edges: blurred over half a thickness only, steps at every fold line.
        let edge_sigma = if self.hard_edges { 0.5 * m.thickness_mm } else { 0.5 * s };
        let stacked = gaussian_blur(&stack, edge_sigma / cell_mm);

        // Relief fades in over about one wrinkle from the edge.
        let edge = nearest_feature(&garment.map(|&g| !g));
        let fade_mm = 2.0 * s + 10.0;
        let texture_rotation = m.texture_angle.sin_cos();
        let wrinkles = self.wrinkle_heights(origin, cell_mm, w, h);
        let height = Grid::par_from_fn(w, h, |x, y| {
            if !garment[(x, y)] {
                return 0.0; // cloth ends in a step of its own thickness, never spreads out
            }
            let p = at(x, y);
            let d = (edge.dist2[(x, y)] as f64).sqrt() * cell_mm;
            let fade = smoothstep(d / fade_mm);
            let relief = self.heap_height(p) + f64::from(wrinkles[(x, y)]);
            let texture = fabric_texture(item, texture_rotation, top[(x, y)]);
            // Cloth never sinks into the table, however deep a crease.
            // Thick cloth rolls down to the table over about half a wrinkle, not in a step.
            let roll = if self.hard_edges { 1.0 } else { smoothstep(d / (0.5 * s)) };
            let z = roll * f64::from(stacked[(x, y)]) + fade * relief + texture;
            z.max(0.5 * m.thickness_mm) as f32
        });
        let crest = crest.then(|| {
            let fade = |x: usize, y: usize| {
                smoothstep((edge.dist2[(x, y)] as f64).sqrt() * cell_mm / fade_mm)
            };
            let ridges = self.wrinkle_crests(item, grid, &wrinkles, fade);
            let creases = self.crease_cells(item, grid, 0.5 * s, &height);
            Grid::from_fn(w, h, |x, y| garment[(x, y)] && (ridges[(x, y)] || creases[(x, y)]))
        });
        ClothHeights { origin, cell_mm, height, garment, crest }
    }

    fn heap_height(&self, p: [f64; 2]) -> f64 {
        self.heaps
            .iter()
            .map(|q| {
                let d2 = (p[0] - q.centre[0]).powi(2) + (p[1] - q.centre[1]).powi(2);
                q.height * (-d2 / (2.0 * q.sigma * q.sigma)).exp()
            })
            .sum()
    }

    /// Sum of all wrinkles on the grid; each one only touches the cells near it.
    fn wrinkle_heights(&self, origin: [f64; 2], cell_mm: f64, w: usize, h: usize) -> Grid<f32> {
        // Per wrinkle, the rows and columns its ridge (plus 4 widths) can reach.
        let reach: Vec<[usize; 4]> = self
            .wrinkles
            .iter()
            .map(|k| {
                let r = k.half_length
                    + k.profile.reach() * k.half_width
                    + k.bend.abs() * k.half_length.powi(2);
                let cell =
                    |v: f64, o: f64, n: usize| ((v - o) / cell_mm).clamp(0.0, n as f64) as usize;
                [
                    cell(k.centre[0] - r, origin[0], w),
                    cell(k.centre[0] + r, origin[0], w),
                    cell(k.centre[1] - r, origin[1], h),
                    cell(k.centre[1] + r, origin[1], h),
                ]
            })
            .collect();
        let mut out = Grid::new(w, h, 0.0f32);
        out.data_mut().par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let b = origin[1] + y as f64 * cell_mm;
            for (k, r) in self.wrinkles.iter().zip(&reach) {
                if y < r[2] || y > r[3] {
                    continue;
                }
                for (x, v) in row.iter_mut().enumerate().take(r[1] + 1).skip(r[0]) {
                    let a = origin[0] + x as f64 * cell_mm;
                    *v += k.height_at([a, b]) as f32;
                }
            }
        });
        out
    }
}

impl Wrinkle {
    fn height_at(&self, p: [f64; 2]) -> f64 {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let along = dx * self.direction[0] + dy * self.direction[1];
        if along.abs() >= self.half_length {
            return 0.0;
        }
        let across = -dx * self.direction[1] + dy * self.direction[0] - self.bend * along * along;
        if across.abs() > self.profile.reach() * self.half_width {
            return 0.0;
        }
        let taper = 0.5 + 0.5 * (PI * along / self.half_length).cos();
        self.height * taper * self.profile.shape(across, self.half_width)
    }
}

/// One point per `cell_mm` table cell that `points` reach (the first that falls in it).
fn footprint_cells(points: &[[f64; 2]], cell_mm: f64) -> Vec<[f64; 2]> {
    let mut seen = std::collections::HashSet::new();
    let cell = |v: f64| (v / cell_mm).floor() as i64;
    points.iter().copied().filter(|p| seen.insert((cell(p[0]), cell(p[1])))).collect()
}

/// The fold line through the points' centroid (moved by `offset` of the half-extent along
/// its normal) at angle `phi`, oriented so that the smaller part moves.
fn fold_through(points: &[[f64; 2]], phi: f64, offset: f64) -> Fold {
    let n = points.len() as f64;
    let c = points.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let normal = [phi.cos(), phi.sin()];
    let proj = |p: &[f64; 2]| (p[0] - c[0]) * normal[0] + (p[1] - c[1]) * normal[1];
    let (lo, hi) = points.iter().map(proj).fold((0.0f64, 0.0f64), |(l, h), s| (l.min(s), h.max(s)));
    let shift = offset * (hi - lo) / 2.0;
    let point = [c[0] + shift * normal[0], c[1] + shift * normal[1]];
    let fold = Fold { point, normal };
    let moving = points.iter().filter(|p| fold.side(**p) > 0.0).count();
    if 2 * moving > points.len() {
        Fold { point, normal: [-normal[0], -normal[1]] }
    } else {
        fold
    }
}

fn bounds_of(points: &[[f64; 2]]) -> [f64; 4] {
    points.iter().fold([f64::MAX, f64::MAX, f64::MIN, f64::MIN], |b, p| {
        [b[0].min(p[0]), b[1].min(p[1]), b[2].max(p[0]), b[3].max(p[1])]
    })
}

fn extent_of(points: &[[f64; 2]]) -> [f64; 2] {
    let b = bounds_of(points);
    [b[2] - b[0], b[3] - b[1]]
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Height (mm) of the fabric's own texture at flat-garment point `uv`.
fn fabric_texture(item: &Item, (s, c): (f64, f64), uv: [f64; 2]) -> f64 {
    let (m, seed) = (&item.material, item.texture_seed);
    let p = m.texture_period_mm;
    let (a, b) = ((c * uv[0] + s * uv[1]) / p, (-s * uv[0] + c * uv[1]) / p);
    let amp = m.texture_amplitude_mm;
    let noise = value_noise(seed, a, b);
    if let Some(t) = &m.texture {
        return t.height(amp, a, b, noise);
    }
    match m.fabric {
        Fabric::Cotton | Fabric::Jaconet => amp * noise,
        // Ribs across the knit, stitches along each rib.
        Fabric::Wool => {
            amp * ((TAU * a).cos() * (0.75 + 0.25 * (TAU * b / 0.7).cos()) + 0.2 * noise)
        }
        // Twill: diagonal wales.
        Fabric::Denim => amp * ((TAU * (a + b)).sin() + 0.2 * noise),
        // Loops: a bumpy pile.
        Fabric::Terry => {
            amp * (2.0 * noise.abs() - 0.7 + 0.3 * value_noise(seed ^ 1, 2.0 * a, 2.0 * b))
        }
    }
}

/// Separable Gaussian blur with standard deviation `sigma` cells (clamped edges).
pub fn gaussian_blur(g: &Grid<f32>, sigma: f64) -> Grid<f32> {
    if sigma < 0.3 {
        return g.clone();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> =
        (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32).collect();
    let total: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
    let (w, h) = (g.width() as isize, g.height() as isize);
    let pass = |src: &Grid<f32>, dx: isize, dy: isize| {
        Grid::par_from_fn(w as usize, h as usize, |x, y| {
            let mut sum = 0.0;
            for (k, &kv) in kernel.iter().enumerate() {
                let o = k as isize - r;
                let xx = (x as isize + o * dx).clamp(0, w - 1) as usize;
                let yy = (y as isize + o * dy).clamp(0, h - 1) as usize;
                sum += kv * src[(xx, yy)];
            }
            sum
        })
    };
    pass(&pass(g, 1, 0), 0, 1)
}
