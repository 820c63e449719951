//! Exact Euclidean distance transform with the nearest feature pixel (TSD widths: for each ridge
//! pixel, the distance to its nearest wrinkle-contour pixel).
//!
//! Algorithm: Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions" (Theory of
//! Computing, 2012), the separable lower envelope of parabolas. Pass 1 runs down every column
//! and finds the nearest feature row; pass 2 runs along every row over the squared column
//! distances, taking the lower envelope of the parabolas `f(q) + (x - q)^2` and carrying its
//! argmin. Each pass is `O(w * h)` and parallel over columns / rows.
//!
//! All arithmetic is in `i64`, with parabola intersections kept as exact fractions, so the
//! distances and the nearest pixels are exact (no rounding can pick a farther parabola) for any
//! image up to 8192x8192 and well beyond.

use crate::grid::{Grid, Mask};
use rayon::prelude::*;

/// Squared distance to, and index of, the nearest feature pixel of every pixel.
///
/// ```
/// use kernels_ref::distance_transform::nearest_feature;
/// use kernels_ref::grid::Mask;
/// let m = Mask::from_vec(3, 1, vec![true, false, false]);
/// let nf = nearest_feature(&m);
/// assert_eq!(nf.dist2.data(), &[0.0, 1.0, 4.0]);
/// assert_eq!(nf.nearest.data(), &[0, 0, 0]);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct NearestFeature {
    /// Squared Euclidean distance in px^2; `f32::INFINITY` where the mask has no feature at all.
    /// Squared distances are integers, so this is exact up to 2^24 px^2 (distances below 4096 px);
    /// above that it is the nearest `f32`. Use [`NearestFeature::distance`] or `nearest` for
    /// exact geometry on huge images.
    pub dist2: Grid<f32>,
    /// Linear index `y * width + x` of a nearest feature pixel (ties broken arbitrarily but
    /// deterministically); `u32::MAX` where there is no feature.
    pub nearest: Grid<u32>,
}

impl NearestFeature {
    /// Euclidean distance (px) from `(x, y)` to its nearest feature; `f32::INFINITY` when there
    /// is none or `(x, y)` is outside the grid.
    ///
    /// ```
    /// use kernels_ref::distance_transform::nearest_feature;
    /// use kernels_ref::grid::Mask;
    /// let mut m = Mask::new(4, 5, false);
    /// m[(0, 0)] = true;
    /// assert_eq!(nearest_feature(&m).distance(3, 4), 5.0);
    /// ```
    pub fn distance(&self, x: usize, y: usize) -> f32 {
        match self.nearest_xy(x, y) {
            // From the integer offsets rather than `dist2`, which may be rounded on huge images.
            Some((fx, fy)) => {
                let dx = fx.abs_diff(x) as f64;
                let dy = fy.abs_diff(y) as f64;
                (dx * dx + dy * dy).sqrt() as f32
            }
            None => f32::INFINITY,
        }
    }

    /// `(x, y)` of the nearest feature pixel of `(x, y)`; `None` when the mask has no feature or
    /// `(x, y)` is outside the grid.
    ///
    /// ```
    /// use kernels_ref::distance_transform::nearest_feature;
    /// use kernels_ref::grid::Mask;
    /// let mut m = Mask::new(3, 3, false);
    /// m[(2, 1)] = true;
    /// let nf = nearest_feature(&m);
    /// assert_eq!(nf.nearest_xy(0, 0), Some((2, 1)));
    /// assert_eq!(nearest_feature(&Mask::new(3, 3, false)).nearest_xy(0, 0), None);
    /// ```
    pub fn nearest_xy(&self, x: usize, y: usize) -> Option<(usize, usize)> {
        let &idx = self.nearest.get(x, y)?;
        if idx == u32::MAX {
            return None;
        }
        let w = self.nearest.width();
        Some((idx as usize % w, idx as usize / w))
    }
}

