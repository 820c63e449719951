//! Thinning stage: GPU twin of `kernels_ref::thinning::thin` (Guo-Hall A1, then a sequential
//! raster-order cleanup of the 2x2 blocks Guo-Hall leaves), pixel for pixel identical.
//!
//! The parallel subiterations run on the device (shaders/thinning.wgsl) on a bit-packed mask
//! (32 pixels per u32), several iterations per submission, until a whole iteration deletes
//! nothing. Each submission reads back the deletion counters and the packed mask (1 bit per
//! pixel: 0.5 MB for 1632x2464). The cleanup is sequential, so the host runs it on that copy;
//! it only ever deletes pixels of full 2x2 blocks, and where it deletes any, the CPU's outer
//! loop runs Guo-Hall again: so does this one, after uploading the packed mask.

use super::buffers::{DeviceBuffer, Recording};
use super::engine::{wgsl_shader, GpuEngine, Shader};
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use kernels_ref::grid::Mask;
use std::collections::HashSet;

const SHADER: Shader = wgsl_shader!("thinning");
/// Dispatches use 16 x 16 workgroups over words (Guo-Hall, pack) or pixels (unpack).
const TILE: usize = 16;
/// Guo-Hall iterations in the first submission of the first round (`LATER_ROUND_BATCH` after
/// a cleanup, which deletes a few pixels only); each further submission doubles it up to
/// `MAX_BATCH`. Passes after convergence are skipped by the shader but still launched (a few
/// us each on a real GPU, ~4 ms on lavapipe at 4 MP), a submission costs a wait and a 0.5 MB
/// read-back: contours converge in 2-3 iterations, ridge bands of a 4 MP frame in ~15-25.
const FIRST_BATCH: usize = 4;
const LATER_ROUND_BATCH: usize = 2;
const MAX_BATCH: usize = 128;

/// The shader's uniform block (`Params` in shaders/thinning.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ThinningParams {
    width: u32,
    height: u32,
    words_per_row: u32,
    pass_index: u32,
    subiteration: u32,
    padding: [u32; 3],
}

#[cfg(test)]
super::wgsl_layout::wgsl_layout_test!(params_layout: SHADER, "params", ThinningParams {
    width, height, words_per_row, pass_index, subiteration,
});

/// A thinned mask, on the host and (when asked for) on the device as u32 per pixel.
pub(crate) struct Thinned {
    /// The result, as `kernels_ref::thinning::thin` gives it.
    pub mask: Mask,
    /// The same as one u32 (0/1) per pixel on the device, filled once the queue has run the
    /// last submission (already made): the frame's distance transform reads it there.
    pub device: Option<DeviceBuffer>,
}

/// Guo-Hall's subiterations: the first may peel south-east, the second north-west.
#[derive(Clone, Copy)]
enum Subiteration {
    First,
    Second,
}

/// Neighbour offsets clockwise from north (Guo-Hall's p2..p9), as in kernels_ref.
const CLOCKWISE: [(i64, i64); 8] =
    [(0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1)];

/// Number of 8-connected groups of set neighbours (kernels_ref's `crossing_number`).
fn crossing_number(n: &[bool; 8]) -> u32 {
    (0..4).map(|i| (!n[2 * i] && (n[2 * i + 1] || n[(2 * i + 2) % 8])) as u32).sum()
}

/// kernels_ref's `guo_hall_deletes`: whether `sub` deletes a set pixel with neighbours `n`.
/// The shader evaluates it bitwise; a unit test checks the two on all 256 neighbourhoods.
#[cfg(test)]
fn guo_hall_deletes(n: &[bool; 8], sub: Subiteration) -> bool {
    let [p2, p3, p4, p5, p6, p7, p8, p9] = *n;
    let pairs = |a: [bool; 4], b: [bool; 4]| (0..4).filter(|&i| a[i] || b[i]).count();
    let n1 = pairs([p9, p3, p5, p7], [p2, p4, p6, p8]);
    let n2 = pairs([p2, p4, p6, p8], [p3, p5, p7, p9]);
    let m = match sub {
        Subiteration::First => (p6 || p7 || !p9) && p8,
        Subiteration::Second => (p2 || p3 || !p5) && p4,
    };
    crossing_number(n) == 1 && (2..=3).contains(&n1.min(n2)) && !m
}

