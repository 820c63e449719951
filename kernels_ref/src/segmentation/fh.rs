//! Felzenszwalb-Huttenlocher graph-based segmentation ("Efficient Graph-Based Image
//! Segmentation", IJCV 2004) on precomputed edge weights.

use super::edges::{EdgeWeights, DIRECTIONS};
use crate::grid::{Grid, Mask};
use rayon::prelude::*;

/// Disjoint sets with union by size and path halving; `internal[r]` is `Int(C)` of root `r`,
/// the largest edge of its spanning tree (edges arrive in increasing order, so the last
/// accepted one).
struct Forest {
    parent: Vec<u32>,
    size: Vec<u32>,
    internal: Vec<f32>,
}

impl Forest {
    fn new(n: usize) -> Self {
        Forest { parent: (0..n as u32).collect(), size: vec![1; n], internal: vec![0.0; n] }
    }

    fn find(&mut self, mut i: u32) -> u32 {
        while self.parent[i as usize] != i {
            let grand = self.parent[self.parent[i as usize] as usize];
            self.parent[i as usize] = grand;
            i = grand;
        }
        i
    }

    /// Joins roots `a != b` (the larger tree stays the root; on equal sizes the lower index)
    /// and records `w` as the new tree's largest edge.
    fn union(&mut self, a: u32, b: u32, w: f32) {
        let (big, small) = match self.size[a as usize].cmp(&self.size[b as usize]) {
            std::cmp::Ordering::Greater => (a, b),
            std::cmp::Ordering::Less => (b, a),
            std::cmp::Ordering::Equal => (a.min(b), a.max(b)),
        };
        self.parent[small as usize] = big;
        self.size[big as usize] += self.size[small as usize];
        self.internal[big as usize] = w;
    }
}

/// The finite edges as sort keys `weight bits << 32 | edge index` (index = `d * n + pixel`),
/// ascending. Weights are finite and `>= +0`, where the `f32` bit pattern orders like the value,
/// and the index breaks ties, so the order is total and the same on every run and thread count.
pub(super) fn sorted_edges(weights: &EdgeWeights) -> Vec<u64> {
    let mut keys: Vec<u64> = weights
        .data()
        .par_iter()
        .enumerate()
        .filter(|(_, w)| w.is_finite())
        .map(|(e, &w)| ((w.max(0.0) + 0.0).to_bits() as u64) << 32 | e as u64)
        .collect();
    keys.par_sort_unstable();
    keys
}

/// Labels `1..=n` for the trees of `forest` that hold `valid` pixels, in raster order of their
/// first pixel; 0 off `valid`.
fn raster_labels(forest: &mut Forest, valid: &Mask) -> (Vec<u32>, u32) {
    let n = valid.len();
    let mut id_of_root = vec![0u32; n];
    let mut next = 0u32;
    let mut labels = vec![0u32; n];
    for (i, (label, &v)) in labels.iter_mut().zip(valid.data()).enumerate() {
        if v {
            let r = forest.find(i as u32) as usize;
            if id_of_root[r] == 0 {
                next += 1;
                id_of_root[r] = next;
            }
            *label = id_of_root[r];
        }
    }
    (labels, next)
}

/// For each label `1..=count`, the mean over its pixels of the chessboard distance to the
/// nearest pixel outside it (another label, 0, or beyond the image; border pixels count 1):
/// about `w / 4 + 1 / 2` for a strip `w` px wide, `r / 3` for a disc of radius `r`. Two-pass
/// chamfer transform.
pub(super) fn mean_border_distance(labels: &[u32], w: usize, h: usize, count: u32) -> Vec<f64> {
    let at = |x: isize, y: isize| -> u32 {
        if x < 0 || y < 0 || x as usize >= w || y as usize >= h {
            0
        } else {
            labels[y as usize * w + x as usize]
        }
    };
    let mut dist = vec![0u32; w * h];
    let neighbours = |x: isize, y: isize| {
        [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)]
            .map(|(dx, dy)| (x + dx, y + dy))
    };
    for y in 0..h as isize {
        for x in 0..w as isize {
            let l = at(x, y);
            if l != 0 {
                let border = neighbours(x, y).iter().any(|&(a, b)| at(a, b) != l);
                dist[y as usize * w + x as usize] = if border { 1 } else { u32::MAX };
            }
        }
    }
    // Interior pixels only have neighbours of their own label, so plain chamfer passes work.
    let d = |dist: &[u32], x: isize, y: isize| dist[y as usize * w + x as usize];
    for y in 1..h as isize - 1 {
        for x in 1..w as isize - 1 {
            let i = y as usize * w + x as usize;
            if dist[i] == u32::MAX {
                let m = [(-1, -1), (0, -1), (1, -1), (-1, 0)]
                    .iter()
                    .map(|&(dx, dy)| d(&dist, x + dx, y + dy))
                    .min()
                    .unwrap_or(u32::MAX);
                dist[i] = m.saturating_add(1);
            }
        }
    }
    for y in (1..h as isize - 1).rev() {
        for x in (1..w as isize - 1).rev() {
            let i = y as usize * w + x as usize;
            if dist[i] > 1 {
                let m = [(1, 1), (0, 1), (-1, 1), (1, 0)]
                    .iter()
                    .map(|&(dx, dy)| d(&dist, x + dx, y + dy))
                    .min()
                    .unwrap_or(u32::MAX);
                dist[i] = dist[i].min(m.saturating_add(1));
            }
        }
    }
    let mut sum = vec![0f64; count as usize];
    let mut area = vec![0usize; count as usize];
    for (&l, &dd) in labels.iter().zip(&dist) {
        if l != 0 {
            sum[l as usize - 1] += dd as f64;
            area[l as usize - 1] += 1;
        }
    }
    sum.iter().zip(&area).map(|(&s, &a)| s / a.max(1) as f64).collect()
}

