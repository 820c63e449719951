//! The sorting perception end to end on generated piles: `sort_scene`, `sort-scene`,
//! `sort-sim`.

use crate::common;

use clothsort::features::Backend;
use clothsort::model::Model;
use clothsort::recogniser::Recogniser;
use clothsort::sorting::sim::{depth_mm, run_sim, SimSettings};
use clothsort::sorting::{sort_scene, SceneInput, SortParams};
use clothsort::synth::pile::{Pile, PileParams};
use clothsort::synth::Sensor;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");
const CATEGORIES: [&str; 3] = ["shirt", "jeans", "towel"];

/// A model trained on 3 categories x 3 items x 2 configurations at 320x240 (items 0-2).
fn tiny_model(dir: &Path) -> PathBuf {
    let (_, frames) = common::synth_frames(dir, &common::tiny_synth_params());
    common::save_model(&frames, "L,S,T,B", 8, &dir.join("m.model"))
}

/// Piles of 3 garments of items 3-5, unseen by [`tiny_model`].
fn piles(count: usize) -> PileParams {
    PileParams {
        garments: 3,
        categories: CATEGORIES.iter().map(|c| c.to_string()).collect(),
        items_per_class: 3,
        item_offset: 3,
        width: 640,
        height: 480,
        sensors: vec![Sensor::Stereo],
        seed: 5,
        piles: count,
    }
}

#[test]
fn a_pile_gives_a_target_on_top_and_grasps_on_its_ridges() {
    let dir = tempfile::tempdir().unwrap();
    let model = Model::load(&tiny_model(dir.path())).unwrap();
    let params = model.frame_params().unwrap();
    let recogniser = Recogniser::new(model, Backend::cpu()).unwrap();
    let checked = piles(1).check().unwrap();
    let pile = Pile::draw(&checked, 0);
    let frame = pile.render(&vec![true; pile.garments.len()]).unwrap();
    let depth = depth_mm(&frame.depth[0].1);
    let input = SceneInput { depth: &depth, table_area: None };
    let r = sort_scene(&recogniser, &params, &SortParams::default(), &input).unwrap();

    let target = r.target.expect("a pile has a target");
    let info = r.segments.iter().find(|s| s.id == target).unwrap();
    assert!(info.on_top);
    assert!(r.segments.iter().filter(|s| s.on_top).all(|s| s.area <= info.area));
    // Whether the target is a garment nothing lies on is measured against the generator's
    // truth over several piles in tests/segment_piles.rs; one pile decides nothing.
    let mask = r.target_mask();
    assert!(mask.count() == info.area);
    assert!(CATEGORIES.contains(&r.category.as_deref().unwrap()));
    assert_eq!(r.scores.len(), CATEGORIES.len());
    assert!(!r.grasps.is_empty(), "a crumpled garment has folds to grasp");
    for g in &r.grasps {
        assert!(mask[(g.pixel[0], g.pixel[1])], "grasp {:?} off the target", g.pixel);
        assert!(r.ridges[(g.pixel[0], g.pixel[1])], "grasp {:?} off the ridges", g.pixel);
        for c in g.contours {
            assert!(r.contours[(c[0], c[1])] && mask[(c[0], c[1])], "contour {c:?}");
        }
        assert!(g.flatness > 0.0 && g.camera_mm.is_some());
        let a = g.approach.unwrap();
        let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        assert!(
            (norm - 1.0).abs() < 1e-9 && a[2] > 0.0,
            "approach {a:?} must point away from the camera"
        );
    }
    assert!(r.grasps.windows(2).all(|w| w[0].flatness <= w[1].flatness), "ranked by flatness");
    assert_eq!(r.timings_ms.last().unwrap().0, "total");
}

/// On the GPU only the recognition stages move (the segmentation, occlusion and grasps are
/// CPU code), so the segments and the target are the CPU's exactly; the category must agree
/// and the grasps keep their invariants on the GPU's own ridges.
#[test]
fn the_gpu_backend_sorts_a_pile_as_the_cpu_does() {
    let Some(gpu) = common::gpu_or_skip() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = tiny_model(dir.path());
    let checked = piles(1).check().unwrap();
    let pile = Pile::draw(&checked, 0);
    let frame = pile.render(&vec![true; pile.garments.len()]).unwrap();
    let depth = depth_mm(&frame.depth[0].1);
    let input = SceneInput { depth: &depth, table_area: None };
    let run = |backend| {
        let model = Model::load(&path).unwrap();
        let params = model.frame_params().unwrap();
        let recogniser = Recogniser::new(model, backend).unwrap();
        sort_scene(&recogniser, &params, &SortParams::default(), &input).unwrap()
    };
    let (cpu, gpu) = (run(Backend::cpu()), run(gpu));
    assert_eq!((cpu.backend, gpu.backend), ("cpu", "gpu"));
    assert_eq!((&cpu.segments, cpu.target), (&gpu.segments, gpu.target));
    assert_eq!(cpu.category, gpu.category);
    for (a, b) in cpu.scores.iter().zip(&gpu.scores) {
        assert!((a.1 - b.1).abs() < 0.05, "score of {}: cpu {} gpu {}", a.0, a.1, b.1);
    }
    let mask = gpu.target_mask();
    assert!(!gpu.grasps.is_empty());
    for g in &gpu.grasps {
        assert!(mask[(g.pixel[0], g.pixel[1])] && gpu.ridges[(g.pixel[0], g.pixel[1])]);
    }
}

