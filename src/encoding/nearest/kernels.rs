//! The screening passes over a block's dot products: plain loops over lanes of 8 that the
//! compiler vectorises, compiled once more for AVX-512 and for AVX2 (the same IEEE
//! operations in the same order, so the same values; only more of them at once).

use super::bound::ScreenBound;

/// Atoms per lane group; tables are padded to a multiple of it.
pub(super) const LANES: usize = 8;

/// A block of rows' products with the atoms and what screening needs to know about both.
pub(super) struct Block<'a> {
    pub bound: &'a ScreenBound,
    /// Per atom (padded with +inf), its part of the lower bound.
    pub atom_low: &'a [f64],
    /// Per atom (padded with +inf), its part of the upper bound.
    pub atom_high: &'a [f64],
    /// Per row, `atom_low.len()` dot products (padding: 0).
    pub dots: &'a [f32],
    /// Per row, |x|^2.
    pub row_norms: &'a [f64],
}

/// Candidates of a block, row after row: row r's are `atoms[ends[r - 1]..ends[r]]`,
/// ascending.
#[derive(Default)]
pub(super) struct Candidates {
    pub atoms: Vec<u32>,
    pub ends: Vec<usize>,
}

impl Candidates {
    pub(super) fn row(&self, r: usize) -> &[u32] {
        let start = if r == 0 { 0 } else { self.ends[r - 1] };
        &self.atoms[start..self.ends[r]]
    }
}

