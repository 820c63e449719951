//! The sample matrix and the trait every classifier implements.

use serde::{Deserialize, Serialize};

/// Samples in rows, features in columns, row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Samples {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl Samples {
    /// `data.len()` must be `rows * cols`.
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Samples {
        assert_eq!(data.len(), rows * cols, "Samples::new: {rows} x {cols} != {}", data.len());
        Samples { rows, cols, data }
    }

    /// Stacks equally long rows.
    pub fn from_rows<R: AsRef<[f64]>>(rows: &[R]) -> Samples {
        let cols = rows.first().map_or(0, |r| r.as_ref().len());
        let mut data = Vec::with_capacity(rows.len() * cols);
        for r in rows {
            assert_eq!(r.as_ref().len(), cols, "Samples::from_rows: ragged rows");
            data.extend_from_slice(r.as_ref());
        }
        Samples { rows: rows.len(), cols, data }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    pub fn data(&self) -> &[f64] {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// The rows `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> Samples {
        let mut data = Vec::with_capacity(indices.len() * self.cols);
        for &i in indices {
            data.extend_from_slice(self.row(i));
        }
        Samples { rows: indices.len(), cols: self.cols, data }
    }
}

/// A trained classifier.
pub trait Classifier {
    /// Number of classes it was trained on.
    fn n_classes(&self) -> usize;

    /// One score per class for one sample; larger means more likely.
    fn scores(&self, x: &[f64]) -> Vec<f64>;

    /// The class with the highest score (the lowest index among ties).
    fn predict(&self, x: &[f64]) -> usize {
        argmax(&self.scores(x))
    }
}

/// Index of the largest value, the first among ties; NaN never wins.
pub fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &s) in v.iter().enumerate() {
        if s > v[best] || v[best].is_nan() {
            best = i;
        }
    }
    best
}

/// Checks what every `fit` needs: matching lengths, labels below `n_classes`, every class
/// present, finite features.
pub fn check_training_set(x: &Samples, y: &[usize], n_classes: usize) -> crate::error::Result<()> {
    use crate::error::Error;
    if x.rows() != y.len() {
        return Err(Error::Input {
            reason: format!("{} samples but {} labels", x.rows(), y.len()),
        });
    }
    if n_classes < 2 {
        return Err(Error::Input { reason: format!("need at least 2 classes, got {n_classes}") });
    }
    let mut count = vec![0usize; n_classes];
    for &c in y {
        if c >= n_classes {
            return Err(Error::Input { reason: format!("label {c} >= {n_classes} classes") });
        }
        count[c] += 1;
    }
    if let Some(c) = count.iter().position(|&n| n == 0) {
        return Err(Error::Input { reason: format!("class {c} has no training sample") });
    }
    if x.data().iter().any(|v| !v.is_finite()) {
        return Err(Error::Input { reason: "a feature is NaN or infinite".into() });
    }
    Ok(())
}
