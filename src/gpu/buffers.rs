//! Device buffers taken from and returned to a pool, and the recording of dispatches into one
//! command buffer with their read-backs.
//!
//! Stages keep their inputs and outputs on the device as [`DeviceBuffer`]s and chain them; only
//! what a [`Recording`] reads comes back to the host. Dropping a `DeviceBuffer` returns it to
//! the pool, so the next frame of the same size allocates nothing.

use super::engine::GpuEngine;
use super::pass_timing::{PendingPasses, PASSES_PER_SET};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Free buffers by (size class, usage).
#[derive(Default)]
pub(crate) struct BufferPool {
    free: Mutex<HashMap<(u64, wgpu::BufferUsages), Vec<wgpu::Buffer>>>,
}

/// Free buffers kept per class; more are destroyed on return.
const MAX_FREE_PER_CLASS: usize = 24;
/// Sizes below this share one class.
const MIN_CLASS_BYTES: u64 = 4096;

impl BufferPool {
    pub(crate) const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
        .union(wgpu::BufferUsages::COPY_SRC)
        .union(wgpu::BufferUsages::COPY_DST);
    pub(crate) const READ_BACK: wgpu::BufferUsages =
        wgpu::BufferUsages::MAP_READ.union(wgpu::BufferUsages::COPY_DST);
    const UNIFORM: wgpu::BufferUsages =
        wgpu::BufferUsages::UNIFORM.union(wgpu::BufferUsages::COPY_DST);

    /// Sizes round up to a power of two (at most twice the request, never above `max`), so
    /// frames of similar sizes share buffers.
    fn class_of(bytes: u64, max: u64) -> u64 {
        bytes.max(MIN_CLASS_BYTES).next_power_of_two().min(max.max(4) / 4 * 4)
    }

    pub(crate) fn take(
        self: &Arc<Self>,
        device: &wgpu::Device,
        bytes: u64,
        max: u64,
        usage: wgpu::BufferUsages,
    ) -> Result<DeviceBuffer> {
        let class = Self::class_of(bytes, max);
        let reused = self.lock().get_mut(&(class, usage)).and_then(Vec::pop);
        let buffer = match reused {
            Some(buffer) => buffer,
            None => {
                let scope = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
                let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("clothsort pool"),
                    size: class,
                    usage,
                    mapped_at_creation: false,
                });
                if let Some(error) = pollster::block_on(scope.pop()) {
                    return Err(Error::limits(format!(
                        "the GPU has no memory left for a buffer of {class} bytes: {error}"
                    )));
                }
                buffer
            }
        };
        let pooled =
            PooledBuffer { buffer: Some(buffer), len: bytes, usage, pool: Arc::clone(self) };
        Ok(DeviceBuffer { shared: Arc::new(pooled) })
    }

    fn give_back(&self, buffer: wgpu::Buffer, usage: wgpu::BufferUsages) {
        let mut free = self.lock();
        let list = free.entry((buffer.size(), usage)).or_default();
        if list.len() < MAX_FREE_PER_CLASS {
            list.push(buffer);
        }
    }

    /// Buffers currently free in the pool.
    pub(crate) fn free_count(&self) -> usize {
        self.lock().values().map(Vec::len).sum()
    }

    fn lock(
        &self,
    ) -> std::sync::MutexGuard<'_, HashMap<(u64, wgpu::BufferUsages), Vec<wgpu::Buffer>>> {
        self.free.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// A buffer on the device of `len` meaningful bytes. Clones share it; it goes back to the pool
/// when the last clone is dropped. A [`Recording`] keeps a clone of every buffer it binds
/// until it is submitted, so a stage may drop its inputs right after recording: the pool
/// cannot hand them out (and a `write_buffer` overwrite them) before the GPU has read them.
#[derive(Clone)]
pub struct DeviceBuffer {
    shared: Arc<PooledBuffer>,
}

struct PooledBuffer {
    buffer: Option<wgpu::Buffer>,
    len: u64,
    usage: wgpu::BufferUsages,
    pool: Arc<BufferPool>,
}

impl DeviceBuffer {
    pub(crate) fn raw(&self) -> &wgpu::Buffer {
        self.shared.buffer.as_ref().expect("a DeviceBuffer holds its buffer until dropped")
    }

    /// Meaningful bytes (the buffer itself may be larger).
    pub fn len(&self) -> u64 {
        self.shared.len
    }

    /// True when it holds no bytes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `len` rounded up to 4 bytes, at least 4: what bindings and copies cover.
    pub(crate) fn padded_len(&self) -> u64 {
        self.len().div_ceil(4).max(1) * 4
    }

    fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: self.raw(),
            offset: 0,
            size: wgpu::BufferSize::new(self.padded_len()),
        })
    }
}

impl Drop for PooledBuffer {
    fn drop(&mut self) {
        if let Some(buffer) = self.buffer.take() {
            self.pool.give_back(buffer, self.usage);
        }
    }
}

