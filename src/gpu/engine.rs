//! The wgpu device, its limits, a cache of compute pipelines built from `shaders/*.wgsl` and a
//! pool of device buffers reused across frames.

use super::buffers::{BufferPool, DeviceBuffer, Recording};
use super::pass_timing::{pass_time, GpuPassTimes, PendingPasses};
use super::traffic::{GpuTraffic, TrafficCounters};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// One WGSL file of `shaders/`, named like its `kernels_ref` twin.
#[derive(Clone, Copy, Debug)]
pub struct Shader {
    /// The stage name, also the file name without `.wgsl`.
    pub name: &'static str,
    /// The WGSL text, part of the binary.
    pub source: &'static str,
}

/// The [`Shader`] `shaders/<name>.wgsl` with its `#import`s resolved (by build.rs), its text
/// included at compile time.
macro_rules! wgsl_shader {
    ($name:literal) => {
        $crate::gpu::Shader {
            name: $name,
            source: include_str!(concat!(env!("OUT_DIR"), "/shaders/", $name, ".wgsl")),
        }
    };
}
pub(crate) use wgsl_shader;

include!(concat!(env!("OUT_DIR"), "/shaders.rs"));

/// One wgpu device and queue with the pipelines built on it so far and its buffer pool.
///
/// Creating it costs ~50 ms on lavapipe (device creation); each pipeline is built once, on
/// first use, and reused by every later call. `GpuEngine` is `Sync`: threads may share one
/// and submit work side by side, which lets the GPU run one frame while the CPU prepares the
/// next.
pub struct GpuEngine {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) limits: wgpu::Limits,
    adapter_name: String,
    device_type: wgpu::DeviceType,
    pipelines: Mutex<HashMap<(&'static str, &'static str), wgpu::ComputePipeline>>,
    pub(crate) pool: Arc<BufferPool>,
    /// Upper bound on the pixels a per-pixel stage sends in one dispatch (a multiple of 4).
    pub(crate) max_chunk_pixels: usize,
    /// Fault injection for tests of what a failing device does to its callers: with
    /// `CLOTHSORT_GPU_FAULT_AFTER=N` in the environment, submissions after the first `N`
    /// fail with [`Error::Device`] as a lost device would. Unset: `None`, never fails.
    pub(crate) fault_after: Option<FaultAfter>,
    /// Dispatches, submissions, round trips and bytes each way, for a frame's profile.
    pub(crate) traffic: TrafficCounters,
    /// Whether the device was opened with `TIMESTAMP_QUERY`.
    has_timestamps: bool,
    /// Whether recordings time their passes ([`GpuEngine::set_pass_timing`]).
    pass_timing: AtomicBool,
    /// Recordings submitted with timestamps not yet read, and the times read so far.
    pending_passes: Mutex<Vec<PendingPasses>>,
    pass_totals: Mutex<GpuPassTimes>,
}

/// Counts submissions down to the injected fault (see [`GpuEngine::fault_after`]).
#[derive(Debug)]
pub(crate) struct FaultAfter {
    left: std::sync::atomic::AtomicUsize,
}

impl FaultAfter {
    /// From `CLOTHSORT_GPU_FAULT_AFTER`, when it holds a number.
    fn from_env() -> Option<FaultAfter> {
        let n = std::env::var("CLOTHSORT_GPU_FAULT_AFTER").ok()?.trim().parse().ok()?;
        Some(FaultAfter { left: std::sync::atomic::AtomicUsize::new(n) })
    }

    /// Whether this submission is past the allowed ones.
    pub(crate) fn trips(&self) -> bool {
        use std::sync::atomic::Ordering;
        self.left.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1)).is_err()
    }
}

impl GpuEngine {
    /// Opens the first adapter wgpu finds (honouring `WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and
    /// the other `WGPU_*` variables) and a device with all of that adapter's limits.
    ///
    /// Fails with [`Error::Device`] when there is no usable adapter (no Vulkan driver: install
    /// `mesa-vulkan-drivers` for lavapipe, or use the CPU path).
    pub fn new() -> Result<GpuEngine> {
        pollster::block_on(async { Self::open(Self::adapter().await?).await })
    }

    /// [`GpuEngine::new`] on a hardware adapter only: a software renderer (lavapipe) is an
    /// [`Error::Device`] that names it, found before a device is opened on it (which costs
    /// tens of ms on lavapipe), so `--backend auto` settles on the CPU sooner.
    pub fn new_hardware() -> Result<GpuEngine> {
        pollster::block_on(async {
            let adapter = Self::adapter().await?;
            let info = adapter.get_info();
            if info.device_type == wgpu::DeviceType::Cpu {
                return Err(Error::device(format!(
                    "the GPU adapter {} is a software renderer, slower than the CPU backend; \
                     `backend` gpu uses it anyway",
                    info.name
                )));
            }
            Self::open(adapter).await
        })
    }

