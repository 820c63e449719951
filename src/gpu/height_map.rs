//! Height-map stage: the height of every pixel above the table plane, GPU twin of
//! `kernels_ref::plane::height_above_plane` (the per-pixel part of
//! `kernels_ref::height_map::height_map`; the plane fit and the nearest-pixel fill stay on the
//! CPU).

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::grid::Grid;
use kernels_ref::plane::{Intrinsics, Plane};

/// The shader's uniform block (`Params` in shaders/height_map.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct HeightParams {
    width: u32,
    height: u32,
    offset_hi: f32,
    offset_lo: f32,
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", HeightParams {
    width, height, offset_hi, offset_lo,
});

const SHADER: Shader = wgsl_shader!("height_map");
/// The shader's workgroup is 16 x 16 pixels.
const TILE: usize = 16;

/// Height (mm) above `plane` of every pixel of `depth` (mm), NaN where the depth is not
/// finite, as `kernels_ref::plane::height_above_plane` computes it in f64.
///
/// Within ~1e-7 relative plus ~3e-8 mm of the CPU (see the shader for how f32 avoids the
/// cancellation of depth against the plane offset).
pub fn height_above_plane(
    engine: &GpuEngine,
    depth: &Grid<f32>,
    plane: &Plane,
    cam: &Intrinsics,
) -> Result<Grid<f32>> {
    let (w, h) = (depth.width(), depth.height());
    if depth.is_empty() {
        check_geometry(plane, cam)?;
        return Ok(Grid::new(w, h, f32::NAN));
    }
    let input = engine.upload(depth.data())?;
    let mut rec = engine.record("height_map");
    let out = record(engine, &mut rec, &input, w, h, plane, cam)?;
    let k = rec.read(&out)?;
    let back = rec.finish()?;
    Ok(Grid::from_vec(w, h, back.f32(k)))
}

/// Records the stage on a depth map already on the device (`width * height` f32, mm,
/// row-major) and returns the height map (f32, NaN where the depth is not finite), filled
/// once `rec` has run.
pub(crate) fn record(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    depth: &DeviceBuffer,
    width: usize,
    height: usize,
    plane: &Plane,
    cam: &Intrinsics,
) -> Result<DeviceBuffer> {
    check_geometry(plane, cam)?;
    let pixels = width
        .checked_mul(height)
        .filter(|&n| n <= u32::MAX as usize)
        .ok_or_else(|| Error::limits(format!("image of {width} x {height} pixels is too large")))?;
    if depth.len() != (pixels * 4) as u64 {
        return Err(Error::device(format!(
            "depth buffer has {} bytes, expected {width} x {height} f32 = {} bytes",
            depth.len(),
            pixels * 4
        )));
    }
    let max_groups = engine.limits.max_compute_workgroups_per_dimension as usize;
    if width.div_ceil(TILE) > max_groups || height.div_ceil(TILE) > max_groups {
        return Err(Error::limits(format!(
            "image of {width} x {height} pixels exceeds one GPU dispatch ({} px a side)",
            max_groups * TILE
        )));
    }
    let out = engine.storage((pixels * 4) as u64)?;
    if pixels == 0 {
        return Ok(out);
    }
    let terms = RayTerms::new(width, height, plane, cam);
    let columns = engine.upload(&terms.columns)?;
    let rows = engine.upload(&terms.rows)?;
    let offset_hi = plane.offset as f32;
    let params = HeightParams {
        width: width as u32,
        height: height as u32,
        offset_hi,
        offset_lo: (plane.offset - offset_hi as f64) as f32,
    };
    let pipeline = engine.pipeline(&SHADER, "main")?;
    let groups = [width.div_ceil(TILE) as u32, height.div_ceil(TILE) as u32, 1];
    rec.dispatch(&pipeline, Some(&params), &[depth, &columns, &rows, &out], groups)?;
    Ok(out)
}

/// `n . ray(x, y) = column[x] + row[y]` (the CPU's `along_x` and `along_y`), each split into
/// a part on a grid of one power of two `q` and an f32 remainder, so that the shader's
/// `column.hi + row.hi` is exact and has at most 12 significant bits.
struct RayTerms {
    columns: Vec<[f32; 2]>,
    rows: Vec<[f32; 2]>,
}

impl RayTerms {
    fn new(width: usize, height: usize, plane: &Plane, cam: &Intrinsics) -> RayTerms {
        let n = plane.normal;
        let along_x: Vec<f64> = (0..width).map(|x| n[0] * (x as f64 - cam.cx) / cam.fx).collect();
        let along_y: Vec<f64> =
            (0..height).map(|y| n[1] * (y as f64 - cam.cy) / cam.fy + n[2]).collect();
        let largest = |v: &[f64]| v.iter().fold(0.0f64, |m, t| m.max(t.abs()));
        let bound = largest(&along_x) + largest(&along_y);
        // q >= bound / 2048: each rounded part is at most bound-part + q / 2, their sum below
        // 2049 q < 4096 q, i.e. an integer of 12 bits times q. Kept well inside f32's range.
        let q = 2f64.powi((bound / 2048.0).log2().ceil().clamp(-60.0, 60.0) as i32);
        let split = |t: &f64| {
            let hi = (t / q).round() * q;
            [hi as f32, (t - hi) as f32]
        };
        RayTerms {
            columns: along_x.iter().map(split).collect(),
            rows: along_y.iter().map(split).collect(),
        }
    }
}

/// Finite plane and intrinsics with non-zero focal lengths.
fn check_geometry(plane: &Plane, cam: &Intrinsics) -> Result<()> {
    let values = [plane.normal[0], plane.normal[1], plane.normal[2], plane.offset];
    if !values.iter().all(|v| v.is_finite()) {
        return Err(Error::parameter(format!("table plane {plane:?} is not finite")));
    }
    let focal_ok = cam.fx.is_finite() && cam.fy.is_finite() && cam.fx != 0.0 && cam.fy != 0.0;
    if !(focal_ok && cam.cx.is_finite() && cam.cy.is_finite()) {
        return Err(Error::parameter(format!(
            "camera intrinsics {cam:?} need finite values and non-zero focal lengths"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_terms_are_exact_sums_of_few_bits() {
        let cam = Intrinsics::default_for(640, 480);
        let plane = Plane { normal: [0.1, -0.2, -0.97], offset: -812.3 };
        let t = RayTerms::new(640, 480, &plane, &cam);
        for c in t.columns.iter().step_by(7) {
            for r in t.rows.iter().step_by(5) {
                let sum = c[0] + r[0];
                assert_eq!(sum as f64, c[0] as f64 + r[0] as f64);
                // 12 significant bits: the low 12 stored mantissa bits are zero.
                assert_eq!(sum.to_bits() & 0xfff, 0, "{sum}");
            }
        }
    }
}
