//! shape_index.wgsl against `curvature_maps` + `shape_index_maps`.

use crate::support::{engine_or_skip, CLASS_AGREEMENT, MAP_ABSOLUTE, MAP_RELATIVE};
use clothsort::gpu::shape_index;
use clothsort::gpu::{DerivativeMaps, GpuEngine, ShapeIndexMaps};
use kernels_ref::bspline_surface::SurfaceMaps;
use kernels_ref::curvature::curvature_maps;
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::rng::SplitMix64;
use kernels_ref::shape_index::shape_index_maps;
use std::time::Instant;

/// k1 and k2 may differ by the float tolerance relative to the CPU value...
const K_RELATIVE: f32 = MAP_RELATIVE;
/// ...or absolute (curvatures near zero).
const K_ABSOLUTE: f32 = MAP_ABSOLUTE;
/// Shape index, absolute (lavapipe's atan2 alone differs by up to ~2.2e-6).
const SI_ABSOLUTE: f32 = MAP_ABSOLUTE;
// Class labels: at least CLASS_AGREEMENT identical (edges and the planar threshold may flip
// a few).

/// Owned derivative maps of one test surface.
struct Surface {
    width: usize,
    height: usize,
    zx: Vec<f32>,
    zy: Vec<f32>,
    zxx: Vec<f32>,
    zxy: Vec<f32>,
    zyy: Vec<f32>,
}

impl Surface {
    /// Samples `derivatives(x, y) -> [zx, zy, zxx, zxy, zyy]` at every pixel.
    fn from_fn(
        width: usize,
        height: usize,
        mut derivatives: impl FnMut(f64, f64) -> [f64; 5],
    ) -> Self {
        let mut s = Surface {
            width,
            height,
            zx: Vec::new(),
            zy: Vec::new(),
            zxx: Vec::new(),
            zxy: Vec::new(),
            zyy: Vec::new(),
        };
        for y in 0..height {
            for x in 0..width {
                let d = derivatives(x as f64, y as f64).map(|v| v as f32);
                s.zx.push(d[0]);
                s.zy.push(d[1]);
                s.zxx.push(d[2]);
                s.zxy.push(d[3]);
                s.zyy.push(d[4]);
            }
        }
        s
    }

    fn maps(&self) -> DerivativeMaps<'_> {
        DerivativeMaps {
            width: self.width,
            height: self.height,
            zx: &self.zx,
            zy: &self.zy,
            zxx: &self.zxx,
            zxy: &self.zxy,
            zyy: &self.zyy,
        }
    }

    /// The CPU twin: `curvature_maps` then `shape_index_maps` over the whole image.
    fn cpu(&self, planar_tolerance: f64) -> ShapeIndexMaps {
        let (w, h) = (self.width, self.height);
        let grid = |v: &Vec<f32>| Grid::from_vec(w, h, v.clone());
        let surface = SurfaceMaps {
            z: Grid::new(w, h, 0.0),
            zx: grid(&self.zx),
            zy: grid(&self.zy),
            zxx: grid(&self.zxx),
            zxy: grid(&self.zxy),
            zyy: grid(&self.zyy),
        };
        let everywhere = Mask::new(w, h, true);
        let (k1, k2) = curvature_maps(&surface, &everywhere);
        let (si, classes) = shape_index_maps(&k1, &k2, &everywhere, planar_tolerance);
        ShapeIndexMaps {
            width: w,
            height: h,
            k1: k1.into_vec(),
            k2: k2.into_vec(),
            shape_index: si.into_vec(),
            classes: classes.into_vec(),
        }
    }
}

/// Largest differences of a GPU result from the CPU one.
#[derive(Debug)]
struct Differences {
    /// max |gpu - cpu| / max(|cpu|, K_ABSOLUTE / K_RELATIVE), so that <= K_RELATIVE means
    /// "within K_RELATIVE relative or K_ABSOLUTE absolute".
    k_scaled: f32,
    k_absolute: f32,
    shape_index: f32,
    class_agreement: f64,
    /// Pixels where exactly one side is NaN (k) - must be none.
    k_nan_mismatches: usize,
}

