//! `clothsort serve` as a client sees it: the binary on a loopback port the system picks,
//! answering over HTTP what `classify` prints, refusing what it refuses, shedding load with
//! 503 and stopping cleanly.

use crate::common;
use crate::http;

use clothsort::synth::{Sensor, SynthParams};
use common::*;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Barrier, Mutex, OnceLock};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_clothsort");
const REAL: [&str; 3] = ["cloD01158", "cloD00023", "cloD02321"];

/// A small model trained once per run for every test of this file (3 categories x 2 items
/// x 1 configuration at 240x180, 8 codebook atoms), kept in the target's test folder.
fn model() -> &'static Path {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let p = SynthParams {
            categories: vec!["shirt".into(), "jeans".into(), "towel".into()],
            items_per_class: 2,
            configs_per_item: 1,
            width: 240,
            height: 180,
            sensors: vec![Sensor::Xtion],
            seed: 5,
            ..SynthParams::default()
        };
        let (_, frames) = synth_frames(dir.path(), &p);
        let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("serve-tiny.model");
        save_model(&frames, "B,L,S,T", 8, &path)
    })
}

/// A running `clothsort serve`; killed when dropped.
struct Server {
    child: Child,
    addr: SocketAddr,
    log: Arc<Mutex<String>>,
}

impl Server {
    /// Starts the binary on `127.0.0.1:0` with the tiny model, on the CPU unless `extra`
    /// says otherwise, and waits for the address it prints.
    fn start(extra: &[&str]) -> Server {
        Server::start_with_env(extra, &[])
    }

    /// [`Server::start`] with `env` set for the server.
    fn start_with_env(extra: &[&str], env: &[(&str, &str)]) -> Server {
        let mut args =
            vec!["serve", "--model", model().to_str().unwrap(), "--listen", "127.0.0.1:0"];
        if !extra.contains(&"--backend") {
            args.extend(["--backend", "cpu"]);
        }
        args.extend(extra);
        let mut child = Command::new(BIN)
            .args(&args)
            .env("RUST_BACKTRACE", "1")
            .envs(env.iter().copied())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the binary starts");
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let log = Arc::new(Mutex::new(String::new()));
        let addr = loop {
            let line = lines.next().expect("the server says where it listens").unwrap();
            log.lock().unwrap().push_str(&format!("{line}\n"));
            if let Some(a) = line.strip_prefix("clothsort serve: listening on http://") {
                break a.parse().unwrap();
            }
        };
        // Keep reading stderr, so the server never blocks on a full pipe.
        let sink = log.clone();
        std::thread::spawn(move || {
            for line in lines.map_while(Result::ok) {
                sink.lock().unwrap().push_str(&format!("{line}\n"));
            }
        });
        Server { child, addr, log }
    }

    fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    /// Waits until the health answer satisfies `ready`.
    fn wait_health(&self, ready: impl Fn(&Value) -> bool) {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(120) {
            if ready(&http::get(self.addr, "/v1/health").json()) {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        panic!("health never became ready");
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `clothsort classify --model M FILE [args]` run in `dir`: its JSON line, or the error line
/// without the `clothsort: error: ` prefix.
fn cli_classify(dir: &Path, file: &str, args: &[&str]) -> Result<Value, String> {
    let out = Command::new(BIN)
        .current_dir(dir)
        .args(["classify", "--model", model().to_str().unwrap(), file])
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    if out.status.success() {
        Ok(serde_json::from_slice(&out.stdout).unwrap())
    } else {
        let line = stderr.lines().find_map(|l| l.strip_prefix("clothsort: error: "));
        Err(line.unwrap_or_else(|| panic!("no error line: {stderr}")).to_string())
    }
}

/// The fields that must match `classify` exactly (timings differ by nature; `depth` names
/// the upload).
fn same_answer(server: &Value, cli: &Value) {
    for key in ["category", "scores", "backend", "adapter"] {
        assert_eq!(server[key], cli[key], "{key}: server {server} cli {cli}");
    }
    let keys = |v: &Value| v["timings_ms"].as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(keys(server), keys(cli));
    let cli_keys: Vec<&String> = cli.as_object().unwrap().keys().collect();
    let server_keys: Vec<&String> = server.as_object().unwrap().keys().collect();
    assert_eq!(server_keys[..cli_keys.len()], cli_keys[..], "classify's keys first, in order");
    assert_eq!(server_keys[cli_keys.len()..], ["queue_ms", "compute_ms"]);
    assert!(server["queue_ms"].as_f64().unwrap() >= 0.0);
    assert!(server["compute_ms"].as_f64().unwrap() > 0.0);
}

#[test]
fn uploads_are_decoded_in_memory_without_a_temporary_folder() {
    // TMPDIR names a folder that does not exist: any temporary file the server tried to write
    // for an upload would fail the request with a 500.
    let server = Server::start_with_env(&[], &[("TMPDIR", "/nonexistent/clothsort-tmp")]);
    let file = format!("{}.png", REAL[0]);
    let bytes = std::fs::read(data_dir().join(&file)).unwrap();
    let form = http::post_form(server.addr, "/v1/classify", &[("depth", &file, &bytes)]);
    assert_eq!(form.status, 200, "{}", form.text());
    let cli = cli_classify(&data_dir(), &file, &["--backend", "cpu"]).unwrap();
    same_answer(&form.json(), &cli);
    // A bad upload names the client's file, not a server path.
    let junk = http::post_form(server.addr, "/v1/classify", &[("depth", "junk.png", &b"nope"[..])]);
    assert_eq!(junk.status, 400);
    assert_eq!(junk.json()["error"], "cannot decode junk.png: not a PNG file (bad signature)");
}

#[test]
fn classify_answers_what_the_cli_prints() {
    let server = Server::start(&["--workers", "2"]);
    let data = data_dir();
    for name in REAL {
        let file = format!("{name}.png");
        let bytes = std::fs::read(data.join(&file)).unwrap();
        let cli = cli_classify(&data, &file, &["--backend", "cpu"]).unwrap();
        let raw = http::post(server.addr, "/v1/classify", &bytes);
        assert_eq!(raw.status, 200, "{}", raw.text());
        assert!(raw.header("content-type").unwrap().starts_with("application/json"));
        let raw = raw.json();
        same_answer(&raw, &cli);
        assert_eq!(raw["depth"], "depth", "a raw body is called depth");
        let form = http::post_form(server.addr, "/v1/classify", &[("depth", &file, &bytes)]).json();
        same_answer(&form, &cli);
        assert_eq!(form["depth"], file.as_str(), "a multipart part keeps its file name");
    }
    // A depth scale and a mask, as `classify --depth-scale --mask` takes them.
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (160u32, 120u32);
    let on = |i: u32| (40..120).contains(&(i % w)) && (30..90).contains(&(i / w));
    let depth = png_l16(w, h, (0..w * h).map(|i| if on(i) { 9700 } else { 10000 }).collect());
    let mask = png_l8(w, h, (0..w * h).map(|i| if on(i) { 2 } else { 1 }).collect());
    write_file(dir.path(), "box.png", &depth);
    write_file(dir.path(), "box_mask.png", &mask);
    let args = ["--mask", "box_mask.png", "--depth-scale", "0.1", "--backend", "cpu"];
    let parts: [(&str, &str, &[u8]); 2] =
        [("depth", "box.png", &depth), ("mask", "box_mask.png", &mask)];
    let served = http::post_form(server.addr, "/v1/classify?depth_scale=0.1", &parts);
    match cli_classify(dir.path(), "box.png", &args) {
        Ok(cli) => same_answer(&served.json(), &cli),
        Err(line) => assert_eq!(served.json()["error"], line.as_str()),
    }
}

/// The polo at half resolution (320x240, every other pixel): a real frame under 100 000
/// pixels.
fn half_polo() -> Vec<u8> {
    let img = image::open(real_frame("cloD01158")).unwrap().into_luma16();
    let (w, h) = (img.width() / 2, img.height() / 2);
    let data = (0..w * h).map(|i| img.get_pixel(2 * (i % w), 2 * (i / w)).0[0]).collect();
    png_l16(w, h, data)
}

#[test]
fn corrupt_inputs_answer_400_with_the_cli_message_and_the_server_goes_on() {
    let server = Server::start(&["--workers", "1"]);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The corrupt files of tests/cli.rs's bad_inputs_fail_cleanly.
    let junk: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
    let real = std::fs::read(real_frame("cloD01158")).unwrap();
    let mut files: Vec<(String, Vec<u8>)> = vec![
        ("empty.png".into(), vec![]),
        ("truncated.png".into(), real[..real.len() / 3].to_vec()),
        ("eight_bit.png".into(), png_l8(64, 64, vec![100; 64 * 64])),
        ("zeros.png".into(), png_l16(64, 64, vec![0; 64 * 64])),
        ("tiny.png".into(), png_l16(8, 8, vec![1000; 64])),
    ];
    for ext in ["png", "npy", "tiff", "pfm"] {
        files.push((format!("junk.{ext}"), junk.clone()));
    }
    for (name, bytes) in &files {
        write_file(d, name, bytes);
        let cli = cli_classify(d, name, &["--backend", "cpu"]).unwrap_err();
        let r = http::post_form(server.addr, "/v1/classify", &[("depth", name, bytes)]);
        assert_eq!(r.status, 400, "{name}: {}", r.text());
        let v = r.json();
        assert_eq!(v["error"], cli.as_str(), "{name}: the CLI's message");
        assert!(!cli.contains('\n') && cli.contains(name.as_str()), "{cli}");
        assert!(["decoding", "unsupported", "input"].contains(&v["kind"].as_str().unwrap()), "{v}");
    }
    // A raw body is sniffed: junk of no known format, and no file name to go by.
    let v = http::post(server.addr, "/v1/classify", &junk).json();
    assert_eq!(v["kind"], "unsupported");
    assert!(
        v["error"].as_str().unwrap().starts_with("unsupported file depth: unknown depth format"),
        "{v}"
    );
    // The CLI's parameter errors, by query.
    let polo = &real;
    let cli =
        cli_classify(&data_dir(), "cloD01158.png", &["--depth-scale", "0", "--backend", "cpu"])
            .unwrap_err();
    let v = http::post(server.addr, "/v1/classify?depth_scale=0", polo);
    // The same message, naming the query parameter where the CLI names its flag.
    let served = cli.replace("--depth-scale", "depth_scale");
    assert!(served.starts_with("invalid parameter: depth_scale must be"), "{served}");
    assert_eq!((v.status, v.json()["error"].as_str().unwrap()), (400, served.as_str()));
    assert_eq!(v.json()["kind"], "parameter");
    for bad in ["depth_scale=abc", "colour=red", "deadline_ms=0"] {
        let r = http::post(server.addr, &format!("/v1/classify?{bad}"), polo);
        assert_eq!((r.status, r.json()["kind"].as_str().unwrap()), (400, "parameter"), "{bad}");
    }
    // A mask of the wrong size; a form without depth; an unknown field.
    let small = png_l8(10, 10, vec![2; 100]);
    let r = http::post_form(
        server.addr,
        "/v1/classify",
        &[("depth", "p.png", polo), ("mask", "m.png", &small)],
    );
    assert_eq!((r.status, r.json()["kind"].as_str().unwrap()), (400, "input"));
    assert!(r.json()["error"]
        .as_str()
        .unwrap()
        .contains("mask m.png is 10x10 but depth is 640x480"));
    let r = http::post_form(server.addr, "/v1/classify", &[("mask", "m.png", &small)]);
    assert_eq!((r.status, r.json()["kind"].as_str().unwrap()), (400, "body"));
    let r = http::post_form(
        server.addr,
        "/v1/classify",
        &[("depth", "p.png", polo), ("colour", "c", b"x")],
    );
    assert_eq!((r.status, r.json()["kind"].as_str().unwrap()), (400, "body"));
    let r = http::request(
        server.addr,
        "POST",
        "/v1/classify",
        Some("multipart/form-data; boundary=x"),
        b"garbage",
        false,
    )
    .unwrap();
    assert_eq!(r.status, 400, "{}", r.text());
    // Wrong routes and methods answer JSON too.
    assert_eq!(http::get(server.addr, "/v2/nothing").json()["kind"], "not_found");
    assert_eq!(http::get(server.addr, "/v1/classify").status, 405);

    // Still serving, the worker included.
    let ok = http::post(server.addr, "/v1/classify", polo);
    assert_eq!(ok.status, 200, "{}", ok.text());
    let log = server.log();
    assert!(!log.contains("panicked"), "{log}");
    let metrics = http::get(server.addr, "/metrics").text();
    assert!(metrics.contains("clothsort_errors_total{kind=\"decoding\"}"), "{metrics}");
    assert!(metrics.contains("clothsort_jobs_panicked_total 0"), "{metrics}");
}

#[test]
fn a_burst_beyond_the_queue_sheds_load_and_answers_every_request_once() {
    let server = Server::start(&["--workers", "1", "--queue", "2"]);
    let polo = Arc::new(std::fs::read(real_frame("cloD01158")).unwrap());
    const BURST: usize = 12;
    let barrier = Arc::new(Barrier::new(BURST));
    let addr = server.addr;
    let threads: Vec<_> = (0..BURST)
        .map(|i| {
            let (polo, barrier) = (polo.clone(), barrier.clone());
            std::thread::spawn(move || {
                let tag = format!("req-{i:02}.png");
                barrier.wait();
                (tag.clone(), http::post_form(addr, "/v1/classify", &[("depth", &tag, &polo)]))
            })
        })
        .collect();
    let (mut answered, mut shed) = (Vec::new(), Vec::new());
    for t in threads {
        let (tag, r) = t.join().unwrap();
        match r.status {
            200 => {
                assert_eq!(r.json()["depth"], tag.as_str(), "the answer to this very request");
                answered.push(tag);
            }
            503 => {
                assert_eq!(r.header("retry-after"), Some("1"));
                assert_eq!(r.json()["kind"], "queue_full");
                shed.push(tag);
            }
            other => panic!("{tag}: status {other}: {}", r.text()),
        }
    }
    assert!(!shed.is_empty(), "one worker and 2 slots cannot take {BURST} at once");
    // The first two always find a free slot, whether or not the worker took one yet.
    assert!(answered.len() >= 2, "the 2 queue slots were used: {answered:?}");
    let mut all: Vec<String> = answered.iter().chain(&shed).cloned().collect();
    all.sort();
    all.dedup();
    assert_eq!(all.len(), BURST, "every tag exactly once");
    let metrics = http::get(server.addr, "/metrics").text();
    let line = |series: &str| {
        metrics
            .lines()
            .find(|l| l.starts_with(series))
            .unwrap_or_else(|| panic!("{series}"))
            .to_string()
    };
    assert_eq!(
        line("clothsort_requests_total{endpoint=\"classify\"}"),
        format!("clothsort_requests_total{{endpoint=\"classify\"}} {BURST}")
    );
    assert_eq!(
        line("clothsort_errors_total{kind=\"queue_full\"}"),
        format!("clothsort_errors_total{{kind=\"queue_full\"}} {}", shed.len())
    );
    assert_eq!(
        line("clothsort_jobs_completed_total"),
        format!("clothsort_jobs_completed_total {}", answered.len())
    );
    assert_eq!(line("clothsort_queue_depth"), "clothsort_queue_depth 0");
}

#[test]
fn oversize_bodies_413_late_answers_504_health_and_metrics() {
    let server = Server::start(&["--workers", "1", "--max-body-mb", "1", "--max-pixels", "100000"]);
    let big = vec![7u8; 3 << 20];
    for expect in [true, false] {
        let r = http::request(server.addr, "POST", "/v1/classify", None, &big, expect).unwrap();
        assert_eq!(r.status, 413, "{}", r.text());
        assert_eq!(r.json()["kind"], "too_large");
    }
    // A frame over --max-pixels: the CLI's limit error, as a 413.
    let polo = std::fs::read(real_frame("cloD01158")).unwrap();
    let r = http::post(server.addr, "/v1/classify", &polo);
    assert_eq!((r.status, r.json()["kind"].as_str().unwrap()), (413, "limits"));
    assert!(
        r.json()["error"].as_str().unwrap().contains("more than --max-pixels 100000"),
        "{}",
        r.text()
    );

    // A deadline too short for any frame: 504 at once, and the worker is free afterwards.
    let frame = half_polo();
    let t = Instant::now();
    let r = http::post(server.addr, "/v1/classify?deadline_ms=1", &frame);
    assert_eq!((r.status, r.json()["kind"].as_str().unwrap()), (504, "deadline"), "{}", r.text());
    assert!(t.elapsed() < Duration::from_secs(30));
    let r = http::post(server.addr, "/v1/classify", &frame);
    assert_eq!(r.status, 200, "{}", r.text());

    let h = http::get(server.addr, "/v1/health").json();
    assert_eq!(h["status"], "ok");
    assert_eq!(h["model"]["labels"], serde_json::json!(["jeans", "shirt", "towel"]));
    assert_eq!(h["model"]["version"], clothsort::model::MODEL_VERSION);
    assert_eq!(h["model"]["classifier"], "svm-rbf");
    assert_eq!((h["backend"].as_str(), h["adapter"].is_null()), (Some("cpu"), true));
    assert_eq!((h["workers"].as_u64(), h["queue_capacity"].as_u64()), (Some(1), Some(8)));
    assert!(h["uptime_s"].as_f64().unwrap() > 0.0);
    // The bundled polo ran before the server listened; it is no request.
    assert_eq!(h["warm_up"]["frame"], "cloD01158", "{h}");
    assert!(h["warm_up"]["ms"].as_f64().unwrap() > 0.0, "{h}");
    assert!(h["warm_up"]["gpu_check"].is_null(), "no GPU to check: {h}");
    assert!(server.log().contains(", warmed up in "), "{}", server.log());
    let m = http::get(server.addr, "/metrics");
    assert!(m.header("content-type").unwrap().starts_with("text/plain; version=0.0.4"));
    let text = m.text();
    for expected in [
        "clothsort_errors_total{kind=\"too_large\"} 2",
        "clothsort_errors_total{kind=\"limits\"} 1",
        "clothsort_errors_total{kind=\"deadline\"} 1",
        "clothsort_requests_total{endpoint=\"classify\"} 5",
        "clothsort_requests_total{endpoint=\"health\"} 1",
        "clothsort_request_duration_seconds_count{endpoint=\"classify\"} 5",
        "clothsort_request_duration_seconds_bucket{endpoint=\"classify\",le=\"+Inf\"} 5",
        "# TYPE clothsort_request_duration_seconds histogram",
        "clothsort_queue_capacity 8",
        "clothsort_workers 1",
    ] {
        assert!(text.lines().any(|l| l == expected), "{expected} missing:\n{text}");
    }
}

#[test]
fn sigterm_answers_the_request_in_flight_then_exits() {
    let mut server = Server::start(&["--workers", "1", "--no-warm-up"]);
    assert!(http::get(server.addr, "/v1/health").json().get("warm_up").is_none());
    let polo = std::fs::read(real_frame("cloD01158")).unwrap();
    let addr = server.addr;
    let in_flight = std::thread::spawn(move || http::post(addr, "/v1/classify", &polo));
    server.wait_health(|h| h["jobs_running"] == 1);
    let pid = server.child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let r = in_flight.join().unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let t = Instant::now();
    let status = loop {
        if let Some(s) = server.child.try_wait().unwrap() {
            break s;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "still running: {}", server.log());
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}: {}", server.log());
    let log = server.log();
    assert!(log.contains("SIGTERM") && log.contains("answered every request in flight"), "{log}");
    assert!(std::net::TcpStream::connect(addr).is_err(), "no longer listening");
}

#[test]
fn the_gpu_backend_serves_what_classify_gives_on_it() {
    let Some(_) = gpu_or_skip() else { return };
    // One worker owns the device, whatever --workers says.
    let server = Server::start(&["--backend", "gpu", "--workers", "4", "--check-gpu"]);
    let h = http::get(server.addr, "/v1/health").json();
    assert_eq!((h["backend"].as_str(), h["workers"].as_u64()), (Some("gpu"), Some(1)));
    assert!(h["adapter"].is_string(), "{h}");
    // The warm-up frame, computed on the CPU too, agreed check by check.
    let check = &h["warm_up"]["gpu_check"];
    assert_eq!((check["passed"].as_bool(), check["checks"].as_u64()), (Some(true), Some(14)));
    assert!(server.log().contains("the GPU agreeing with the CPU"), "{}", server.log());
    let file = "cloD01158.png";
    let cli = cli_classify(&data_dir(), file, &["--backend", "gpu"]).unwrap();
    let served =
        http::post(server.addr, "/v1/classify", &std::fs::read(real_frame("cloD01158")).unwrap());
    assert_eq!(served.status, 200, "{}", served.text());
    let served = served.json();
    for key in ["category", "backend", "adapter"] {
        assert_eq!(served[key], cli[key], "{key}");
    }
    // Device reductions may round differently between runs: scores to 1e-4.
    for (label, score) in cli["scores"].as_object().unwrap() {
        let (a, b) = (score.as_f64().unwrap(), served["scores"][label].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-4 * a.abs().max(1.0), "{label}: {a} vs {b}");
    }
}

#[test]
fn a_gpu_failing_mid_request_answers_503_device_and_the_server_stays_up() {
    let Some(_) = gpu_or_skip() else { return };
    // The device is lost after the first 3 submissions: in the middle of the first frame.
    let fault = [("CLOTHSORT_GPU_FAULT_AFTER", "3")];
    let server = Server::start_with_env(&["--backend", "gpu", "--no-warm-up"], &fault);
    let frame = std::fs::read(real_frame("cloD01158")).unwrap();
    for _ in 0..2 {
        let r = http::post(server.addr, "/v1/classify", &frame);
        assert_eq!(r.status, 503, "the server's fault, not the client's: {}", r.text());
        let answer = r.json();
        assert_eq!(answer["kind"], "device", "{answer}");
        let message = answer["error"].as_str().unwrap();
        assert!(message.starts_with("GPU device error: ") && message.contains("lost"), "{message}");
    }
    // Still up, and saying so.
    assert_eq!(http::get(server.addr, "/v1/health").status, 200);
    // The CLI: the same fault is exit status 3 with one line.
    let out = Command::new(BIN)
        .args(["classify", "--model", model().to_str().unwrap(), "--backend", "gpu"])
        .arg(real_frame("cloD01158"))
        .envs(fault)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    let errors: Vec<&str> = err.lines().filter(|l| !l.starts_with("note: ")).collect();
    assert_eq!(errors.len(), 1, "{err}");
    assert!(errors[0].starts_with("clothsort: error: GPU device error: "), "{err}");
}

/// `/v1/sort-scene` answers what `sort-scene --json` prints for the same pile, and refuses a
/// query it does not know.
#[test]
fn sort_scene_answers_what_the_cli_prints() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("piles");
    let o = Command::new(BIN)
        .args(["synth", "--scene", "pile", "--garments", "3", "--piles", "1", "--width", "320"])
        .args(["--height", "240", "--categories", "shirt,jeans,towel", "--items-per-class", "3"])
        .args(["--item-offset", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file = "pile_00_depth.png";
    let stereo = out.join("stereo");
    let o = Command::new(BIN)
        .current_dir(&stereo)
        .args(["sort-scene", file, "--model", model().to_str().unwrap(), "--json"])
        .args(["--depth-scale", "0.1", "--backend", "cpu", "--sensor", "xtion"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cli: Value = serde_json::from_slice(&o.stdout).unwrap();

    let server = Server::start(&[]);
    let bytes = std::fs::read(stereo.join(file)).unwrap();
    let target = "/v1/sort-scene?depth_scale=0.1&sensor=xtion";
    let served = http::post_form(server.addr, target, &[("depth", file, &bytes)]);
    assert_eq!(served.status, 200, "{}", served.text());
    let served = served.json();
    for key in ["depth", "width", "height", "segments", "target", "category", "scores", "grasps"] {
        assert_eq!(served[key], cli[key], "{key}");
    }
    assert!(served["target"].is_u64() && !served["grasps"].as_array().unwrap().is_empty());
    assert!(served["compute_ms"].as_f64().unwrap() > 0.0 && served["queue_ms"].is_f64());
    let timings =
        |v: &Value| v["timings_ms"].as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(timings(&served), timings(&cli));

    for bad in ["/v1/sort-scene?sensor=kinect", "/v1/sort-scene?k=5", "/v1/sort-scene?fx=-1"] {
        let r = http::post(server.addr, bad, &bytes);
        assert_eq!(r.status, 400, "{bad}: {}", r.text());
        assert!(!r.json()["error"].as_str().unwrap().is_empty());
    }
    let r = http::post(server.addr, "/v1/sort-scene", b"not a depth map");
    assert_eq!(r.status, 400, "{}", r.text());
    let metrics = http::get(server.addr, "/metrics").text();
    assert!(metrics.contains("clothsort_requests_total{endpoint=\"sort_scene\"} 5"), "{metrics}");
}

#[test]
fn bad_settings_fail_before_listening() {
    for (args, needle) in [
        (vec!["--queue", "0"], "--queue must be at least 1"),
        (vec!["--workers", "0"], "--workers must be at least 1"),
        (vec!["--listen", "nowhere"], "--listen nowhere"),
        (vec!["--check-gpu", "--no-warm-up"], "cannot be used with"),
    ] {
        let out = Command::new(BIN)
            .args(["serve", "--model", model().to_str().unwrap(), "--backend", "cpu"])
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{stderr}");
    }
    let out = Command::new(BIN).args(["serve", "--model", "no-such.model"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
}