impl std::fmt::Debug for DeviceBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DeviceBuffer({} bytes)", self.len())
    }
}

/// Dispatches recorded into one command buffer, and the buffers to read back after it ran.
pub(crate) struct Recording<'e> {
    engine: &'e GpuEngine,
    label: &'static str,
    encoder: wgpu::CommandEncoder,
    /// Every buffer the recorded commands use (uniform blocks included), alive until
    /// submission so that the pool cannot reuse one the GPU has still to read.
    in_use: Vec<DeviceBuffer>,
    reads: Vec<(DeviceBuffer, u64)>,
    /// With pass timing on: the query sets the passes write their timestamps to, and how
    /// many passes wrote.
    timestamps: Option<(Vec<wgpu::QuerySet>, u32)>,
}

impl<'e> Recording<'e> {
    pub(crate) fn new(engine: &'e GpuEngine, label: &'static str) -> Self {
        let encoder = engine
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
        let timestamps = engine.pass_timing().then(|| (Vec::new(), 0));
        Recording { engine, label, encoder, in_use: Vec::new(), reads: Vec::new(), timestamps }
    }

    /// Records one dispatch of `pipeline` over `workgroups`. Bindings follow the shader's
    /// group 0 in order: the uniform block `params` at binding 0 when given, then `storage`.
    pub(crate) fn dispatch<P: bytemuck::Pod>(
        &mut self,
        pipeline: &wgpu::ComputePipeline,
        params: Option<&P>,
        storage: &[&DeviceBuffer],
        workgroups: [u32; 3],
    ) -> Result<()> {
        let engine = self.engine;
        let uniform = match params {
            Some(p) => {
                let bytes = bytemuck::bytes_of(p);
                let buffer = engine.pool.take(
                    &engine.device,
                    bytes.len() as u64,
                    engine.limits.max_uniform_buffer_binding_size,
                    BufferPool::UNIFORM,
                )?;
                engine.queue.write_buffer(buffer.raw(), 0, bytes);
                engine.traffic.upload(bytes.len());
                Some(buffer)
            }
            None => None,
        };
        let entries: Vec<wgpu::BindGroupEntry> = uniform
            .iter()
            .chain(storage.iter().copied())
            .enumerate()
            .map(|(binding, buffer)| wgpu::BindGroupEntry {
                binding: binding as u32,
                resource: buffer.binding(),
            })
            .collect();
        let bind_group = engine.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.label),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        // With timing on, pass k writes timestamps 2k and 2k + 1 of its set.
        let timestamp_writes = self.timestamps.as_mut().map(|(sets, passes)| {
            let slot = *passes % PASSES_PER_SET;
            if slot == 0 {
                sets.push(engine.device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some(self.label),
                    ty: wgpu::QueryType::Timestamp,
                    count: 2 * PASSES_PER_SET,
                }));
            }
            *passes += 1;
            (sets.len() - 1, slot)
        });
        {
            let timestamp_writes = timestamp_writes.map(|(set, slot)| {
                let sets = &self.timestamps.as_ref().expect("timing is on").0;
                wgpu::ComputePassTimestampWrites {
                    query_set: &sets[set],
                    beginning_of_pass_write_index: Some(2 * slot),
                    end_of_pass_write_index: Some(2 * slot + 1),
                }
            });
            let mut pass = self.encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(self.label),
                timestamp_writes,
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(workgroups[0], workgroups[1], workgroups[2]);
        }
        engine.traffic.dispatch();
        self.in_use.extend(uniform);
        self.in_use.extend(storage.iter().map(|&b| b.clone()));
        Ok(())
    }

    /// Zero-fills `buffer` (its padded length) before the dispatches recorded after this.
    pub(crate) fn clear(&mut self, buffer: &DeviceBuffer) {
        self.encoder.clear_buffer(buffer.raw(), 0, Some(buffer.padded_len()));
        self.in_use.push(buffer.clone());
    }

    /// Copies `src` (its padded length) into `dst` at this point of the recording.
    pub(crate) fn copy(&mut self, src: &DeviceBuffer, dst: &DeviceBuffer) {
        self.encoder.copy_buffer_to_buffer(src.raw(), 0, dst.raw(), 0, src.padded_len());
        self.in_use.extend([src.clone(), dst.clone()]);
    }

    /// Reads `buffer` back after everything recorded so far; the bytes are
    /// [`ReadBack::bytes`]`(k)` for the `k`-th call.
    pub(crate) fn read(&mut self, buffer: &DeviceBuffer) -> Result<usize> {
        let engine = self.engine;
        let size = buffer.padded_len();
        let staging = engine.pool.take(
            &engine.device,
            size,
            engine.limits.max_buffer_size,
            BufferPool::READ_BACK,
        )?;
        self.encoder.copy_buffer_to_buffer(buffer.raw(), 0, staging.raw(), 0, size);
        self.in_use.push(buffer.clone());
        self.reads.push((staging, buffer.len()));
        Ok(self.reads.len() - 1)
    }

    /// Resolves the passes' timestamps into mappable buffers at the end of the recording.
    fn resolve_timestamps(&mut self) -> Result<Option<PendingPasses>> {
        let engine = self.engine;
        let Some((sets, passes)) = self.timestamps.take().filter(|(_, passes)| *passes > 0) else {
            return Ok(None);
        };
        let mut staging = Vec::with_capacity(sets.len());
        for (k, set) in sets.iter().enumerate() {
            let queries = 2 * (passes - k as u32 * PASSES_PER_SET).min(PASSES_PER_SET);
            let bytes = u64::from(queries) * 8;
            let resolved = engine.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("clothsort timestamps"),
                size: bytes,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            self.encoder.resolve_query_set(set, 0..queries, &resolved, 0);
            let copy = engine.pool.take(
                &engine.device,
                bytes,
                engine.limits.max_buffer_size,
                BufferPool::READ_BACK,
            )?;
            self.encoder.copy_buffer_to_buffer(&resolved, 0, copy.raw(), 0, bytes);
            staging.push(copy);
        }
        Ok(Some(PendingPasses { label: self.label, passes, staging }))
    }

    /// Submits the recording without waiting: the device works while the host goes on.
    pub(crate) fn submit(mut self) -> Result<Submitted<'e>> {
        let engine = self.engine;
        let timed = self.resolve_timestamps()?;
        if engine.fault_after.as_ref().is_some_and(|f| f.trips()) {
            return Err(Error::device(format!(
                "GPU device {} lost (injected by CLOTHSORT_GPU_FAULT_AFTER) at the {} dispatches",
                engine.adapter_name(),
                self.label
            )));
        }
        let scope = engine.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let index = engine.queue.submit([self.encoder.finish()]);
        engine.traffic.submission();
        if let Some(error) = pollster::block_on(scope.pop()) {
            return Err(Error::device(format!(
                "GPU {} rejected the {} dispatches: {error}",
                engine.adapter_name(),
                self.label
            )));
        }
        // Later writes to these buffers are queued after this submission: safe to reuse.
        drop(self.in_use);
        if let Some(timed) = timed {
            engine.passes_submitted(timed);
        }
        Ok(Submitted { engine, index, reads: self.reads })
    }

    /// Submits, waits, and returns what was read.
    pub(crate) fn finish(self) -> Result<ReadBack> {
        self.submit()?.wait()
    }
}

