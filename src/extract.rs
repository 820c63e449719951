//! `clothsort extract`: per-frame features of a whole dataset, resumable and shardable.
//!
//! Each frame gives `frames/<key>.json` (its global blocks and where it came from),
//! `frames/<key>.bsp.npy` (its raw BSP descriptors, so that codebooks can be learned per fold
//! without recomputing surfaces) and `frames/<key>.finddd.npy` (the FINDDD baseline's
//! descriptors). All are written atomically, the JSON last: a frame whose JSON and
//! descriptor files exist is done, and a rerun skips it (a folder from before FINDDD gets its
//! frames recomputed). Each frame's JSON records the intrinsics it was computed with
//! (`camera`, `camera_source`); a frame whose intrinsics differ from the ones this run
//! resolves for it (another `--camera`, `--fov-deg` or manifest `fx,fy,cx,cy`) is recomputed,
//! never reused. `params.json` records the stage parameters the folder was made with;
//! a run with other parameters is refused rather than mixing two kinds of features. `index.csv` lists every finished frame in the
//! output folder, rebuilt at the end of each run, so shards running on several machines into
//! one shared folder leave a complete index behind the last one.

use crate::camera::{camera_json, CameraSource, CameraTally, UsedCamera};
use crate::error::{Error, Result};
use crate::features::features_of_files;
use crate::features::Backend;
use crate::io::{write_atomic, write_npy_matrix_f32, DepthReadOptions, Manifest, ManifestFrame};
use crate::params::CheckedParams;
use crate::progress::progress_bar;
use crate::report::features_json;
use kernels_ref::finddd::FINDDD_DIMS;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which part of the manifest this run does: frame `k` belongs to shard `k % count`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `I/N` with `0 <= I < N`.
    fn from_str(s: &str) -> std::result::Result<Shard, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("shard `{s}` is not I/N"))?;
        let (index, count) = (i.trim().parse::<usize>(), n.trim().parse::<usize>());
        match (index, count) {
            (Ok(index), Ok(count)) if count > 0 && index < count => Ok(Shard { index, count }),
            _ => Err(format!("shard `{s}` must be I/N with 0 <= I < N")),
        }
    }
}

pub struct ExtractOptions {
    pub out: PathBuf,
    /// Where the stages run; worker threads share it (one GPU engine for all).
    pub backend: Backend,
    pub jobs: usize,
    pub shard: Shard,
    pub max_pixels: u64,
}

#[derive(Debug, Default)]
pub struct ExtractSummary {
    pub in_shard: usize,
    pub already_done: usize,
    pub computed: usize,
    /// (depth file, one-line error) of frames that could not be processed.
    pub failed: Vec<(PathBuf, String)>,
    pub seconds: f64,
    /// The cameras of the shard's finished frames (reused or computed): for the run's note.
    pub cameras: CameraTally,
}

/// The file-name key of a frame: its depth path relative to the manifest's folder, with
/// separators replaced, so it is the same on every machine and in every shard.
pub fn frame_key(manifest_dir: &Path, depth: &Path) -> String {
    let rel = depth.strip_prefix(manifest_dir).unwrap_or(depth);
    let text = rel.to_string_lossy();
    text.chars()
        .map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' })
        .collect()
}

