//! Readers and writers against good and bad files: every bad input must give the right
//! error variant with a one-line message, never a panic.

use clothsort::error::Error;
use clothsort::io::{
    read_depth, read_mask, write_atomic, write_npy_f32, write_npy_matrix_f32, write_png_gray8,
    write_png_rgb8, DepthReadOptions, MASK_BACKGROUND, MASK_GARMENT, MASK_TABLE,
};
use kernels_ref::grid::Grid;
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------- fixtures

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data")
}

fn opts() -> DepthReadOptions {
    DepthReadOptions::default()
}

fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn png_l16(width: u32, height: u32, data: &[u16]) -> Vec<u8> {
    let img =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width, height, data.to_vec())
            .unwrap();
    encode(&image::DynamicImage::ImageLuma16(img))
}

fn png_l8(width: u32, height: u32, data: &[u8]) -> Vec<u8> {
    let img = image::GrayImage::from_raw(width, height, data.to_vec()).unwrap();
    encode(&image::DynamicImage::ImageLuma8(img))
}

fn png_rgb8(width: u32, height: u32) -> Vec<u8> {
    let img = image::RgbImage::from_pixel(width, height, image::Rgb([10, 20, 30]));
    encode(&image::DynamicImage::ImageRgb8(img))
}

fn encode(img: &image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

/// A version 1.0 `.npy` with the given header fields and raw data bytes.
fn npy_bytes(descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
    let order = if fortran { "True" } else { "False" };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': {order}, 'shape': {shape}, }}");
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend_from_slice(data);
    out
}

/// A grey PFM; `rows_top_down` are converted to the file's bottom-to-top order.
fn pfm_bytes(width: usize, rows_top_down: &[Vec<f32>], little_endian: bool) -> Vec<u8> {
    let scale = if little_endian { "-1.0" } else { "1.0" };
    let mut out = format!("Pf\n{width} {}\n{scale}\n", rows_top_down.len()).into_bytes();
    for row in rows_top_down.iter().rev() {
        for v in row {
            out.extend_from_slice(&if little_endian { v.to_le_bytes() } else { v.to_be_bytes() });
        }
    }
    out
}

/// Asserts the message is one line and names the file (when given); returns it.
fn one_line(err: &Error, file: Option<&Path>) -> String {
    let text = err.to_string();
    assert!(!text.contains('\n'), "multi-line message: {text:?}");
    if let Some(file) = file {
        let name = file.file_name().unwrap().to_string_lossy();
        assert!(text.contains(name.as_ref()), "{text:?} does not name {name}");
    }
    text
}

fn depth_err(path: &Path, opts: &DepthReadOptions) -> Error {
    match read_depth(path, opts) {
        Ok(g) => panic!("{} read as {}x{}", path.display(), g.width(), g.height()),
        Err(e) => e,
    }
}

fn assert_mm(got: &Grid<f32>, want: &[f32]) {
    assert_eq!(got.len(), want.len());
    for (i, (&g, &w)) in got.data().iter().zip(want).enumerate() {
        if w.is_nan() {
            assert!(g.is_nan(), "pixel {i}: {g} should be invalid");
        } else {
            assert!((g - w).abs() <= 1e-4 * w.abs().max(1.0), "pixel {i}: {g} != {w}");
        }
    }
}

// ---------------------------------------------------------------- good files

#[test]
fn real_ctu_depth_pngs_load() {
    for name in ["cloD00023.png", "cloD01158.png", "cloD02321.png"] {
        let path = data_dir().join(name);
        let depth = read_depth(&path, &opts()).unwrap();
        assert_eq!((depth.width(), depth.height()), (640, 480), "{name}");
        let invalid =
            depth.data().iter().filter(|d| d.is_nan()).count() as f64 / depth.len() as f64;
        assert!((0.08..0.16).contains(&invalid), "{name}: {:.1}% invalid", invalid * 100.0);
        let valid: Vec<f32> = depth.data().iter().copied().filter(|d| !d.is_nan()).collect();
        let mean = valid.iter().map(|&d| f64::from(d)).sum::<f64>() / valid.len() as f64;
        // A table under an Xtion: somewhere between half a metre and a few metres, in mm.
        assert!((300.0..5000.0).contains(&mean), "{name}: mean depth {mean} mm");
    }
}

#[test]
fn png_u16_with_scale() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "d.PNG", &png_l16(3, 2, &[0, 10, 65535, 1, 2000, 0]));
    let opts = DepthReadOptions { depth_scale_mm: 0.1, ..opts() };
    let depth = read_depth(&path, &opts).unwrap();
    assert_eq!((depth.width(), depth.height()), (3, 2));
    assert_mm(&depth, &[f32::NAN, 1.0, 6553.5, 0.1, 200.0, f32::NAN]);
}