/// Exact Euclidean distance transform of `features` (Felzenszwalb & Huttenlocher 2012), with a
/// nearest feature pixel for every pixel. Linear indices are `u32`, so images must have fewer
/// than `u32::MAX` pixels.
///
/// ```
/// use kernels_ref::distance_transform::nearest_feature;
/// use kernels_ref::grid::Mask;
/// let mut m = Mask::new(3, 3, false);
/// m[(1, 1)] = true;
/// let nf = nearest_feature(&m);
/// assert_eq!(nf.dist2.data(), &[2.0, 1.0, 2.0, 1.0, 0.0, 1.0, 2.0, 1.0, 2.0]);
/// assert!(nf.nearest.data().iter().all(|&i| i == 4));
/// ```
pub fn nearest_feature(features: &Mask) -> NearestFeature {
    let (w, h) = (features.width(), features.height());
    let mut dist2 = Grid::new(w, h, f32::INFINITY);
    let mut nearest = Grid::new(w, h, u32::MAX);
    if w == 0 || h == 0 {
        // `par_chunks_mut(0)` would panic; an empty image has nothing to compute.
        return NearestFeature { dist2, nearest };
    }

    // Pass 1: for every pixel, the row of the nearest feature in its column (u32::MAX: none),
    // swept row by row so memory is read in order.
    let column_rows = nearest_row_in_columns(features);

    // Pass 2: one row per task, over the column results; buffers are reused per thread.
    dist2
        .data_mut()
        .par_chunks_mut(w)
        .zip(nearest.data_mut().par_chunks_mut(w))
        .enumerate()
        .for_each_init(Envelope::default, |env, (y, (d_row, n_row))| {
            let rows = column_rows.row(y);
            env.nearest_in_row(rows, y);
            for (x, &q) in env.best.iter().enumerate() {
                if q != usize::MAX {
                    let r = rows[q] as usize;
                    let d2 = square(r.abs_diff(y) as i64) + square(x.abs_diff(q) as i64);
                    d_row[x] = d2 as f32;
                    n_row[x] = (r * w + q) as u32;
                }
            }
        });
    NearestFeature { dist2, nearest }
}

/// The nearest feature pixel (linear index, `u32::MAX`: none or not computed) of every pixel
/// in the bounding box of `features` and `queries`. Exact there, because every feature lies
/// inside the box; cheaper than [`nearest_feature`] on the whole frame when both masks cover
/// part of it (ridges and contours of a garment).
///
/// ```
/// use kernels_ref::distance_transform::nearest_feature_for;
/// use kernels_ref::grid::Mask;
/// let (mut f, mut q) = (Mask::new(10, 10, false), Mask::new(10, 10, false));
/// f[(2, 3)] = true;
/// q[(5, 7)] = true;
/// assert_eq!(nearest_feature_for(&f, &q)[(5, 7)], 3 * 10 + 2);
/// ```
pub fn nearest_feature_for(features: &Mask, queries: &Mask) -> Grid<u32> {
    let w = features.width();
    let mut out = Grid::new(w, features.height(), u32::MAX);
    let Some((x0, y0, x1, y1)) = bounding_box(features, queries) else { return out };
    let crop = features.crop(x0, y0, x1 - x0, y1 - y0);
    let near = nearest_feature(&crop).nearest;
    let cw = crop.width();
    for y in 0..crop.height() {
        for (x, &n) in near.row(y).iter().enumerate() {
            if n != u32::MAX {
                let (fx, fy) = (n as usize % cw + x0, n as usize / cw + y0);
                out[(x0 + x, y0 + y)] = (fy * w + fx) as u32;
            }
        }
    }
    out
}

