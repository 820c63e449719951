//! Tests of the GP classifier: fitting and prediction ([`fit`]), results recorded before the
//! reused factorisations ([`recorded`]) and the Laplace approximation's matrices against
//! dense formulas ([`laplace`]).

mod fit;
mod laplace;
mod recorded;

/// The blobs of the fitting tests.
const CENTRES: [[f64; 2]; 3] = [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];
