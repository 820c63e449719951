//! A trained model: one versioned, self-describing file holding everything `classify` needs
//! (feature parameters, codebook, LLC settings, scaler, classifier, labels).
//!
//! Layout: the line `clothsort-model`, a JSON header line (`version`, `payload_bytes`,
//! `payload_crc32`, the labels, blocks and classifier, for people and scripts), then the
//! payload in CBOR. A model of another version, a truncated file or a flipped bit is refused
//! with a one-line error before anything is deserialised.

use crate::classifier::choice::{ClassifierSettings, TrainedClassifier};
use crate::classifier::Classifier;
use crate::dataset::FrameRecord;
use crate::error::{Error, Result};
use crate::fusion::{Block, BlockSet, CodebookSettings, FeatureEncoder};
use crate::io::write_atomic;
use crate::params::{CheckedParams, FeatureParams};
use crate::tune::{tune, TuneChoice, TuneProblem};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Bumped whenever the payload's layout changes.
pub const MODEL_VERSION: u32 = 1;
const MAGIC: &str = "clothsort-model";

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Model {
    pub labels: Vec<String>,
    /// The per-frame stage parameters the training frames were computed with.
    pub feature_params: FeatureParams,
    pub encoder: FeatureEncoder,
    pub settings: ClassifierSettings,
    pub classifier: TrainedClassifier,
    /// The training frames' pixel footprint on the garment, for `classify`'s check that a
    /// frame was seen through a like camera. Absent in models from before it was stored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixel_footprint: Option<PixelFootprint>,
    /// What `train --tune` chose (C, gamma, block weights, grid, inner accuracy); the block
    /// weights are applied by [`FeatureEncoder`]. Absent in untuned models and older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tuning: Option<TuneChoice>,
}

/// Median and 10th-90th percentile range of the training frames' `pixel_mm`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PixelFootprint {
    pub median_mm: f64,
    pub p10_mm: f64,
    pub p90_mm: f64,
}

impl PixelFootprint {
    /// The footprint of frames with these `pixel_mm` (non-positive values, unknown, are
    /// skipped); `None` when no frame has one. Percentiles are the nearest-rank sample at
    /// `round(p * (n - 1))`.
    ///
    /// ```
    /// use clothsort::model::PixelFootprint;
    /// let f = PixelFootprint::of(&[5.0, 1.0, 3.0, 2.0, 4.0, 0.0]).unwrap();
    /// assert_eq!((f.median_mm, f.p10_mm, f.p90_mm), (3.0, 1.0, 5.0));
    /// assert_eq!(PixelFootprint::of(&[0.0]), None);
    /// ```
    pub fn of(pixel_mm: &[f64]) -> Option<PixelFootprint> {
        let mut v: Vec<f64> =
            pixel_mm.iter().copied().filter(|p| p.is_finite() && *p > 0.0).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let at = |p: f64| v[(p * (v.len() - 1) as f64).round() as usize];
        Some(PixelFootprint { median_mm: at(0.5), p10_mm: at(0.1), p90_mm: at(0.9) })
    }

    /// `frame_mm / median`, when it is beyond a factor 2 either way (the blocks measured in
    /// millimetres then see another scale than they were trained on).
    ///
    /// ```
    /// use clothsort::model::PixelFootprint;
    /// let f = PixelFootprint { median_mm: 2.0, p10_mm: 1.8, p90_mm: 2.2 };
    /// assert_eq!(f.mismatch(4.0), None);
    /// assert_eq!(f.mismatch(4.2), Some(2.1));
    /// assert_eq!(f.mismatch(0.8), Some(0.4));
    /// ```
    pub fn mismatch(&self, frame_mm: f64) -> Option<f64> {
        let ratio = frame_mm / self.median_mm;
        (!(0.5..=2.0).contains(&ratio)).then_some(ratio)
    }
}

#[derive(Serialize, Deserialize)]
struct Header {
    version: u32,
    payload_bytes: u64,
    payload_crc32: u32,
    labels: Vec<String>,
    blocks: String,
    classifier: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pixel_footprint: Option<PixelFootprint>,
}

