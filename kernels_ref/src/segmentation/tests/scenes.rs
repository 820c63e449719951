//! Hand-built piles with known answers: height grids at 1.3 mm/px (the VGA pixel at 0.8 m).

use super::super::*;
use crate::rng::SplitMix64;

pub const PIXEL_MM: f64 = 1.3;

/// A garment as seen from above: a rounded rectangle (superellipse, exponent 4) of cloth
/// `thickness` mm whose edge rounds off over `rim_px`, with sine wrinkles of `amp` mm
/// (crest-to-trough `2 amp`) and `wavelength_mm` running across `angle`, fading in over
/// `taper_px` from the edge.
#[derive(Clone, Copy, Debug)]
pub struct Garment {
    cx: f64,
    cy: f64,
    rx: f64,
    ry: f64,
    thickness: f64,
    rim_px: f64,
    amp: f64,
    wavelength_mm: f64,
    angle: f64,
    phase: f64,
    taper_px: f64,
}

impl Garment {
    pub fn flat(cx: f64, cy: f64, rx: f64, ry: f64, thickness: f64) -> Self {
        Garment {
            cx,
            cy,
            rx,
            ry,
            thickness,
            rim_px: 2.0,
            amp: 0.0,
            wavelength_mm: 100.0,
            angle: 0.0,
            phase: 0.0,
            taper_px: 12.0,
        }
    }

    pub fn wrinkled(self, amp: f64, wavelength_mm: f64, angle: f64, phase: f64) -> Self {
        Garment { amp, wavelength_mm, angle, phase, ..self }
    }

    /// Distance (px, approximate) inside the edge, `None` outside.
    fn inside(&self, x: usize, y: usize) -> Option<f64> {
        let (u, v) = ((x as f64 - self.cx) / self.rx, (y as f64 - self.cy) / self.ry);
        let r = (u.powi(4) + v.powi(4)).powf(0.25);
        (r <= 1.0).then(|| (1.0 - r) * self.rx.min(self.ry))
    }

    /// Its own height (mm) at `(x, y)`, `None` outside.
    pub fn height(&self, x: usize, y: usize) -> Option<f64> {
        let d = self.inside(x, y)?;
        let s = (d / self.rim_px).min(1.0);
        let body = self.thickness * (1.0 - (1.0 - s) * (1.0 - s)).sqrt();
        let along = (x as f64 * self.angle.cos() + y as f64 * self.angle.sin()) * PIXEL_MM;
        let wave = 1.0 + (std::f64::consts::TAU * along / self.wavelength_mm + self.phase).sin();
        Some(body + self.amp * wave * (d / self.taper_px).min(1.0))
    }
}

/// Cloth bridging what it is dropped on: the dilation of `z` by the paraboloid
/// `-d^2 / (2 radius_mm)` (the lowest surface above `z` bending no tighter than the radius;
/// separable: max along rows, then along columns), blurred by `blur_px` so that it meets the
/// table without a crease, and never below `z`.
fn drape(z: &Grid<f64>, radius_mm: f64, blur_px: f64) -> Grid<f64> {
    let (w, h) = (z.width(), z.height());
    let zmax = z.data().iter().copied().fold(0.0, f64::max);
    let reach = ((2.0 * radius_mm * zmax).sqrt() / PIXEL_MM).ceil() as isize;
    let drop = |d: isize| (d as f64 * PIXEL_MM).powi(2) / (2.0 * radius_mm);
    let r = (3.0 * blur_px).ceil() as isize;
    let gauss = |d: isize| (-(d * d) as f64 / (2.0 * blur_px * blur_px)).exp();
    let pass = |src: &Grid<f64>, horizontal: bool, blur: bool| {
        Grid::from_fn(w, h, |x, y| {
            let at = |d: isize| {
                let (sx, sy) = if horizontal {
                    (x as isize + d, y as isize)
                } else {
                    (x as isize, y as isize + d)
                };
                // Clamp to the frame: the table is flat beyond it.
                let sx = sx.clamp(0, w as isize - 1);
                let sy = sy.clamp(0, h as isize - 1);
                src[(sx as usize, sy as usize)]
            };
            if blur {
                let (mut num, mut den) = (0.0, 0.0);
                for d in -r..=r {
                    num += gauss(d) * at(d);
                    den += gauss(d);
                }
                num / den
            } else {
                (-reach..=reach).map(|d| at(d) - drop(d)).fold(f64::NEG_INFINITY, f64::max)
            }
        })
    };
    let dilated = pass(&pass(z, true, false), false, false);
    let smooth = pass(&pass(&dilated, true, true), false, true);
    Grid::from_fn(w, h, |x, y| smooth[(x, y)].max(z[(x, y)]))
}

/// A synthetic pile and its ground truth.
pub struct Scene {
    /// mm above the table (0 on it).
    pub height: Grid<f32>,
    /// Where any garment is.
    pub pile: Mask,
    /// Index (drop order) of the topmost garment at each pixel, `usize::MAX` off the pile.
    pub truth: Grid<usize>,
    pub garments: usize,
}

impl Scene {
    /// The visible part of garment `g`.
    pub fn mask_of(&self, g: usize) -> Mask {
        self.truth.map(|&t| t == g)
    }

    /// Segmentation with the default parameters.
    pub fn segment(&self) -> Segmentation {
        segment_pile(&self.height, &self.pile, PIXEL_MM, &SegmentParams::default()).unwrap()
    }
}

