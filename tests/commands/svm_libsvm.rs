//! Conformance of the SVM against LIBSVM on two real tables (scikit-learn's digits and wine,
//! `tests/data/tabular/`), 5-fold cross-validation on their `fold` column: min-max scaling
//! fitted on the training folds, C-SVC with C = 10, RBF gamma = 1/D, one-versus-one.
//!
//! (a) mean accuracy within 0.5 point of LIBSVM's (through scikit-learn, see the data README);
//! (b) support vectors per fold within 3% of LIBSVM's;
//! (c) against Debian's `svm-train` / `svm-predict` (package `libsvm-tools`) on the very same
//!     scaled folds: test predictions identical on at least 99% of rows, total support vectors
//!     within 3%. Without `svm-train` on PATH, (c) fails under CI=true and is skipped
//!     otherwise; (a) and (b) always run.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use clothsort::classifier::svm::{self, Kernel, SvmParams};
use clothsort::classifier::{Classifier, Samples};
use clothsort::scaler::MinMaxScaler;

/// A labelled table with its cross-validation folds.
struct Table {
    x: Samples,
    fold: Vec<usize>,
    label: Vec<usize>,
    n_classes: usize,
}

/// LIBSVM's figures for one table (`/work/shared/data/README.md`, copied into the data README).
struct Reference {
    name: &'static str,
    mean_accuracy: f64,
    support_vectors: [usize; 5],
}

const DIGITS: Reference =
    Reference { name: "digits", mean_accuracy: 0.9844, support_vectors: [508, 512, 511, 527, 519] };
const WINE: Reference =
    Reference { name: "wine", mean_accuracy: 0.9830, support_vectors: [47, 43, 44, 45, 45] };

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tabular")
}

/// Reads `NAME.csv`: columns `f0..`, then `fold` and `label`.
fn read_table(name: &str) -> Table {
    let path = data_dir().join(format!("{name}.csv"));
    let mut reader = csv::Reader::from_path(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let headers = reader.headers().unwrap().clone();
    let fold_col = headers.iter().position(|h| h == "fold").expect("fold column");
    let label_col = headers.iter().position(|h| h == "label").expect("label column");
    let features: Vec<usize> =
        (0..headers.len()).filter(|&c| headers[c].starts_with('f') && c != fold_col).collect();
    let (mut data, mut fold, mut label) = (Vec::new(), Vec::new(), Vec::new());
    for record in reader.records() {
        let record = record.unwrap();
        for &c in &features {
            data.push(record[c].parse::<f64>().unwrap());
        }
        fold.push(record[fold_col].parse::<usize>().unwrap());
        label.push(record[label_col].parse::<usize>().unwrap());
    }
    let n_classes = label.iter().max().unwrap() + 1;
    Table { x: Samples::new(label.len(), features.len(), data), fold, label, n_classes }
}

/// One cross-validation fold, scaled with the scaler fitted on its training part.
struct Fold {
    train_x: Samples,
    train_y: Vec<usize>,
    test_x: Samples,
    test_y: Vec<usize>,
}

fn split(table: &Table, k: usize) -> Fold {
    let train: Vec<usize> = (0..table.label.len()).filter(|&r| table.fold[r] != k).collect();
    let test: Vec<usize> = (0..table.label.len()).filter(|&r| table.fold[r] == k).collect();
    let scaler = MinMaxScaler::fit(&table.x.select(&train)).unwrap();
    Fold {
        train_x: scaler.transform(&table.x.select(&train)).unwrap(),
        train_y: train.iter().map(|&r| table.label[r]).collect(),
        test_x: scaler.transform(&table.x.select(&test)).unwrap(),
        test_y: test.iter().map(|&r| table.label[r]).collect(),
    }
}

/// Where `svm-train` lives, if it is on PATH.
fn svm_train_on_path() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|dir| dir.join("svm-train")).find(|p| p.is_file())
}

