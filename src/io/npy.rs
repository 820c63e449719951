//! NumPy `.npy` depth reading (through `npyz`) and f32 array writing.

use super::atomic::write_atomic;
use super::check_dimensions;
use super::depth::RawDepth;
use super::png_in::read_up_to;
use super::source::{Reader, Source};
use crate::error::{Error, Result};
use kernels_ref::grid::Grid;
use npyz::{DType, Endianness, NpyFile, Order, TypeChar};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The six bytes every `.npy` file starts with.
pub(crate) const NPY_MAGIC: &[u8] = b"\x93NUMPY";

/// numpy pads headers to 64 bytes and writes a few hundred at most; anything longer is
/// corrupt, and bounding it keeps a bad length field from allocating gigabytes.
const MAX_HEADER_LEN: u64 = 1 << 20;

/// An opened `.npy` file whose header names a 2-D shape, rewound for `NpyFile`.
struct Npy2d<'a> {
    reader: Reader<'a>,
    file_len: u64,
    data_offset: u64,
    /// `(rows, columns)` as the header says.
    shape: [u64; 2],
}

fn open_2d<'a>(source: &Source<'a>) -> Result<Npy2d<'a>> {
    let path = source.name();
    let (mut reader, file_len) = source.open()?;
    let (data_offset, header_text) = read_header_text(path, &mut reader, file_len)?;
    // npyz multiplies the shape without overflow checks, so vet it before handing over.
    let shape = parse_shape(&header_text)
        .ok_or_else(|| Error::decoding(path, "NPY header has no readable 'shape'"))?;
    let [rows, cols] = shape[..] else {
        return Err(Error::unsupported(
            path,
            format!("NPY array has shape {shape:?}; expected a 2-D (height, width) array"),
        ));
    };
    reader.seek(SeekFrom::Start(0)).map_err(|e| Error::io(path, e))?;
    Ok(Npy2d { reader, file_len, data_offset, shape: [rows, cols] })
}

/// Reads a 2-D `.npy` array (`shape = (height, width)`) of f32, f64, u16 or i32 in either
/// byte order. Fortran-order arrays are transposed into row-major order, so the array
/// numpy shows as `a[y, x]` is read the same way whatever its memory layout.
pub(crate) fn read_npy_raw(
    source: &Source<'_>,
    max_pixels: u64,
) -> Result<(usize, usize, RawDepth)> {
    let path = source.name();
    let Npy2d { reader, file_len, data_offset, shape: [height, width] } = open_2d(source)?;
    let pixels = check_dimensions(path, width, height, max_pixels)?;
    let npy = NpyFile::new(reader).map_err(|e| npy_error(path, e))?;
    if npy.shape() != [height, width] {
        return Err(Error::decoding(path, "NPY header shape is ambiguous"));
    }
    let dtype = npy.dtype();
    let (kind, item_size) = match &dtype {
        DType::Plain(ts) => (ts.type_char(), ts.size_field()),
        _ => (TypeChar::RawData, 0),
    };
    let supported = matches!(
        (kind, item_size),
        (TypeChar::Float, 4 | 8) | (TypeChar::Uint, 2) | (TypeChar::Int, 4)
    );
    if !supported {
        return Err(Error::unsupported(
            path,
            format!("NPY dtype '{}'; expected float32, float64, uint16 or int32", dtype.descr()),
        ));
    }
    let need = (pixels as u64).saturating_mul(item_size);
    let have = file_len.saturating_sub(data_offset);
    if have < need {
        return Err(Error::decoding(
            path,
            format!(
                "truncated NPY: a {height}x{width} '{}' array needs {need} data bytes, \
                 the file has {have}",
                dtype.descr()
            ),
        ));
    }
    let order = npy.order();
    let big = matches!(&dtype, DType::Plain(ts) if ts.endianness() == Endianness::Big);
    let (w, h) = (width as usize, height as usize);
    let values = Values { path, npy, order, w, h };
    let raw = match (kind, item_size, big) {
        (TypeChar::Float, 4, false) => RawDepth::F32(values.read(f32::from_le_bytes)?),
        (TypeChar::Float, 4, true) => RawDepth::F32(values.read(f32::from_be_bytes)?),
        (TypeChar::Float, _, false) => RawDepth::F64(values.read(f64::from_le_bytes)?),
        (TypeChar::Float, _, true) => RawDepth::F64(values.read(f64::from_be_bytes)?),
        (TypeChar::Uint, _, false) => RawDepth::U16(values.read(u16::from_le_bytes)?),
        (TypeChar::Uint, _, true) => RawDepth::U16(values.read(u16::from_be_bytes)?),
        (_, _, false) => RawDepth::I32(values.read(i32::from_le_bytes)?),
        (_, _, true) => RawDepth::I32(values.read(i32::from_be_bytes)?),
    };
    Ok((w, h, raw))
}

