//! Finished repeats on disk: `rows/<id>@<sensor>-<key>/r<NN>.json`, one file per repeat of
//! one evaluation, written atomically. The key is a checksum of everything the result
//! depends on (the row's settings, the folds and seed, the sensor's frame features), so a
//! rerun finds what it already computed and recomputes only what changed; more repeats reuse
//! the first ones.

use crate::dataset::FrameRecord;
use crate::error::{Error, Result};
use crate::eval::{RepeatOutcome, RowSettings, SharedFolds};
use crate::io::write_atomic;
use std::path::{Path, PathBuf};

/// A checksum of the features of `frames` (labels, blocks and descriptors), in order.
pub fn frames_fingerprint(frames: &[&FrameRecord]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    for f in frames {
        for text in [&f.item, &f.category, &f.sensor] {
            h.update(text.as_bytes());
            h.update(&[0]);
        }
        for block in [&f.si, &f.lbp, &f.tsd, &f.bsp, &f.finddd] {
            h.update(&(block.len() as u64).to_le_bytes());
            h.update(bytemuck::cast_slice(block));
        }
    }
    h.finalize()
}

/// The folder of one evaluation's repeats.
pub fn row_dir(
    out: &Path,
    id: &str,
    sensor: &str,
    settings: &RowSettings,
    folds: &SharedFolds,
    data: u32,
) -> PathBuf {
    let what = serde_json::json!({
        "settings": settings, "folds": folds.folds, "seed": folds.seed, "data": data,
        "version": 1,
    });
    let key = crc32fast::hash(what.to_string().as_bytes());
    let safe: String =
        sensor.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect();
    out.join("rows").join(format!("{id}@{safe}-{key:08x}"))
}

fn repeat_path(dir: &Path, r: usize) -> PathBuf {
    dir.join(format!("r{r:02}.json"))
}

/// Repeat `r` of the evaluation in `dir`, if it was finished before.
pub fn load_repeat(dir: &Path, r: usize) -> Result<Option<RepeatOutcome>> {
    let path = repeat_path(dir, r);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| Error::decoding(&path, format!("bad cached repeat: {e}"))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(&path, e)),
    }
}

pub fn save_repeat(dir: &Path, r: usize, outcome: &RepeatOutcome) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let text = serde_json::to_string(outcome).expect("outcomes serialise");
    write_atomic(&repeat_path(dir, r), |w| w.write_all(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_round_trip_and_missing_ones_are_none() {
        let dir = tempfile::tempdir().unwrap();
        let outcome = RepeatOutcome {
            labels: vec!["a".into(), "b".into()],
            folds_fingerprint: 7,
            dims: 3,
            splits: vec![(vec![0, 1], vec![1, 1])],
            tuned: Vec::new(),
        };
        save_repeat(dir.path(), 2, &outcome).unwrap();
        assert_eq!(load_repeat(dir.path(), 2).unwrap(), Some(outcome));
        assert_eq!(load_repeat(dir.path(), 3).unwrap(), None);
        std::fs::write(dir.path().join("r04.json"), "{").unwrap();
        assert!(load_repeat(dir.path(), 4).is_err());
    }
}
