//! GPU engine: the stages of `kernels_ref` as wgpu compute shaders (`shaders/*.wgsl`), each
//! tested against its CPU twin in tests/gpu_conformance/.
//!
//! Runs on any Vulkan adapter wgpu finds, lavapipe (Mesa's CPU driver) included. Stages take
//! and return [`DeviceBuffer`]s recorded into one command buffer, so a frame's maps stay on
//! the device between stages and only features come back.

mod bof;
mod bsp;
mod bspline_surface;
mod buffers;
mod contours;
mod distance_transform;
mod engine;
mod finddd;
mod frame;
mod height_map;
mod host;
mod lbp;
mod llc;
mod majority_filter;
mod pyramid;
mod ridges;
mod shape_index;
mod svm_kernel;
mod thinning;
#[cfg(test)]
mod wgsl_layout;

pub use bsp::{PatchFit, PatchStatus};
pub use buffers::DeviceBuffer;
pub use engine::{GpuEngine, Shader, ALL_SHADERS};
pub use frame::extract_features;
pub use llc::{GpuCodebook, GPU_MAX_NEIGHBOURS};
pub use majority_filter::MAX_MAJORITY_RADIUS;
pub use shape_index::{DerivativeMaps, ShapeIndexMaps};
pub use svm_kernel::GpuSupportVectors;
