//! `report.md`, `report.json` and `robustness_<blocks>.png` of a robustness run: one matrix
//! per block set (rows: train condition, columns: test condition), the drop from
//! same-condition to cross-condition accuracy, and whether the fused vector wins every cell.

use super::{RobustnessMatrix, RobustnessSettings, RobustnessSummary};
use crate::error::Result;
use crate::fusion::BlockSet;
use crate::io::write_atomic;
use crate::plot::{write_heat_map, HeatMap};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::Path;

fn pm((m, s): (f64, f64)) -> String {
    format!("{m:.1} ± {s:.1}")
}

/// The PNG of a block set, relative to the output folder.
pub fn png_name(blocks: &BlockSet) -> String {
    format!("robustness_{}.png", blocks.name())
}

/// Same-condition accuracy, mean cross-condition accuracy and the drop (points) of the
/// train condition `train`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drop {
    pub same: f64,
    pub cross: f64,
    pub drop: f64,
}

pub fn drop_of(m: &RobustnessMatrix, train: usize) -> Drop {
    let n = m.cells.len();
    let same = m.percent(train, train).0;
    let cross = (0..n).filter(|&t| t != train).map(|t| m.percent(train, t).0).sum::<f64>()
        / (n - 1).max(1) as f64;
    Drop { same, cross, drop: same - cross }
}

/// Mean of the drops of every train condition of `m`.
fn mean_drop(m: &RobustnessMatrix) -> f64 {
    let n = m.cells.len();
    (0..n).map(|t| drop_of(m, t).drop).sum::<f64>() / n as f64
}

/// One cell of the check "L-S-T-B >= every single block and >= L-S-T".
#[derive(Clone, Debug, PartialEq)]
pub struct CheckCell {
    pub train: usize,
    pub test: usize,
    pub fused: f64,
    /// The rivals' accuracies (%), by block set name.
    pub rivals: Vec<(String, f64)>,
    /// The rivals above the fused vector.
    pub beaten_by: Vec<String>,
}

/// The check of every cell, when the block sets include L-S-T-B and at least one rival
/// (a single block or L-S-T).
pub fn check_cells(s: &RobustnessSummary) -> Option<Vec<CheckCell>> {
    let fused = s.matrix("L-S-T-B")?;
    let rivals: Vec<&RobustnessMatrix> = s
        .matrices
        .iter()
        .filter(|m| m.blocks.blocks().len() == 1 || m.blocks.name() == "L-S-T")
        .collect();
    if rivals.is_empty() {
        return None;
    }
    let n = s.conditions.len();
    let mut cells = Vec::new();
    for train in 0..n {
        for test in 0..n {
            let mine = fused.percent(train, test).0;
            let rivals: Vec<(String, f64)> =
                rivals.iter().map(|m| (m.blocks.name(), m.percent(train, test).0)).collect();
            let beaten_by = rivals.iter().filter(|(_, v)| *v > mine).map(|(n, _)| n.clone());
            let beaten_by = beaten_by.collect();
            cells.push(CheckCell { train, test, fused: mine, rivals, beaten_by });
        }
    }
    Some(cells)
}

pub fn write_report(
    s: &RobustnessSummary,
    manifest: &Path,
    set: &RobustnessSettings,
) -> Result<()> {
    for m in &s.matrices {
        write_heat_map(&heat_map(s, m, set), &set.out.join(png_name(&m.blocks)))?;
    }
    let md = markdown(s, manifest, set);
    write_atomic(&set.out.join("report.md"), |w| w.write_all(md.as_bytes()))?;
    let text = serde_json::to_string_pretty(&to_json(s, manifest, set)).expect("serialises");
    write_atomic(&set.out.join("report.json"), |w| w.write_all(text.as_bytes()))
}

