//! Sensor adaptation by moment matching: the raw features of frames from another sensor are
//! moved, column by column, onto the training frames' mean and standard deviation before the
//! model's own scaler sees them.
//!
//! `x -> mean_s + std_s * (x - mean_t) / std_t`, with the source moments (`_s`) from the
//! training rows and the target moments (`_t`) from *unlabeled* frames of the sensor the
//! model meets. It is the diagonal case of CORAL (Sun, Feng & Saenko, "Return of
//! frustratingly easy domain adaptation", AAAI 2016, which matches full covariances), and
//! the per-domain standardisation of AdaBN (Li et al., 2016) without a network. Why it is
//! here (2026-12-22, `docs/robustness.md`): a sensor that keeps less fabric texture shifts
//! every LBP bin, so a model trained on clean stereo frames reads noisy frames' LBP as one
//! class; aligning the columns' first two moments lets the shape that both sensors keep be
//! compared again. No label of the target frames is read.

use serde::{Deserialize, Serialize};

use crate::classifier::Samples;
use crate::error::{Error, Result};

/// Below this a column's standard deviation counts as zero: the column is constant on the
/// target frames and is sent to the source mean.
const MIN_STD: f64 = 1e-12;

/// Per-column mean and (population) standard deviation of a set of raw feature rows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ColumnMoments {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    /// How many rows they were measured on.
    pub rows: usize,
}

impl ColumnMoments {
    /// The moments of `x`'s columns. Errors ([`Error::Input`]) on fewer than 2 rows or a
    /// non-finite value.
    ///
    /// ```
    /// use clothsort::alignment::ColumnMoments;
    /// use clothsort::classifier::Samples;
    /// let m = ColumnMoments::fit(&Samples::from_rows(&[[1.0, 5.0], [3.0, 5.0]]))?;
    /// assert_eq!((m.mean, m.std), (vec![2.0, 5.0], vec![1.0, 0.0]));
    /// # Ok::<(), clothsort::error::Error>(())
    /// ```
    pub fn fit(x: &Samples) -> Result<ColumnMoments> {
        if x.rows() < 2 {
            return Err(Error::input(format!(
                "sensor adaptation needs at least 2 frames to measure a sensor, given {}",
                x.rows()
            )));
        }
        if x.data().iter().any(|v| !v.is_finite()) {
            return Err(Error::input("sensor adaptation: a feature is NaN or infinite"));
        }
        let n = x.rows() as f64;
        let mut mean = vec![0.0; x.cols()];
        for r in 0..x.rows() {
            for (m, &v) in mean.iter_mut().zip(x.row(r)) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0; x.cols()];
        for r in 0..x.rows() {
            for ((s, &v), &m) in var.iter_mut().zip(x.row(r)).zip(&mean) {
                *s += (v - m) * (v - m);
            }
        }
        let std = var.into_iter().map(|s| (s / n).sqrt()).collect();
        Ok(ColumnMoments { mean, std, rows: x.rows() })
    }

    pub fn n_features(&self) -> usize {
        self.mean.len()
    }
}

/// The map from a target sensor's columns onto the training (source) columns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MomentAlignment {
    pub source: ColumnMoments,
    pub target: ColumnMoments,
}

impl MomentAlignment {
    /// Errors ([`Error::Input`]) when the two were measured on different feature counts.
    pub fn new(source: ColumnMoments, target: ColumnMoments) -> Result<MomentAlignment> {
        if source.n_features() != target.n_features() {
            return Err(Error::input(format!(
                "sensor adaptation: the model has {} features, the target frames {}",
                source.n_features(),
                target.n_features()
            )));
        }
        Ok(MomentAlignment { source, target })
    }

