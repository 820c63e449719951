//! One frame's GPU features against its CPU features, check by check, with the tolerances of
//! the conformance tests: what `clothsort check-gpu` reports for an adapter, and what
//! `tests/frames/gpu_features.rs` asserts on lavapipe.
//!
//! Every check is a value that must not exceed its limit: a count of differing pixels, a
//! fraction, an L1 distance or a worst scaled difference (`|gpu - cpu| / max(|cpu|, floor)`,
//! i.e. 1e-4 relative or, below the floor, absolute). Drivers may round `atan2` and a few
//! thresholds differently, so class maps and pixel sets are compared by agreement ratio.

use crate::error::{Error, Result};
use crate::features::FrameFeatures;
use kernels_ref::grid::Grid;

// The one table of GPU-against-CPU tolerances: `check-gpu`, `serve --check-gpu` and the
// conformance tests (`tests/gpu_conformance/support.rs`) all read these.

/// Float maps and descriptors: at most 1e-4 relative, or 1e-5 absolute below 0.1.
pub const FLOAT_RELATIVE: f64 = 1e-4;
/// Below this magnitude the float tolerance is absolute: [`FLOAT_ABSOLUTE`].
pub const FLOAT_FLOOR: f64 = 0.1;
/// `FLOAT_RELATIVE * FLOAT_FLOOR`.
pub const FLOAT_ABSOLUTE: f64 = FLOAT_RELATIVE * FLOAT_FLOOR;
/// Shape-index classes: at most this fraction of the pixels may differ.
pub const CLASS_DISAGREEMENT: f64 = 1e-3;
/// Ridge and contour sets: differing pixels as a fraction of the CPU's set (thresholds met
/// to within f32 rounding may move a few).
pub const PIXEL_SET_DISAGREEMENT: f64 = 0.02;
/// Normalised SI histogram: at most this L1 distance (LBP's three levels: three times it).
pub const DENSE_BLOCK_L1: f64 = 1e-3;
/// TSD: a ridge or contour pixel that moves shifts one pair between neighbouring bins.
pub const TSD_L1: f64 = 2e-2;
/// BSP descriptors are sampled on the ridges, so their count may differ by as much.
pub const BSP_COUNT_RELATIVE: f64 = 0.02;
/// Class scores (votes, probabilities): 1e-4 absolute, or relative above 1.
pub const SCORE_TOLERANCE: f64 = 1e-4;

/// One comparison of a GPU result with the CPU's.
#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    /// What is compared, e.g. "height map" or "BSP descriptors".
    pub name: &'static str,
    /// How far apart they are (see the module documentation); infinite where they cannot be
    /// paired (a pixel finite on one side only).
    pub value: f64,
    pub limit: f64,
}

impl Check {
    fn new(name: &'static str, value: f64, limit: f64) -> Check {
        Check { name, value, limit }
    }

    pub fn passed(&self) -> bool {
        self.value <= self.limit
    }
}

