//! `clothsort serve`: the command-line face of [`crate::serve`].

use super::{LensArgs, SortParamArgs};
use crate::error::{Error, Result};
use crate::features::BackendChoice;
use crate::io::DEFAULT_MAX_PIXELS;
use crate::serve::ServeConfig;
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args, Debug)]
pub struct ServeArgs {
    /// Trained model (`clothsort train`), loaded once.
    #[arg(long)]
    pub model: PathBuf,
    /// Address to listen on (host:port; port 0 picks a free one, printed on stderr).
    #[arg(long, default_value = "127.0.0.1:8470")]
    pub listen: String,
    /// Where the stages run: auto (GPU when an adapter exists), gpu or cpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Worker threads on the CPU backend (default: every core); the GPU backend has one.
    #[arg(long)]
    pub workers: Option<usize>,
    /// Frames that may wait for a worker; a request beyond is answered 503 at once.
    #[arg(long, default_value_t = 8)]
    pub queue: usize,
    /// Largest request body (MiB); larger is answered 413.
    #[arg(long, default_value_t = 64)]
    pub max_body_mb: usize,
    /// Longest time from queueing a frame to its answer (ms); later is answered 504.
    #[arg(long, default_value_t = 30_000)]
    pub deadline_ms: u64,
    /// Refuse frames with more pixels than this (413).
    #[arg(long, default_value_t = DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
    /// The camera of uploaded frames (a sort-scene request's own fx..cy or fov_deg win).
    #[command(flatten)]
    pub lens: LensArgs,
    /// `/v1/sort-scene`'s parameters, as `sort-scene` takes them.
    #[command(flatten)]
    pub sort: SortParamArgs,
    /// Do not compute a bundled frame before listening (the first request then builds the
    /// GPU pipelines).
    #[arg(long)]
    pub no_warm_up: bool,
    /// On a GPU backend, compare the warm-up frame with the CPU reference (as `check-gpu`
    /// does) and refuse to start when they disagree.
    #[arg(long, conflicts_with = "no_warm_up")]
    pub check_gpu: bool,
}

pub fn serve_command(a: &ServeArgs) -> Result<()> {
    let max_body_bytes = a
        .max_body_mb
        .checked_mul(1 << 20)
        .ok_or_else(|| Error::parameter(format!("--max-body-mb {} is too large", a.max_body_mb)))?;
    crate::serve::run(ServeConfig {
        model: a.model.clone(),
        listen: a.listen.clone(),
        backend: a.backend,
        workers: a.workers,
        queue: a.queue,
        max_body_bytes,
        deadline: Duration::from_millis(a.deadline_ms),
        max_pixels: a.max_pixels,
        sort: a.sort.params()?,
        warm_up: !a.no_warm_up,
        check_gpu: a.check_gpu,
        lens: a.lens.lens()?,
    })
}
