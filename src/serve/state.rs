//! The server's settings and what every request shares.

use super::jobs::{Job, JobContext};
use super::metrics::Metrics;
use super::queue::JobQueue;
use super::warm_up::warm_up;
use crate::camera::Lens;
use crate::error::{Error, Result};
use crate::features::{Backend, BackendChoice};
use crate::model::{Model, MODEL_VERSION};
use crate::recogniser::Recogniser;
use crate::sorting::SortParams;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `clothsort serve`'s options.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub model: PathBuf,
    /// `host:port` to listen on; port 0 lets the system choose.
    pub listen: String,
    pub backend: BackendChoice,
    /// Worker threads on the CPU backend (default: every core); a GPU backend has one.
    pub workers: Option<usize>,
    /// Jobs that may wait for a worker; one more is refused with 503.
    pub queue: usize,
    pub max_body_bytes: usize,
    /// Longest time from queueing a frame to its answer; later is 504.
    pub deadline: Duration,
    /// Frames with more pixels are refused (413) before decoding.
    pub max_pixels: u64,
    /// `/v1/sort-scene`'s segmentation, occlusion and grasp parameters.
    pub sort: SortParams,
    /// Compute one bundled frame before listening (pipelines built, memory mapped).
    pub warm_up: bool,
    /// With the warm-up on a GPU backend, compare the GPU's frame with the CPU's and refuse
    /// to start when they disagree.
    pub check_gpu: bool,
    /// `--camera` / `--fov-deg`: the lens of frames whose request states none.
    pub lens: Option<Lens>,
}

impl ServeConfig {
    /// Refuses settings that cannot work, naming the option.
    pub fn check(&self) -> Result<()> {
        let positive = [
            ("--queue", self.queue as u64),
            ("--workers", self.workers.map_or(1, |w| w as u64)),
            ("--max-body-mb", self.max_body_bytes as u64),
            ("--deadline-ms", self.deadline.as_millis() as u64),
            ("--max-pixels", self.max_pixels),
        ];
        for (flag, value) in positive {
            if value == 0 {
                return Err(Error::parameter(format!("{flag} must be at least 1")));
            }
        }
        Ok(())
    }
}

/// What the routes share: the queue in front of the workers, the counters and the fixed
/// part of the health answer.
pub struct AppState {
    pub queue: JobQueue<Job>,
    pub metrics: Metrics,
    pub started: Instant,
    pub deadline: Duration,
    pub max_body_bytes: usize,
    /// The server's `--camera` / `--fov-deg`, for sort-scene requests that state no camera.
    pub lens: Option<Lens>,
    /// `GET /v1/health` without `uptime_s` and the live queue numbers.
    pub health: Value,
}

impl AppState {
    /// Loads the model, opens the backend, prepares the recogniser once and starts the
    /// workers.
    pub fn start(config: &ServeConfig) -> Result<AppState> {
        let model = Model::load(&config.model)?;
        let params = model.frame_params()?.with_lens(config.lens);
        let backend = Backend::open(config.backend)?;
        // One device queue: a second GPU worker would only wait on the first.
        let workers = match backend.engine() {
            Some(_) => 1,
            None => config
                .workers
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        };
        let health = json!({
            "status": "ok",
            "server": format!("clothsort {}", env!("CARGO_PKG_VERSION")),
            "model": {
                "path": config.model,
                "version": MODEL_VERSION,
                "labels": model.labels,
                "blocks": model.encoder.blocks.name(),
                "classifier": model.settings.kind.name(),
            },
            "backend": backend.name(),
            "adapter": backend.adapter(),
            "workers": workers,
            "queue_capacity": config.queue,
            "deadline_ms": config.deadline.as_millis() as u64,
            "max_body_bytes": config.max_body_bytes,
        });
        let context = JobContext {
            recogniser: Arc::new(Recogniser::new(model, backend)?),
            params,
            sort: config.sort.clone(),
            max_pixels: config.max_pixels,
        };
        let mut health = health;
        if config.warm_up {
            health["warm_up"] = warm_up(&context, config.check_gpu)?;
        }
        let queue = JobQueue::start(workers, config.queue, move |job| context.run(job))
            .map_err(|e| Error::io(std::path::Path::new("worker thread"), e))?;
        Ok(AppState {
            queue,
            metrics: Metrics::default(),
            started: Instant::now(),
            deadline: config.deadline,
            max_body_bytes: config.max_body_bytes,
            lens: config.lens,
            health,
        })
    }

    /// The health answer now.
    pub fn health_now(&self) -> Value {
        let mut v = self.health.clone();
        let stats = self.queue.stats();
        v["uptime_s"] = self.started.elapsed().as_secs_f64().into();
        v["queue_depth"] = stats.waiting.load(std::sync::atomic::Ordering::SeqCst).into();
        v["jobs_running"] = stats.running.load(std::sync::atomic::Ordering::SeqCst).into();
        v
    }

    /// One line on the model and the workers, for the log.
    pub fn describe(&self) -> String {
        let h = &self.health;
        let checked = h["warm_up"]["gpu_check"]["passed"] == true;
        let warm = match h["warm_up"]["ms"].as_f64() {
            Some(ms) if checked => {
                format!(", warmed up in {ms:.0} ms, the GPU agreeing with the CPU")
            }
            Some(ms) => format!(", warmed up in {ms:.0} ms"),
            None => String::new(),
        };
        format!(
            "clothsort serve: model {} ({} on {}, labels {}), backend {}{}, {} worker(s), \
             queue {}{warm}",
            h["model"]["path"].as_str().unwrap_or("?"),
            h["model"]["classifier"].as_str().unwrap_or("?"),
            h["model"]["blocks"].as_str().unwrap_or("?"),
            h["model"]["labels"]
                .as_array()
                .map(|l| l.iter().filter_map(Value::as_str).collect::<Vec<_>>().join(","))
                .unwrap_or_default(),
            h["backend"].as_str().unwrap_or("?"),
            h["adapter"].as_str().map(|a| format!(" ({a})")).unwrap_or_default(),
            self.queue.workers(),
            self.queue.capacity(),
        )
    }
}
