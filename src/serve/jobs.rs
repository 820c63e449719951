//! The kinds of work the server queues, and how a worker runs each.
//!
//! Every kind shares the queue, the deadline, the panic guard and the metrics; each is a
//! [`Job`] variant and its arm in [`JobContext::run`].

use super::answer::ApiError;
use super::queue::Outcome;
use super::upload::Upload;
use crate::camera::SceneCamera;
use crate::error::Error;
use crate::io::DepthReadOptions;
use crate::params::CheckedParams;
use crate::recogniser::Recogniser;
use crate::sorting::{scene_json, sort_scene_file, SortParams};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tempfile::TempDir;

/// One queued piece of work.
#[derive(Debug)]
pub enum Job {
    /// `POST /v1/classify`: one frame's category.
    Classify(ClassifyJob),
    /// `POST /v1/sort-scene`: one pile's segments, target, category and grasps.
    SortScene(SortSceneJob),
}

/// A pile frame (the upload's mask, when given, is the table's area), as uploaded.
#[derive(Debug)]
pub struct SortSceneJob {
    pub upload: Upload,
    pub depth_scale_mm: f32,
    /// The intrinsics for the grasps' camera coordinates (`?sensor=&fx=...`).
    pub camera: SceneCamera,
}

/// A frame to classify, as uploaded.
#[derive(Debug)]
pub struct ClassifyJob {
    pub upload: Upload,
    /// Millimetres per stored depth unit (`?depth_scale=`, default 1.0).
    pub depth_scale_mm: f32,
}

/// What every worker shares: the prepared model and the frame limits.
pub struct JobContext {
    pub recogniser: Arc<Recogniser>,
    pub params: CheckedParams,
    /// The sorting perception's parameters (`serve --sort-params`, `--k` ...).
    pub sort: SortParams,
    pub max_pixels: u64,
}

impl JobContext {
    /// Runs `job` on the calling (worker) thread.
    pub fn run(&self, job: Job) -> Outcome {
        match job {
            Job::Classify(j) => self.classify(j),
            Job::SortScene(j) => self.sort_scene(j),
        }
    }

    /// `sort-scene --json`'s own function on the upload, as [`JobContext::classify`] runs
    /// `classify`'s.
    fn sort_scene(&self, job: SortSceneJob) -> Outcome {
        let read =
            DepthReadOptions { depth_scale_mm: job.depth_scale_mm, max_pixels: self.max_pixels };
        let (dir, depth, mask) = stage(&job.upload)?;
        let shown = Path::new(&job.upload.depth.name);
        let recogniser = &self.recogniser;
        sort_scene_file(recogniser, &self.sort, &job.camera, &depth, mask.as_deref(), &read, shown)
            .map(|(_, result)| scene_json(shown, &result))
            .map_err(|e| ApiError::from_pipeline(&e, dir.path()))
    }

    /// Writes the upload into a fresh temporary folder under the client's names and runs
    /// `classify`'s own function on it, so answer and errors are the CLI's for that file.
    fn classify(&self, job: ClassifyJob) -> Outcome {
        let read =
            DepthReadOptions { depth_scale_mm: job.depth_scale_mm, max_pixels: self.max_pixels };
        let (dir, depth, mask) = stage(&job.upload)?;
        let shown = Path::new(&job.upload.depth.name);
        let recogniser = &self.recogniser;
        recogniser
            .classify_file(&self.params, &depth, mask.as_deref(), &read, shown)
            .map(|c| serde_json::to_value(c).expect("a classification serialises"))
            .map_err(|e| ApiError::from_pipeline(&e, dir.path()))
    }
}

/// The upload as files in a fresh temporary folder under the client's names (the readers
/// sniff formats and name files in errors exactly as for the CLI's own files).
fn stage(upload: &Upload) -> Result<(TempDir, PathBuf, Option<PathBuf>), ApiError> {
    let dir = tempfile::Builder::new()
        .prefix("clothsort-serve-")
        .tempdir()
        .map_err(|e| io_failure(&std::env::temp_dir(), e))?;
    let depth = write(dir.path(), &upload.depth.name, &upload.depth.bytes)?;
    let mask = match &upload.mask {
        Some(m) => Some(write(dir.path(), &m.name, &m.bytes)?),
        None => None,
    };
    Ok((dir, depth, mask))
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<PathBuf, ApiError> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(|e| io_failure(&path, e))?;
    Ok(path)
}

/// The server's own files failed it: a 500, not the client's fault.
fn io_failure(path: &Path, e: std::io::Error) -> ApiError {
    let e = Error::io(path, e);
    ApiError::new(axum::http::StatusCode::INTERNAL_SERVER_ERROR, e.kind(), e.to_string())
}
