//! Connected-component labelling, small-component removal and hole filling on a [`Mask`].

use crate::grid::{Grid, Mask};

/// Which neighbours count as touching.
///
/// ```
/// use kernels_ref::components::Connectivity;
/// assert_ne!(Connectivity::Four, Connectivity::Eight);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Connectivity {
    /// Edge neighbours only (N, E, S, W).
    Four,
    /// Edge and corner neighbours.
    Eight,
}

#[cfg(test)]
const OFFSETS_4: [(isize, isize); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];
#[cfg(test)]
const OFFSETS_8: [(isize, isize); 8] =
    [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];

#[cfg(test)]
impl Connectivity {
    fn offsets(self) -> &'static [(isize, isize)] {
        match self {
            Connectivity::Four => &OFFSETS_4,
            Connectivity::Eight => &OFFSETS_8,
        }
    }
}

/// The labelled components of a mask.
///
/// ```
/// use kernels_ref::components::{label_components, Connectivity};
/// use kernels_ref::grid::Mask;
/// let m = Mask::from_vec(3, 1, vec![true, false, true]);
/// let c = label_components(&m, Connectivity::Eight);
/// assert_eq!(c.labels.data(), &[1, 0, 2]);
/// assert_eq!(c.sizes, vec![1, 1]);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Components {
    /// 0 = background, otherwise `1..=count`, numbered in raster order of each component's
    /// first pixel.
    pub labels: Grid<u32>,
    /// `sizes[l - 1]` = number of pixels with label `l`.
    pub sizes: Vec<usize>,
}

impl Components {
    /// Number of components.
    ///
    /// ```
    /// use kernels_ref::components::{label_components, Connectivity};
    /// use kernels_ref::grid::Mask;
    /// let m = Mask::new(2, 2, true);
    /// assert_eq!(label_components(&m, Connectivity::Four).count(), 1);
    /// ```
    pub fn count(&self) -> usize {
        self.sizes.len()
    }
}

/// Labels the connected components of `mask`: runs of set pixels per row, joined to the
/// runs they touch in the row above with union-find (Rosenfeld-Pfaltz two-pass labelling).
///
/// Labels are handed out to union-find roots in run order, so they come out in raster order
/// of each component's first pixel.
///
/// ```
/// use kernels_ref::components::{label_components, Connectivity};
/// use kernels_ref::grid::Mask;
/// // Two pixels touching only at a corner.
/// let m = Mask::from_vec(2, 2, vec![true, false, false, true]);
/// assert_eq!(label_components(&m, Connectivity::Eight).count(), 1);
/// assert_eq!(label_components(&m, Connectivity::Four).count(), 2);
/// ```
pub fn label_components(mask: &Mask, conn: Connectivity) -> Components {
    let runs = component_runs(mask, conn);
    let mut labels = Grid::new(mask.width(), mask.height(), 0u32);
    for (&(y, x0, x1), &label) in runs.runs.iter().zip(&runs.labels) {
        labels.row_mut(y)[x0..x1].fill(label);
    }
    Components { labels, sizes: runs.sizes }
}

/// The components of a mask as its horizontal runs: what [`label_components`] paints, for
/// callers that want a mask back and need no label image.
#[derive(Clone, Debug, PartialEq)]
pub struct ComponentRuns {
    /// `(y, x0, x1)`: the set pixels `x0..x1` of row `y`, in raster order.
    pub runs: Vec<(usize, usize, usize)>,
    /// The component label (1-based) of each run.
    pub labels: Vec<u32>,
    /// Pixels per component, label `l` at `l - 1`.
    pub sizes: Vec<usize>,
}

impl ComponentRuns {
    /// A mask of `width x height` with the runs whose label `keep` accepts set.
    pub fn mask_where(&self, width: usize, height: usize, keep: impl Fn(u32) -> bool) -> Mask {
        let mut out = Mask::new(width, height, false);
        for (&(y, x0, x1), &label) in self.runs.iter().zip(&self.labels) {
            if keep(label) {
                out.row_mut(y)[x0..x1].fill(true);
            }
        }
        out
    }
}