    async fn adapter() -> Result<wgpu::Adapter> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                // Real limits, not bucketed ones: nothing untrusted sees them.
                ..Default::default()
            })
            .await
            .map_err(|e| {
                Error::device(format!(
                    "no GPU adapter found ({e}); install a Vulkan driver or use the CPU path"
                ))
            })
    }

    async fn open(adapter: wgpu::Adapter) -> Result<GpuEngine> {
        let info = adapter.get_info();
        // All of the adapter's limits: the defaults (128 MiB bindings, 8 storage buffers per
        // stage) are lower than what most adapters offer and than what the stages need.
        let limits = adapter.limits();
        // Timestamps cost nothing until a pass asks for them, so take them where offered.
        let timestamps = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("clothsort"),
                required_features: timestamps,
                required_limits: limits.clone(),
                ..Default::default()
            })
            .await
            .map_err(|e| Error::device(format!("cannot open GPU device {}: {e}", info.name)))?;
        let max_chunk_pixels = chunk_pixels_for(&limits);
        Ok(GpuEngine {
            device,
            queue,
            limits,
            adapter_name: info.name,
            device_type: info.device_type,
            pipelines: Mutex::new(HashMap::new()),
            pool: Arc::new(BufferPool::default()),
            max_chunk_pixels,
            fault_after: FaultAfter::from_env(),
            traffic: TrafficCounters::default(),
            has_timestamps: !timestamps.is_empty(),
            pass_timing: AtomicBool::new(false),
            pending_passes: Mutex::new(Vec::new()),
            pass_totals: Mutex::new(GpuPassTimes::default()),
        })
    }

    /// Turns the timing of every compute pass on or off (see [`GpuPassTimes`]); returns
    /// whether passes are now timed, false when the adapter has no timestamp queries.
    pub fn set_pass_timing(&self, on: bool) -> bool {
        let on = on && self.has_timestamps;
        self.pass_timing.store(on, Ordering::Relaxed);
        on
    }

    pub(crate) fn pass_timing(&self) -> bool {
        self.pass_timing.load(Ordering::Relaxed)
    }

    /// Notes a submitted recording's resolved timestamps, read by [`GpuEngine::pass_times`].
    pub(crate) fn passes_submitted(&self, pending: PendingPasses) {
        lock(&self.pending_passes).push(pending);
    }

    /// Device time of the passes timed so far, by recording label (`None` while timing is
    /// off). Waits for the device to finish what was submitted, then reads the timestamps:
    /// a round trip of its own, not counted in [`GpuEngine::traffic`].
    pub fn pass_times(&self) -> Result<Option<GpuPassTimes>> {
        if !self.pass_timing() {
            return Ok(None);
        }
        let pending = std::mem::take(&mut *lock(&self.pending_passes));
        let (sender, receiver) = std::sync::mpsc::channel();
        let staging = pending.iter().flat_map(|p| &p.staging);
        for buffer in staging.clone() {
            let sender = sender.clone();
            buffer.raw().slice(..buffer.padded_len()).map_async(wgpu::MapMode::Read, move |r| {
                let _ = sender.send(r);
            });
        }
        drop(sender);
        let failed =
            |e: String| Error::device(format!("GPU device {} failed: {e}", self.adapter_name));
        self.device
            .poll(wgpu::PollType::Wait { submission_index: None, timeout: None })
            .map_err(|e| failed(e.to_string()))?;
        for result in receiver {
            result.map_err(|e| failed(format!("cannot map timestamps ({e})")))?;
        }
        let period_ns = self.queue.get_timestamp_period();
        let mut totals = lock(&self.pass_totals);
        for p in &pending {
            let mut ticks = Vec::new();
            for buffer in &p.staging {
                let view = buffer.raw().slice(..buffer.padded_len()).get_mapped_range();
                ticks.extend_from_slice(&view.map_err(|e| failed(e.to_string()))?);
            }
            for buffer in &p.staging {
                buffer.raw().unmap();
            }
            totals.add(p.label, pass_time(&ticks, p.passes, period_ns));
        }
        Ok(Some(totals.clone()))
    }

    /// What the engine has sent to and read from the device since it was opened.
    pub fn traffic(&self) -> GpuTraffic {
        self.traffic.snapshot()
    }

    /// The adapter's name, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)" for lavapipe.
    pub fn adapter_name(&self) -> &str {
        &self.adapter_name
    }

    /// True when the adapter is a software renderer running on the CPU (lavapipe's
    /// llvmpipe): it computes what a GPU does, but no faster than the CPU backend.
    pub fn is_software(&self) -> bool {
        self.device_type == wgpu::DeviceType::Cpu
    }

    /// Buffers free in the engine's pool: after a frame, every buffer it used is back there
    /// for the next one.
    pub fn pooled_buffers(&self) -> usize {
        self.pool.free_count()
    }

    /// The device's limits (those of the adapter).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Caps the pixels per dispatch of per-pixel stages below what the device limits allow
    /// (rounded down to a multiple of 4, at least 4): bounds the GPU memory a call takes, and
    /// lets tests exercise the chunked path on small images.
    pub fn with_max_chunk_pixels(mut self, pixels: usize) -> GpuEngine {
        self.max_chunk_pixels = self.max_chunk_pixels.min((pixels / 4).max(1) * 4);
        self
    }

    /// The compute pipeline of `entry` in `shader`, built on first use. Its bind-group
    /// layouts come from the shader itself (`layout: None`), so they always follow the WGSL.
    pub(crate) fn pipeline(
        &self,
        shader: &Shader,
        entry: &'static str,
    ) -> Result<wgpu::ComputePipeline> {
        let mut cache = self.pipelines.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(pipeline) = cache.get(&(shader.name, entry)) {
            return Ok(pipeline.clone());
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(shader.name),
            source: wgpu::ShaderSource::Wgsl(shader.source.into()),
        });
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(error) = pollster::block_on(scope.pop()) {
            return Err(Error::device(format!(
                "GPU pipeline {}::{entry} rejected by {}: {error}",
                shader.name, self.adapter_name
            )));
        }
        cache.insert((shader.name, entry), pipeline.clone());
        Ok(pipeline)
    }

    /// A storage buffer of at least `bytes` bytes (contents undefined), from the pool.
    /// Fails with [`Error::Limits`] above the adapter's largest storage binding.
    pub(crate) fn storage(&self, bytes: u64) -> Result<DeviceBuffer> {
        let max = self.limits.max_storage_buffer_binding_size.min(self.limits.max_buffer_size);
        if bytes > max {
            return Err(Error::limits(format!(
                "a GPU buffer of {bytes} bytes exceeds {}'s largest storage binding ({max} \
                 bytes); use `backend` cpu for frames this large",
                self.adapter_name
            )));
        }
        self.pool.take(&self.device, bytes, self.limits.max_buffer_size, BufferPool::STORAGE)
    }

    /// A storage buffer holding `data`.
    pub(crate) fn upload<T: bytemuck::Pod>(&self, data: &[T]) -> Result<DeviceBuffer> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let buffer = self.storage(bytes.len() as u64)?;
        if !bytes.is_empty() {
            self.queue.write_buffer(buffer.raw(), 0, bytes);
            self.traffic.upload(bytes.len());
        }
        Ok(buffer)
    }

    /// A zero-filled storage buffer of `bytes` bytes.
    pub(crate) fn zeroed(&self, bytes: u64) -> Result<DeviceBuffer> {
        let buffer = self.storage(bytes)?;
        let mut encoder = self.device.create_command_encoder(&Default::default());
        encoder.clear_buffer(buffer.raw(), 0, Some(buffer.padded_len()));
        self.queue.submit([encoder.finish()]);
        self.traffic.submission();
        Ok(buffer)
    }

    /// Starts recording dispatches into one command buffer.
    pub(crate) fn record(&self, label: &'static str) -> Recording<'_> {
        Recording::new(self, label)
    }

    /// A 2-D dispatch covering `items` invocations of `workgroup_size`-wide workgroups when
    /// one dimension cannot (65535 workgroups at most): `(groups_x, groups_y, row_stride)`
    /// where the shader's item index is `global_id.y * row_stride + global_id.x`.
    pub(crate) fn linear_dispatch(&self, items: usize, workgroup_size: usize) -> [u32; 3] {
        let workgroups = items.div_ceil(workgroup_size).max(1);
        let per_dimension = self.limits.max_compute_workgroups_per_dimension as usize;
        let groups_x = workgroups.min(per_dimension);
        let groups_y = workgroups.div_ceil(groups_x);
        [groups_x as u32, groups_y as u32, (groups_x * workgroup_size) as u32]
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The most pixels of f32 one binding can hold, in whole quads, and not more than one 2-D
/// dispatch of 256-wide workgroups over quads can reach.
fn chunk_pixels_for(limits: &wgpu::Limits) -> usize {
    let binding_bytes = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
    let by_binding = (binding_bytes / 4) as usize;
    let per_dimension = limits.max_compute_workgroups_per_dimension as usize;
    let by_dispatch = per_dimension.saturating_mul(per_dimension).saturating_mul(256 * 4);
    (by_binding.min(by_dispatch) / 4 * 4).max(4)
}
