//! The commands and the learning layer: the CLI's outputs and errors, cameras, extraction,
//! reader errors, experiments, robustness, models, LIBSVM conformance, sorting.
//!
//! One test binary (each links the crate, wgpu and the rest once); one module per subject.

mod camera;
mod cli;
#[path = "../common/mod.rs"]
mod common;
mod experiments;
mod extract;
mod io_errors;
mod learn;
mod robustness;
mod sorting;
mod svm_libsvm;
