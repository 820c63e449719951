//! GPU engine: the stages of `kernels_ref` as wgpu compute shaders (`shaders/*.wgsl`), each
//! tested against its CPU twin in tests/gpu_conformance/.
//!
//! The API is flat: [`GpuEngine`] (in `engine.rs`) owns the device, pipelines and buffers,
//! and each stage is free functions in its module, named alike: `run` (or the stage's own
//! verb) on host data, `record*` into a caller's recording, e.g. [`shape_index::run`] and
//! `shape_index::record_in`. No stage adds methods to the engine (a test checks).
//!
//! Runs on any Vulkan adapter wgpu finds, lavapipe (Mesa's CPU driver) included. Stages take
//! and return [`DeviceBuffer`]s recorded into one command buffer, so a frame's maps stay on
//! the device between stages and only features come back. The whole frame on the engine is
//! the GPU executor in `src/features/gpu.rs`.

pub mod bof;
pub mod bsp;
pub mod bspline_surface;
mod buffers;
pub mod contours;
pub mod distance_transform;
mod engine;
pub mod finddd;
pub mod height_map;
mod host;
pub mod lbp;
pub mod llc;
pub mod majority_filter;
mod pass_timing;
pub mod pyramid;
pub mod ridges;
pub mod shape_index;
pub mod svm_kernel;
pub mod thinning;
mod traffic;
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
pub use pass_timing::{GpuPassTimes, PassTime};
pub use shape_index::{DerivativeMaps, ShapeIndexMaps};
pub use svm_kernel::GpuSupportVectors;
pub use traffic::GpuTraffic;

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

#[cfg(test)]
mod tests {
    /// The engine's methods live in `engine.rs` alone; a stage is its module's functions.
    #[test]
    fn no_stage_adds_methods_to_the_engine() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/gpu");
        let mut offenders = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let text = std::fs::read_to_string(&path).unwrap();
            if name != "engine.rs"
                && text.lines().any(|l| l.trim_start().starts_with("impl GpuEngine"))
            {
                offenders.push(name);
            }
        }
        assert!(offenders.is_empty(), "impl GpuEngine outside engine.rs: {offenders:?}");
        let engine = std::fs::read_to_string(dir.join("engine.rs")).unwrap();
        assert!(engine.contains("impl GpuEngine"), "the check reads the sources");
    }
}