/// The checks of `gpu` against `cpu`, two results of the same frame with the same
/// parameters. The map checks need both computed with their maps kept.
pub fn compare_frames(gpu: &FrameFeatures, cpu: &FrameFeatures) -> Vec<Check> {
    let (g, c) = (&gpu.heights, &cpu.heights);
    let mut checks = vec![
        Check::new("garment pixels differing", differing(&g.garment, &c.garment) as f64, 0.0),
        Check::new("height map", worst_scaled(g.height.data(), c.height.data()), FLOAT_RELATIVE),
    ];
    if let (Some(gm), Some(cm)) = (&gpu.maps, &cpu.maps) {
        let (gs, cs) = (&gm.surface, &cm.surface);
        let surface = [
            (&gs.z, &cs.z),
            (&gs.zx, &cs.zx),
            (&gs.zy, &cs.zy),
            (&gs.zxx, &cs.zxx),
            (&gs.zxy, &cs.zxy),
            (&gs.zyy, &cs.zyy),
        ]
        .iter()
        .map(|(a, b)| worst_scaled(a.data(), b.data()))
        .fold(0.0, f64::max);
        let pixels = cm.classes.data().len().max(1) as f64;
        let set = |a: &Grid<bool>, b: &Grid<bool>| differing(a, b) as f64 / b.count().max(1) as f64;
        checks.extend([
            Check::new("B-spline surface and derivatives", surface, FLOAT_RELATIVE),
            Check::new(
                "shape index",
                worst_scaled(gm.shape_index.data(), cm.shape_index.data()),
                FLOAT_RELATIVE,
            ),
            Check::new(
                "shape classes differing (fraction)",
                differing(&gm.classes, &cm.classes) as f64 / pixels,
                CLASS_DISAGREEMENT,
            ),
            Check::new(
                "ridge pixels differing (fraction)",
                set(&gm.ridges, &cm.ridges),
                PIXEL_SET_DISAGREEMENT,
            ),
            Check::new(
                "contour pixels differing (fraction)",
                set(&gm.contours, &cm.contours),
                PIXEL_SET_DISAGREEMENT,
            ),
        ]);
    }
    let (gb, cb) = (&gpu.blocks, &cpu.blocks);
    let bsp_count =
        (gpu.bsp.len() as f64 - cpu.bsp.len() as f64).abs() / cpu.bsp.len().max(1) as f64;
    checks.extend([
        Check::new("SI block L1", l1_distance(&gb.si, &cb.si), DENSE_BLOCK_L1),
        Check::new("LBP block L1", l1_distance(&gb.lbp, &cb.lbp), 3.0 * DENSE_BLOCK_L1),
        Check::new("TSD block L1", l1_distance(&gb.tsd, &cb.tsd), TSD_L1),
        Check::new("BSP count (relative)", bsp_count, BSP_COUNT_RELATIVE),
        descriptors(
            ("BSP descriptors", "BSP descriptors without a partner (fraction)"),
            &gpu.bsp,
            &cpu.bsp,
        ),
        Check::new(
            "FINDDD regions differing",
            (gpu.finddd.len() as f64 - cpu.finddd.len() as f64).abs(),
            0.0,
        ),
        descriptors(
            ("FINDDD descriptors", "FINDDD descriptors without a partner (fraction)"),
            &gpu.finddd,
            &cpu.finddd,
        ),
    ]);
    checks
}

/// Descriptor by descriptor when both sides have as many (the same centres or regions): the
/// worst scaled difference. When the counts differ (a ridge pixel that moved adds or drops a
/// patch), every descriptor of the smaller set must still have a partner within
/// [`FLOAT_RELATIVE`] in the other, but for at most [`BSP_COUNT_RELATIVE`] of them: the check
/// is then that fraction, under the name `<name> without a partner (fraction)`.
fn descriptors<const N: usize>(
    (name, unpaired_name): (&'static str, &'static str),
    gpu: &[[f32; N]],
    cpu: &[[f32; N]],
) -> Check {
    if gpu.len() == cpu.len() {
        return Check::new(
            name,
            worst_scaled(gpu.as_flattened(), cpu.as_flattened()),
            FLOAT_RELATIVE,
        );
    }
    Check::new(unpaired_name, unpaired_fraction(gpu, cpu), BSP_COUNT_RELATIVE)
}

/// The fraction of the smaller of `a` and `b` with no descriptor of the other within
/// [`FLOAT_RELATIVE`] (scaled as [`worst_scaled`]; by brute force: a few thousand patches a
/// frame).
fn unpaired_fraction<const N: usize>(a: &[[f32; N]], b: &[[f32; N]]) -> f64 {
    let (small, large) = if a.len() <= b.len() { (a, b) } else { (b, a) };
    if small.is_empty() {
        return if large.is_empty() { 0.0 } else { 1.0 };
    }
    let unpaired = small
        .iter()
        .filter(|x| !large.iter().any(|y| worst_scaled(&x[..], &y[..]) <= FLOAT_RELATIVE))
        .count();
    unpaired as f64 / small.len() as f64
}

/// The checks of a model's answer on the GPU against its answer on the CPU for the same
/// features: the category, and the score of every label.
pub fn compare_answers(gpu: (&str, &[f64]), cpu: (&str, &[f64])) -> Vec<Check> {
    let scores = if gpu.1.len() == cpu.1.len() {
        gpu.1.iter().zip(cpu.1).map(|(g, c)| (g - c).abs() / c.abs().max(1.0)).fold(0.0, f64::max)
    } else {
        f64::INFINITY
    };
    vec![
        Check::new("category differs", (gpu.0 != cpu.0) as u8 as f64, 0.0),
        Check::new("class scores", scores, SCORE_TOLERANCE),
    ]
}

