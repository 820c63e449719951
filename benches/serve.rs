//! `clothsort serve` warm against a cold `clothsort classify` process per frame.
//!
//! For a 640x480 frame (the bundled CTU polo) and a 1632x2464 one (the polo scaled up to the
//! stereo head's size), on the CPU backend (and on the GPU with `SERVE_BENCH_GPU=1`): the
//! p50 / p99 latency of sequential requests, the throughput of as many concurrent clients
//! as workers, and the wall time of a fresh `classify` process per frame. Loopback only, a
//! fixed number of requests (`SERVE_BENCH_REQUESTS`, default 40; `SERVE_BENCH_COLD`, 5).
//! The model is `SERVE_BENCH_MODEL`, or a small one trained here (3 classes x 2 items x 2
//! configurations, 64 atoms).
//!
//!     cargo bench --bench serve            # or: bash scripts/serve_load.sh

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/serving/http.rs"]
mod http;

use clothsort::synth::{Sensor, SynthParams};
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");

fn env_count(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn train_model(dir: &Path) -> PathBuf {
    let p = SynthParams {
        categories: vec!["shirt".into(), "jeans".into(), "towel".into()],
        items_per_class: 2,
        configs_per_item: 2,
        sensors: vec![Sensor::Xtion],
        seed: 3,
        ..SynthParams::default()
    };
    let (_, frames) = common::synth_frames(dir, &p);
    common::save_model(&frames, "B,L,S,T", 64, &dir.join("bench.model"))
}

/// The polo, scaled (nearest neighbour) to `w x h`.
fn polo_at(w: u32, h: u32) -> Vec<u8> {
    let img = image::open(common::real_frame("cloD01158")).unwrap().into_luma16();
    if (w, h) == img.dimensions() {
        return std::fs::read(common::real_frame("cloD01158")).unwrap();
    }
    let (sw, sh) = img.dimensions();
    let data = (0..w * h).map(|i| img.get_pixel((i % w) * sw / w, (i / w) * sh / h).0[0]).collect();
    common::png_l16(w, h, data)
}

struct Server {
    child: Child,
    addr: SocketAddr,
}

impl Server {
    fn start(model: &Path, backend: &str) -> Server {
        let mut child = Command::new(BIN)
            .args(["serve", "--model", model.to_str().unwrap(), "--listen", "127.0.0.1:0"])
            .args(["--backend", backend, "--deadline-ms", "600000"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let addr = loop {
            let line = lines.next().expect("the server starts").unwrap();
            if let Some(a) = line.strip_prefix("clothsort serve: listening on http://") {
                break a.parse().unwrap();
            }
        };
        std::thread::spawn(move || lines.map_while(Result::ok).for_each(drop));
        Server { child, addr }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn percentile(sorted_ms: &[f64], p: f64) -> f64 {
    let i = ((sorted_ms.len() as f64 - 1.0) * p).round() as usize;
    sorted_ms[i.min(sorted_ms.len() - 1)]
}

fn post_ok(addr: SocketAddr, frame: &[u8]) -> f64 {
    let t = Instant::now();
    let r = http::post(addr, "/v1/classify", frame);
    assert_eq!(r.status, 200, "{}", r.text());
    t.elapsed().as_secs_f64() * 1e3
}

fn bench(model: &Path, backend: &str, name: &str, frame: &[u8], requests: usize, cold: usize) {
    let server = Server::start(model, backend);
    let health = http::get(server.addr, "/v1/health").json();
    let workers = health["workers"].as_u64().unwrap() as usize;
    post_ok(server.addr, frame); // first frame builds what is built lazily
    let mut warm: Vec<f64> = (0..requests).map(|_| post_ok(server.addr, frame)).collect();
    warm.sort_by(f64::total_cmp);
    let t = Instant::now();
    let per_client = requests.div_ceil(workers);
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                for _ in 0..per_client {
                    post_ok(server.addr, frame);
                }
            });
        }
    });
    let throughput = (per_client * workers) as f64 / t.elapsed().as_secs_f64();
    drop(server);

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("frame.png");
    std::fs::write(&file, frame).unwrap();
    // A fresh process per frame, on this backend and on the default (`auto`) one.
    let cold_p50 = |backend: Option<&str>| {
        let mut ms: Vec<f64> = (0..cold)
            .map(|_| {
                let t = Instant::now();
                let mut c = Command::new(BIN);
                c.args(["classify", "--model", model.to_str().unwrap()]).arg(&file);
                if let Some(b) = backend {
                    c.args(["--backend", b]);
                }
                let out = c.output().unwrap();
                assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        percentile(&ms, 0.5)
    };
    let (p50, cold50, auto50) = (percentile(&warm, 0.5), cold_p50(Some(backend)), cold_p50(None));
    println!(
        "{backend:<4} {name:<10} warm p50 {p50:8.1} ms  p99 {:8.1} ms  {throughput:6.2} frames/s \
         ({workers} workers)  | cold classify p50: {backend} {cold50:8.1} ms ({:5.2}x), auto \
         {auto50:8.1} ms ({:5.2}x)",
        percentile(&warm, 0.99),
        cold50 / p50,
        auto50 / p50
    );
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run briefly then.
    let quick = !std::env::args().any(|a| a == "--bench");
    let (requests, cold) = if quick {
        (3, 1)
    } else {
        (env_count("SERVE_BENCH_REQUESTS", 40), env_count("SERVE_BENCH_COLD", 5))
    };
    let dir = tempfile::tempdir().unwrap();
    let model = match std::env::var_os("SERVE_BENCH_MODEL") {
        Some(m) => PathBuf::from(m),
        None => train_model(dir.path()),
    };
    let mut backends = vec!["cpu"];
    if std::env::var_os("SERVE_BENCH_GPU").is_some() {
        backends.push("gpu");
    }
    let sizes: &[(u32, u32)] = if quick { &[(640, 480)] } else { &[(640, 480), (1632, 2464)] };
    for backend in backends {
        for &(w, h) in sizes {
            let frame = polo_at(w, h);
            bench(&model, backend, &format!("{w}x{h}"), &frame, requests, cold);
        }
    }
}
