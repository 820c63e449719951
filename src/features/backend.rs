//! Where the per-frame stages run: `--backend auto|gpu|cpu`.
//!
//! `auto` opens the GPU engine when wgpu finds a hardware adapter and otherwise says once, on
//! stderr, that it runs on the CPU. A software adapter (lavapipe's llvmpipe) counts as none
//! for `auto`: it runs the same shaders on the same cores, 3-5x slower than the CPU backend
//! (benches/gpu.rs); `--backend gpu` uses it, which is how CI tests the shaders. `auto` falls
//! back on [`Error::Device`] alone (no adapter at start; a device fault during a frame) and on
//! a frame too large for the adapter's bindings ([`Error::Limits`] from the GPU stages), each
//! time with a note; under `gpu` both are errors, and any other error (bad input) is the
//! frame's on every backend. Either way each frame's `FrameFeatures::backend` says which one
//! computed it.

use super::FrameFeatures;
use crate::error::{Error, Result};
use crate::gpu::GpuEngine;
use crate::params::CheckedParams;
use kernels_ref::grid::Grid;
use std::sync::Arc;

/// Says once per process, on stderr, that `auto` runs on the CPU and why.
fn note_cpu(why: &str) {
    static NOTE: std::sync::Once = std::sync::Once::new();
    NOTE.call_once(|| eprintln!("note: running on the CPU: {why}"));
}

/// The `--backend` option.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// The GPU when a hardware adapter exists, else the CPU.
    #[default]
    Auto,
    /// The GPU; no adapter is an error.
    Gpu,
    /// The CPU reference stages.
    Cpu,
}

/// An opened backend, cheap to clone (threads share one GPU engine).
#[derive(Clone)]
pub struct Backend {
    choice: BackendChoice,
    engine: Option<Arc<GpuEngine>>,
}

impl std::fmt::Debug for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Backend({}, {:?})", self.name(), self.adapter())
    }
}

impl Backend {
    /// Opens `choice`: for `auto` and `gpu`, the GPU engine (device and queue; pipelines are
    /// built on first use and kept).
    pub fn open(choice: BackendChoice) -> Result<Backend> {
        let engine = match choice {
            BackendChoice::Cpu => None,
            BackendChoice::Gpu => Some(Arc::new(GpuEngine::new()?)),
            BackendChoice::Auto => match GpuEngine::new_hardware() {
                Ok(engine) => Some(Arc::new(engine)),
                // The reason alone: falling back is no error at all.
                Err(Error::Device { reason }) => {
                    note_cpu(&reason);
                    None
                }
                Err(e) => return Err(e),
            },
        };
        Ok(Backend { choice, engine })
    }

    /// The CPU reference stages, with no device.
    pub fn cpu() -> Backend {
        Backend { choice: BackendChoice::Cpu, engine: None }
    }

    /// "gpu" or "cpu": where frames run unless one falls back.
    pub fn name(&self) -> &'static str {
        if self.engine.is_some() {
            "gpu"
        } else {
            "cpu"
        }
    }

    /// The GPU adapter's name, `None` on the CPU.
    pub fn adapter(&self) -> Option<&str> {
        self.engine.as_deref().map(GpuEngine::adapter_name)
    }

    /// The GPU engine, when this backend has one.
    pub fn engine(&self) -> Option<&GpuEngine> {
        self.engine.as_deref()
    }

    /// Runs every per-frame stage on this backend (see [`super::cpu::extract_features`]).
    pub fn extract_features(
        &self,
        depth: &Grid<f32>,
        labels: Option<&Grid<u8>>,
        params: &CheckedParams,
        keep_maps: bool,
    ) -> Result<FrameFeatures> {
        on_pool_thread(|| {
            let Some(engine) = self.engine.as_deref() else {
                return super::cpu::extract_features(depth, labels, params, keep_maps);
            };
            match super::gpu::extract_features(engine, depth, labels, params, keep_maps) {
                Err(Error::Limits { reason } | Error::Device { reason })
                    if self.choice == BackendChoice::Auto =>
                {
                    eprintln!("note: frame runs on the CPU: {reason}");
                    super::cpu::extract_features(depth, labels, params, keep_maps)
                }
                other => other,
            }
        })
    }
}

/// Runs `work` on a thread of rayon's pool (at once when called from one). A frame's stages
/// make hundreds of parallel calls; from a thread outside the pool each one hands its job
/// over and sleeps until it is done, which cost the server's workers and the CLI 10-30% of
/// a 640x480 frame on two cores.
pub fn on_pool_thread<R: Send>(work: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| work())
}
