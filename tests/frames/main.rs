//! A frame's features and the generators: analytic surfaces, the real CTU depth maps, the GPU
//! executor against the CPU's, the synthetic garments and piles, pile segmentation.
//!
//! One test binary (each links the crate, wgpu and the rest once); one module per subject.

mod analytic_surfaces;
#[path = "../common/mod.rs"]
mod common;
mod gpu_features;
mod pile;
mod real_data;
mod segment_piles;
mod synth;
