//! Weighted locality-constrained linear coding (LLC) of BSP descriptors, with sum pooling.
//!
//! Per descriptor x (approximated LLC, Wang et al. CVPR 2010, as in the paper notes):
//!
//! 1. choose the k (default 5) atoms with the smallest locality key (the Euclidean distance,
//!    possibly scaled by the atom weights, see [`AtomWeighting`]);
//! 2. z = B_idx - x (k rows), C = z z^T, C += I * beta * trace(C) (beta = 1e-4);
//! 3. solve C w = 1 and divide w by sum(w), so the code sums to one.
//!
//! A frame's code is the sum of its descriptors' codes (K values, zero outside each
//! descriptor's k atoms), divided by its L2 norm. A frame with no descriptors encodes as all
//! zeros, which no frame with descriptors can produce (each code sums to one, so the pooled
//! sum of n codes sums to n).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::kmeans::{check_descriptors, Codebook, CHUNK_ROWS};
use super::nearest::{k_smallest_scan, AtomTable};
use crate::error::{Error, Result};

/// Atoms per code (paper III-D-2, footnote: "a k value of 5 works well in practice").
pub const DEFAULT_NEIGHBOURS: usize = 5;
/// Regularisation of the local covariance, relative to its trace (Wang et al.'s code).
pub const DEFAULT_BETA: f64 = 1e-4;
/// Slope of the atom-weight sigmoid in the paper ("sigma is set to 0.5*10^-2").
pub const PAPER_SIGMA: f64 = 0.5e-2;
/// Slope of the atom-weight sigmoid in the authors' MATLAB code.
pub const AUTHORS_CODE_SIGMA: f64 = 0.0005;

/// How the atom weights w_j = sigmoid(sigma (n_j - N/K)) ([`atom_weights`]) enter the code.
///
/// In every variant the weights only decide *which* k atoms code a descriptor; the
/// coefficients then come from the same unweighted solve. The choice ranks atoms by a key
/// `s_j * d_j^2` (d_j the Euclidean distance from x to atom j); a factor common to all atoms
/// cannot change the ranking, so weight normalisations (L1, times K) make no difference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum AtomWeighting {
    /// Plain approximated LLC: the k atoms nearest in Euclidean distance.
    None,
    /// The paper's weighting. Section III-D-2 modifies the LLC objective to
    ///
    /// `min_C sum_i ||x_i - c_i B||^2 + lambda ||d_i ⊙ w ⊙ c_i||^2, s.t. c_i 1 = 1, w 1 = 1`
    ///
    /// with d_i the Euclidean distances from x_i to the atoms: the weights multiply LLC's
    /// locality adaptor, so an atom's penalty grows with `d_ij * w_j` and, at equal
    /// distance, a smaller (by the paper's assumption "more distinctive") cluster is
    /// preferred; `w 1 = 1` normalises the weights to sum to one. The paper then uses LLC's
    /// approximation ("LLC retrieves a very small number k of codebook atoms which are
    /// relevant to the matched descriptor"), in which the locality term is replaced by
    /// restricting the code to the k atoms with the smallest locality adaptor, followed by
    /// the constrained least squares on them. So we choose the k atoms with the smallest
    /// weighted adaptor `w_j * d_j` (distance, not squared distance; key `w_j^2 d_j^2`), and
    /// solve as in plain LLC. The analytic solution of the full objective would also put
    /// `lambda diag(d ⊙ w)^2` into the solve, but the paper gives no lambda and describes
    /// the approximated coder, so the weights do not enter the coefficients.
    ///
    /// The sigmoid acts on absolute counts, so its strength depends on the sample size:
    /// with the paper's N = 1e5, K = 256 (N/K = 390) and sigma = 0.5e-2, an atom of 100
    /// descriptors gets w = 0.19 and one of 800 w = 0.89, i.e. the small one wins at up to
    /// 4.7 times the distance. On synthetic mixtures this keeps a descriptor's nearest atom
    /// among its 5 for only about one descriptor in six and concentrates the pooled codes
    /// on the smallest clusters; compare against [`AtomWeighting::None`] when evaluating.
    Paper {
        /// Sigmoid slope (paper: [`PAPER_SIGMA`]); finite and >= 0 (0: all weights 0.5,
        /// i.e. plain LLC).
        sigma: f64,
    },
    /// What the authors' MATLAB code does: weights L1-normalised then times K, multiplying
    /// the *squared* distances before taking the k smallest (key `w_j d_j^2`). Compared with
    /// [`AtomWeighting::Paper`] the weights count half as much (`w d^2` rather than
    /// `(w d)^2`), and the code's sigma ([`AUTHORS_CODE_SIGMA`]) is ten times smaller.
    AuthorsCode {
        /// Sigmoid slope (authors' code: [`AUTHORS_CODE_SIGMA`]); finite and >= 0.
        sigma: f64,
    },
}