fn heat_map(s: &RobustnessSummary, m: &RobustnessMatrix, set: &RobustnessSettings) -> HeatMap {
    let n = s.conditions.len();
    let shares = (0..n).map(|i| (0..n).map(|j| m.percent(i, j).0 / 100.0).collect()).collect();
    let cells =
        (0..n).map(|i| (0..n).map(|j| format!("{:.1}", m.percent(i, j).0)).collect()).collect();
    HeatMap {
        title: format!("{} + {}: accuracy (%)", m.blocks.name(), set.classifier.kind.name()),
        col_caption: "test condition".into(),
        footer: "rows: train condition".into(),
        row_names: s.conditions.clone(),
        col_names: s.conditions.clone(),
        shares,
        cells,
    }
}

fn markdown(s: &RobustnessSummary, manifest: &Path, set: &RobustnessSettings) -> String {
    let conditions = &s.conditions;
    let mut md = String::from("# clothsort robustness\n\n");
    let _ = writeln!(
        md,
        "Dataset `{}`: {} frames, conditions {}. Protocol: {}-fold cross-validation split by \
         garment item, dealt once over every item of the manifest and shared by every cell, \
         repeated {} times (seed {}). In each repeat and split, codebook, scaler and \
         classifier ({}, C = {}, fusion {}) are learned on the training items' frames of the train \
         condition (rows) and tested on the test items' frames of the test condition \
         (columns): no item is ever tested after being trained on, in any condition. \
         Accuracy (%): mean ± std over the repeats (one repeat: over its folds).{}\n",
        manifest.display(),
        s.frames,
        conditions.join(", "),
        set.folds,
        set.repeats,
        set.seed,
        set.classifier.kind.name(),
        set.classifier.c,
        if set.classifier.averages_kernels() { "average" } else { "concat" },
        if set.adapt {
            " Sensor adaptation on: before a model meets another condition, that \
             condition's raw features are moment-matched to the training frames' (mean and \
             std per column, measured on its frames of the training items, labels unused)."
        } else {
            ""
        },
    );
    for m in &s.matrices {
        let name = m.blocks.name();
        let _ = writeln!(md, "## {name} ({} dims)\n\n![{name}]({})\n", m.dims, png_name(&m.blocks));
        let _ = writeln!(md, "| train \\ test | {} |", conditions.join(" | "));
        md += &format!("|---|{}\n", "---|".repeat(conditions.len()));
        for (i, train) in conditions.iter().enumerate() {
            let _ = write!(md, "| {train} |");
            for j in 0..conditions.len() {
                let cell = pm(m.percent(i, j));
                let _ = write!(md, " {} |", if i == j { format!("**{cell}**") } else { cell });
            }
            md += "\n";
        }
        md += "\n";
    }
    md += "## Same-condition against cross-condition\n\n";
    md += "| Blocks | Train condition | Same-condition (%) | Mean cross-condition (%) | Drop \
           (points) |\n|---|---|---|---|---|\n";
    for m in &s.matrices {
        for (t, train) in conditions.iter().enumerate() {
            let d = drop_of(m, t);
            let _ = writeln!(
                md,
                "| {} | {train} | {:.1} | {:.1} | {:.1} |",
                m.blocks.name(),
                d.same,
                d.cross,
                d.drop
            );
        }
    }
    let per_set: Vec<String> =
        s.matrices.iter().map(|m| format!("{} {:.1}", m.blocks.name(), mean_drop(m))).collect();
    let overall = s.matrices.iter().map(mean_drop).sum::<f64>() / s.matrices.len() as f64;
    let _ = writeln!(
        md,
        "\nMean drop from same-condition to cross-condition accuracy (points): {}; over every \
         block set {overall:.1}.\n",
        per_set.join(", ")
    );
    md += "## Check: L-S-T-B >= every single block and >= L-S-T, cell by cell\n\n";
    match check_cells(s) {
        None => md += "Not checked: the block sets need L-S-T-B and L-S-T or a single block.\n",
        Some(cells) => {
            for c in &cells {
                let rivals: Vec<String> =
                    c.rivals.iter().map(|(n, v)| format!("{n} {v:.1}")).collect();
                let verdict = if c.beaten_by.is_empty() {
                    "holds".to_string()
                } else {
                    format!("FAILS (below {})", c.beaten_by.join(", "))
                };
                let _ = writeln!(
                    md,
                    "- {} -> {}: L-S-T-B {:.1} vs {}: {verdict}",
                    conditions[c.train],
                    conditions[c.test],
                    c.fused,
                    rivals.join(", ")
                );
            }
            let failing: Vec<String> = cells
                .iter()
                .filter(|c| !c.beaten_by.is_empty())
                .map(|c| format!("{} -> {}", conditions[c.train], conditions[c.test]))
                .collect();
            let _ = writeln!(
                md,
                "\nHolds in {} of {} cells{}.",
                cells.len() - failing.len(),
                cells.len(),
                if failing.is_empty() {
                    String::new()
                } else {
                    format!("; fails in {}", failing.join(", "))
                }
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Run\n\n{} (repeat, split, train condition) tasks computed, {} read from `cells/`. \
         Features: {:.0} s, evaluation: {:.0} s.",
        s.computed_tasks, s.cached_tasks, s.features_seconds, s.evaluation_seconds
    );
    md
}

fn to_json(s: &RobustnessSummary, manifest: &Path, set: &RobustnessSettings) -> Value {
    let n = s.conditions.len();
    let matrices: Vec<Value> = s
        .matrices
        .iter()
        .map(|m| {
            let cells: Vec<Vec<Value>> = (0..n)
                .map(|i| {
                    (0..n)
                        .map(|j| {
                            let mut v = m.cells[i][j].to_json();
                            let (mean, std) = m.percent(i, j);
                            v["train"] = s.conditions[i].clone().into();
                            v["test"] = s.conditions[j].clone().into();
                            v["accuracy_mean"] = mean.into();
                            v["accuracy_std"] = std.into();
                            v
                        })
                        .collect()
                })
                .collect();
            let drops: Vec<Value> = (0..n)
                .map(|t| {
                    let d = drop_of(m, t);
                    json!({ "train": s.conditions[t], "same": d.same, "cross_mean": d.cross, "drop": d.drop })
                })
                .collect();
            json!({
                "blocks": m.blocks.name(), "dims": m.dims, "png": png_name(&m.blocks),
                "cells": cells, "drops": drops, "mean_drop": mean_drop(m),
            })
        })
        .collect();
    let check = check_cells(s).map(|cells| {
        let list: Vec<Value> = cells
            .iter()
            .map(|c| {
                json!({
                    "train": s.conditions[c.train], "test": s.conditions[c.test],
                    "fused": c.fused, "rivals": c.rivals.iter().map(|(n, v)| (n.clone(), Value::from(*v))).collect::<serde_json::Map<_, _>>(),
                    "beaten_by": c.beaten_by, "holds": c.beaten_by.is_empty(),
                })
            })
            .collect();
        json!({ "holds": cells.iter().all(|c| c.beaten_by.is_empty()), "cells": list })
    });
    let overall = s.matrices.iter().map(mean_drop).sum::<f64>() / s.matrices.len() as f64;
    json!({
        "manifest": manifest, "frames": s.frames, "conditions": s.conditions,
        "units": "accuracy in percent; per_class and split/repeat accuracies as fractions",
        "protocol": {
            "folds": set.folds, "repeats": set.repeats, "seed": set.seed, "split": "item",
            "folds_fingerprints": s.folds, "classifier": set.classifier, "codebook": set.codebook,
            "adapt": set.adapt,
        },
        "matrices": matrices,
        "mean_drop": overall,
        "check": check,
        "run": {
            "computed_tasks": s.computed_tasks, "cached_tasks": s.cached_tasks,
            "features_seconds": s.features_seconds, "evaluation_seconds": s.evaluation_seconds,
        },
    })
}
