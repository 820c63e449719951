//! The kinds of work the server queues, and how a worker runs each.
//!
//! Every kind shares the queue, the deadline, the panic guard and the metrics; each is a
//! [`Job`] variant and its arm in [`JobContext::run`].

use super::answer::ApiError;
use super::queue::Outcome;
use super::upload::Upload;
use crate::camera::SceneCamera;
use crate::io::DepthReadOptions;
use crate::params::CheckedParams;
use crate::recogniser::Recogniser;
use crate::sorting::{scene_json, sort_scene_depth, SortParams};
use std::sync::Arc;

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
        let (depth, mask) = job.upload.sources();
        let recogniser = &self.recogniser;
        sort_scene_depth(recogniser, &self.sort, &job.camera, &depth, mask.as_ref(), &read)
            .map(|(_, result)| scene_json(depth.name(), &result))
            .map_err(|e| ApiError::from_error(&e))
    }

    /// Runs `classify`'s own function on the upload's bytes, decoded in memory under the
    /// client's names, so answer and errors are the CLI's for a file of that name.
    fn classify(&self, job: ClassifyJob) -> Outcome {
        let read =
            DepthReadOptions { depth_scale_mm: job.depth_scale_mm, max_pixels: self.max_pixels };
        let (depth, mask) = job.upload.sources();
        self.recogniser
            .classify_depth(&self.params, &depth, mask.as_ref(), &read)
            .map(|c| serde_json::to_value(c).expect("a classification serialises"))
            .map_err(|e| ApiError::from_error(&e))
    }
}