#[test]
fn tiff_f32_and_u16() {
    use tiff::encoder::{colortype, TiffEncoder};
    let dir = tempfile::tempdir().unwrap();

    let path = dir.path().join("d.tif");
    let data = [f32::NAN, 812.5, 0.0, -3.0, f32::INFINITY, 1000.0];
    let file = std::fs::File::create(&path).unwrap();
    TiffEncoder::new(file).unwrap().write_image::<colortype::Gray32Float>(3, 2, &data).unwrap();
    let depth = read_depth(&path, &opts()).unwrap();
    assert_mm(&depth, &[f32::NAN, 812.5, f32::NAN, f32::NAN, f32::NAN, 1000.0]);

    let path = dir.path().join("d16.TIFF");
    let file = std::fs::File::create(&path).unwrap();
    TiffEncoder::new(file)
        .unwrap()
        .write_image::<colortype::Gray16>(2, 2, &[0u16, 700, 65535, 9])
        .unwrap();
    let depth = read_depth(&path, &opts()).unwrap();
    assert_eq!((depth.width(), depth.height()), (2, 2));
    assert_mm(&depth, &[f32::NAN, 700.0, 65535.0, 9.0]);
}

#[test]
fn npy_dtypes_orders_and_byte_orders() {
    let dir = tempfile::tempdir().unwrap();
    let want = [f32::NAN, 500.0, 1.5, f32::NAN, 2.0, 900.0];
    let f32s = [0.0f32, 500.0, 1.5, f32::NAN, 2.0, 900.0];

    let le: Vec<u8> = f32s.iter().flat_map(|v| v.to_le_bytes()).collect();
    let path = write_file(dir.path(), "f4.npy", &npy_bytes("<f4", false, "(2, 3)", &le));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &want);

    let be: Vec<u8> = f32s.iter().flat_map(|v| v.to_be_bytes()).collect();
    let path = write_file(dir.path(), "f4be.npy", &npy_bytes(">f4", false, "(2, 3)", &be));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &want);

    let f8: Vec<u8> = f32s.iter().flat_map(|&v| f64::from(v).to_le_bytes()).collect();
    let path = write_file(dir.path(), "f8.npy", &npy_bytes("<f8", false, "(2, 3)", &f8));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &want);

    let u2: Vec<u8> = [0u16, 500, 1, 0, 2, 900].iter().flat_map(|v| v.to_le_bytes()).collect();
    let path = write_file(dir.path(), "u2.npy", &npy_bytes("<u2", false, "(2, 3)", &u2));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &[f32::NAN, 500.0, 1.0, f32::NAN, 2.0, 900.0]);

    let i4: Vec<u8> = [0i32, 500, -1, 7, 2, 900].iter().flat_map(|v| v.to_le_bytes()).collect();
    let path = write_file(dir.path(), "i4.npy", &npy_bytes("<i4", false, "(2, 3)", &i4));
    let depth = read_depth(&path, &opts()).unwrap();
    assert_eq!((depth.width(), depth.height()), (3, 2));
    assert_mm(&depth, &[f32::NAN, 500.0, f32::NAN, 7.0, 2.0, 900.0]);

    // Every dtype in big-endian byte order.
    let f8be: Vec<u8> = f32s.iter().flat_map(|&v| f64::from(v).to_be_bytes()).collect();
    let path = write_file(dir.path(), "f8be.npy", &npy_bytes(">f8", false, "(2, 3)", &f8be));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &want);
    let u2be: Vec<u8> = [0u16, 500, 1, 0, 2, 900].iter().flat_map(|v| v.to_be_bytes()).collect();
    let path = write_file(dir.path(), "u2be.npy", &npy_bytes(">u2", false, "(2, 3)", &u2be));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &[f32::NAN, 500.0, 1.0, f32::NAN, 2.0, 900.0]);
    let i4be: Vec<u8> = [0i32, 500, -1, 7, 2, 900].iter().flat_map(|v| v.to_be_bytes()).collect();
    let path = write_file(dir.path(), "i4be.npy", &npy_bytes(">i4", false, "(2, 3)", &i4be));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &[f32::NAN, 500.0, f32::NAN, 7.0, 2.0, 900.0]);

    // More values than one read block (65 536): every value lands in its place.
    let (w, h) = (300usize, 250usize);
    let many: Vec<f32> = (0..w * h).map(|i| 1.0 + i as f32).collect();
    let bytes: Vec<u8> = many.iter().flat_map(|v| v.to_le_bytes()).collect();
    let path = write_file(dir.path(), "many.npy", &npy_bytes("<f4", false, "(250, 300)", &bytes));
    let depth = read_depth(&path, &opts()).unwrap();
    assert_eq!((depth.width(), depth.height()), (w, h));
    assert_mm(&depth, &many);

    // Fortran order stores columns; the reader must hand back the same (y, x) layout.
    let columns = [0.0f32, f32::NAN, 500.0, 2.0, 1.5, 900.0];
    let f: Vec<u8> = columns.iter().flat_map(|v| v.to_le_bytes()).collect();
    let path = write_file(dir.path(), "fortran.npy", &npy_bytes("<f4", true, "(2, 3)", &f));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &want);
}

