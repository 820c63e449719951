//! Finished tasks on disk: `cells/<key>/r<RR>-k<KK>-<condition>.json`, one file per (repeat,
//! split, train condition) holding every block set's test labels and predictions on every
//! test condition, written atomically. The key is a checksum of what the results depend on
//! (classifier and codebook settings, folds, seed, every frame's features), so a rerun
//! computes only what is missing: more repeats, another block set, another condition.

use super::RobustnessSettings;
use crate::dataset::FrameRecord;
use crate::error::{Error, Result};
use crate::io::write_atomic;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Test labels and predictions, label indices into `labels`.
type TruthPredicted = (Vec<usize>, Vec<usize>);

/// One task's results.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TaskOutcome {
    pub labels: Vec<String>,
    pub folds_fingerprint: u32,
    /// Block set name (`L-S-T-B`) -> test condition -> (truth, predicted).
    pub results: BTreeMap<String, BTreeMap<String, TruthPredicted>>,
    /// Block set name -> classifier input dimensions.
    pub dims: BTreeMap<String, usize>,
}

/// A checksum of every frame's labels and features, in order (`experiments`' own).
pub fn frames_fingerprint(frames: &[FrameRecord]) -> u32 {
    crate::experiments::cache::frames_fingerprint(&frames.iter().collect::<Vec<_>>())
}

/// The folder of the tasks computed with `s` on frames of fingerprint `data`.
pub fn cells_dir(out: &Path, s: &RobustnessSettings, data: u32) -> PathBuf {
    let mut what = serde_json::json!({
        "classifier": s.classifier, "codebook": s.codebook, "folds": s.folds, "seed": s.seed,
        "data": data, "version": 1,
    });
    // Only when on, so that the tasks of runs before adaptation existed stay valid.
    if s.adapt {
        what["adapt"] = true.into();
    }
    let key = crc32fast::hash(what.to_string().as_bytes());
    out.join("cells").join(format!("{key:08x}"))
}

/// The file of task (repeat `r`, split `k`, train condition `condition`): the name kept
/// readable and made unique by its checksum.
pub fn task_path(dir: &Path, r: usize, k: usize, condition: &str) -> PathBuf {
    let safe: String =
        condition.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect();
    let sum = crc32fast::hash(condition.as_bytes());
    dir.join(format!("r{r:02}-k{k:02}-{safe}-{sum:08x}.json"))
}

/// The task at `path`, if it was finished before.
pub fn load_task(path: &Path) -> Result<Option<TaskOutcome>> {
    match std::fs::read_to_string(path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| Error::decoding(path, format!("bad cached task: {e}"))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(path, e)),
    }
}

pub fn save_task(path: &Path, outcome: &TaskOutcome) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let text = serde_json::to_string(outcome).expect("outcomes serialise");
    write_atomic(path, |w| w.write_all(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_round_trip_and_names_stay_apart() {
        let dir = tempfile::tempdir().unwrap();
        let mut outcome = TaskOutcome { labels: vec!["a".into()], ..TaskOutcome::default() };
        outcome.results.entry("L".into()).or_default().insert("x".into(), (vec![0], vec![0]));
        let path = task_path(dir.path(), 1, 2, "x y");
        assert!(path.to_string_lossy().contains("r01-k02-x_y-"));
        assert_ne!(path, task_path(dir.path(), 1, 2, "x_y"), "two names, two files");
        assert_eq!(load_task(&path).unwrap(), None);
        save_task(&path, &outcome).unwrap();
        assert_eq!(load_task(&path).unwrap(), Some(outcome));
        std::fs::write(&path, "{").unwrap();
        assert!(load_task(&path).is_err());
    }
}
