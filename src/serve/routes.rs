//! The HTTP routes.
//!
//! - `POST /v1/classify[?depth_scale=MM][&deadline_ms=D]`: one frame (raw body, or
//!   multipart `depth` + `mask`) → `classify`'s JSON line plus `queue_ms`, `compute_ms`.
//!   `deadline_ms` can only shorten the server's `--deadline-ms`.
//! - `POST /v1/sort-scene[?depth_scale=MM][&sensor=stereo|xtion][&fx=&fy=&cx=&cy=|&fov_deg=]
//!   [&deadline_ms=D]`: one pile frame (raw body, or multipart `depth` + `mask`, the mask
//!   being the table's area) → `sort-scene --json`'s object plus `queue_ms`, `compute_ms`.
//! - `GET /v1/health`: model, backend, workers, queue, uptime.
//! - `GET /metrics`: Prometheus text.

use super::answer::{ApiError, ErrorKind};
use super::jobs::{ClassifyJob, Job, SortSceneJob};
use super::metrics::Endpoint;
use super::queue::Refused;
use super::state::AppState;
use super::upload::{read_upload, Upload};
use crate::camera::{CameraSensor, Lens, SceneCamera};
use axum::extract::{DefaultBodyLimit, Query, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The server's routes over `state`.
pub fn router(state: Arc<AppState>) -> Router {
    let limit = state.max_body_bytes;
    Router::new()
        .route("/v1/classify", post(classify))
        .route("/v1/sort-scene", post(sort_scene))
        .route("/v1/health", get(health))
        .route("/metrics", get(metrics))
        .fallback(|| async {
            ApiError::new(StatusCode::NOT_FOUND, "not_found", "no such endpoint")
        })
        .method_not_allowed_fallback(|| async {
            ApiError::new(StatusCode::METHOD_NOT_ALLOWED, "method", "method not allowed here")
        })
        .layer(DefaultBodyLimit::max(limit))
        .layer(middleware::from_fn_with_state(state.clone(), track))
        .with_state(state)
}

/// Counts every answer by endpoint, latency and error kind.
async fn track(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let endpoint = Endpoint::of_path(req.uri().path());
    let start = Instant::now();
    let response = next.run(req).await;
    let kind = response.extensions().get::<ErrorKind>().map(|k| k.0);
    state.metrics.observe(endpoint, start.elapsed(), kind);
    response
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ClassifyQuery {
    depth_scale: Option<f32>,
    deadline_ms: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SortSceneQuery {
    depth_scale: Option<f32>,
    deadline_ms: Option<u64>,
    sensor: Option<CameraSensor>,
    fov_deg: Option<f64>,
    fx: Option<f64>,
    fy: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
}

async fn classify(State(state): State<Arc<AppState>>, req: Request) -> Response {
    let answer = queued(&state, req, |q: ClassifyQuery, upload| {
        let depth_scale_mm = q.depth_scale.unwrap_or(1.0);
        Ok((q.deadline_ms, Job::Classify(ClassifyJob { upload, depth_scale_mm })))
    });
    respond(answer.await)
}

async fn sort_scene(State(state): State<Arc<AppState>>, req: Request) -> Response {
    let answer = queued(&state, req, |q: SortSceneQuery, upload| {
        let stated = q.fov_deg.is_some() || [q.fx, q.fy, q.cx, q.cy].iter().any(Option::is_some);
        let lens = match (stated, q.fov_deg) {
            (true, Some(deg)) => Some(Lens::fov("fov_deg", deg)?),
            (true, None) => None,
            (false, _) => state.lens,
        };
        let camera = SceneCamera {
            sensor: q.sensor.unwrap_or(CameraSensor::Stereo),
            lens,
            fx: q.fx,
            fy: q.fy,
            cx: q.cx,
            cy: q.cy,
        };
        let depth_scale_mm = q.depth_scale.unwrap_or(1.0);
        Ok((q.deadline_ms, Job::SortScene(SortSceneJob { upload, depth_scale_mm, camera })))
    });
    respond(answer.await)
}

fn respond(answer: Result<serde_json::Value, ApiError>) -> Response {
    match answer {
        Ok(v) => Json(v).into_response(),
        Err(e) => e.into_response(),
    }
}

/// Parses the query `Q`, reads the upload, queues the job `make` builds from them, and waits
/// for its answer within the deadline (the query's `deadline_ms` can only shorten it).
async fn queued<Q: serde::de::DeserializeOwned>(
    state: &AppState,
    req: Request,
    make: impl FnOnce(Q, Upload) -> crate::error::Result<(Option<u64>, Job)>,
) -> Result<serde_json::Value, ApiError> {
    let Query(query) =
        Query::<Q>::try_from_uri(req.uri()).map_err(|r| ApiError::parameter(r.body_text()))?;
    let upload = read_upload(req, state.max_body_bytes).await?;
    let (deadline_ms, job) = make(query, upload).map_err(|e| ApiError::from_error(&e))?;
    let deadline = match deadline_ms {
        Some(0) => return Err(ApiError::parameter("deadline_ms must be at least 1")),
        Some(ms) => state.deadline.min(Duration::from_millis(ms)),
        None => state.deadline,
    };
    let answer = state.queue.submit(job).map_err(|r| match r {
        Refused::Full => ApiError::queue_full(state.queue.capacity()),
        Refused::Closed => ApiError::shutting_down(),
    })?;
    let finished = match tokio::time::timeout(deadline, answer).await {
        Ok(Ok(f)) => f,
        Ok(Err(_)) => return Err(ApiError::shutting_down()),
        // Dropping the receiver tells the worker nobody waits (it skips or discards the job).
        Err(_) => return Err(ApiError::deadline(deadline.as_millis() as u64)),
    };
    let mut v = finished.outcome?;
    v["queue_ms"] = finished.queue_ms.into();
    v["compute_ms"] = finished.compute_ms.into();
    Ok(v)
}

async fn health(State(state): State<Arc<AppState>>) -> Response {
    Json(state.health_now()).into_response()
}

async fn metrics(State(state): State<Arc<AppState>>) -> Response {
    let q = &state.queue;
    let text = state.metrics.render(q.stats(), q.capacity(), q.workers(), state.started.elapsed());
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text).into_response()
}
