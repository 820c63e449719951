//! Portable float map (`.pfm`) depth reading, written by hand: the format is three text
//! lines and raw floats.

use super::check_dimensions;
use super::depth::RawDepth;
use super::source::{Reader, Source};
use crate::error::{Error, Result};
use std::io::{BufRead, Read};
use std::path::Path;

/// The header tokens are short; a longer one means the file is not a PFM.
const MAX_TOKEN_LEN: usize = 64;

/// `Pf` (grey) or `PF` (colour) followed by whitespace.
pub(crate) fn has_magic(head: &[u8]) -> bool {
    head.len() >= 3
        && (head.starts_with(b"Pf") || head.starts_with(b"PF"))
        && head[2].is_ascii_whitespace()
}

/// Reads a grey PFM: `Pf`, `width height`, `scale` (negative = little endian), then rows of
/// f32 stored bottom to top; returns them top to bottom.
pub(crate) fn read_pfm_raw(
    source: &Source<'_>,
    max_pixels: u64,
) -> Result<(usize, usize, RawDepth)> {
    let path = source.name();
    let (mut reader, file_len) = source.open()?;
    let mut consumed = 0u64;
    let mut token = |reader: &mut Reader<'_>, what: &str| -> Result<String> {
        let (text, used) = read_token(reader).map_err(|e| Error::io(path, e))?;
        consumed += used;
        text.ok_or_else(|| {
            Error::decoding(path, format!("bad PFM header: missing or overlong {what}"))
        })
    };

    match token(&mut reader, "magic")?.as_str() {
        "Pf" => {}
        "PF" => return Err(Error::unsupported(path, "colour PFM (PF); expected grey (Pf)")),
        _ => return Err(Error::decoding(path, "not a PFM file (bad signature)")),
    }
    let width = parse_dim(path, &token(&mut reader, "width")?, "width")?;
    let height = parse_dim(path, &token(&mut reader, "height")?, "height")?;
    let scale_text = token(&mut reader, "scale")?;
    let scale: f32 = match scale_text.parse() {
        Ok(s) if f32::is_finite(s) && s != 0.0 => s,
        _ => return Err(Error::decoding(path, format!("bad PFM scale '{scale_text}'"))),
    };
    let pixels = check_dimensions(path, width, height, max_pixels)?;
    let little_endian = scale < 0.0;

    let need = pixels as u64 * 4;
    let have = file_len.saturating_sub(consumed);
    if have < need {
        return Err(Error::decoding(
            path,
            format!(
                "truncated PFM: {width}x{height} floats need {need} bytes, the file has {have}"
            ),
        ));
    }
    let (w, h) = (width as usize, height as usize);
    let mut bytes = vec![0u8; pixels * 4];
    reader
        .read_exact(&mut bytes)
        .map_err(|e| Error::decoding(path, format!("truncated PFM ({e})")))?;
    let decode = |c: &[u8]| {
        let b = [c[0], c[1], c[2], c[3]];
        if little_endian {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        }
    };
    // Row 0 of the file is the bottom of the image.
    let row_bytes = w * 4;
    let mut values = Vec::with_capacity(pixels);
    for row in bytes.chunks_exact(row_bytes).rev() {
        values.extend(row.chunks_exact(4).map(decode));
    }
    debug_assert_eq!(values.len(), w * h);
    Ok((w, h, RawDepth::F32(values)))
}

fn parse_dim(path: &Path, text: &str, what: &str) -> Result<u64> {
    text.parse::<u64>().map_err(|_| Error::decoding(path, format!("bad PFM {what} '{text}'")))
}

/// Reads one whitespace-delimited header token and the single whitespace byte after it
/// (the last header line ends in exactly one, and the binary data follows at once).
/// Returns `None` for a missing, overlong or non-ASCII token, plus the bytes consumed.
fn read_token(reader: &mut impl BufRead) -> std::io::Result<(Option<String>, u64)> {
    let mut consumed = 0u64;
    let mut token = Vec::new();
    let mut byte = [0u8; 1];
    loop {
        if reader.read(&mut byte)? == 0 {
            break;
        }
        consumed += 1;
        let b = byte[0];
        if b.is_ascii_whitespace() {
            if token.is_empty() {
                continue; // leading whitespace
            }
            break;
        }
        if !b.is_ascii_graphic() || token.len() >= MAX_TOKEN_LEN {
            return Ok((None, consumed));
        }
        token.push(b);
    }
    if token.is_empty() {
        return Ok((None, consumed));
    }
    Ok((String::from_utf8(token).ok(), consumed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_consume_exactly_one_trailing_whitespace() {
        let mut data: &[u8] = b"Pf\n3  2\n-1.0\n\x00\x00";
        let (t, _) = read_token(&mut data).unwrap();
        assert_eq!(t.as_deref(), Some("Pf"));
        assert_eq!(read_token(&mut data).unwrap().0.as_deref(), Some("3"));
        assert_eq!(read_token(&mut data).unwrap().0.as_deref(), Some("2"));
        let (t, used) = read_token(&mut data).unwrap();
        assert_eq!((t.as_deref(), used), (Some("-1.0"), 5));
        assert_eq!(data, b"\x00\x00");
    }

    #[test]
    fn magic_needs_whitespace() {
        assert!(has_magic(b"Pf\n1 1"));
        assert!(has_magic(b"PF 1 1"));
        assert!(!has_magic(b"Pfx"));
        assert!(!has_magic(b"Pf"));
    }
}
