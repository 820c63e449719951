//! Skeletonisation of a binary mask to one-pixel-wide, 8-connected curves (ridges and wrinkle
//! contours are thinned before TSD and BSP sampling).
//!
//! Algorithm: Guo & Hall, "Parallel thinning with two-subiteration algorithms" (CACM 1989),
//! algorithm A1, iterated until neither subiteration deletes a pixel. Guo-Hall was picked over
//! Zhang-Suen because Zhang-Suen erases a 2x2 square entirely (breaking topology), whereas
//! Guo-Hall reduces it to one pixel.
//!
//! Guo-Hall can still leave 2x2 blocks of set pixels (where two thin curves cross or touch), so
//! a final sequential cleanup visits every 2x2 block in raster order and deletes one of its
//! pixels whose removal keeps its 3x3 neighbourhood 8-connected (a simple pixel: crossing
//! number 1). The only full 2x2 block with no simple pixel is two one-pixel diagonals crossing
//! between pixels (the block plus its four outer diagonal corners, none of the 8 edge-adjacent
//! pixels around it); there the top-left pixel is removed anyway, cutting one arm off. That
//! is the only case where thinning can change the 8-connected component count; one-pixel width (no
//! 2x2 block) is the contract of this stage, so it wins.
//!
//! Pixels outside the image count as unset.

use std::sync::LazyLock;

use crate::grid::Mask;

/// Thins `mask` to one-pixel-wide 8-connected curves: the result is a subset of `mask` with no
/// 2x2 block of set pixels. Curve end points and isolated pixels are kept.
///
/// ```
/// use kernels_ref::grid::Mask;
/// use kernels_ref::thinning::thin;
/// // A 2x2 square thins to one pixel; a one-pixel line is already thin.
/// assert_eq!(thin(&Mask::new(2, 2, true)).count(), 1);
/// let line = Mask::new(5, 1, true);
/// assert_eq!(thin(&line), line);
/// ```
pub fn thin(mask: &Mask) -> Mask {
    thin_counting_forced(mask).0
}

/// [`thin`], also returning how many cleanup removals had to cut a curve (see module docs).
fn thin_counting_forced(mask: &Mask) -> (Mask, usize) {
    let mut out = mask.clone();
    let mut forced = 0;
    // The 2x2 cleanup can expose pixels Guo-Hall would delete, so alternate until neither
    // changes anything; that also makes `thin` idempotent. After the first round Guo-Hall
    // starts from the neighbours of the cleanup's removals: every other pixel kept the
    // neighbourhood with which Guo-Hall had just left it, so it still cannot be deleted.
    let mut around: Option<Vec<(usize, usize)>> = None;
    loop {
        guo_hall(&mut out, around.as_deref());
        let live = set_pixels(&out);
        let (removed, cut) = remove_2x2_blocks(&mut out, &live);
        forced += cut;
        if removed.is_empty() {
            break;
        }
        around = Some(removed.iter().flat_map(|&(x, y)| neighbour_coords(&out, x, y)).collect());
    }
    (out, forced)
}

/// Set pixels in raster order. Curves are sparse, so runs of 32 unset pixels are skipped with
/// one test (a fold that vectorises).
fn set_pixels(mask: &Mask) -> Vec<(usize, usize)> {
    const RUN: usize = 32;
    let mut pixels = Vec::new();
    for y in 0..mask.height() {
        for (c, run) in mask.row(y).chunks(RUN).enumerate() {
            if run.iter().fold(false, |any, &set| any | set) {
                let set = run.iter().enumerate().filter(|(_, &set)| set);
                pixels.extend(set.map(|(x, _)| (c * RUN + x, y)));
            }
        }
    }
    pixels
}