/// A submitted recording whose read-backs are not yet on the host.
pub(crate) struct Submitted<'e> {
    engine: &'e GpuEngine,
    index: wgpu::SubmissionIndex,
    reads: Vec<(DeviceBuffer, u64)>,
}

impl Submitted<'_> {
    /// Waits for this submission (not later ones) and copies its read-backs to the host.
    pub(crate) fn wait(self) -> Result<ReadBack> {
        let engine = self.engine;
        let (sender, receiver) = std::sync::mpsc::channel();
        for (k, (staging, len)) in self.reads.iter().enumerate() {
            let sender = sender.clone();
            let padded = len.div_ceil(4).max(1) * 4;
            staging.raw().slice(..padded).map_async(wgpu::MapMode::Read, move |result| {
                // The receiver outlives the poll below; a failed send cannot happen.
                let _ = sender.send((k, result));
            });
        }
        drop(sender);
        engine.traffic.round_trip(self.reads.iter().map(|(_, len)| len).sum());
        engine
            .device
            .poll(wgpu::PollType::Wait { submission_index: Some(self.index), timeout: None })
            .map_err(|e| {
                Error::device(format!("GPU device {} failed: {e}", engine.adapter_name()))
            })?;
        for _ in 0..self.reads.len() {
            let (_, result) =
                receiver.recv().map_err(|_| Error::device("GPU read-back was never answered"))?;
            result.map_err(|e| Error::device(format!("cannot map GPU buffer for reading: {e}")))?;
        }
        let mut out = Vec::with_capacity(self.reads.len());
        for (staging, len) in &self.reads {
            let bytes = {
                let view =
                    staging.raw().slice(..len.div_ceil(4).max(1) * 4).get_mapped_range().map_err(
                        |e| Error::device(format!("cannot read mapped GPU buffer: {e}")),
                    )?;
                view[..*len as usize].to_vec()
            };
            staging.raw().unmap();
            out.push(bytes);
        }
        Ok(ReadBack { bytes: out })
    }
}

/// The host copies of a recording's read-backs, in the order they were asked for.
pub(crate) struct ReadBack {
    bytes: Vec<Vec<u8>>,
}

impl ReadBack {
    /// Read-back `k` as f32 values.
    pub(crate) fn f32(&self, k: usize) -> Vec<f32> {
        self.bytes[k]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    }

    /// Read-back `k` as u32 values.
    pub(crate) fn u32(&self, k: usize) -> Vec<u32> {
        self.bytes[k]
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    }
}
