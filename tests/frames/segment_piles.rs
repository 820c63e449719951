//! The pile segmentation (`kernels_ref::segmentation`) on generated piles, measured against
//! the generator's ground truth: is the target a garment nothing lies on, how well does it
//! match that garment's visible pixels, and how many garments come out split or merged.
//!
//! The height map is made the way the sorting code makes it: a RANSAC table plane over every
//! valid pixel, heights above it, pile = more than `garment_threshold_mm` above the table with
//! small components removed.
//!
//! `cargo test --release --test segment_piles -- --nocapture` prints the per-pile table;
//! `-- --ignored tune --nocapture` sweeps parameters on other seeds (what the defaults of
//! `SegmentParams` were chosen on).

use clothsort::synth::pile::{Pile, PileParams};
use clothsort::synth::sensor::DEPTH_UNIT_MM;
use clothsort::synth::Sensor;
use kernels_ref::components::{remove_small_components, Connectivity};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::{table_plane, HeightMapParams};
use kernels_ref::plane::height_above_plane;
use kernels_ref::segmentation::{
    occlusion, segment_pile, target, OcclusionParams, SegmentParams, Segmentation,
};

/// Pile components smaller than this (px) are sensor noise (the sorting code's default).
const MIN_PILE_AREA: usize = 200;

/// Garments showing fewer pixels than this are not expected to get a segment of their own
/// (a sleeve end peeking out; `SegmentParams::min_size` merges such regions anyway).
const MIN_VISIBLE_PX: usize = 2000;

/// One generated pile, ready to segment, with its ground truth.
struct Case {
    height: Grid<f32>,
    pile: Mask,
    pixel_mm: f64,
    instances: Grid<u8>,
    covered_by: Vec<Vec<usize>>,
    visible_px: Vec<usize>,
}

fn pile_params(seed: u64, piles: usize) -> PileParams {
    PileParams {
        garments: 5,
        width: 640,
        height: 480,
        sensors: vec![Sensor::Stereo],
        seed,
        piles,
        ..PileParams::default()
    }
}

/// Renders pile `index` of `seed` with every garment present and derives its height map.
fn case(seed: u64, index: usize) -> Case {
    let checked = pile_params(seed, index + 1).check().unwrap();
    let pile = Pile::draw(&checked, index);
    let frame = pile.render(&vec![true; pile.len()]).unwrap();
    let units = &frame.depth[0].1;
    let depth =
        units.map(|&v| if v == 0 { f32::NAN } else { (f64::from(v) * DEPTH_UNIT_MM) as f32 });
    let cam = pile.camera;
    let hp = HeightMapParams::default();
    let plane = table_plane(&depth, None, &cam, &hp).unwrap();
    let height = height_above_plane(&depth, &plane.plane, &cam);
    let threshold = hp.garment_threshold_mm as f32;
    let above = height.map(|&h| h > threshold);
    let mask = remove_small_components(&above, MIN_PILE_AREA, Connectivity::Eight);
    let mut z: Vec<f32> =
        depth.data().iter().zip(mask.data()).filter(|(_, &m)| m).map(|(&z, _)| z).collect();
    let mid = z.len() / 2;
    let pixel_mm = f64::from(*z.select_nth_unstable_by(mid, f32::total_cmp).1) / cam.fx;
    Case {
        height,
        pile: mask,
        pixel_mm,
        instances: frame.instances,
        covered_by: frame.covered_by,
        visible_px: frame.visible_px,
    }
}

/// What one pile's segmentation got right and wrong.
#[derive(Debug)]
struct Outcome {
    /// Garments with at least `MIN_VISIBLE_PX` visible pixels.
    visible: usize,
    segments: usize,
    /// Visible garments whose best segment (most of the garment's pixels) has them as its
    /// majority and an IoU of at least 0.5 with them.
    matched: usize,
    /// Visible garments swallowed by a segment whose majority is another garment.
    merged: usize,
    /// Segments beyond the first whose majority is the same garment.
    split: usize,
    /// The target's majority garment (index), whether nothing lies on it, and the IoU with
    /// its visible pixels.
    target: Option<(usize, bool, f64)>,
}