/// Guo-Hall subiterations until nothing changes. A pixel whose 8 neighbours are all set is
/// never deleted, so each subiteration visits only the set pixels on the region's border;
/// deleting a pixel puts its set neighbours on the border. The result is the same as visiting
/// every set pixel each time, at a fraction of the cost for thick regions. With `start`, the
/// first border is the set pixels among `start` (see [`thin_counting_forced`]) instead of
/// every set pixel.
fn guo_hall(mask: &mut Mask, start: Option<&[(usize, usize)]>) {
    let mut queued = Mask::new(mask.width(), mask.height(), false);
    let candidates = match start {
        Some(pixels) => pixels.to_vec(),
        None => set_pixels(mask),
    };
    let mut border = Vec::new();
    for p in candidates {
        let (x, y) = p;
        if mask[p] && !queued[p] && neighbour_bits(mask, x, y) != ALL_SET {
            queued[p] = true;
            border.push(p);
        }
    }
    loop {
        let mut changed = false;
        for sub in [Subiteration::First, Subiteration::Second] {
            let doomed: Vec<bool> = border
                .iter()
                .map(|&(x, y)| RULES[neighbour_bits(mask, x, y) as usize] & sub.rule_bit() != 0)
                .collect();
            let mut exposed = Vec::new();
            for (&(x, y), &d) in border.iter().zip(&doomed) {
                if d {
                    mask[(x, y)] = false;
                    changed = true;
                    for (nx, ny) in neighbour_coords(mask, x, y) {
                        if mask[(nx, ny)] && !queued[(nx, ny)] {
                            queued[(nx, ny)] = true;
                            exposed.push((nx, ny));
                        }
                    }
                }
            }
            let mut keep = doomed.iter().map(|d| !d);
            border.retain(|_| keep.next().unwrap_or(true));
            border.extend(exposed);
        }
        if !changed {
            break;
        }
    }
}

/// In-image coordinates of the 8 neighbours of `(x, y)`.
fn neighbour_coords(mask: &Mask, x: usize, y: usize) -> impl Iterator<Item = (usize, usize)> {
    let (w, h) = (mask.width() as isize, mask.height() as isize);
    let (x, y) = (x as isize, y as isize);
    (-1..=1)
        .flat_map(move |dy| (-1..=1).map(move |dx| (x + dx, y + dy)))
        .filter(move |&(nx, ny)| (nx, ny) != (x, y) && nx >= 0 && ny >= 0 && nx < w && ny < h)
        .map(|(nx, ny)| (nx as usize, ny as usize))
}

#[derive(Clone, Copy)]
enum Subiteration {
    First,
    Second,
}

impl Subiteration {
    /// The bit of [`RULES`] that says whether this subiteration deletes the pixel.
    fn rule_bit(self) -> u8 {
        match self {
            Subiteration::First => DELETED_FIRST,
            Subiteration::Second => DELETED_SECOND,
        }
    }
}

/// [`neighbour_bits`] of a pixel whose 8 neighbours are all set.
const ALL_SET: u8 = 0xff;
/// [`RULES`] bits: the pixel is simple (crossing number 1); Guo-Hall's first or second
/// subiteration deletes it.
const SIMPLE: u8 = 1;
const DELETED_FIRST: u8 = 2;
const DELETED_SECOND: u8 = 4;

/// The thinning rules of every neighbourhood, indexed by [`neighbour_bits`]: the tests on the
/// 8 neighbours are evaluated once per pattern instead of once per visit.
static RULES: LazyLock<[u8; 256]> = LazyLock::new(|| {
    std::array::from_fn(|code| {
        let n = std::array::from_fn(|k| code >> k & 1 == 1);
        let bit = |set: bool, b: u8| if set { b } else { 0 };
        bit(crossing_number(&n) == 1, SIMPLE)
            | bit(guo_hall_deletes(&n, Subiteration::First), DELETED_FIRST)
            | bit(guo_hall_deletes(&n, Subiteration::Second), DELETED_SECOND)
    })
});

