//! Depth-map reading: PNG, TIFF, NPY and PFM into millimetres with NaN for invalid pixels.

use super::png_in::{self, color_name, read_up_to, GrayPixels, PNG_SIGNATURE};
use super::source::Source;
use super::{check_dimensions, npy, pfm};
use crate::error::{Error, Result};
use image::ColorType;
use kernels_ref::grid::Grid;
use std::path::Path;

/// The pixel limit used when the caller sets none (8000 x 8000).
pub const DEFAULT_MAX_PIXELS: u64 = 64_000_000;

/// How to interpret a depth file.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthReadOptions {
    /// Millimetres per stored unit: 1.0 for the Xtion's mm PNGs, 0.1 for the robot head's.
    pub depth_scale_mm: f32,
    /// Refuse images with more pixels than this before decoding them (`--max-pixels`).
    pub max_pixels: u64,
}

impl Default for DepthReadOptions {
    fn default() -> Self {
        DepthReadOptions { depth_scale_mm: 1.0, max_pixels: DEFAULT_MAX_PIXELS }
    }
}

/// The depth file formats we read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthFormat {
    /// 16-bit grey PNG.
    Png,
    /// 32-bit float or 16-bit unsigned grey TIFF.
    Tiff,
    /// NumPy `.npy`, 2-D, f32/f64/u16/i32.
    Npy,
    /// Portable float map, grey (`Pf`).
    Pfm,
}

impl DepthFormat {
    /// The format an extension names (case-insensitive), if any.
    pub fn from_extension(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "png" => Some(DepthFormat::Png),
            "tif" | "tiff" => Some(DepthFormat::Tiff),
            "npy" => Some(DepthFormat::Npy),
            "pfm" => Some(DepthFormat::Pfm),
            _ => None,
        }
    }

    /// The format the first bytes of a file announce, if any.
    pub fn sniff(head: &[u8]) -> Option<Self> {
        // Classic TIFF (`*`) and BigTIFF (`+`), in either byte order.
        const TIFF_MAGICS: [&[u8]; 4] = [b"II*\0", b"MM\0*", b"II+\0", b"MM\0+"];
        if head.starts_with(&PNG_SIGNATURE) {
            Some(DepthFormat::Png)
        } else if TIFF_MAGICS.iter().any(|m| head.starts_with(m)) {
            Some(DepthFormat::Tiff)
        } else if head.starts_with(npy::NPY_MAGIC) {
            Some(DepthFormat::Npy)
        } else if pfm::has_magic(head) {
            Some(DepthFormat::Pfm)
        } else {
            None
        }
    }

    fn name(self) -> &'static str {
        match self {
            DepthFormat::Png => "PNG",
            DepthFormat::Tiff => "TIFF",
            DepthFormat::Npy => "NPY",
            DepthFormat::Pfm => "PFM",
        }
    }
}

