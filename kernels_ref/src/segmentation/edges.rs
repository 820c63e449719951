//! The per-pixel part of the segmentation: masked smoothing, normals and edge weights.

use super::SegmentParams;
use crate::grid::{Grid, Mask};
use rayon::prelude::*;

/// The four forward directions `(dx, dy)` of the 8-neighbourhood (E, S, SE, SW; y down), in
/// the order of the planes of [`EdgeWeights`]. Each undirected edge appears once, at its
/// upper (then left) pixel.
///
/// ```
/// assert_eq!(kernels_ref::segmentation::DIRECTIONS[3], (-1, 1));
/// ```
pub const DIRECTIONS: [(isize, isize); 4] = [(1, 0), (0, 1), (1, 1), (-1, 1)];

/// One `f32` weight per (direction, pixel): `data()[d * width * height + y * width + x]` is the
/// edge from `(x, y)` to `(x, y) + DIRECTIONS[d]`. Planar by direction so that a GPU pass
/// (one invocation per pixel) writes four coalesced planes. `f32::INFINITY` = no edge (the
/// neighbour is outside the image, or either end is not a valid pile pixel).
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeWeights {
    width: usize,
    height: usize,
    weights: Vec<f32>,
}

impl EdgeWeights {
    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// The weights, planar by direction (see the type's docs).
    pub fn data(&self) -> &[f32] {
        &self.weights
    }

    /// Weight of the edge from `(x, y)` in direction `d` (index into [`DIRECTIONS`]).
    pub fn weight(&self, x: usize, y: usize, d: usize) -> f32 {
        self.weights[d * self.width * self.height + y * self.width + x]
    }
}

/// Pixels that take part in the segmentation: in `pile`, with a (finite) reading, at least
/// `min_height_mm` above the table. Shapes must match (else all false).
///
/// ```
/// use kernels_ref::grid::{Grid, Mask};
/// use kernels_ref::segmentation::{valid_pixels, SegmentParams};
/// let h = Grid::from_vec(4, 1, vec![5.0, f32::NAN, 0.5, 5.0]);
/// let pile = Mask::from_vec(4, 1, vec![true, true, true, false]);
/// let v = valid_pixels(&h, &pile, &SegmentParams::default());
/// assert_eq!(v.data(), &[true, false, false, false]);
/// ```
pub fn valid_pixels(height: &Grid<f32>, pile: &Mask, p: &SegmentParams) -> Mask {
    if !height.same_shape(pile) {
        return Mask::new(pile.width(), pile.height(), false);
    }
    let min = p.min_height_mm;
    Grid::from_vec(
        height.width(),
        height.height(),
        height
            .data()
            .iter()
            .zip(pile.data())
            .map(|(&h, &m)| m && h.is_finite() && h as f64 >= min)
            .collect(),
    )
}

/// Normalised Gaussian smoothing over `valid` pixels only: `sum(g h) / sum(g)` over the valid
/// pixels of the `(2r + 1)^2` window, `r = ceil(3 sigma)`, separable (the weights of both
/// sums factor). The table and pixels without a reading never leak in. NaN off `valid`;
/// `sigma == 0` copies the valid heights.
///
/// ```
/// use kernels_ref::grid::{Grid, Mask};
/// use kernels_ref::segmentation::smooth_heights;
/// let h = Grid::from_vec(3, 1, vec![4.0, 0.0, 4.0]);
/// let valid = Mask::from_vec(3, 1, vec![true, false, true]);
/// let s = smooth_heights(&h, &valid, 1.0);
/// assert_eq!(s[(0, 0)], 4.0);
/// assert!(s[(1, 0)].is_nan());
/// ```
pub fn smooth_heights(height: &Grid<f32>, valid: &Mask, sigma: f64) -> Grid<f32> {
    let (w, h) = (height.width(), height.height());
    let masked = |i: usize| if valid.data()[i] { height.data()[i] } else { f32::NAN };
    if sigma <= 0.0 || w == 0 || h == 0 {
        return Grid::from_vec(w, h, (0..w * h).map(masked).collect());
    }
    let r = (3.0 * sigma).ceil() as isize;
    let taps: Vec<f32> =
        (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32).collect();
    // Horizontal pass: weighted sums of heights and of the valid indicator.
    let mut num = vec![0f32; w * h];
    let mut den = vec![0f32; w * h];
    num.par_chunks_mut(w).zip(den.par_chunks_mut(w)).enumerate().for_each(|(y, (nr, dr))| {
        for x in 0..w {
            let (mut sn, mut sd) = (0f32, 0f32);
            for (t, &g) in taps.iter().enumerate() {
                let xx = x as isize + t as isize - r;
                if xx >= 0 && (xx as usize) < w {
                    let i = y * w + xx as usize;
                    if valid.data()[i] {
                        sn += g * height.data()[i];
                        sd += g;
                    }
                }
            }
            nr[x] = sn;
            dr[x] = sd;
        }
    });
    // Vertical pass on both sums, then the ratio at valid pixels.
    let mut out = vec![f32::NAN; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            if !valid.data()[y * w + x] {
                continue;
            }
            let (mut sn, mut sd) = (0f32, 0f32);
            for (t, &g) in taps.iter().enumerate() {
                let yy = y as isize + t as isize - r;
                if yy >= 0 && (yy as usize) < h {
                    let i = yy as usize * w + x;
                    sn += g * num[i];
                    sd += g * den[i];
                }
            }
            // The pixel itself is valid, so `sd >= 1`.
            *o = sn / sd;
        }
    });
    Grid::from_vec(w, h, out)
}