/// [`neighbours`] packed into a byte, bit `k` for neighbour `k`. Away from the border the 8
/// pixels are read straight from the three rows.
fn neighbour_bits(mask: &Mask, x: usize, y: usize) -> u8 {
    let w = mask.width();
    if x == 0 || y == 0 || x + 1 >= w || y + 1 >= mask.height() {
        let n = neighbours(mask, x, y);
        return (0..8).map(|k| (n[k] as u8) << k).sum();
    }
    let d = mask.data();
    let (up, mid, down) =
        (&d[(y - 1) * w + x - 1..][..3], &d[y * w + x - 1..][..3], &d[(y + 1) * w + x - 1..][..3]);
    let n = [up[1], up[2], mid[2], down[2], down[1], down[0], mid[0], up[0]];
    (0..8).map(|k| (n[k] as u8) << k).sum()
}

/// The 8 neighbours of `(x, y)` clockwise from north: `[N, NE, E, SE, S, SW, W, NW]`
/// (Guo-Hall's p2..p9); outside the image they are unset.
fn neighbours(mask: &Mask, x: usize, y: usize) -> [bool; 8] {
    const CLOCKWISE: [(isize, isize); 8] =
        [(0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1)];
    let (x, y) = (x as isize, y as isize);
    CLOCKWISE.map(|(dx, dy)| mask.get_signed(x + dx, y + dy) == Some(&true))
}

/// Number of 8-connected groups of set neighbours (Guo-Hall's C(P), equal to Yokoi's
/// 8-connectivity number). A set pixel with crossing number 1 is simple: deleting it changes
/// neither the foreground's 8-connectivity nor the background's 4-connectivity locally.
fn crossing_number(n: &[bool; 8]) -> u32 {
    // Each unset edge neighbour followed (clockwise) by a set pixel starts one group.
    (0..4)
        .map(|i| {
            let k = 2 * i;
            (!n[k] && (n[k + 1] || n[(k + 2) % 8])) as u32
        })
        .sum()
}

/// Whether Guo-Hall A1 deletes a set pixel with neighbours `n` in subiteration `sub`.
fn guo_hall_deletes(n: &[bool; 8], sub: Subiteration) -> bool {
    let [p2, p3, p4, p5, p6, p7, p8, p9] = *n;
    let pairs = |a: [bool; 4], b: [bool; 4]| (0..4).filter(|&i| a[i] || b[i]).count();
    // N(P): the fewer of the two ways of pairing neighbours; 2..=3 keeps end points (1) and
    // avoids eating into the middle of a thick region.
    let n1 = pairs([p9, p3, p5, p7], [p2, p4, p6, p8]);
    let n2 = pairs([p2, p4, p6, p8], [p3, p5, p7, p9]);
    let n_p = n1.min(n2);
    // The subiteration condition alternates which side of a stroke may be peeled, so a
    // 2-px-thick line loses one side, not both at once.
    let m = match sub {
        Subiteration::First => (p6 || p7 || !p9) && p8,
        Subiteration::Second => (p2 || p3 || !p5) && p4,
    };
    crossing_number(n) == 1 && (2..=3).contains(&n_p) && !m
}