/// FH segmentation of the `valid` pixels of an 8-neighbour graph with the given edge weights.
///
/// Edges are taken in increasing weight (ties by edge index); the edge `(p, q)` of weight `w`
/// joins their components `C1 != C2` when `w <= min(Int(C1) + k/|C1|, Int(C2) + k/|C2|)`.
/// Then, in the same order, an edge whose two components differ joins them when either has
/// fewer than `min_size` pixels (FH's post-processing: a small component goes to the
/// neighbour across its cheapest edge). Last, the same pass for strips: components whose
/// pixels lie on average at most `strip_px` from their border (chessboard px, border pixels
/// 1: a strip `w` px wide has about `w / 4 + 1 / 2`; 0 = off) join the neighbour across their
/// cheapest edge, and stay strips only if that neighbour was one too. A valid region with no
/// edge to any other keeps its size and shape. Labels: 0 off `valid`, else `1..=n` in raster
/// order of each component's first pixel. Errors when the shapes differ or the image has
/// `2^30` pixels or more.
///
/// ```
/// use kernels_ref::grid::{Grid, Mask};
/// use kernels_ref::segmentation::{edge_weights, felzenszwalb, valid_pixels, SegmentParams};
/// // A 10 mm step; raw heights only, so the weights are 0 inside either half and 10 across.
/// let h = Grid::from_fn(6, 3, |x, _| if x < 3 { 2.0f32 } else { 12.0 });
/// let pile = Mask::new(6, 3, true);
/// let p = SegmentParams { sigma: 0.0, normal_weight: 0.0, ..Default::default() };
/// let e = edge_weights(&h, &pile, 1.3, &p).unwrap();
/// let labels = felzenszwalb(&e, &valid_pixels(&h, &pile, &p), 5.0, 1, 0.0).unwrap();
/// assert_eq!(labels.row(0), &[1, 1, 1, 2, 2, 2]);
/// // Both halves are 3 x 3 px (mean border distance 10 / 9): with strip merging they
/// // become one.
/// let labels = felzenszwalb(&e, &valid_pixels(&h, &pile, &p), 5.0, 1, 2.0).unwrap();
/// assert_eq!(labels.row(0), &[1; 6]);
/// ```
pub fn felzenszwalb(
    weights: &EdgeWeights,
    valid: &Mask,
    k: f64,
    min_size: usize,
    strip_px: f64,
) -> Result<Grid<u32>, String> {
    let (w, h) = (weights.width(), weights.height());
    if valid.width() != w || valid.height() != h {
        return Err(format!(
            "segmentation: edge weights are {w}x{h} but the valid mask is {}x{}",
            valid.width(),
            valid.height()
        ));
    }
    let n = w * h;
    if n >= 1 << 30 {
        return Err(format!("segmentation: {w}x{h} is too large (at most 2^30 pixels)"));
    }
    let edges = sorted_edges(weights);
    let ends = |key: u64| {
        let e = (key & 0xFFFF_FFFF) as usize;
        let (d, p) = (e / n, e % n);
        let (dx, dy) = DIRECTIONS[d];
        let q = (p as isize + dy * w as isize + dx) as usize;
        (p as u32, q as u32, f32::from_bits((key >> 32) as u32))
    };
    let k = k as f32;
    let mut forest = Forest::new(n);
    for &key in &edges {
        let (p, q, wt) = ends(key);
        let (a, b) = (forest.find(p), forest.find(q));
        if a == b {
            continue;
        }
        let threshold = |r: u32| forest.internal[r as usize] + k / forest.size[r as usize] as f32;
        if wt <= threshold(a).min(threshold(b)) {
            forest.union(a, b, wt);
        }
    }
    // Components only ever merge, so an edge inside one now stays inside: the merge passes
    // need only the edges between components, still in increasing order (usually a few
    // percent of them).
    let edges: Vec<u64> = edges
        .into_iter()
        .filter(|&key| {
            let (p, q, _) = ends(key);
            forest.find(p) != forest.find(q)
        })
        .collect();
    for &key in &edges {
        let (p, q, wt) = ends(key);
        let (a, b) = (forest.find(p), forest.find(q));
        if a != b && (forest.size[a as usize].min(forest.size[b as usize]) as usize) < min_size {
            forest.union(a, b, wt);
        }
    }
    let (mut labels, count) = raster_labels(&mut forest, valid);
    if strip_px > 0.0 && count > 1 {
        let thickness = mean_border_distance(&labels, w, h, count);
        let mut strip = vec![false; n];
        for (i, &l) in labels.iter().enumerate() {
            if l != 0 {
                let r = forest.find(i as u32) as usize;
                strip[r] = thickness[l as usize - 1] <= strip_px;
            }
        }
        if strip.iter().any(|&s| s) {
            for &key in &edges {
                let (p, q, wt) = ends(key);
                let (a, b) = (forest.find(p), forest.find(q));
                if a != b && (strip[a as usize] || strip[b as usize]) {
                    let both = strip[a as usize] && strip[b as usize];
                    forest.union(a, b, wt);
                    strip[forest.find(a) as usize] = both;
                }
            }
            labels = raster_labels(&mut forest, valid).0;
        }
    }
    Ok(Grid::from_vec(w, h, labels))
}
