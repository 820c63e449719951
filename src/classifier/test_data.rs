//! Test data and measures shared by the classifiers' tests.

use kernels_ref::rng::SplitMix64;

use super::{Classifier, Samples};

/// `per_class` rows around each of `centres`, each value uniform within `spread` of the
/// centre's, rows grouped by class (labels `0..centres.len()`).
pub(crate) fn blobs<C: AsRef<[f64]>>(
    centres: &[C],
    per_class: usize,
    spread: f64,
    seed: u64,
) -> (Samples, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for (c, centre) in centres.iter().enumerate() {
        for _ in 0..per_class {
            rows.push(
                (centre.as_ref().iter())
                    .map(|&m| m + spread * (2.0 * rng.next_f64() - 1.0))
                    .collect::<Vec<_>>(),
            );
            labels.push(c);
        }
    }
    (Samples::from_rows(&rows), labels)
}

/// The share of the rows of `x` that `classifier` predicts as their label in `y`.
pub(crate) fn accuracy(classifier: &impl Classifier, x: &Samples, y: &[usize]) -> f64 {
    let right = (0..x.rows()).filter(|&i| classifier.predict(x.row(i)) == y[i]).count();
    right as f64 / y.len() as f64
}