#[test]
fn pfm_is_flipped_to_top_down() {
    let dir = tempfile::tempdir().unwrap();
    let rows = vec![vec![1.0f32, 2.0, 3.0], vec![0.0, f32::NAN, 6.0]];
    for (name, le) in [("le.pfm", true), ("be.PFM", false)] {
        let path = write_file(dir.path(), name, &pfm_bytes(3, &rows, le));
        let opts = DepthReadOptions { depth_scale_mm: 1000.0, ..opts() };
        let depth = read_depth(&path, &opts).unwrap();
        assert_eq!((depth.width(), depth.height()), (3, 2));
        assert_mm(&depth, &[1000.0, 2000.0, 3000.0, f32::NAN, f32::NAN, 6000.0]);
    }
}

#[test]
fn format_is_sniffed_when_the_extension_is_unknown() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "depth.raw", &png_l16(2, 1, &[5, 6]));
    assert_mm(&read_depth(&path, &opts()).unwrap(), &[5.0, 6.0]);
}

// ---------------------------------------------------------------- bad depth files

#[test]
fn missing_file_is_io() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nope.png");
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Io { .. }), "{err:?}");
    one_line(&err, Some(&path));
}

#[test]
fn empty_files_are_decoding_errors() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["e.png", "e.tiff", "e.npy", "e.pfm", "e.bin"] {
        let path = write_file(dir.path(), name, b"");
        let err = depth_err(&path, &opts());
        assert!(matches!(err, Error::Decoding { .. }), "{name}: {err:?}");
        one_line(&err, Some(&path));
    }
}

#[test]
fn truncated_real_png() {
    let dir = tempfile::tempdir().unwrap();
    let full = std::fs::read(data_dir().join("cloD00023.png")).unwrap();
    for cut in [full.len() / 2, 40, 12] {
        let path = write_file(dir.path(), "cut.png", &full[..cut]);
        let err = depth_err(&path, &opts());
        assert!(matches!(err, Error::Decoding { .. }), "cut at {cut}: {err:?}");
        one_line(&err, Some(&path));
    }
}