/// Stored depth samples before scaling, in the type the file holds.
pub(crate) enum RawDepth {
    U16(Vec<u16>),
    I32(Vec<i32>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// Reads a depth map in millimetres; invalid pixels (stored 0, negative, NaN or infinite)
/// become NaN.
///
/// The format comes from the extension (`.png`, `.tif`/`.tiff`, `.npy`, `.pfm`, any case)
/// and is confirmed by the file's magic bytes: a `.png` holding anything else is an
/// [`Error::Decoding`]. A file with another extension is read if its magic bytes name one
/// of these formats. Sizes are checked against `opts.max_pixels` from the header, before
/// the pixels are decoded. A map with no valid pixel is an [`Error::Input`].
///
/// ```no_run
/// use clothsort::io::{read_depth, DepthReadOptions};
/// let opts = DepthReadOptions { depth_scale_mm: 0.1, ..Default::default() };
/// let depth = read_depth("capture_0_depth.png".as_ref(), &opts)?;
/// println!("{}x{}", depth.width(), depth.height());
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn read_depth(path: &Path, opts: &DepthReadOptions) -> Result<Grid<f32>> {
    read_depth_from(&Source::File(path), opts)
}

/// [`read_depth`] of a file or of its bytes in memory (an upload): the same checks and
/// messages, the bytes' name standing for the path.
pub fn read_depth_from(source: &Source<'_>, opts: &DepthReadOptions) -> Result<Grid<f32>> {
    check_options(opts)?;
    let path = source.name();
    let format = detect_format(source)?;
    let (width, height, raw) = match format {
        DepthFormat::Png => read_png(source, opts.max_pixels)?,
        DepthFormat::Tiff => read_tiff(source, opts.max_pixels)?,
        DepthFormat::Npy => npy::read_npy_raw(source, opts.max_pixels)?,
        DepthFormat::Pfm => pfm::read_pfm_raw(source, opts.max_pixels)?,
    };
    let depth = to_millimetres(raw, opts.depth_scale_mm);
    if !depth.iter().any(|d| !d.is_nan()) {
        return Err(Error::input(format!("no valid depth pixels in {}", path.display())));
    }
    Ok(Grid::from_vec(width, height, depth))
}

fn check_options(opts: &DepthReadOptions) -> Result<()> {
    let scale = opts.depth_scale_mm;
    if !scale.is_finite() || scale <= 0.0 {
        return Err(Error::parameter(format!(
            "`depth_scale_mm` must be a positive number of mm per unit, got {scale}"
        )));
    }
    if opts.max_pixels == 0 {
        return Err(Error::parameter("`max_pixels` must be at least 1"));
    }
    Ok(())
}

/// Picks the format from the extension and checks it against the magic bytes.
fn detect_format(source: &Source<'_>) -> Result<DepthFormat> {
    let path = source.name();
    let (mut file, _) = source.open()?;
    let mut head = [0u8; 16];
    let got = read_up_to(&mut file, &mut head).map_err(|e| Error::io(path, e))?;
    if got == 0 {
        return Err(Error::decoding(path, "file is empty"));
    }
    let sniffed = DepthFormat::sniff(&head[..got]);
    match (DepthFormat::from_extension(path), sniffed) {
        (Some(named), Some(found)) if named == found => Ok(named),
        (Some(named), Some(found)) => Err(Error::decoding(
            path,
            format!("not a {} file: its content is {}", named.name(), found.name()),
        )),
        (Some(named), None) => {
            Err(Error::decoding(path, format!("not a {} file (bad signature)", named.name())))
        }
        (None, Some(found)) => Ok(found),
        (None, None) => Err(Error::unsupported(
            path,
            "unknown depth format; expected .png (16-bit grey), .tif/.tiff, .npy or .pfm",
        )),
    }
}

/// Applies the scale and turns every invalid sample into NaN.
///
/// The test runs after scaling so that a value that overflows f32 (from f64, or a huge
/// scale) counts as invalid rather than as an infinite depth.
fn to_millimetres(raw: RawDepth, scale: f32) -> Vec<f32> {
    let keep = |mm: f32| {
        if mm.is_finite() && mm > 0.0 {
            mm
        } else {
            f32::NAN
        }
    };
    match raw {
        RawDepth::U16(v) => v.into_iter().map(|d| keep(f32::from(d) * scale)).collect(),
        // i32 depth beyond 2^24 loses its last digits in f32, far below any sensor's noise.
        RawDepth::I32(v) => v.into_iter().map(|d| keep(d as f32 * scale)).collect(),
        RawDepth::F32(v) => v.into_iter().map(|d| keep(d * scale)).collect(),
        RawDepth::F64(v) => v.into_iter().map(|d| keep((d * f64::from(scale)) as f32)).collect(),
    }
}

type Decoded = (usize, usize, RawDepth);

fn read_png(source: &Source<'_>, max_pixels: u64) -> Result<Decoded> {
    let path = source.name();
    let png = png_in::open_png(source)?;
    let (width, height) = (png.width as usize, png.height as usize);
    check_dimensions(path, u64::from(png.width), u64::from(png.height), max_pixels)?;
    match png.color_type() {
        ColorType::L16 => {}
        ColorType::L8 => {
            return Err(Error::unsupported(
                path,
                "8-bit PNG cannot hold depth; expected 16-bit grey",
            ))
        }
        _ => {
            return Err(Error::unsupported(
                path,
                format!(
                    "{} PNG cannot be a depth map; expected 16-bit grey",
                    color_name(png.stored_color())
                ),
            ))
        }
    }
    match png_in::read_gray(path, png)? {
        GrayPixels::L16(v) => Ok((width, height, RawDepth::U16(v))),
        GrayPixels::L8(_) => {
            Err(Error::unsupported(path, "8-bit PNG cannot hold depth; expected 16-bit grey"))
        }
    }
}

fn read_tiff(source: &Source<'_>, max_pixels: u64) -> Result<Decoded> {
    use tiff::decoder::{Decoder, DecodingResult};
    use tiff::ColorType as TiffColor;

    let path = source.name();
    let (reader, _) = source.open()?;
    let mut decoder = Decoder::new(reader).map_err(|e| tiff_error(path, e))?;
    let (w, h) = decoder.dimensions().map_err(|e| tiff_error(path, e))?;
    let pixels = check_dimensions(path, u64::from(w), u64::from(h), max_pixels)?;
    match decoder.colortype().map_err(|e| tiff_error(path, e))? {
        TiffColor::Gray(16) | TiffColor::Gray(32) => {}
        TiffColor::Gray(bits) => {
            return Err(Error::unsupported(
                path,
                format!("{bits}-bit grey TIFF; expected 32-bit float or 16-bit unsigned grey"),
            ))
        }
        other => {
            return Err(Error::unsupported(
                path,
                format!("{other:?} TIFF has more than one channel; expected one grey channel"),
            ))
        }
    }
    // The pixel check above bounds the buffer; the crate's own 256 MiB default would refuse
    // large float maps that our limit allows.
    let mut limits = tiff::decoder::Limits::default();
    limits.decoding_buffer_size =
        usize::try_from(max_pixels.saturating_mul(8)).unwrap_or(usize::MAX);
    let mut decoder = decoder.with_limits(limits);
    let raw = match decoder.read_image().map_err(|e| tiff_error(path, e))? {
        DecodingResult::U16(v) => RawDepth::U16(v),
        DecodingResult::F32(v) => RawDepth::F32(v),
        DecodingResult::U32(_) | DecodingResult::I32(_) => {
            return Err(Error::unsupported(
                path,
                "32-bit integer TIFF; expected 32-bit float or 16-bit unsigned grey",
            ))
        }
        _ => {
            return Err(Error::unsupported(
                path,
                "TIFF sample type; expected 32-bit float or 16-bit unsigned grey",
            ))
        }
    };
    let len = match &raw {
        RawDepth::U16(v) => v.len(),
        RawDepth::F32(v) => v.len(),
        _ => 0,
    };
    if len != pixels {
        return Err(Error::decoding(path, format!("TIFF holds {len} samples for {w}x{h} pixels")));
    }
    Ok((w as usize, h as usize, raw))
}

/// Maps the `tiff` crate's errors onto ours, keeping truncation a decoding error.
fn tiff_error(path: &Path, err: tiff::TiffError) -> Error {
    use tiff::TiffError;
    match err {
        TiffError::IoError(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            Error::decoding(path, "truncated TIFF (unexpected end of file)")
        }
        TiffError::IoError(e) => Error::io(path, e),
        TiffError::UnsupportedError(e) => Error::unsupported(path, format!("TIFF feature: {e}")),
        TiffError::LimitsExceeded => {
            Error::limits(format!("{} needs more memory than `max_pixels` allows", path.display()))
        }
        other => Error::decoding(path, format!("corrupt TIFF ({other})")),
    }
}