/// `Ok` when every check passed; else the one-line error that counts the failures and names
/// the first, for `(frame, check)` pairs of `adapter`.
pub fn disagreement<'a>(
    adapter: &str,
    checks: impl IntoIterator<Item = (&'a str, &'a Check)>,
) -> Result<()> {
    let (mut total, mut failed, mut first) = (0, 0, None);
    for (frame, c) in checks {
        total += 1;
        if !c.passed() {
            failed += 1;
            first.get_or_insert_with(|| {
                format!("{frame} {} {:.2e} > {:.0e}", c.name, c.value, c.limit)
            });
        }
    }
    match first {
        None => Ok(()),
        Some(first) => Err(Error::input(format!(
            "{adapter} disagrees with the CPU on {failed} of {total} checks (first: {first})"
        ))),
    }
}

/// `max |a - b| / max(|b|, floor)` over the pairs; NaN on both sides agrees, NaN or an
/// infinity on one side only is infinitely far; different lengths too.
///
/// ```
/// use clothsort::gpu_check::{worst_scaled, FLOAT_RELATIVE};
/// // 1e-5 relative on a large value, 1e-6 absolute on a small one: both within tolerance.
/// let worst = worst_scaled(&[100.001, 0.000_001, f32::NAN], &[100.0, 0.0, f32::NAN]);
/// assert!(worst < FLOAT_RELATIVE);
/// assert_eq!(worst_scaled(&[f32::NAN], &[0.0]), f64::INFINITY);
/// ```
pub fn worst_scaled(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter().zip(b).fold(0.0, |worst, (&x, &y)| {
        let (x, y) = (x as f64, y as f64);
        let d = match (x.is_finite(), y.is_finite()) {
            (true, true) => (x - y).abs() / y.abs().max(FLOAT_FLOOR),
            (false, false) if x.is_nan() == y.is_nan() && (x.is_nan() || x == y) => 0.0,
            _ => f64::INFINITY,
        };
        worst.max(d)
    })
}

/// `sum |a - b|`; infinite for different lengths.
///
/// ```
/// use clothsort::gpu_check::l1_distance;
/// assert!((l1_distance(&[0.5, 0.5], &[0.25, 0.75]) - 0.5).abs() < 1e-12);
/// assert_eq!(l1_distance(&[1.0], &[]), f64::INFINITY);
/// ```
pub fn l1_distance(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y as f64).abs()).sum()
}

