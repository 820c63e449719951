//! `clothsort serve`: the HTTP server against the CLI, its limits, faults and shutdown.

#[path = "../common/mod.rs"]
mod common;
mod http;
mod serve;