/// [`label_components`] as runs, without the label image.
pub fn component_runs(mask: &Mask, conn: Connectivity) -> ComponentRuns {
    let (w, h) = (mask.width(), mask.height());
    // Runs [x0, x1) of set pixels, row by row; row_start[y] indexes the first run of row y.
    let mut runs: Vec<(usize, usize, usize)> = Vec::new();
    let mut row_start = Vec::with_capacity(h + 1);
    for y in 0..h {
        row_start.push(runs.len());
        let row = mask.row(y);
        let mut x = 0;
        while x < w {
            if row[x] {
                let x0 = x;
                while x < w && row[x] {
                    x += 1;
                }
                runs.push((y, x0, x));
            } else {
                x += 1;
            }
        }
    }
    row_start.push(runs.len());
    // Diagonal neighbours make runs touch when they are one pixel apart.
    let reach = match conn {
        Connectivity::Four => 0,
        Connectivity::Eight => 1,
    };
    let mut parent: Vec<usize> = (0..runs.len()).collect();
    for y in 1..h {
        let mut first_above = row_start[y - 1];
        for r in row_start[y]..row_start[y + 1] {
            let (_, x0, x1) = runs[r];
            while first_above < row_start[y] && runs[first_above].2 + reach <= x0 {
                first_above += 1;
            }
            let mut a = first_above;
            while a < row_start[y] && runs[a].1 < x1 + reach {
                union(&mut parent, a, r);
                a += 1;
            }
        }
    }
    let mut label_of_root = vec![0u32; runs.len()];
    let mut sizes = Vec::new();
    let mut labels = Vec::with_capacity(runs.len());
    for (r, &(_, x0, x1)) in runs.iter().enumerate() {
        let root = find(&mut parent, r);
        if label_of_root[root] == 0 {
            sizes.push(0);
            label_of_root[root] = sizes.len() as u32;
        }
        let label = label_of_root[root];
        sizes[label as usize - 1] += x1 - x0;
        labels.push(label);
    }
    ComponentRuns { runs, labels, sizes }
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Joins two sets, the smaller index becoming the root so roots stay in raster order.
fn union(parent: &mut [usize], a: usize, b: usize) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        parent[hi] = lo;
    }
}

/// Keeps only the components of at least `min_area` pixels.
///
/// ```
/// use kernels_ref::components::{remove_small_components, Connectivity};
/// use kernels_ref::grid::Mask;
/// let m = Mask::from_vec(4, 1, vec![true, false, true, true]);
/// let kept = remove_small_components(&m, 2, Connectivity::Four);
/// assert_eq!(kept.data(), &[false, false, true, true]);
/// ```
pub fn remove_small_components(mask: &Mask, min_area: usize, conn: Connectivity) -> Mask {
    let c = component_runs(mask, conn);
    c.mask_where(mask.width(), mask.height(), |l| c.sizes[l as usize - 1] >= min_area)
}

