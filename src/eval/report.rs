//! Cross-validation results: accuracy mean and spread, per-class accuracy and the confusion
//! matrix (rows = true class), as text, JSON and a PNG heat map.

use crate::error::Result;
use crate::plot::{write_heat_map, HeatMap};
use crate::tune::TuneChoice;
use serde_json::{json, Value};
use std::path::Path;

#[derive(Clone, Debug)]
pub struct EvalReport {
    pub labels: Vec<String>,
    pub blocks: String,
    pub classifier: String,
    /// Feature dimensions the classifier saw.
    pub dims: usize,
    /// Test predictions summed over all splits: `confusion[true][predicted]`.
    pub confusion: Vec<Vec<u64>>,
    /// (correct, total) per repeat.
    repeats: Vec<(u64, u64)>,
    /// Accuracy of every split, in order.
    pub split_accuracies: Vec<f64>,
    /// What `--tune` chose in every split, in order (empty without `--tune`).
    pub tuned: Vec<TuneChoice>,
}

impl EvalReport {
    pub fn new(labels: Vec<String>, blocks: &str, classifier: &str) -> EvalReport {
        let n = labels.len();
        EvalReport {
            labels,
            blocks: blocks.to_string(),
            classifier: classifier.to_string(),
            dims: 0,
            confusion: vec![vec![0; n]; n],
            repeats: Vec::new(),
            split_accuracies: Vec::new(),
            tuned: Vec::new(),
        }
    }

    pub fn add_split(&mut self, repeat: usize, truth: &[usize], predicted: &[usize]) {
        if self.repeats.len() <= repeat {
            self.repeats.resize(repeat + 1, (0, 0));
        }
        let correct = truth.iter().zip(predicted).filter(|(t, p)| t == p).count() as u64;
        for (&t, &p) in truth.iter().zip(predicted) {
            self.confusion[t][p] += 1;
        }
        self.repeats[repeat].0 += correct;
        self.repeats[repeat].1 += truth.len() as u64;
        self.split_accuracies.push(correct as f64 / truth.len().max(1) as f64);
    }

    /// Adds every fold of one repeat of [`super::evaluate_rows`].
    pub fn add_repeat(&mut self, repeat: usize, outcome: &super::RepeatOutcome) {
        self.dims = outcome.dims;
        for (truth, predicted) in &outcome.splits {
            self.add_split(repeat, truth, predicted);
        }
        self.tuned.extend(outcome.tuned.iter().cloned());
    }

    /// Accuracy of each repeat (all its folds' test rows pooled).
    pub fn repeat_accuracies(&self) -> Vec<f64> {
        self.repeats.iter().map(|&(c, n)| c as f64 / n.max(1) as f64).collect()
    }

    /// Mean and standard deviation over repeats; with a single repeat, over its folds.
    pub fn accuracy(&self) -> (f64, f64) {
        let values = if self.repeats.len() > 1 {
            self.repeat_accuracies()
        } else {
            self.split_accuracies.clone()
        };
        mean_std(&values)
    }

    /// Recall of each class: correct / frames of that class.
    pub fn per_class(&self) -> Vec<f64> {
        self.confusion
            .iter()
            .enumerate()
            .map(|(i, row)| row[i] as f64 / row.iter().sum::<u64>().max(1) as f64)
            .collect()
    }

    pub fn to_json(&self) -> Value {
        let (mean, std) = self.accuracy();
        let mut v = json!({
            "accuracy_mean": mean,
            "accuracy_std": std,
            "per_class": self.labels.iter().cloned().zip(self.per_class().into_iter().map(Value::from)).collect::<serde_json::Map<_, _>>(),
            "labels": self.labels,
            "confusion": self.confusion,
            "blocks": self.blocks,
            "classifier": self.classifier,
            "dims": self.dims,
            "repeat_accuracies": self.repeat_accuracies(),
            "split_accuracies": self.split_accuracies,
        });
        if !self.tuned.is_empty() {
            v["tuning"] = serde_json::to_value(&self.tuned).expect("choices serialise");
        }
        v
    }

