//! The k-means codebook shared by LLC and bag-of-features encoding.
//!
//! The paper (III-D-2, V-A) clusters about 1e5 descriptors sampled from the training frames
//! into K = 256 atoms (512 for FINDDD). This module does that in three steps:
//!
//! 1. [`sample_descriptors`] draws a seeded uniform sample of rows from the training frames;
//! 2. seeding by k-means++ (D² sampling, by default with scikit-learn's greedy variant that
//!    draws `2 + ln k` candidates per centre and keeps the one that lowers the potential most);
//! 3. Lloyd iterations until no assignment changes, the relative decrease of the inertia drops
//!    to `tol`, or `max_iter` updates have run.
//!
//! Every random choice comes from one [`SplitMix64`] seeded by [`KMeansParams::seed`], and
//! every sum over descriptors is formed per fixed block of rows, in f64, with the blocks
//! added in order: the codebook is bit-identical whatever the number of rayon threads.
//!
//! Both steps are accelerated without changing any result: the codebook, its populations,
//! inertia and iteration count are bit for bit those of the plain algorithm (every distance
//! that decides anything is `squared_distance`'s value, and every sum adds the same values
//! in the same order). Distances that cannot matter are skipped, by the triangle inequality:
//! in the seeding, rows far from a candidate's reach (see `seeding::seed`); in Lloyd's
//! assignment, centres outside Yinyang bounds (Ding et al. 2015, see `lloyd::assign`). Each
//! bound is turned into a proof about *computed* f32 distances with a generous margin for
//! their rounding (`RoundingBound`), so that near ties always fall back to computing. The
//! distances that are computed go through a blocked layout, 8 atoms at a time (256-bit
//! vectors where the CPU has AVX2), with each atom's operations in `squared_distance`'s
//! order.
//!
//! Submodules: `sample` (the descriptor sample), `seeding` (k-means++, with the rows' blocked
//! layout in `row_layout` and the PCA screen for long descriptors in `screen`), `lloyd` (the
//! assignment and update steps, with the centre groups and blocked atoms in `groups`),
//! `distance` (the distance kernels, portable and AVX2) and `rounding` (the margins that turn
//! bounds on exact distances into proofs about computed ones).

mod distance;
mod groups;
mod lloyd;
mod rounding;
mod row_layout;
mod sample;
mod screen;
mod seeding;
#[cfg(test)]
pub(crate) mod tests;

use serde::{Deserialize, Serialize};

pub(crate) use self::distance::{nearest_atom, squared_distance};
use self::lloyd::{assign_screened, update_centres, Yinyang};
pub use self::sample::sample_descriptors;
use self::seeding::{seed, Seeded};
use crate::error::{Error, Result};
#[cfg(doc)]
use kernels_ref::rng::SplitMix64;

/// Default cap on Lloyd iterations (scikit-learn's default).
pub const DEFAULT_MAX_ITER: usize = 300;
/// Descriptors at least this long are assigned by the screened exact search
/// ([`crate::encoding::nearest`]) rather than with Yinyang bounds (measured: FINDDD, 208
/// values, is several times faster so, BSP, 25 values, is not).
const SCREENED_ASSIGNMENT_DIM: usize = 64;
/// Default relative decrease of the inertia below which the iterations stop.
pub const DEFAULT_TOL: f64 = 1e-4;
/// Default seed of the k-means++ seeding.
pub const DEFAULT_SEED: u64 = 0;
/// Number of descriptors the paper samples to train a codebook (V-A: "we randomly sampled
/// 10^5 descriptors for clustering").
pub const PAPER_SAMPLE_SIZE: usize = 100_000;

/// Rows per parallel task. Fixed, so that partial sums are formed over the same rows in the
/// same order whatever the thread count.
pub(crate) const CHUNK_ROWS: usize = 1024;

/// k-means parameters as given, before validation (linfa-style builder).
///
/// ```
/// use clothsort::encoding::KMeansParams;
/// let checked = KMeansParams::new(256).max_iter(100).tol(1e-4).seed(7).check().unwrap();
/// assert_eq!(checked.k(), 256);
/// assert_eq!(checked.local_trials(), 7); // 2 + floor(ln 256)
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct KMeansParams {
    k: usize,
    max_iter: usize,
    tol: f64,
    seed: u64,
    local_trials: Option<usize>,
}

impl KMeansParams {
    /// Parameters for `k` atoms with the default iteration cap, tolerance, seed and seeding.
    pub fn new(k: usize) -> Self {
        KMeansParams {
            k,
            max_iter: DEFAULT_MAX_ITER,
            tol: DEFAULT_TOL,
            seed: DEFAULT_SEED,
            local_trials: None,
        }
    }