/// The default follows the paper (the project's rule: defaults follow the paper unless the
/// notes say otherwise): its text puts the weights into the locality term of the objective
/// and sets sigma = 0.5e-2.
impl Default for AtomWeighting {
    fn default() -> Self {
        AtomWeighting::Paper { sigma: PAPER_SIGMA }
    }
}

impl AtomWeighting {
    /// Per-atom factors s_j of the ranking key `s_j * d_j^2`, scaled so that the largest is
    /// 1 (ranking-neutral; it keeps the keys away from underflow).
    /// The GPU twin (src/gpu/llc.rs) ranks with these same values, rounded to f32.
    pub(crate) fn selection_scales(&self, populations: &[u64]) -> Vec<f64> {
        let scales: Vec<f64> = match *self {
            AtomWeighting::None => vec![1.0; populations.len()],
            AtomWeighting::Paper { sigma } => {
                atom_weights(populations, sigma).iter().map(|w| w * w).collect()
            }
            AtomWeighting::AuthorsCode { sigma } => atom_weights(populations, sigma),
        };
        let largest = scales.iter().copied().fold(0.0, f64::max);
        scales.iter().map(|s| s / largest).collect()
    }
}

/// The paper's atom weights w_j = 1 / (1 + exp(-sigma (n_j - N/K))), with n_j the
/// population of atom j, N the sum of the populations and K their number (unnormalised).
pub fn atom_weights(populations: &[u64], sigma: f64) -> Vec<f64> {
    let total: u64 = populations.iter().sum();
    let mean = total as f64 / populations.len() as f64;
    populations.iter().map(|&n| 1.0 / (1.0 + (-sigma * (n as f64 - mean)).exp())).collect()
}

/// LLC parameters as given, before validation.
///
/// ```
/// use clothsort::encoding::{AtomWeighting, LlcParams};
/// let params = LlcParams::new().neighbours(5).beta(1e-4).weighting(AtomWeighting::None);
/// assert!(params.check().is_ok());
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LlcParams {
    neighbours: usize,
    beta: f64,
    weighting: AtomWeighting,
}

impl Default for LlcParams {
    fn default() -> Self {
        LlcParams::new()
    }
}

impl LlcParams {
    /// k = 5, beta = 1e-4, the paper's weighting with sigma = 0.5e-2.
    pub fn new() -> Self {
        LlcParams {
            neighbours: DEFAULT_NEIGHBOURS,
            beta: DEFAULT_BETA,
            weighting: AtomWeighting::default(),
        }
    }

    /// Atoms per code, k >= 1 (and at most the codebook size, checked when encoding).
    pub fn neighbours(mut self, k: usize) -> Self {
        self.neighbours = k;
        self
    }

    /// Regularisation C += I * beta * trace(C); finite and > 0, so that C is invertible
    /// even when x lies in the affine span of its atoms.
    pub fn beta(mut self, beta: f64) -> Self {
        self.beta = beta;
        self
    }

    /// How atom weights choose the atoms.
    pub fn weighting(mut self, weighting: AtomWeighting) -> Self {
        self.weighting = weighting;
        self
    }

    /// Validates the parameters once.
    pub fn check(self) -> Result<CheckedLlcParams> {
        if self.neighbours == 0 {
            return Err(Error::parameter("LLC: neighbours is 0, must be >= 1"));
        }
        if !(self.beta.is_finite() && self.beta > 0.0) {
            return Err(Error::parameter(format!(
                "LLC: beta is {}, must be finite and > 0",
                self.beta
            )));
        }
        if let AtomWeighting::Paper { sigma } | AtomWeighting::AuthorsCode { sigma } =
            self.weighting
        {
            if !(sigma.is_finite() && sigma >= 0.0) {
                return Err(Error::parameter(format!(
                    "LLC: atom-weight sigma is {sigma}, must be finite and >= 0"
                )));
            }
        }
        Ok(CheckedLlcParams(self))
    }
}

