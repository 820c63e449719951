//! clothsort: recognise the category of a garment from one depth map and find where to grasp it.
//!
//! The stages are defined by the CPU reference crate [`kernels_ref`]; this crate reads inputs,
//! runs a frame's stages (`features`), writes results and drives it all from the `clothsort` command line.
pub mod alignment;
pub mod bundled;
pub mod camera;
pub mod classifier;
pub mod cli;
pub mod dataset;
pub mod encoding;
pub mod error;
pub mod eval;
pub mod experiments;
pub mod extract;
pub mod features;
pub mod fusion;
pub mod gpu;
pub mod gpu_check;
pub mod io;
pub mod layers;
pub mod model;
pub mod params;
pub mod plot;
pub mod progress;
pub mod recogniser;
pub mod report;
pub mod robustness;
pub mod scaler;
pub mod serve;
pub mod sorting;
pub mod synth;
pub mod tune;
pub mod viz;
