//! A trained model made ready for many frames on one backend.
//!
//! On a GPU backend the codebook and the SVM's support vectors go to the device once, when
//! the recogniser is made; each frame's BSP encoding (LLC or BoF) and its SVM kernel values
//! then run on the device (for the averaged kernels, one upload and one kernel pass per
//! block, combined on the host). Random forests and GPs, and the min-max scaling, stay on the CPU
//! (a few microseconds per frame).

use crate::camera::UsedCamera;
use crate::classifier::choice::TrainedClassifier;
use crate::classifier::svm::{BlockRbfSvm, Kernel};
use crate::classifier::{argmax, Classifier};
use crate::dataset::FrameRecord;
use crate::encoding::{BofNorm, CheckedLlcParams};
use crate::error::Result;
use crate::features::{features_of, Backend};
use crate::fusion::BspEncoding;
use crate::gpu::{bof, llc, svm_kernel};
use crate::gpu::{GpuCodebook, GpuEngine, GpuSupportVectors, GPU_MAX_NEIGHBOURS};
use crate::io::{DepthReadOptions, Source};
use crate::model::Model;
use crate::params::CheckedParams;
use serde::Serialize;
use serde_json::{Map, Value};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One classified frame: what `classify` prints as its JSON line and `serve` answers (the
/// fields in that order), and what the camera checks need.
#[derive(Clone, Debug, Serialize)]
pub struct Classification {
    /// The frame as the caller named it.
    pub depth: PathBuf,
    pub category: String,
    /// Per label, in the model's label order.
    pub scores: Map<String, Value>,
    /// Where the stages ran: "gpu" or "cpu".
    pub backend: &'static str,
    /// The GPU adapter, when the frame ran on one.
    pub adapter: Option<String>,
    /// Every stage, then `features`, `encode_and_classify`, `total` (ms).
    pub timings_ms: Map<String, Value>,
    #[serde(skip)]
    pub camera: UsedCamera,
    #[serde(skip)]
    pub width: usize,
    #[serde(skip)]
    pub height: usize,
    /// The frame's pixel footprint (mm), for the check against the model's.
    #[serde(skip)]
    pub pixel_mm: f64,
}

/// A [`Model`] with what its backend keeps for it.
pub struct Recogniser {
    model: Model,
    backend: Backend,
    llc: CheckedLlcParams,
    codebook: Option<GpuCodebook>,
    support_vectors: Option<DeviceSvm>,
}

/// An SVM's support vectors on the device.
enum DeviceSvm {
    /// One kernel over every column.
    Whole(GpuSupportVectors),
    /// The averaged kernels: each block's columns with its own width (`None` for a block of
    /// weight 0).
    Blocks(Vec<Option<(Range<usize>, GpuSupportVectors)>>),
}

impl DeviceSvm {
    fn upload_blocks(engine: &GpuEngine, svm: &BlockRbfSvm) -> Result<DeviceSvm> {
        let kernel = svm.kernel();
        let mut blocks = Vec::new();
        for ((range, &gamma), &w) in
            kernel.ranges().into_iter().zip(svm.gammas()).zip(&kernel.weights)
        {
            if w <= 0.0 {
                blocks.push(None);
                continue;
            }
            let vectors: Vec<f64> = (0..svm.n_support_vectors())
                .flat_map(|s| svm.support_vector(s)[range.clone()].to_vec())
                .collect();
            let svs = svm_kernel::upload_support_vectors(
                engine,
                Kernel::rbf(gamma),
                range.len(),
                &vectors,
            )?;
            blocks.push(Some((range, svs)));
        }
        Ok(DeviceSvm::Blocks(blocks))
    }
}

impl Recogniser {
    /// Runs every stage and the model on one depth file (and its mask) on this backend.
    pub fn classify_file(
        &self,
        params: &CheckedParams,
        depth: &Path,
        mask: Option<&Path>,
        read: &DepthReadOptions,
    ) -> Result<Classification> {
        let mask = mask.map(Source::File);
        self.classify_depth(params, &Source::File(depth), mask.as_ref(), read)
    }

    /// [`Recogniser::classify_file`] of files or of their bytes: the one function behind
    /// `classify` and `serve`'s `/v1/classify`, which decodes uploads in memory. The result
    /// names the frame as `depth` does.
    pub fn classify_depth(
        &self,
        params: &CheckedParams,
        depth: &Source<'_>,
        mask: Option<&Source<'_>>,
        read: &DepthReadOptions,
    ) -> Result<Classification> {
        let start = Instant::now();
        let f = features_of(&self.backend, depth, mask, read, params, false)?;
        let features_ms = start.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let (category, scores) = self.classify(&FrameRecord::from_features(&f, "", ""))?;
        let classify_ms = t.elapsed().as_secs_f64() * 1e3;
        let scores: Map<String, Value> =
            self.model.labels.iter().cloned().zip(scores.into_iter().map(Value::from)).collect();
        let mut timings: Map<String, Value> =
            f.timings_ms.iter().map(|(k, v)| (k.to_string(), Value::from(*v))).collect();
        timings.insert("features".into(), features_ms.into());
        timings.insert("encode_and_classify".into(), classify_ms.into());
        timings.insert("total".into(), (start.elapsed().as_secs_f64() * 1e3).into());
        let on_gpu = f.backend == "gpu";
        Ok(Classification {
            depth: depth.name().to_path_buf(),
            category,
            scores,
            backend: f.backend,
            adapter: if on_gpu { self.backend.adapter().map(str::to_string) } else { None },
            timings_ms: timings,
            camera: f.camera,
            width: f.width,
            height: f.height,
            pixel_mm: f.pixel_mm,
        })
    }

    /// Prepares `model` for `backend` (uploads its codebook and support vectors to a GPU).
    pub fn new(model: Model, backend: Backend) -> Result<Recogniser> {
        let llc = model.encoder.llc.clone().check()?;
        let (mut codebook, mut support_vectors) = (None, None);
        if let Some(engine) = backend.engine() {
            // The device codes at most GPU_MAX_NEIGHBOURS atoms per descriptor; a model
            // trained with more is encoded on the CPU.
            if let Some(cb) = &model.encoder.codebook {
                if llc.neighbours() <= GPU_MAX_NEIGHBOURS {
                    codebook = Some(llc::upload_codebook(engine, cb)?);
                }
            }
            match &model.classifier {
                TrainedClassifier::Svm(svm) => {
                    support_vectors =
                        Some(DeviceSvm::Whole(svm_kernel::upload_svm_model(engine, svm)?));
                }
                TrainedClassifier::BlockSvm(svm) => {
                    support_vectors = Some(DeviceSvm::upload_blocks(engine, svm)?);
                }
                _ => {}
            }
        }
        Ok(Recogniser { model, backend, llc, codebook, support_vectors })
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn backend(&self) -> &Backend {
        &self.backend
    }

    /// The category of `frame` and the score of every label (the model's label order), as
    /// [`Model::classify`] gives them on the CPU.
    pub fn classify(&self, frame: &FrameRecord) -> Result<(String, Vec<f64>)> {
        let encoder = &self.model.encoder;
        let x = match (self.backend.engine(), &self.codebook) {
            (Some(engine), Some(codebook)) => {
                let code = match encoder.encoding {
                    BspEncoding::Llc => llc::encode(engine, codebook, &self.llc, &frame.bsp)?,
                    BspEncoding::Bof => bof::encode(engine, codebook, &frame.bsp, BofNorm::L1)?,
                };
                encoder.encode_with_code(frame, Some(&code))?
            }
            _ => encoder.encode(&[frame])?,
        };
        let x = x.row(0);
        let scores = match (&self.model.classifier, self.backend.engine(), &self.support_vectors) {
            (TrainedClassifier::Svm(svm), Some(engine), Some(DeviceSvm::Whole(svs))) => {
                svm.scores_from_kernel(&kernel_values(engine, svs, x)?)
            }
            (TrainedClassifier::BlockSvm(svm), Some(engine), Some(DeviceSvm::Blocks(blocks))) => {
                let per_block: Vec<Vec<f64>> = blocks
                    .iter()
                    .map(|b| match b {
                        Some((range, svs)) => kernel_values(engine, svs, &x[range.clone()]),
                        None => Ok(Vec::new()),
                    })
                    .collect::<Result<_>>()?;
                svm.scores_from_block_kernels(&per_block)
            }
            (classifier, _, _) => classifier.scores(x),
        };
        let best = argmax(&scores);
        Ok((self.model.labels[best].clone(), scores))
    }
}

fn kernel_values(engine: &GpuEngine, svs: &GpuSupportVectors, x: &[f64]) -> Result<Vec<f64>> {
    Ok(svm_kernel::values(engine, svs, x)?.into_iter().map(f64::from).collect())
}