impl Model {
    /// Learns codebook, scaler and classifier from all `frames`; with `settings.tune`, first
    /// chooses C, gamma and the block weights by an inner cross-validation on them
    /// ([`crate::tune`]).
    pub fn train(
        frames: &[FrameRecord],
        feature_params: FeatureParams,
        blocks: &BlockSet,
        codebook: &CodebookSettings,
        settings: &ClassifierSettings,
        seed: u64,
    ) -> Result<Model> {
        settings.check()?;
        let (labels, y) = crate::eval::label_indices(frames.iter().map(|f| f.category.as_str()));
        let refs: Vec<&FrameRecord> = frames.iter().collect();
        let (mut encoder, mut x, raw) =
            FeatureEncoder::fit_with_raw(&refs, blocks, codebook, seed)?;
        let mut settings = settings.clone();
        settings.seed = seed;
        let mut fit_settings = settings.clone();
        let tuning = match (&settings.tune, frames.first()) {
            (Some(t), Some(first)) => {
                // Every frame trains: there is no test item to keep out.
                let (layout, none) = (encoder.layout(first), Default::default());
                let items: Vec<&str> = frames.iter().map(|f| f.item.as_str()).collect();
                let problem = TuneProblem {
                    x: &raw,
                    layout: &layout,
                    y: &y,
                    n_classes: labels.len(),
                    items: &items,
                    outer_test_items: &none,
                };
                let choice = tune(&problem, &settings, t, seed)?;
                if crate::tune::TuneChoice::weights_rows(&settings) {
                    x = choice.weights.apply(&x);
                    encoder.block_weights = Some(choice.weights.clone());
                }
                fit_settings = choice.apply(&settings);
                (settings.c, settings.gamma) = (fit_settings.c, fit_settings.gamma);
                settings.fusion = fit_settings.fusion.clone();
                Some(choice)
            }
            _ => None,
        };
        let lengths: Vec<usize> = match frames.first() {
            Some(first) => encoder.layout(first).iter().map(|(_, l)| *l).collect(),
            None => vec![x.cols()],
        };
        let classifier = fit_settings.fit(&x, &lengths, &y, labels.len())?;
        let pixel_mm: Vec<f64> = frames.iter().map(|f| f.pixel_mm).collect();
        let pixel_footprint = PixelFootprint::of(&pixel_mm);
        Ok(Model { labels, feature_params, encoder, settings, classifier, pixel_footprint, tuning })
    }

    /// The checked per-frame parameters for classifying with this model: its training
    /// parameters, FINDDD off unless its blocks use it.
    pub fn frame_params(&self) -> Result<CheckedParams> {
        Ok(self.feature_params.clone().check()?.with_finddd(self.uses_finddd()))
    }

    /// Whether the model's fused vector has the FINDDD block.
    pub fn uses_finddd(&self) -> bool {
        self.encoder.blocks.blocks().contains(&Block::Finddd)
    }

    /// Adapts the model to the sensor that made `frames` (unlabeled; at least 2, better
    /// 50 or more): see [`crate::alignment`] and [`FeatureEncoder::adapt_to`].
    pub fn adapt_to(&mut self, frames: &[FrameRecord]) -> Result<()> {
        self.encoder.adapt_to(&frames.iter().collect::<Vec<_>>())
    }

    /// `(category, score per label)` of one frame.
    pub fn classify(&self, frame: &FrameRecord) -> Result<(String, Vec<f64>)> {
        let x = self.encoder.encode(&[frame])?;
        let scores = self.classifier.scores(x.row(0));
        let best = crate::classifier::argmax(&scores);
        Ok((self.labels[best].clone(), scores))
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let mut payload = Vec::new();
        ciborium::into_writer(self, &mut payload)
            .map_err(|e| Error::input(format!("cannot encode the model: {e}")))?;
        let header = Header {
            version: MODEL_VERSION,
            payload_bytes: payload.len() as u64,
            payload_crc32: crc32fast::hash(&payload),
            labels: self.labels.clone(),
            blocks: self.encoder.blocks.name(),
            classifier: self.settings.kind.name().to_string(),
            pixel_footprint: self.pixel_footprint,
        };
        let header = serde_json::to_string(&header).expect("the header serialises");
        write_atomic(path, |w| {
            writeln!(w, "{MAGIC}")?;
            writeln!(w, "{header}")?;
            w.write_all(&payload)
        })
    }