    /// The most Lloyd updates to run (at least 1).
    pub fn max_iter(mut self, max_iter: usize) -> Self {
        self.max_iter = max_iter;
        self
    }

    /// Stop when `(previous - current) <= tol * previous` for the inertia (finite, >= 0).
    pub fn tol(mut self, tol: f64) -> Self {
        self.tol = tol;
        self
    }

    /// Seed of every random choice of the seeding.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Candidates drawn per k-means++ centre: 1 is plain D² sampling (Arthur and
    /// Vassilvitskii 2007); the default, `2 + floor(ln k)`, is scikit-learn's greedy variant.
    pub fn local_trials(mut self, trials: usize) -> Self {
        self.local_trials = Some(trials);
        self
    }

    /// Validates the parameters once, so that fitting only has to check the data.
    pub fn check(self) -> Result<CheckedKMeansParams> {
        if self.k == 0 {
            return Err(Error::parameter("k-means: number of atoms k is 0, must be >= 1"));
        }
        if self.max_iter == 0 {
            return Err(Error::parameter("k-means: max_iter is 0, must be >= 1"));
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(Error::parameter(format!(
                "k-means: tol is {}, must be finite and >= 0",
                self.tol
            )));
        }
        let local_trials = match self.local_trials {
            Some(0) => {
                return Err(Error::parameter("k-means: local_trials is 0, must be >= 1"));
            }
            Some(trials) => trials,
            None => 2 + (self.k as f64).ln().floor() as usize,
        };
        Ok(CheckedKMeansParams { params: self, local_trials })
    }
}

/// Validated k-means parameters, made by [`KMeansParams::check`].
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedKMeansParams {
    params: KMeansParams,
    local_trials: usize,
}

impl CheckedKMeansParams {
    /// Number of atoms.
    pub fn k(&self) -> usize {
        self.params.k
    }
    /// Cap on Lloyd updates.
    pub fn max_iter(&self) -> usize {
        self.params.max_iter
    }
    /// Relative inertia decrease that stops the iterations.
    pub fn tol(&self) -> f64 {
        self.params.tol
    }
    /// Seed of the seeding.
    pub fn seed(&self) -> u64 {
        self.params.seed
    }
    /// Candidates per k-means++ centre, the default resolved.
    pub fn local_trials(&self) -> usize {
        self.local_trials
    }
}

/// A codebook: K atoms of `dim` values each, and how many training descriptors each took.
///
/// Serialises with serde; deserialising validates the shapes like [`Codebook::new`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CodebookFields")]
pub struct Codebook {
    dim: usize,
    atoms: Vec<f32>,
    populations: Vec<u64>,
    inertia: f64,
    iterations: usize,
}

/// What deserialisation reads before [`Codebook::new`]'s checks run.
#[derive(Deserialize)]
struct CodebookFields {
    dim: usize,
    atoms: Vec<f32>,
    populations: Vec<u64>,
    inertia: f64,
    iterations: usize,
}

impl TryFrom<CodebookFields> for Codebook {
    type Error = Error;
    fn try_from(fields: CodebookFields) -> Result<Codebook> {
        let mut codebook = Codebook::new(fields.dim, fields.atoms, fields.populations)?;
        codebook.inertia = fields.inertia;
        codebook.iterations = fields.iterations;
        Ok(codebook)
    }
}

impl Codebook {
    /// A codebook from given atoms (row-major, K x `dim`) and populations (one per atom).
    /// Its [`inertia`](Self::inertia) and [`iterations`](Self::iterations) are 0, as it was
    /// not fitted here.
    pub fn new(dim: usize, atoms: Vec<f32>, populations: Vec<u64>) -> Result<Codebook> {
        if dim == 0 || atoms.is_empty() || atoms.len() % dim != 0 {
            return Err(Error::input(format!(
                "codebook: {} atom values do not form rows of dimension {dim}",
                atoms.len()
            )));
        }
        let k = atoms.len() / dim;
        if populations.len() != k {
            return Err(Error::input(format!(
                "codebook: {} populations for {k} atoms",
                populations.len()
            )));
        }
        if atoms.iter().any(|v| !v.is_finite()) {
            return Err(Error::input("codebook: an atom holds a NaN or infinite value"));
        }
        Ok(Codebook { dim, atoms, populations, inertia: 0.0, iterations: 0 })
    }

