//! From features to categories: `classify` of one 640x480 frame end to end (read, every
//! pipeline stage, LLC encoding, scaling, SVM), and SVM training on the paper's problem size
//! (840 training frames x 539 fused features, 5 classes), and `--tune` on that size.
//! `cargo bench --bench learn`.

use clothsort::classifier::choice::ClassifierSettings;
use clothsort::classifier::svm::{fit, SvmParams};
use clothsort::classifier::Samples;
use clothsort::dataset::{load_frames, FrameRecord};
use clothsort::encoding::{bof_encode, fit_codebook, llc_encode, BofNorm, KMeansParams, LlcParams};
use clothsort::features::{Backend, BackendChoice};
use clothsort::fusion::{BlockSet, CodebookSettings};
use clothsort::gpu::GpuEngine;
use clothsort::gpu::{bof, llc, svm_kernel};
use clothsort::io::{DepthReadOptions, Manifest};
use clothsort::model::Model;
use clothsort::params::CheckedParams;
use clothsort::recogniser::Recogniser;
use clothsort::synth::{synthesize, SynthParams};
use clothsort::tune::{tune, TuneProblem, TuneSettings};
use criterion::{criterion_group, criterion_main, Criterion};
use kernels_ref::rng::SplitMix64;
use std::hint::black_box;
use std::time::Duration;

fn classify_frame(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { items_per_class: 2, configs_per_item: 3, ..SynthParams::default() };
    let s = synthesize(&p.check().unwrap(), dir.path(), false).unwrap();
    let m = Manifest::read(&s.manifest).unwrap();
    let params = CheckedParams::default();
    let frames = load_frames(
        &m,
        dir.path(),
        &dir.path().join("cache"),
        &params,
        &Backend::cpu(),
        2,
        1 << 26,
    )
    .unwrap();
    let model = Model::train(
        &frames,
        Default::default(),
        &BlockSet::all(),
        &CodebookSettings { atoms: 256, ..CodebookSettings::default() },
        &ClassifierSettings::default(),
        0,
    )
    .unwrap();
    // What `classify` runs for this model (no FINDDD: it has no F block).
    let params = model.frame_params().unwrap();
    let read = DepthReadOptions { depth_scale_mm: 0.1, max_pixels: 1 << 26 };
    let f = &m.frames[0];
    let mut g = c.benchmark_group("classify");
    g.sample_size(20).measurement_time(Duration::from_secs(10));
    // The CPU, then the GPU when there is an adapter (lavapipe here: a software one).
    let mut backends = vec![("cpu", Backend::cpu())];
    match Backend::open(BackendChoice::Gpu) {
        Ok(gpu) => backends.push(("gpu", gpu)),
        Err(e) => eprintln!("note: no GPU adapter, GPU classify bench skipped: {e}"),
    }
    for (name, backend) in backends {
        let recogniser = Recogniser::new(model.clone(), backend).unwrap();
        g.bench_function(format!("one_frame_640x480/{name}"), |b| {
            b.iter(|| {
                let mask = f.mask.as_deref();
                black_box(recogniser.classify_file(&params, &f.depth, mask, &read).unwrap())
            })
        });
    }
    g.finish();
}

fn svm_training(c: &mut Criterion) {
    let (rows, cols, classes) = (840, 539, 5);
    let mut rng = SplitMix64::new(1);
    let y: Vec<usize> = (0..rows).map(|i| i % classes).collect();
    // Class-dependent means plus noise in [0, 1], like min-max scaled fused features.
    let data: Vec<f64> = (0..rows * cols)
        .map(|k| (0.3 * rng.next_f64() + 0.1 * ((y[k / cols] * 7 + k % cols) % 5) as f64).min(1.0))
        .collect();
    let x = Samples::new(rows, cols, data);
    let params = SvmParams::paper().check().unwrap();
    let mut g = c.benchmark_group("svm_train");
    g.sample_size(10).measurement_time(Duration::from_secs(15));
    g.bench_function("rbf_ovo_840x539_5_classes", |b| {
        b.iter(|| black_box(fit(&params, &x, &y, classes).unwrap()))
    });
    g.finish();
}