/// libsvm's sparse format, zeros left out, values in Rust's shortest round-trip form so that
/// `strtod` reads back the very same doubles.
fn write_libsvm(path: &Path, x: &Samples, y: &[usize], order: &[usize]) {
    let mut text = String::new();
    for &r in order {
        write!(text, "{}", y[r]).unwrap();
        for (c, &v) in x.row(r).iter().enumerate() {
            if v != 0.0 {
                write!(text, " {}:{}", c + 1, v).unwrap();
            }
        }
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

/// What LIBSVM's own tools make of one fold.
struct LibsvmRun {
    predictions: Vec<usize>,
    total_sv: usize,
    rho: Vec<f64>,
}

/// The command-line options of the fold runs (`-c`, `-e`; `-g` is 1/D).
const C: f64 = 10.0;
const EPS: f64 = 0.001;

/// How this `svm-train` reads its numeric options. Debian's build parses them with `strtof`
/// (so `-g 0.1` becomes 0.1f32), upstream LIBSVM with `strtod`; a one-sample-per-class probe
/// tells which, from the gamma its model file prints with `%.17g`.
fn svm_train_reads_options_as_f32(dir: &Path) -> bool {
    let (train, model) = (dir.join("probe.txt"), dir.join("probe.model"));
    std::fs::write(&train, "0 1:0.25\n1 1:0.75\n").unwrap();
    let status = Command::new("svm-train")
        .args(["-q", "-s", "0", "-t", "2", "-g", "0.1"])
        .args([&train, &model])
        .status()
        .expect("run svm-train");
    assert!(status.success(), "svm-train failed on the probe: {status}");
    let text = std::fs::read_to_string(&model).unwrap();
    let gamma: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("gamma "))
        .expect("gamma in the probe model")
        .trim()
        .parse()
        .unwrap();
    gamma == f64::from(0.1f32)
}

fn run_libsvm(dir: &Path, fold: &Fold, gamma: f64) -> LibsvmRun {
    let (train, test) = (dir.join("train.txt"), dir.join("test.txt"));
    let (model, output) = (dir.join("model.txt"), dir.join("predictions.txt"));
    // Training rows sorted by class (stable): libsvm orders classes by first appearance, and
    // this makes its order our class order, so that both solve the same pairs the same way.
    let mut order: Vec<usize> = (0..fold.train_y.len()).collect();
    order.sort_by_key(|&r| fold.train_y[r]);
    write_libsvm(&train, &fold.train_x, &fold.train_y, &order);
    write_libsvm(&test, &fold.test_x, &fold.test_y, &(0..fold.test_y.len()).collect::<Vec<_>>());

    let status = Command::new("svm-train")
        .args(["-q", "-s", "0", "-t", "2", "-c", &format!("{C}"), "-e", &format!("{EPS}")])
        .args(["-g", &format!("{gamma}")])
        .arg(&train)
        .arg(&model)
        .status()
        .expect("run svm-train");
    assert!(status.success(), "svm-train failed: {status}");
    let status = Command::new("svm-predict")
        .arg("-q")
        .args([&test, &model, &output])
        .status()
        .expect("run svm-predict");
    assert!(status.success(), "svm-predict failed: {status}");

    let predictions = std::fs::read_to_string(&output)
        .unwrap()
        .lines()
        .map(|l| l.trim().parse::<f64>().unwrap() as usize)
        .collect();
    let header = std::fs::read_to_string(&model).unwrap();
    let field = |key: &str| {
        header
            .lines()
            .find_map(|l| l.strip_prefix(key).map(str::to_owned))
            .unwrap_or_else(|| panic!("no {key} in the libsvm model"))
    };
    let total_sv = field("total_sv ").trim().parse().unwrap();
    let rho = field("rho ").split_whitespace().map(|v| v.parse().unwrap()).collect();
    LibsvmRun { predictions, total_sv, rho }
}

fn check_table(reference: &Reference) {
    let table = read_table(reference.name);
    let gamma = 1.0 / table.x.cols() as f64;
    let params = SvmParams::new().c(C).eps(EPS).kernel(Kernel::rbf_per_feature(1.0));
    let params = params.check().unwrap();
    let svm_train = svm_train_on_path();
    if svm_train.is_none() {
        let message = "svm-train is not on PATH: install Debian's libsvm-tools \
                       (apt-get install libsvm-tools) for the LIBSVM comparison";
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{message}");
        }
        println!("NOTE: {message}; checking against the recorded reference only");
    }
    let scratch = tempfile::tempdir().unwrap();
    // Our parameters as this svm-train reads them off its command line, to check that the
    // port takes libsvm's very steps: then rho agrees to the last printed digit.
    let as_read = svm_train.as_ref().map(|_| {
        let as_f32 = svm_train_reads_options_as_f32(scratch.path());
        let read = |v: f64| if as_f32 { f64::from(v as f32) } else { v };
        SvmParams::new().c(read(C)).eps(read(EPS)).kernel(Kernel::rbf(read(gamma))).check().unwrap()
    });

    let mut report = format!(
        "{}: {} x {}, {} classes, gamma = {gamma}\n fold  accuracy  (ref)   SVs  (ref)  \
         libsvm SVs  agreement  rho gap (same parameters)\n",
        reference.name,
        table.x.rows(),
        table.x.cols(),
        table.n_classes
    );
    let mut accuracies = Vec::new();
    let (mut agree, mut compared) = (0usize, 0usize);
    for k in 0..5 {
        let fold = split(&table, k);
        let model = svm::fit(&params, &fold.train_x, &fold.train_y, table.n_classes).unwrap();
        assert_eq!(model.kernel(), Kernel::rbf(gamma));
        let predictions = model.predict_samples(&fold.test_x);
        let correct = predictions.iter().zip(&fold.test_y).filter(|(p, y)| p == y).count();
        let accuracy = correct as f64 / fold.test_y.len() as f64;
        accuracies.push(accuracy);
        let n_sv = model.n_support_vectors();
        let ref_sv = reference.support_vectors[k];
        write!(report, " {k}     {accuracy:.4}          {n_sv:4}  {ref_sv:4}").unwrap();

        // (b) support vectors per fold within 3% of LIBSVM's
        assert!(
            n_sv.abs_diff(ref_sv) as f64 <= 0.03 * ref_sv as f64,
            "{} fold {k}: {n_sv} support vectors, LIBSVM {ref_sv}",
            reference.name
        );

        if svm_train.is_some() {
            // (c) the same fold through svm-train / svm-predict
            let libsvm = run_libsvm(scratch.path(), &fold, gamma);
            assert_eq!(libsvm.predictions.len(), predictions.len());
            let same = predictions.iter().zip(&libsvm.predictions).filter(|(a, b)| a == b).count();
            agree += same;
            compared += predictions.len();
            let same_steps =
                svm::fit(as_read.as_ref().unwrap(), &fold.train_x, &fold.train_y, table.n_classes)
                    .unwrap();
            let rho_gap = same_steps
                .rho()
                .iter()
                .zip(&libsvm.rho)
                .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
                .fold(0.0, f64::max);
            assert!(
                rho_gap <= 1e-9 && same_steps.n_support_vectors() == libsvm.total_sv,
                "{} fold {k}: with svm-train's parameters, rho differs by {rho_gap:.2e} \
                 (relative) and {} support vectors against {}: the solver left libsvm's path",
                reference.name,
                same_steps.n_support_vectors(),
                libsvm.total_sv
            );
            writeln!(
                report,
                "  {:4}        {:.4}     {rho_gap:.2e}",
                libsvm.total_sv,
                same as f64 / predictions.len() as f64
            )
            .unwrap();
            assert!(
                n_sv.abs_diff(libsvm.total_sv) as f64 <= 0.03 * libsvm.total_sv as f64,
                "{} fold {k}: {n_sv} support vectors, svm-train {}",
                reference.name,
                libsvm.total_sv
            );
        } else {
            report.push('\n');
        }
    }
    let mean = accuracies.iter().sum::<f64>() / accuracies.len() as f64;
    writeln!(report, " mean  {mean:.4}  ({:.4})", reference.mean_accuracy).unwrap();
    if compared > 0 {
        writeln!(
            report,
            " agreement with svm-predict: {agree}/{compared} = {:.4}",
            agree as f64 / compared as f64
        )
        .unwrap();
    }
    println!("{report}");

    // (a) mean accuracy within half a percentage point of LIBSVM's
    assert!(
        (mean - reference.mean_accuracy).abs() <= 0.005,
        "{}: mean accuracy {mean:.4}, LIBSVM {:.4}",
        reference.name,
        reference.mean_accuracy
    );
    if compared > 0 {
        assert!(
            agree as f64 >= 0.99 * compared as f64,
            "{}: predictions agree with svm-predict on {agree} of {compared} rows only",
            reference.name
        );
    }
}

#[test]
fn digits_matches_libsvm() {
    check_table(&DIGITS);
}

#[test]
fn wine_matches_libsvm() {
    check_table(&WINE);
}

#[test]
fn the_scaler_maps_every_training_fold_into_the_unit_box() {
    let table = read_table("wine");
    let fold = split(&table, 0);
    assert!(fold.train_x.data().iter().all(|v| (0.0..=1.0).contains(v)));
    // The test fold is not clipped: wine has test values outside the training range.
    assert!(fold.test_x.data().iter().any(|v| !(0.0..=1.0).contains(v)));
    assert_eq!(fold.train_y.len() + fold.test_y.len(), table.label.len());
    let model = svm::fit(
        &SvmParams::new().c(10.0).check().unwrap(),
        &fold.train_x,
        &fold.train_y,
        table.n_classes,
    )
    .unwrap();
    assert_eq!(model.n_classes(), 3);
}
