//! Grey PNG decoding shared by the depth and mask readers.

use super::source::{Reader, Source};
use crate::error::{Error, Result};
use image::codecs::png::PngDecoder;
use image::{ColorType, ExtendedColorType, ImageDecoder, ImageError};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The eight bytes every PNG starts with.
pub(crate) const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// The grey samples of a decoded PNG, at their stored bit depth.
pub(crate) enum GrayPixels {
    L8(Vec<u8>),
    L16(Vec<u16>),
}

/// A PNG whose header has been read but whose pixels have not.
pub(crate) struct OpenPng<'a> {
    decoder: PngDecoder<Reader<'a>>,
    pub(crate) width: u32,
    pub(crate) height: u32,
}

impl OpenPng<'_> {
    /// The colour type the file stores (before any expansion by the decoder).
    pub(crate) fn stored_color(&self) -> ExtendedColorType {
        self.decoder.original_color_type()
    }

    /// The colour type `read_gray` would see.
    pub(crate) fn color_type(&self) -> ColorType {
        self.decoder.color_type()
    }
}

/// Opens `source`, checks the PNG signature and reads the header only, so that callers can
/// check the size before any pixel memory is allocated.
pub(crate) fn open_png<'a>(source: &Source<'a>) -> Result<OpenPng<'a>> {
    let path = source.name();
    let (mut reader, _) = source.open()?;
    let mut signature = [0u8; 8];
    let got = read_up_to(&mut reader, &mut signature).map_err(|e| Error::io(path, e))?;
    if got == 0 {
        return Err(Error::decoding(path, "file is empty"));
    }
    if got < signature.len() || signature != PNG_SIGNATURE {
        return Err(Error::decoding(path, "not a PNG file (bad signature)"));
    }
    reader.seek(SeekFrom::Start(0)).map_err(|e| Error::io(path, e))?;
    // No limits here: the caller checks the header's size against its own pixel limit.
    let decoder = PngDecoder::new(reader).map_err(|e| png_error(path, e))?;
    let (width, height) = decoder.dimensions();
    Ok(OpenPng { decoder, width, height })
}

/// Decodes the pixels of a grey PNG; any other colour type is [`Error::Unsupported`]
/// (callers refuse those earlier with a better message).
pub(crate) fn read_gray(path: &Path, png: OpenPng<'_>) -> Result<GrayPixels> {
    let color = png.decoder.color_type();
    let too_big = || Error::limits(format!("{} does not fit in memory", path.display()));
    let bytes = usize::try_from(png.decoder.total_bytes()).map_err(|_| too_big())?;
    let mut buf = vec![0u8; bytes];
    png.decoder.read_image(&mut buf).map_err(|e| png_error(path, e))?;
    match color {
        ColorType::L8 => Ok(GrayPixels::L8(buf)),
        ColorType::L16 => Ok(GrayPixels::L16(
            // `read_image` has already put the samples in native byte order.
            buf.chunks_exact(2).map(|c| u16::from_ne_bytes([c[0], c[1]])).collect(),
        )),
        other => Err(Error::unsupported(
            path,
            format!("{} PNG, expected grey", color_name(other.into())),
        )),
    }
}

/// A short human name for a PNG colour type, e.g. "8-bit RGB".
pub(crate) fn color_name(color: ExtendedColorType) -> String {
    let kind = match color.channel_count() {
        1 => "grey",
        2 => "grey+alpha",
        3 => "RGB",
        4 => "RGBA",
        _ => "multi-channel",
    };
    let channels = u16::from(color.channel_count().max(1));
    format!("{}-bit {kind}", color.bits_per_pixel() / channels)
}

/// Maps the `image` crate's errors onto ours, keeping truncation a decoding error.
fn png_error(path: &Path, err: ImageError) -> Error {
    match err {
        ImageError::IoError(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            Error::decoding(path, "truncated PNG (unexpected end of file)")
        }
        ImageError::IoError(e) => Error::io(path, e),
        ImageError::Unsupported(e) => Error::unsupported(path, e.to_string()),
        ImageError::Limits(e) => Error::limits(format!("{}: {e}", path.display())),
        other => Error::decoding(path, format!("corrupt PNG ({other})")),
    }
}

/// Reads until `buf` is full or the stream ends; returns how many bytes were read.
pub(crate) fn read_up_to(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match reader.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}