/// Reads the preamble and the header dict text; returns where the data starts and the text.
fn read_header_text(path: &Path, reader: &mut impl Read, file_len: u64) -> Result<(u64, String)> {
    let mut preamble = [0u8; 12];
    let got = read_up_to(reader, &mut preamble).map_err(|e| Error::io(path, e))?;
    if got == 0 {
        return Err(Error::decoding(path, "file is empty"));
    }
    if got < 10 || !preamble.starts_with(NPY_MAGIC) {
        return Err(Error::decoding(path, "not an NPY file (bad signature)"));
    }
    let (major, minor) = (preamble[6], preamble[7]);
    let (header_start, header_len) = match major {
        1 => (10u64, u64::from(u16::from_le_bytes([preamble[8], preamble[9]]))),
        2 | 3 if got == 12 => (
            12u64,
            u64::from(u32::from_le_bytes([preamble[8], preamble[9], preamble[10], preamble[11]])),
        ),
        2 | 3 => return Err(Error::decoding(path, "truncated NPY header")),
        _ => return Err(Error::unsupported(path, format!("NPY format version {major}.{minor}"))),
    };
    if header_len > MAX_HEADER_LEN {
        return Err(Error::decoding(path, format!("NPY header length {header_len} is absurd")));
    }
    let data_offset = header_start + header_len;
    if data_offset > file_len {
        return Err(Error::decoding(path, "truncated NPY header"));
    }
    let mut text = vec![0u8; header_len as usize];
    // The preamble read may have consumed the first bytes of a version 1 header.
    let already = (got as u64).saturating_sub(header_start) as usize;
    text[..already].copy_from_slice(&preamble[header_start as usize..got]);
    reader
        .read_exact(&mut text[already..])
        .map_err(|e| Error::decoding(path, format!("truncated NPY header ({e})")))?;
    Ok((data_offset, String::from_utf8_lossy(&text).into_owned()))
}

/// Extracts the `'shape': (a, b, ...)` tuple from an NPY header dict, with every dimension
/// as u64; `None` when it is missing or malformed (npyz then reports the details).
fn parse_shape(header: &str) -> Option<Vec<u64>> {
    let key = header.find("'shape'").or_else(|| header.find("\"shape\""))?;
    let rest = header[key + 7..].trim_start().strip_prefix(':')?.trim_start();
    let close = match rest.chars().next()? {
        '(' => ')',
        '[' => ']',
        _ => return None,
    };
    let inner = &rest[1..rest.find(close)?];
    inner
        .split(',')
        .map(str::trim)
        .filter(|part| !part.is_empty())
        .map(|part| part.trim_end_matches(['L', 'l']).parse::<u64>().ok())
        .collect()
}

/// The `w * h` values of an opened `.npy` file, stored in `order`.
struct Values<'p, 'r> {
    path: &'p Path,
    npy: NpyFile<Reader<'r>>,
    order: Order,
    w: usize,
    h: usize,
}

impl Values<'_, '_> {
    /// Reads the values into a row-major vector, decoding each item's `N` bytes with
    /// `decode` (the dtype's byte order). The data is read in blocks of bytes rather than
    /// one `read_exact` per value (npyz's `into_vec`), which cost ~130 instructions a value
    /// (callgrind, 2026-12-25: a tenth of a 4-MP `features` run).
    fn read<T: Copy, const N: usize>(self, decode: fn([u8; N]) -> T) -> Result<Vec<T>> {
        const BLOCK: usize = 1 << 16;
        let Values { path, npy, order, w, h } = self;
        let mut reader = npy.into_inner();
        let mut values = Vec::with_capacity(w * h);
        let mut block = vec![0u8; BLOCK * N];
        while values.len() < w * h {
            let bytes = &mut block[..(w * h - values.len()).min(BLOCK) * N];
            reader.read_exact(bytes).map_err(|e| npy_error(path, e))?;
            let items = bytes.chunks_exact(N).map(|item| decode(item.try_into().expect("N bytes")));
            values.extend(items);
        }
        Ok(match order {
            Order::C => values,
            // Fortran order stores column x at values[x * h..(x + 1) * h].
            Order::Fortran => (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| values[x * h + y])
                .collect(),
        })
    }
}