#[test]
fn random_bytes_with_known_extensions() {
    let dir = tempfile::tempdir().unwrap();
    // Deterministic junk: a small LCG, so the test never depends on a random seed.
    let mut state = 0x2545_f491_u32;
    let junk: Vec<u8> = (0..4096)
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        })
        .collect();
    for name in ["r.png", "r.tiff", "r.tif", "r.npy", "r.pfm"] {
        let path = write_file(dir.path(), name, &junk);
        let err = depth_err(&path, &opts());
        assert!(matches!(err, Error::Decoding { .. }), "{name}: {err:?}");
        let text = one_line(&err, Some(&path));
        assert!(text.starts_with("cannot decode"), "{text}");
    }
    // Right magic, junk after it.
    for (name, magic) in [
        ("m.png", &b"\x89PNG\r\n\x1a\n"[..]),
        ("m.tif", b"II*\0"),
        ("m2.tif", b"MM\0*"),
        ("m.npy", b"\x93NUMPY\x01\x00"),
        ("m.pfm", b"Pf\n"),
    ] {
        let mut bytes = magic.to_vec();
        bytes.extend_from_slice(&junk);
        let path = write_file(dir.path(), name, &bytes);
        let err = depth_err(&path, &opts());
        one_line(&err, Some(&path));
    }
}

#[test]
fn content_of_another_format_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "really_png.npy", &png_l16(2, 2, &[1, 2, 3, 4]));
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Decoding { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("PNG"));
}

#[test]
fn unknown_extension_and_content_is_unsupported() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "depth.jpg", b"\xff\xd8\xff\xe0 not a depth map");
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    one_line(&err, Some(&path));
}

#[test]
fn eight_bit_and_colour_pngs_are_unsupported() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "d8.png", &png_l8(2, 2, &[1, 2, 3, 4]));
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("8-bit PNG cannot hold depth"));

    let path = write_file(dir.path(), "rgb.png", &png_rgb8(2, 2));
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("RGB"));
}

#[test]
fn unsupported_tiffs() {
    use tiff::encoder::{colortype, TiffEncoder};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rgb.tif");
    let file = std::fs::File::create(&path).unwrap();
    TiffEncoder::new(file)
        .unwrap()
        .write_image::<colortype::RGB8>(2, 1, &[1u8, 2, 3, 4, 5, 6])
        .unwrap();
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    one_line(&err, Some(&path));

    let path = dir.path().join("g8.tif");
    let file = std::fs::File::create(&path).unwrap();
    TiffEncoder::new(file).unwrap().write_image::<colortype::Gray8>(2, 1, &[1u8, 2]).unwrap();
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    one_line(&err, Some(&path));

    let path = dir.path().join("u32.tif");
    let file = std::fs::File::create(&path).unwrap();
    TiffEncoder::new(file).unwrap().write_image::<colortype::Gray32>(2, 1, &[1u32, 2]).unwrap();
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    one_line(&err, Some(&path));
}

#[test]
fn truncated_tiff() {
    use tiff::encoder::{colortype, TiffEncoder};
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::io::Cursor::new(Vec::new());
    let data: Vec<f32> = (0..64 * 64).map(|i| i as f32).collect();
    TiffEncoder::new(&mut bytes)
        .unwrap()
        .write_image::<colortype::Gray32Float>(64, 64, &data)
        .unwrap();
    let bytes = bytes.into_inner();
    // The encoder puts the directory after the data, so any cut loses the header's target.
    for cut in [bytes.len() / 2, bytes.len() - 20, 8] {
        let path = write_file(dir.path(), "cut.tiff", &bytes[..cut]);
        let err = depth_err(&path, &opts());
        assert!(matches!(err, Error::Decoding { .. }), "cut at {cut}: {err:?}");
        one_line(&err, Some(&path));
    }
}