/// [`nearest_feature_for`] at the `queries` pixels only (`u32::MAX` everywhere else): the
/// same indices there, without the row step on rows that hold no query or the copy of the
/// whole box. What TSD reads: the nearest contour pixel of each ridge pixel.
///
/// ```
/// use kernels_ref::distance_transform::{nearest_feature_at, nearest_feature_for};
/// use kernels_ref::grid::Mask;
/// let (mut f, mut q) = (Mask::new(10, 10, false), Mask::new(10, 10, false));
/// f[(2, 3)] = true;
/// q[(5, 7)] = true;
/// let at = nearest_feature_at(&f, &q);
/// assert_eq!(at[(5, 7)], nearest_feature_for(&f, &q)[(5, 7)]);
/// assert_eq!(at[(2, 3)], u32::MAX); // not a query
/// ```
pub fn nearest_feature_at(features: &Mask, queries: &Mask) -> Grid<u32> {
    let w = features.width();
    let mut out = Grid::new(w, features.height(), u32::MAX);
    let Some((x0, y0, x1, y1)) = bounding_box(features, queries) else { return out };
    let crop = features.crop(x0, y0, x1 - x0, y1 - y0);
    let column_rows = nearest_row_in_columns(&crop);
    out.data_mut()[y0 * w..y1 * w].par_chunks_mut(w).enumerate().for_each_init(
        Envelope::default,
        |env, (cy, out_row)| {
            let wanted = &queries.row(y0 + cy)[x0..x1];
            if !wanted.contains(&true) {
                return;
            }
            let rows = column_rows.row(cy);
            env.set_row(rows, cy);
            env.lower_envelope();
            if env.parabolas.is_empty() {
                return;
            }
            // The envelope read at the queries only (left to right, as `argmin` reads it).
            let mut k = 0;
            for (cx, _) in wanted.iter().enumerate().filter(|(_, &is_query)| is_query) {
                let q = env.lowest_at(cx, &mut k);
                let r = rows[q] as usize;
                out_row[x0 + cx] = ((r + y0) * w + q + x0) as u32;
            }
        },
    );
    out
}

/// `(x0, y0, x1, y1)` (exclusive ends) around the set pixels of either mask.
fn bounding_box(a: &Mask, b: &Mask) -> Option<(usize, usize, usize, usize)> {
    let mut bbox: Option<(usize, usize, usize, usize)> = None;
    for y in 0..a.height() {
        for (x, (&p, &q)) in a.row(y).iter().zip(b.row(y)).enumerate() {
            if p || q {
                let (x0, y0, x1, _) = bbox.unwrap_or((x, y, x + 1, y + 1));
                bbox = Some((x0.min(x), y0, x1.max(x + 1), y + 1));
            }
        }
    }
    bbox
}

fn square(v: i64) -> i64 {
    v * v
}

/// For each pixel, the row of the nearest feature pixel in its own column (`u32::MAX`: the
/// column is empty). Bands of columns run in parallel; within a band a downward sweep
/// remembers the last feature row of each column and an upward sweep replaces it where the
/// next feature below is strictly closer, reading rows in memory order.
fn nearest_row_in_columns(features: &Mask) -> Grid<u32> {
    const BAND: usize = 128;
    let (w, h) = (features.width(), features.height());
    let bands: Vec<Vec<u32>> = (0..w.div_ceil(BAND))
        .into_par_iter()
        .map(|b| {
            let (x0, x1) = (b * BAND, ((b + 1) * BAND).min(w));
            let bw = x1 - x0;
            let mut rows = vec![u32::MAX; bw * h];
            let mut last = vec![u32::MAX; bw];
            for y in 0..h {
                for (i, &f) in features.row(y)[x0..x1].iter().enumerate() {
                    if f {
                        last[i] = y as u32;
                    }
                }
                rows[y * bw..(y + 1) * bw].copy_from_slice(&last);
            }
            let mut next = vec![u32::MAX; bw];
            for y in (0..h).rev() {
                for (i, &f) in features.row(y)[x0..x1].iter().enumerate() {
                    if f {
                        next[i] = y as u32;
                    }
                    let (above, below) = (rows[y * bw + i], next[i]);
                    if below != u32::MAX
                        && (above == u32::MAX || below as usize - y < y - above as usize)
                    {
                        rows[y * bw + i] = below;
                    }
                }
            }
            rows
        })
        .collect();
    let mut out = Grid::new(w, h, u32::MAX);
    out.data_mut().par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (b, band) in bands.iter().enumerate() {
            let (x0, x1) = (b * BAND, ((b + 1) * BAND).min(w));
            row[x0..x1].copy_from_slice(&band[y * (x1 - x0)..(y + 1) * (x1 - x0)]);
        }
    });
    out
}