/// For each row, the atoms j with lo_j <= min_i hi_i (the nearest atom's candidates).
pub(super) fn nearest_candidates(block: &Block, out: &mut Candidates) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, as just checked.
            return unsafe { nearest_avx512(block, out) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, as just checked.
            return unsafe { nearest_avx2(block, out) };
        }
    }
    nearest_body(block, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn nearest_avx512(block: &Block, out: &mut Candidates) {
    nearest_body(block, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn nearest_avx2(block: &Block, out: &mut Candidates) {
    nearest_body(block, out);
}

#[inline(always)]
fn nearest_body(block: &Block, out: &mut Candidates) {
    let bound = block.bound;
    let stride = block.atom_low.len();
    for (dots, &row_norm) in block.dots.chunks_exact(stride).zip(block.row_norms) {
        let (row_low, row_high) = bound.row_terms(row_norm);
        // min_j hi_j = min_j (atom part_j + row part): adding the row part (rounded, a
        // monotone operation) after the minimum gives the same value.
        let mut least = [f64::INFINITY; LANES];
        for (dots, highs) in dots.chunks_exact(LANES).zip(block.atom_high.chunks_exact(LANES)) {
            let (dots, highs): (&[f32; LANES], &[f64; LANES]) =
                (dots.try_into().unwrap(), highs.try_into().unwrap());
            for lane in 0..LANES {
                let high = bound.high(highs[lane], dots[lane]);
                least[lane] = if high < least[lane] { high } else { least[lane] };
            }
        }
        let least = least.iter().fold(f64::INFINITY, |m, &v| if v < m { v } else { m });
        let threshold = least + row_high;
        push_at_most(
            dots,
            block.atom_low,
            |low, dot| bound.low(low, dot) + row_low,
            threshold,
            out,
        );
    }
}

/// For each row, the atoms j with L_j <= T, where L_j = scale_j lo_j, U_j = scale_j hi_j
/// and T is the k-th smallest U_j (the k smallest keys' candidates). `scales` is padded
/// like the atoms (with 1); `lower` and `upper` are scratch of the padded length.
pub(super) fn k_smallest_candidates(
    block: &Block,
    scales: &[f64],
    k: usize,
    scratch: &mut [Vec<f64>; 3],
    out: &mut Candidates,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, as just checked.
            return unsafe { k_smallest_avx512(block, scales, k, scratch, out) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, as just checked.
            return unsafe { k_smallest_avx2(block, scales, k, scratch, out) };
        }
    }
    k_smallest_body(block, scales, k, scratch, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn k_smallest_avx512(
    block: &Block,
    scales: &[f64],
    k: usize,
    scratch: &mut [Vec<f64>; 3],
    out: &mut Candidates,
) {
    k_smallest_body(block, scales, k, scratch, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn k_smallest_avx2(
    block: &Block,
    scales: &[f64],
    k: usize,
    scratch: &mut [Vec<f64>; 3],
    out: &mut Candidates,
) {
    k_smallest_body(block, scales, k, scratch, out);
}

#[inline(always)]
fn k_smallest_body(
    block: &Block,
    scales: &[f64],
    k: usize,
    scratch: &mut [Vec<f64>; 3],
    out: &mut Candidates,
) {
    let bound = block.bound;
    let stride = block.atom_low.len();
    let [scaled_low, upper, few] = scratch;
    scaled_low.resize(stride, 0.0);
    upper.resize(stride, 0.0);
    for (dots, &row_norm) in block.dots.chunks_exact(stride).zip(block.row_norms) {
        let (row_low, row_high) = bound.row_terms(row_norm);
        let dots = &dots[..stride];
        let (lows, highs, scales) =
            (&block.atom_low[..stride], &block.atom_high[..stride], &scales[..stride]);
        let (scaled_low, upper) = (&mut scaled_low[..stride], &mut upper[..stride]);
        for j in 0..stride {
            scaled_low[j] = scales[j] * (bound.low(lows[j], dots[j]) + row_low);
            upper[j] = scales[j] * (bound.high(highs[j], dots[j]) + row_high);
        }
        let kth = if k <= LANES {
            // The lane minima are the upper bounds of LANES distinct atoms (or +inf for
            // lanes of padding alone, fewer than LANES - k as k <= K): their k-th smallest,
            // tau, is at least the k-th smallest of all, which is then the k-th smallest of
            // the few upper bounds <= tau.
            let mut least = [f64::INFINITY; LANES];
            for group in upper.chunks_exact(LANES) {
                let group: &[f64; LANES] = group.try_into().unwrap();
                for lane in 0..LANES {
                    least[lane] = if group[lane] < least[lane] { group[lane] } else { least[lane] };
                }
            }
            least.sort_unstable_by(f64::total_cmp);
            let tau = least[k - 1];
            few.clear();
            for group in upper.chunks_exact(LANES) {
                let group: &[f64; LANES] = group.try_into().unwrap();
                let mut below = false;
                for &u in group {
                    below |= u <= tau;
                }
                if below {
                    few.extend(group.iter().filter(|&&u| u <= tau));
                }
            }
            few.sort_unstable_by(f64::total_cmp);
            few[k - 1]
        } else {
            // The k smallest upper bounds, ascending, by insertion.
            few.clear();
            few.resize(k, f64::INFINITY);
            for &u in upper.iter() {
                if u < few[k - 1] {
                    let at = few.partition_point(|&v| v <= u);
                    few.insert(at, u);
                    few.truncate(k);
                }
            }
            few[k - 1]
        };
        push_at_most(dots, scaled_low, |low, _| low, kth, out);
    }
}

/// Appends to `out` the atoms j with `value(per_atom[j], dots[j]) <= threshold` (ascending)
/// and closes the row.
#[inline(always)]
fn push_at_most(
    dots: &[f32],
    per_atom: &[f64],
    value: impl Fn(f64, f32) -> f64,
    threshold: f64,
    out: &mut Candidates,
) {
    for (group, (dots, per_atom)) in
        dots.chunks_exact(LANES).zip(per_atom.chunks_exact(LANES)).enumerate()
    {
        let (dots, per_atom): (&[f32; LANES], &[f64; LANES]) =
            (dots.try_into().unwrap(), per_atom.try_into().unwrap());
        let mut hits = [false; LANES];
        for lane in 0..LANES {
            hits[lane] = value(per_atom[lane], dots[lane]) <= threshold;
        }
        if hits.contains(&true) {
            for (lane, &hit) in hits.iter().enumerate() {
                if hit {
                    out.atoms.push((group * LANES + lane) as u32);
                }
            }
        }
    }
    out.ends.push(out.atoms.len());
}