#[test]
fn npy_bad_dtype_or_rank() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "u1.npy", &npy_bytes("|u1", false, "(2, 2)", &[1, 2, 3, 4]));
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("u1"));

    let data: Vec<u8> = (0..8).flat_map(|v| (v as f32).to_le_bytes()).collect();
    let path = write_file(dir.path(), "3d.npy", &npy_bytes("<f4", false, "(2, 2, 2)", &data));
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    one_line(&err, Some(&path));

    let path = write_file(dir.path(), "1d.npy", &npy_bytes("<f4", false, "(8,)", &data));
    assert!(matches!(depth_err(&path, &opts()), Error::Unsupported { .. }));

    let path = write_file(dir.path(), "c8.npy", &npy_bytes("<c8", false, "(2, 2)", &data));
    assert!(matches!(depth_err(&path, &opts()), Error::Unsupported { .. }));
}

#[test]
fn npy_huge_or_truncated_shape() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = [0u8; 16];
    for (name, shape) in [
        ("huge.npy", "(100000, 100000)"),
        ("overflow.npy", "(18446744073709551615, 18446744073709551615)"),
    ] {
        let path = write_file(dir.path(), name, &npy_bytes("<f4", false, shape, &tiny));
        let err = depth_err(&path, &opts());
        assert!(matches!(err, Error::Limits { .. }), "{name}: {err:?}");
        assert!(one_line(&err, Some(&path)).contains("`max_pixels`"));
    }
    // Within the pixel limit, but the data is missing: truncation, checked before allocating.
    let path = write_file(dir.path(), "short.npy", &npy_bytes("<f4", false, "(8000, 8000)", &tiny));
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Decoding { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("truncated"));

    // Header length field pointing past the end of the file.
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&60000u16.to_le_bytes());
    bytes.extend_from_slice(b"{'descr': '<f4'");
    let path = write_file(dir.path(), "hdr.npy", &bytes);
    assert!(matches!(depth_err(&path, &opts()), Error::Decoding { .. }));

    // Version 2 header with a 4 GB length.
    let mut bytes = b"\x93NUMPY\x02\x00".to_vec();
    bytes.extend_from_slice(&u32::MAX.to_le_bytes());
    let path = write_file(dir.path(), "v2.npy", &bytes);
    assert!(matches!(depth_err(&path, &opts()), Error::Decoding { .. }));

    // Zero-sized array.
    let path = write_file(dir.path(), "zero.npy", &npy_bytes("<f4", false, "(0, 5)", &[]));
    assert!(matches!(depth_err(&path, &opts()), Error::Input { .. }));
}

#[test]
fn pfm_bad_headers_and_data() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "colour.pfm", b"PF\n1 1\n-1.0\n\0\0\0\0\0\0\0\0\0\0\0\0");
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    one_line(&err, Some(&path));

    let mut bytes = pfm_bytes(4, &[vec![1.0; 4], vec![2.0; 4]], true);
    bytes.truncate(bytes.len() - 5);
    let path = write_file(dir.path(), "short.pfm", &bytes);
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Decoding { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("truncated"));

    let path = write_file(dir.path(), "absurd.pfm", b"Pf\n4000000000 4000000000\n-1.0\n\0\0\0\0");
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Limits { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("`max_pixels`"));

    let path = write_file(dir.path(), "zero.pfm", b"Pf\n0 7\n-1.0\n");
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Input { .. }), "{err:?}");
    one_line(&err, Some(&path));

    for (name, header) in [
        ("neg.pfm", &b"Pf\n-4 2\n-1.0\n"[..]),
        ("text.pfm", b"Pf\nfour 2\n-1.0\n"),
        ("noscale.pfm", b"Pf\n4 2\n"),
        ("zeroscale.pfm", b"Pf\n1 1\n0\n\0\0\0\0"),
        ("long.pfm", b"Pf\n99999999999999999999999999 2\n-1.0\n"),
    ] {
        let path = write_file(dir.path(), name, header);
        let err = depth_err(&path, &opts());
        assert!(matches!(err, Error::Decoding { .. }), "{name}: {err:?}");
        one_line(&err, Some(&path));
    }
}