/// A full 2x2 block after Guo-Hall: the index of its lower-right pixel and its 4x4
/// neighbourhood (bit `dy * 4 + dx` for pixel `(x - 2 + dx, y - 2 + dy)`).
#[derive(Clone, Copy)]
struct Block {
    index: u32,
    window: u32,
}

/// kernels_ref's `remove_2x2_blocks` on the listed blocks: visits them by lower-right pixel
/// in raster order, deletes the first simple pixel of each block still full (its top-left
/// one when none is simple) and returns the deleted pixels. A block that is not full before
/// the cleanup can never become full (it only deletes), so the list holds every block the
/// CPU would touch, and the windows, with the deletions made so far, are all it reads.
fn cleanup_blocks(blocks: &mut [Block], width: usize) -> Vec<u32> {
    blocks.sort_unstable_by_key(|b| b.index);
    let width = width as i64;
    let mut deleted = HashSet::new();
    let mut out = Vec::new();
    for block in blocks.iter() {
        let (x, y) = (block.index as i64 % width, block.index as i64 / width);
        // (dx, dy) in window coordinates; a window bit is 0 outside the image.
        let set = |dx: i64, dy: i64| {
            (block.window >> (dy * 4 + dx)) & 1 == 1
                && !deleted.contains(&(((y - 2 + dy) * width + x - 2 + dx) as u32))
        };
        let corners = [(1, 1), (2, 1), (1, 2), (2, 2)];
        if !corners.iter().all(|&(dx, dy)| set(dx, dy)) {
            continue;
        }
        let simple = corners.iter().copied().find(|&(cx, cy)| {
            let n = CLOCKWISE.map(|(ox, oy)| set(cx + ox, cy + oy));
            crossing_number(&n) == 1
        });
        let (vx, vy) = simple.unwrap_or(corners[0]);
        let victim = ((y - 2 + vy) * width + x - 2 + vx) as u32;
        deleted.insert(victim);
        out.push(victim);
    }
    out
}

/// u32 words per packed row.
fn words_per_row(width: usize) -> usize {
    width.div_ceil(32)
}

/// `mask` packed 32 pixels per u32, rows padded to whole words.
fn pack(mask: &Mask) -> Vec<u32> {
    let (width, wpr) = (mask.width(), words_per_row(mask.width()));
    let mut words = vec![0u32; wpr * mask.height()];
    for (i, _) in mask.data().iter().enumerate().filter(|(_, &set)| set) {
        let (x, y) = (i % width, i / width);
        words[y * wpr + x / 32] |= 1 << (x % 32);
    }
    words
}

fn unpack(words: &[u32], width: usize, height: usize) -> Mask {
    let wpr = words_per_row(width);
    Mask::from_fn(width, height, |x, y| (words[y * wpr + x / 32] >> (x % 32)) & 1 == 1)
}

/// Every full 2x2 block of a packed mask, with its 4x4 neighbourhood.
fn blocks_of(words: &[u32], width: usize, height: usize) -> Vec<Block> {
    let wpr = words_per_row(width);
    let at = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && x < width as i64
            && y < height as i64
            && (words[y as usize * wpr + x as usize / 32] >> (x % 32)) & 1 == 1
    };
    let west = |row: usize, j: usize| {
        let left = if j > 0 { words[row * wpr + j - 1] } else { 0 };
        (words[row * wpr + j] << 1) | (left >> 31)
    };
    let mut blocks = Vec::new();
    for y in 1..height {
        for j in 0..wpr {
            // Bit k set: the block whose lower-right pixel is (32 j + k, y) is full.
            let mut full =
                words[y * wpr + j] & west(y, j) & words[(y - 1) * wpr + j] & west(y - 1, j);
            while full != 0 {
                let k = full.trailing_zeros() as usize;
                full &= full - 1;
                let (x, y) = ((32 * j + k) as i64, y as i64);
                let mut window = 0;
                for d in 0..16 {
                    window |= (at(x - 2 + d % 4, y - 2 + d / 4) as u32) << d;
                }
                blocks.push(Block { index: (y * width as i64 + x) as u32, window });
            }
        }
    }
    blocks
}

