//! B-spline surface stage: the global least-squares cubic B-spline fit of the height map and
//! its six maps, GPU twin of `kernels_ref::bspline_surface::BSplineSurface::fit_weighted`
//! followed by `.maps(pixel_mm)`.
//!
//! The GPU computes what touches every pixel (the projection `By^T Z Bx`, the EM re-imputation
//! of pixels without data, the evaluation of the maps); the banded Cholesky solves of the
//! separable normal equations run on the host in f64 with the CPU's own code
//! (`kernels_ref::bspline_surface::SeparableSolver`). A fit therefore reads back
//! `1 + fill_iterations` projections of `ncy x ncx` values (a few tens of KB) and uploads as
//! many control grids; the image and the maps stay on the device.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use super::host::to_words;
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::bspline_surface::{AxisBasis, SeparableSolver, SurfaceMaps, SurfaceParams};
use kernels_ref::grid::{Grid, Mask};

/// The shader's uniform block (`Params` in shaders/bspline_surface.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct SurfaceUniform {
    width: u32,
    height: u32,
    ncx: u32,
    ncy: u32,
    padding: [u32; 4],
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", SurfaceUniform {
    width, height, ncx, ncy,
});

/// One pixel of an axis basis (`AxisEntry` in the shader): first control, the four weights
/// as `value_hi + value_lo` with `value_hi` of 12 significant bits (for exact products in the
/// projection), and their derivatives per mm and per mm^2.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct AxisEntry {
    first: u32,
    padding: [u32; 3],
    value_hi: [f32; 4],
    value_lo: [f32; 4],
    d1: [f32; 4],
    d2: [f32; 4],
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(axis_entry_layout: SHADER, "pr_xbasis", AxisEntry {
    first, value_hi, value_lo, d1, d2,
});

const SHADER: Shader = wgsl_shader!("bspline_surface");
/// Every entry point has 16 x 16 workgroups.
const TILE: usize = 16;

/// The fitted surface's maps on the device, row-major `width x height` f32 each, in mm
/// (derivatives per mm), as `SurfaceMaps` holds them on the host.
#[allow(dead_code)] // width and height are for the stages chained after this one
pub(crate) struct SurfaceBuffers {
    pub width: usize,
    pub height: usize,
    pub z: DeviceBuffer,
    pub zx: DeviceBuffer,
    pub zy: DeviceBuffer,
    pub zxx: DeviceBuffer,
    pub zxy: DeviceBuffer,
    pub zyy: DeviceBuffer,
}

/// An axis basis on the device: per-pixel entries and, per control, the pixels it covers.
struct DeviceAxis {
    entries: DeviceBuffer,
    ranges: DeviceBuffer,
}

/// The least-squares B-spline surface of `height` (mm) with weight 0 where `has_data` is
/// false, and its maps at `pixel_mm` mm per pixel: `BSplineSurface::fit_weighted(height,
/// has_data, p)` then `.maps(pixel_mm)`. `None` exactly where the CPU fit is `None` (an
/// image too small for the spacing). Values at pixels without data must be finite (they
/// seed the re-imputation), as on the CPU.
pub fn fit(
    engine: &GpuEngine,
    height: &Grid<f32>,
    has_data: &Mask,
    p: &SurfaceParams,
    pixel_mm: f64,
) -> Result<Option<SurfaceMaps>> {
    if !height.same_shape(has_data) {
        return Err(Error::input(format!(
            "has_data is {}x{} but the height map is {}x{}",
            has_data.width(),
            has_data.height(),
            height.width(),
            height.height()
        )));
    }
    let (w, h) = (height.width(), height.height());
    check_params(p, pixel_mm)?;
    if SeparableSolver::new(w, h, p.control_spacing_px).is_none() {
        return Ok(None);
    }
    let z = engine.upload(height.data())?;
    let mask = to_words(has_data.data());
    let mask = engine.upload(&mask)?;
    let Some(maps) = fit_on_device(engine, &z, &mask, w, h, p, pixel_mm)? else {
        return Ok(None);
    };
    let mut rec = engine.record("bspline_surface maps");
    let reads = [&maps.z, &maps.zx, &maps.zy, &maps.zxx, &maps.zxy, &maps.zyy]
        .map(|buffer| rec.read(buffer));
    let back = rec.finish()?;
    let [z, zx, zy, zxx, zxy, zyy] = reads;
    let grid = |k: Result<usize>| -> Result<Grid<f32>> { Ok(Grid::from_vec(w, h, back.f32(k?))) };
    Ok(Some(SurfaceMaps {
        z: grid(z)?,
        zx: grid(zx)?,
        zy: grid(zy)?,
        zxx: grid(zxx)?,
        zxy: grid(zxy)?,
        zyy: grid(zyy)?,
    }))
}