/// Fills holes: background regions (4-connected) that do not reach the image border become set.
///
/// The background is taken 4-connected because that is the dual of an 8-connected foreground:
/// a diagonal chain of set pixels then closes a hole, just as it connects the foreground.
///
/// ```
/// use kernels_ref::components::fill_holes;
/// use kernels_ref::grid::Mask;
/// let mut ring = Mask::new(3, 3, true);
/// ring[(1, 1)] = false;
/// assert_eq!(fill_holes(&ring), Mask::new(3, 3, true));
/// ```
pub fn fill_holes(mask: &Mask) -> Mask {
    if mask.is_empty() {
        return mask.clone();
    }
    let background = mask.map(|&b| !b);
    let comps = component_runs(&background, Connectivity::Four);
    let (w, h) = (mask.width(), mask.height());
    let mut touches_border = vec![false; comps.sizes.len()];
    for (&(y, x0, x1), &l) in comps.runs.iter().zip(&comps.labels) {
        if y == 0 || y + 1 == h || x0 == 0 || x1 == w {
            touches_border[l as usize - 1] = true;
        }
    }
    // Set everywhere but on the background that reaches the border.
    let mut filled = Mask::new(w, h, true);
    for (&(y, x0, x1), &l) in comps.runs.iter().zip(&comps.labels) {
        if touches_border[l as usize - 1] {
            filled.row_mut(y)[x0..x1].fill(false);
        }
    }
    filled
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::mask_from;
    use proptest::prelude::*;

    #[test]
    fn diagonal_blobs_join_only_with_eight() {
        let m = mask_from(&["##..", "##..", "..##", "..##"]);
        assert_eq!(label_components(&m, Connectivity::Eight).count(), 1);
        let four = label_components(&m, Connectivity::Four);
        assert_eq!(four.count(), 2);
        assert_eq!(four.sizes, vec![4, 4]);
        assert_eq!(four.labels[(0, 0)], 1);
        assert_eq!(four.labels[(3, 3)], 2);
    }

    #[test]
    fn labels_follow_raster_order_of_first_pixel() {
        // The right blob's first pixel (3, 0) comes before the left blob's (0, 1).
        let m = mask_from(&["...#", "#..#", "#..."]);
        let c = label_components(&m, Connectivity::Eight);
        assert_eq!(c.labels[(3, 0)], 1);
        assert_eq!(c.labels[(0, 1)], 2);
    }

    #[test]
    fn empty_and_zero_sized_masks() {
        let c = label_components(&Mask::new(0, 0, false), Connectivity::Eight);
        assert_eq!(c.count(), 0);
        assert_eq!(fill_holes(&Mask::new(0, 3, false)).len(), 0);
        let c = label_components(&Mask::new(3, 2, false), Connectivity::Four);
        assert_eq!(c.count(), 0);
        assert!(c.labels.data().iter().all(|&l| l == 0));
    }

    #[test]
    fn ring_hole_is_filled() {
        let m = mask_from(&[".....", ".###.", ".#.#.", ".###.", "....."]);
        let filled = fill_holes(&m);
        assert!(filled[(2, 2)]);
        assert_eq!(filled.count(), 9);
    }

    #[test]
    fn diagonal_ring_closes_hole() {
        let m = mask_from(&[".#.", "#.#", ".#."]);
        assert!(fill_holes(&m)[(1, 1)]);
    }

    #[test]
    fn u_open_to_border_is_not_filled() {
        let m = mask_from(&["#.#", "#.#", "###"]);
        assert_eq!(fill_holes(&m), m);
    }

    #[test]
    fn remove_small_keeps_large() {
        let m = mask_from(&["#..##", "...##", "#...."]);
        let kept = remove_small_components(&m, 2, Connectivity::Eight);
        assert_eq!(kept, mask_from(&["...##", "...##", "....."]));
        assert_eq!(remove_small_components(&m, 0, Connectivity::Eight), m);
    }

    fn arb_mask() -> impl Strategy<Value = Mask> {
        (1usize..20, 1usize..20, 0.0f64..1.0).prop_flat_map(|(w, h, p)| {
            proptest::collection::vec(proptest::bool::weighted(p), w * h)
                .prop_map(move |v| Mask::from_vec(w, h, v))
        })
    }

    /// The plain flood fill the run-based labelling must agree with exactly.
    fn label_components_flood_fill(mask: &Mask, conn: Connectivity) -> Components {
        let (w, h) = (mask.width(), mask.height());
        let mut labels = Grid::new(w, h, 0u32);
        let mut sizes = Vec::new();
        let mut stack = Vec::new();
        for y in 0..h {
            for x in 0..w {
                if !mask[(x, y)] || labels[(x, y)] != 0 {
                    continue;
                }
                let label = sizes.len() as u32 + 1;
                labels[(x, y)] = label;
                stack.push((x, y));
                let mut size = 0;
                while let Some((cx, cy)) = stack.pop() {
                    size += 1;
                    for &(dx, dy) in conn.offsets() {
                        let (nx, ny) = (cx as isize + dx, cy as isize + dy);
                        if mask.get_signed(nx, ny) == Some(&true) {
                            let (nx, ny) = (nx as usize, ny as usize);
                            if labels[(nx, ny)] == 0 {
                                labels[(nx, ny)] = label;
                                stack.push((nx, ny));
                            }
                        }
                    }
                }
                sizes.push(size);
            }
        }
        Components { labels, sizes }
    }

    proptest! {
        #[test]
        fn matches_flood_fill(m in arb_mask()) {
            for conn in [Connectivity::Four, Connectivity::Eight] {
                prop_assert_eq!(label_components(&m, conn), label_components_flood_fill(&m, conn));
            }
        }

        #[test]
        fn sizes_sum_to_count_and_labels_are_consistent(m in arb_mask()) {
            for conn in [Connectivity::Four, Connectivity::Eight] {
                let c = label_components(&m, conn);
                prop_assert_eq!(c.sizes.iter().sum::<usize>(), m.count());
                prop_assert!(c.sizes.iter().all(|&s| s > 0));
                for y in 0..m.height() {
                    for x in 0..m.width() {
                        let l = c.labels[(x, y)];
                        prop_assert_eq!(l != 0, m[(x, y)]);
                        prop_assert!(l as usize <= c.count());
                        // Touching set pixels share a label.
                        for &(dx, dy) in conn.offsets() {
                            let n = c.labels.get_signed(x as isize + dx, y as isize + dy);
                            if let (true, Some(&nl)) = (l != 0, n) {
                                prop_assert!(nl == 0 || nl == l);
                            }
                        }
                    }
                }
            }
        }

        #[test]
        fn fill_holes_is_superset_and_idempotent(m in arb_mask()) {
            let f = fill_holes(&m);
            prop_assert!(m.data().iter().zip(f.data()).all(|(&a, &b)| !a || b));
            prop_assert_eq!(fill_holes(&f), f);
        }
    }
}
