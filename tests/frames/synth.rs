//! `clothsort synth`: determinism, manifests, masks that agree with depth, and per-category
//! statistics that differ the way the fabrics do while single items overlap.

use clothsort::features::extract_features;
use clothsort::io::{read_depth, read_mask, DepthReadOptions, Manifest};
use clothsort::params::CheckedParams;
use clothsort::synth::{synth_frame, synthesize, Sensor, SynthParams};
use kernels_ref::grid::Grid;
use kernels_ref::height_map::{height_map, HeightMapParams};
use kernels_ref::plane::Intrinsics;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");

fn small(seed: u64) -> SynthParams {
    SynthParams {
        categories: vec!["tshirt".into(), "towel".into()],
        items_per_class: 2,
        configs_per_item: 2,
        width: 160,
        height: 120,
        sensors: vec![Sensor::Stereo, Sensor::Xtion],
        seed,
        ..SynthParams::default()
    }
}

/// Every file under `dir`, by relative path.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(base: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

#[test]
fn same_seed_same_bytes_and_a_readable_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("c"));
    for (out, seed) in [(&a, 7), (&b, 7), (&c, 8)] {
        std::fs::create_dir_all(out).unwrap();
        synthesize(&small(seed).check().unwrap(), out, false).unwrap();
    }
    let (ta, tb, tc) = (tree(&a), tree(&b), tree(&c));
    // 2 classes x 2 items x 2 configurations x 2 sensors x (depth + mask) + manifest.
    assert_eq!(ta.len(), 2 * 2 * 2 * 2 * 2 + 1);
    assert_eq!(ta, tb, "the same seed must give the same bytes");
    assert_eq!(ta.keys().collect::<Vec<_>>(), tc.keys().collect::<Vec<_>>());
    assert_ne!(
        ta["stereo/tshirt/tshirt-00_c00_depth.png"],
        tc["stereo/tshirt/tshirt-00_c00_depth.png"]
    );

    let text = String::from_utf8(ta["manifest.csv"].clone()).unwrap();
    assert_eq!(
        text.lines().next(),
        Some("depth,mask,item,category,sensor,depth_scale_mm,fx,fy,cx,cy")
    );
    let m = Manifest::read(&a.join("manifest.csv")).unwrap();
    assert_eq!(m.frames.len(), 16);
    assert_eq!(m.labels(), vec!["towel".to_string(), "tshirt".to_string()]);
    let f = &m.frames[0];
    assert_eq!(
        (f.item.as_str(), f.category.as_str(), f.sensor.as_str()),
        ("tshirt-00", "tshirt", "stereo")
    );
    assert_eq!(f.depth_scale_mm, 0.1);
    // The generator states its camera: the default 58 degree lens at 160x120.
    assert_eq!(f.camera, Some(Intrinsics::default_for(160, 120)));
    assert!(f.depth.ends_with("stereo/tshirt/tshirt-00_c00_depth.png"));
    // Writing what was read and reading it again changes nothing.
    let copy = a.join("copy.csv");
    m.write(&copy).unwrap();
    assert_eq!(Manifest::read(&copy).unwrap(), m);
    assert_eq!(std::fs::read(&copy).unwrap(), ta["manifest.csv"]);
}

#[test]
fn a_frame_is_the_same_whatever_else_is_generated() {
    let p = small(3).check().unwrap();
    let mut only_one = small(3);
    only_one.sensors = vec![Sensor::Xtion];
    let f = synth_frame(&p, 1, 1, 1);
    let g = synth_frame(&only_one.check().unwrap(), 1, 1, 1);
    assert_eq!(f.depth[1].1, g.depth[0].1, "the Xtion frame must not depend on other sensors");
    assert_eq!(f.mask, g.mask);
    assert_ne!(f.depth[0].1, f.depth[1].1);
}