/// Validated LLC parameters, made by [`LlcParams::check`].
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedLlcParams(LlcParams);

impl CheckedLlcParams {
    /// Atoms per code.
    pub fn neighbours(&self) -> usize {
        self.0.neighbours
    }
    /// Covariance regularisation relative to its trace.
    pub fn beta(&self) -> f64 {
        self.0.beta
    }
    /// How atom weights choose the atoms.
    pub fn weighting(&self) -> AtomWeighting {
        self.0.weighting
    }
}

/// The LLC code of one descriptor: its k atoms (by increasing locality key, ties to the
/// lower index) and their coefficients, which sum to one.
#[derive(Clone, Debug, PartialEq)]
pub struct LlcCode {
    /// Indices of the chosen atoms.
    pub atoms: Vec<usize>,
    /// Coefficient of each chosen atom.
    pub coefficients: Vec<f64>,
}

/// The LLC code of one descriptor `x` (length `codebook.dim()`).
///
/// Errors: [`Error::Parameter`] when k exceeds the codebook size; [`Error::Input`] when `x`
/// has the wrong length or a NaN or infinite value.
pub fn llc_code(params: &CheckedLlcParams, codebook: &Codebook, x: &[f32]) -> Result<LlcCode> {
    check_neighbours(params, codebook)?;
    if x.len() != codebook.dim() {
        return Err(Error::input(format!(
            "LLC: descriptor has {} values, the codebook's dimension is {}",
            x.len(),
            codebook.dim()
        )));
    }
    check_descriptors(x, codebook.dim(), "LLC")?;
    let scales = params.weighting().selection_scales(codebook.populations());
    Ok(code_one(params, codebook, &scales, x))
}

/// Encodes a frame's descriptors (row-major, `codebook.dim()` values each): sum of the LLC
/// codes, L2-normalised; K values. No descriptors: all zeros.
///
/// The codes are computed in parallel and summed per fixed block of rows, in f64, blocks in
/// order: the result does not depend on the thread count.
///
/// Errors: as [`llc_code`], and [`Error::Input`] when the length is not a multiple of dim.
///
/// ```
/// use clothsort::encoding::{llc_encode, Codebook, LlcParams};
/// // Four atoms on the corners of a unit square; 2 descriptors.
/// let atoms = vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
/// let codebook = Codebook::new(2, atoms, vec![10, 10, 10, 10])?;
/// let params = LlcParams::new().neighbours(3).check()?;
/// let code = llc_encode(&params, &codebook, &[0.1, 0.1, 0.9, 0.8])?;
/// assert_eq!(code.len(), 4);
/// let norm: f32 = code.iter().map(|c| c * c).sum::<f32>().sqrt();
/// assert!((norm - 1.0).abs() < 1e-6);
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn llc_encode(
    params: &CheckedLlcParams,
    codebook: &Codebook,
    descriptors: &[f32],
) -> Result<Vec<f32>> {
    check_neighbours(params, codebook)?;
    let dim = codebook.dim();
    check_descriptors(descriptors, dim, "LLC")?;
    Ok(encode_on(params, codebook, &AtomTable::new(codebook.atoms(), dim), descriptors))
}

