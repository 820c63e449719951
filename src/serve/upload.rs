//! A request's frame: a raw body (the depth file itself), or `multipart/form-data` with the
//! fields `depth` and, optionally, `mask`.
//!
//! The format is never taken from a content type: the reader sniffs the magic bytes (PNG,
//! TIFF, NPY, PFM) as `classify` does for a file without a known extension. A multipart
//! part's file name, when it is a plain one, names the frame in the answer and in error
//! messages, and its extension is checked against the content exactly as `classify` checks
//! a file's; a raw body is called `depth`.

use super::answer::ApiError;
use crate::io::Source;
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request};
use axum::http::{header, StatusCode};
use std::path::Path;

/// One uploaded file.
#[derive(Debug, Clone)]
pub struct UploadPart {
    /// A plain file name (no folder), see [`safe_name`].
    pub name: String,
    pub bytes: Bytes,
}

/// The files of one classify request.
#[derive(Debug, Clone)]
pub struct Upload {
    pub depth: UploadPart,
    pub mask: Option<UploadPart>,
}

impl UploadPart {
    /// The bytes as a reader's source, under the client's name.
    pub fn source(&self) -> Source<'_> {
        Source::Bytes { name: Path::new(&self.name), bytes: &self.bytes }
    }
}

impl Upload {
    /// The depth and mask bytes as the readers' sources, under the client's names.
    pub fn sources(&self) -> (Source<'_>, Option<Source<'_>>) {
        (self.depth.source(), self.mask.as_ref().map(UploadPart::source))
    }
}

/// The client's file name when it is a plain one (at most 128 of `A-Z a-z 0-9 . _ - +`, not
/// starting with a dot; any folder part dropped), else `fallback`.
///
/// ```
/// use clothsort::serve::safe_name;
/// assert_eq!(safe_name(Some("C:\\scans\\frame_01.png"), "depth"), "frame_01.png");
/// assert_eq!(safe_name(Some("../../etc/passwd"), "depth"), "passwd");
/// assert_eq!(safe_name(Some(".."), "depth"), "depth");
/// assert_eq!(safe_name(Some("a b.png"), "depth"), "depth");
/// assert_eq!(safe_name(None, "mask"), "mask");
/// ```
pub fn safe_name(client: Option<&str>, fallback: &str) -> String {
    let plain = |n: &str| {
        (1..=128).contains(&n.len())
            && !n.starts_with('.')
            && n.chars().all(|c| c.is_ascii_alphanumeric() || "._-+".contains(c))
    };
    match client.and_then(|n| n.rsplit(['/', '\\']).next()) {
        Some(n) if plain(n) => n.to_string(),
        _ => fallback.to_string(),
    }
}

/// Reads the frame of `req`; bodies over `limit` bytes are a 413 (by `Content-Length`
/// before anything is read, else once the limit is crossed).
pub async fn read_upload(req: Request, limit: usize) -> Result<Upload, ApiError> {
    let declared = req.headers().get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok());
    if declared.and_then(|v| v.parse::<u64>().ok()).is_some_and(|n| n > limit as u64) {
        return Err(ApiError::too_large(limit));
    }
    let multipart =
        req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).is_some_and(|t| {
            t.trim_start().to_ascii_lowercase().starts_with("multipart/form-data")
        });
    if !multipart {
        let bytes = Bytes::from_request(req, &()).await.map_err(|r| match r.status() {
            StatusCode::PAYLOAD_TOO_LARGE => ApiError::too_large(limit),
            _ => ApiError::body(format!("cannot read the body: {}", r.body_text())),
        })?;
        return Ok(Upload { depth: UploadPart { name: "depth".into(), bytes }, mask: None });
    }
    let mut form =
        Multipart::from_request(req, &()).await.map_err(|r| ApiError::body(r.body_text()))?;
    let (mut depth, mut mask) = (None, None);
    loop {
        let field = form.next_field().await.map_err(|e| multipart_error(&e, limit))?;
        let Some(field) = field else { break };
        let field_name = field.name().unwrap_or("").to_string();
        let file_name = field.file_name().map(str::to_string);
        let slot = match field_name.as_str() {
            "depth" => &mut depth,
            "mask" => &mut mask,
            other => {
                return Err(ApiError::body(format!(
                    "unknown form field {other:?}; expected \"depth\" and optionally \"mask\""
                )))
            }
        };
        if slot.is_some() {
            return Err(ApiError::body(format!("form field {field_name:?} given twice")));
        }
        let bytes = field.bytes().await.map_err(|e| multipart_error(&e, limit))?;
        *slot = Some(UploadPart { name: safe_name(file_name.as_deref(), &field_name), bytes });
    }
    let Some(depth) = depth else {
        return Err(ApiError::body("the form has no \"depth\" field"));
    };
    if let Some(m) = mask.as_mut() {
        if m.name == depth.name {
            m.name = format!("mask-{}", m.name);
        }
    }
    Ok(Upload { depth, mask })
}

fn multipart_error(e: &axum::extract::multipart::MultipartError, limit: usize) -> ApiError {
    match e.status() {
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::too_large(limit),
        _ => ApiError::body(format!("malformed multipart body: {}", e.body_text())),
    }
}
