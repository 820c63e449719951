//! Symmetric matrices summed on one triangle: entry `(s, r)` of a sum of outer products is the
//! sum of the same products in the same order as entry `(r, s)` (`x * y == y * x` exactly in
//! IEEE arithmetic), so summing the lower triangle and mirroring it gives the same bits as
//! summing every entry, for about half the work.

/// Copies the lower triangle of `m` onto its upper triangle.
pub(crate) fn mirror_lower<const N: usize>(m: &mut [[f64; N]; N]) {
    for r in 1..N {
        let (upper, lower) = m.split_at_mut(r);
        for (s, row) in upper.iter_mut().enumerate() {
            row[r] = lower[0][s];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lower_triangle_lands_on_the_upper() {
        let mut m = [[1.0, -7.0, -8.0], [2.0, 3.0, -9.0], [4.0, 5.0, 6.0]];
        mirror_lower(&mut m);
        assert_eq!(m, [[1.0, 2.0, 4.0], [2.0, 3.0, 5.0], [4.0, 5.0, 6.0]]);
        let mut one = [[5.0]];
        mirror_lower(&mut one);
        assert_eq!(one, [[5.0]]);
    }
}
