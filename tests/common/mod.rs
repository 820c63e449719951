//! Shared helpers of the integration tests: synthetic depth frames over a flat table, label
//! masks, parameter sets, pipeline runs and small PNG encoders.
#![allow(dead_code)] // each test crate uses its own subset

use clothsort::features::{extract_features, FrameFeatures, Maps};
use clothsort::params::{CheckedParams, FeatureParams};
use kernels_ref::curvature::principal_curvatures;
use kernels_ref::grid::Grid;
use std::path::{Path, PathBuf};

/// Depth of the synthetic table (mm). The table is fronto-parallel, so whatever the
/// intrinsics, the fitted plane is `z = TABLE_MM` and height = `TABLE_MM - depth` exactly.
pub const TABLE_MM: f64 = 1000.0;

pub const LABEL_TABLE: u8 = 1;
pub const LABEL_GARMENT: u8 = 2;

/// The GPU backend, or `None` (with a note) when this machine has no adapter; under
/// `CI=true` a missing adapter fails the test instead, so CI never passes by skipping.
pub fn gpu_or_skip() -> Option<clothsort::features::Backend> {
    use clothsort::features::{Backend, BackendChoice};
    // A missing adapter fails unless CLOTHSORT_SKIP_GPU_TESTS=1 (engine_for_tests).
    clothsort::gpu::engine_for_tests()?;
    Some(Backend::open(BackendChoice::Gpu).expect("the adapter just found opens"))
}

/// The small dataset the learning and sorting tests train on: shirt, jeans and towel x 3
/// items (0-2) x 2 configurations at 320x240, stereo, seed 2.
pub fn tiny_synth_params() -> clothsort::synth::SynthParams {
    clothsort::synth::SynthParams {
        categories: vec!["shirt".into(), "jeans".into(), "towel".into()],
        items_per_class: 3,
        configs_per_item: 2,
        width: 320,
        height: 240,
        sensors: vec![clothsort::synth::Sensor::Stereo],
        seed: 2,
        ..clothsort::synth::SynthParams::default()
    }
}

/// Synthesises `p` into `dir/data` and extracts every frame's features on the CPU (cached in
/// `dir/cache`): the manifest and the frames.
pub fn synth_frames(
    dir: &Path,
    p: &clothsort::synth::SynthParams,
) -> (PathBuf, Vec<clothsort::dataset::FrameRecord>) {
    use clothsort::features::Backend;
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let s = clothsort::synth::synthesize(&p.clone().check().unwrap(), &data, false).unwrap();
    let m = clothsort::io::Manifest::read(&s.manifest).unwrap();
    let cache = dir.join("cache");
    let params = CheckedParams::default();
    let frames =
        clothsort::dataset::load_frames(&m, &data, &cache, &params, &Backend::cpu(), 2, 1 << 26)
            .unwrap();
    (s.manifest, frames)
}

/// A model of `blocks` with an `atoms`-word codebook (sampled from 4000 descriptors per 8
/// atoms) and the default classifier, trained on `frames` and saved as `path`.
pub fn save_model(
    frames: &[clothsort::dataset::FrameRecord],
    blocks: &str,
    atoms: usize,
    path: &Path,
) -> PathBuf {
    use clothsort::fusion::CodebookSettings;
    let codebook = CodebookSettings { atoms, sample: 500 * atoms, ..CodebookSettings::default() };
    let blocks = blocks.parse().unwrap();
    let classifier = Default::default();
    let model = clothsort::model::Model::train(
        frames,
        Default::default(),
        &blocks,
        &codebook,
        &classifier,
        0,
    )
    .unwrap();
    model.save(path).unwrap();
    path.to_path_buf()
}

/// `tests/data` of the package.
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data")
}

/// The real CTU depth map `name` (e.g. "cloD01158").
pub fn real_frame(name: &str) -> PathBuf {
    data_dir().join(format!("{name}.png"))
}

/// A depth frame (mm) whose height above the table at pixel `(x, y)` is `height(x, y)` (mm).
pub fn depth_frame(w: usize, h: usize, height: impl Fn(f64, f64) -> f64) -> Grid<f32> {
    Grid::from_fn(w, h, |x, y| (TABLE_MM - height(x as f64, y as f64)) as f32)
}

/// A label mask: garment where `garment(x, y)`, table elsewhere.
pub fn label_mask(w: usize, h: usize, garment: impl Fn(usize, usize) -> bool) -> Grid<u8> {
    Grid::from_fn(w, h, |x, y| if garment(x, y) { LABEL_GARMENT } else { LABEL_TABLE })
}

/// `lo <= v < hi` for a rectangle test.
pub fn inside(v: usize, lo: usize, hi: usize) -> bool {
    (lo..hi).contains(&v)
}

