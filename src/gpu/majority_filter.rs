//! Majority-filter stage: the mode filter of the shape-class map and the SI histogram of the
//! filtered classes, GPU twins of `kernels_ref::majority_filter::majority_filter` (i.e.
//! `kernels_ref::shape_index::filtered_classes`) and `kernels_ref::shape_index::si_histogram`.
//!
//! The filter is exact (integer counts): identical to the CPU at every pixel. It runs as two
//! sliding-window passes over label counts (shaders/majority_filter.wgsl), O(1) per pixel for
//! any radius.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::{check_buffer, to_words};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::shape_index::SI_CLASSES;

/// The largest radius, the one `ShapeIndexParams::validate` allows on every backend.
pub use kernels_ref::shape_index::MAX_MAJORITY_RADIUS;

// The filter's column counts are 8-bit: a window column holds at most 255 pixels.
const _: () = assert!(2 * MAX_MAJORITY_RADIUS < 255);

/// The shader's uniform block (`Params` in shaders/majority_filter.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct MajorityParams {
    width: u32,
    height: u32,
    radius: u32,
    band_y0: u32,
    band_rows: u32,
    items: u32,
    row_stride: u32,
    segment: u32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", MajorityParams {
    width, height, radius, band_y0, band_rows, items, row_stride, segment,
});

const SHADER: Shader = wgsl_shader!("majority_filter");
const WORKGROUP_SIZE: usize = 256;
/// Pixels per filter invocation along its row or column, at least: longer segments for
/// larger radii keep the cost of starting a window (2r + 1 reads) near two reads per pixel.
const MIN_SEGMENT: usize = 32;
/// Pixels per invocation of `si_histogram` (`SI_PIXELS` in the shader).
const SI_PIXELS: usize = 64;
/// Column counts per pixel: sixteen 8-bit counts.
const COLUMN_BYTES: u64 = 16;

/// Mode filter of a class map, identical to `kernels_ref::majority_filter::majority_filter`:
/// every pixel with a label 1..=15 takes the most frequent non-zero label of its
/// `(2 radius + 1)^2` window clipped at the image edges (ties to the lowest label); 0
/// stays 0 and does not vote; labels >= 16 neither vote nor change (the CPU's release
/// behaviour). `radius` 0 is the identity; above [`MAX_MAJORITY_RADIUS`] is an error.
pub fn run(engine: &GpuEngine, classes: &Grid<u8>, radius: usize) -> Result<Grid<u8>> {
    check_radius(radius)?;
    let (w, h) = (classes.width(), classes.height());
    if w == 0 || h == 0 {
        return Ok(classes.clone());
    }
    let labels = to_words(classes.data());
    let input = engine.upload(&labels)?;
    let mut rec = engine.record("majority_filter");
    let out = record(engine, &mut rec, &input, w, h, radius)?;
    let k = rec.read(&out)?;
    let back = rec.finish()?;
    Ok(Grid::from_vec(w, h, back.u32(k).into_iter().map(|c| c as u8).collect()))
}

/// L2-normalised counts of classes 1..9 over garment pixels, equal to
/// `kernels_ref::shape_index::si_histogram` (all zeros when no garment pixel has a class).
/// Pass the filtered classes, as the pipeline does.
pub fn si_histogram(
    engine: &GpuEngine,
    classes: &Grid<u8>,
    garment: &Mask,
) -> Result<[f32; SI_CLASSES]> {
    if !classes.same_shape(garment) {
        return Err(Error::input(format!(
            "garment mask is {}x{} but the class map is {}x{}",
            garment.width(),
            garment.height(),
            classes.width(),
            classes.height()
        )));
    }
    let labels = to_words(classes.data());
    let mask = to_words(garment.data());
    let (labels, mask) = (engine.upload(&labels)?, engine.upload(&mask)?);
    let mut rec = engine.record("si_histogram");
    let counts = record_si_histogram(engine, &mut rec, &labels, &mask, classes.len())?;
    let k = rec.read(&counts)?;
    let back = rec.finish()?;
    Ok(si_histogram_from_counts(&back.u32(k)))
}