    pub fn load(path: &Path) -> Result<Model> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let bad = |why: String| Error::decoding(path, why);
        let mut lines = bytes.splitn(3, |&b| b == b'\n');
        if lines.next() != Some(MAGIC.as_bytes()) {
            return Err(bad("not a clothsort model (no `clothsort-model` first line)".into()));
        }
        let header_line = lines.next().ok_or_else(|| bad("truncated model header".into()))?;
        let header: Header = serde_json::from_slice(header_line)
            .map_err(|e| bad(format!("damaged model header ({e})")))?;
        if header.version != MODEL_VERSION {
            return Err(Error::unsupported(
                path,
                format!(
                    "model format version {}, this clothsort reads version {MODEL_VERSION}: \
                     retrain it with `clothsort train`",
                    header.version
                ),
            ));
        }
        let payload = lines.next().unwrap_or_default();
        if payload.len() as u64 != header.payload_bytes {
            return Err(bad(format!(
                "truncated or padded model: {} payload bytes, the header says {}",
                payload.len(),
                header.payload_bytes
            )));
        }
        if crc32fast::hash(payload) != header.payload_crc32 {
            return Err(bad("damaged model: payload checksum mismatch".into()));
        }
        ciborium::from_reader(payload).map_err(|e| bad(format!("damaged model payload ({e})")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two categories of two frames each, the S and T blocks only (no codebook to learn).
    fn frames() -> Vec<FrameRecord> {
        let frame = |k: usize| FrameRecord {
            item: format!("item-{k}"),
            category: if k < 2 { "towel".into() } else { "jeans".into() },
            sensor: "stereo".into(),
            si: (0..9).map(|i| ((i + 3 * k) % 5) as f32).collect(),
            lbp: vec![0.0; 174],
            tsd: (0..100).map(|i| ((i * (k + 1)) % 7) as f32).collect(),
            bsp: Vec::new(),
            finddd: Vec::new(),
            pixel_mm: [2.0, 1.0, 4.0, 3.0][k],
        };
        (0..4).map(frame).collect()
    }

    fn model() -> Model {
        let blocks: BlockSet = "S,T".parse().unwrap();
        let settings = ClassifierSettings::default();
        Model::train(&frames(), Default::default(), &blocks, &Default::default(), &settings, 0)
            .unwrap()
    }

    #[test]
    fn training_stores_the_pixel_footprint() {
        // Sorted 1, 2, 3, 4: ranks round(0.5 * 3) = 2, round(0.1 * 3) = 0, round(0.9 * 3) = 3.
        let f = model().pixel_footprint.unwrap();
        assert_eq!((f.median_mm, f.p10_mm, f.p90_mm), (3.0, 1.0, 4.0));
    }

    #[test]
    fn a_model_file_from_before_the_footprint_still_loads() {
        let dir = tempfile::tempdir().unwrap();
        let (new, old) = (dir.path().join("new.model"), dir.path().join("old.model"));
        let m = model();
        m.save(&new).unwrap();
        let loaded = Model::load(&new).unwrap();
        assert_eq!(loaded.pixel_footprint, m.pixel_footprint);
        let text = std::fs::read(&new).unwrap();
        let header = String::from_utf8_lossy(text.split(|&b| b == b'\n').nth(1).unwrap());
        assert!(header.contains("\"pixel_footprint\":{\"median_mm\":3.0"), "{header}");

        // The same model written as the previous clothsort did: no field in payload or header.
        let before = Model { pixel_footprint: None, ..m.clone() };
        let mut payload = Vec::new();
        ciborium::into_writer(&before, &mut payload).unwrap();
        let header = Header {
            version: MODEL_VERSION,
            payload_bytes: payload.len() as u64,
            payload_crc32: crc32fast::hash(&payload),
            labels: m.labels.clone(),
            blocks: m.encoder.blocks.name(),
            classifier: m.settings.kind.name().to_string(),
            pixel_footprint: None,
        };
        let header = serde_json::to_string(&header).unwrap();
        assert!(!header.contains("pixel_footprint"));
        let mut bytes = format!("{MAGIC}\n{header}\n").into_bytes();
        bytes.extend_from_slice(&payload);
        std::fs::write(&old, &bytes).unwrap();
        let loaded = Model::load(&old).unwrap();
        assert_eq!(loaded.pixel_footprint, None);
        let f = &frames()[3];
        assert_eq!(loaded.classify(f).unwrap(), m.classify(f).unwrap());
    }
}
