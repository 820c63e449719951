//! Measurements that print (run with `--release -- --ignored --nocapture`): the CPU time split
//! between the edge weights and the rest, and how often the defaults fail on the test scenes
//! over many noise seeds.

use super::super::fh::sorted_edges;
use super::super::*;
use super::scenes::*;
use crate::rng::SplitMix64;
use std::time::Instant;

/// A pile filling a `w x h` frame: `n x n` wrinkled garments on a grid, each overlapping
/// its right and lower neighbours (heights add), with 1 mm noise; `scale` px per VGA px.
fn big_pile(w: usize, h: usize, n: usize, scale: f64) -> (Grid<f32>, Mask) {
    let mut rng = SplitMix64::new(5);
    let (cw, ch) = (w as f64 / n as f64, h as f64 / n as f64);
    let garments: Vec<(f64, f64, f64, f64, f64, f64)> = (0..n * n)
        .map(|i| {
            let (cx, cy) = ((i % n) as f64 * cw + cw / 2.0, (i / n) as f64 * ch + ch / 2.0);
            (cx, cy, 0.6 * cw, 0.6 * ch, 3.0 + 5.0 * rng.next_f64(), 3.0 * rng.next_f64())
        })
        .collect();
    let pixel_mm = PIXEL_MM / scale;
    let height = Grid::par_from_fn(w, h, |x, y| {
        let mut z = 0.0;
        for &(cx, cy, rx, ry, t, phase) in &garments {
            let (u, v) = ((x as f64 - cx) / rx, (y as f64 - cy) / ry);
            if u.powi(4) + v.powi(4) <= 1.0 {
                let along = (x as f64 + 0.5 * y as f64) * pixel_mm;
                z += t + 8.0 * (1.0 + (std::f64::consts::TAU * along / 90.0 + phase).sin());
            }
        }
        // Cheap deterministic noise from the pixel position.
        let hash = ((x * 73_856_093) ^ (y * 19_349_663)) % 1000;
        if z > 0.0 {
            (z + hash as f64 / 500.0 - 1.0) as f32
        } else {
            0.0
        }
    });
    let pile = height.map(|&v| v > 0.0);
    (height, pile)
}

fn best_of<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..reps {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
        out = Some(r);
    }
    (best, out.unwrap())
}

#[test]
#[ignore]
fn timing_split() {
    let threads = rayon::current_num_threads();
    for (w, h, n, scale) in [(640, 480, 3, 1.0), (1632, 2464, 3, 2.55)] {
        let (height, pile) = big_pile(w, h, n, scale);
        let p = SegmentParams::default();
        let pixel_mm = PIXEL_MM / scale;
        let reps = if w * h > 1_000_000 { 3 } else { 7 };
        let (t_weights, weights) =
            best_of(reps, || edge_weights(&height, &pile, pixel_mm, &p).unwrap());
        let valid = valid_pixels(&height, &pile, &p);
        let (t_sort, edges) = best_of(reps, || sorted_edges(&weights));
        let fh =
            |min_size, strip_px| felzenszwalb(&weights, &valid, p.k, min_size, strip_px).unwrap();
        let (t_core, _) = best_of(reps, || fh(0, 0.0));
        let (t_min, _) = best_of(reps, || fh(p.min_size, 0.0));
        let (t_fh, mut labels) = best_of(reps, || fh(p.min_size, p.strip_px));
        let (t_fill, segments) = best_of(reps, || {
            let mut l = labels.clone();
            fill_unread(&mut l, &height, &pile);
            renumber(&mut l);
            segment_stats(&l, &height)
        });
        fill_unread(&mut labels, &height, &pile);
        let (t_all, s) = best_of(reps, || segment_pile(&height, &pile, pixel_mm, &p).unwrap());
        assert_eq!(s.segments, segments);
        let (t_occ, _) =
            best_of(reps, || occlusion(&s, &height, &OcclusionParams::default()).unwrap());
        println!(
            "{w}x{h}, {threads} threads, {} pile px, {} edges, {} segments: \
             edge_weights {t_weights:.0} ms | FH {t_fh:.0} ms = sort {t_sort:.0} \
             + Kruskal {:.0} + min_size pass {:.0} + strip pass {:.0} | fill + stats {t_fill:.0} ms \
             | segment_pile {t_all:.0} ms | occlusion {t_occ:.0} ms",
            pile.count(),
            edges.len(),
            s.count(),
            t_core - t_sort,
            t_min - t_core,
            t_fh - t_min,
        );
    }
}

#[test]
#[ignore]
fn default_robustness() {
    type Build = fn(f64, u64) -> Scene;
    let scenes: [(&str, Build); 5] = [
        ("apart", two_apart),
        ("overlap", overlap),
        ("chain", chain),
        ("thin", thin_top),
        ("wrinkled 15/60", |n, s| wrinkled(15.0, 60.0, n, s)),
    ];
    println!("{:?}", SegmentParams::default());
    let seeds = 32;
    for noise in [0.5, 1.0] {
        for (name, build) in scenes {
            let mut fails = 0;
            let mut worst: f64 = 1.0;
            for seed in 0..seeds {
                let scene = build(noise, seed);
                let s = scene.segment();
                let occ = occlusion(&s, &scene.height, &OcclusionParams::default()).unwrap();
                let min = best_ious(&s, &scene).into_iter().fold(1.0, f64::min);
                worst = worst.min(min);
                let top = segment_of(&s, &scene, scene.garments - 1);
                let ok = match scene.garments {
                    1 => min > 0.9,
                    _ if name == "apart" => s.count() == 2 && min > 0.95,
                    g => {
                        s.count() == g
                            && min > 0.9
                            && occ.on_top.iter().filter(|&&t| t).count() == 1
                            && target(&s, &occ) == Some(top)
                    }
                };
                fails += usize::from(!ok);
            }
            println!("noise {noise} mm, {name}: {fails}/{seeds} failed, worst IoU {worst:.3}");
        }
    }
}
