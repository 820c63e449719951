//! Tests of the GP classifier: fitting and prediction ([`fit`]), results recorded before the
//! reused factorisations ([`recorded`]) and the Laplace approximation's matrices against
//! dense formulas ([`laplace`]).

mod fit;
mod laplace;
mod recorded;

use kernels_ref::rng::SplitMix64;

use super::GpClassifier;
use crate::classifier::{Classifier, Samples};

/// `per_class` points uniform within `spread` of each of `centres`.
fn blobs(centres: &[[f64; 2]], per_class: usize, spread: f64, seed: u64) -> (Samples, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for (c, centre) in centres.iter().enumerate() {
        for _ in 0..per_class {
            rows.push([
                centre[0] + spread * (2.0 * rng.next_f64() - 1.0),
                centre[1] + spread * (2.0 * rng.next_f64() - 1.0),
            ]);
            labels.push(c);
        }
    }
    (Samples::from_rows(&rows), labels)
}

const CENTRES: [[f64; 2]; 3] = [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];

fn accuracy(gp: &GpClassifier, x: &Samples, y: &[usize]) -> f64 {
    let right = (0..x.rows()).filter(|&i| gp.predict(x.row(i)) == y[i]).count();
    right as f64 / y.len() as f64
}