/// A pile dropped in `order`: each garment lies on the pile so far, draped over it with a
/// 30 mm bending radius smoothed over 6 px (cloth bridges the edge of what it lies on rather
/// than copying its step), its own height added; uniform noise in `[-noise, noise]` mm.
pub fn pile(w: usize, h: usize, order: &[Garment], noise: f64, seed: u64) -> Scene {
    let mut z = Grid::new(w, h, 0.0f64);
    let mut truth = Grid::new(w, h, usize::MAX);
    for (i, g) in order.iter().enumerate() {
        let support = if i == 0 { z.clone() } else { drape(&z, 30.0, 6.0) };
        for y in 0..h {
            for x in 0..w {
                if let Some(t) = g.height(x, y) {
                    z[(x, y)] = support[(x, y)] + t;
                    truth[(x, y)] = i;
                }
            }
        }
    }
    let mut rng = SplitMix64::new(seed);
    let height = Grid::from_fn(w, h, |x, y| {
        let n = noise * (2.0 * rng.next_f64() - 1.0);
        if truth[(x, y)] == usize::MAX {
            0.0
        } else {
            (z[(x, y)] + n) as f32
        }
    });
    let pile = truth.map(|&t| t != usize::MAX);
    Scene { height, pile, truth, garments: order.len() }
}

pub fn iou(a: &Mask, b: &Mask) -> f64 {
    let inter = a.data().iter().zip(b.data()).filter(|(&x, &y)| x && y).count();
    let union = a.data().iter().zip(b.data()).filter(|(&x, &y)| x || y).count();
    inter as f64 / union.max(1) as f64
}

/// For each ground-truth garment, the best IoU with any segment.
pub fn best_ious(s: &Segmentation, scene: &Scene) -> Vec<f64> {
    (0..scene.garments)
        .map(|g| {
            let gm = scene.mask_of(g);
            (1..=s.count() as u32).map(|id| iou(&s.mask_of(id), &gm)).fold(0.0, f64::max)
        })
        .collect()
}

/// The segment holding most of garment `g`.
pub fn segment_of(s: &Segmentation, scene: &Scene, g: usize) -> u32 {
    let mut votes = vec![0usize; s.count() + 1];
    for (&l, &t) in s.labels.data().iter().zip(scene.truth.data()) {
        if t == g {
            votes[l as usize] += 1;
        }
    }
    (1..votes.len()).max_by_key(|&i| (votes[i], std::cmp::Reverse(i))).unwrap_or(0) as u32
}

/// Two garments (6 and 4 mm of cloth, wrinkles of 8 and 5 mm) with table between them.
pub fn two_apart(noise: f64, seed: u64) -> Scene {
    let g = [
        Garment::flat(55.0, 75.0, 40.0, 55.0, 6.0).wrinkled(8.0, 90.0, 0.3, 0.0),
        Garment::flat(150.0, 75.0, 40.0, 50.0, 4.0).wrinkled(5.0, 70.0, 1.0, 2.0),
    ];
    pile(200, 150, &g, noise, seed)
}

/// A large garment (index 0, 4 mm, 8 mm wrinkles) and a smaller one (index 1, 5 mm, 6 mm
/// wrinkles) dropped partly on it.
pub fn overlap(noise: f64, seed: u64) -> Scene {
    let g = [
        Garment::flat(80.0, 80.0, 65.0, 62.0, 4.0).wrinkled(8.0, 100.0, 0.2, 0.5),
        Garment::flat(165.0, 75.0, 45.0, 40.0, 5.0).wrinkled(6.0, 80.0, 1.3, 1.0),
    ];
    pile(230, 150, &g, noise, seed)
}

/// C (index 0) on the table, B (1) partly on C, A (2) partly on B.
pub fn chain(noise: f64, seed: u64) -> Scene {
    let g = [
        Garment::flat(60.0, 80.0, 50.0, 60.0, 4.0).wrinkled(7.0, 90.0, 0.4, 0.0),
        Garment::flat(130.0, 75.0, 45.0, 55.0, 5.0).wrinkled(6.0, 80.0, 1.1, 1.5),
        Garment::flat(195.0, 80.0, 45.0, 50.0, 6.0).wrinkled(8.0, 110.0, 2.0, 3.0),
    ];
    pile(250, 150, &g, noise, seed)
}

/// The hard case: a 3 mm garment (index 1) partly on a 5 mm one, both wrinkled.
pub fn thin_top(noise: f64, seed: u64) -> Scene {
    let g = [
        Garment::flat(60.0, 70.0, 45.0, 55.0, 5.0).wrinkled(8.0, 90.0, 0.3, 0.0),
        Garment::flat(120.0, 80.0, 50.0, 45.0, 3.0).wrinkled(6.0, 70.0, 1.2, 1.0),
    ];
    pile(200, 150, &g, noise, seed)
}

/// One 4 mm garment (170 x 136 px, 221 x 177 mm) with sine wrinkles of `amp` mm and
/// `wavelength_mm`.
pub fn wrinkled(amp: f64, wavelength_mm: f64, noise: f64, seed: u64) -> Scene {
    let g = [Garment::flat(100.0, 80.0, 85.0, 68.0, 4.0).wrinkled(amp, wavelength_mm, 0.6, 0.0)];
    pile(200, 160, &g, noise, seed)
}
