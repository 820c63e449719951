//! A minimal HTTP/1.1 client over `std::net` for the server tests and the serve bench: one
//! request per connection (`Connection: close`), bodies by `Content-Length` or to the end.
#![allow(dead_code)] // each crate uses its own subset

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

/// A parsed answer.
#[derive(Debug)]
pub struct Response {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Response {
    /// The first header called `name` (case-insensitive).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(k, _)| k.eq_ignore_ascii_case(name)).map(|(_, v)| v.as_str())
    }

    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!("status {}: body is not JSON ({e}): {}", self.status, self.text())
        })
    }
}

/// Sends one request and reads the whole answer. With `expect_continue`, the body is sent
/// only after the server's `100 Continue` (a server refusing it early answers at once).
pub fn request(
    addr: SocketAddr,
    method: &str,
    target: &str,
    content_type: Option<&str>,
    body: &[u8],
    expect_continue: bool,
) -> std::io::Result<Response> {
    let mut stream = TcpStream::connect(addr)?;
    stream.set_read_timeout(Some(Duration::from_secs(300)))?;
    let mut head = format!(
        "{method} {target} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    if let Some(t) = content_type {
        head.push_str(&format!("Content-Type: {t}\r\n"));
    }
    if expect_continue {
        head.push_str("Expect: 100-continue\r\n");
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes())?;
    let mut pending = Vec::new();
    if expect_continue {
        let (status, rest) = read_head(&mut stream)?;
        if status.0 != 100 {
            return finish(&mut stream, status, rest);
        }
        pending = rest;
    }
    // A server may answer before reading everything (413): then the write fails, and the
    // answer is still there to read.
    let _ = stream.write_all(body);
    let (status, rest) = if pending.is_empty() {
        read_head(&mut stream)?
    } else {
        parse_head(&mut stream, pending)?
    };
    finish(&mut stream, status, rest)
}

type Head = (u16, Vec<(String, String)>);

fn read_head(stream: &mut TcpStream) -> std::io::Result<(Head, Vec<u8>)> {
    parse_head(stream, Vec::new())
}

/// Reads until the end of a header block; returns it and the bytes after it.
fn parse_head(stream: &mut TcpStream, mut buf: Vec<u8>) -> std::io::Result<(Head, Vec<u8>)> {
    let bad = |what: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, what.to_string());
    loop {
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let text = String::from_utf8_lossy(&buf[..end]).into_owned();
            let rest = buf[end + 4..].to_vec();
            let mut lines = text.split("\r\n");
            let status_line = lines.next().ok_or_else(|| bad("no status line"))?;
            let status = status_line
                .split(' ')
                .nth(1)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| bad(status_line))?;
            let headers = lines
                .filter_map(|l| l.split_once(':'))
                .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
                .collect();
            return Ok(((status, headers), rest));
        }
        let mut chunk = [0u8; 8192];
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Err(bad("connection closed before the end of the header"));
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

fn finish(
    stream: &mut TcpStream,
    (status, headers): Head,
    mut body: Vec<u8>,
) -> std::io::Result<Response> {
    let length = headers
        .iter()
        .find(|(k, _)| k.eq_ignore_ascii_case("content-length"))
        .and_then(|(_, v)| v.parse::<usize>().ok());
    match length {
        Some(n) => {
            while body.len() < n {
                let mut chunk = [0u8; 65536];
                let got = stream.read(&mut chunk)?;
                if got == 0 {
                    break;
                }
                body.extend_from_slice(&chunk[..got]);
            }
            body.truncate(n);
        }
        None => {
            stream.read_to_end(&mut body)?;
        }
    }
    Ok(Response { status, headers, body })
}

/// `GET target`.
pub fn get(addr: SocketAddr, target: &str) -> Response {
    request(addr, "GET", target, None, b"", false).expect("GET answered")
}

/// `POST target` with a raw body.
pub fn post(addr: SocketAddr, target: &str, body: &[u8]) -> Response {
    request(addr, "POST", target, Some("application/octet-stream"), body, false)
        .expect("POST answered")
}

/// `POST target` with a `multipart/form-data` body of `(field, file name, bytes)` parts.
pub fn post_form(addr: SocketAddr, target: &str, parts: &[(&str, &str, &[u8])]) -> Response {
    let boundary = "clothsort-test-boundary-7f3a9c";
    let mut body = Vec::new();
    for (field, file, bytes) in parts {
        body.extend_from_slice(
            format!(
                "--{boundary}\r\nContent-Disposition: form-data; name=\"{field}\"; filename=\"{file}\"\r\n\
                 Content-Type: application/octet-stream\r\n\r\n"
            )
            .as_bytes(),
        );
        body.extend_from_slice(bytes);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    let content_type = format!("multipart/form-data; boundary={boundary}");
    request(addr, "POST", target, Some(&content_type), &body, false).expect("POST answered")
}
