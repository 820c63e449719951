//! What the stages share on the host side: the device layout of masks and class maps, size
//! checks of device buffers, and f32 thresholds that decide exactly as the CPU's f64 ones.

use super::buffers::DeviceBuffer;
use crate::error::{Error, Result};
use kernels_ref::grid::Mask;

/// A device buffer must hold exactly `pixels` u32 / f32.
pub(crate) fn check_buffer(name: &str, buffer: &DeviceBuffer, pixels: usize) -> Result<()> {
    if pixels >= u32::MAX as usize {
        return Err(Error::limits(format!("image of {pixels} pixels is too large")));
    }
    if buffer.len() != pixels as u64 * 4 {
        return Err(Error::device(format!(
            "{name} buffer has {} bytes, expected {pixels} pixels x 4 bytes",
            buffer.len()
        )));
    }
    Ok(())
}

/// Masks and class maps as the device stores them: one u32 per pixel.
pub(crate) fn to_words<T: Copy>(values: &[T]) -> Vec<u32>
where
    u32: From<T>,
{
    values.iter().map(|&v| u32::from(v)).collect()
}

/// A device mask read back (non-zero = set).
pub(crate) fn mask_from_words(width: usize, height: usize, words: &[u32]) -> Mask {
    Mask::from_vec(width, height, words.iter().map(|&v| v != 0).collect())
}

/// The largest f32 `t` with `t <= bound`: for every f32 `v`, `v > t <=> (v as f64) > bound`
/// (if `v > t` then `v` is at least the next f32 after `t`, which exceeds `bound`). The GPU's
/// f32 comparison then decides exactly as the CPU's f64 one.
pub(crate) fn f32_floor_bound(bound: f64) -> f32 {
    let nearest = bound as f32;
    if (nearest as f64) <= bound {
        return nearest;
    }
    // The next f32 down (nearest is above a finite bound, so it is not -inf or NaN).
    let bits = nearest.to_bits();
    if nearest == 0.0 {
        -f32::from_bits(1)
    } else if nearest > 0.0 {
        f32::from_bits(bits - 1)
    } else {
        f32::from_bits(bits + 1)
    }
}

/// The f32 `t` with `k < t <=> (k as f64) < bound` for every f32 `k >= 0`: `bound` rounded
/// up to the next f32, so the GPU's f32 comparison decides as the CPU's f64 one.
pub(crate) fn f32_strict_bound(bound: f64) -> f32 {
    let nearest = bound as f32;
    if (nearest as f64) < bound {
        f32::from_bits(nearest.to_bits() + 1)
    } else {
        nearest
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_bound_decides_like_f64() {
        for bound in [0.0, 1e-2, 1e-3, 0.5, 3.0e-7, 1.0 / 3.0] {
            let t = f32_strict_bound(bound);
            assert!(t as f64 >= bound);
            // The f32 just below t is below the bound: no f32 k decides differently.
            if t > 0.0 {
                let below = f32::from_bits(t.to_bits() - 1);
                assert!((below as f64) < bound, "{bound}");
            }
        }
    }
}
