//! The camera above the tilted table, and the two depth sensors of the paper's dataset.
//!
//! `stereo` stands for the robot head's 4 MP-class stereo pair: low noise that keeps the
//! fabric texture. `xtion` is a structured-light camera: disparity quantised in 1/8 pixel
//! steps (so depth steps grow with depth squared), about 1.5 mm noise at 0.8 m, a 9x9-window
//! smoothing, and holes where the projector is shadowed or the depth jumps.

use super::crumple::ClothHeights;
use super::random::{uniform, NormalStream, Rng};
use crate::io::{MASK_BACKGROUND, MASK_GARMENT, MASK_TABLE};
use kernels_ref::grid::Grid;
use kernels_ref::plane::Intrinsics;
use rayon::prelude::*;

/// Which depth sensor renders a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sensor {
    Stereo,
    Xtion,
}

impl Sensor {
    pub fn name(self) -> &'static str {
        match self {
            Sensor::Stereo => "stereo",
            Sensor::Xtion => "xtion",
        }
    }
}

/// Millimetres per unit of the depth PNGs the generator writes by default
/// (`SynthParams::depth_unit_mm`).
pub const DEPTH_UNIT_MM: f64 = 0.1;

/// The range of camera-to-table distances (mm) drawn for the default 58 degree lens.
pub const DEFAULT_DISTANCE_MM: [f64; 2] = [700.0, 900.0];
/// The strongest table tilt drawn (degrees).
pub const MAX_TILT_DEG: f64 = 20.0;

/// Table size (mm): larger than the view, so its edges show only at strong tilts.
const TABLE_MM: [f64; 2] = [1600.0, 1200.0];
/// How far below the table top the floor is (mm).
const FLOOR_DROP_MM: f64 = 700.0;
/// Structured-light baseline (mm) and disparity resolution (px) of an Xtion-class camera.
const XTION_BASELINE_MM: f64 = 75.0;
const XTION_SUBPIXEL: f64 = 8.0;

/// Camera and table of one configuration: the camera looks along +z from the origin; the
/// table's centre is `distance_mm` away, its normal tilted by `tilt` (rad) towards `azimuth`.
#[derive(Clone, Debug)]
pub struct Scene {
    pub distance_mm: f64,
    pub tilt: f64,
    pub azimuth: f64,
}

impl Scene {
    pub fn draw(rng: &mut Rng) -> Scene {
        Scene {
            distance_mm: uniform(rng, DEFAULT_DISTANCE_MM[0], DEFAULT_DISTANCE_MM[1]),
            tilt: uniform(rng, 5.0, MAX_TILT_DEG).to_radians(),
            azimuth: uniform(rng, 0.0, std::f64::consts::TAU),
        }
    }

    /// Width and height (mm) the camera sees on the table at its centre.
    pub fn view_mm(&self, cam: &Intrinsics, width: usize, height: usize) -> [f64; 2] {
        [width as f64 * self.distance_mm / cam.fx, height as f64 * self.distance_mm / cam.fy]
    }

    /// Unit normal pointing up from the table towards the camera, and two in-plane axes.
    fn frame(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let (st, ct) = self.tilt.sin_cos();
        let (sa, ca) = self.azimuth.sin_cos();
        let up = [st * ca, st * sa, -ct];
        // e1: the camera's x axis projected into the plane; e2 = up x e1.
        let d = up[0];
        let e1 = normalise([1.0 - d * up[0], -d * up[1], -d * up[2]]);
        let e2 = cross(up, e1);
        (up, e1, e2)
    }
}

/// A height field over table coordinates (mm) that [`march`] can render: one garment's
/// [`ClothHeights`], or a pile of them.
pub trait Surface: Sync {
    /// Height above the table at table point `(a, b)`.
    fn height_at(&self, a: f64, b: f64) -> f64;
    /// Whether cloth lies at table point `(a, b)`.
    fn garment_at(&self, a: f64, b: f64) -> bool;
    /// `(slope, reach)`: the surface's slope (height per mm across the table) is at most
    /// `slope` within `reach` mm of `(a, b)`, where the surface knows such a bound; lets
    /// [`Hit::FirstCrossing`] take long steps where the surface is gentle.
    fn slope_near(&self, _a: f64, _b: f64) -> Option<(f64, f64)> {
        None
    }
    /// A fine relief (mm) added along the normal where the ray meets the surface, too small
    /// to move the hit point: a table's grain, looked up once per pixel instead of once per
    /// marching step.
    fn detail_at(&self, _a: f64, _b: f64) -> Option<f64> {
        None
    }
}

impl Surface for ClothHeights {
    fn height_at(&self, a: f64, b: f64) -> f64 {
        ClothHeights::height_at(self, a, b)
    }

    fn garment_at(&self, a: f64, b: f64) -> bool {
        ClothHeights::garment_at(self, a, b)
    }
}