/// Cells that differ; every cell when the sizes differ.
fn differing<T: PartialEq>(a: &Grid<T>, b: &Grid<T>) -> usize {
    if (a.width(), a.height()) != (b.width(), b.height()) {
        return a.data().len().max(b.data().len());
    }
    a.data().iter().zip(b.data()).filter(|(x, y)| x != y).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_differences_are_relative_above_the_floor_and_absolute_below() {
        assert_eq!(worst_scaled(&[10.0, 0.0], &[10.0, 0.0]), 0.0);
        let relative = worst_scaled(&[10.001], &[10.0]);
        assert!((relative - 1e-4).abs() < 1e-6, "{relative}");
        let absolute = worst_scaled(&[1e-5], &[0.0]);
        assert!((absolute - 1e-4).abs() < 1e-9, "{absolute}");
        assert_eq!(worst_scaled(&[f32::NAN], &[f32::NAN]), 0.0);
        assert_eq!(worst_scaled(&[f32::NAN], &[1.0]), f64::INFINITY);
        assert_eq!(worst_scaled(&[f32::INFINITY], &[f32::NEG_INFINITY]), f64::INFINITY);
        assert_eq!(worst_scaled(&[1.0], &[1.0, 2.0]), f64::INFINITY);
    }

    fn ctu_frame() -> FrameFeatures {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/cloD02321.png");
        let read = crate::io::DepthReadOptions::default();
        let params = crate::params::CheckedParams::default();
        let cpu = crate::features::Backend::cpu();
        crate::features::features_of_files(&cpu, &path, None, &read, &params, true).unwrap()
    }

    fn failing(gpu: &FrameFeatures, cpu: &FrameFeatures) -> Vec<&'static str> {
        compare_frames(gpu, cpu).into_iter().filter(|c| !c.passed()).map(|c| c.name).collect()
    }

    #[test]
    fn each_kind_of_disagreement_fails_its_own_check() {
        let cpu = ctu_frame();
        let same = compare_frames(&cpu, &cpu);
        assert_eq!(same.len(), 14);
        assert!(same.iter().all(|c| c.passed() && c.value == 0.0), "{same:?}");

        let mut gpu = cpu.clone();
        gpu.bsp[7][12] *= 1.001;
        assert_eq!(failing(&gpu, &cpu), ["BSP descriptors"]);

        let mut gpu = cpu.clone();
        let x = gpu.heights.height.data().iter().position(|h| h.is_finite()).unwrap();
        gpu.heights.height.data_mut()[x] = f32::NAN;
        assert_eq!(failing(&gpu, &cpu), ["height map"]);

        let mut gpu = cpu.clone();
        let maps = gpu.maps.as_mut().unwrap();
        let ridge = maps.ridges.data().iter().position(|&r| r).unwrap();
        let n = cpu.maps.as_ref().unwrap().ridges.count();
        // More than 2% of the ridge set moved: removed from where it was, added where it was not.
        for r in maps.ridges.data_mut().iter_mut().skip(ridge).take(n / 40 + 1) {
            *r = !*r;
        }
        assert_eq!(failing(&gpu, &cpu), ["ridge pixels differing (fraction)"]);

        // One descriptor fewer: within 2%, and every other still has its partner.
        let mut gpu = cpu.clone();
        gpu.bsp.remove(3);
        let checks = compare_frames(&gpu, &cpu);
        let unpaired = "BSP descriptors without a partner (fraction)";
        let descriptors = checks.iter().find(|c| c.name == unpaired).unwrap();
        assert_eq!(descriptors.value, 0.0);
        assert!(failing(&gpu, &cpu).is_empty());
        // ... but descriptors that differ are still caught when the counts differ.
        let n = gpu.bsp.len();
        for d in gpu.bsp.iter_mut().take(n / 20 + 1) {
            d[0] += 1.0;
        }
        assert_eq!(failing(&gpu, &cpu), [unpaired]);
        gpu.bsp.truncate(cpu.bsp.len() * 9 / 10);
        assert_eq!(failing(&gpu, &cpu), ["BSP count (relative)", unpaired]);

        let mut gpu = cpu.clone();
        gpu.blocks.lbp[3] += 0.01;
        gpu.finddd.pop();
        assert_eq!(failing(&gpu, &cpu), ["LBP block L1", "FINDDD regions differing"]);
    }

    #[test]
    fn answers_agree_on_the_category_and_every_score() {
        let passed =
            |checks: Vec<Check>| -> Vec<bool> { checks.iter().map(Check::passed).collect() };
        let cpu = ("towel", &[0.25, 1.0, 3.0][..]);
        assert_eq!(passed(compare_answers(("towel", &[0.25, 1.0, 3.0002]), cpu)), [true, true]);
        assert_eq!(passed(compare_answers(("towel", &[0.2502, 1.0, 3.0]), cpu)), [true, false]);
        assert_eq!(passed(compare_answers(("shirt", &[0.25, 1.0, 3.0]), cpu)), [false, true]);
        assert_eq!(passed(compare_answers(("towel", &[0.25]), cpu)), [true, false]);
    }

    #[test]
    fn unpaired_descriptors_are_counted_in_the_smaller_set() {
        let a = [[1.0f32, 2.0], [3.0, 4.0], [5.0, 6.0]];
        let b = [[3.00001f32, 4.0], [1.0, 2.0]];
        assert_eq!(unpaired_fraction(&a, &b), 0.0, "b's two both have partners in a");
        let c = [[1.0f32, 2.0], [3.1, 4.0]];
        assert_eq!(unpaired_fraction(&a, &c), 0.5);
        assert_eq!(unpaired_fraction::<2>(&[], &[]), 0.0);
        assert_eq!(unpaired_fraction(&a, &[]), 1.0);
    }
}