fn compare(gpu: &ShapeIndexMaps, cpu: &ShapeIndexMaps) -> Differences {
    assert_eq!((gpu.width, gpu.height), (cpu.width, cpu.height));
    let n = cpu.k1.len();
    assert_eq!(gpu.k1.len(), n);
    assert_eq!(gpu.classes.len(), n);
    let mut d = Differences {
        k_scaled: 0.0,
        k_absolute: 0.0,
        shape_index: 0.0,
        class_agreement: 0.0,
        k_nan_mismatches: 0,
    };
    let floor = K_ABSOLUTE / K_RELATIVE;
    for (g, c) in [(&gpu.k1, &cpu.k1), (&gpu.k2, &cpu.k2)] {
        for (&g, &c) in g.iter().zip(c) {
            if g.is_nan() || c.is_nan() {
                d.k_nan_mismatches += (g.is_nan() != c.is_nan()) as usize;
                continue;
            }
            let diff = (g - c).abs();
            d.k_absolute = d.k_absolute.max(diff);
            d.k_scaled = d.k_scaled.max(diff / c.abs().max(floor));
        }
    }
    // Where only one side is planar (|k| on the tolerance) the shape index has no value to
    // compare; those pixels count against the class agreement instead.
    for (&g, &c) in gpu.shape_index.iter().zip(&cpu.shape_index) {
        if !(g.is_nan() || c.is_nan()) {
            d.shape_index = d.shape_index.max((g - c).abs());
        }
    }
    let same = gpu.classes.iter().zip(&cpu.classes).filter(|(g, c)| g == c).count();
    d.class_agreement = same as f64 / n.max(1) as f64;
    d
}

/// Runs both twins, prints the differences and checks them against the tolerances.
fn check_conformance(engine: &GpuEngine, name: &str, surface: &Surface, planar_tolerance: f64) {
    let gpu = shape_index::run(engine, &surface.maps(), planar_tolerance).unwrap();
    let cpu = surface.cpu(planar_tolerance);
    let d = compare(&gpu, &cpu);
    println!("{name} {}x{}: {d:?}", surface.width, surface.height);
    assert_eq!(d.k_nan_mismatches, 0, "{name}: NaN curvatures differ");
    assert!(d.k_scaled <= K_RELATIVE, "{name}: k differs: {d:?}");
    assert!(d.shape_index <= SI_ABSOLUTE, "{name}: shape index differs: {d:?}");
    assert!(d.class_agreement >= CLASS_AGREEMENT, "{name}: classes differ: {d:?}");
}

/// Random derivatives over several orders of magnitude, with planar points, exact umbilics,
/// exact zeros and NaN (missing depth) sprinkled in.
fn random_surface(width: usize, height: usize, seed: u64) -> Surface {
    let mut rng = SplitMix64::new(seed);
    let mut uniform = move |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();
    let mut values = Vec::with_capacity(width * height);
    for _ in 0..width * height {
        let kind = uniform(0.0, 1.0);
        let scale = 10f64.powf(uniform(-3.5, 0.5));
        let slope = uniform(-2.0, 2.0);
        let mut d = [
            slope,
            uniform(-2.0, 2.0),
            scale * uniform(-1.0, 1.0),
            scale * uniform(-1.0, 1.0),
            scale * uniform(-1.0, 1.0),
        ];
        if kind < 0.01 {
            // Umbilic on a flat slope: zx = zy = 0, zxx = zyy, zxy = 0.
            d = [0.0, 0.0, d[2], 0.0, d[2]];
        } else if kind < 0.015 {
            d = [0.0; 5];
        } else if kind < 0.02 {
            d[(kind * 1000.0) as usize % 5] = f64::NAN;
        }
        values.push(d);
    }
    let mut pixels = values.into_iter();
    Surface::from_fn(width, height, |_, _| pixels.next().unwrap())
}

#[test]
fn shape_index_matches_cpu_on_random_derivatives() {
    let Some(engine) = engine_or_skip() else { return };
    println!("adapter: {}", engine.adapter_name());
    for (seed, tolerance) in [(1, 1e-2), (2, 1e-3), (3, 0.0)] {
        check_conformance(&engine, "random", &random_surface(640, 480, seed), tolerance);
    }
}

/// Pixel coordinates centred on the image, in mm at `mm_per_pixel`.
fn centred(width: usize, height: usize, mm_per_pixel: f64) -> impl Fn(f64, f64) -> (f64, f64) {
    move |x, y| ((x - width as f64 / 2.0) * mm_per_pixel, (y - height as f64 / 2.0) * mm_per_pixel)
}

/// z = sqrt(R^2 - x^2 - y^2): a cap, k1 = k2 = -1/R everywhere (umbilic).
fn sphere_cap(width: usize, height: usize, radius: f64, mm_per_pixel: f64) -> Surface {
    let at = centred(width, height, mm_per_pixel);
    Surface::from_fn(width, height, |px, py| {
        let (x, y) = at(px, py);
        let z = (radius * radius - x * x - y * y).sqrt();
        let z3 = z * z * z;
        [
            -x / z,
            -y / z,
            -(radius * radius - y * y) / z3,
            -x * y / z3,
            -(radius * radius - x * x) / z3,
        ]
    })
}

/// z = sqrt(R^2 - x^2): a ridge along y, k1 = 0, k2 = -1/R.
fn cylinder(width: usize, height: usize, radius: f64, mm_per_pixel: f64) -> Surface {
    let at = centred(width, height, mm_per_pixel);
    Surface::from_fn(width, height, |px, py| {
        let (x, _) = at(px, py);
        let z = (radius * radius - x * x).sqrt();
        [-x / z, 0.0, -radius * radius / (z * z * z), 0.0, 0.0]
    })
}

