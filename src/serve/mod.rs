//! `clothsort serve`: a trained model behind HTTP, loaded and prepared once.
//!
//! axum answers on a small tokio runtime; the frames are computed on worker threads that
//! share the [`Recogniser`](crate::recogniser::Recogniser) (one worker on a GPU backend, a
//! pool on the CPU) behind a bounded queue ([`queue`]). A full queue answers 503 at once, a
//! job past its deadline 504 (it finishes in the background and its worker moves on), a
//! panicking job 500 (its worker survives). SIGINT or SIGTERM stops accepting connections,
//! answers the requests in flight, then stops the workers.
//!
//! Endpoints ([`routes`]): `POST /v1/classify`, `GET /v1/health`, `GET /metrics`. A new
//! job kind (the coming `/v1/sort-scene`) is one [`Job`] variant, its arm in
//! [`JobContext::run`] and its route.

mod answer;
mod jobs;
mod metrics;
mod queue;
mod routes;
mod state;
mod upload;
mod warm_up;

pub use answer::ApiError;
pub use jobs::{ClassifyJob, Job, JobContext};
pub use metrics::{Endpoint, Metrics};
pub use queue::{Finished, JobQueue, Outcome, QueueStats, Refused};
pub use routes::router;
pub use state::{AppState, ServeConfig};
pub use upload::{read_upload, safe_name, Upload, UploadPart};

use crate::error::{Error, Result};
use std::sync::Arc;

/// Loads the model, starts the workers, binds `config.listen` and answers until SIGINT or
/// SIGTERM. Prints `clothsort serve: listening on http://ADDR` on stderr once bound (with
/// the port the system chose for `:0`).
pub fn run(config: ServeConfig) -> Result<()> {
    config.check()?;
    let state = Arc::new(AppState::start(&config)?);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("clothsort-http")
        .enable_all()
        .build()
        .map_err(|e| Error::io(std::path::Path::new("tokio runtime"), e))?;
    let served = runtime.block_on(serve_until_signal(&config.listen, state.clone()));
    eprintln!("clothsort serve: stopping the workers");
    state.queue.shut_down();
    served
}

async fn serve_until_signal(listen: &str, state: Arc<AppState>) -> Result<()> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .map_err(|e| Error::parameter(format!("--listen {listen}: cannot listen there: {e}")))?;
    let addr = listener
        .local_addr()
        .map_err(|e| Error::parameter(format!("--listen {listen}: no local address: {e}")))?;
    eprintln!("{}", state.describe());
    eprintln!("clothsort serve: listening on http://{addr}");
    axum::serve(listener, routes::router(state))
        .with_graceful_shutdown(shutdown_signal())
        .await
        .map_err(|e| Error::io(std::path::Path::new(listen), e))?;
    eprintln!("clothsort serve: answered every request in flight");
    Ok(())
}

/// Resolves on the first SIGINT (Ctrl-C) or SIGTERM (systemd's stop).
async fn shutdown_signal() {
    let interrupt = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = interrupt => eprintln!("clothsort serve: SIGINT, shutting down"),
        () = terminate => eprintln!("clothsort serve: SIGTERM, shutting down"),
    }
}