    /// Number of atoms K.
    pub fn k(&self) -> usize {
        self.populations.len()
    }
    /// Length of an atom (and of every descriptor it encodes).
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// All atoms, row-major K x dim.
    pub fn atoms(&self) -> &[f32] {
        &self.atoms
    }
    /// Atom `j`.
    pub fn atom(&self, j: usize) -> &[f32] {
        &self.atoms[j * self.dim..(j + 1) * self.dim]
    }
    /// n_j: training descriptors whose nearest atom is j (after the last iteration; an atom
    /// can end with 0 when a later update moved every descriptor away from it).
    pub fn populations(&self) -> &[u64] {
        &self.populations
    }
    /// N: the number of training descriptors, the sum of the populations.
    pub fn training_size(&self) -> u64 {
        self.populations.iter().sum()
    }
    /// Sum of squared distances of the training descriptors to their nearest atom.
    pub fn inertia(&self) -> f64 {
        self.inertia
    }
    /// Lloyd updates that ran.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Index of the atom nearest to `x` (squared Euclidean distance; ties go to the lowest
    /// index). Panics if `x.len() != self.dim()`.
    pub fn nearest(&self, x: &[f32]) -> usize {
        assert_eq!(x.len(), self.dim, "descriptor length differs from the codebook's dim");
        nearest_atom(&self.atoms, self.dim, x).0
    }
}

/// Fits a codebook of `params.k()` atoms to `descriptors` (row-major, `dim` values a row).
///
/// Errors: [`Error::Input`] when `dim` is 0 or does not divide the length, when a value is
/// NaN or infinite, or when there are fewer (distinct) descriptors than atoms.
///
/// ```
/// use clothsort::encoding::{fit_codebook, KMeansParams};
/// // Two tight groups on a line: around 0 and around 10.
/// let descriptors = [0.0, 0.1, 0.2, 10.0, 10.1, 10.2];
/// let params = KMeansParams::new(2).seed(3).check()?;
/// let codebook = fit_codebook(&params, &descriptors, 1)?;
/// let low = codebook.nearest(&[0.0]);
/// assert!((codebook.atom(low)[0] - 0.1).abs() < 1e-6);
/// assert_eq!(codebook.populations(), &[3, 3]);
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn fit_codebook(
    params: &CheckedKMeansParams,
    descriptors: &[f32],
    dim: usize,
) -> Result<Codebook> {
    let n = check_descriptors(descriptors, dim, "k-means")?;
    let k = params.k();
    if n < k {
        return Err(Error::input(format!("k-means: {n} descriptors for {k} atoms")));
    }
    // The seeding leaves every row assigned to its nearest seed, exactly as an assignment
    // step would.
    let Seeded { mut centres, mut labels, mut distances, chunk_sums } =
        seed(params, descriptors, dim)?;
    let mut inertia = chunk_sums.iter().fold(0.0, |s, &c| s + c);
    // Long descriptors: the Yinyang bounds prune little there, and one matrix product per
    // step screens all centres faster.
    let mut yinyang =
        (dim < SCREENED_ASSIGNMENT_DIM).then(|| Yinyang::new(&centres, dim, &labels, &distances));
    let mut iterations = 0;
    while iterations < params.max_iter() {
        iterations += 1;
        let (updated, moved) = update_centres(descriptors, dim, k, &mut labels, &distances);
        let previous_inertia = inertia;
        let changed;
        (changed, inertia) = match &mut yinyang {
            Some(yinyang) => {
                let (labels, distances) = (&mut labels, &mut distances);
                yinyang.assign(&centres, &updated, &moved, descriptors, labels, distances)
            }
            None => assign_screened(descriptors, &updated, dim, &mut labels, &mut distances),
        };
        centres = updated;
        let converged = changed == 0;
        let stalled = previous_inertia - inertia <= params.tol() * previous_inertia;
        if converged || stalled {
            break;
        }
    }
    let mut populations = vec![0u64; k];
    for &label in &labels {
        populations[label] += 1;
    }
    Ok(Codebook { dim, atoms: centres, populations, inertia, iterations })
}

/// Checks a descriptor block and returns its number of rows.
pub(crate) fn check_descriptors(descriptors: &[f32], dim: usize, stage: &str) -> Result<usize> {
    if dim == 0 {
        return Err(Error::input(format!("{stage}: descriptor dimension is 0")));
    }
    if descriptors.len() % dim != 0 {
        return Err(Error::input(format!(
            "{stage}: {} descriptor values are not a multiple of dimension {dim}",
            descriptors.len()
        )));
    }
    if let Some(bad) = descriptors.iter().position(|v| !v.is_finite()) {
        return Err(Error::input(format!(
            "{stage}: descriptor {} holds a NaN or infinite value",
            bad / dim
        )));
    }
    Ok(descriptors.len() / dim)
}
