//! Reading depth maps and masks, writing results: every file the engine touches.
//!
//! Readers check sizes against a pixel limit before they allocate, never panic on file
//! content and report one-line [`Error`](crate::error::Error)s that name the file.
//! Writers go through [`write_atomic`], so a crash never leaves a half-written output.

mod atomic;
mod depth;
mod manifest;
mod mask;
mod npy;
mod pfm;
mod png_in;
mod png_out;
mod source;

pub use atomic::write_atomic;
pub use depth::{read_depth, read_depth_from, DepthFormat, DepthReadOptions, DEFAULT_MAX_PIXELS};
pub use manifest::{Manifest, ManifestFrame, CAMERA_COLUMNS, MANIFEST_COLUMNS};
pub use mask::{read_mask, read_mask_from, MASK_BACKGROUND, MASK_GARMENT, MASK_TABLE};
pub use npy::{read_npy_matrix_f32, write_npy_f32, write_npy_matrix_f32};
pub use png_out::{write_png_gray16, write_png_gray8, write_png_rgb8};
pub use source::Source;

use crate::error::{Error, Result};
use std::path::Path;

/// Checks an image size read from a header before any pixel buffer is allocated; returns
/// the pixel count.
pub(crate) fn check_dimensions(
    path: &Path,
    width: u64,
    height: u64,
    max_pixels: u64,
) -> Result<usize> {
    if width == 0 || height == 0 {
        return Err(Error::input(format!(
            "{} is {width}x{height}: an image needs at least one pixel",
            path.display()
        )));
    }
    let too_many = || {
        Error::limits(format!(
            "{} is {width}x{height} pixels, more than `max_pixels` {max_pixels}",
            path.display()
        ))
    };
    let pixels = width.checked_mul(height).ok_or_else(too_many)?;
    if pixels > max_pixels {
        return Err(too_many());
    }
    usize::try_from(pixels).map_err(|_| too_many())
}
