//! GPU engine: the stages of `kernels_ref` as wgpu compute shaders (`shaders/*.wgsl`), each
//! tested against its CPU twin in tests/gpu_conformance/.
//!
//! Runs on any Vulkan adapter wgpu finds, lavapipe (Mesa's CPU driver) included. Stages take
//! and return [`DeviceBuffer`]s recorded into one command buffer, so a frame's maps stay on
//! the device between stages and only features come back. The whole frame on the engine is
//! the GPU executor in `src/features/gpu.rs`.

mod bof;
mod bsp;
mod bspline_surface;
mod buffers;
mod contours;
mod distance_transform;
mod engine;
mod finddd;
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
pub(crate) use bspline_surface::SurfaceBuffers;
pub use buffers::DeviceBuffer;
pub(crate) use buffers::{ReadBack, Recording};
pub use engine::{GpuEngine, Shader, ALL_SHADERS};
pub(crate) use host::to_words;
pub(crate) use lbp::lbp_features_from_counts;
pub use llc::{GpuCodebook, GPU_MAX_NEIGHBOURS};
pub(crate) use majority_filter::si_histogram_from_counts;
pub use majority_filter::MAX_MAJORITY_RADIUS;
pub use shape_index::{DerivativeMaps, ShapeIndexMaps};
pub use svm_kernel::GpuSupportVectors;

/// The engine for a test that needs the GPU: a missing adapter fails the test unless
/// `CLOTHSORT_SKIP_GPU_TESTS=1` says, explicitly, that this machine has none (then `None`,
/// after a note). The README's test command installs lavapipe, so a skip is never silent.
#[doc(hidden)]
pub fn engine_for_tests() -> Option<GpuEngine> {
    match GpuEngine::new() {
        Ok(engine) => Some(engine),
        Err(e) if std::env::var("CLOTHSORT_SKIP_GPU_TESTS").as_deref() == Ok("1") => {
            eprintln!("note: CLOTHSORT_SKIP_GPU_TESTS=1 and no GPU adapter: GPU test skipped: {e}");
            None
        }
        Err(e) => panic!(
            "no GPU adapter ({e}): install mesa-vulkan-drivers (lavapipe), or set \
             CLOTHSORT_SKIP_GPU_TESTS=1 to skip the GPU tests on purpose"
        ),
    }
}