/// [`llc_encode`] of valid descriptors, the atoms chosen with `table` (the codebook's).
fn encode_on(
    params: &CheckedLlcParams,
    codebook: &Codebook,
    table: &AtomTable,
    descriptors: &[f32],
) -> Vec<f32> {
    let (dim, k_atoms, k) = (codebook.dim(), codebook.k(), params.neighbours());
    let scales = params.weighting().selection_scales(codebook.populations());
    let chosen = table.k_smallest_keys(descriptors, &scales, k);
    let partial_sums: Vec<Vec<f64>> = descriptors
        .par_chunks(CHUNK_ROWS * dim)
        .zip(chosen.par_chunks(CHUNK_ROWS * k))
        .map(|(rows, chosen)| {
            let mut sum = vec![0f64; k_atoms];
            for (x, atoms) in rows.chunks_exact(dim).zip(chosen.chunks_exact(k)) {
                let coefficients = solve_coefficients(codebook, atoms, x, params.beta());
                for (&j, &c) in atoms.iter().zip(&coefficients) {
                    sum[j] += c;
                }
            }
            sum
        })
        .collect();
    let mut pooled = vec![0f64; k_atoms];
    for partial in &partial_sums {
        for (p, s) in pooled.iter_mut().zip(partial) {
            *p += s;
        }
    }
    let norm = pooled.iter().map(|p| p * p).sum::<f64>().sqrt();
    let scale = if norm > 0.0 { 1.0 / norm } else { 0.0 };
    pooled.iter().map(|p| (p * scale) as f32).collect()
}

fn check_neighbours(params: &CheckedLlcParams, codebook: &Codebook) -> Result<()> {
    if params.neighbours() > codebook.k() {
        return Err(Error::parameter(format!(
            "LLC: neighbours is {}, more than the {} atoms of the codebook",
            params.neighbours(),
            codebook.k()
        )));
    }
    Ok(())
}

/// The code of one valid descriptor, given the per-atom ranking factors.
fn code_one(params: &CheckedLlcParams, codebook: &Codebook, scales: &[f64], x: &[f32]) -> LlcCode {
    // The k smallest keys, ascending, ties to the lower atom index.
    let atoms = k_smallest_scan(codebook.atoms(), codebook.dim(), scales, params.neighbours(), x);
    let coefficients = solve_coefficients(codebook, &atoms, x, params.beta());
    LlcCode { atoms, coefficients }
}

/// w = (C + I beta trace(C))^-1 1 / sum, with C = z z^T, z = B_idx - x, all in f64.
fn solve_coefficients(codebook: &Codebook, atoms: &[usize], x: &[f32], beta: f64) -> Vec<f64> {
    let k = atoms.len();
    let z: Vec<Vec<f64>> = atoms
        .iter()
        .map(|&j| codebook.atom(j).iter().zip(x).map(|(&b, &v)| b as f64 - v as f64).collect())
        .collect();
    let mut c = vec![0f64; k * k];
    for a in 0..k {
        for b in 0..=a {
            let dot: f64 = z[a].iter().zip(&z[b]).map(|(p, q)| p * q).sum();
            c[a * k + b] = dot;
            c[b * k + a] = dot;
        }
    }
    let trace: f64 = (0..k).map(|a| c[a * k + a]).sum();
    let uniform = vec![1.0 / k as f64; k];
    if trace <= 0.0 {
        // x coincides with every chosen atom (duplicated atoms): any convex combination
        // reconstructs it; take the symmetric one.
        return uniform;
    }
    for a in 0..k {
        c[a * k + a] += beta * trace;
    }
    match cholesky_solve(&mut c, k, vec![1.0; k]) {
        Some(w) => {
            let sum: f64 = w.iter().sum();
            if sum.is_finite() && sum != 0.0 {
                w.iter().map(|v| v / sum).collect()
            } else {
                uniform
            }
        }
        // C + beta trace(C) I is positive definite for beta > 0; only rounding with an
        // absurdly small beta can get here.
        None => uniform,
    }
}