/// An exact fraction `num / den` with `den > 0`: where two parabolas intersect.
#[derive(Clone, Copy, Debug)]
struct Ratio {
    num: i64,
    den: i64,
}

impl Ratio {
    /// Abscissa where `fp + (x - p)^2 == fq + (x - q)^2`, for `p < q`.
    fn intersection(p: usize, fp: i64, q: usize, fq: i64) -> Ratio {
        let (p, q) = (p as i64, q as i64);
        Ratio { num: (fq + q * q) - (fp + p * p), den: 2 * (q - p) }
    }

    fn le(self, other: Ratio) -> bool {
        // Cross-multiplication stays far inside i64: |num| < 3 * n^2 and den < 2 * n.
        self.num * other.den <= other.num * self.den
    }

    fn lt_int(self, x: i64) -> bool {
        self.num < x * self.den
    }
}

/// Buffers of the 1-D step, kept between rows.
#[derive(Default)]
struct Envelope {
    /// Input: `f[q]`, `None` where column `q` has no feature.
    f: Vec<Option<i64>>,
    /// Parabolas (vertex, height) in the envelope, left to right.
    parabolas: Vec<(usize, i64)>,
    /// `starts[k]`: where `parabolas[k + 1]` becomes the lowest.
    starts: Vec<Ratio>,
    /// Output: for each `x`, the `q` minimising `f[q] + (x - q)^2` (`usize::MAX`: no `f[q]`).
    best: Vec<usize>,
}

impl Envelope {
    /// `best[x]`: the column of the nearest feature of pixel `(x, y)`, from `rows[q]`, the
    /// row of the nearest feature in column `q` (`u32::MAX`: none).
    fn nearest_in_row(&mut self, rows: &[u32], y: usize) {
        self.set_row(rows, y);
        self.argmin();
    }

    /// `f` of row `y`: f(q) = squared vertical distance from (q, y) to the nearest feature of
    /// column q.
    fn set_row(&mut self, rows: &[u32], y: usize) {
        self.f.clear();
        self.f.extend(
            rows.iter().map(|&r| (r != u32::MAX).then(|| square((r as usize).abs_diff(y) as i64))),
        );
    }

    /// 1-D step of Felzenszwalb & Huttenlocher: the lower envelope of the parabolas
    /// `f[q] + (x - q)^2`, then its argmin at every integer `x`.
    fn argmin(&mut self) {
        self.lower_envelope();
        self.best.clear();
        if self.parabolas.is_empty() {
            self.best.resize(self.f.len(), usize::MAX);
            return;
        }
        let mut k = 0;
        for x in 0..self.f.len() {
            let q = self.lowest_at(x, &mut k);
            self.best.push(q);
        }
    }

    /// The vertex of the envelope's lowest parabola at `x`; `k` is where the search starts
    /// and is left for the next, larger `x`. The envelope must not be empty.
    fn lowest_at(&self, x: usize, k: &mut usize) -> usize {
        while *k < self.starts.len() && self.starts[*k].lt_int(x as i64) {
            *k += 1;
        }
        self.parabolas[*k].0
    }

    /// The lower envelope of the parabolas `f[q] + (x - q)^2` (`parabolas`, `starts`).
    fn lower_envelope(&mut self) {
        let (envelope, starts) = (&mut self.parabolas, &mut self.starts);
        envelope.clear();
        starts.clear();
        for (q, fq) in self.f.iter().enumerate().filter_map(|(q, fq)| fq.map(|v| (q, v))) {
            while let Some(&(p, fp)) = envelope.last() {
                let s = Ratio::intersection(p, fp, q, fq);
                match starts.last() {
                    // The new parabola undercuts the last one everywhere it was lowest.
                    Some(&z) if s.le(z) => {
                        envelope.pop();
                        starts.pop();
                    }
                    _ => {
                        starts.push(s);
                        break;
                    }
                }
            }
            envelope.push((q, fq));
        }
    }
}

