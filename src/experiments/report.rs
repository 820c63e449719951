//! `report.md`, `report.json` and the PNGs of an experiments run: the paper's tables in its
//! layout, ours as mean +- std over repeats, the paper's figures in a side column.

use super::plan::{paper_sensor_name, TableLine, PAPER_LSTB_PER_CLASS};
use super::{per_class_percent, percent, ExperimentSettings, ExperimentSummary, RowResult};
use crate::error::Result;
use crate::io::write_atomic;
use crate::plot::{write_line_chart, LineChart, Series};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::Path;

fn pm((m, s): (f64, f64)) -> String {
    format!("{m:.1} ± {s:.1}")
}

/// A paper figure as printed there (80.23 keeps its two decimals, 72 gets one).
fn paper(p: Option<f64>) -> String {
    p.map_or("–".into(), |p| {
        if (p * 10.0).fract().abs() < 1e-9 {
            format!("{p:.1}")
        } else {
            format!("{p}")
        }
    })
}

/// The result behind a table line on `sensor`; the plan guarantees it exists.
fn result<'a>(s: &'a ExperimentSummary, id: &str, sensor: &str) -> &'a RowResult {
    s.result(id, sensor).expect("every planned row has a result")
}

fn confusion_png(line: &TableLine) -> String {
    format!("confusion/{}.png", line.id)
}

/// Writes every output of the run into `settings.out`.
pub fn write_report(
    s: &ExperimentSummary,
    manifest: &Path,
    settings: &ExperimentSettings,
) -> Result<()> {
    let out = &settings.out;
    let primary = &s.plan.primary;
    let dir = out.join("confusion");
    std::fs::create_dir_all(&dir).map_err(|e| crate::error::Error::io(&dir, e))?;
    for line in s.plan.table1.iter().chain(&s.plan.table2) {
        result(s, &line.id, primary).report.write_plot(&out.join(confusion_png(line)))?;
    }
    write_curve(s, &out.join("codebook_curve.png"))?;
    let md = markdown(s, manifest, settings);
    write_atomic(&out.join("report.md"), |w| w.write_all(md.as_bytes()))?;
    let text = serde_json::to_string_pretty(&to_json(s, manifest, settings)).expect("serialises");
    write_atomic(&out.join("report.json"), |w| w.write_all(text.as_bytes()))
}

fn write_curve(s: &ExperimentSummary, path: &Path) -> Result<()> {
    let mut series: Vec<Series> = Vec::new();
    for point in &s.plan.curve {
        let (m, sd) = percent(&result(s, &point.id, &s.plan.primary).report);
        match series.iter_mut().find(|x| x.name == point.series) {
            Some(x) => x.points.push((point.atoms as f64, m, sd)),
            None => series.push(Series {
                name: point.series.to_string(),
                points: vec![(point.atoms as f64, m, sd)],
            }),
        }
    }
    let chart = LineChart {
        title: format!("Codebook size ({}, SVM RBF)", s.plan.primary),
        x_label: "codebook atoms K".into(),
        y_label: "accuracy (%)".into(),
        x_log2: true,
        series,
        width: 800,
        height: 500,
    };
    write_line_chart(&chart, path)
}

