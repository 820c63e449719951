//! Error answers: an HTTP status and the JSON body `{"error": "<one line>", "kind": "..."}`.

use crate::error::Error;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::json;

/// How the server names the settings library messages name: by the query parameter or the
/// `serve` flag that sets them.
pub const SETTING_NAMES: &[(&str, &str)] =
    &[("depth_scale_mm", "depth_scale"), ("max_pixels", "--max-pixels"), ("fov_deg", "fov_deg")];

/// An error answer of the server. `kind` is [`Error::kind`] for the pipeline's errors, or
/// one of the server's own: `body` (malformed request), `too_large`, `queue_full`,
/// `deadline`, `panic`, `shutting_down`, `not_found`, `method`.
#[derive(Clone, Debug, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    pub kind: &'static str,
    pub message: String,
    /// Seconds for the `Retry-After` header (503 only).
    pub retry_after_s: Option<u64>,
}

/// The error kind of an answer, attached to the response for the metrics layer.
#[derive(Clone, Copy, Debug)]
pub struct ErrorKind(pub &'static str);

impl ApiError {
    pub fn new(status: StatusCode, kind: &'static str, message: impl Into<String>) -> Self {
        ApiError { status, kind, message: one_line(&message.into()), retry_after_s: None }
    }

    /// A library error (on an upload, named as its client named it; or a bad query value):
    /// the message the CLI prints for a file of that name, with the status its kind calls
    /// for: 400 for bad content or parameters, 413 for a frame over the limits, 503 for a
    /// GPU device fault (the server's, not the client's: retry later or elsewhere), 500 for
    /// an operating-system failure on the server's side.
    pub fn from_error(e: &Error) -> Self {
        ApiError::new(status_of(e), e.kind(), e.message_naming(SETTING_NAMES))
    }

    /// A malformed request: no frame, an unknown multipart field, an unreadable body.
    pub fn body(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::BAD_REQUEST, "body", message)
    }

    /// A bad query parameter.
    pub fn parameter(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::BAD_REQUEST, "parameter", message)
    }

    /// A body over `--max-body-mb`.
    pub fn too_large(limit_bytes: usize) -> Self {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            format!("request body over {limit_bytes} bytes (--max-body-mb)"),
        )
    }

    /// Every queue slot taken: try again in a second.
    pub fn queue_full(capacity: usize) -> Self {
        ApiError {
            retry_after_s: Some(1),
            ..ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "queue_full",
                format!("all {capacity} queue slots are taken (--queue); retry later"),
            )
        }
    }

    /// The server stops and takes no new job.
    pub fn shutting_down() -> Self {
        ApiError {
            retry_after_s: Some(5),
            ..ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "shutting_down", "server is stopping")
        }
    }

    /// No answer within the deadline (the job may still finish, unseen).
    pub fn deadline(ms: u64) -> Self {
        ApiError::new(
            StatusCode::GATEWAY_TIMEOUT,
            "deadline",
            format!("no answer within {ms} ms (--deadline-ms)"),
        )
    }

    /// A job that panicked: a bug, reported without taking the server down.
    pub fn panic(payload: &(dyn std::any::Any + Send)) -> Self {
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "panic",
            format!("internal error: the job panicked ({what})"),
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = Json(json!({ "error": self.message, "kind": self.kind }));
        let mut response = (self.status, body).into_response();
        if let Some(s) = self.retry_after_s {
            response.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        response.extensions_mut().insert(ErrorKind(self.kind));
        response
    }
}

/// The status an error's kind calls for (see [`ApiError::from_error`]).
fn status_of(e: &Error) -> StatusCode {
    match e {
        Error::Decoding { .. }
        | Error::Unsupported { .. }
        | Error::Input { .. }
        | Error::Parameter { .. } => StatusCode::BAD_REQUEST,
        Error::Limits { .. } => StatusCode::PAYLOAD_TOO_LARGE,
        Error::Device { .. } => StatusCode::SERVICE_UNAVAILABLE,
        Error::Io { .. } => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

/// Folds line breaks so that every message stays one line, as the CLI's do.
fn one_line(text: &str) -> String {
    text.split(['\n', '\r']).map(str::trim).filter(|p| !p.is_empty()).collect::<Vec<_>>().join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn pipeline_errors_name_the_upload_as_the_client_did() {
        let e = Error::decoding(Path::new("junk.png"), "not a PNG file (bad signature)");
        let a = ApiError::from_error(&e);
        assert_eq!(a.message, "cannot decode junk.png: not a PNG file (bad signature)");
        assert_eq!((a.status, a.kind), (StatusCode::BAD_REQUEST, "decoding"));
        let e = Error::limits("depth is 9x9 pixels");
        let a = ApiError::from_error(&e);
        assert_eq!(
            (a.status, a.message.as_str()),
            (StatusCode::PAYLOAD_TOO_LARGE, "limit exceeded: depth is 9x9 pixels")
        );
    }

    #[test]
    fn a_device_fault_is_the_servers_503() {
        let e = Error::device("GPU device x lost");
        let a = ApiError::from_error(&e);
        assert_eq!((a.status, a.kind), (StatusCode::SERVICE_UNAVAILABLE, "device"));
        assert_eq!(a.message, "GPU device error: GPU device x lost");
    }

    #[test]
    fn busy_answers_say_when_to_retry() {
        let r = ApiError::queue_full(8).into_response();
        assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(r.headers()[header::RETRY_AFTER], "1");
        assert_eq!(ApiError::body("a\nb").message, "a; b");
    }

    #[test]
    fn panic_payloads_become_messages() {
        let a = ApiError::panic(&"boom");
        assert!(a.message.contains("boom") && a.status == StatusCode::INTERNAL_SERVER_ERROR);
        let a = ApiError::panic(&String::from("owned"));
        assert!(a.message.contains("owned"));
        let a = ApiError::panic(&42u32);
        assert!(a.message.contains("unknown panic"));
    }
}
