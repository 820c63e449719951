//! `clothsort synth --scene pile`: the files a pile run writes, and its usage errors.

use clothsort::io::{read_depth, read_mask, DepthReadOptions};
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");

fn synth(out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .args(["synth", "--scene", "pile", "--width", "160", "--height", "120"])
        .args(["--categories", "tshirt,towel", "--items-per-class", "2", "--item-offset", "4"])
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn a_pile_run_writes_the_listed_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("piles");
    let o = synth(&out, &["--garments", "3", "--piles", "2", "--sensor", "both"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let index = std::fs::read_to_string(out.join("piles.csv")).unwrap();
    let mut lines = index.lines();
    assert_eq!(lines.next(), Some("pile,depth,mask,instances,crest,json,sensor,depth_scale_mm"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4, "2 piles x 2 sensors: {index}");
    for r in &rows {
        let sensor = r[6];
        let pile: usize = r[0].parse().unwrap();
        let stem = format!("{sensor}/pile_{pile:02}");
        let expected: Vec<String> =
            ["_depth.png", "_mask.png", "_instances.png", "_crest.png", ".json"]
                .iter()
                .map(|what| format!("{stem}{what}"))
                .collect();
        assert_eq!(r[1..6].to_vec(), expected);
        assert_eq!(r[7], "0.1");
        let opts = DepthReadOptions { depth_scale_mm: 0.1, max_pixels: 1 << 20 };
        let depth = read_depth(&out.join(r[1]), &opts).unwrap();
        assert_eq!((depth.width(), depth.height()), (160, 120));
        let mask = read_mask(&out.join(r[2]), 160, 120, 1 << 20).unwrap();
        assert!(mask.data().iter().all(|&m| m <= 2) && mask.data().contains(&2));
        let instances = image::open(out.join(r[3])).unwrap().to_luma8();
        let crest = image::open(out.join(r[4])).unwrap().to_luma8();
        for ((&m, i), c) in mask.data().iter().zip(instances.pixels()).zip(crest.pixels()) {
            assert_eq!(m == 2, i.0[0] > 0);
            assert!(c.0[0] == 0 || (c.0[0] == 255 && m == 2));
        }
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(r[5])).unwrap()).unwrap();
        let garments = json["garments"].as_array().unwrap();
        assert_eq!(garments.len(), 3);
        let mut seen = 0;
        for (k, g) in garments.iter().enumerate() {
            assert_eq!(g["index"], k);
            assert_eq!(g["drop_order"], k);
            let item = g["item"].as_str().unwrap();
            // Items 4 and 5 of each category: never those of a dataset with 4 items each.
            assert!(item.ends_with("-04") || item.ends_with("-05"), "{item}");
            assert!(item.starts_with(g["category"].as_str().unwrap()));
            let px = g["visible_area_px"].as_u64().unwrap() as usize;
            assert_eq!(px, instances.pixels().filter(|p| usize::from(p.0[0]) == k + 1).count());
            seen += px;
            for j in g["covered_by"].as_array().unwrap() {
                assert!(j.as_u64().unwrap() as usize > k);
            }
        }
        assert_eq!(seen, mask.data().iter().filter(|&&m| m == 2).count());
    }
    // Nothing else but the listed files (no temporaries left behind).
    let mut files = 1;
    for sensor in ["stereo", "xtion"] {
        files += std::fs::read_dir(out.join(sensor)).unwrap().count();
    }
    assert_eq!(files, 1 + 2 * 2 * 5);
}

#[test]
fn bad_pile_options_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    for args in [
        vec!["--garments", "0"],
        // 2 categories x 2 items: 4 items to draw from.
        vec!["--garments", "5"],
        vec!["--piles", "0"],
        vec!["--garments", "40"],
    ] {
        let o = synth(&out, &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    let o =
        Command::new(BIN).args(["synth", "--scene", "heap", "--out"]).arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.join("piles.csv").exists());
}

/// `--scene pile-views`: every row is one garment of one frame of the pile being taken apart;
/// its mask is that garment's visible pixels (2), the table (1) and the rest (0). The first
/// frame is the full pile, so its views match `--scene pile`'s instance map exactly.
#[test]
fn pile_views_are_the_visible_garments_of_each_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (views, piles) = (dir.path().join("views"), dir.path().join("piles"));
    let common = ["--width", "160", "--height", "120", "--categories", "tshirt,towel"];
    let run = |scene: &str, out: &Path| {
        let o = Command::new(BIN)
            .args(["synth", "--scene", scene, "--garments", "3", "--piles", "2"])
            .args(common)
            .args(["--items-per-class", "2", "--item-offset", "0", "--out"])
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{scene}: {}", String::from_utf8_lossy(&o.stderr));
    };
    run("pile-views", &views);
    run("pile", &piles);
    let manifest = std::fs::read_to_string(views.join("manifest.csv")).unwrap();
    let mut lines = manifest.lines();
    assert_eq!(lines.next(), Some("depth,mask,item,category,sensor,depth_scale_mm,fx,fy,cx,cy"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.len() >= 4, "{manifest}");
    // Every view states the pile's camera: the default 58 degree lens at 160x120.
    let cam = kernels_ref::plane::Intrinsics::default_for(160, 120);
    let stated = [cam.fx, cam.fy, cam.cx, cam.cy].map(|v| v.to_string());
    assert!(rows.iter().all(|r| r[6..] == stated), "{manifest}");
    let read = DepthReadOptions { depth_scale_mm: 0.1, max_pixels: 1 << 20 };
    let mut first_frame_views = 0;
    for r in &rows {
        assert!(r[2].starts_with(r[3]) && ["tshirt", "towel"].contains(&r[3]), "{r:?}");
        let mask = read_mask(&views.join(r[1]), 160, 120, 1 << 20).unwrap();
        let garment = mask.data().iter().filter(|&&v| v == 2).count();
        assert!(mask.data().iter().all(|&v| v <= 2));
        assert!(garment >= 250, "{r:?}: {garment} px, under 4000 px at 640 wide scaled to 160");
        let depth = read_depth(&views.join(r[0]), &read).unwrap();
        assert!(depth.data().iter().any(|z| z.is_finite()));
        // pile_PP_s0_gG: the full pile.
        let name = r[1].rsplit('/').next().unwrap();
        let Some(rest) = name.strip_prefix(&name[..7]).and_then(|s| s.strip_prefix("_s0_g")) else {
            continue;
        };
        let g: u8 = rest.trim_end_matches("_mask.png").parse().unwrap();
        let pile = &name[..7];
        let instances = image::open(piles.join(format!("stereo/{pile}_instances.png")))
            .unwrap()
            .into_luma8()
            .into_raw();
        for (m, i) in mask.data().iter().zip(&instances) {
            assert_eq!(*m == 2, *i == g + 1, "{name}");
        }
        assert_eq!(
            std::fs::read(views.join(r[0])).unwrap(),
            std::fs::read(piles.join(format!("stereo/{pile}_depth.png"))).unwrap()
        );
        first_frame_views += 1;
    }
    assert!(first_frame_views >= 2, "{manifest}");
}
