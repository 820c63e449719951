//! FINDDD stage: normal-orientation descriptors of the regions of a regular grid over the
//! garment, GPU twin of `kernels_ref::finddd::finddd_descriptors`.
//!
//! One workgroup per region sums its 16 cells' soft votes directly (shaders/finddd.wgsl says
//! why this, not f32 summed-area tables); regions with too little garment are skipped on the
//! device and dropped by the host.

use super::buffers::{DeviceBuffer, ReadBack, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::{check_buffer, to_words};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::finddd::{FindddParams, FINDDD_DIMS};
use kernels_ref::grid::{Grid, Mask};

/// The shader's uniform block (`Params` in shaders/finddd.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FindddUniform {
    width: u32,
    height: u32,
    region_px: u32,
    stride_px: u32,
    regions_x: u32,
    first_region: u32,
    region_count: u32,
    row_stride: u32,
    min_garment: u32,
    padding: [u32; 3],
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", FindddUniform {
    width, height, region_px, stride_px, regions_x, first_region, region_count, row_stride,
    min_garment,
});

const SHADER: Shader = wgsl_shader!("finddd");
const DESCRIPTOR_BYTES: u64 = (FINDDD_DIMS * 4) as u64;

#[allow(dead_code)] // first_region and count are for stages chained after this one
/// One dispatch's share of the region grid on the device: regions `first_region ..
/// first_region + count` (grid index `ry * regions_x + rx`).
pub(crate) struct FindddChunk {
    pub first_region: usize,
    pub count: usize,
    /// 208 f32 per region, L1-normalised; zeros for regions below the garment threshold.
    pub descriptors: DeviceBuffer,
    /// Garment pixels per region (u32).
    pub garment_counts: DeviceBuffer,
}

#[allow(dead_code)] // regions_y likewise
/// The stage's outputs on the device: every region of the grid, in chunks that each fit one
/// storage binding. Regions with fewer than `p.min_garment_pixels()` garment pixels are the
/// ones the CPU drops.
pub(crate) struct FindddBuffers {
    pub regions_x: usize,
    pub regions_y: usize,
    pub chunks: Vec<FindddChunk>,
}

/// The read-back slots of a [`FindddBuffers`]: (descriptors, garment counts) per chunk.
pub(crate) struct FindddReads(Vec<(usize, usize)>);

impl FindddBuffers {
    /// Asks `rec` to read every chunk back once it has run.
    pub(crate) fn read(&self, rec: &mut Recording<'_>) -> Result<FindddReads> {
        let slots = self
            .chunks
            .iter()
            .map(|c| Ok((rec.read(&c.descriptors)?, rec.read(&c.garment_counts)?)));
        Ok(FindddReads(slots.collect::<Result<_>>()?))
    }
}

impl FindddReads {
    /// The kept regions' descriptors, in the CPU's order: the regions with enough garment.
    pub(crate) fn descriptors(&self, back: &ReadBack, p: &FindddParams) -> Vec<[f32; FINDDD_DIMS]> {
        let need = p.min_garment_pixels();
        let mut descriptors = Vec::new();
        for &(d, c) in &self.0 {
            let (values, counts) = (back.f32(d), back.u32(c));
            for (k, &count) in counts.iter().enumerate() {
                if count as usize >= need {
                    let mut desc = [0.0f32; FINDDD_DIMS];
                    desc.copy_from_slice(&values[k * FINDDD_DIMS..][..FINDDD_DIMS]);
                    descriptors.push(desc);
                }
            }
        }
        descriptors
    }
}