    /// The median and range over splits of what `--tune` chose, one line each (empty
    /// without `--tune`).
    pub fn tuning_summary(&self) -> String {
        let Some(first) = self.tuned.first() else { return String::new() };
        let stat = |v: Vec<f64>| {
            let mut v = v;
            v.sort_by(f64::total_cmp);
            let median = v[v.len() / 2];
            format!("{median:.4} [{:.4}, {:.4}]", v[0], v[v.len() - 1])
        };
        let of = |f: &dyn Fn(&TuneChoice) -> f64| stat(self.tuned.iter().map(f).collect());
        let mut out = format!(
            "tuned per split (median [min, max] over {} splits): C {}",
            self.tuned.len(),
            of(&|t| t.c)
        );
        if first.gamma.is_some() {
            let name = first.width_name();
            out += &format!(", {name} {}", of(&|t| t.gamma.unwrap_or(f64::NAN)));
        }
        let kept = self.tuned.iter().filter(|t| t.kept_defaults).count();
        out += &format!(
            ", inner accuracy {} (defaults {}); defaults kept in {kept} of {} splits\n",
            of(&|t| t.inner_accuracy),
            of(&|t| t.default_accuracy),
            self.tuned.len()
        );
        if first.weights.names.len() > 1 {
            out += "  block weights:";
            for (b, name) in first.weights.names.iter().enumerate() {
                out += &format!(" {name} {}", of(&|t| t.weights.weights[b]));
            }
            out += "\n";
        }
        let gamma0 = first.gamma0.map(|g| format!("{g:.4}"));
        let centre = gamma0.as_deref().map(|g| (first.width_name(), g));
        out + &format!("  grid: {}\n", first.settings.describe(first.c0, centre))
    }

    pub fn to_text(&self) -> String {
        let (mean, std) = self.accuracy();
        let mut out = format!(
            "{} with {} ({} dims): accuracy {:.1} +- {:.1} % over {} splits\n",
            self.blocks,
            self.classifier,
            self.dims,
            100.0 * mean,
            100.0 * std,
            self.split_accuracies.len()
        );
        let width = self.labels.iter().map(String::len).max().unwrap_or(5).max(7);
        out += &format!(
            "{:>width$}  {:>8}  confusion (rows = true, columns = predicted)\n",
            "", "accuracy"
        );
        out += &format!("{:>width$}  {:>8} ", "", "");
        for l in &self.labels {
            out += &format!(" {:>width$}", l);
        }
        out += "\n";
        for ((l, row), acc) in self.labels.iter().zip(&self.confusion).zip(self.per_class()) {
            out += &format!("{l:>width$}  {:>7.1}% ", 100.0 * acc);
            for v in row {
                out += &format!(" {v:>width$}");
            }
            out += "\n";
        }
        out + &self.tuning_summary()
    }

    /// A heat map of the row-normalised confusion matrix: white (0) to dark blue (1), the
    /// percentage written in each cell, rows = true class in label order, with the class
    /// names on both axes and the accuracy in the title.
    pub fn write_plot(&self, path: &Path) -> Result<()> {
        let (mean, std) = self.accuracy();
        let title = format!(
            "{} + {}: {:.1} +- {:.1} %",
            self.blocks,
            self.classifier,
            100.0 * mean,
            100.0 * std
        );
        let shares: Vec<Vec<f64>> = self
            .confusion
            .iter()
            .map(|row| {
                let total = row.iter().sum::<u64>().max(1) as f64;
                row.iter().map(|&v| v as f64 / total).collect()
            })
            .collect();
        let cells = shares
            .iter()
            .map(|row| row.iter().map(|s| format!("{}", (100.0 * s).round() as u32)).collect())
            .collect();
        let map = HeatMap {
            title,
            col_caption: "predicted".into(),
            footer: "rows: true class".into(),
            row_names: self.labels.clone(),
            // Column names: their first three letters, the full names are on the rows.
            col_names: self.labels.iter().map(|l| l.chars().take(3).collect()).collect(),
            shares,
            cells,
        };
        write_heat_map(&map, path)
    }
}

pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}