#[test]
fn masks_agree_with_depth() {
    let mut p = small(11);
    p.width = 320;
    p.height = 240;
    let p = p.check().unwrap();
    for (class, item, config) in [(0, 0, 0), (0, 1, 1), (1, 0, 1), (1, 1, 0)] {
        let f = synth_frame(&p, class, item, config);
        for (sensor, units) in &f.depth {
            let depth = units.map(|&u| if u == 0 { f32::NAN } else { u as f32 * 0.1 });
            let cam = Intrinsics::default_for(depth.width(), depth.height());
            let hm = height_map(&depth, Some(&f.mask), &cam, &HeightMapParams::default()).unwrap();
            let (mut table, mut table_flat, mut cloth, mut cloth_up) = (0, 0, 0, 0);
            // About 3 sigma of each sensor's noise at the table's far side.
            let flat_mm = if *sensor == Sensor::Stereo { 1.0 } else { 8.0 };
            for (i, &label) in f.mask.data().iter().enumerate() {
                let h = hm.height.data()[i];
                if !depth.data()[i].is_finite() || near_other_label(&f.mask, i) {
                    continue;
                }
                match label {
                    1 => {
                        table += 1;
                        table_flat += usize::from(h.abs() < flat_mm);
                    }
                    2 => {
                        cloth += 1;
                        cloth_up += usize::from(h > 0.0);
                    }
                    _ => {}
                }
            }
            let what = format!("{:?} frame {class}/{item}/{config}", sensor);
            assert!(cloth > 500 && table > 5000, "{what}: {cloth} garment, {table} table pixels");
            assert!(table_flat as f64 > 0.99 * table as f64, "{what}: table {table_flat}/{table}");
            assert!(cloth_up as f64 > 0.97 * cloth as f64, "{what}: garment {cloth_up}/{cloth}");
            assert!(hm.plane.rms_mm < if *sensor == Sensor::Stereo { 0.6 } else { 3.0 });
        }
    }
}

/// Whether pixel `i` lies within 3 pixels of a pixel of another label (edges blur).
fn near_other_label(mask: &Grid<u8>, i: usize) -> bool {
    let (w, h) = (mask.width() as isize, mask.height() as isize);
    let (x, y) = ((i as isize) % w, (i as isize) / w);
    let here = mask.data()[i];
    (-3..=3).any(|dy| {
        (-3..=3).any(|dx| {
            let (xx, yy) = (x + dx, y + dy);
            xx >= 0 && yy >= 0 && xx < w && yy < h && mask[(xx as usize, yy as usize)] != here
        })
    })
}