/// `votes[s][g]`: pixels of segment `s` (id) showing garment `g + 1` (0 = no garment).
fn votes(seg: &Segmentation, instances: &Grid<u8>, garments: usize) -> Vec<Vec<usize>> {
    let mut v = vec![vec![0usize; garments + 1]; seg.count() + 1];
    for (&l, &i) in seg.labels.data().iter().zip(instances.data()) {
        v[l as usize][usize::from(i)] += 1;
    }
    v
}

/// Majority garment (index) of segment `s`; `None` when most of it shows no garment.
fn majority(votes: &[Vec<usize>], s: usize) -> Option<usize> {
    let (g, _) = votes[s].iter().enumerate().max_by_key(|&(g, &n)| (n, std::cmp::Reverse(g)))?;
    g.checked_sub(1)
}

fn evaluate(c: &Case, sp: &SegmentParams, op: &OcclusionParams) -> Outcome {
    let seg = segment_pile(&c.height, &c.pile, c.pixel_mm, sp).unwrap();
    let occ = occlusion(&seg, &c.height, op).unwrap();
    let n = c.visible_px.len();
    let v = votes(&seg, &c.instances, n);
    let iou = |s: usize, g: usize| {
        let inter = v[s][g + 1];
        let area = seg.segments[s - 1].area;
        inter as f64 / (area + c.visible_px[g] - inter) as f64
    };
    let mut out = Outcome {
        visible: 0,
        segments: seg.count(),
        matched: 0,
        merged: 0,
        split: 0,
        target: None,
    };
    for g in (0..n).filter(|&g| c.visible_px[g] >= MIN_VISIBLE_PX) {
        out.visible += 1;
        let best = (1..=seg.count()).max_by_key(|&s| (v[s][g + 1], std::cmp::Reverse(s)));
        match best.filter(|&s| v[s][g + 1] > 0) {
            Some(s) if majority(&v, s) == Some(g) => out.matched += usize::from(iou(s, g) >= 0.5),
            Some(_) => out.merged += 1,
            None => {}
        }
        let owned = (1..=seg.count()).filter(|&s| majority(&v, s) == Some(g)).count();
        out.split += owned.saturating_sub(1);
    }
    out.target = target(&seg, &occ).and_then(|t| {
        let g = majority(&v, t as usize)?;
        Some((g, c.covered_by[g].is_empty(), iou(t as usize, g)))
    });
    out
}

fn row(label: &str, o: &Outcome) -> String {
    let t = match o.target {
        Some((g, free, iou)) => {
            format!("g{g} {} {iou:.3}", if free { "free   " } else { "COVERED" })
        }
        None => "none".into(),
    };
    format!(
        "{label:>8} {:>7} {:>8} {:>7} {:>6} {:>5}  {t}",
        o.visible, o.segments, o.matched, o.merged, o.split
    )
}

const HEADER: &str =
    "    pile visible segments matched merged split  target (garment, covered, IoU)";

#[test]
fn piles_give_an_uncovered_target_that_matches_its_garment() {
    let (sp, op) = (SegmentParams::default(), OcclusionParams::default());
    let outcomes: Vec<Outcome> = (0..6).map(|i| evaluate(&case(7, i), &sp, &op)).collect();
    println!("{HEADER}");
    for (i, o) in outcomes.iter().enumerate() {
        println!("{}", row(&i.to_string(), o));
    }
    let free = outcomes.iter().filter(|o| o.target.is_some_and(|t| t.1)).count();
    let ious: Vec<f64> = outcomes.iter().map(|o| o.target.map_or(0.0, |t| t.2)).collect();
    let mean_iou = ious.iter().sum::<f64>() / ious.len() as f64;
    let visible: usize = outcomes.iter().map(|o| o.visible).sum();
    let matched: usize = outcomes.iter().map(|o| o.matched).sum();
    let merged: usize = outcomes.iter().map(|o| o.merged).sum();
    let split: usize = outcomes.iter().map(|o| o.split).sum();
    println!(
        "uncovered targets {free}/6, mean target IoU {mean_iou:.3}, matched {matched}/{visible}, \
         merged {merged}, split {split}"
    );
    // Measured with the defaults: 6/6 uncovered, mean IoU 0.617, 5/23 garments matched (see
    // the report in `SegmentParams`' docs): the target is nearly always the right garment,
    // but depth and normals alone often merge a covered garment into it or split a heap.
    assert!(free >= 5, "uncovered targets {free}/6");
    assert!(mean_iou >= 0.5, "mean target IoU {mean_iou:.3}");
    assert!(matched >= 3, "matched {matched}/{visible}");
}

