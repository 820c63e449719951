//! `sort-scene --viz`: the depth frame in grey, each segment tinted, the target outlined with
//! its ridges (magenta) and wrinkle contours (cyan),
//! the grasps drawn as their triplets with their rank.

use super::scene::SceneResult;
use crate::error::Result;
use crate::io::write_png_rgb8;
use crate::plot::canvas::{Canvas, Marker};
use crate::plot::{draw_text, series_colour};
use kernels_ref::grid::{Grid, Mask};
use std::path::Path;

const TARGET_INK: [u8; 3] = [255, 220, 0];
const GRASP_INK: [u8; 3] = [230, 20, 20];
const CONTOUR_INK: [u8; 3] = [0, 200, 255];
const CREST_INK: [u8; 3] = [40, 230, 60];
const RIDGE_INK: [u8; 3] = [255, 0, 255];

/// The picture of `result` over `depth` (mm, NaN = no reading) as RGB bytes.
pub fn scene_rgb(depth: &Grid<f32>, result: &SceneResult) -> Vec<u8> {
    scene_canvas(depth, result, None).rgb
}

/// [`scene_rgb`] with the pixels of `crest` (a simulation's true crests) in green under the
/// grasps, to show which grasps hold a fold.
pub fn scene_with_crests_rgb(depth: &Grid<f32>, result: &SceneResult, crest: &Mask) -> Vec<u8> {
    scene_canvas(depth, result, Some(crest)).rgb
}

fn scene_canvas(depth: &Grid<f32>, result: &SceneResult, crest: Option<&Mask>) -> Canvas {
    let (w, h) = (depth.width(), depth.height());
    let mut canvas = Canvas::new(w, h, [0, 0, 0]);
    let (lo, hi) = depth_range(depth);
    for (i, &z) in depth.data().iter().enumerate() {
        // Nearer is brighter, as a pile reads best.
        let g = if z.is_finite() { (255.0 * (hi - z) / (hi - lo).max(1e-6)) as u8 } else { 0 };
        canvas.rgb[3 * i..3 * i + 3].copy_from_slice(&[g, g, g]);
    }
    for (i, &l) in result.labels.data().iter().enumerate() {
        if l > 0 {
            canvas.blend((i % w) as i64, (i / w) as i64, series_colour(l as usize - 1), 0.35);
        }
    }
    let target = result.target_mask();
    for y in 0..h {
        for x in 0..w {
            let edge = target[(x, y)]
                && [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)].iter().any(|&(dx, dy)| {
                    target.get_signed(x as isize + dx as isize, y as isize + dy as isize)
                        != Some(&true)
                });
            if edge {
                canvas.blend(x as i64, y as i64, TARGET_INK, 1.0);
            }
        }
    }
    for (mask, ink) in [(&result.contours, CONTOUR_INK), (&result.ridges, RIDGE_INK)] {
        for (i, _) in mask.data().iter().enumerate().filter(|(_, &m)| m) {
            canvas.blend((i % w) as i64, (i / w) as i64, ink, 0.6);
        }
    }
    for (i, _) in crest.iter().flat_map(|c| c.data().iter().enumerate()).filter(|(_, &c)| c) {
        canvas.blend((i % w) as i64, (i / w) as i64, CREST_INK, 0.8);
    }
    for (rank, g) in result.grasps.iter().enumerate().rev() {
        let at = |p: [usize; 2]| (p[0] as f64, p[1] as f64);
        canvas.line(at(g.contours[0]), at(g.contours[1]), 1.5, CONTOUR_INK);
        canvas.marker(Marker::Circle, at(g.pixel), if rank == 0 { 4.0 } else { 2.5 }, GRASP_INK);
        let label = (rank + 1).to_string();
        let (x, y) = (g.pixel[0] + 5, g.pixel[1].saturating_sub(4));
        if x + 12 < w && y + 10 < h {
            draw_text(&mut canvas.rgb, w, x, y, &label, 1, GRASP_INK);
        }
    }
    canvas
}

/// Writes [`scene_rgb`] as a PNG (atomically).
pub fn write_scene_png(path: &Path, depth: &Grid<f32>, result: &SceneResult) -> Result<()> {
    write_png_rgb8(path, depth.width(), depth.height(), &scene_rgb(depth, result))
}

/// The 1st and 99th percentile of the valid depths, so that a stray far pixel does not wash
/// the picture out.
fn depth_range(depth: &Grid<f32>) -> (f32, f32) {
    let mut z: Vec<f32> = depth.data().iter().copied().filter(|z| z.is_finite()).collect();
    if z.is_empty() {
        return (0.0, 1.0);
    }
    z.sort_unstable_by(f32::total_cmp);
    let at = |q: f64| z[((z.len() - 1) as f64 * q) as usize];
    (at(0.01), at(0.99))
}
