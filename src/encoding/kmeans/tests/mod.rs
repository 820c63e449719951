//! Tests of the k-means codebook: bit identity with the plain algorithm ([`identity`], against
//! [`plain`]) and what the codebook does ([`behaviour`]); the test data generators shared by
//! both, and by the LLC tests.

mod behaviour;
mod identity;
mod plain;

use kernels_ref::rng::SplitMix64;

/// A standard normal sample (Box-Muller), for test data.
pub(crate) fn normal(rng: &mut SplitMix64) -> f64 {
    let u1 = 1.0 - rng.next_f64(); // (0, 1]: ln stays finite
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn random_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    (0..n * dim).map(|_| normal(&mut rng) as f32).collect()
}

/// Rows near 40 random centres with a per-row noise scale: overlapping clusters, so that
/// Lloyd runs many iterations with rows near cluster boundaries.
fn clustered_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let centres: Vec<f64> = (0..40 * dim).map(|_| 3.0 * normal(&mut rng)).collect();
    let mut data = Vec::with_capacity(n * dim);
    for _ in 0..n {
        let c = rng.below(40);
        let spread = 2.0 + 4.0 * rng.next_f64();
        for i in 0..dim {
            data.push((centres[c * dim + i] + spread * normal(&mut rng)) as f32);
        }
    }
    data
}

/// FINDDD-like rows: 208 non-negative values summing to 1, most of them zero or tiny.
fn sparse_histograms(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let mut data = Vec::with_capacity(n * 208);
    for _ in 0..n {
        let peak = rng.below(13);
        let row: Vec<f64> = (0..208)
            .map(|i| {
                let near = (i % 13usize).abs_diff(peak) <= 1;
                let v = normal(&mut rng) + if near { 1.5 } else { -0.5 };
                if v > 0.0 {
                    v * v
                } else {
                    0.0
                }
            })
            .collect();
        let total: f64 = row.iter().sum::<f64>().max(1e-300);
        data.extend(row.iter().map(|v| (v / total) as f32));
    }
    data
}

/// 208-value rows near a 24-dimensional subspace (mixtures of two of 24 sparse histograms,
/// plus a little noise), L1-normalised: what the seeding's projection is for.
fn low_rank_histograms(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let prototypes: Vec<f64> =
        (0..24 * 208).map(|_| if rng.next_f64() < 0.2 { rng.next_f64() } else { 0.0 }).collect();
    let mut data = Vec::with_capacity(n * 208);
    for _ in 0..n {
        let (a, b, w) = (rng.below(24), rng.below(24), rng.next_f64());
        let row: Vec<f64> = (0..208)
            .map(|i| {
                let mixed = w * prototypes[a * 208 + i] + (1.0 - w) * prototypes[b * 208 + i];
                (mixed + 0.01 * normal(&mut rng)).max(0.0)
            })
            .collect();
        let total: f64 = row.iter().sum::<f64>().max(1e-300);
        data.extend(row.iter().map(|v| (v / total) as f32));
    }
    data
}

/// Rows on a coarse integer grid: many exact ties between distances.
fn grid_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    (0..n * dim).map(|_| rng.below(4) as f32).collect()
}

/// Bit patterns, for comparisons that NaN or -0 cannot fool.
fn bits(values: &[f32]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}

/// Makes the distance kernels take their portable paths (which give the same bits), so that
/// tests on an AVX2 machine cover it too.
pub(crate) static PORTABLE_ONLY: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);