#[test]
fn max_pixels_is_checked_for_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let small = DepthReadOptions { max_pixels: 5, ..opts() };
    let f32s: Vec<u8> = [1.0f32; 6].iter().flat_map(|v| v.to_le_bytes()).collect();
    let png = write_file(dir.path(), "a.png", &png_l16(3, 2, &[1; 6]));
    let npy = write_file(dir.path(), "a.npy", &npy_bytes("<f4", false, "(2, 3)", &f32s));
    let pfm = write_file(dir.path(), "a.pfm", &pfm_bytes(3, &[vec![1.0; 3], vec![1.0; 3]], true));
    let tif = dir.path().join("a.tif");
    let file = std::fs::File::create(&tif).unwrap();
    tiff::encoder::TiffEncoder::new(file)
        .unwrap()
        .write_image::<tiff::encoder::colortype::Gray16>(3, 2, &[1u16; 6])
        .unwrap();
    for path in [png, npy, pfm, tif] {
        let err = depth_err(&path, &small);
        assert!(matches!(err, Error::Limits { .. }), "{}: {err:?}", path.display());
        assert!(one_line(&err, Some(&path)).contains("`max_pixels` 5"));
        read_depth(&path, &opts()).unwrap();
    }
}

#[test]
fn all_invalid_depth_is_an_input_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "zeros.png", &png_l16(4, 4, &[0; 16]));
    let err = depth_err(&path, &opts());
    assert!(matches!(err, Error::Input { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("no valid depth pixels"));

    let nans: Vec<u8> = [f32::NAN, -1.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let path = write_file(dir.path(), "nans.npy", &npy_bytes("<f4", false, "(1, 2)", &nans));
    assert!(matches!(depth_err(&path, &opts()), Error::Input { .. }));
}

#[test]
fn bad_scale_is_a_parameter_error_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "a.png", &png_l16(1, 1, &[1]));
    for scale in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        let err = depth_err(&path, &DepthReadOptions { depth_scale_mm: scale, ..opts() });
        assert!(matches!(err, Error::Parameter { .. }), "{scale}: {err:?}");
        assert_eq!(err.exit_code(), 2);
        one_line(&err, None);
    }
    assert_eq!(depth_err(&dir.path().join("missing.png"), &opts()).exit_code(), 1);
}

// ---------------------------------------------------------------- masks

#[test]
fn mask_labels_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "m.png", &png_l8(3, 1, &[0, 1, 2]));
    let mask = read_mask(&path, 3, 1, 100).unwrap();
    assert_eq!(mask.data(), &[MASK_BACKGROUND, MASK_TABLE, MASK_GARMENT]);
}

#[test]
fn binary_masks_map_to_garment_on_table() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "m.png", &png_l8(4, 1, &[0, 255, 255, 0]));
    let mask = read_mask(&path, 4, 1, 100).unwrap();
    assert_eq!(mask.data(), &[MASK_TABLE, MASK_GARMENT, MASK_GARMENT, MASK_TABLE]);

    let path = write_file(dir.path(), "m16.png", &png_l16(2, 1, &[65535, 0]));
    assert_eq!(read_mask(&path, 2, 1, 100).unwrap().data(), &[MASK_GARMENT, MASK_TABLE]);
}

