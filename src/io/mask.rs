//! Garment/table mask reading.

use super::check_dimensions;
use super::png_in::{self, color_name, GrayPixels};
use super::source::Source;
use crate::error::{Error, Result};
use image::ColorType;
use kernels_ref::grid::Grid;
use std::path::Path;

/// Mask label: neither table nor garment (ignored).
pub const MASK_BACKGROUND: u8 = 0;
/// Mask label: table surface, used for the plane fit.
pub const MASK_TABLE: u8 = 1;
/// Mask label: garment.
pub const MASK_GARMENT: u8 = 2;

/// Reads a mask PNG (8- or 16-bit grey) that must be `width x height`, the depth map's size.
///
/// Two encodings are accepted:
/// - labels, as in the dataset: every value in {0, 1, 2} and at least one 2; kept as stored
///   ([`MASK_BACKGROUND`], [`MASK_TABLE`], [`MASK_GARMENT`]);
/// - binary: 0 and one non-zero value (e.g. 0/255, or 0/1 with no 2): non-zero becomes
///   [`MASK_GARMENT`] and 0 becomes [`MASK_TABLE`]. Marking everything else "table" is safe
///   because the plane fit is robust: background pixels off the table plane are rejected
///   as outliers.
///
/// Anything else (several non-zero values outside {1, 2}, e.g. an anti-aliased mask) and a
/// mask without a garment pixel are [`Error::Input`]; a size different from the depth's too.
///
/// ```no_run
/// use clothsort::io::{read_mask, MASK_GARMENT};
/// let mask = read_mask("capture_0_mask.png".as_ref(), 640, 480, 64_000_000)?;
/// let garment = mask.data().iter().filter(|&&m| m == MASK_GARMENT).count();
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn read_mask(path: &Path, width: usize, height: usize, max_pixels: u64) -> Result<Grid<u8>> {
    read_mask_from(&Source::File(path), width, height, max_pixels)
}

/// [`read_mask`] of a file or of its bytes in memory.
pub fn read_mask_from(
    source: &Source<'_>,
    width: usize,
    height: usize,
    max_pixels: u64,
) -> Result<Grid<u8>> {
    let path = source.name();
    let png = png_in::open_png(source)?;
    let (w, h) = (png.width as usize, png.height as usize);
    if (w, h) != (width, height) {
        return Err(Error::input(format!(
            "mask {} is {w}x{h} but depth is {width}x{height}",
            path.display()
        )));
    }
    check_dimensions(path, u64::from(png.width), u64::from(png.height), max_pixels)?;
    if !matches!(png.color_type(), ColorType::L8 | ColorType::L16) {
        return Err(Error::unsupported(
            path,
            format!("{} PNG mask; expected 8- or 16-bit grey", color_name(png.stored_color())),
        ));
    }
    let values: Vec<u16> = match png_in::read_gray(path, png)? {
        GrayPixels::L8(v) => v.into_iter().map(u16::from).collect(),
        GrayPixels::L16(v) => v,
    };
    let labels = to_labels(&values).ok_or_else(|| {
        Error::input(format!(
            "mask {} is neither labels 0/1/2 nor binary 0/non-zero: it has several non-zero values",
            path.display()
        ))
    })?;
    if !labels.contains(&MASK_GARMENT) {
        return Err(Error::input(format!("mask {} has no garment pixel", path.display())));
    }
    Ok(Grid::from_vec(w, h, labels))
}

/// Decides between the label and the binary encoding (see [`read_mask`]); `None` when the
/// values fit neither.
fn to_labels(values: &[u16]) -> Option<Vec<u8>> {
    let mut seen_label2 = false;
    let mut all_labels = true;
    let mut nonzero: Option<u16> = None;
    let mut several_nonzero = false;
    for &v in values {
        seen_label2 |= v == 2;
        all_labels &= v <= 2;
        if v != 0 {
            match nonzero {
                None => nonzero = Some(v),
                Some(first) if first != v => several_nonzero = true,
                Some(_) => {}
            }
        }
    }
    if all_labels && seen_label2 {
        return Some(values.iter().map(|&v| v as u8).collect());
    }
    if several_nonzero {
        return None;
    }
    Some(values.iter().map(|&v| if v == 0 { MASK_TABLE } else { MASK_GARMENT }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_are_kept() {
        assert_eq!(to_labels(&[0, 1, 2, 2]), Some(vec![0, 1, 2, 2]));
    }

    #[test]
    fn binary_masks_become_garment_on_table() {
        assert_eq!(to_labels(&[0, 255, 255]), Some(vec![1, 2, 2]));
        assert_eq!(to_labels(&[0, 1, 1]), Some(vec![1, 2, 2]));
        assert_eq!(to_labels(&[0, 65535]), Some(vec![1, 2]));
    }

    #[test]
    fn ambiguous_values_are_refused() {
        assert_eq!(to_labels(&[0, 128, 255]), None);
        assert_eq!(to_labels(&[0, 1, 2, 3]), None);
    }
}