/// Fits the surface to a height map on the device (`width * height_px` f32, mm) with
/// `has_data` (one u32 per pixel, 0 = no data) and evaluates its six maps on the device.
///
/// Comes back to the host mid-way, so it takes no recording: it submits and waits
/// `1 + fill_iterations` times (each time reading back one projection, solving the normal
/// equations in f64 and uploading the controls), then submits the evaluation of the maps
/// without waiting. Later recordings on this engine see the maps filled.
pub(crate) fn fit_on_device(
    engine: &GpuEngine,
    height: &DeviceBuffer,
    has_data: &DeviceBuffer,
    width: usize,
    height_px: usize,
    p: &SurfaceParams,
    pixel_mm: f64,
) -> Result<Option<SurfaceBuffers>> {
    check_params(p, pixel_mm)?;
    let pixels = width.checked_mul(height_px).filter(|&n| n <= u32::MAX as usize / 4);
    let pixels = pixels.ok_or_else(|| {
        Error::limits(format!("image of {width} x {height_px} pixels is too large"))
    })?;
    for (name, buffer) in [("height", height), ("has_data", has_data)] {
        if buffer.len() != (pixels * 4) as u64 {
            return Err(Error::input(format!(
                "{name} buffer has {} bytes, expected {width} x {height_px} x 4",
                buffer.len()
            )));
        }
    }
    let Some(solver) = SeparableSolver::new(width, height_px, p.control_spacing_px) else {
        return Ok(None);
    };
    let passes = FitPasses::new(engine, solver.x_basis(), solver.y_basis(), pixel_mm)?;

    // The first fit: T = By^T Z Bx of the image as it is, pixels without data included.
    let mut rec = engine.record("bspline_surface projection");
    passes.record_projection(&mut rec, height)?;
    let k = rec.read(&passes.projection)?;
    let mut t = projection_f64(&rec.finish()?.f32(k));
    let mut controls = solver.solve(&t);

    // EM rounds: pixels without data take the current fit; the projection is linear in
    // the image, so only the change is projected and added to T (as the CPU does).
    if p.fill_iterations > 0 {
        let current = engine.storage((pixels * 4) as u64)?;
        let delta = engine.storage((pixels * 4) as u64)?;
        let missing = engine.storage(4)?;
        let impute = engine.pipeline(&SHADER, "impute")?;
        for round in 0..p.fill_iterations {
            let uploaded = engine.upload(&controls_f32(&controls))?;
            let mut rec = engine.record("bspline_surface fill");
            if round == 0 {
                rec.copy(height, &current);
            }
            rec.clear(&missing);
            passes.record_control_rows(&mut rec, &uploaded)?;
            let bindings = [
                has_data,
                &passes.y_axis.entries,
                &passes.control_rows,
                &current,
                &delta,
                &missing,
            ];
            rec.dispatch(&impute, Some(&passes.uniform), &bindings, groups(width, height_px))?;
            passes.record_projection(&mut rec, &delta)?;
            let (kt, km) = (rec.read(&passes.projection)?, rec.read(&missing)?);
            let back = rec.finish()?;
            if back.u32(km)[0] == 0 {
                break; // every pixel has data: the CPU runs no round either
            }
            for (t, d) in t.iter_mut().zip(projection_f64(&back.f32(kt))) {
                *t += d;
            }
            controls = solver.solve(&t);
        }
    }

    // The maps of the final controls, left on the device.
    let uploaded = engine.upload(&controls_f32(&controls))?;
    let bytes = (pixels * 4) as u64;
    let out = SurfaceBuffers {
        width,
        height: height_px,
        z: engine.storage(bytes)?,
        zx: engine.storage(bytes)?,
        zy: engine.storage(bytes)?,
        zxx: engine.storage(bytes)?,
        zxy: engine.storage(bytes)?,
        zyy: engine.storage(bytes)?,
    };
    let mut rec = engine.record("bspline_surface maps");
    passes.record_control_rows(&mut rec, &uploaded)?;
    let bindings = [
        &passes.y_axis.entries,
        &passes.control_rows,
        &out.z,
        &out.zx,
        &out.zy,
        &out.zxx,
        &out.zxy,
        &out.zyy,
    ];
    let eval_maps = engine.pipeline(&SHADER, "eval_maps")?;
    rec.dispatch(&eval_maps, Some(&passes.uniform), &bindings, groups(width, height_px))?;
    rec.submit()?;
    Ok(Some(out))
}