/// Parameters for analytic shapes at 1 px = 1 mm.
///
/// `control_spacing_px = 8`: the default 16 px spline is tuned for noisy 640x480 sensor data;
/// the synthetic shapes are noise-free and only 50-80 px across, so 8 px controls resolve
/// them (an 80 px sine wave gets 10 controls per period, a 60 mm sphere is nearly quadratic
/// over one 8 px span) while still averaging 64 pixels per control.
/// `planar_tolerance = 1e-3` 1/mm: the default 1e-2 (radius 100 mm) would call the flanks of
/// the gentler shapes (the saddle's 1/100 mm, the sine's inflection zones) planar; 1e-3 is a
/// radius of 1 m, still far above the ~1e-9 numerical noise of a fit to a noise-free plane.
pub fn analytic_params(spacing: f64) -> CheckedParams {
    let mut p = FeatureParams { pixel_mm: Some(1.0), ..FeatureParams::default() };
    p.surface.control_spacing_px = spacing;
    p.shape_index.planar_tolerance = 1e-3;
    p.check().expect("analytic parameters are valid")
}

/// Runs the pipeline with the maps kept.
pub fn run(depth: &Grid<f32>, labels: Option<&Grid<u8>>, p: &CheckedParams) -> FrameFeatures {
    extract_features(depth, labels, p, true).expect("the pipeline runs on a synthetic frame")
}

/// The maps of a frame extracted with `keep_maps`.
pub fn maps(f: &FrameFeatures) -> &Maps {
    f.maps.as_ref().expect("frame extracted with keep_maps")
}

/// Principal curvatures `(k1, k2)`, `k1 >= k2`, of the fitted surface at a pixel (1/mm).
pub fn curvatures(m: &Maps, x: usize, y: usize) -> (f64, f64) {
    let s = &m.surface;
    let d = |g: &Grid<f32>| g[(x, y)] as f64;
    principal_curvatures(d(&s.zx), d(&s.zy), d(&s.zxx), d(&s.zxy), d(&s.zyy))
}

/// Pixels of a `w x h` frame within `radius` px of `(cx, cy)`.
pub fn disc(cx: f64, cy: f64, radius: f64, w: usize, h: usize) -> Vec<(usize, usize)> {
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| (x as f64 - cx).hypot(y as f64 - cy) <= radius)
        .collect()
}

/// Euclidean L2 norm.
pub fn l2(v: &[f32]) -> f64 {
    v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt()
}

/// 16-bit greyscale PNG bytes.
pub fn png_l16(w: u32, h: u32, data: Vec<u16>) -> Vec<u8> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, data).unwrap();
    encode(&image::DynamicImage::ImageLuma16(img))
}

/// 8-bit greyscale PNG bytes.
pub fn png_l8(w: u32, h: u32, data: Vec<u8>) -> Vec<u8> {
    let img = image::GrayImage::from_raw(w, h, data).unwrap();
    encode(&image::DynamicImage::ImageLuma8(img))
}

fn encode(img: &image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

/// Writes `bytes` to `dir/name` and returns the path.
pub fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

/// Decodes an 8-bit greyscale PNG: (width, height, values).
pub fn read_gray8(path: &Path) -> (u32, u32, Vec<u8>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let g = img.as_luma8().unwrap_or_else(|| panic!("{} is not 8-bit grey", path.display()));
    (g.width(), g.height(), g.as_raw().clone())
}

/// The C2 quintic smoothstep: 0 for `t <= 0`, 1 for `t >= 1`, zero slope and curvature at both.
pub fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (t * (6.0 * t - 15.0) + 10.0)
}

/// A window over the rectangle `[x0, x1) x [y0, y1)`: 1 at least `ramp` px inside it, 0
/// outside, C2 in between (garment walls a spline can follow without ringing).
pub fn window(x: f64, y: f64, (x0, x1, y0, y1): (f64, f64, f64, f64), ramp: f64) -> f64 {
    let edge = |v: f64, lo: f64, hi: f64| smoothstep(((v - lo).min(hi - 1.0 - v)) / ramp);
    edge(x, x0, x1) * edge(y, y0, y1)
}

/// Radial profile of a smooth bump: a sphere cap (radius `r`, height `cap`) for distances up
/// to `r1`, then a quintic that matches its value, slope and curvature at `r1` and reaches 0
/// with zero slope and curvature at `r2` (C2 everywhere, curvature of order 1/r throughout).
///
/// A bare cap meets the table with a slope kink (1.4 for r = 60, cap = 25), and a global
/// least-squares spline rings around a kink with only ~0.54x decay per span: the apex
/// curvature would be 10-25% off six spans away. With the C2 fillet it is within 1%.
pub fn smooth_cap(d: f64, r: f64, cap: f64, r1: f64, r2: f64) -> f64 {
    if d <= r1 {
        return (r * r - d * d).sqrt() - (r - cap);
    }
    if d >= r2 {
        return 0.0;
    }
    let s = (r * r - r1 * r1).sqrt();
    let (p0, p1, p2) = (s - (r - cap), -r1 / s, -r * r / (s * s * s));
    let len = r2 - r1;
    let t = (d - r1) / len;
    let (t2, t3, t4, t5) = (t * t, t * t * t, t.powi(4), t.powi(5));
    let h0 = 1.0 - 10.0 * t3 + 15.0 * t4 - 6.0 * t5;
    let h1 = t - 6.0 * t3 + 8.0 * t4 - 3.0 * t5;
    let h2 = (t2 - 3.0 * t3 + 3.0 * t4 - t5) / 2.0;
    h0 * p0 + h1 * p1 * len + h2 * p2 * len * len
}