/// Per-frame statistics: the mean ridge-to-contour width of the TSD histogram (px), and the
/// texture energy: median |depth - its 5x5 mean| inside the garment (mm), robust to the
/// few pixels at fold edges.
fn frame_statistics(
    p: &clothsort::synth::CheckedSynthParams,
    class: usize,
    item: usize,
    config: usize,
) -> (f64, f64) {
    let f = synth_frame(p, class, item, config);
    let depth = f.depth[0].1.map(|&u| if u == 0 { f32::NAN } else { u as f32 * 0.1 });
    let features =
        extract_features(&depth, Some(&f.mask), &CheckedParams::default(), false).unwrap();
    let tsd = &features.blocks.tsd;
    let (mut sum, mut weight) = (0.0, 0.0);
    for wb in 0..10 {
        let m: f64 = (0..10).map(|hb| tsd[10 * wb + hb] as f64).sum();
        sum += m * (5.0 + 4.5 * (wb as f64 + 0.5));
        weight += m;
    }
    let (w, h) = (depth.width(), depth.height());
    let mut residuals = Vec::new();
    for y in 2..h - 2 {
        for x in 2..w - 2 {
            let window = || (0..25).map(|k| (x + k % 5 - 2, y + k / 5 - 2));
            if !window().all(|q| f.mask[q] == 2 && depth[q].is_finite()) {
                continue;
            }
            let mean = window().map(|q| depth[q] as f64).sum::<f64>() / 25.0;
            residuals.push((depth[(x, y)] as f64 - mean).abs());
        }
    }
    (sum / weight.max(1e-12), median(residuals))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn categories_differ_as_their_fabrics_do_while_items_overlap() {
    let p = SynthParams {
        categories: vec!["tshirt".into(), "shirt".into(), "sweater".into(), "towel".into()],
        items_per_class: 8,
        configs_per_item: 2,
        ..SynthParams::default()
    }
    .check()
    .unwrap();
    // Per category, per item: (TSD width, texture energy) of each configuration.
    let mut stats: BTreeMap<usize, Vec<Vec<(f64, f64)>>> = BTreeMap::new();
    for class in 0..4 {
        for item in 0..8 {
            let s = (0..2).map(|c| frame_statistics(&p, class, item, c)).collect();
            stats.entry(class).or_default().push(s);
        }
    }
    let per_class = |class: usize, pick: fn(&(f64, f64)) -> f64| {
        median(stats[&class].iter().flatten().map(pick).collect())
    };
    let width = |s: &(f64, f64)| s.0;
    let texture = |s: &(f64, f64)| s.1;
    let (tshirt, shirt, sweater, towel) = (0, 1, 2, 3);
    let summary = format!("{stats:?}");
    for (name, class) in
        [("tshirt", tshirt), ("shirt", shirt), ("sweater", sweater), ("towel", towel)]
    {
        eprintln!(
            "{name}: median TSD width {:.2} px, texture {:.3} mm",
            per_class(class, width),
            per_class(class, texture)
        );
    }
    assert!(per_class(sweater, width) > per_class(tshirt, width), "TSD width: {summary}");
    assert!(per_class(towel, texture) > per_class(shirt, texture), "texture: {summary}");
    assert!(per_class(sweater, texture) > per_class(shirt, texture), "texture: {summary}");
    // Single items overlap: some t-shirt item wrinkles wider than some sweater item, and
    // some shirt item is rougher than some sweater item.
    let item_means = |class: usize, pick: fn(&(f64, f64)) -> f64| -> Vec<f64> {
        stats[&class].iter().map(|s| s.iter().map(pick).sum::<f64>() / s.len() as f64).collect()
    };
    let overlap = |a: Vec<f64>, b: Vec<f64>| {
        a.iter().cloned().fold(f64::MIN, f64::max) > b.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(overlap(item_means(tshirt, width), item_means(sweater, width)), "{summary}");
    assert!(overlap(item_means(shirt, texture), item_means(sweater, texture)), "{summary}");
}

#[test]
fn written_frames_read_back_as_generated() {
    let dir = tempfile::tempdir().unwrap();
    let p = small(5).check().unwrap();
    synthesize(&p, dir.path(), false).unwrap();
    let f = synth_frame(&p, 1, 0, 1);
    let m = Manifest::read(&dir.path().join("manifest.csv")).unwrap();
    let row = m
        .frames
        .iter()
        .find(|r| {
            r.item == "towel-00"
                && r.sensor == "xtion"
                && r.depth.to_string_lossy().contains("_c01_")
        })
        .unwrap();
    let opts = DepthReadOptions { depth_scale_mm: row.depth_scale_mm, max_pixels: 1 << 20 };
    let depth = read_depth(&row.depth, &opts).unwrap();
    let expected = f.depth[1].1.map(|&u| if u == 0 { f32::NAN } else { u as f32 * 0.1 });
    for (a, b) in depth.data().iter().zip(expected.data()) {
        assert!(a.is_nan() && b.is_nan() || (a - b).abs() < 1e-3, "{a} vs {b}");
    }
    assert_eq!(read_mask(row.mask.as_ref().unwrap(), 160, 120, 1 << 20).unwrap(), f.mask);
}

#[test]
fn bad_synth_options_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    for args in [
        vec!["--items-per-class", "1"],
        vec!["--width", "10"],
        vec!["--categories", "tshirt,socks"],
        vec!["--configs-per-item", "0"],
    ] {
        let o = Command::new(BIN).arg("synth").arg("--out").arg(&out).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    let o =
        Command::new(BIN).args(["synth", "--sensor", "lidar", "--out"]).arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

/// The bytes of a small dataset (both sensors, 96x64): any change to the single-garment
/// output shows here. Recorded before pile scenes were added, and again when wrinkles
/// stopped stacking up over folded layers (`crumpled_garments_are_as_tall_as_cloth_on_a_table`). Values from
/// this machine's libm; a platform whose `exp`/`sin` round differently would differ too.
#[test]
fn single_garment_output_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams {
        categories: vec!["tshirt".into(), "jeans".into()],
        items_per_class: 2,
        configs_per_item: 2,
        width: 96,
        height: 64,
        sensors: vec![Sensor::Stereo, Sensor::Xtion],
        seed: 2017,
        ..SynthParams::default()
    };
    synthesize(&p.check().unwrap(), dir.path(), false).unwrap();
    let files = tree(dir.path());
    let mut all = crc32fast::Hasher::new();
    let mut listing = String::new();
    // The pixels only: the manifest gained the camera columns (checked below), the PNGs
    // are what they were (e04a8b2b with the old six-column manifest).
    for (path, bytes) in files.iter().filter(|(p, _)| *p != "manifest.csv") {
        let crc = crc32fast::hash(bytes);
        all.update(path.as_bytes());
        all.update(&crc.to_le_bytes());
        listing.push_str(&format!("{path} {crc:08x}\n"));
    }
    assert_eq!(files.len(), 33, "{listing}");
    assert_eq!(format!("{:08x}", all.finalize()), "db329eff", "{listing}");
    let m = Manifest::read(&dir.path().join("manifest.csv")).unwrap();
    assert!(m.frames.iter().all(|f| f.camera == Some(Intrinsics::default_for(96, 64))));
}

#[test]
fn the_manifest_states_each_knobs_camera_and_depth_unit() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams {
        categories: vec!["shirt".into(), "towel".into()],
        items_per_class: 2,
        configs_per_item: 1,
        fov_deg: 40.0,
        depth_unit_mm: 1.0,
        sensors: vec![Sensor::Stereo, Sensor::Xtion],
        seed: 4,
        ..SynthParams::default()
    };
    synthesize(&p.check().unwrap(), dir.path(), false).unwrap();
    let m = Manifest::read(&dir.path().join("manifest.csv")).unwrap();
    assert_eq!(m.frames.len(), 8);
    let f = 320.0 / 20.0f64.to_radians().tan();
    for row in &m.frames {
        assert_eq!(row.depth_scale_mm, 1.0);
        assert_eq!(row.camera, Some(Intrinsics { fx: f, fy: f, cx: 319.5, cy: 239.5 }));
        // Whole millimetres: the table is 1066-1371 mm (lens-scaled) away.
        let opts = DepthReadOptions { depth_scale_mm: 1.0, max_pixels: 1 << 20 };
        let depth = read_depth(&row.depth, &opts).unwrap();
        let centre = depth[(320, 240)];
        assert!((900.0..1600.0).contains(&centre) && centre.fract() == 0.0, "{centre}");
    }
}

/// Runs `clothsort synth` with `args`: exit code and stderr.
fn synth_cli(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(BIN).arg("synth").args(args).output().unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn a_conditions_file_renders_the_same_items_under_each_name() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("two.toml");
    std::fs::write(
        &file,
        "[[condition]]\nname = \"near-stereo\"\nsensor = \"stereo\"\nwidth = 160\nheight = 120\n\n\
         [[condition]]\nname = \"far.xtion_3\"\nsensor = \"xtion\"\nnoise_scale = 3.0\n\
         depth_unit_mm = 0.5\nfov_deg = 40.0\ndistance_mm = [1000.0, 1100.0]\nwidth = 200\n\
         height = 150\nrandomise = true\n",
    )
    .unwrap();
    let out = dir.path().join("o");
    let f = file.to_str().unwrap();
    let common = ["--categories", "tshirt,towel", "--items-per-class", "2", "--configs-per-item"];
    let (code, err) = synth_cli(
        &[&["--conditions", f, "--out", out.to_str().unwrap()], &common[..], &["2"]].concat(),
    );
    assert_eq!(code, Some(0), "{err}");
    let m = Manifest::read(&out.join("manifest.csv")).unwrap();
    assert_eq!(m.frames.len(), 2 * 2 * 2 * 2);
    let items = |name: &str| -> Vec<(String, String)> {
        let rows = m.frames.iter().filter(|r| r.sensor == name);
        rows.map(|r| (r.item.clone(), r.depth.file_name().unwrap().to_string_lossy().into()))
            .collect()
    };
    assert_eq!(items("near-stereo").len(), 8);
    assert_eq!(items("near-stereo"), items("far.xtion_3"), "the same items and configurations");
    for r in &m.frames {
        let rel = r.depth.strip_prefix(&out).unwrap();
        assert!(rel.starts_with(Path::new(&r.sensor).join(&r.category)), "{}", rel.display());
        let (scale, width) = if r.sensor == "near-stereo" { (0.1, 160) } else { (0.5, 200) };
        assert_eq!(r.depth_scale_mm, scale);
        let cam = r.camera.unwrap();
        assert_eq!(cam.cx, (width as f64 - 1.0) / 2.0);
        let mask = read_mask(r.mask.as_ref().unwrap(), width, width * 3 / 4, 1 << 20).unwrap();
        assert!(mask.data().contains(&2));
    }
    let far = m.frames.iter().find(|r| r.sensor == "far.xtion_3").unwrap();
    assert_eq!(far.camera.unwrap().fx, 100.0 / 20.0f64.to_radians().tan());
}

#[test]
fn bad_conditions_files_are_one_line_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let ok = "[[condition]]\nname = \"a\"\nsensor = \"stereo\"\n";
    for (what, text, expect) in [
        ("syntax", "[[condition]\nname = \"a\"", "condition"),
        ("unknown key", "[[condition]]\nname = \"a\"\nsensor = \"stereo\"\nlens = 3\n", "lens"),
        ("duplicate", &format!("{ok}{ok}"), "`a` given twice"),
        ("bad name", "[[condition]]\nname = \"a/b\"\nsensor = \"stereo\"\n", "`a/b`"),
        ("no sensor", "[[condition]]\nname = \"a\"\n", "sensor"),
        ("bad sensor", "[[condition]]\nname = \"a\"\nsensor = \"lidar\"\n", "lidar"),
        ("none", "", "condition"),
        ("bad value", &format!("{ok}fov_deg = 5.0\n"), "condition `a`: fov_deg 5"),
        ("overflow", &format!("{ok}depth_unit_mm = 0.01\n"), "depth_unit_mm 0.01 overflows"),
    ] {
        let file = dir.path().join(format!("{}.toml", what.replace(' ', "_")));
        std::fs::write(&file, text).unwrap();
        let (code, err) =
            synth_cli(&["--conditions", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(code, Some(2), "{what}: {err}");
        assert_eq!(err.lines().count(), 1, "{what}: {err}");
        assert!(err.contains(file.to_str().unwrap()) && err.contains(expect), "{what}: {err}");
    }
    // The file's settings cannot be mixed with the single-condition flags.
    let file = dir.path().join("ok.toml");
    std::fs::write(&file, ok).unwrap();
    for flag in [["--sensor", "xtion"], ["--noise-scale", "2"], ["--width", "320"]] {
        let args =
            [&["--conditions", file.to_str().unwrap(), "--out", out.to_str().unwrap()], &flag[..]];
        assert_eq!(synth_cli(&args.concat()).0, Some(2), "{flag:?}");
    }
}

#[test]
fn bad_knobs_are_one_line_errors_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    for (args, flag) in [
        (vec!["--noise-scale=-1"], "--noise-scale -1"),
        (vec!["--noise-scale", "NaN"], "--noise-scale NaN"),
        (vec!["--depth-unit-mm", "0"], "--depth-unit-mm 0"),
        (vec!["--depth-unit-mm", "0.02"], "--depth-unit-mm 0.02 overflows"),
        (vec!["--fov-deg", "10"], "--fov-deg 10"),
        (vec!["--distance-mm", "900,700"], "--distance-mm 900,700"),
        (vec!["--distance-mm", "800"], "--distance-mm `800`"),
        (vec!["--distance-mm", "a,b"], "--distance-mm `a,b`"),
        (vec!["--randomise", "--scene", "pile"], "--randomise is for --scene single"),
        (vec!["--fov-deg", "40", "--scene", "pile-views"], "--fov-deg is for --scene single"),
    ] {
        let (code, err) = synth_cli(&[&["--out", out.to_str().unwrap()], &args[..]].concat());
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: {err}");
    }
}