/// Solves `a y = rhs` for a symmetric positive definite `n x n` matrix (row-major; it is
/// overwritten by its Cholesky factor). None when a pivot is not positive.
fn cholesky_solve(a: &mut [f64], n: usize, mut rhs: Vec<f64>) -> Option<Vec<f64>> {
    for col in 0..n {
        let pivot = a[col * n + col] - (0..col).map(|p| a[col * n + p].powi(2)).sum::<f64>();
        if pivot <= 0.0 || !pivot.is_finite() {
            return None;
        }
        let diagonal = pivot.sqrt();
        a[col * n + col] = diagonal;
        for row in col + 1..n {
            let dot: f64 = (0..col).map(|p| a[row * n + p] * a[col * n + p]).sum();
            a[row * n + col] = (a[row * n + col] - dot) / diagonal;
        }
    }
    // L y = rhs, then L^T w = y.
    for row in 0..n {
        let dot: f64 = (0..row).map(|p| a[row * n + p] * rhs[p]).sum();
        rhs[row] = (rhs[row] - dot) / a[row * n + row];
    }
    for row in (0..n).rev() {
        let dot: f64 = (row + 1..n).map(|p| a[p * n + row] * rhs[p]).sum();
        rhs[row] = (rhs[row] - dot) / a[row * n + row];
    }
    Some(rhs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoding::kmeans::squared_distance;
    use crate::encoding::kmeans::tests::normal;
    use crate::encoding::nearest::Screening;
    use kernels_ref::rng::SplitMix64;

    fn random_codebook(k: usize, dim: usize, seed: u64) -> Codebook {
        let mut rng = SplitMix64::new(seed);
        let atoms = (0..k * dim).map(|_| normal(&mut rng) as f32).collect();
        let populations = (0..k).map(|_| 50 + rng.below(100) as u64).collect();
        Codebook::new(dim, atoms, populations).unwrap()
    }

    fn random_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        (0..n * dim).map(|_| normal(&mut rng) as f32).collect()
    }

    #[test]
    fn codes_sum_to_one() {
        let codebook = random_codebook(64, 25, 1);
        for weighting in [
            AtomWeighting::None,
            AtomWeighting::default(),
            AtomWeighting::AuthorsCode { sigma: AUTHORS_CODE_SIGMA },
        ] {
            let params = LlcParams::new().weighting(weighting).check().unwrap();
            for x in random_rows(50, 25, 2).chunks_exact(25) {
                let code = llc_code(&params, &codebook, x).unwrap();
                assert_eq!(code.atoms.len(), 5);
                let sum: f64 = code.coefficients.iter().sum();
                assert!((sum - 1.0).abs() < 1e-12, "sum {sum}");
            }
        }
    }

    /// Five atoms near the origin in 25-D, the rest far away; x a convex combination of the
    /// five. Returns the codebook, x and the combination.
    fn affine_case() -> (Codebook, Vec<f32>, [f64; 5]) {
        let mut rng = SplitMix64::new(3);
        let dim = 25;
        let mut atoms: Vec<f32> = (0..5 * dim).map(|_| normal(&mut rng) as f32).collect();
        atoms.extend((0..20 * dim).map(|_| (10.0 + normal(&mut rng)) as f32));
        let mix = [0.3, 0.25, 0.2, 0.15, 0.1];
        let x: Vec<f32> = (0..dim)
            .map(|d| (0..5).map(|i| mix[i] * atoms[i * dim + d] as f64).sum::<f64>() as f32)
            .collect();
        (Codebook::new(dim, atoms, vec![10; 25]).unwrap(), x, mix)
    }

    fn reconstruction_error(codebook: &Codebook, code: &LlcCode, x: &[f32]) -> (f64, f64) {
        let mut error = 0f64;
        let mut spread = 0f64;
        for (d, &value) in x.iter().enumerate() {
            let r: f64 = code
                .atoms
                .iter()
                .zip(&code.coefficients)
                .map(|(&j, &c)| c * codebook.atom(j)[d] as f64)
                .sum();
            error += (r - value as f64).powi(2);
        }
        for &j in &code.atoms {
            spread += squared_distance(codebook.atom(j), x) as f64;
        }
        // Error relative to the RMS distance from x to its atoms.
        (error.sqrt(), (spread / code.atoms.len() as f64).sqrt())
    }

    #[test]
    fn reproduces_x_in_the_affine_span_of_its_atoms() {
        let (codebook, x, mix) = affine_case();
        let weighting = AtomWeighting::None;
        let regularised = LlcParams::new().weighting(weighting).check().unwrap();
        let code = llc_code(&regularised, &codebook, &x).unwrap();
        let mut atoms = code.atoms.clone();
        atoms.sort_unstable();
        assert_eq!(atoms, [0, 1, 2, 3, 4]);
        let (error, scale) = reconstruction_error(&codebook, &code, &x);
        assert!(error <= 1e-3 * scale, "beta 1e-4: error {error}, scale {scale}");
        // With beta -> 0 the null direction of C, which is the mixture itself, dominates.
        let tiny = LlcParams::new().weighting(weighting).beta(1e-12).check().unwrap();
        let code = llc_code(&tiny, &codebook, &x).unwrap();
        let (error, scale) = reconstruction_error(&codebook, &code, &x);
        assert!(error <= 1e-6 * scale, "beta 1e-12: error {error}, scale {scale}");
        for (&j, &c) in code.atoms.iter().zip(&code.coefficients) {
            assert!((c - mix[j]).abs() < 1e-5, "atom {j}: {c} vs {}", mix[j]);
        }
    }

    #[test]
    fn coefficients_solve_the_constrained_least_squares_densely() {
        // LLC's analytic code (Wang et al. 2010, eq. 4 with the paper's regulariser):
        // minimise |x - sum_i w_i b_i|^2 + beta trace(C) |w|^2 subject to sum_i w_i = 1 over
        // the k nearest atoms. With z_i = b_i - x this is w^T A w, A = C + beta trace(C) I,
        // whose KKT system [2A 1; 1^T 0] [w; l] = [0; 1] is solved here by a dense LU, at the
        // default beta, for descriptors off their atoms' span (25-D, 5 atoms).
        let (dim, k) = (25, 5);
        let codebook = random_codebook(40, dim, 11);
        let params = LlcParams::new().weighting(AtomWeighting::None).check().unwrap();
        assert_eq!(params.beta(), 1e-4);
        for x in random_rows(20, dim, 12).chunks_exact(dim) {
            let mut order: Vec<usize> = (0..40).collect();
            let d = |j: usize| squared_distance(codebook.atom(j), x);
            order.sort_by(|&a, &b| d(a).total_cmp(&d(b)));
            let nearest = &order[..k];
            let z = |i: usize, e: usize| codebook.atom(nearest[i])[e] as f64 - x[e] as f64;
            let c =
                faer::Mat::from_fn(k, k, |i, j| (0..dim).map(|e| z(i, e) * z(j, e)).sum::<f64>());
            let trace: f64 = (0..k).map(|i| c[(i, i)]).sum();
            let kkt = faer::Mat::from_fn(k + 1, k + 1, |i, j| match (i < k, j < k) {
                (true, true) => 2.0 * (c[(i, j)] + if i == j { 1e-4 * trace } else { 0.0f64 }),
                (true, false) | (false, true) => 1.0,
                (false, false) => 0.0,
            });
            let rhs = faer::Mat::from_fn(k + 1, 1, |i, _| if i == k { 1.0 } else { 0.0 });
            let solution = faer::linalg::solvers::Solve::solve(&kkt.partial_piv_lu(), &rhs);
            let code = llc_code(&params, &codebook, x).unwrap();
            let mut atoms = code.atoms.clone();
            atoms.sort_unstable();
            let mut want: Vec<usize> = nearest.to_vec();
            want.sort_unstable();
            assert_eq!(atoms, want, "the k nearest atoms");
            for (i, &j) in nearest.iter().enumerate() {
                let at = code.atoms.iter().position(|&a| a == j).unwrap();
                let (got, dense) = (code.coefficients[at], solution[(i, 0)]);
                assert!(
                    (got - dense).abs() < 1e-9 * dense.abs().max(1.0),
                    "atom {j}: {got} vs {dense}"
                );
            }
            // Off the span: the code does not reproduce x.
            let (error, scale) = reconstruction_error(&codebook, &code, x);
            assert!(error > 0.1 * scale, "x is off its atoms' span: {error} vs {scale}");
        }
    }

    #[test]
    fn descriptor_on_an_atom_codes_as_that_atom() {
        let codebook = random_codebook(32, 25, 4);
        // beta trace(C) on the zero row of atom 7 leaves the other atoms O(beta) weight.
        let params = LlcParams::new().check().unwrap();
        let code = llc_code(&params, &codebook, codebook.atom(7)).unwrap();
        assert_eq!(code.atoms[0], 7);
        assert!((code.coefficients[0] - 1.0).abs() < 1e-2, "{:?}", code.coefficients);
        let tiny = LlcParams::new().beta(1e-12).check().unwrap();
        let code = llc_code(&tiny, &codebook, codebook.atom(7)).unwrap();
        assert!((code.coefficients[0] - 1.0).abs() < 1e-8, "{:?}", code.coefficients);
    }

    #[test]
    fn sigmoid_weights_are_half_at_the_mean_and_monotone() {
        assert_eq!(atom_weights(&[100, 100, 100, 100], PAPER_SIGMA), vec![0.5; 4]);
        assert_eq!(atom_weights(&[1, 50, 300], 0.0), vec![0.5; 3]);
        let weights = atom_weights(&[0, 10, 100, 390, 391, 1000, 5000], PAPER_SIGMA);
        assert!(weights.windows(2).all(|w| w[0] < w[1]), "{weights:?}");
        // n_j = N/K exactly gives 0.5 when the mean is an integer: 10 + 30 + 20 = 60, mean 20.
        assert_eq!(atom_weights(&[10, 30, 20], PAPER_SIGMA)[2], 0.5);
        let w = atom_weights(&[300, 100, 200], 0.0025);
        assert!((w[0] - 1.0 / (1.0 + (-0.25f64).exp())).abs() < 1e-15);
    }

    /// x = 0 in 1-D; atom 0 at distance 1 with a large population, atom 1 at distance 1.2
    /// with a small one, atom 2 far. sigmoid(-t) / sigmoid(t) = exp(-t) with t = 100 sigma.
    fn one_nearest(weighting: AtomWeighting) -> usize {
        let codebook = Codebook::new(1, vec![1.0, -1.2, 50.0], vec![300, 100, 200]).unwrap();
        let params = LlcParams::new().neighbours(1).weighting(weighting).check().unwrap();
        llc_code(&params, &codebook, &[0.0]).unwrap().atoms[0]
    }

    #[test]
    fn weighting_prefers_a_slightly_farther_small_cluster() {
        assert_eq!(one_nearest(AtomWeighting::None), 0);
        // sigma 0.005: w1/w0 = exp(-0.5) = 0.61; paper key 0.61 * 1.2 < 1, code 0.61 * 1.44 < 1.
        assert_eq!(one_nearest(AtomWeighting::Paper { sigma: 0.005 }), 1);
        assert_eq!(one_nearest(AtomWeighting::AuthorsCode { sigma: 0.005 }), 1);
        // sigma 0.0025: ratio exp(-0.25) = 0.78; paper 0.93 < 1 (switches), code 1.12 > 1.
        assert_eq!(one_nearest(AtomWeighting::Paper { sigma: 0.0025 }), 1);
        assert_eq!(one_nearest(AtomWeighting::AuthorsCode { sigma: 0.0025 }), 0);
        // sigma 0: all weights equal, plain LLC.
        assert_eq!(one_nearest(AtomWeighting::Paper { sigma: 0.0 }), 0);
    }

    #[test]
    fn weighting_drops_a_heavy_atom_from_the_five() {
        // Distances 1.0 (population 1000), 1.05, ..., 1.25 (population 100 each).
        let positions = vec![1.0, -1.05, 1.1, -1.15, 1.2, -1.25];
        let codebook = Codebook::new(1, positions, vec![1000, 100, 100, 100, 100, 100]).unwrap();
        let chosen = |weighting| {
            let params = LlcParams::new().weighting(weighting).check().unwrap();
            let mut atoms = llc_code(&params, &codebook, &[0.0]).unwrap().atoms;
            atoms.sort_unstable();
            atoms
        };
        assert_eq!(chosen(AtomWeighting::None), [0, 1, 2, 3, 4]);
        assert_eq!(chosen(AtomWeighting::default()), [1, 2, 3, 4, 5]);
        assert_eq!(chosen(AtomWeighting::AuthorsCode { sigma: PAPER_SIGMA }), [1, 2, 3, 4, 5]);
        // The authors' sigma is too small for this gap: weights 0.59 vs 0.48.
        assert_eq!(
            chosen(AtomWeighting::AuthorsCode { sigma: AUTHORS_CODE_SIGMA }),
            [0, 1, 2, 3, 4]
        );
    }

    #[test]
    fn pooled_code_is_the_normalised_sum_of_codes() {
        let codebook = random_codebook(40, 25, 5);
        let params = LlcParams::new().check().unwrap();
        let rows = random_rows(2 * CHUNK_ROWS + 300, 25, 6);
        let pooled = llc_encode(&params, &codebook, &rows).unwrap();
        assert_eq!(pooled.len(), 40);
        let norm = pooled.iter().map(|&p| (p as f64).powi(2)).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-6, "norm {norm}");
        let mut sum = vec![0f64; 40];
        for x in rows.chunks_exact(25) {
            let code = llc_code(&params, &codebook, x).unwrap();
            for (&j, &c) in code.atoms.iter().zip(&code.coefficients) {
                sum[j] += c;
            }
        }
        let sum_norm = sum.iter().map(|s| s * s).sum::<f64>().sqrt();
        for (p, s) in pooled.iter().zip(&sum) {
            assert!((*p as f64 - s / sum_norm).abs() < 1e-6);
        }
        let on = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| llc_encode(&params, &codebook, &rows).unwrap())
        };
        assert_eq!(on(1), pooled);
        assert_eq!(on(2), pooled);
    }

    #[test]
    fn screened_encoding_is_the_scanned_encoding_bit_for_bit() {
        for (k, dim, seed) in [(64, 25, 9), (40, 208, 10), (20, 7, 11)] {
            let codebook = random_codebook(k, dim, seed);
            let rows = random_rows(CHUNK_ROWS + 300, dim, seed + 1);
            let table = |screening| AtomTable::with_screening(codebook.atoms(), dim, screening);
            for weighting in [
                AtomWeighting::None,
                AtomWeighting::default(),
                AtomWeighting::AuthorsCode { sigma: AUTHORS_CODE_SIGMA },
            ] {
                let params = LlcParams::new().weighting(weighting).check().unwrap();
                let screened = encode_on(&params, &codebook, &table(Screening::Always), &rows);
                let plain = encode_on(&params, &codebook, &table(Screening::Never), &rows);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&screened), bits(&plain), "{weighting:?}, K = {k}, d = {dim}");
                assert_eq!(llc_encode(&params, &codebook, &rows).unwrap(), plain);
            }
        }
    }

    #[test]
    fn frame_without_descriptors_encodes_as_zeros() {
        let codebook = random_codebook(8, 25, 7);
        let params = LlcParams::new().check().unwrap();
        assert_eq!(llc_encode(&params, &codebook, &[]).unwrap(), vec![0.0; 8]);
    }

    #[test]
    fn bad_parameters_and_inputs() {
        let param_err = |p: LlcParams| matches!(p.check(), Err(Error::Parameter { .. }));
        assert!(param_err(LlcParams::new().neighbours(0)));
        assert!(param_err(LlcParams::new().beta(0.0)));
        assert!(param_err(LlcParams::new().beta(f64::NAN)));
        assert!(param_err(LlcParams::new().weighting(AtomWeighting::Paper { sigma: -1.0 })));
        let inf = AtomWeighting::AuthorsCode { sigma: f64::INFINITY };
        assert!(param_err(LlcParams::new().weighting(inf)));
        let codebook = random_codebook(4, 3, 8);
        let too_many = LlcParams::new().neighbours(5).check().unwrap();
        let result = llc_encode(&too_many, &codebook, &[0.0; 3]);
        assert!(matches!(result, Err(Error::Parameter { .. })));
        let params = LlcParams::new().neighbours(2).check().unwrap();
        let input_err = |r: Result<Vec<f32>>| matches!(r, Err(Error::Input { .. }));
        assert!(input_err(llc_encode(&params, &codebook, &[0.0, f32::NAN, 1.0])));
        assert!(input_err(llc_encode(&params, &codebook, &[0.0; 4])));
        assert!(matches!(llc_code(&params, &codebook, &[0.0; 2]), Err(Error::Input { .. })));
    }

    #[test]
    fn cholesky_solves_a_known_system() {
        // [[4, 2], [2, 3]] y = [1, 1] -> y = [1/8, 1/4].
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        let y = cholesky_solve(&mut a, 2, vec![1.0, 1.0]).unwrap();
        assert!((y[0] - 0.125).abs() < 1e-15 && (y[1] - 0.25).abs() < 1e-15);
        assert!(cholesky_solve(&mut [0.0, 0.0, 0.0, 1.0], 2, vec![1.0, 1.0]).is_none());
    }
}