/// z = (x^2 - y^2) / (2 R): a saddle, k1 = -k2 = 1/R at the centre.
fn saddle(width: usize, height: usize, radius: f64, mm_per_pixel: f64) -> Surface {
    let at = centred(width, height, mm_per_pixel);
    Surface::from_fn(width, height, |px, py| {
        let (x, y) = at(px, py);
        [x / radius, -y / radius, 1.0 / radius, 0.0, -1.0 / radius]
    })
}

/// Fraction of pixels with `class`.
fn class_fraction(maps: &ShapeIndexMaps, class: u8) -> f64 {
    maps.classes.iter().filter(|&&c| c == class).count() as f64 / maps.classes.len() as f64
}

#[test]
fn shape_index_matches_cpu_on_analytic_surfaces() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h, tolerance) = (640, 480, 1e-3);
    // 0.5 mm pixels: the image spans 320 x 240 mm, inside every radius below.
    let sphere = sphere_cap(w, h, 300.0, 0.5);
    let cyl = cylinder(w, h, 250.0, 0.5);
    let sad = saddle(w, h, 400.0, 0.5);
    check_conformance(&engine, "sphere cap", &sphere, tolerance);
    check_conformance(&engine, "cylinder", &cyl, tolerance);
    check_conformance(&engine, "saddle", &sad, tolerance);
    // And the GPU gets the analytic answer itself: cap, ridge, saddle.
    let gpu = |s: &Surface| shape_index::run(&engine, &s.maps(), tolerance).unwrap();
    assert_eq!(class_fraction(&gpu(&sphere), 9), 1.0);
    assert_eq!(class_fraction(&gpu(&cyl), 7), 1.0);
    let sad_gpu = gpu(&sad);
    let centre = h / 2 * w + w / 2;
    assert_eq!(sad_gpu.classes[centre], 5);
    assert!((sad_gpu.k1[centre] - 1.0 / 400.0).abs() < 1e-7);
}

#[test]
fn shape_index_matches_cpu_on_a_full_frame_and_times_it() {
    let Some(engine) = engine_or_skip() else { return };
    let (w, h, tolerance) = (1632, 2464, 1e-2);
    let surface = random_surface(w, h, 7);
    check_conformance(&engine, "random full frame", &surface, tolerance);
    check_conformance(&engine, "sphere full frame", &sphere_cap(w, h, 2000.0, 0.5), 1e-4);
    // A quick timing for the report, not an assertion (warm: pipeline built above).
    let maps = surface.maps();
    let start = Instant::now();
    let runs = 3;
    for _ in 0..runs {
        shape_index::run(&engine, &maps, tolerance).unwrap();
    }
    let gpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    let start = Instant::now();
    for _ in 0..runs {
        surface.cpu(tolerance);
    }
    let cpu_ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    println!(
        "timing {w}x{h}: GPU ({}) {gpu_ms:.1} ms incl. upload and read-back, CPU twin {cpu_ms:.1} ms",
        engine.adapter_name()
    );
}

#[test]
fn chunked_dispatches_give_the_same_maps() {
    let Some(engine) = engine_or_skip() else { return };
    let surface = random_surface(641, 479, 11);
    let whole = shape_index::run(&engine, &surface.maps(), 1e-2).unwrap();
    // 100_001 rounds down to 100_000 pixels per dispatch: 4 chunks, the last one partial.
    let chunked =
        shape_index::run(&engine.with_max_chunk_pixels(100_001), &surface.maps(), 1e-2).unwrap();
    assert_eq!(whole.classes, chunked.classes);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&whole.k1), bits(&chunked.k1));
    assert_eq!(bits(&whole.k2), bits(&chunked.k2));
    assert_eq!(bits(&whole.shape_index), bits(&chunked.shape_index));
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let Some(engine) = engine_or_skip() else { return };
    let surface = random_surface(8, 4, 5);
    let mut maps = surface.maps();
    maps.zxy = &surface.zxy[..31];
    let e = shape_index::run(&engine, &maps, 1e-2).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Input { .. }), "{e}");
    let e = shape_index::run(&engine, &surface.maps(), -1.0).unwrap_err();
    assert!(matches!(e, clothsort::error::Error::Parameter { .. }), "{e}");
    let empty = Surface::from_fn(0, 3, |_, _| [0.0; 5]);
    let out = shape_index::run(&engine, &empty.maps(), 1e-2).unwrap();
    assert!(out.k1.is_empty() && out.classes.is_empty());
    // An odd pixel count, smaller than one workgroup.
    let odd = random_surface(7, 3, 9);
    check_conformance(&engine, "7x3", &odd, 1e-2);
}
