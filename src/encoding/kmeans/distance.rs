//! Squared distances, bit for bit those of [`squared_distance`] however they are computed:
//! one pair at a time, several pairs interleaved ([`pair_distances`]), or one row against
//! blocks of [`GROUP`] atoms ([`block_distances`]), with 256-bit vectors where the CPU has
//! AVX2 (detected at run time) and a portable path otherwise.

#[cfg(doc)]
use super::groups::AtomLayout;

/// Squared Euclidean distance, accumulated in 8 lanes so that it vectorises; the same
/// function everywhere, so every caller sees the same value for the same pair.
pub(crate) fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    const LANES: usize = 8;
    let mut lanes = [0f32; LANES];
    let (a_blocks, b_blocks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 =
        a_blocks.remainder().iter().zip(b_blocks.remainder()).map(|(x, y)| (x - y) * (x - y)).sum();
    for (a_block, b_block) in a_blocks.zip(b_blocks) {
        for lane in 0..LANES {
            let d = a_block[lane] - b_block[lane];
            lanes[lane] += d * d;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// The nearest row of `atoms` to `x` and its squared distance (ties to the lowest index).
pub(crate) fn nearest_atom(atoms: &[f32], dim: usize, x: &[f32]) -> (usize, f32) {
    let mut best = (0, f32::INFINITY);
    for (j, atom) in atoms.chunks_exact(dim).enumerate() {
        let d = squared_distance(atom, x);
        if d < best.1 {
            best = (j, d);
        }
    }
    best
}

/// Atoms per block of [`AtomLayout`] (one 256-bit vector of f32).
pub(super) const GROUP: usize = 8;

/// Most pairs [`pair_distances`] computes at once.
pub(super) const PAIRS: usize = 8;

/// Whether the AVX2 kernels run: the CPU has AVX2 (and, in tests, `PORTABLE_ONLY` is not set).
#[cfg(target_arch = "x86_64")]
#[inline]
fn avx2() -> bool {
    #[cfg(test)]
    if super::tests::PORTABLE_ONLY.load(std::sync::atomic::Ordering::Relaxed) {
        return false;
    }
    std::arch::is_x86_feature_detected!("avx2")
}

/// `out[p] = squared_distance(pairs[p].0, pairs[p].1)` for up to [`PAIRS`] pairs of equal-length
/// rows, bit for bit: the pairs go through the same operations in the same order as
/// [`squared_distance`] (8 lane sums over the blocks of 8 values, the lanes added in order,
/// then the tail's sum), only interleaved, so that one pair's chain of additions does not wait
/// for the previous one. Uses 256-bit vectors where the CPU has AVX2.
pub(super) fn pair_distances(pairs: &[(&[f32], &[f32])], out: &mut [f32]) {
    debug_assert!(pairs.len() <= PAIRS && out.len() >= pairs.len());
    #[cfg(target_arch = "x86_64")]
    {
        if avx2() {
            // SAFETY: the CPU has AVX2, as `avx2` checked.
            unsafe { pair_distances_avx2(pairs, out) };
            return;
        }
    }
    for (&(a, b), out) in pairs.iter().zip(out) {
        *out = squared_distance(a, b);
    }
}

/// [`pair_distances`] with AVX2: one 8-wide vector per pair holds its 8 lane sums.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pair_distances_avx2(pairs: &[(&[f32], &[f32])], out: &mut [f32]) {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps, _mm256_storeu_ps,
        _mm256_sub_ps,
    };
    const LANES: usize = 8;
    let Some(&(first, _)) = pairs.first() else { return };
    let dim = first.len();
    let full = dim - dim % LANES;
    for &(a, b) in pairs {
        assert!(a.len() == dim && b.len() == dim, "pairs of rows of one length");
    }
    let mut lanes: [__m256; PAIRS] = [_mm256_setzero_ps(); PAIRS];
    for start in (0..full).step_by(LANES) {
        for (sum, &(a, b)) in lanes.iter_mut().zip(pairs) {
            // SAFETY: start + 8 <= full <= dim, the length of both rows; AVX2 is enabled.
            let d = _mm256_sub_ps(
                _mm256_loadu_ps(a.as_ptr().add(start)),
                _mm256_loadu_ps(b.as_ptr().add(start)),
            );
            *sum = _mm256_add_ps(*sum, _mm256_mul_ps(d, d));
        }
    }
    for ((sum, &(a, b)), out) in lanes.iter().zip(pairs).zip(out) {
        let mut values = [0f32; LANES];
        _mm256_storeu_ps(values.as_mut_ptr(), *sum);
        // As `squared_distance`: the lanes folded in order (from -0.0, which leaves the
        // first, non-negative, lane as it is), then the tail's sum, itself folded in order.
        let tail: f32 = a[full..].iter().zip(&b[full..]).map(|(x, y)| (x - y) * (x - y)).sum();
        *out = values.iter().sum::<f32>() + tail;
    }
}

/// [`squared_distance`] from `x` to every atom of consecutive blocks of [`GROUP`] atoms laid
/// out as in [`AtomLayout`] (`blocks.len()` a multiple of `GROUP * x.len()`), into `out`
/// (`GROUP` values a block): bit-identical to `squared_distance(atom, x)`, as each atom's
/// value comes from the same operations in the same order (8 lane sums over the blocks of 8
/// values, the lanes added in order, then the tail's sum). Uses 256-bit vectors where the
/// CPU has them (the same IEEE operations, only more atoms at once).
pub(super) fn block_distances(blocks: &[f32], x: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if avx2() {
            // SAFETY: the CPU has AVX2, as `avx2` checked.
            unsafe { block_distances_avx2(blocks, x, out) };
            return;
        }
    }
    block_distances_portable(blocks, x, out);
}