/// Noise-free depth (mm) and labels of a configuration seen by `cam`, by marching each pixel's
/// ray onto the height field (a fixed-point iteration: cloth is far flatter than the rays
/// are steep).
pub fn render<S: Surface>(
    scene: &Scene,
    cam: &Intrinsics,
    width: usize,
    height: usize,
    cloth: &S,
) -> (Grid<f32>, Grid<u8>) {
    march(scene, cam, width, height, cloth, Hit::FixedPoint(3), MASK_BACKGROUND, |a, b| {
        if cloth.garment_at(a, b) {
            MASK_GARMENT
        } else {
            MASK_TABLE
        }
    })
}

/// How [`march`] finds where a ray meets the surface.
#[derive(Clone, Copy, Debug)]
pub enum Hit {
    /// A few fixed-point steps from the table: exact enough for one garment, whose slopes
    /// are gentle next to the rays', and what the dataset is rendered with.
    FixedPoint(usize),
    /// The first crossing of the ray with the surface, coming down from `top_mm` above the
    /// table (at least the surface's highest point) in steps that cannot pass it: the gap
    /// between ray and surface closes no faster than the surface's slope lets it
    /// ([`Surface::slope_near`], else `max_slope`, height per mm across the table). For
    /// piles, whose steep stacks and garment edges can throw a fixed-point step off the
    /// surface.
    FirstCrossing { top_mm: f64, max_slope: f64 },
}

/// [`render`] with any way to [`Hit`] the surface and any per-pixel label: `off_table`
/// where the ray misses the table, else `label` of the table point `(a, b)` under the
/// surface point the ray hits.
#[allow(clippy::too_many_arguments)]
pub fn march<S: Surface, L: Copy + Send + Sync>(
    scene: &Scene,
    cam: &Intrinsics,
    width: usize,
    height: usize,
    cloth: &S,
    hit: Hit,
    off_table: L,
    label: impl Fn(f64, f64) -> L + Sync,
) -> (Grid<f32>, Grid<L>) {
    let (up, e1, e2) = scene.frame();
    let centre = [0.0, 0.0, scene.distance_mm];
    let up_c = dot(up, centre);
    let mut depth = Grid::new(width, height, 0.0f32);
    let mut labels = Grid::new(width, height, off_table);
    depth
        .data_mut()
        .par_chunks_mut(width)
        .zip(labels.data_mut().par_chunks_mut(width))
        .enumerate()
        .for_each(|(v, (d_row, l_row))| {
            for u in 0..width {
                let ray = [(u as f64 - cam.cx) / cam.fx, (v as f64 - cam.cy) / cam.fy, 1.0];
                let up_r = dot(up, ray);
                let table_xy = |t: f64| {
                    let p = [t * ray[0] - centre[0], t * ray[1] - centre[1], t - centre[2]];
                    (dot(e1, p), dot(e2, p))
                };
                let mut t = up_c / up_r;
                let (a, b) = table_xy(t);
                if a.abs() > TABLE_MM[0] / 2.0 || b.abs() > TABLE_MM[1] / 2.0 {
                    d_row[u] = ((up_c - FLOOR_DROP_MM) / up_r) as f32;
                    continue;
                }
                match hit {
                    Hit::FixedPoint(iterations) => {
                        for _ in 0..iterations {
                            let (a, b) = table_xy(t);
                            t = (cloth.height_at(a, b) + up_c) / up_r;
                        }
                    }
                    Hit::FirstCrossing { top_mm, max_slope } => {
                        // Per unit of t the ray drops by |up_r| and moves `across` mm over
                        // the table, where the surface rises by at most its slope times that.
                        let across = (dot(ray, ray) - up_r * up_r).max(0.0).sqrt();
                        let step = |t: f64| {
                            let (a, b) = table_xy(t);
                            // The ray is t * up_r - up_c above the table.
                            let gap = t * up_r - up_c - cloth.height_at(a, b);
                            let (slope, reach) =
                                cloth.slope_near(a, b).unwrap_or((max_slope, f64::INFINITY));
                            let safe = gap / (up_r.abs() + slope * across);
                            (gap, if across > 0.0 { safe.min(reach / across) } else { safe })
                        };
                        t = first_crossing(step, (top_mm + up_c) / up_r, t);
                    }
                }
                let (a, b) = table_xy(t);
                if let Some(detail) = cloth.detail_at(a, b) {
                    // Raising the surface by `detail` along its normal brings it nearer.
                    t += detail / up_r;
                }
                d_row[u] = t as f32;
                l_row[u] = label(a, b);
            }
        });
    (depth, labels)
}