/// Fails with [`Error::Limits`] when an `a x b` grid needs more 16 x 16 workgroups in a
/// dimension than one dispatch has.
fn check_surface_groups(engine: &GpuEngine, a: usize, b: usize) -> Result<()> {
    let max = engine.limits.max_compute_workgroups_per_dimension as usize;
    if a.div_ceil(TILE) > max || b.div_ceil(TILE) > max {
        return Err(Error::limits(format!(
            "a {a} x {b} grid exceeds one GPU dispatch ({} a side)",
            max * TILE
        )));
    }
    Ok(())
}

/// Workgroups covering an `a x b` grid.
fn groups(a: usize, b: usize) -> [u32; 3] {
    [a.div_ceil(TILE) as u32, b.div_ceil(TILE) as u32, 1]
}

/// The pipelines and device buffers of one fit's projection and evaluation passes.
struct FitPasses {
    uniform: SurfaceUniform,
    x_axis: DeviceAxis,
    y_axis: DeviceAxis,
    /// `height x ncx` (hi, lo) pairs: each image row projected on the x basis.
    rows: DeviceBuffer,
    /// `ncy x ncx` (hi, lo) pairs: the projection.
    projection: DeviceBuffer,
    /// `ncy x width` vec4: each control row's value, d/dx, d2/dx2 at every pixel column.
    control_rows: DeviceBuffer,
    project_rows: wgpu::ComputePipeline,
    project_cols: wgpu::ComputePipeline,
    eval_rows: wgpu::ComputePipeline,
}

impl FitPasses {
    fn new(engine: &GpuEngine, bx: &AxisBasis, by: &AxisBasis, pixel_mm: f64) -> Result<FitPasses> {
        let (width, height, ncx, ncy) = (bx.len(), by.len(), bx.controls(), by.controls());
        for (a, b) in [(ncx, height), (width, ncy), (width, height), (ncx, ncy)] {
            check_surface_groups(engine, a, b)?;
        }
        Ok(FitPasses {
            uniform: SurfaceUniform {
                width: width as u32,
                height: height as u32,
                ncx: ncx as u32,
                ncy: ncy as u32,
                padding: [0; 4],
            },
            x_axis: DeviceAxis::upload(engine, bx, pixel_mm)?,
            y_axis: DeviceAxis::upload(engine, by, pixel_mm)?,
            rows: engine.storage((height * ncx * 8) as u64)?,
            projection: engine.storage((ncy * ncx * 8) as u64)?,
            control_rows: engine.storage((ncy * width * 16) as u64)?,
            project_rows: engine.pipeline(&SHADER, "project_rows")?,
            project_cols: engine.pipeline(&SHADER, "project_cols")?,
            eval_rows: engine.pipeline(&SHADER, "eval_rows")?,
        })
    }