/// The classification-side stages on the GPU (lavapipe here) against the CPU: LLC and BoF of
/// one frame's BSP descriptors with K = 256, and the SVM's kernel values for one fused vector.
/// Each GPU call includes its upload and read-back.
fn encoding_gpu_vs_cpu(c: &mut Criterion) {
    let engine = match GpuEngine::new() {
        Ok(e) => e,
        Err(e) => return eprintln!("note: no GPU adapter, GPU encoding benches skipped: {e}"),
    };
    let mut rng = SplitMix64::new(3);
    let mut descriptors = |n: usize| -> Vec<f32> {
        (0..n * 25).map(|_| (rng.next_f64() * 20.0 - 10.0) as f32).collect()
    };
    let training = descriptors(20_000);
    let codebook =
        fit_codebook(&KMeansParams::new(256).seed(1).check().unwrap(), &training, 25).unwrap();
    let on_device = llc::upload_codebook(&engine, &codebook).unwrap();
    let llc = LlcParams::new().check().unwrap();
    let frame = descriptors(2000);
    let mut g = c.benchmark_group("encoding");
    g.sample_size(10).measurement_time(Duration::from_secs(3));
    g.bench_function("llc_k256_2000/gpu", |b| {
        b.iter(|| black_box(llc::encode(&engine, &on_device, &llc, &frame).unwrap()))
    });
    g.bench_function("llc_k256_2000/cpu", |b| {
        b.iter(|| black_box(llc_encode(&llc, &codebook, &frame).unwrap()))
    });
    g.bench_function("bof_k256_2000/gpu", |b| {
        b.iter(|| black_box(bof::encode(&engine, &on_device, &frame, BofNorm::L1).unwrap()))
    });
    g.bench_function("bof_k256_2000/cpu", |b| {
        b.iter(|| black_box(bof_encode(&codebook, &frame, BofNorm::L1).unwrap()))
    });
    // An RBF SVM on 300 samples of 539 features (most become support vectors).
    let (rows, cols, classes) = (300, 539, 5);
    let y: Vec<usize> = (0..rows).map(|i| i % classes).collect();
    let data: Vec<f64> = (0..rows * cols).map(|_| rng.next_f64()).collect();
    let x = Samples::new(rows, cols, data);
    let model = fit(&SvmParams::paper().check().unwrap(), &x, &y, classes).unwrap();
    let svs = svm_kernel::upload_svm_model(&engine, &model).unwrap();
    let query = x.row(0).to_vec();
    let n = model.n_support_vectors();
    g.bench_function(format!("svm_kernel_{n}x539/gpu"), |b| {
        b.iter(|| black_box(svm_kernel::values(&engine, &svs, &query).unwrap()))
    });
    g.bench_function(format!("svm_decision_{n}x539/cpu"), |b| {
        b.iter(|| black_box(model.decision_values(&query)))
    });
    g.finish();
}

/// `--tune` on the paper's problem size: one outer split's inner CV (840 training frames x
/// 539 fused features in the blocks B 256, L 174, S 9, T 100; 5 classes; items of 6 frames),
/// and `train --tune` (the library's `Model::train`) on 1050 frames' L-S-T records.
fn tuning(c: &mut Criterion) {
    let (rows, classes) = (840, 5);
    let layout: Vec<(String, usize)> =
        [("B", 256), ("L", 174), ("S", 9), ("T", 100)].map(|(n, l)| (n.to_string(), l)).into();
    let cols: usize = layout.iter().map(|(_, l)| l).sum();
    let mut rng = SplitMix64::new(2);
    let y: Vec<usize> = (0..rows).map(|i| (i / 6) % classes).collect();
    let names: Vec<String> = (0..rows).map(|i| format!("item{}", i / 6)).collect();
    let items: Vec<&str> = names.iter().map(String::as_str).collect();
    let data: Vec<f64> = (0..rows * cols)
        .map(|k| 0.5 * rng.next_f64() + 0.1 * ((y[k / cols] * 7 + k % cols) % 5) as f64)
        .collect();
    let x = Samples::new(rows, cols, data);
    let none = Default::default();
    let problem = TuneProblem {
        x: &x,
        layout: &layout,
        y: &y,
        n_classes: classes,
        items: &items,
        outer_test_items: &none,
    };
    let tuned = ClassifierSettings { tune: Some(TuneSettings::default()), ..Default::default() };
    let mut g = c.benchmark_group("tune");
    g.sample_size(10).measurement_time(Duration::from_secs(30));
    g.bench_function("one_split_840x539_5_classes", |b| {
        b.iter(|| black_box(tune(&problem, &tuned, &TuneSettings::default(), 1).unwrap()))
    });
    let frames: Vec<FrameRecord> = (0..1050)
        .map(|i| {
            let class = (i / 6) % classes;
            let mut v = |n: usize| -> Vec<f32> {
                (0..n)
                    .map(|k| (0.5 * rng.next_f64() + 0.1 * ((class * 7 + k) % 5) as f64) as f32)
                    .collect()
            };
            let (si, lbp, tsd) = (v(9), v(174), v(100));
            FrameRecord {
                item: format!("item{}", i / 6),
                category: format!("class{class}"),
                sensor: "stereo".into(),
                si,
                lbp,
                tsd,
                bsp: Vec::new(),
                finddd: Vec::new(),
                pixel_mm: 1.4,
            }
        })
        .collect();
    let blocks: BlockSet = "L,S,T".parse().unwrap();
    let codebook = CodebookSettings::default();
    g.bench_function("train_1050_frames_lst", |b| {
        b.iter(|| {
            black_box(Model::train(&frames, Default::default(), &blocks, &codebook, &tuned, 0))
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, classify_frame, svm_training, encoding_gpu_vs_cpu, tuning);
criterion_main!(benches);