/// The first `t` in `from..=to` where the gap between ray and surface drops to about 0;
/// `step(t)` is the gap at `t` and a step the gap cannot close in; `to` (the table) if the
/// steps get there first.
fn first_crossing(step: impl Fn(f64) -> (f64, f64), from: f64, to: f64) -> f64 {
    // Well under the depth PNGs' 0.1 mm unit.
    const CLOSE_MM: f64 = 0.01;
    let mut t = from;
    for _ in 0..1000 {
        let (gap, dt) = step(t);
        if gap <= CLOSE_MM {
            return t;
        }
        t += dt;
        if t >= to {
            return to;
        }
    }
    t
}

/// The deepest reading (mm) of a table whose centre is at most `max_distance_mm` away, or
/// of the floor right below its edges: a depth unit must hold it in 16 bits. Floor seen
/// farther out (only at strong tilts) saturates at the largest value.
pub fn deepest_reading_mm(max_distance_mm: f64) -> f64 {
    let half_diagonal = TABLE_MM[0].hypot(TABLE_MM[1]) / 2.0;
    max_distance_mm + half_diagonal * MAX_TILT_DEG.to_radians().sin() + FLOOR_DROP_MM
}

/// How a sensor's readings are scaled and stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Readout {
    /// Multiplies the sensor model's depth noise (1 = the model's own).
    pub noise_scale: f64,
    /// Millimetres per unit of the stored 16-bit depth.
    pub depth_unit_mm: f64,
}

impl Default for Readout {
    fn default() -> Self {
        Readout { noise_scale: 1.0, depth_unit_mm: DEPTH_UNIT_MM }
    }
}

/// What `sensor` records of the true depth `z` (mm): depth in units of
/// `readout.depth_unit_mm`, 0 = no reading.
pub fn measure(
    sensor: Sensor,
    z: &Grid<f32>,
    cam: &Intrinsics,
    rng: &mut Rng,
    readout: Readout,
) -> Grid<u16> {
    let unit = readout.depth_unit_mm;
    let to_units = |mm: f64| (mm / unit).round().clamp(0.0, 65535.0) as u16;
    match sensor {
        Sensor::Stereo => {
            let mut noise = NormalStream::new(rng);
            let sd = 0.15 * readout.noise_scale;
            let data = z
                .data()
                .iter()
                .map(|&d| {
                    let d = f64::from(d);
                    to_units(d + sd * (d / 800.0).powi(2) * noise.draw())
                })
                .collect();
            Grid::from_vec(z.width(), z.height(), data)
        }
        Sensor::Xtion => xtion(z, cam, rng, 1.5 * readout.noise_scale, to_units),
    }
}

fn xtion(
    z: &Grid<f32>,
    cam: &Intrinsics,
    rng: &mut Rng,
    sd: f64,
    to_units: impl Fn(f64) -> u16,
) -> Grid<u16> {
    let (w, h) = (z.width(), z.height());
    // The block matcher's correlation window smooths depth over about 9x9 pixels.
    let smooth = box_blur(&box_blur(z, 2), 2);
    let fb = cam.fx * XTION_BASELINE_MM;
    let mut out = Grid::new(w, h, 0u16);
    let mut noise = NormalStream::new(rng);
    for y in 0..h {
        for x in 0..w {
            let d = f64::from(smooth[(x, y)]);
            let noisy = d + sd * (d / 800.0).powi(2) * noise.draw();
            let disparity = (fb / noisy * XTION_SUBPIXEL).round() / XTION_SUBPIXEL;
            let hole = shadowed(z, x, y) || noise.rng().next_f64() < 0.002;
            if !hole && disparity > 0.0 && (400.0..=4000.0).contains(&noisy) {
                out[(x, y)] = to_units(fb / disparity);
            }
        }
    }
    out
}

/// The projector sits to the camera's right: a pixel whose right-hand neighbours are much
/// nearer lies in their shadow, and a pixel next to a depth jump gets no stable match.
fn shadowed(z: &Grid<f32>, x: usize, y: usize) -> bool {
    let here = z[(x, y)];
    let w = z.width();
    (1..=4).any(|k| x + k < w && here - z[(x + k, y)] > 12.0)
        || (x > 0 && (z[(x - 1, y)] - here).abs() > 10.0)
}

fn box_blur(g: &Grid<f32>, r: usize) -> Grid<f32> {
    let (w, h) = (g.width(), g.height());
    let pass = |src: &Grid<f32>, horizontal: bool| {
        Grid::par_from_fn(w, h, |x, y| {
            let (c, n) = if horizontal { (x, w) } else { (y, h) };
            let (lo, hi) = (c.saturating_sub(r), (c + r).min(n - 1));
            let sum: f32 =
                (lo..=hi).map(|i| if horizontal { src[(i, y)] } else { src[(x, i)] }).sum();
            sum / (hi - lo + 1) as f32
        })
    };
    pass(&pass(g, true), false)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalise(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}