#[test]
fn bad_masks() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path(), "m.png", &png_l8(3, 1, &[0, 1, 2]));
    let err = read_mask(&path, 4, 1, 100).unwrap_err();
    assert!(matches!(err, Error::Input { .. }), "{err:?}");
    let text = one_line(&err, Some(&path));
    assert!(text.contains("is 3x1 but depth is 4x1"), "{text}");

    let path = write_file(dir.path(), "empty_mask.png", &png_l8(2, 2, &[0, 0, 0, 0]));
    let err = read_mask(&path, 2, 2, 100).unwrap_err();
    assert!(matches!(err, Error::Input { .. }), "{err:?}");
    assert!(one_line(&err, Some(&path)).contains("no garment"));

    let path = write_file(dir.path(), "table_only.png", &png_l8(2, 1, &[0, 1]));
    // 0/1 with no 2 reads as binary: the 1 is the garment.
    assert_eq!(read_mask(&path, 2, 1, 100).unwrap().data(), &[MASK_TABLE, MASK_GARMENT]);

    let path = write_file(dir.path(), "aa.png", &png_l8(3, 1, &[0, 128, 255]));
    let err = read_mask(&path, 3, 1, 100).unwrap_err();
    assert!(matches!(err, Error::Input { .. }), "{err:?}");
    one_line(&err, Some(&path));

    let path = write_file(dir.path(), "rgb_mask.png", &png_rgb8(2, 2));
    let err = read_mask(&path, 2, 2, 100).unwrap_err();
    assert!(matches!(err, Error::Unsupported { .. }), "{err:?}");
    one_line(&err, Some(&path));

    let path = write_file(dir.path(), "junk_mask.png", b"definitely not a png");
    let err = read_mask(&path, 2, 2, 100).unwrap_err();
    assert!(matches!(err, Error::Decoding { .. }), "{err:?}");
    one_line(&err, Some(&path));

    let path = write_file(dir.path(), "big_mask.png", &png_l8(3, 1, &[0, 1, 2]));
    let err = read_mask(&path, 3, 1, 2).unwrap_err();
    assert!(matches!(err, Error::Limits { .. }), "{err:?}");
}

// ---------------------------------------------------------------- writers

#[test]
fn npy_writers_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let grid = Grid::from_fn(4, 3, |x, y| 100.0 + (10 * y + x) as f32);
    let path = dir.path().join("g.npy");
    write_npy_f32(&path, &grid).unwrap();
    let back = read_depth(&path, &opts()).unwrap();
    assert_eq!(back, grid);
    // The header is what numpy writes: 64-byte aligned, shape (rows, cols).
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!((bytes.len() - 4 * 12) % 64, 0);
    assert!(String::from_utf8_lossy(&bytes[..128]).contains("'shape': (3, 4)"));

    let path = dir.path().join("m.npy");
    write_npy_matrix_f32(&path, 2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
    let back = read_depth(&path, &opts()).unwrap();
    assert_eq!((back.width(), back.height()), (3, 2));
    assert_eq!(back.data(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);

    let err = write_npy_matrix_f32(&path, 2, 2, &[1.0]).unwrap_err();
    assert!(matches!(err, Error::Input { .. }), "{err:?}");
}

#[test]
fn png_writers_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let labels = Grid::from_fn(5, 2, |x, _| if x < 2 { MASK_TABLE } else { MASK_GARMENT });
    let path = dir.path().join("labels.png");
    write_png_gray8(&path, &labels).unwrap();
    assert_eq!(read_mask(&path, 5, 2, 100).unwrap(), labels);

    let rgb: Vec<u8> = (0..2 * 3 * 3).map(|v| v as u8 * 10).collect();
    let path = dir.path().join("rgb.png");
    write_png_rgb8(&path, 3, 2, &rgb).unwrap();
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!(back.dimensions(), (3, 2));
    assert_eq!(back.into_raw(), rgb);

    let err = write_png_rgb8(&path, 3, 2, &rgb[1..]).unwrap_err();
    assert!(matches!(err, Error::Input { .. }), "{err:?}");
    // The failed write left the earlier file intact.
    assert_eq!(image::open(&path).unwrap().to_rgb8().dimensions(), (3, 2));
}

#[test]
fn atomic_write_into_missing_directory_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no_such_dir").join("out.png");
    let err = write_png_gray8(&path, &Grid::new(2, 2, 7u8)).unwrap_err();
    assert!(matches!(err, Error::Io { .. }), "{err:?}");
    one_line(&err, Some(&path));
    assert!(!path.exists());
    assert!(!dir.path().join("no_such_dir").exists());
}

#[test]
fn atomic_write_replaces_an_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let path =
        write_file(dir.path(), "out.json", b"{\"old\": true, \"padding\": \"xxxxxxxxxxxxxxxx\"}");
    write_atomic(&path, |w| w.write_all(b"{}")).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"{}");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "a temporary file was left behind"
    );
}
