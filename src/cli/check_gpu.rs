//! `clothsort check-gpu`: this machine's GPU against the CPU reference on real depth maps,
//! before trusting it with frames (a new driver, a new card). Needs no Rust toolchain or
//! repository: the three CTU frames are in the binary.

use super::{check_masks, load_params, ReadArgs};
use crate::bundled::{write_ctu_frame, CTU_FRAMES};
use crate::dataset::FrameRecord;
use crate::error::{Error, Result};
use crate::features::features_of_files;
use crate::features::{Backend, BackendChoice};
use crate::gpu_check::{compare_answers, compare_frames, disagreement, Check};
use crate::model::Model;
use crate::progress::progress_bar;
use crate::recogniser::Recogniser;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct CheckGpuArgs {
    /// Depth maps to check (default: the three bundled CTU frames).
    pub depth: Vec<PathBuf>,
    /// Mask PNG per depth map, in the same order (0 background, 1 table, 2 garment).
    #[arg(long)]
    pub mask: Vec<PathBuf>,
    #[command(flatten)]
    pub read: ReadArgs,
    /// TOML or JSON file overriding stage parameters (see `clothsort params`).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Also classify each frame's CPU features with this model on both backends (LLC or BoF
    /// and SVM kernel values run on the GPU) and compare the answers.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// One frame's checks and how long each backend took on it.
struct FrameReport {
    name: String,
    checks: Vec<Check>,
    cpu_ms: f64,
    gpu_ms: f64,
}

pub fn check_gpu_command(a: &CheckGpuArgs) -> Result<()> {
    check_masks(&a.mask, &a.depth)?;
    let params = load_params(a.params.as_deref())?;
    let gpu = Backend::open(BackendChoice::Gpu)?;
    let adapter = gpu.adapter().unwrap_or("?").to_owned();
    let scratch = tempfile::tempdir().map_err(|e| Error::io(&std::env::temp_dir(), e))?;
    let frames: Vec<(String, PathBuf, Option<PathBuf>)> = if a.depth.is_empty() {
        let mut frames = Vec::new();
        for (name, _, _) in CTU_FRAMES {
            frames.push((name.to_owned(), write_ctu_frame(scratch.path(), name)?, None));
        }
        frames
    } else {
        let masks = a.mask.iter().cloned().map(Some).chain(std::iter::repeat(None));
        a.depth.iter().zip(masks).map(|(d, m)| (d.display().to_string(), d.clone(), m)).collect()
    };
    let read = a.read.read_options();
    let bar = progress_bar(frames.len(), "frames on both backends", true);
    let cpu = Backend::cpu();
    let recognisers = match &a.model {
        Some(path) => {
            let model = Model::load(path)?;
            Some((
                Recogniser::new(model.clone(), gpu.clone())?,
                Recogniser::new(model, cpu.clone())?,
            ))
        }
        None => None,
    };
    let mut reports = Vec::new();
    for (i, (name, depth, mask)) in frames.iter().enumerate() {
        let run = |backend: &Backend| -> Result<(crate::features::FrameFeatures, f64)> {
            let start = Instant::now();
            let f = features_of_files(backend, depth, mask.as_deref(), &read, &params, true)?;
            Ok((f, start.elapsed().as_secs_f64() * 1e3))
        };
        if i == 0 {
            // Builds the pipelines, so that the times below are those of a warm device.
            run(&gpu)?;
        }
        let (c, cpu_ms) = run(&cpu)?;
        let (g, gpu_ms) = run(&gpu)?;
        let mut checks = compare_frames(&g, &c);
        if let Some((on_gpu, on_cpu)) = &recognisers {
            // The same (CPU) features on both sides: the classification's own difference.
            let frame = FrameRecord::from_features(&c, "", "");
            let (gpu_answer, cpu_answer) = (on_gpu.classify(&frame)?, on_cpu.classify(&frame)?);
            checks.extend(compare_answers(
                (&gpu_answer.0, &gpu_answer.1),
                (&cpu_answer.0, &cpu_answer.1),
            ));
        }
        reports.push(FrameReport { name: name.clone(), checks, cpu_ms, gpu_ms });
        bar.inc(1);
    }
    bar.finish_and_clear();
    if a.json {
        println!("{}", report_json(&adapter, &reports));
    } else {
        print!("{}", report_text(&adapter, &reports));
    }
    let checks = reports.iter().flat_map(|r| r.checks.iter().map(move |c| (r.name.as_str(), c)));
    disagreement(&adapter, checks)
}

fn report_text(adapter: &str, reports: &[FrameReport]) -> String {
    let mut out = format!("GPU adapter: {adapter}\n");
    for r in reports {
        out += &format!(
            "\n{}: CPU {:.0} ms, GPU {:.0} ms (warm, reading the file included)\n",
            r.name, r.cpu_ms, r.gpu_ms
        );
        for c in &r.checks {
            let verdict = if c.passed() { "ok" } else { "FAILED" };
            let (value, limit) = (number(c.value), number(c.limit));
            out += &format!("  {:<36} {value:>9}  limit {limit:>6}  {verdict}\n", c.name);
        }
    }
    let (total, passed) = reports
        .iter()
        .flat_map(|r| &r.checks)
        .fold((0, 0), |(t, p), c| (t + 1, p + c.passed() as usize));
    out += &format!("\n{passed} of {total} checks within tolerance\n");
    out
}

/// A count as an integer, anything else in scientific notation.
fn number(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e9 {
        format!("{v:.0}")
    } else {
        format!("{v:.1e}")
    }
}

fn report_json(adapter: &str, reports: &[FrameReport]) -> serde_json::Value {
    let frames: Vec<_> = reports
        .iter()
        .map(|r| {
            json!({
                "depth": r.name, "cpu_ms": r.cpu_ms, "gpu_ms": r.gpu_ms,
                "passed": r.checks.iter().all(Check::passed),
                // serde_json writes an infinite value as null.
                "checks": r.checks.iter().map(|c| json!({
                    "name": c.name, "value": c.value, "limit": c.limit,
                    "passed": c.passed(),
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let passed = reports.iter().all(|r| r.checks.iter().all(Check::passed));
    json!({ "adapter": adapter, "passed": passed, "frames": frames })
}
