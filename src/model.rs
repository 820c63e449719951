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
    /// What `train --tune` chose (C, gamma, block weights, grid, inner accuracy); the block
    /// weights are applied by [`FeatureEncoder`]. Absent in untuned models and older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tuning: Option<TuneChoice>,
}

#[derive(Serialize, Deserialize)]
struct Header {
    version: u32,
    payload_bytes: u64,
    payload_crc32: u32,
    labels: Vec<String>,
    blocks: String,
    classifier: String,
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
                x = choice.weights.apply(&x);
                encoder.block_weights = Some(choice.weights.clone());
                fit_settings = choice.apply(&settings);
                (settings.c, settings.gamma) = (fit_settings.c, fit_settings.gamma);
                Some(choice)
            }
            _ => None,
        };
        let classifier = fit_settings.fit(&x, &y, labels.len())?;
        Ok(Model { labels, feature_params, encoder, settings, classifier, tuning })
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