    /// Records `projection = By^T image Bx`.
    fn record_projection(&self, rec: &mut Recording<'_>, image: &DeviceBuffer) -> Result<()> {
        let u = &self.uniform;
        let (h, ncx, ncy) = (u.height as usize, u.ncx as usize, u.ncy as usize);
        let x = &self.x_axis;
        rec.dispatch(
            &self.project_rows,
            Some(u),
            &[image, &x.entries, &x.ranges, &self.rows],
            groups(ncx, h),
        )?;
        let y = &self.y_axis;
        let bindings = [&self.rows, &y.entries, &y.ranges, &self.projection];
        rec.dispatch(&self.project_cols, Some(u), &bindings, groups(ncx, ncy))?;
        Ok(())
    }

    /// Records `control_rows` of `controls` (`ncy x ncx` (hi, lo) f32 pairs).
    fn record_control_rows(&self, rec: &mut Recording<'_>, controls: &DeviceBuffer) -> Result<()> {
        let u = &self.uniform;
        let bindings = [controls, &self.x_axis.entries, &self.control_rows];
        rec.dispatch(&self.eval_rows, Some(u), &bindings, groups(u.width as usize, u.ncy as usize))
    }
}

impl DeviceAxis {
    /// The basis in f32, derivatives per mm (`pixel_mm` mm per pixel), and per control the
    /// pixels `[begin, end)` whose four controls include it (`first` is non-decreasing).
    fn upload(engine: &GpuEngine, axis: &AxisBasis, pixel_mm: f64) -> Result<DeviceAxis> {
        let (s1, s2) = (1.0 / pixel_mm, 1.0 / (pixel_mm * pixel_mm));
        let f32s = |v: &[f64; 4], s: f64| v.map(|b| (b * s) as f32);
        let entries: Vec<AxisEntry> = (0..axis.len())
            .map(|i| AxisEntry {
                first: axis.first()[i] as u32,
                padding: [0; 3],
                value_hi: axis.values()[i].map(high_bits),
                value_lo: axis.values()[i].map(|b| (b - high_bits(b) as f64) as f32),
                d1: f32s(&axis.first_derivatives()[i], s1),
                d2: f32s(&axis.second_derivatives()[i], s2),
            })
            .collect();
        let first = axis.first();
        let ranges: Vec<[u32; 2]> = (0..axis.controls())
            .map(|k| {
                let begin = first.partition_point(|&f| f + 3 < k);
                let end = first.partition_point(|&f| f <= k);
                [begin as u32, end as u32]
            })
            .collect();
        Ok(DeviceAxis { entries: engine.upload(&entries)?, ranges: engine.upload(&ranges)? })
    }
}

/// `v` rounded to f32 and cut to its 12 leading significant bits (the shader's `high_bits`).
fn high_bits(v: f64) -> f32 {
    f32::from_bits((v as f32).to_bits() & 0xffff_f000)
}

/// A projection read back as (hi, lo) f32 pairs, summed in f64.
fn projection_f64(pairs: &[f32]) -> Vec<f64> {
    pairs.chunks_exact(2).map(|p| p[0] as f64 + p[1] as f64).collect()
}

/// The controls as (hi, lo) f32 pairs.
fn controls_f32(controls: &[f64]) -> Vec<[f32; 2]> {
    controls.iter().map(|&c| [c as f32, (c - c as f32 as f64) as f32]).collect()
}

/// Valid surface parameters and a pixel size that is a positive number.
fn check_params(p: &SurfaceParams, pixel_mm: f64) -> Result<()> {
    p.validate().map_err(Error::parameter)?;
    if !(pixel_mm.is_finite() && pixel_mm > 0.0) {
        return Err(Error::parameter(format!(
            "pixel_mm must be a positive number, got {pixel_mm}"
        )));
    }
    Ok(())
}