#[test]
fn the_simulation_empties_every_table_and_scores_each_pick() {
    let dir = tempfile::tempdir().unwrap();
    let model = Model::load(&tiny_model(dir.path())).unwrap();
    let params = model.frame_params().unwrap();
    let recogniser = Recogniser::new(model, Backend::cpu()).unwrap();
    let settings = SimSettings {
        piles: piles(2).check().unwrap(),
        sort: SortParams::default(),
        max_tries: 5,
        crest_tolerance_px: 2,
        show_progress: false,
        viz_dir: None,
    };
    let report = run_sim(&recogniser, &params, &settings).unwrap();
    assert_eq!(report.iterations.len(), 6);
    for pile in 0..2 {
        let mut taken: Vec<usize> =
            report.iterations.iter().filter(|i| i.pile == pile).map(|i| i.garment).collect();
        taken.sort();
        assert_eq!(taken, vec![0, 1, 2], "each garment leaves the table once");
    }
    let (sorted, total) = report.sorted();
    assert_eq!(total, 6);
    // Sorted means: a grasp held and the predicted category was the garment's; the tally
    // counts exactly those picks, per category and in all.
    for it in &report.iterations {
        assert!((0.0..=1.0).contains(&it.iou));
        let held_and_right = it.grasp_rank.is_some() && it.predicted.as_ref() == Some(&it.category);
        assert_eq!(it.sorted, held_and_right, "{it:?}");
    }
    assert_eq!(sorted, report.iterations.iter().filter(|i| i.sorted).count());
    for (c, (s, t)) in report.categories.iter().zip(&report.per_category) {
        let of_c = report.iterations.iter().filter(|i| &i.category == c);
        assert_eq!(*t, of_c.clone().count(), "{c}");
        assert_eq!(*s, of_c.filter(|i| i.sorted).count(), "{c}");
    }
    assert!(report.mean_iou() > 0.5, "targets match their garments: IoU {}", report.mean_iou());
    let md = report.markdown();
    assert!(md.contains("| Sorted |") && md.contains(&format!("{sorted}/{total}")), "{md}");
}

#[test]
fn sort_scene_cli_prints_json_draws_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    let out = dir.path().join("piles");
    let o = Command::new(BIN)
        .args(["synth", "--scene", "pile", "--garments", "3", "--piles", "1", "--width", "320"])
        .args(["--height", "240", "--categories", "shirt,jeans,towel", "--items-per-class", "3"])
        .args(["--item-offset", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let depth = out.join("stereo/pile_00_depth.png");
    let viz = dir.path().join("scene.png");
    let o = Command::new(BIN)
        .arg("sort-scene")
        .arg(&depth)
        .arg("--model")
        .arg(&model)
        .args(["--depth-scale", "0.1", "--json", "--backend", "cpu", "--viz"])
        .arg(&viz)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["segments", "target", "category", "scores", "grasps", "timings_ms", "backend"] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert!(v["grasps"].as_array().unwrap().len() <= 10);
    let png = image::open(&viz).unwrap();
    assert_eq!((png.width(), png.height()), (320, 240));

    // A table mask of another size, a missing model, bad FH parameters: one line, exit 2 or 1.
    let small = dir.path().join("small.png");
    image::GrayImage::new(10, 10).save(&small).unwrap();
    let cases: [(&[&str], &Path); 3] = [
        (&["--mask-table"], &small),
        (&["--k=-1", "--model"], &model),
        (&["--model"], Path::new("/nonexistent/m.model")),
    ];
    for (args, path) in cases {
        let mut c = Command::new(BIN);
        c.arg("sort-scene").arg(&depth).args(["--depth-scale", "0.1", "--backend", "cpu"]);
        if args[0] != "--model" && !args.contains(&"--model") {
            c.arg("--model").arg(&model);
        }
        let o = c.args(args).arg(path).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.trim().lines().count() == 1, "{args:?}: {err}");
    }
    let o = Command::new(BIN)
        .args(["sort-sim", "--piles", "0", "--model"])
        .arg(&model)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
}
