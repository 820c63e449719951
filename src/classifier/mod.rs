//! Classifiers on fused feature vectors: SVM (libsvm's C-SVC), random forest and GP
//! classification with the Laplace approximation.
//!
//! Every classifier learns from a [`Samples`] matrix and labels `0..n_classes`, and scores one
//! row at a time: one score per class, the highest wins. What a score means depends on the
//! classifier (votes for one-versus-one SVM, decision values for one-versus-rest, the share
//! of trees for a forest, a class probability for a GP); [`Classifier::predict`] only
//! compares them.

pub mod choice;
pub mod forest;
pub mod gp;
mod samples;
pub mod svm;
#[cfg(test)]
mod test_data;

pub use samples::{argmax, check_training_set, Classifier, Samples};