/// Checks the image size against u32 indices and the dispatch limits; returns the pixels.
fn check_size(engine: &GpuEngine, width: usize, height: usize) -> Result<usize> {
    let pixels = width
        .checked_mul(height)
        .filter(|&p| p < u32::MAX as usize)
        .ok_or_else(|| Error::limits(format!("image of {width} x {height} pixels is too large")))?;
    let per_dimension = engine.limits.max_compute_workgroups_per_dimension as usize;
    if width.div_ceil(TILE).max(height.div_ceil(TILE)) > per_dimension {
        return Err(Error::limits(format!(
            "image of {width} x {height} pixels needs more than {per_dimension} workgroups per \
             dimension"
        )));
    }
    Ok(pixels)
}

/// Thins `mask` to one-pixel-wide 8-connected curves exactly as
/// `kernels_ref::thinning::thin` does (identical pixels). Submits internally; only the
/// packed mask (1 bit per pixel) travels.
pub fn run(engine: &GpuEngine, mask: &Mask) -> Result<Mask> {
    let (width, height) = (mask.width(), mask.height());
    check_size(engine, width, height)?;
    if mask.is_empty() {
        return Ok(mask.clone());
    }
    let packed = engine.upload(&pack(mask))?;
    let words = guo_hall_rounds(engine, engine.record("thinning"), &packed, width, height)?;
    Ok(unpack(&words, width, height))
}

/// Thins the u32 mask (non-zero = set, `width * height` values) already on the device,
/// leaving it as it was; returns the result on the host and, when `device_copy`, as a new
/// u32 (0/1) mask on the device too.
///
/// Submits internally (the host decides when Guo-Hall has converged and runs the
/// cleanup): first `rec`, the caller's recording that produces `mask`, with the packing and
/// the first Guo-Hall batch appended (so the producing stage costs no extra submission),
/// then one submission per further batch of 4, 8, 16... iterations and per cleanup round
/// that deleted pixels; each waits for and reads back the counters and the packed mask.
/// Reads the caller recorded in `rec` are dropped: record none.
pub(crate) fn on_device<'e>(
    engine: &'e GpuEngine,
    mut rec: Recording<'e>,
    mask: &DeviceBuffer,
    width: usize,
    height: usize,
    device_copy: bool,
) -> Result<Thinned> {
    let pixels = check_size(engine, width, height)?;
    if mask.len() != pixels as u64 * 4 {
        return Err(Error::device(format!(
            "mask buffer has {} bytes, expected {width} x {height} u32 = {} bytes",
            mask.len(),
            pixels * 4
        )));
    }
    if pixels == 0 {
        rec.submit()?;
        let device = if device_copy { Some(engine.storage(0)?) } else { None };
        return Ok(Thinned { mask: Mask::new(width, height, false), device });
    }
    let wpr = words_per_row(width);
    let packed = engine.storage((wpr * height * 4) as u64)?;
    let pipeline = engine.pipeline(&SHADER, "pack")?;
    let params = params(width, height, 0, Subiteration::First);
    rec.dispatch(&pipeline, Some(&params), &[mask, &packed], word_groups(width, height))?;
    let words = guo_hall_rounds(engine, rec, &packed, width, height)?;
    let device = if device_copy {
        // The packed buffer holds the result: unpack it on the device, no upload.
        let out = engine.storage(pixels as u64 * 4)?;
        let mut rec = engine.record("thinning unpack");
        let pipeline = engine.pipeline(&SHADER, "unpack")?;
        let groups = [width.div_ceil(TILE) as u32, height.div_ceil(TILE) as u32, 1];
        rec.dispatch(&pipeline, Some(&params), &[&packed, &out], groups)?;
        rec.submit()?;
        Some(out)
    } else {
        None
    };
    Ok(Thinned { mask: unpack(&words, width, height), device })
}

