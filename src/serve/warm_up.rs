//! The frame a server computes before it listens: the bundled polo through the model, so
//! that the first request finds the GPU pipelines built and the memory mapped instead of
//! paying for them (on lavapipe ~1.7 s), and, with `--check-gpu`, the same frame on the CPU
//! reference to compare with, so that a GPU that disagrees stops the server before a robot
//! relies on it.

use super::jobs::JobContext;
use crate::bundled::CTU_FRAMES;
use crate::dataset::FrameRecord;
use crate::error::{Error, Result};
use crate::features::{features_of, Backend};
use crate::gpu_check::{compare_frames, disagreement};
use crate::io::{DepthReadOptions, Source};
use serde_json::{json, Value};
use std::path::Path;
use std::time::Instant;

/// Runs the warm-up frame; with `check_gpu` on a GPU backend, also the comparison, an error
/// when it fails. What it did, for `/v1/health`'s `warm_up`.
pub(super) fn warm_up(context: &JobContext, check_gpu: bool) -> Result<Value> {
    let (name, _, bytes) = CTU_FRAMES[0];
    let file_name = format!("{name}.png");
    let frame = Source::Bytes { name: Path::new(&file_name), bytes };
    // The bundled frame, whatever --max-pixels allows clients.
    let read = DepthReadOptions::default();
    let (recogniser, params) = (&context.recogniser, &context.params);
    let backend = recogniser.backend();
    let adapter = backend.adapter().filter(|_| check_gpu);
    // What a request does (features, then the model), with the maps kept to compare.
    let start = Instant::now();
    let features = features_of(backend, &frame, None, &read, params, adapter.is_some())?;
    recogniser.classify(&FrameRecord::from_features(&features, "", ""))?;
    let mut done = json!({ "frame": name, "ms": start.elapsed().as_secs_f64() * 1e3 });
    if let Some(adapter) = adapter {
        let cpu = features_of(&Backend::cpu(), &frame, None, &read, params, true)?;
        let checks = compare_frames(&features, &cpu);
        disagreement(adapter, checks.iter().map(|c| (name, c))).map_err(|e| {
            Error::input(format!("--check-gpu: {e}; serve with --backend cpu instead"))
        })?;
        let worst: serde_json::Map<String, Value> =
            checks.iter().map(|c| (c.name.to_string(), c.value.into())).collect();
        done["gpu_check"] = json!({ "passed": true, "checks": checks.len(), "values": worst });
    }
    Ok(done)
}
