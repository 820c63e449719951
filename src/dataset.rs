//! What the classifiers learn from: per-frame feature records, read back from the folder
//! `clothsort extract` wrote (computing missing frames first), or from a feature table.

use crate::classifier::Samples;
use crate::error::{Error, Result};
use crate::extract::{extract, frame_key, ExtractOptions, Shard};
use crate::features::Backend;
use crate::features::FrameFeatures;
use crate::io::{read_npy_matrix_f32, Manifest};
use crate::params::CheckedParams;
use kernels_ref::bsp::CONTROLS as BSP_DIMS;
use kernels_ref::finddd::FINDDD_DIMS;
use serde_json::Value;
use std::path::Path;

/// One frame's features: the global blocks and the raw BSP descriptors.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRecord {
    pub item: String,
    pub category: String,
    /// The manifest's `sensor` column (empty for a frame classified on its own).
    pub sensor: String,
    pub si: Vec<f32>,
    pub lbp: Vec<f32>,
    pub tsd: Vec<f32>,
    /// BSP descriptors, [`BSP_DIMS`] values each, row-major.
    pub bsp: Vec<f32>,
    /// FINDDD descriptors of the baseline, [`FINDDD_DIMS`] values each, row-major.
    pub finddd: Vec<f32>,
    /// Footprint of one pixel on the garment (mm) the frame was computed at (0 when unknown).
    pub pixel_mm: f64,
}

impl FrameRecord {
    /// The record of a frame the pipeline just processed.
    pub fn from_features(f: &FrameFeatures, item: &str, category: &str) -> FrameRecord {
        FrameRecord {
            item: item.to_string(),
            category: category.to_string(),
            sensor: String::new(),
            si: f.blocks.si.clone(),
            lbp: f.blocks.lbp.clone(),
            tsd: f.blocks.tsd.clone(),
            bsp: f.bsp.iter().flatten().copied().collect(),
            finddd: f.finddd.iter().flatten().copied().collect(),
            pixel_mm: f.pixel_mm,
        }
    }
}

/// The records of every manifest frame from `cache` (an `extract --out` folder), extracting
/// the frames not there yet. Frames that fail are an error naming the first of them. When
/// any frame's camera was assumed, prints the run's one `note:` line on stderr.
pub fn load_frames(
    manifest: &Manifest,
    manifest_dir: &Path,
    cache: &Path,
    params: &CheckedParams,
    backend: &Backend,
    jobs: usize,
    max_pixels: u64,
) -> Result<Vec<FrameRecord>> {
    let opts = ExtractOptions {
        out: cache.to_path_buf(),
        backend: backend.clone(),
        jobs,
        shard: Shard { index: 0, count: 1 },
        max_pixels,
    };
    let summary = extract(manifest, manifest_dir, params, &opts)?;
    summary.cameras.print_note();
    if let Some((path, why)) = summary.failed.first() {
        return Err(Error::input(format!(
            "{} of {} frames failed, first {}: {why}",
            summary.failed.len(),
            summary.in_shard,
            path.display()
        )));
    }
    manifest
        .frames
        .iter()
        .map(|f| {
            let key = frame_key(manifest_dir, &f.depth);
            let mut r = read_record(&cache.join("frames"), &key)?;
            // The manifest is the authority on labels: a relabelled frame needs no recompute.
            r.item.clone_from(&f.item);
            r.category.clone_from(&f.category);
            r.sensor.clone_from(&f.sensor);
            Ok(r)
        })
        .collect()
}