/// FINDDD descriptors of the kept regions, in the order of
/// `kernels_ref::finddd::finddd_regions`, from the fitted surface's slopes and the garment
/// mask; equal to the CPU twin within 1e-4 relative or 1e-5 absolute per value for regions
/// up to a few hundred pixels (f32 sums of one cell's votes).
///
/// Fails with [`Error::Parameter`] for invalid `p` and [`Error::Input`] for maps of
/// different shapes.
pub fn run(
    engine: &GpuEngine,
    zx: &Grid<f32>,
    zy: &Grid<f32>,
    garment: &Mask,
    p: &FindddParams,
) -> Result<Vec<[f32; FINDDD_DIMS]>> {
    p.validate().map_err(Error::parameter)?;
    if !(zx.same_shape(zy) && zx.same_shape(garment)) {
        return Err(Error::input(format!(
            "FINDDD maps differ in shape: zx {}x{}, zy {}x{}, garment {}x{}",
            zx.width(),
            zx.height(),
            zy.width(),
            zy.height(),
            garment.width(),
            garment.height()
        )));
    }
    let (w, h) = (zx.width(), zx.height());
    if p.regions_along(w) * p.regions_along(h) == 0 {
        return Ok(Vec::new());
    }
    let mask = to_words(garment.data());
    let (zx_dev, zy_dev, mask_dev) =
        (engine.upload(zx.data())?, engine.upload(zy.data())?, engine.upload(&mask)?);
    let mut rec = engine.record("finddd");
    let out = record(engine, &mut rec, &zx_dev, &zy_dev, &mask_dev, w, h, p)?;
    let reads = out.read(&mut rec)?;
    Ok(reads.descriptors(&rec.finish()?, p))
}

/// Records the stage on maps already on the device (`zx`, `zy`: f32, `garment`: u32 per
/// pixel, `width * height` each) and returns every grid region's descriptor and garment
/// count, filled once `rec` has run.
#[allow(clippy::too_many_arguments)]
pub(crate) fn record(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    zx: &DeviceBuffer,
    zy: &DeviceBuffer,
    garment: &DeviceBuffer,
    width: usize,
    height: usize,
    p: &FindddParams,
) -> Result<FindddBuffers> {
    p.validate().map_err(Error::parameter)?;
    let pixels = width
        .checked_mul(height)
        .ok_or_else(|| Error::limits(format!("image of {width} x {height} pixels is too large")))?;
    for (name, buffer) in [("FINDDD zx", zx), ("FINDDD zy", zy), ("FINDDD garment", garment)] {
        check_buffer(name, buffer, pixels)?;
    }
    let (regions_x, regions_y) = (p.regions_along(width), p.regions_along(height));
    let regions = regions_x * regions_y;
    let mut out = FindddBuffers { regions_x, regions_y, chunks: Vec::new() };
    if regions == 0 {
        return Ok(out);
    }
    let pipeline = engine.pipeline(&SHADER, "main")?;
    // Descriptors of one chunk fill at most one binding (and no more f32 values than
    // `max_chunk_pixels`, the engine's memory bound); workgroups at most a 2-D dispatch.
    let binding = engine.limits.max_storage_buffer_binding_size.min(engine.limits.max_buffer_size);
    let per_dimension = engine.limits.max_compute_workgroups_per_dimension as usize;
    let per_chunk = ((binding / DESCRIPTOR_BYTES) as usize)
        .min(engine.max_chunk_pixels / FINDDD_DIMS)
        .min(per_dimension * per_dimension)
        .max(1);
    for first in (0..regions).step_by(per_chunk) {
        let count = per_chunk.min(regions - first);
        let chunk = FindddChunk {
            first_region: first,
            count,
            descriptors: engine.storage(count as u64 * DESCRIPTOR_BYTES)?,
            garment_counts: engine.storage(count as u64 * 4)?,
        };
        let [groups_x, groups_y, row_stride] = engine.linear_dispatch(count, 1);
        let params = FindddUniform {
            width: width as u32,
            height: height as u32,
            region_px: p.region_px as u32,
            stride_px: p.stride_px as u32,
            regions_x: regions_x as u32,
            first_region: first as u32,
            region_count: count as u32,
            row_stride,
            min_garment: p.min_garment_pixels() as u32,
            padding: [0; 3],
        };
        let bindings = [zx, zy, garment, &chunk.descriptors, &chunk.garment_counts];
        rec.dispatch(&pipeline, Some(&params), &bindings, [groups_x, groups_y, 1])?;
        out.chunks.push(chunk);
    }
    Ok(out)
}