/// Sequential cleanup: deletes one pixel of every full 2x2 block, preferring a simple one.
/// Blocks are visited by their lower-right pixel in raster order (`live` lists the set pixels
/// in raster order). Deleting never creates a block, so one pass leaves none. Returns the
/// deleted pixels and the number of blocks that had no simple pixel (a curve was cut there).
fn remove_2x2_blocks(mask: &mut Mask, live: &[(usize, usize)]) -> (Vec<(usize, usize)>, usize) {
    let mut forced = 0;
    let mut removed = Vec::new();
    for &(x, y) in live {
        if x == 0 || y == 0 {
            continue;
        }
        let block = [(x - 1, y - 1), (x, y - 1), (x - 1, y), (x, y)];
        if !block.iter().all(|&p| mask[p]) {
            continue;
        }
        let simple = block
            .iter()
            .copied()
            .find(|&(bx, by)| RULES[neighbour_bits(mask, bx, by) as usize] & SIMPLE != 0);
        let victim = simple.unwrap_or_else(|| {
            forced += 1;
            block[0]
        });
        mask[victim] = false;
        removed.push(victim);
    }
    (removed, forced)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::{label_components, Connectivity};
    use crate::test_support::mask_from;
    use proptest::prelude::*;

    fn has_2x2_block(m: &Mask) -> bool {
        (1..m.height()).any(|y| {
            (1..m.width()).any(|x| m[(x - 1, y - 1)] && m[(x, y - 1)] && m[(x - 1, y)] && m[(x, y)])
        })
    }

    fn is_subset(a: &Mask, b: &Mask) -> bool {
        a.data().iter().zip(b.data()).all(|(&p, &q)| !p || q)
    }

    #[test]
    fn neighbour_bits_pack_the_neighbours_inside_and_on_the_border() {
        // Every pattern around the centre of a 3x3 mask (the border path) and of a 5x5 mask
        // (the interior path) packs to its own code, bit k for neighbour k.
        const CLOCKWISE: [(usize, usize); 8] =
            [(1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 1), (0, 0)];
        for code in 0..256usize {
            let small = Mask::from_fn(3, 3, |x, y| {
                CLOCKWISE.iter().position(|&p| p == (x, y)).is_some_and(|k| code >> k & 1 == 1)
            });
            let large = small.uncrop(1, 1, 5, 5, false);
            assert_eq!(neighbour_bits(&small, 1, 1) as usize, code);
            assert_eq!(neighbour_bits(&large, 2, 2) as usize, code);
            let n = neighbours(&large, 2, 2);
            assert_eq!(RULES[code] & SIMPLE != 0, crossing_number(&n) == 1);
        }
        // A pixel in the corner has five neighbours outside the image: unset.
        assert_eq!(neighbour_bits(&Mask::new(2, 2, true), 0, 0), 0b0001_1100);
    }

    #[test]
    fn thick_bar_thins_to_middle_line() {
        // 30x7 bar at rows 2..9 of a 34x11 image: middle row 5.
        let bar = Mask::from_fn(34, 11, |x, y| (2..32).contains(&x) && (2..9).contains(&y));
        let s = thin(&bar);
        assert!(is_subset(&s, &bar));
        assert!(!has_2x2_block(&s));
        assert_eq!(label_components(&s, Connectivity::Eight).count(), 1);
        // Away from the ends (where short spurs run to the corners) each column has one pixel.
        for x in 8..26 {
            let rows: Vec<usize> = (0..11).filter(|&y| s[(x, y)]).collect();
            assert_eq!(rows.len(), 1, "column {x}: {rows:?}");
            assert!(rows[0].abs_diff(5) <= 1, "column {x}: {rows:?}");
        }
    }

    #[test]
    fn filled_rectangle_skeleton_is_connected() {
        let rect = Mask::from_fn(20, 14, |x, y| (1..19).contains(&x) && (1..13).contains(&y));
        let s = thin(&rect);
        assert!(s.count() > 0);
        assert!(!has_2x2_block(&s));
        assert_eq!(label_components(&s, Connectivity::Eight).count(), 1);
    }

    #[test]
    fn rectangle_touching_the_border() {
        let full = Mask::new(9, 6, true);
        let s = thin(&full);
        assert!(s.count() > 0);
        assert!(!has_2x2_block(&s));
        assert_eq!(label_components(&s, Connectivity::Eight).count(), 1);
    }

    #[test]
    fn thin_lines_are_unchanged() {
        let horizontal = mask_from(&[".......", ".#####.", "......."]);
        let vertical = mask_from(&["...", ".#.", ".#.", ".#.", "..."]);
        let diagonal = Mask::from_fn(6, 6, |x, y| x == y);
        let anti_diagonal = Mask::from_fn(5, 5, |x, y| x + y == 4);
        let on_border = mask_from(&["####"]);
        for m in [horizontal, vertical, diagonal, anti_diagonal, on_border] {
            assert_eq!(thin(&m), m);
        }
    }

    #[test]
    fn tiny_shapes() {
        assert_eq!(thin(&Mask::new(0, 0, false)).len(), 0);
        assert_eq!(thin(&Mask::new(3, 0, true)).len(), 0);
        assert_eq!(thin(&Mask::new(1, 1, true)), Mask::new(1, 1, true));
        let square = thin(&Mask::new(2, 2, true));
        assert_eq!(square.count(), 1);
    }

    #[test]
    fn crossing_diagonals_lose_their_2x2_block() {
        // Two 1-px diagonals crossing between pixels: the only block without a simple pixel.
        let x = Mask::from_fn(6, 6, |x, y| x == y || x + y == 5);
        let (s, forced) = thin_counting_forced(&x);
        assert_eq!(forced, 1);
        assert!(!has_2x2_block(&s));
        assert!(is_subset(&s, &x));
        assert_eq!(s.count(), x.count() - 1);
    }

    /// Random blobs: unions of rectangles and discs, plus salt noise for degenerate shapes.
    fn arb_blobs() -> impl Strategy<Value = Mask> {
        let shape = (0usize..16, 0usize..16, 0usize..8, 0usize..8, any::<bool>());
        (1usize..16, 1usize..16, proptest::collection::vec(shape, 0..4), 0.0f64..0.4, any::<u64>())
            .prop_map(|(w, h, shapes, noise, seed)| {
                let mut rng = seed | 1;
                Mask::from_fn(w, h, |x, y| {
                    // xorshift: cheap deterministic noise from the seed.
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    let salt = (rng % 1000) as f64 / 1000.0 < noise;
                    salt || shapes.iter().any(|&(cx, cy, a, b, disc)| {
                        let (dx, dy) = (x.abs_diff(cx), y.abs_diff(cy));
                        if disc {
                            dx * dx + dy * dy <= a * a
                        } else {
                            dx <= a && dy <= b
                        }
                    })
                })
            })
    }

    /// `thin` as it was before 2026-12-25: every round of Guo-Hall starts from every set
    /// pixel. The rounds after the first now start from the cleanup's removals only.
    fn thin_reference(mask: &Mask) -> Mask {
        let mut out = mask.clone();
        loop {
            guo_hall(&mut out, None);
            let live = set_pixels(&out);
            if remove_2x2_blocks(&mut out, &live).0.is_empty() {
                return out;
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        #[test]
        fn later_rounds_from_the_removals_thin_as_the_full_rounds(m in arb_blobs()) {
            prop_assert_eq!(thin(&m), thin_reference(&m));
        }

        /// Dense random masks: Guo-Hall leaves many 2x2 blocks in them, so the cleanup
        /// removes pixels and further rounds run (the blobs above rarely need them).
        #[test]
        fn later_rounds_agree_on_dense_random_masks(
            (w, h, bits) in (2usize..24, 2usize..24).prop_flat_map(|(w, h)| (
                Just(w), Just(h), proptest::collection::vec(proptest::bool::weighted(0.6), w * h),
            ))
        ) {
            let m = Mask::from_vec(w, h, bits);
            prop_assert_eq!(thin(&m), thin_reference(&m));
        }

        #[test]
        fn thinning_properties(m in arb_blobs()) {
            let (s, forced) = thin_counting_forced(&m);
            prop_assert!(is_subset(&s, &m));
            prop_assert!(!has_2x2_block(&s));
            prop_assert_eq!(thin(&s), s.clone(), "thinning is idempotent");
            // Topology holds unless the cleanup had to cut crossing diagonals (module docs).
            if forced == 0 {
                let input = label_components(&m, Connectivity::Eight);
                let output = label_components(&s, Connectivity::Eight);
                prop_assert_eq!(output.count(), input.count());
                // Every input component keeps at least one pixel, so each holds exactly one
                // output component.
                let mut kept = vec![false; input.count()];
                for (&l, &set) in input.labels.data().iter().zip(s.data()) {
                    if set {
                        kept[l as usize - 1] = true;
                    }
                }
                prop_assert!(kept.iter().all(|&k| k));
            }
        }
    }
}