/// Reads `frames/<key>.json`, `frames/<key>.bsp.npy` and `frames/<key>.finddd.npy`.
pub fn read_record(frames: &Path, key: &str) -> Result<FrameRecord> {
    let json_path = frames.join(format!("{key}.json"));
    let text = std::fs::read_to_string(&json_path).map_err(|e| Error::io(&json_path, e))?;
    let v: Value = serde_json::from_str(&text)
        .map_err(|e| Error::decoding(&json_path, format!("bad JSON: {e}")))?;
    // `len` values, or (`len` = 0) any positive multiple of `multiple_of`: the LBP block has
    // 58 values per pyramid level, and `lbp.levels` is a parameter.
    let block = |name: &str, len: usize, multiple_of: usize| -> Result<Vec<f32>> {
        let fits = |n: usize| if len > 0 { n == len } else { n > 0 && n % multiple_of == 0 };
        let what = if len > 0 { format!("{len}-value") } else { format!("{multiple_of}k-value") };
        let values = v["blocks"][name]
            .as_array()
            .filter(|a| fits(a.len()))
            .ok_or_else(|| Error::decoding(&json_path, format!("no {what} block `{name}`")))?;
        values
            .iter()
            .map(|x| x.as_f64().map(|x| x as f32))
            .collect::<Option<Vec<f32>>>()
            .ok_or_else(|| Error::decoding(&json_path, format!("block `{name}` is not numbers")))
    };
    let text_field = |name: &str| v["frame"][name].as_str().unwrap_or_default().to_string();
    let bsp = read_descriptors(&frames.join(format!("{key}.bsp.npy")), BSP_DIMS, "BSP")?;
    let finddd =
        read_descriptors(&frames.join(format!("{key}.finddd.npy")), FINDDD_DIMS, "FINDDD")?;
    Ok(FrameRecord {
        item: text_field("item"),
        category: text_field("category"),
        si: block("si", kernels_ref::shape_index::SI_CLASSES, 1)?,
        lbp: block("lbp", 0, kernels_ref::lbp::LBP_BINS)?,
        tsd: block("tsd", 100, 1)?,
        sensor: text_field("sensor"),
        bsp,
        finddd,
        pixel_mm: v["pixel_mm"].as_f64().unwrap_or(0.0),
    })
}

/// A frame's descriptor matrix of `dims` columns (any column count when it has no rows).
fn read_descriptors(npy: &Path, dims: usize, what: &str) -> Result<Vec<f32>> {
    let (_, cols, values) = read_npy_matrix_f32(npy)?;
    if cols != dims && !values.is_empty() {
        return Err(Error::decoding(
            npy,
            format!("{cols} columns, {what} descriptors have {dims}"),
        ));
    }
    Ok(values)
}

/// A labelled feature table: CSV, a header row, numeric feature columns, an optional `fold`
/// column (0-based folds to honour) and the `label` column last.
pub struct FeatureTable {
    pub x: Samples,
    pub labels: Vec<String>,
    pub folds: Option<Vec<usize>>,
}

pub fn read_feature_table(path: &Path) -> Result<FeatureTable> {
    let bad = |line: usize, what: String| {
        Error::input(format!("feature table {} line {line}: {what}", path.display()))
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| Error::decoding(path, e.to_string()))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| Error::decoding(path, e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    if header.last().map(String::as_str) != Some("label") {
        return Err(bad(1, "the last column must be `label`".into()));
    }
    let fold_col = header.iter().position(|h| h == "fold");
    let n_features = header.len() - 1 - usize::from(fold_col.is_some());
    if n_features == 0 {
        return Err(bad(1, "no feature columns".into()));
    }
    let (mut data, mut labels, mut folds) = (Vec::new(), Vec::new(), Vec::new());
    for (k, record) in reader.records().enumerate() {
        let line = k + 2;
        let record = record.map_err(|e| Error::decoding(path, e.to_string()))?;
        if record.len() != header.len() {
            return Err(bad(
                line,
                format!("{} fields, the header has {}", record.len(), header.len()),
            ));
        }
        for (c, field) in record.iter().enumerate() {
            if Some(c) == fold_col {
                folds.push(
                    field.parse::<usize>().map_err(|_| bad(line, format!("fold `{field}`")))?,
                );
            } else if c + 1 < header.len() {
                let v: f64 = field.parse().map_err(|_| bad(line, format!("value `{field}`")))?;
                if !v.is_finite() {
                    return Err(bad(line, format!("value `{field}` is not finite")));
                }
                data.push(v);
            }
        }
        labels.push(record[header.len() - 1].to_string());
    }
    if labels.is_empty() {
        return Err(bad(2, "no rows".into()));
    }
    let rows = labels.len();
    Ok(FeatureTable {
        x: Samples::new(rows, n_features, data),
        labels,
        folds: fold_col.map(|_| folds),
    })
}