/// [`block_distances`] with AVX2: one 8-wide vector per lane sum, each vector lane doing for
/// its atom exactly what [`lane_distances`] does (IEEE single-precision subtraction,
/// multiplication and addition, no fused operations).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn block_distances_avx2(blocks: &[f32], x: &[f32], out: &mut [f32]) {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_set1_ps, _mm256_setzero_ps,
        _mm256_storeu_ps, _mm256_sub_ps,
    };
    const LANES: usize = 8;
    const _: () = assert!(GROUP == 8);
    let dim = x.len();
    let full = dim - dim % LANES;
    for (block, out) in blocks.chunks_exact(GROUP * dim).zip(out.chunks_exact_mut(GROUP)) {
        let (values, xs) = (block.as_ptr(), x.as_ptr());
        // Values i of the block's atoms, and their squared differences with x[i].
        let term = |i: usize| {
            debug_assert!(i < dim);
            // SAFETY: i < dim, so the 8 values at i * GROUP lie in `block` (GROUP * dim long)
            // and x[i] in `x`; AVX2 is enabled.
            let d =
                _mm256_sub_ps(_mm256_loadu_ps(values.add(i * GROUP)), _mm256_set1_ps(*xs.add(i)));
            _mm256_mul_ps(d, d)
        };
        let mut lanes: [__m256; LANES] = [_mm256_setzero_ps(); LANES];
        for start in (0..full).step_by(LANES) {
            for (lane, sum) in lanes.iter_mut().enumerate() {
                *sum = _mm256_add_ps(*sum, term(start + lane));
            }
        }
        let mut total = lanes[0];
        for &lane in &lanes[1..] {
            total = _mm256_add_ps(total, lane);
        }
        let mut tail = _mm256_set1_ps(-0.0);
        for i in full..dim {
            tail = _mm256_add_ps(tail, term(i));
        }
        let out: &mut [f32; GROUP] = out.try_into().unwrap();
        _mm256_storeu_ps(out.as_mut_ptr(), _mm256_add_ps(total, tail));
    }
}

/// [`block_distances`] for any CPU: each block in two halves of 4 atoms (one 128-bit vector
/// per lane sum).
pub(super) fn block_distances_portable(blocks: &[f32], x: &[f32], out: &mut [f32]) {
    const HALF: usize = GROUP / 2;
    for (block, out) in blocks.chunks_exact(GROUP * x.len()).zip(out.chunks_exact_mut(GROUP)) {
        let (low, high) = out.split_at_mut(HALF);
        low.copy_from_slice(&lane_distances::<HALF>(block, x, 0));
        high.copy_from_slice(&lane_distances::<HALF>(block, x, HALF));
    }
}

/// The distances from `x` to atoms `offset..offset + W` of one block of [`GROUP`] atoms.
#[inline(always)]
fn lane_distances<const W: usize>(block: &[f32], x: &[f32], offset: usize) -> [f32; W] {
    const LANES: usize = 8;
    let full = x.len() - x.len() % LANES;
    let (x_blocks, x_tail) = x.split_at(full);
    let (blocks, tail_values) = block.split_at(full * GROUP);
    let mut lanes = [[0f32; W]; LANES];
    for (xs, block) in x_blocks.chunks_exact(LANES).zip(blocks.chunks_exact(LANES * GROUP)) {
        for lane in 0..LANES {
            let column = &block[lane * GROUP + offset..][..W];
            for g in 0..W {
                let d = column[g] - xs[lane];
                lanes[lane][g] += d * d;
            }
        }
    }
    // `lanes.iter().sum()` folds from -0.0, and -0.0 + l = l for the l >= +0 here.
    let mut total = lanes[0];
    for lane in &lanes[1..] {
        for g in 0..W {
            total[g] += lane[g];
        }
    }
    let mut tail = [-0.0f32; W];
    for (&xi, column) in x_tail.iter().zip(tail_values.chunks_exact(GROUP)) {
        for g in 0..W {
            let d = column[offset + g] - xi;
            tail[g] += d * d;
        }
    }
    for g in 0..W {
        total[g] += tail[g];
    }
    total
}