/// Slope (mm per mm) along one axis at `c` from its two neighbours `a` (before) and `b`
/// (after): central difference, one-sided where a neighbour is NaN, 0 with neither.
fn slope(a: f32, c: f32, b: f32, pixel_mm: f32) -> f32 {
    match (a.is_nan(), b.is_nan()) {
        (false, false) => (b - a) / (2.0 * pixel_mm),
        (true, false) => (b - c) / pixel_mm,
        (false, true) => (c - a) / pixel_mm,
        (true, true) => 0.0,
    }
}

/// Unit normal `(-zx, -zy, 1) / |.|` of every pixel of the smoothed map (NaN = not valid).
fn normals(smooth: &Grid<f32>, pixel_mm: f32) -> Vec<[f32; 3]> {
    let (w, h) = (smooth.width(), smooth.height());
    let at = |x: isize, y: isize| smooth.get_signed(x, y).copied().unwrap_or(f32::NAN);
    let mut out = vec![[0f32, 0.0, 1.0]; w * h];
    out.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
        let y = y as isize;
        for (x, n) in row.iter_mut().enumerate() {
            let x = x as isize;
            let c = at(x, y);
            if c.is_nan() {
                continue;
            }
            let zx = slope(at(x - 1, y), c, at(x + 1, y), pixel_mm);
            let zy = slope(at(x, y - 1), c, at(x, y + 1), pixel_mm);
            let norm = (zx * zx + zy * zy + 1.0).sqrt();
            *n = [-zx / norm, -zy / norm, 1.0 / norm];
        }
    });
    out
}

/// Angle (rad) between two unit vectors, as `atan2(|a x b|, a . b)`: accurate near 0, where
/// `acos` of the dot product loses half the digits.
fn angle(a: [f32; 3], b: [f32; 3]) -> f32 {
    let cross = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let s = (cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]).sqrt();
    s.atan2(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
}

/// The FH edge weights of the pile's 8-neighbour graph (mm):
///
/// `w(p, q) = |s_p - s_q| + normal_weight * angle(n_p, n_q)`
///
/// where `s` is [`smooth_heights`] over [`valid_pixels`] (`sigma` px) and `n` the unit normal
/// `(-s_x, -s_y, 1) / |.|`, slopes by central differences per mm (`pixel_mm`), one-sided at the
/// edge of the valid region. Diagonal edges use the same formula (no `sqrt 2` division: a step
/// is as high along a diagonal as along an axis). Edges touching an invalid pixel are
/// `f32::INFINITY`. Errors when the shapes differ, `pixel_mm` is not positive or the
/// parameters are invalid.
///
/// ```
/// use kernels_ref::grid::{Grid, Mask};
/// use kernels_ref::segmentation::{edge_weights, SegmentParams};
/// // A 4 mm step between x = 1 and x = 2, no smoothing, no normals.
/// let h = Grid::from_fn(4, 2, |x, _| if x < 2 { 2.0f32 } else { 6.0 });
/// let p = SegmentParams { sigma: 0.0, normal_weight: 0.0, ..Default::default() };
/// let e = edge_weights(&h, &Mask::new(4, 2, true), 1.3, &p).unwrap();
/// assert_eq!((e.weight(0, 0, 0), e.weight(1, 0, 0)), (0.0, 4.0)); // E
/// assert_eq!(e.weight(0, 1, 1), f32::INFINITY); // S of the last row
/// ```
pub fn edge_weights(
    height: &Grid<f32>,
    pile: &Mask,
    pixel_mm: f64,
    p: &SegmentParams,
) -> Result<EdgeWeights, String> {
    p.validate()?;
    if !height.same_shape(pile) {
        return Err(format!(
            "segmentation: height map is {}x{} but the pile mask is {}x{}",
            height.width(),
            height.height(),
            pile.width(),
            pile.height()
        ));
    }
    if !(pixel_mm.is_finite() && pixel_mm > 0.0) {
        return Err(format!("segmentation: pixel size must be positive, got {pixel_mm} mm"));
    }
    let (w, h) = (height.width(), height.height());
    let valid = valid_pixels(height, pile, p);
    let smooth = smooth_heights(height, &valid, p.sigma);
    let normal = normals(&smooth, pixel_mm as f32);
    let nw = p.normal_weight as f32;
    let mut weights = vec![f32::INFINITY; 4 * w * h];
    if w > 0 {
        // Chunk c is row `c % h` of direction plane `c / h`.
        weights.par_chunks_mut(w).enumerate().for_each(|(c, row)| {
            let (d, y) = (c / h, c % h);
            let (dx, dy) = DIRECTIONS[d];
            let qy = y as isize + dy;
            if qy < 0 || qy as usize >= h {
                return;
            }
            for (x, out) in row.iter_mut().enumerate() {
                let qx = x as isize + dx;
                if qx < 0 || qx as usize >= w {
                    continue;
                }
                let (i, j) = (y * w + x, qy as usize * w + qx as usize);
                if valid.data()[i] && valid.data()[j] {
                    let dh = (smooth.data()[i] - smooth.data()[j]).abs();
                    *out = dh + nw * angle(normal[i], normal[j]);
                }
            }
        });
    }
    Ok(EdgeWeights { width: w, height: h, weights })
}