/// Records the filter of the `width x height` class map `classes` (one u32 label per
/// pixel) and returns the filtered map (same layout), filled once `rec` has run.
///
/// Its column counts take 16 bytes per pixel (at most one binding; bands beyond).
pub(crate) fn record(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    classes: &DeviceBuffer,
    width: usize,
    height: usize,
    radius: usize,
) -> Result<DeviceBuffer> {
    check_radius(radius)?;
    let pixels = check_pixel_buffer("class map", classes, width, height)?;
    let out = engine.storage((pixels * 4) as u64)?;
    if pixels == 0 {
        return Ok(out);
    }
    if radius == 0 {
        rec.copy(classes, &out);
        return Ok(out);
    }
    // The column counts of as many rows as one binding holds (all of them on most
    // adapters) and `max_chunk_pixels` allows; larger frames are filtered band by band,
    // reusing the buffer.
    let max_binding =
        engine.limits.max_storage_buffer_binding_size.min(engine.limits.max_buffer_size);
    let row_bytes = width as u64 * COLUMN_BYTES;
    let by_chunk = (engine.max_chunk_pixels / width).max(1) as u64;
    let band_rows = (max_binding / row_bytes).min(by_chunk).min(height as u64) as usize;
    if band_rows == 0 {
        return Err(Error::limits(format!(
            "majority filter: a row of {width} pixels needs {row_bytes} bytes of counts, \
             more than {}'s largest storage binding",
            engine.adapter_name()
        )));
    }
    let counts = engine.storage(band_rows as u64 * row_bytes)?;
    let segment = (radius + 1).next_power_of_two().max(MIN_SEGMENT);
    let column_pass = engine.pipeline(&SHADER, "column_counts")?;
    let row_pass = engine.pipeline(&SHADER, "filter_rows")?;
    for band_y0 in (0..height).step_by(band_rows) {
        let band = band_rows.min(height - band_y0);
        let mut params = MajorityParams {
            width: width as u32,
            height: height as u32,
            radius: radius as u32,
            band_y0: band_y0 as u32,
            band_rows: band as u32,
            items: 0,
            row_stride: 0,
            segment: segment as u32,
        };
        let passes: [(&wgpu::ComputePipeline, usize, Vec<&DeviceBuffer>); 2] = [
            (&column_pass, width * band.div_ceil(segment), vec![classes, &counts]),
            (&row_pass, band * width.div_ceil(segment), vec![classes, &counts, &out]),
        ];
        for (pipeline, items, bindings) in passes {
            let [groups_x, groups_y, row_stride] = engine.linear_dispatch(items, WORKGROUP_SIZE);
            params.items = items as u32;
            params.row_stride = row_stride;
            rec.dispatch(pipeline, Some(&params), &bindings, [groups_x, groups_y, 1])?;
        }
    }
    Ok(out)
}

/// Records the class counts (9 u32: classes 1..9) of the `pixels` labels of `classes`
/// where `garment` (one u32 per pixel, non-zero = garment) is set. Normalise them with
/// [`si_histogram_from_counts`].
pub(crate) fn record_si_histogram(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    classes: &DeviceBuffer,
    garment: &DeviceBuffer,
    pixels: usize,
) -> Result<DeviceBuffer> {
    check_pixel_buffer("class map", classes, pixels, 1)?;
    check_pixel_buffer("garment mask", garment, pixels, 1)?;
    let counts = engine.storage((SI_CLASSES * 4) as u64)?;
    rec.clear(&counts);
    if pixels == 0 {
        return Ok(counts);
    }
    let pipeline = engine.pipeline(&SHADER, "si_histogram")?;
    let invocations = pixels.div_ceil(WORKGROUP_SIZE * SI_PIXELS) * WORKGROUP_SIZE;
    let [groups_x, groups_y, row_stride] = engine.linear_dispatch(invocations, WORKGROUP_SIZE);
    let params = MajorityParams {
        width: 0,
        height: 0,
        radius: 0,
        band_y0: 0,
        band_rows: 0,
        items: pixels as u32,
        row_stride,
        segment: 0,
    };
    rec.dispatch(&pipeline, Some(&params), &[classes, garment, &counts], [groups_x, groups_y, 1])?;
    Ok(counts)
}

/// The SI histogram from the 9 class counts of [`GpuEngine::record_si_histogram`]: L2-normalised
/// in f64 exactly as `kernels_ref::shape_index::si_histogram` (all zeros when every count is 0;
/// missing counts count as 0).
pub(crate) fn si_histogram_from_counts(counts: &[u32]) -> [f32; SI_CLASSES] {
    let counts: [f64; SI_CLASSES] =
        std::array::from_fn(|k| counts.get(k).copied().unwrap_or(0) as f64);
    let norm = counts.iter().map(|c| c * c).sum::<f64>().sqrt();
    counts.map(|c| if norm > 0.0 { (c / norm) as f32 } else { 0.0 })
}

fn check_radius(radius: usize) -> Result<()> {
    if radius > MAX_MAJORITY_RADIUS {
        return Err(Error::parameter(format!(
            "shape_index.majority_radius must be at most {MAX_MAJORITY_RADIUS}, got {radius}"
        )));
    }
    Ok(())
}

/// `width * height` after checking that `buffer` holds one u32 per pixel, and that pixel
/// indices fit the shader's u32 arithmetic.
fn check_pixel_buffer(
    what: &str,
    buffer: &DeviceBuffer,
    width: usize,
    height: usize,
) -> Result<usize> {
    let pixels = width
        .checked_mul(height)
        .ok_or_else(|| Error::limits(format!("image of {width} x {height} pixels is too large")))?;
    check_buffer(what, buffer, pixels)?;
    Ok(pixels)
}