fn markdown(s: &ExperimentSummary, manifest: &Path, settings: &ExperimentSettings) -> String {
    let primary = &s.plan.primary;
    let labels = &result(s, &s.plan.table1[0].id, primary).report.labels;
    let mut md = String::from("# clothsort experiments\n\n");
    let _ = writeln!(
        md,
        "Dataset `{}`: {} frames, sensors {}. Protocol: {}-fold cross-validation split by \
         garment item, repeated {} times (seed {}), the same folds for every row and sensor. \
         Accuracy: mean ± std over the repeats (each repeat pools its folds' test frames); \
         per-class: recall from the confusion matrix summed over all splits. Codebooks: \
         k-means on at most {} BSP and {} FINDDD descriptors sampled from each split's \
         training frames. The \
         paper's figures (Sun et al. 2017, their robot-head and Xtion data) are given for \
         reference only: these are the results on this manifest's frames.\n",
        manifest.display(),
        s.frames,
        s.plan.sensors.join(", "),
        settings.folds,
        settings.repeats,
        settings.seed,
        settings.codebook.sample,
        settings.codebook.finddd_sample,
    );
    let _ = writeln!(md, "## Table I. Feature representations ({primary}, SVM RBF)\n");
    let _ = write!(md, "| Features | Dims | Accuracy (%) |");
    labels.iter().for_each(|l| md += &format!(" {l} |"));
    md += " Paper (%) |\n|---|---|---|";
    labels.iter().for_each(|_| md += "---|");
    md += "---|\n";
    for line in &s.plan.table1 {
        let r = &result(s, &line.id, primary).report;
        let _ = write!(md, "| {} | {} | {} |", line.label, r.dims, pm(percent(r)));
        for v in per_class_percent(r).values() {
            let _ = write!(md, " {v:.1} |");
        }
        let _ = writeln!(md, " {} |", paper(line.paper));
    }
    let paper_classes: Vec<String> =
        PAPER_LSTB_PER_CLASS.iter().map(|(c, v)| format!("{c} {v}")).collect();
    let _ = writeln!(md, "\nPaper, L-S-T-B per class: {}.\n", paper_classes.join(", "));
    md += "Confusion matrices (rows = true class):";
    for line in &s.plan.table1 {
        let _ = write!(md, " [{}]({})", line.label, confusion_png(line));
    }
    let _ = writeln!(md, ".\n\n## Table II. Classifiers ({primary})\n");
    md += "| Method | Dims | Accuracy (%) | Paper (%) |\n|---|---|---|---|\n";
    let _ = writeln!(md, "| Random guess | – | {:.1} | 20 |", 100.0 / labels.len().max(1) as f64);
    for line in &s.plan.table2 {
        let r = &result(s, &line.id, primary).report;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            line.label,
            r.dims,
            pm(percent(r)),
            paper(line.paper)
        );
    }
    md += &table3(s);
    let _ = writeln!(
        md,
        "\n## Codebook size ({primary}, SVM RBF)\n\n![codebook size](codebook_curve.png)\n"
    );
    let names: Vec<&str> = ["BSP+BoF", "BSP+LLC", "FINDDD+BoF"].to_vec();
    let _ = writeln!(md, "| K | {} |\n|---|---|---|---|", names.join(" | "));
    for &atoms in &s.plan.curve_atoms {
        let _ = write!(md, "| {atoms} |");
        for name in &names {
            let point = s.plan.curve.iter().find(|p| p.atoms == atoms && p.series == *name);
            let cell =
                point.map_or("–".into(), |p| pm(percent(&result(s, &p.id, primary).report)));
            let _ = write!(md, " {cell} |");
        }
        md += "\n";
    }
    let computed: usize = s.results.iter().map(|r| r.computed_repeats).sum();
    let _ = writeln!(
        md,
        "\n## Run\n\n{} evaluations x {} repeats; {computed} (evaluation, repeat) pairs computed \
         by the last run, the rest read from `rows/`. Features: {:.0} s, evaluations: {:.0} s.",
        s.results.len(),
        settings.repeats,
        s.features_seconds,
        s.evaluation_seconds
    );
    let t = &s.timings;
    let kinds: Vec<String> = t.classifiers.iter().map(|(k, v)| format!("{k} {v:.0} s")).collect();
    let _ = writeln!(
        md,
        "Of the evaluations: codebooks {:.0} s, encoding {:.0} s, classifiers (fit and test, \
         summed over rows run side by side) {}.",
        t.codebooks,
        t.codes,
        kinds.join(", ")
    );
    md
}

/// Table III: per sensor, with the improvement of stereo over Xtion when both are present.
fn table3(s: &ExperimentSummary) -> String {
    let sensors = &s.plan.sensors;
    let both = sensors.iter().any(|x| x == "stereo") && sensors.iter().any(|x| x == "xtion");
    let mut md = String::from("\n## Table III. Sensors (SVM RBF)\n\n| Features |");
    for sensor in sensors {
        md += &format!(" {sensor} (%) |");
    }
    if both {
        md += " Improvement |";
    }
    md += " Paper: Asus Xtion | Paper: robot head | Paper: improvement |\n|---|";
    md += &"---|".repeat(sensors.len() + usize::from(both) + 3);
    md += "\n";
    for line in &s.plan.table3 {
        md += &format!("| {} |", line.label);
        let mean = |sensor: &str| percent(&result(s, &line.id, sensor).report);
        for sensor in sensors {
            md += &format!(" {} |", pm(mean(sensor)));
        }
        if both {
            md += &format!(" {:+.1} |", mean("stereo").0 - mean("xtion").0);
        }
        let (x, h) = line.paper;
        md += &format!(" {} | {} | {:+.1} |\n", paper(Some(x)), paper(Some(h)), h - x);
    }
    let named: Vec<String> = sensors
        .iter()
        .filter_map(|x| paper_sensor_name(x).map(|p| format!("`{x}` plays the {p}")))
        .collect();
    if !named.is_empty() {
        md += &format!("\n{}.\n", named.join(", "));
    }
    if s.results.iter().any(|r| !r.report.tuned.is_empty()) {
        md += &tuning_section(s);
    }
    md
}

