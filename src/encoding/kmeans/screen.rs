//! The seeding's screen for long descriptors: distances between projections onto a few
//! principal axes, cheap lower bounds on the full distances.

use rayon::prelude::*;

use super::distance::GROUP;
use super::rounding::{round_up, RoundingBound};
use super::CHUNK_ROWS;

/// A projection of the rows onto their leading principal axes, whose distances are cheap
/// lower bounds on the full ones (an orthonormal projection never lengthens a vector). For
/// the seeding of long descriptors: a candidate whose projected distance to a row proves it
/// no nearer than the row's closest centre needs no full distance.
///
/// All of it is approximate (a sampled principal basis, f32 arithmetic), and all of it is
/// bounded: `scale` bounds how much the stored basis can lengthen a vector, `error` how far a
/// stored projection can be from the exact projection of its row. A poor basis only prunes
/// less.
pub(super) struct Projection {
    /// Dimensions of a projection.
    pub(super) m: usize,
    /// Per row, its projection (m values).
    pub(super) rows: Vec<f32>,
    /// An upper bound on the largest singular value of the stored basis.
    scale: f64,
    /// An upper bound on the distance between a stored projection and the exact projection
    /// (by the stored basis) of its row minus the stored mean.
    error: f64,
    /// Rounding of the m-dimensional distances between projections.
    bound: RoundingBound,
}

impl Projection {
    /// Descriptors shorter than this are compared in full: projecting saves too little.
    const MIN_DIM: usize = 64;

    /// The projection for `data`, or `None` for short descriptors, or when no few axes carry
    /// most of the variance.
    pub(super) fn new(data: &[f32], dim: usize) -> Option<Projection> {
        use faer::linalg::matmul::matmul;
        use faer::{Accum, Mat, Par, Side};
        let n = data.len() / dim;
        if dim < Self::MIN_DIM || n < 2 {
            return None;
        }
        // The principal axes of an evenly spread sample of rows.
        let sample: Vec<&[f32]> = data.chunks_exact(dim).step_by(n.div_ceil(2048)).collect();
        let mut mean = vec![0f64; dim];
        for row in &sample {
            for (m, &v) in mean.iter_mut().zip(*row) {
                *m += f64::from(v);
            }
        }
        for m in &mut mean {
            *m /= sample.len() as f64;
        }
        let centred =
            Mat::<f64>::from_fn(sample.len(), dim, |r, c| f64::from(sample[r][c]) - mean[c]);
        let mut covariance = Mat::<f64>::zeros(dim, dim);
        matmul(&mut covariance, Accum::Replace, centred.transpose(), &centred, 1.0, Par::Seq);
        let eigen = covariance.self_adjoint_eigen(Side::Lower).ok()?;
        let (values, axes) = (eigen.S(), eigen.U());
        // Eigenvalues ascend: the leading axes are the last columns.
        let total: f64 = (0..dim).map(|i| values[i].max(0.0)).sum();
        let most = (dim / 4) / GROUP * GROUP;
        let m = (1..=most / GROUP)
            .map(|blocks| blocks * GROUP)
            .find(|&m| (dim - m..dim).map(|i| values[i].max(0.0)).sum::<f64>() >= 0.9 * total)?;
        let basis: Vec<f32> =
            (0..m).flat_map(|a| (0..dim).map(move |i| axes[(i, dim - 1 - a)] as f32)).collect();
        // Gershgorin: the largest eigenvalue of B Bᵀ is at most its largest absolute row sum.
        let gram = |a: usize, b: usize| -> f64 {
            let (x, y) = (&basis[a * dim..(a + 1) * dim], &basis[b * dim..(b + 1) * dim]);
            x.iter().zip(y).map(|(&p, &q)| f64::from(p) * f64::from(q)).sum()
        };
        let widest =
            (0..m).map(|a| (0..m).map(|b| gram(a, b).abs()).sum::<f64>()).fold(0.0, f64::max);
        let scale = (widest * (1.0 + 1e-9)).sqrt();
        let row_norm = (0..m).map(|a| gram(a, a)).fold(0f64, f64::max).sqrt() * (1.0 + 1e-9);
        // Each stored value is an f32 sum of dim products of the centred row (itself rounded,
        // by at most 2^-24 of each value) with a basis row: within (dim + 2) roundings of
        // |the basis row| |centred row| (Cauchy-Schwarz).
        let unit = f64::from(f32::EPSILON) / 2.0;
        let gamma = (dim + 2) as f64 * unit / (1.0 - (dim + 2) as f64 * unit);
        let per_length = (m as f64).sqrt() * gamma * row_norm + scale * unit;
        let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
        // The basis by columns, so that a row's projection accumulates m values at once.
        let columns: Vec<f32> = (0..dim)
            .flat_map(|i| (0..m).map(move |a| (i, a)))
            .map(|(i, a)| basis[a * dim + i])
            .collect();
        let mut rows = vec![0f32; n * m];
        let error = rows
            .par_chunks_mut(CHUNK_ROWS * m)
            .zip(data.par_chunks(CHUNK_ROWS * dim))
            .map(|(projected, rows)| {
                let mut error = 0f64;
                let mut centred = vec![0f32; dim];
                for (p, row) in projected.chunks_exact_mut(m).zip(rows.chunks_exact(dim)) {
                    for ((c, &v), &mu) in centred.iter_mut().zip(row).zip(&mean) {
                        *c = v - mu;
                    }
                    p.fill(0.0);
                    for (&c, column) in centred.iter().zip(columns.chunks_exact(m)) {
                        for (p, &b) in p.iter_mut().zip(column) {
                            *p += b * c;
                        }
                    }
                    let length = centred.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt();
                    error = error.max(length * (1.0 + 1e-6) * per_length);
                }
                error
            })
            .reduce(|| 0.0, f64::max);
        // Huge values could overflow a projection: then compare in full.
        if !(error.is_finite() && rows.iter().all(|v| v.is_finite())) {
            return None;
        }
        Some(Projection { m, rows, scale, error: error + 1e-30, bound: RoundingBound::new(m) })
    }

    pub(super) fn row(&self, i: usize) -> &[f32] {
        &self.rows[i * self.m..(i + 1) * self.m]
    }

    /// A value t such that a row whose computed squared distance to its nearest centre was
    /// `closest` (or more) cannot be as near to a candidate whose computed projected squared
    /// distance to it exceeds t.
    pub(super) fn threshold(&self, outer: &RoundingBound, closest: f32) -> f32 {
        // The exact distance must reach upper(closest) for a computed distance >= closest;
        // the projected distances of exact vectors are at most `scale` times the full, and
        // each stored projection is within `error` of the exact one.
        let needed = self.scale * outer.upper(closest) + 2.0 * self.error;
        let squared = needed * needed * (1.0 + self.bound.rel) + self.bound.abs;
        round_up(squared * (1.0 + 1e-12))
    }
}