    /// Aligns one raw row in place. Panics on a wrong length.
    ///
    /// ```
    /// use clothsort::alignment::{ColumnMoments, MomentAlignment};
    /// let source = ColumnMoments { mean: vec![0.0, 1.0], std: vec![1.0, 2.0], rows: 10 };
    /// let target = ColumnMoments { mean: vec![5.0, 1.0], std: vec![2.0, 0.0], rows: 10 };
    /// let a = MomentAlignment::new(source, target)?;
    /// let mut row = [7.0, 3.0];
    /// a.align_row(&mut row);
    /// // (7 - 5) / 2 = one target std above the mean -> one source std above its mean;
    /// // a column constant on the target frames goes to the source mean.
    /// assert_eq!(row, [1.0, 1.0]);
    /// # Ok::<(), clothsort::error::Error>(())
    /// ```
    pub fn align_row(&self, row: &mut [f64]) {
        assert_eq!(row.len(), self.source.n_features(), "sensor adaptation: wrong feature count");
        let (s, t) = (&self.source, &self.target);
        for (c, v) in row.iter_mut().enumerate() {
            *v = if t.std[c] < MIN_STD {
                s.mean[c]
            } else {
                s.mean[c] + s.std[c] * (*v - t.mean[c]) / t.std[c]
            };
        }
    }

    /// Every row of `x` aligned. Errors ([`Error::Input`]) on a wrong feature count.
    pub fn align(&self, x: &Samples) -> Result<Samples> {
        if x.cols() != self.source.n_features() {
            return Err(Error::input(format!(
                "sensor adaptation fitted on {} features, given {}",
                self.source.n_features(),
                x.cols()
            )));
        }
        let mut data = x.data().to_vec();
        for row in data.chunks_exact_mut(x.cols().max(1)) {
            self.align_row(row);
        }
        Ok(Samples::new(x.rows(), x.cols(), data))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(r: &[[f64; 2]]) -> Samples {
        Samples::from_rows(r)
    }

    #[test]
    fn moments_are_the_population_ones() {
        // Column 0: 1, 2, 3, 6 -> mean 3, variance (4 + 1 + 0 + 9) / 4 = 3.5.
        let m =
            ColumnMoments::fit(&rows(&[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [6.0, 4.0]])).unwrap();
        assert_eq!(m.mean, vec![3.0, 1.0]);
        assert!((m.std[0] - 3.5f64.sqrt()).abs() < 1e-15);
        assert!((m.std[1] - 3.0f64.sqrt()).abs() < 1e-15, "(1 + 1 + 1 + 9) / 4 = 3");
        assert_eq!(m.rows, 4);
    }

    #[test]
    fn aligned_target_rows_take_the_source_moments() {
        let source = rows(&[[0.0, 10.0], [2.0, 30.0], [4.0, 20.0]]);
        // The target is the source shifted and stretched: alignment must undo it exactly.
        let target = rows(&[[7.0, -1.0], [11.0, 3.0], [15.0, 1.0]]);
        let a = MomentAlignment::new(
            ColumnMoments::fit(&source).unwrap(),
            ColumnMoments::fit(&target).unwrap(),
        )
        .unwrap();
        let aligned = a.align(&target).unwrap();
        for (got, want) in aligned.data().iter().zip(source.data()) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        // Aligning a sensor onto itself changes nothing.
        let same = MomentAlignment::new(a.source.clone(), a.source.clone()).unwrap();
        let back = same.align(&source).unwrap();
        for (got, want) in back.data().iter().zip(source.data()) {
            assert!((got - want).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_inputs_are_refused() {
        assert!(ColumnMoments::fit(&rows(&[[1.0, 2.0]])).is_err(), "one frame");
        assert!(ColumnMoments::fit(&rows(&[[1.0, f64::NAN], [1.0, 2.0]])).is_err());
        let two = ColumnMoments::fit(&rows(&[[1.0, 2.0], [3.0, 4.0]])).unwrap();
        let three = ColumnMoments::fit(&Samples::from_rows(&[[1.0, 2.0, 3.0], [0.0; 3]])).unwrap();
        assert!(MomentAlignment::new(two.clone(), three).is_err());
        let a = MomentAlignment::new(two.clone(), two).unwrap();
        assert!(a.align(&Samples::from_rows(&[[1.0, 2.0, 3.0]])).is_err());
    }
}