/// With `--tune`: what each SVM row chose, summarised over its splits.
fn tuning_section(s: &ExperimentSummary) -> String {
    let mut md = String::from(
        "\n## Tuning (`--tune`)\n\nEvery SVM row was tuned in every split by an inner \
         cross-validation (by item) on that split's training frames only; the RF and GP rows \
         ran as given. The BSP codebook is the split's (learned on its training frames); the \
         scaler is refitted on each inner training part. Per row, over its splits:\n\n",
    );
    for r in s.results.iter().filter(|r| !r.report.tuned.is_empty()) {
        let summary = r.report.tuning_summary().replace('\n', "\n  ");
        md += &format!("- `{}` on `{}`: {}\n", r.id, r.sensor, summary.trim_end());
    }
    md
}

fn line_json(s: &ExperimentSummary, line: &TableLine, with_png: bool) -> Value {
    let r = &result(s, &line.id, &s.plan.primary).report;
    let (m, sd) = percent(r);
    let mut v = json!({
        "label": line.label, "id": line.id, "sensor": s.plan.primary, "dims": r.dims,
        "accuracy_mean": m, "accuracy_std": sd, "per_class": per_class_percent(r),
        "paper": line.paper,
    });
    if with_png {
        v["confusion_png"] = confusion_png(line).into();
    }
    v
}

fn to_json(s: &ExperimentSummary, manifest: &Path, settings: &ExperimentSettings) -> Value {
    let table3: Vec<Value> = s
        .plan
        .table3
        .iter()
        .map(|line| {
            let per_sensor: serde_json::Map<String, Value> = s
                .plan
                .sensors
                .iter()
                .map(|x| {
                    let (m, sd) = percent(&result(s, &line.id, x).report);
                    (x.clone(), json!({ "accuracy_mean": m, "accuracy_std": sd }))
                })
                .collect();
            json!({
                "label": line.label, "id": line.id, "sensors": per_sensor,
                "paper": { "xtion": line.paper.0, "robot_head": line.paper.1 },
            })
        })
        .collect();
    let curve: Vec<Value> = s
        .plan
        .curve
        .iter()
        .map(|p| {
            let (m, sd) = percent(&result(s, &p.id, &s.plan.primary).report);
            json!({ "series": p.series, "atoms": p.atoms, "id": p.id, "accuracy_mean": m, "accuracy_std": sd })
        })
        .collect();
    let rows: Vec<Value> = s
        .results
        .iter()
        .map(|r| {
            let mut v = r.report.to_json();
            v["id"] = r.id.clone().into();
            v["sensor"] = r.sensor.clone().into();
            v["computed_repeats"] = r.computed_repeats.into();
            v["folds_fingerprints"] = r.folds.clone().into();
            v
        })
        .collect();
    json!({
        "manifest": manifest, "frames": s.frames, "sensors": s.plan.sensors,
        "primary_sensor": s.plan.primary,
        "protocol": {
            "folds": settings.folds, "repeats": settings.repeats, "seed": settings.seed,
            "split": "item", "codebook_sample": settings.codebook.sample,
            "finddd_codebook_sample": settings.codebook.finddd_sample,
        },
        "table1": s.plan.table1.iter().map(|l| line_json(s, l, true)).collect::<Vec<_>>(),
        "table2": s.plan.table2.iter().map(|l| line_json(s, l, true)).collect::<Vec<_>>(),
        "table3": table3,
        "codebook_curve": curve,
        "rows": rows,
        "seconds": {
            "features": s.features_seconds, "evaluations": s.evaluation_seconds,
            "codebooks": s.timings.codebooks, "encoding": s.timings.codes,
            "classifiers": s.timings.classifiers,
        },
    })
}