/// Maps npyz's I/O errors: an early end of file is truncation, other bad content corruption.
fn npy_error(path: &Path, err: std::io::Error) -> Error {
    match err.kind() {
        std::io::ErrorKind::UnexpectedEof => {
            Error::decoding(path, "truncated NPY (unexpected end of file)")
        }
        std::io::ErrorKind::InvalidData => {
            Error::decoding(path, format!("corrupt NPY header ({err})"))
        }
        _ => Error::io(path, err),
    }
}

/// Reads a 2-D float32 `.npy` matrix (as [`write_npy_matrix_f32`] writes it): `(rows, cols,
/// row-major values)`. Zero rows are fine (a frame without BSP descriptors).
pub fn read_npy_matrix_f32(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let Npy2d { reader, file_len, data_offset, shape: [rows, cols] } =
        open_2d(&Source::File(path))?;
    let need = rows.checked_mul(cols).and_then(|n| n.checked_mul(4));
    if need.is_none_or(|n| n > file_len.saturating_sub(data_offset)) {
        return Err(Error::decoding(path, format!("truncated NPY: a {rows}x{cols} f32 matrix")));
    }
    let npy = NpyFile::new(reader).map_err(|e| npy_error(path, e))?;
    if npy.dtype().descr() != "'<f4'" || npy.order() != Order::C {
        return Err(Error::unsupported(
            path,
            format!(
                "NPY dtype {} in {:?} order; expected '<f4' in C order",
                npy.dtype().descr(),
                npy.order()
            ),
        ));
    }
    let (rows, cols) = (rows as usize, cols as usize);
    let values = Values { path, npy, order: Order::C, w: cols, h: rows };
    Ok((rows, cols, values.read(f32::from_le_bytes)?))
}

/// Writes `grid` as a little-endian float32 `.npy` of shape `(height, width)`, atomically.
pub fn write_npy_f32(path: &Path, grid: &Grid<f32>) -> Result<()> {
    write_npy_matrix_f32(path, grid.height(), grid.width(), grid.data())
}

/// Writes a row-major `rows x cols` matrix as a little-endian float32 `.npy`, atomically.
///
/// `data.len()` must be `rows * cols` (else [`Error::Input`]).
pub fn write_npy_matrix_f32(path: &Path, rows: usize, cols: usize, data: &[f32]) -> Result<()> {
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(Error::input(format!(
            "cannot write {}: {} values do not make a {rows}x{cols} matrix",
            path.display(),
            data.len()
        )));
    }
    let header = npy_header_v1("<f4", &[rows, cols]);
    write_atomic(path, |w| {
        w.write_all(&header)?;
        // Rows of bytes at a time: one syscall-sized buffer per row keeps memory flat.
        for row in data.chunks(cols.max(1)) {
            let bytes: Vec<u8> = row.iter().flat_map(|v| v.to_le_bytes()).collect();
            w.write_all(&bytes)?;
        }
        Ok(())
    })
}

/// The version 1.0 preamble and header numpy itself writes: the dict padded with spaces so
/// that the data starts at a multiple of 64 bytes, ending in a newline.
fn npy_header_v1(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text =
        if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut dict =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    let unpadded = NPY_MAGIC.len() + 2 + 2 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len());
    out.extend_from_slice(NPY_MAGIC);
    out.extend_from_slice(&[1, 0]);
    // Shapes are two small numbers, so the dict always fits the v1 u16 length field.
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_64_byte_aligned_and_parsable() {
        let h = npy_header_v1("<f4", &[480, 640]);
        assert_eq!(h.len() % 64, 0);
        assert_eq!(*h.last().unwrap(), b'\n');
        let text = String::from_utf8_lossy(&h[10..]);
        assert_eq!(parse_shape(&text), Some(vec![480, 640]));
        let header = npyz::NpyHeader::from_reader(&h[..]).unwrap();
        assert_eq!(header.shape(), &[480, 640]);
    }

    #[test]
    fn parse_shape_forms() {
        assert_eq!(parse_shape("{'shape': (3,), }"), Some(vec![3]));
        assert_eq!(parse_shape("{'shape': (), }"), Some(vec![]));
        assert_eq!(parse_shape("{\"shape\": [2, 5]}"), Some(vec![2, 5]));
        assert_eq!(parse_shape("{'shape': (2L, 5L)}"), Some(vec![2, 5]));
        assert_eq!(parse_shape("{'shape': (-2, 5)}"), None);
        assert_eq!(parse_shape("{'shape': (99999999999999999999999, 5)}"), None);
        assert_eq!(parse_shape("{'descr': '<f4'}"), None);
    }
}
