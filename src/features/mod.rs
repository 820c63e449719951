//! A frame's features: the stage list ([`STAGES`], with the names of `timings_ms`), what a
//! frame gives ([`FrameFeatures`]), and two executors of the one list: [`cpu`] on the
//! `kernels_ref` stages and [`gpu`] on the engine, picked per frame by a [`Backend`].
//!
//! depth -> height map -> B-spline surface -> curvatures -> shape index -> majority filter ->
//! LBP (-> FINDDD) -> ridge levels -> ridges -> contours -> TSD -> BSP.

mod backend;
pub mod cpu;
pub mod gpu;
mod stages;
mod window;

pub use backend::{on_pool_thread, Backend, BackendChoice};
pub use cpu::{dense_features, extract_features, topology_features, DenseFeatures};
pub(crate) use stages::Timer;
pub use stages::{Stage, STAGES};

use crate::camera::UsedCamera;
use crate::error::Result;
use crate::io::{read_depth_from, read_mask_from, DepthReadOptions, Source};
use crate::params::CheckedParams;
use kernels_ref::bspline_surface::SurfaceMaps;
use kernels_ref::finddd::FINDDD_DIMS;
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::HeightMap;
use std::path::Path;

/// Smallest frame side the pipeline accepts: a B-spline fit and a 3-level pyramid need room.
pub const MIN_SIDE: usize = 16;

/// The global feature blocks of one frame (the BSP descriptors are local and kept apart).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Blocks {
    pub si: Vec<f32>,
    pub lbp: Vec<f32>,
    pub tsd: Vec<f32>,
}

/// What one frame gives, plus the intermediate maps when asked for.
#[derive(Clone, Debug)]
pub struct FrameFeatures {
    pub width: usize,
    pub height: usize,
    /// The intrinsics the frame was computed with, and where they came from.
    pub camera: UsedCamera,
    pub pixel_mm: f64,
    pub heights: HeightMap,
    pub blocks: Blocks,
    /// BSP descriptors, 25 values each.
    pub bsp: Vec<[f32; 25]>,
    /// FINDDD descriptors of the baseline, [`FINDDD_DIMS`] values each.
    pub finddd: Vec<[f32; FINDDD_DIMS]>,
    /// Whether the FINDDD stage ran ([`CheckedParams::computes_finddd`]); when not,
    /// `finddd` is empty.
    pub finddd_computed: bool,
    pub ridge_pixels: usize,
    pub contour_pixels: usize,
    pub tsd_pairs: usize,
    /// Where the stages ran: "cpu" or "gpu".
    pub backend: &'static str,
    /// (stage, milliseconds): every stage of [`STAGES`], in order, on both backends. Stages
    /// the GPU runs in one submission share its time: the first has it, the others read 0.
    pub timings_ms: Vec<(&'static str, f64)>,
    /// What the frame sent to and read from the GPU (`None` on the CPU backend).
    pub gpu_traffic: Option<crate::gpu::GpuTraffic>,
    /// Device time of the frame's compute passes by stage, when the engine times passes
    /// ([`crate::gpu::GpuEngine::set_pass_timing`]); `None` otherwise and on the CPU.
    pub gpu_pass_times: Option<crate::gpu::GpuPassTimes>,
    pub maps: Option<Maps>,
}

/// Intermediate maps, for `--maps` and the visualisations.
#[derive(Clone, Debug)]
pub struct Maps {
    pub surface: SurfaceMaps,
    pub shape_index: Grid<f32>,
    /// Majority-filtered classes, 0 = none.
    pub classes: Grid<u8>,
    pub ridges: Mask,
    pub contours: Mask,
}

/// Reads a depth file (and its mask) and runs every stage on it on `backend`; errors name the
/// file.
pub fn features_of_files(
    backend: &Backend,
    depth: &Path,
    mask: Option<&Path>,
    read: &DepthReadOptions,
    params: &CheckedParams,
    keep_maps: bool,
) -> Result<FrameFeatures> {
    let mask = mask.map(Source::File);
    features_of(backend, &Source::File(depth), mask.as_ref(), read, params, keep_maps)
}

/// [`features_of_files`] of files or of their bytes in memory; errors name the depth
/// source.
pub fn features_of(
    backend: &Backend,
    depth: &Source<'_>,
    mask: Option<&Source<'_>>,
    read: &DepthReadOptions,
    params: &CheckedParams,
    keep_maps: bool,
) -> Result<FrameFeatures> {
    let z = read_depth_from(depth, read)?;
    let labels = match mask {
        Some(m) => Some(read_mask_from(m, z.width(), z.height(), read.max_pixels)?),
        None => None,
    };
    let features = backend.extract_features(&z, labels.as_ref(), params, keep_maps);
    features.map_err(|e| e.in_file(depth.name()))
}