/// Sweeps `SegmentParams` on piles of other seeds than the test's and prints the totals;
/// `SEGMENT_TUNE_PILES` sets how many piles (default 12).
#[test]
#[ignore]
fn tune() {
    let count: usize =
        std::env::var("SEGMENT_TUNE_PILES").ok().and_then(|v| v.parse().ok()).unwrap_or(12);
    let cases: Vec<Case> = (0..count).map(|i| case(1000 + i as u64 / 6, i % 6)).collect();
    let base = SegmentParams::default();
    let op = OcclusionParams::default();
    let mut variants: Vec<(String, SegmentParams)> = vec![("default".into(), base.clone())];
    for k in [100.0, 200.0, 400.0] {
        variants.push((format!("k {k}"), SegmentParams { k, ..base.clone() }));
    }
    for normal_weight in [20.0, 30.0, 50.0] {
        variants
            .push((format!("nw {normal_weight}"), SegmentParams { normal_weight, ..base.clone() }));
    }
    for sigma in [0.5, 1.2] {
        variants.push((format!("sigma {sigma}"), SegmentParams { sigma, ..base.clone() }));
    }
    for min_size in [1000, 3000, 5000] {
        variants.push((format!("min {min_size}"), SegmentParams { min_size, ..base.clone() }));
    }
    for strip_px in [0.0, 4.0] {
        variants.push((format!("strip {strip_px}"), SegmentParams { strip_px, ..base.clone() }));
    }
    if count <= 12 {
        println!("{HEADER}");
        for (i, c) in cases.iter().enumerate() {
            println!("{}", row(&format!("{i}"), &evaluate(c, &base, &op)));
        }
    }
    println!("variant          free  meanIoU matched merged split segments");
    for (name, sp) in &variants {
        let o: Vec<Outcome> = cases.iter().map(|c| evaluate(c, sp, &op)).collect();
        let free = o.iter().filter(|o| o.target.is_some_and(|t| t.1)).count();
        let iou = o.iter().map(|o| o.target.map_or(0.0, |t| t.2)).sum::<f64>() / o.len() as f64;
        let sum = |f: fn(&Outcome) -> usize| o.iter().map(f).sum::<usize>();
        println!(
            "{name:<16} {free:>2}/{count:<2} {iou:>7.3} {:>3}/{:<3} {:>6} {:>5} {:>8}",
            sum(|o| o.matched),
            sum(|o| o.visible),
            sum(|o| o.merged),
            sum(|o| o.split),
            sum(|o| o.segments)
        );
    }
}

/// CPU time of the two halves of `segment_pile` on a generated 640x480 pile: the per-pixel
/// edge weights (what a GPU pass could replace) and the FH merge (sort, Kruskal, merge passes).
#[test]
#[ignore]
fn timing_split() {
    use kernels_ref::segmentation::{edge_weights, felzenszwalb, valid_pixels};
    use std::time::Instant;
    let c = case(7, 0);
    let p = SegmentParams::default();
    let best = |f: &mut dyn FnMut()| {
        (0..9)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::INFINITY, f64::min)
    };
    let weights = edge_weights(&c.height, &c.pile, c.pixel_mm, &p).unwrap();
    let valid = valid_pixels(&c.height, &c.pile, &p);
    let t_weights = best(&mut || {
        edge_weights(&c.height, &c.pile, c.pixel_mm, &p).unwrap();
    });
    let t_fh = best(&mut || {
        felzenszwalb(&weights, &valid, p.k, p.min_size, p.strip_px).unwrap();
    });
    let t_all = best(&mut || {
        segment_pile(&c.height, &c.pile, c.pixel_mm, &p).unwrap();
    });
    let seg = segment_pile(&c.height, &c.pile, c.pixel_mm, &p).unwrap();
    let t_occ = best(&mut || {
        occlusion(&seg, &c.height, &OcclusionParams::default()).unwrap();
    });
    println!(
        "640x480, {} threads, {} pile px: edge_weights {t_weights:.1} ms, felzenszwalb \
         {t_fh:.1} ms, segment_pile {t_all:.1} ms, occlusion {t_occ:.1} ms",
        rayon::current_num_threads(),
        valid.count()
    );
}
