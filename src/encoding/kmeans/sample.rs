//! A seeded uniform sample of the training descriptors.

use std::collections::HashSet;

use kernels_ref::rng::SplitMix64;

use crate::error::{Error, Result};

/// A seeded uniform sample, without replacement, of at most `max_total` rows drawn from all
/// `frames` together (each a row-major block of `dim`-value descriptors). Rows keep the order
/// in which they appear in the frames; when the frames hold no more than `max_total` rows,
/// all are returned. Sequential (Floyd's algorithm), hence independent of the thread count.
///
/// Errors: [`Error::Parameter`] for `max_total == 0`; [`Error::Input`] when `dim` is 0 or
/// does not divide a frame's length.
pub fn sample_descriptors(
    frames: &[&[f32]],
    dim: usize,
    max_total: usize,
    seed: u64,
) -> Result<Vec<f32>> {
    if max_total == 0 {
        return Err(Error::parameter("descriptor sample: max_total is 0, must be >= 1"));
    }
    if dim == 0 {
        return Err(Error::input("descriptor sample: descriptor dimension is 0"));
    }
    if let Some(bad) = frames.iter().position(|frame| frame.len() % dim != 0) {
        return Err(Error::input(format!(
            "descriptor sample: frame {bad} has {} values, not a multiple of dimension {dim}",
            frames[bad].len()
        )));
    }
    let total: usize = frames.iter().map(|frame| frame.len() / dim).sum();
    if total <= max_total {
        return Ok(frames.concat());
    }
    // Floyd's algorithm: max_total distinct indices with max_total draws, uniform over all
    // subsets, without an index array of every row.
    let mut rng = SplitMix64::new(seed);
    let mut chosen = HashSet::with_capacity(max_total);
    for upper in total - max_total..total {
        let candidate = rng.below(upper + 1);
        if !chosen.insert(candidate) {
            chosen.insert(upper);
        }
    }
    let mut indices: Vec<usize> = chosen.into_iter().collect();
    indices.sort_unstable();
    // Walk the frames once, turning global row indices into rows of the frame holding them.
    let mut sample = Vec::with_capacity(max_total * dim);
    let mut frames_left = frames.iter();
    let mut frame: &[f32] = &[];
    let mut frame_start = 0; // global index of the frame's first row
    for index in indices {
        while index >= frame_start + frame.len() / dim {
            frame_start += frame.len() / dim;
            frame = frames_left.next().expect("indices are below the total row count");
        }
        let row = index - frame_start;
        sample.extend_from_slice(&frame[row * dim..(row + 1) * dim]);
    }
    Ok(sample)
}