/// Guo-Hall and cleanup rounds on the packed mask `packed` (filled once `rec` has run),
/// as the CPU's outer loop: returns the thinned packed mask, also left in `packed`.
fn guo_hall_rounds<'e>(
    engine: &'e GpuEngine,
    rec: Recording<'e>,
    packed: &DeviceBuffer,
    width: usize,
    height: usize,
) -> Result<Vec<u32>> {
    let other = engine.storage(packed.len())?;
    let mut rec = Some(rec);
    let mut batch = FIRST_BATCH;
    loop {
        let mut words = loop {
            let mut r = rec.take().unwrap_or_else(|| engine.record("thinning"));
            let counts = engine.storage((2 * batch * 4) as u64)?;
            r.clear(&counts);
            for t in 0..batch {
                let passes =
                    [(packed, &other, Subiteration::First), (&other, packed, Subiteration::Second)];
                for (k, (from, to, sub)) in passes.into_iter().enumerate() {
                    record_pass(engine, &mut r, from, to, &counts, 2 * t + k, sub, width, height)?;
                }
            }
            let reads = [r.read(&counts)?, r.read(packed)?];
            let back = r.finish()?;
            let deleted = back.u32(reads[0]);
            if deleted.chunks_exact(2).any(|iteration| iteration[0] + iteration[1] == 0) {
                break back.u32(reads[1]);
            }
            batch = (batch * 2).min(MAX_BATCH);
        };
        let mut blocks = blocks_of(&words, width, height);
        let removed = cleanup_blocks(&mut blocks, width);
        // The CPU stops once a cleanup deletes nothing (with blocks it always deletes).
        if removed.is_empty() {
            return Ok(words);
        }
        let wpr = words_per_row(width);
        for &i in &removed {
            let (x, y) = (i as usize % width, i as usize / width);
            words[y * wpr + x / 32] &= !(1 << (x % 32));
        }
        engine.queue.write_buffer(packed.raw(), 0, bytemuck::cast_slice(&words));
        engine.traffic.upload(4 * words.len());
        batch = LATER_ROUND_BATCH;
    }
}

fn params(width: usize, height: usize, pass_index: usize, sub: Subiteration) -> ThinningParams {
    ThinningParams {
        width: width as u32,
        height: height as u32,
        words_per_row: words_per_row(width) as u32,
        pass_index: pass_index as u32,
        subiteration: sub as u32,
        padding: [0; 3],
    }
}

/// One Guo-Hall subiteration from `from` into `to` (packed), counting deletions in
/// `counts[pass_index]`.
#[allow(clippy::too_many_arguments)]
fn record_pass(
    engine: &GpuEngine,
    rec: &mut Recording<'_>,
    from: &DeviceBuffer,
    to: &DeviceBuffer,
    counts: &DeviceBuffer,
    pass_index: usize,
    sub: Subiteration,
    width: usize,
    height: usize,
) -> Result<()> {
    let pipeline = engine.pipeline(&SHADER, "guo_hall_pass")?;
    let params = params(width, height, pass_index, sub);
    rec.dispatch(&pipeline, Some(&params), &[from, to, counts], word_groups(width, height))
}

/// Workgroups covering the packed words of a `width x height` image.
fn word_groups(width: usize, height: usize) -> [u32; 3] {
    [words_per_row(width).div_ceil(TILE) as u32, height.div_ceil(TILE) as u32, 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shader's bitwise rule, on one bit: must equal the CPU's rule on every
    /// neighbourhood.
    fn bitwise_deletes(n: [bool; 8], sub: Subiteration) -> bool {
        let [p2, p3, p4, p5, p6, p7, p8, p9] = n;
        let two = |a: bool, b: bool, c: bool, d: bool| {
            (a & b) | (a & c) | (a & d) | (b & c) | (b & d) | (c & d)
        };
        let t = [!p2 & (p3 | p4), !p4 & (p5 | p6), !p6 & (p7 | p8), !p8 & (p9 | p2)];
        let one = (t[0] | t[1] | t[2] | t[3]) & !two(t[0], t[1], t[2], t[3]);
        let a = [p9 | p2, p3 | p4, p5 | p6, p7 | p8];
        let b = [p2 | p3, p4 | p5, p6 | p7, p8 | p9];
        let all = a.iter().chain(&b).all(|&v| v);
        let in_range = two(a[0], a[1], a[2], a[3]) & two(b[0], b[1], b[2], b[3]) & !all;
        let m = match sub {
            Subiteration::First => (p6 | p7 | !p9) & p8,
            Subiteration::Second => (p2 | p3 | !p5) & p4,
        };
        one & in_range & !m
    }

    #[test]
    fn bitwise_rule_is_guo_hall() {
        for sub in [Subiteration::First, Subiteration::Second] {
            for n in 0..256usize {
                let neighbours: [bool; 8] = std::array::from_fn(|k| (n >> k) & 1 == 1);
                assert_eq!(
                    bitwise_deletes(neighbours, sub),
                    guo_hall_deletes(&neighbours, sub),
                    "{n}"
                );
            }
        }
    }

    #[test]
    fn packing_round_trips() {
        let m = Mask::from_fn(70, 5, |x, y| (x * 7 + y * 3) % 5 == 0);
        assert_eq!(unpack(&pack(&m), 70, 5), m);
    }
}