/// The 1-D step on one array, for tests: `None` everywhere when no `f[q]` is defined.
#[cfg(test)]
fn lower_envelope_argmin(f: &[Option<i64>]) -> Vec<Option<usize>> {
    let mut env = Envelope { f: f.to_vec(), ..Envelope::default() };
    env.argmin();
    env.best.iter().map(|&q| (q != usize::MAX).then_some(q)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute-force squared distance to the nearest feature (`None`: no feature).
    fn brute_min(m: &Mask, x: usize, y: usize) -> Option<i64> {
        let mut best = None;
        for fy in 0..m.height() {
            for fx in 0..m.width() {
                if m[(fx, fy)] {
                    let d = square(fx.abs_diff(x) as i64) + square(fy.abs_diff(y) as i64);
                    best = Some(best.map_or(d, |b: i64| b.min(d)));
                }
            }
        }
        best
    }

    fn check_against_brute_force(m: &Mask) -> Result<(), TestCaseError> {
        let nf = nearest_feature(m);
        prop_assert!(nf.dist2.same_shape(m) && nf.nearest.same_shape(m));
        for y in 0..m.height() {
            for x in 0..m.width() {
                match brute_min(m, x, y) {
                    None => {
                        prop_assert_eq!(nf.dist2[(x, y)], f32::INFINITY);
                        prop_assert_eq!(nf.nearest[(x, y)], u32::MAX);
                        prop_assert_eq!(nf.nearest_xy(x, y), None);
                        prop_assert_eq!(nf.distance(x, y), f32::INFINITY);
                    }
                    Some(d) => {
                        prop_assert_eq!(nf.dist2[(x, y)], d as f32);
                        let (fx, fy) = nf.nearest_xy(x, y).expect("a nearest feature");
                        prop_assert!(m[(fx, fy)]);
                        let nd = square(fx.abs_diff(x) as i64) + square(fy.abs_diff(y) as i64);
                        prop_assert_eq!(nd, d);
                        prop_assert_eq!(nf.distance(x, y), (d as f64).sqrt() as f32);
                    }
                }
            }
        }
        Ok(())
    }

    fn arb_sparse_mask() -> impl Strategy<Value = Mask> {
        (1usize..40, 1usize..40, 0.0f64..0.2).prop_flat_map(|(w, h, p)| {
            proptest::collection::vec(proptest::bool::weighted(p), w * h)
                .prop_map(move |v| Mask::from_vec(w, h, v))
        })
    }

    proptest! {
        #[test]
        fn cropped_lookup_matches_the_full_transform(
            (w, h, f, q) in (1usize..30, 1usize..30).prop_flat_map(|(w, h)| (
                Just(w), Just(h),
                proptest::collection::vec(proptest::bool::weighted(0.1), w * h),
                proptest::collection::vec(proptest::bool::weighted(0.1), w * h),
            ))
        ) {
            let (f, q) = (Mask::from_vec(w, h, f), Mask::from_vec(w, h, q));
            let full = nearest_feature(&f);
            let near = nearest_feature_for(&f, &q);
            for i in (0..w * h).filter(|&i| q.data()[i]) {
                let (x, y) = (i % w, i / w);
                let d = |n: u32| if n == u32::MAX { f64::INFINITY } else {
                    let (fx, fy) = (n as usize % w, n as usize / w);
                    ((fx.abs_diff(x).pow(2) + fy.abs_diff(y).pow(2)) as f64).sqrt()
                };
                prop_assert!(near.data()[i] == u32::MAX || f.data()[near.data()[i] as usize]);
                prop_assert_eq!(d(near.data()[i]), d(full.nearest.data()[i]));
            }
        }

        #[test]
        fn lookup_at_queries_is_the_cropped_lookup_there_and_unset_elsewhere(
            (w, h, f, q) in (1usize..30, 1usize..30).prop_flat_map(|(w, h)| (
                Just(w), Just(h),
                proptest::collection::vec(proptest::bool::weighted(0.1), w * h),
                proptest::collection::vec(proptest::bool::weighted(0.2), w * h),
            ))
        ) {
            let (f, q) = (Mask::from_vec(w, h, f), Mask::from_vec(w, h, q));
            let near = nearest_feature_for(&f, &q);
            let at = nearest_feature_at(&f, &q);
            for i in 0..w * h {
                let expected = if q.data()[i] { near.data()[i] } else { u32::MAX };
                prop_assert_eq!(at.data()[i], expected, "pixel {}", i);
            }
        }

        #[test]
        fn matches_brute_force_on_sparse_masks(m in arb_sparse_mask()) {
            check_against_brute_force(&m)?;
        }

        #[test]
        fn matches_brute_force_on_single_pixel(
            (w, h, x, y) in (1usize..40, 1usize..40)
                .prop_flat_map(|(w, h)| (Just(w), Just(h), 0..w, 0..h))
        ) {
            let mut m = Mask::new(w, h, false);
            m[(x, y)] = true;
            check_against_brute_force(&m)?;
            let nf = nearest_feature(&m);
            prop_assert!(nf.nearest.data().iter().all(|&i| i as usize == y * w + x));
        }
    }

    #[test]
    fn empty_masks_have_no_feature() {
        for (w, h) in [(0, 0), (0, 5), (5, 0), (1, 1), (7, 3)] {
            let nf = nearest_feature(&Mask::new(w, h, false));
            assert_eq!(nf.dist2.width(), w);
            assert_eq!(nf.dist2.height(), h);
            assert!(nf.dist2.data().iter().all(|d| d.is_infinite()));
            assert!(nf.nearest.data().iter().all(|&i| i == u32::MAX));
        }
    }

    #[test]
    fn hand_case_two_features() {
        // Features at (0, 0) and (4, 2) in a 5x3 image.
        let mut m = Mask::new(5, 3, false);
        m[(0, 0)] = true;
        m[(4, 2)] = true;
        let nf = nearest_feature(&m);
        #[rustfmt::skip]
        let expected = [
            0.0, 1.0, 4.0, 5.0, 4.0,
            1.0, 2.0, 5.0, 2.0, 1.0,
            4.0, 5.0, 4.0, 1.0, 0.0,
        ];
        assert_eq!(nf.dist2.data(), &expected);
        assert_eq!(nf.nearest_xy(1, 1), Some((0, 0)));
        assert_eq!(nf.nearest_xy(3, 1), Some((4, 2)));
        assert_eq!(nf.nearest_xy(4, 0), Some((4, 2)));
        assert_eq!(nf.distance(3, 0), 5.0f32.sqrt());
    }

    #[test]
    fn wide_image_stays_exact() {
        // 8192 px wide: the squared distance exceeds f32's exact integers, the geometry does not.
        let mut m = Mask::new(8192, 2, false);
        m[(0, 0)] = true;
        let nf = nearest_feature(&m);
        assert_eq!(nf.nearest_xy(8191, 1), Some((0, 0)));
        let d2 = 8191i64 * 8191 + 1;
        assert_eq!(nf.dist2[(8191, 1)], d2 as f32);
        assert_eq!(nf.distance(8191, 1), (d2 as f64).sqrt() as f32);
    }

    #[test]
    fn envelope_handles_gaps_drops_and_ties() {
        let cases: [&[Option<i64>]; 3] = [
            // A gap, and a parabola (q = 3) that the one at q = 5 undercuts and drops.
            &[Some(0), None, Some(3), Some(8), None, Some(1)],
            // Exact ties at x = 1 and x = 3 (equal parabolas two apart).
            &[Some(0), None, Some(0), None, Some(0)],
            &[None, None],
        ];
        for f in cases {
            for (x, q) in lower_envelope_argmin(f).iter().enumerate() {
                let best = f
                    .iter()
                    .enumerate()
                    .filter_map(|(p, fp)| fp.map(|fp| fp + square(x as i64 - p as i64)))
                    .min();
                let got = q.map(|q| f[q].unwrap() + square(x as i64 - q as i64));
                assert_eq!(got, best, "f = {f:?}, x = {x}");
            }
        }
    }
}
