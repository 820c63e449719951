//! The kinds of work the server queues, and how a worker runs each.
//!
//! A second kind (`/v1/sort-scene`) is one more [`Job`] variant and its arm in
//! [`JobContext::run`]; the queue, the deadline, the panic guard and the metrics are shared.

use super::answer::ApiError;
use super::queue::Outcome;
use super::upload::Upload;
use crate::cli::classify_named;
use crate::error::Error;
use crate::io::DepthReadOptions;
use crate::params::CheckedParams;
use crate::recogniser::Recogniser;
use std::path::Path;
use std::sync::Arc;

/// One queued piece of work.
#[derive(Debug)]
pub enum Job {
    /// `POST /v1/classify`: one frame's category.
    Classify(ClassifyJob),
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
    pub max_pixels: u64,
}

impl JobContext {
    /// Runs `job` on the calling (worker) thread.
    pub fn run(&self, job: Job) -> Outcome {
        match job {
            Job::Classify(j) => self.classify(j),
        }
    }

    /// Writes the upload into a fresh temporary folder under the client's names and runs
    /// `classify`'s own function on it, so answer and errors are the CLI's for that file.
    fn classify(&self, job: ClassifyJob) -> Outcome {
        let read =
            DepthReadOptions { depth_scale_mm: job.depth_scale_mm, max_pixels: self.max_pixels };
        let dir = tempfile::Builder::new()
            .prefix("clothsort-serve-")
            .tempdir()
            .map_err(|e| io_failure(&std::env::temp_dir(), e))?;
        let depth = write(dir.path(), &job.upload.depth.name, &job.upload.depth.bytes)?;
        let mask = match &job.upload.mask {
            Some(m) => Some(write(dir.path(), &m.name, &m.bytes)?),
            None => None,
        };
        let shown = Path::new(&job.upload.depth.name);
        classify_named(&self.recogniser, &self.params, &depth, mask.as_deref(), &read, shown)
            .map_err(|e| ApiError::from_pipeline(&e, dir.path()))
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<std::path::PathBuf, ApiError> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(|e| io_failure(&path, e))?;
    Ok(path)
}

/// The server's own files failed it: a 500, not the client's fault.
fn io_failure(path: &Path, e: std::io::Error) -> ApiError {
    let e = Error::io(path, e);
    ApiError::new(axum::http::StatusCode::INTERNAL_SERVER_ERROR, e.kind(), e.to_string())
}
