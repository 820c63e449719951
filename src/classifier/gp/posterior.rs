//! R&W Algorithm 3.4: the predictive distribution of the latent values at test points and,
//! by seeded Monte Carlo, the expected class probabilities.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{get_global_parallelism, Accum, Mat, MatRef};
use kernels_ref::rng::SplitMix64;

use super::factorisation::Factorisation;
use super::laplace::softmax_rows;

/// What Algorithm 3.4 needs from training: `y − π̂` and the mode's factorisation.
#[derive(Clone)]
pub(super) struct Posterior {
    /// `y − π̂`, `n x C`.
    pub(super) residual: Mat<f64>,
    pub(super) factorisation: Factorisation,
}

impl Posterior {
    /// The posterior at the mode `latent` (`n x C`) with its factorisation.
    pub(super) fn new(
        latent: MatRef<'_, f64>,
        labels: &[usize],
        factorisation: Factorisation,
    ) -> Posterior {
        let pi = softmax_rows(latent);
        let residual = Mat::from_fn(latent.nrows(), latent.ncols(), |i, c| {
            (if labels[i] == c { 1.0 } else { 0.0 }) - pi[(i, c)]
        });
        Posterior { residual, factorisation }
    }

    /// Mean and covariance of the Gaussian approximation of `f*` at `m` test points, from
    /// their training covariances `k_star` (`n x m`) and prior variances `k_star_star`:
    /// `E[f*^c] = k*ᵀ (y^c − π̂^c)` (eq. 3.42) and
    /// `cov(f*) = diag(k(x*, x*)) − Q*ᵀ (K + W⁻¹)⁻¹ Q*` (eq. 3.43), with
    /// `(K + W⁻¹)⁻¹ = E − E R (Σ_c E_c)⁻¹ Rᵀ E` as in Algorithm 3.4, which gives
    /// `Σ_cc' = δ_cc' (k** − k*ᵀ E_c k*) + (E_c k*)ᵀ (M Mᵀ)⁻¹ (E_c' k*)`.
    ///
    /// Returns the means (`m x C`) and, per test point, the `C x C` covariance row-major.
    pub(super) fn latent_moments(
        &self,
        k_star: MatRef<'_, f64>,
        k_star_star: &[f64],
    ) -> (Mat<f64>, Vec<Vec<f64>>) {
        let par = get_global_parallelism();
        let (n, m) = k_star.shape();
        let n_classes = self.residual.ncols();
        let mut mean = Mat::<f64>::zeros(m, n_classes);
        matmul(mean.as_mut(), Accum::Replace, k_star.transpose(), self.residual.as_ref(), 1.0, par);
        // v_c = M⁻¹ E_c k*, so that (E_c k*)ᵀ (M Mᵀ)⁻¹ (E_c' k*) = v_cᵀ v_c'.
        let mut v = Vec::with_capacity(n_classes);
        let mut quad = Vec::with_capacity(n_classes);
        for c in 0..n_classes {
            let (mut b, quad_c) = self.factorisation.e_times(c, k_star, par);
            solve_lower_triangular_in_place(self.factorisation.m_lower.as_ref(), b.as_mut(), par);
            v.push(b);
            quad.push(quad_c);
        }
        let covariances = (0..m)
            .map(|j| {
                let mut cov = vec![0.0; n_classes * n_classes];
                for c in 0..n_classes {
                    for d in 0..=c {
                        let vv: f64 = (0..n).map(|i| v[c][(i, j)] * v[d][(i, j)]).sum();
                        cov[c * n_classes + d] = vv;
                        cov[d * n_classes + c] = vv;
                    }
                    cov[c * n_classes + c] += k_star_star[j] - quad[c][j];
                }
                cov
            })
            .collect();
        (mean, covariances)
    }
}

/// The sampling loop of Algorithm 3.4: `E[softmax(f*)]` for `f* ~ N(mean, cov)` by Monte Carlo with
/// `pairs` antithetic pairs `mean ± L z` (`L Lᵀ = cov`, `z` standard normal from a generator
/// seeded with `seed`, so the same input always gets the same probabilities). Antithetic
/// pairs cancel the odd-order terms of the sampling error at no cost. Each sample's softmax
/// sums to 1, so the estimate does too.
pub(super) fn expected_softmax(mean: &[f64], cov: &[f64], pairs: usize, seed: u64) -> Vec<f64> {
    let n_classes = mean.len();
    let l = semidefinite_cholesky(cov, n_classes);
    let mut rng = SplitMix64::new(seed);
    let mut normals = StandardNormal::default();
    let mut z = vec![0.0; n_classes];
    let mut sample = vec![0.0; n_classes];
    let mut total = vec![0.0; n_classes];
    for _ in 0..pairs {
        for zc in z.iter_mut() {
            *zc = normals.next(&mut rng);
        }
        for sign in [1.0, -1.0] {
            for c in 0..n_classes {
                let lz: f64 = (0..=c).map(|d| l[c * n_classes + d] * z[d]).sum();
                sample[c] = mean[c] + sign * lz;
            }
            let max = sample.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut norm = 0.0;
            for s in sample.iter_mut() {
                *s = (*s - max).exp();
                norm += *s;
            }
            for (t, s) in total.iter_mut().zip(&sample) {
                *t += s / norm;
            }
        }
    }
    let scale = 1.0 / (2 * pairs) as f64;
    total.iter().map(|t| t * scale).collect()
}

/// Lower Cholesky factor (row-major) of a positive semi-definite `n x n` matrix; pivots that
/// rounding leaves at or below zero give zero columns (a degenerate direction) instead of
/// NaN.
fn semidefinite_cholesky(a: &[f64], n: usize) -> Vec<f64> {
    let scale = (0..n).map(|i| a[i * n + i].abs()).fold(0.0, f64::max);
    let floor = 1e-14 * scale;
    let mut l = vec![0.0; n * n];
    for j in 0..n {
        let pivot = a[j * n + j] - (0..j).map(|k| l[j * n + k] * l[j * n + k]).sum::<f64>();
        if pivot <= floor {
            continue;
        }
        let d = pivot.sqrt();
        l[j * n + j] = d;
        for i in j + 1..n {
            let s = a[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            l[i * n + j] = s / d;
        }
    }
    l
}

/// Standard normal draws by the Box-Muller transform, two per pair of uniforms.
#[derive(Default)]
struct StandardNormal {
    spare: Option<f64>,
}

impl StandardNormal {
    fn next(&mut self, rng: &mut SplitMix64) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // 1 − u lies in (0, 1], so the logarithm is finite.
        let radius = (-2.0 * (1.0 - rng.next_f64()).ln()).sqrt();
        let angle = std::f64::consts::TAU * rng.next_f64();
        self.spare = Some(radius * angle.sin());
        radius * angle.cos()
    }
}