/// Runs the pipeline on every frame of the shard that is not done yet.
pub fn extract(
    manifest: &Manifest,
    manifest_dir: &Path,
    params: &CheckedParams,
    opts: &ExtractOptions,
) -> Result<ExtractSummary> {
    let frames_dir = opts.out.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| Error::io(&frames_dir, e))?;
    let mine: Vec<&ManifestFrame> = manifest
        .frames
        .iter()
        .enumerate()
        .filter(|(k, _)| k % opts.shard.count == opts.shard.index)
        .map(|(_, f)| f)
        .collect();
    check_params_file(&opts.out, params)?;
    let key = |f: &ManifestFrame| frame_key(manifest_dir, &f.depth);
    let mut cameras = CameraTally::default();
    let mut todo: Vec<&ManifestFrame> = Vec::new();
    for &f in &mine {
        match reusable(&frames_dir, &key(f), &params.for_frame(f.camera))? {
            Some((camera, w, h)) => cameras.add(&camera, w, h),
            None => todo.push(f),
        }
    }
    let bar = progress_bar(todo.len(), "frames", true);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs)
        .build()
        .map_err(|e| Error::parameter(format!("`jobs` {}: {e}", opts.jobs)))?;
    let start = Instant::now();
    type Done = (UsedCamera, usize, usize);
    let results: Vec<std::result::Result<Done, (PathBuf, Error)>> = pool.install(|| {
        todo.par_iter()
            .map(|f| {
                let r = extract_frame(f, manifest_dir, &frames_dir, params, opts);
                bar.inc(1);
                r.map_err(|e| (f.depth.clone(), e))
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut failed: Vec<(PathBuf, String)> = Vec::new();
    for r in results {
        match r {
            Ok((camera, w, h)) => cameras.add(&camera, w, h),
            // The device's fault, not the frame's: stop (finished frames are kept, so a
            // rerun on a working device resumes) rather than list every frame as bad.
            Err((_, e @ Error::Device { .. })) => return Err(e),
            Err((depth, e)) => failed.push((depth, e.to_string())),
        }
    }
    write_index(manifest, manifest_dir, &opts.out)?;
    Ok(ExtractSummary {
        in_shard: mine.len(),
        already_done: mine.len() - todo.len(),
        computed: todo.len() - failed.len(),
        failed,
        seconds: start.elapsed().as_secs_f64(),
        cameras,
    })
}

/// One frame, with the manifest row's camera when it states one: BSP descriptors first, the
/// JSON (the "done" marker) last. Returns the camera used and the frame's size.
fn extract_frame(
    f: &ManifestFrame,
    manifest_dir: &Path,
    dir: &Path,
    params: &CheckedParams,
    opts: &ExtractOptions,
) -> Result<(UsedCamera, usize, usize)> {
    let key = frame_key(manifest_dir, &f.depth);
    let read = DepthReadOptions { depth_scale_mm: f.depth_scale_mm, max_pixels: opts.max_pixels };
    let backend = &opts.backend;
    let params = params.for_frame(f.camera);
    let features = features_of_files(backend, &f.depth, f.mask.as_deref(), &read, &params, false)?;
    let flat: Vec<f32> = features.bsp.iter().flatten().copied().collect();
    write_npy_matrix_f32(&dir.join(format!("{key}.bsp.npy")), features.bsp.len(), 25, &flat)?;
    let flat: Vec<f32> = features.finddd.iter().flatten().copied().collect();
    let (rows, finddd) = (features.finddd.len(), dir.join(format!("{key}.finddd.npy")));
    write_npy_matrix_f32(&finddd, rows, FINDDD_DIMS, &flat)?;
    let mut json = features_json(&features, backend.adapter());
    // Timings differ from run to run; the frame files must not.
    json.as_object_mut().expect("features JSON is an object").remove("timings_ms");
    // Paths relative to the manifest and the scale as written there: the folder can move.
    let rel = |p: &Path| p.strip_prefix(manifest_dir).unwrap_or(p).to_path_buf();
    let scale: f64 = f.depth_scale_mm.to_string().parse().expect("an f32 prints as a number");
    json["frame"] = serde_json::json!({
        "depth": rel(&f.depth), "mask": f.mask.as_deref().map(rel), "item": f.item,
        "category": f.category, "sensor": f.sensor, "depth_scale_mm": scale,
    });
    let text = serde_json::to_string(&json).expect("JSON values serialise");
    write_atomic(&dir.join(format!("{key}.json")), |w| w.write_all(text.as_bytes()))?;
    Ok((features.camera, features.width, features.height))
}

/// A finished frame computed with the camera `params` resolve for it: that camera and the
/// frame's size. `None` when the frame must be (re)computed: missing files, an unreadable
/// JSON, or other intrinsics. A frame from before the `camera` field was computed with
/// `[camera]` or the default, so it is reused exactly when this run resolves one of those;
/// its JSON then gains the fields, as does one whose intrinsics match under another source.
fn reusable(
    frames: &Path,
    key: &str,
    params: &CheckedParams,
) -> Result<Option<(UsedCamera, usize, usize)>> {
    if !is_done(frames, key) {
        return Ok(None);
    }
    let path = frames.join(format!("{key}.json"));
    let Some(mut json) = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
    else {
        return Ok(None);
    };
    let size = |k: &str| json[k].as_u64().map(|v| v as usize);
    let (Some(w), Some(h)) = (size("width"), size("height")) else { return Ok(None) };
    let expected = params.camera_for(w, h);
    let (camera, source) = camera_json(&expected);
    let stored = &json["camera"];
    let same = if stored.is_null() {
        matches!(expected.source, CameraSource::Params | CameraSource::Default)
    } else {
        let value = |k: &str| stored[k].as_f64();
        let i = &expected.intrinsics;
        [value("fx"), value("fy"), value("cx"), value("cy")] == [i.fx, i.fy, i.cx, i.cy].map(Some)
    };
    if !same {
        return Ok(None);
    }
    if json["camera"] != camera || json["camera_source"] != source {
        json["camera"] = camera;
        json["camera_source"] = source;
        let text = serde_json::to_string(&json).expect("JSON values serialise");
        write_atomic(&path, |w| w.write_all(text.as_bytes()))?;
    }
    Ok(Some((expected, w, h)))
}

/// Whether frame `key` has every file a finished frame has.
fn is_done(frames: &Path, key: &str) -> bool {
    ["json", "bsp.npy", "finddd.npy"]
        .iter()
        .all(|ext| frames.join(format!("{key}.{ext}")).is_file())
}

/// Writes `out/params.json` for a new folder; refuses a folder made with other parameters.
fn check_params_file(out: &Path, params: &CheckedParams) -> Result<()> {
    let path = out.join("params.json");
    let ours = params.to_text(true);
    match std::fs::read_to_string(&path) {
        Ok(theirs) => {
            let same = serde_json::from_str::<crate::params::FeatureParams>(&theirs)
                .is_ok_and(|p| p == **params);
            if same {
                Ok(())
            } else {
                Err(Error::parameter(format!(
                    "{} was extracted with other stage parameters ({}): use another folder",
                    out.display(),
                    path.display()
                )))
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            write_atomic(&path, |w| w.write_all(ours.as_bytes()))
        }
        Err(e) => Err(Error::io(&path, e)),
    }
}

/// `index.csv`: key, depth, item, category, sensor of every finished frame, manifest order.
fn write_index(manifest: &Manifest, manifest_dir: &Path, out: &Path) -> Result<()> {
    let path = out.join("index.csv");
    let csv_err = |e: csv::Error| Error::decoding(&path, e.to_string());
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(["key", "depth", "item", "category", "sensor"]).map_err(csv_err)?;
    for f in &manifest.frames {
        let key = frame_key(manifest_dir, &f.depth);
        if is_done(&out.join("frames"), &key) {
            let depth =
                f.depth.strip_prefix(manifest_dir).unwrap_or(&f.depth).display().to_string();
            w.write_record([&key, &depth, &f.item, &f.category, &f.sensor]).map_err(csv_err)?;
        }
    }
    let bytes = w.into_inner().map_err(|e| Error::io(&path, e.into_error()))?;
    write_atomic(&path, |out| out.write_all(&bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_keys_are_stable() {
        assert_eq!("2/5".parse::<Shard>(), Ok(Shard { index: 2, count: 5 }));
        assert!("5/5".parse::<Shard>().is_err() && "1".parse::<Shard>().is_err());
        assert!("0/0".parse::<Shard>().is_err());
        let key = frame_key(Path::new("/data"), Path::new("/data/07/clothes 1.png"));
        assert_eq!(key, "07_clothes_1.png");
    }
}
