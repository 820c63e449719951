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
//! in the seeding, rows far from a candidate's reach (see `seed`); in Lloyd's
//! assignment, centres outside Yinyang bounds (Ding et al. 2015, see `assign`). Each bound is
//! turned into a proof about *computed* f32 distances with a generous margin for their
//! rounding (`RoundingBound`), so that near ties always fall back to computing. The distances
//! that are computed go through a blocked layout, 8 atoms at a time (256-bit vectors where
//! the CPU has AVX2), with each atom's operations in `squared_distance`'s order.

use std::collections::HashSet;

use kernels_ref::rng::SplitMix64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Default cap on Lloyd iterations (scikit-learn's default).
pub const DEFAULT_MAX_ITER: usize = 300;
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
    let grouping = CentreGroups::new(&centres, dim);
    let groups = grouping.members.len();
    // Per row and centre group, a lower bound on the distance to the group (see `Round`),
    // first from the distances between centres alone.
    let mut bounds = vec![0f32; n * groups];
    let mut travel = vec![0f64; groups];
    let first_round = Round::new(&centres, dim, &grouping, &travel);
    bounds
        .par_chunks_mut(CHUNK_ROWS * groups)
        .zip(labels.par_chunks(CHUNK_ROWS))
        .zip(distances.par_chunks(CHUNK_ROWS))
        .for_each(|((bounds, labels), distances)| {
            for ((bounds, &label), &d) in bounds.chunks_exact_mut(groups).zip(labels).zip(distances)
            {
                first_round.initial_bounds(label, d, bounds);
            }
        });
    drop(first_round);
    let mut iterations = 0;
    while iterations < params.max_iter() {
        iterations += 1;
        let (updated, moved) = update_centres(descriptors, dim, k, &mut labels, &distances);
        for i in moved {
            bounds[i * groups..(i + 1) * groups].fill(0.0); // they were for another centre
        }
        add_drift(&centres, &updated, dim, &grouping, &mut travel);
        centres = updated;
        let round = Round::new(&centres, dim, &grouping, &travel);
        let previous_inertia = inertia;
        let changed;
        (changed, inertia) = assign(descriptors, &round, &mut labels, &mut distances, &mut bounds);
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

/// The seeds alone (see [`seed`]).
#[cfg(test)]
fn seed_centres(params: &CheckedKMeansParams, data: &[f32], dim: usize) -> Result<Vec<f32>> {
    Ok(seed(params, data, dim)?.centres)
}

/// A k-means++ seeding and what it found on the way: each row's nearest centre (the lowest
/// index among the nearest, as [`nearest_atom`] finds it) and squared distance, and the sum of
/// those per chunk in row order; exactly what a plain assignment to the seeds would give.
struct Seeded {
    centres: Vec<f32>,
    labels: Vec<usize>,
    distances: Vec<f32>,
    chunk_sums: Vec<f64>,
}

/// k-means++ seeding: the first centre uniform, each next one drawn with probability
/// proportional to the squared distance to the nearest centre so far (D² sampling); with
/// `local_trials > 1`, that many candidates are drawn and the one giving the lowest total
/// potential is kept (scikit-learn's greedy k-means++).
///
/// Accelerated without changing a bit of the result:
/// - Each row remembers its nearest centre so far. A candidate farther from a centre than
///   twice (an upper bound of) a row's distance to that centre cannot come as near to the
///   row (triangle inequality, with a margin for rounding: [`RoundingBound`]), so that row's
///   distance to the candidate is not computed. The rows are kept grouped by nearest centre,
///   by decreasing reach ([`RowLayout`], made again as the centres double), so that the rows
///   that need a distance are a prefix of each group; all candidates of a step go through a
///   group together.
/// - The potential of a chunk of rows is the f64 sum of its closest distances in row order.
///   When every partial sum is exactly representable (all values multiples of some 2^e, the
///   total below 2^(e+53)), that sum is exact, and a candidate's new sum is the old one minus
///   the exact decrease of the rows it takes; otherwise the chunk is summed again in order.
/// - For long descriptors (FINDDD), the rows' projections onto a few principal axes give a
///   cheap lower bound on each distance ([`Projection`]); only the rows it does not rule out
///   get a full distance.
/// - The seeding ends knowing every row's nearest seed and distance, which are exactly what
///   the first assignment step would give, so [`fit_codebook`] starts from them.
///
/// Returns the seeds with what the seeding found about the rows ([`Seeded`]).
fn seed(params: &CheckedKMeansParams, data: &[f32], dim: usize) -> Result<Seeded> {
    let n = data.len() / dim;
    let bound = RoundingBound::new(dim);
    // A centre farther than this from a row's owner is farther from the row than the owner.
    let reach = |closest: f32| 2.0 * bound.upper(closest);
    let mut rng = SplitMix64::new(params.seed());
    let first = rng.below(n);
    let first_centre = &data[first * dim..(first + 1) * dim];
    let mut centres = first_centre.to_vec();
    let mut seeding = Seeding {
        data,
        dim,
        bound,
        closest: data.par_chunks(dim).map(|row| squared_distance(row, first_centre)).collect(),
        owner: vec![0; n],
        projection: if params.k() > 1 { Projection::new(data, dim) } else { None },
        layout: RowLayout::default(),
        next_layout: 1,
        chunk_potentials: Vec::new(),
        chunk_exponents: Vec::new(),
    };
    for chunk in seeding.closest.chunks(CHUNK_ROWS) {
        seeding.chunk_potentials.push(chunk.iter().fold(0f64, |sum, &c| sum + c as f64));
        seeding.chunk_exponents.push(chunk.iter().map(|&c| ulp_exponent(c)).min().unwrap_or(0));
    }
    for step in 1..params.k() {
        let potential: f64 = seeding.chunk_potentials.iter().sum();
        if potential <= 0.0 {
            return Err(Error::input(format!(
                "k-means: only {} distinct descriptors for {} atoms",
                centres.len() / dim,
                params.k()
            )));
        }
        let candidates: Vec<usize> = (0..params.local_trials())
            .map(|_| {
                let target = rng.next_f64() * potential;
                sample_by_potential(&seeding.closest, &seeding.chunk_potentials, target)
            })
            .collect();
        if step >= seeding.next_layout {
            let mut layout = std::mem::take(&mut seeding.layout);
            layout.rebuild(&seeding, reach);
            seeding.layout = layout;
            // Made again each time the centres double: staler groups prune a little less.
            seeding.next_layout = 2 * step;
        }
        let nearer = seeding.nearer(&centres, &candidates);
        let trials: Vec<Trial> =
            nearer.into_par_iter().map(|nearer| seeding.trial(nearer)).collect();
        // The candidate whose addition leaves the smallest potential (ties to the earliest).
        let mut best = (0, f64::INFINITY);
        for (t, trial) in trials.iter().enumerate() {
            if trial.potential < best.1 {
                best = (t, trial.potential);
            }
        }
        let trial = trials.into_iter().nth(best.0).expect("one trial per candidate");
        seeding.take(trial, step);
        let centre = candidates[best.0];
        centres.extend_from_slice(&data[centre * dim..(centre + 1) * dim]);
    }
    Ok(Seeded {
        centres,
        labels: seeding.owner,
        distances: seeding.closest,
        chunk_sums: seeding.chunk_potentials,
    })
}

/// The state of the seeding between two centres.
struct Seeding<'a> {
    data: &'a [f32],
    dim: usize,
    bound: RoundingBound,
    /// Per row: squared distance to the nearest centre so far, and that centre.
    closest: Vec<f32>,
    owner: Vec<usize>,
    /// For long descriptors, their projections, whose distances are compared first.
    projection: Option<Projection>,
    /// The rows grouped by their nearest centre when it was made, and the step at which it is
    /// made again.
    layout: RowLayout,
    next_layout: usize,
    /// Per chunk of rows: the sum of `closest` in row order, and an exponent e such that every
    /// `closest` of the chunk is a multiple of 2^e.
    chunk_potentials: Vec<f64>,
    chunk_exponents: Vec<i32>,
}

/// The rows grouped by the centre nearest to them when this was made (their owner then), by
/// decreasing reach within a group, in blocks of [`GROUP`] laid out as in [`AtomLayout`] (so
/// that one pass gives a candidate's distances to a block). A block's reach is twice the
/// largest upper bound on the exact distance from its rows to their owner: a candidate
/// farther than that from the owner cannot be as near to any of them as the owner, and so not
/// as near as their nearest centre now either (their distance to the owner is unchanged, and
/// their nearest distance only fell since).
#[derive(Default)]
struct RowLayout {
    /// Per group: its owner, and its first block (then the number of blocks).
    owners: Vec<usize>,
    starts: Vec<usize>,
    /// Per block, its reach.
    reaches: Vec<f64>,
    /// Per slot, its row (`usize::MAX` for padding), the row's closest distance now (-inf for
    /// padding, so that nothing is nearer) and its values; per row, its slot.
    rows: Vec<usize>,
    closest: Vec<f32>,
    values: Vec<f32>,
    slots: Vec<usize>,
    /// With a [`Projection`], the values are the rows' projections, and per slot a candidate
    /// whose projected squared distance exceeds its threshold cannot be nearer.
    thresholds: Vec<f32>,
}

impl RowLayout {
    /// Makes the layout again for the current owners, reusing its memory.
    fn rebuild(&mut self, seeding: &Seeding<'_>, reach: impl Fn(f32) -> f64) {
        let data = seeding.data;
        // Rows by owner (a counting sort, keeping row order), then by decreasing reach.
        let mut counts = vec![0usize; seeding.owner.iter().max().map_or(0, |&j| j + 1) + 1];
        for &owner in &seeding.owner {
            counts[owner + 1] += 1;
        }
        for j in 1..counts.len() {
            counts[j] += counts[j - 1];
        }
        let mut order = vec![(0f64, 0usize); seeding.owner.len()];
        let mut next = counts.clone();
        for (i, (&owner, &closest)) in seeding.owner.iter().zip(&seeding.closest).enumerate() {
            order[next[owner]] = (reach(closest), i);
            next[owner] += 1;
        }
        self.owners.clear();
        self.starts.clear();
        self.reaches.clear();
        self.rows.clear();
        for (owner, range) in counts.windows(2).enumerate().filter(|(_, r)| r[1] > r[0]) {
            let group = &mut order[range[0]..range[1]];
            group.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            self.owners.push(owner);
            self.starts.push(self.reaches.len());
            for block in group.chunks(GROUP) {
                self.reaches.push(block[0].0);
                self.rows.extend(block.iter().map(|r| r.1));
                self.rows.resize(self.reaches.len() * GROUP, usize::MAX);
            }
        }
        self.starts.push(self.reaches.len());
        self.closest.clear();
        self.closest.extend(self.rows.iter().map(|&i| match i {
            usize::MAX => f32::NEG_INFINITY,
            i => seeding.closest[i],
        }));
        self.slots.resize(seeding.owner.len(), 0);
        for (slot, &i) in self.rows.iter().enumerate().filter(|&(_, &i)| i != usize::MAX) {
            self.slots[i] = slot;
        }
        self.thresholds.clear();
        if let Some(projection) = &seeding.projection {
            self.thresholds.extend(self.rows.iter().map(|&i| match i {
                usize::MAX => f32::NEG_INFINITY,
                i => projection.threshold(&seeding.bound, seeding.closest[i]),
            }));
        }
        let (data, dim) = match &seeding.projection {
            Some(projection) => (&projection.rows[..], projection.m),
            None => (data, seeding.dim),
        };
        // Every value is written below but for padding lanes, whose distances are ignored.
        self.values.resize(self.rows.len() * dim, 0.0);
        let layout = self;
        let blocks = layout.values.par_chunks_mut(GROUP * dim).zip(layout.rows.par_chunks(GROUP));
        blocks.for_each(|(block, rows)| {
            let padding = [0f32; 0];
            let rows: [&[f32]; GROUP] = std::array::from_fn(|lane| match rows[lane] {
                usize::MAX => &padding[..],
                i => &data[i * dim..(i + 1) * dim],
            });
            if rows.iter().all(|row| row.len() == dim) {
                // Written in order, read from GROUP rows at once.
                for (d, column) in block.chunks_exact_mut(GROUP).enumerate() {
                    for (v, row) in column.iter_mut().zip(&rows) {
                        *v = row[d];
                    }
                }
            } else {
                for (lane, row) in rows.iter().enumerate() {
                    for (d, &v) in row.iter().enumerate() {
                        block[d * GROUP + lane] = v;
                    }
                }
            }
        });
    }
}

/// A projection of the rows onto their leading principal axes, whose distances are cheap
/// lower bounds on the full ones (an orthonormal projection never lengthens a vector). For
/// the seeding of long descriptors: a candidate whose projected distance to a row proves it
/// no nearer than the row's closest centre needs no full distance.
///
/// All of it is approximate (a sampled principal basis, f32 arithmetic), and all of it is
/// bounded: `scale` bounds how much the stored basis can lengthen a vector, `error` how far a
/// stored projection can be from the exact projection of its row. A poor basis only prunes
/// less.
struct Projection {
    /// Dimensions of a projection.
    m: usize,
    /// Per row, its projection (m values).
    rows: Vec<f32>,
    /// An upper bound on the largest singular value of the stored basis.
    scale: f64,
    /// An upper bound on the distance between a stored projection and the exact projection
    /// (by the stored basis) of its row minus the stored mean.
    error: f64,
    /// Rounding of the m-dimensional distances between projections.
    bound: RoundingBound,
}

impl Projection {
    /// Descriptors shorter than this are compared in full: projecting saves too little.
    const MIN_DIM: usize = 64;

    /// The projection for `data`, or `None` for short descriptors, or when no few axes carry
    /// most of the variance.
    fn new(data: &[f32], dim: usize) -> Option<Projection> {
        use faer::linalg::matmul::matmul;
        use faer::{Accum, Mat, Par, Side};
        let n = data.len() / dim;
        if dim < Self::MIN_DIM || n < 2 {
            return None;
        }
        // The principal axes of an evenly spread sample of rows.
        let sample: Vec<&[f32]> = data.chunks_exact(dim).step_by(n.div_ceil(2048)).collect();
        let mut mean = vec![0f64; dim];
        for row in &sample {
            for (m, &v) in mean.iter_mut().zip(*row) {
                *m += f64::from(v);
            }
        }
        for m in &mut mean {
            *m /= sample.len() as f64;
        }
        let centred =
            Mat::<f64>::from_fn(sample.len(), dim, |r, c| f64::from(sample[r][c]) - mean[c]);
        let mut covariance = Mat::<f64>::zeros(dim, dim);
        matmul(&mut covariance, Accum::Replace, centred.transpose(), &centred, 1.0, Par::Seq);
        let eigen = covariance.self_adjoint_eigen(Side::Lower).ok()?;
        let (values, axes) = (eigen.S(), eigen.U());
        // Eigenvalues ascend: the leading axes are the last columns.
        let total: f64 = (0..dim).map(|i| values[i].max(0.0)).sum();
        let most = (dim / 4) / GROUP * GROUP;
        let m = (1..=most / GROUP)
            .map(|blocks| blocks * GROUP)
            .find(|&m| (dim - m..dim).map(|i| values[i].max(0.0)).sum::<f64>() >= 0.9 * total)?;
        let basis: Vec<f32> =
            (0..m).flat_map(|a| (0..dim).map(move |i| axes[(i, dim - 1 - a)] as f32)).collect();
        // Gershgorin: the largest eigenvalue of B Bᵀ is at most its largest absolute row sum.
        let gram = |a: usize, b: usize| -> f64 {
            let (x, y) = (&basis[a * dim..(a + 1) * dim], &basis[b * dim..(b + 1) * dim]);
            x.iter().zip(y).map(|(&p, &q)| f64::from(p) * f64::from(q)).sum()
        };
        let widest =
            (0..m).map(|a| (0..m).map(|b| gram(a, b).abs()).sum::<f64>()).fold(0.0, f64::max);
        let scale = (widest * (1.0 + 1e-9)).sqrt();
        let row_norm = (0..m).map(|a| gram(a, a)).fold(0f64, f64::max).sqrt() * (1.0 + 1e-9);
        // Each stored value is an f32 sum of dim products of the centred row (itself rounded,
        // by at most 2^-24 of each value) with a basis row: within (dim + 2) roundings of
        // |the basis row| |centred row| (Cauchy-Schwarz).
        let unit = f64::from(f32::EPSILON) / 2.0;
        let gamma = (dim + 2) as f64 * unit / (1.0 - (dim + 2) as f64 * unit);
        let per_length = (m as f64).sqrt() * gamma * row_norm + scale * unit;
        let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
        // The basis by columns, so that a row's projection accumulates m values at once.
        let columns: Vec<f32> = (0..dim)
            .flat_map(|i| (0..m).map(move |a| (i, a)))
            .map(|(i, a)| basis[a * dim + i])
            .collect();
        let mut rows = vec![0f32; n * m];
        let error = rows
            .par_chunks_mut(CHUNK_ROWS * m)
            .zip(data.par_chunks(CHUNK_ROWS * dim))
            .map(|(projected, rows)| {
                let mut error = 0f64;
                let mut centred = vec![0f32; dim];
                for (p, row) in projected.chunks_exact_mut(m).zip(rows.chunks_exact(dim)) {
                    for ((c, &v), &mu) in centred.iter_mut().zip(row).zip(&mean) {
                        *c = v - mu;
                    }
                    p.fill(0.0);
                    for (&c, column) in centred.iter().zip(columns.chunks_exact(m)) {
                        for (p, &b) in p.iter_mut().zip(column) {
                            *p += b * c;
                        }
                    }
                    let length = centred.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt();
                    error = error.max(length * (1.0 + 1e-6) * per_length);
                }
                error
            })
            .reduce(|| 0.0, f64::max);
        // Huge values could overflow a projection: then compare in full.
        if !(error.is_finite() && rows.iter().all(|v| v.is_finite())) {
            return None;
        }
        Some(Projection { m, rows, scale, error: error + 1e-30, bound: RoundingBound::new(m) })
    }

    fn row(&self, i: usize) -> &[f32] {
        &self.rows[i * self.m..(i + 1) * self.m]
    }

    /// A value t such that a row whose computed squared distance to its nearest centre was
    /// `closest` (or more) cannot be as near to a candidate whose computed projected squared
    /// distance to it exceeds t.
    fn threshold(&self, outer: &RoundingBound, closest: f32) -> f32 {
        // The exact distance must reach upper(closest) for a computed distance >= closest;
        // the projected distances of exact vectors are at most `scale` times the full, and
        // each stored projection is within `error` of the exact one.
        let needed = self.scale * outer.upper(closest) + 2.0 * self.error;
        let squared = needed * needed * (1.0 + self.bound.rel) + self.bound.abs;
        round_up(squared * (1.0 + 1e-12))
    }
}

/// What adding one candidate centre would do.
struct Trial {
    /// Sum of the chunk potentials with the candidate added, in chunk order.
    potential: f64,
    /// The rows the candidate is nearer to, with their distance.
    nearer: Vec<(usize, f32)>,
    /// The chunks those rows are in, with their new potential and exponent.
    chunks: Vec<(usize, f64, i32)>,
}

impl Seeding<'_> {
    fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// The rows each candidate is nearer to than their closest centre so far (in no particular
    /// order), with their distance (the plain `squared_distance(row, candidate)`). Each
    /// block is read once for all candidates, so its values stay in cache.
    fn nearer(&self, centres: &[f32], candidates: &[usize]) -> Vec<Vec<(usize, f32)>> {
        let (dim, layout) = (self.dim, &self.layout);
        let xs: Vec<&[f32]> = candidates.iter().map(|&c| self.row(c)).collect();
        // What the layout holds: the rows' projections, or the rows.
        let (width, ys): (usize, Vec<&[f32]>) = match &self.projection {
            Some(projection) => {
                (projection.m, candidates.iter().map(|&c| projection.row(c)).collect())
            }
            None => (dim, xs.clone()),
        };
        let empty = || vec![Vec::new(); xs.len()];
        let groups = layout.owners.par_iter().zip(layout.starts.par_windows(2));
        groups
            .fold(empty, |mut nearer, (&owner, range)| {
                let centre = &centres[owner * dim..(owner + 1) * dim];
                let reaches = &layout.reaches[range[0]..range[1]];
                // Per candidate, the blocks that may hold rows nearer to it: those of reach
                // >= the gap between the candidate and the owner; the others cannot.
                let mut gaps = vec![0f32; xs.len()];
                for (xs, gaps) in xs.chunks(PAIRS).zip(gaps.chunks_mut(PAIRS)) {
                    let mut pairs: [(&[f32], &[f32]); PAIRS] = [(&[], &[]); PAIRS];
                    for (pair, &x) in pairs.iter_mut().zip(xs) {
                        *pair = (centre, x);
                    }
                    pair_distances(&pairs[..xs.len()], gaps);
                }
                let blocks: Vec<usize> = (gaps.iter())
                    .map(|&gap| {
                        let gap = self.bound.lower(gap);
                        reaches.partition_point(|&r| r >= gap)
                    })
                    .collect();
                let widest = blocks.iter().copied().max().unwrap_or(0);
                // A few blocks at a time for all candidates, so that they stay in cache.
                const AT_ONCE: usize = 32;
                let mut d = [0f32; AT_ONCE * GROUP];
                for first in (0..widest).step_by(AT_ONCE) {
                    let candidates = xs.iter().zip(&ys).zip(&blocks).zip(&mut nearer);
                    for (((x, y), &blocks), nearer) in candidates {
                        let end = blocks.min(first + AT_ONCE);
                        if end <= first {
                            continue;
                        }
                        let (start, end) = (range[0] + first, range[0] + end);
                        let slots = start * GROUP..end * GROUP;
                        let d = &mut d[..slots.len()];
                        let values = &layout.values[slots.start * width..slots.end * width];
                        block_distances(values, y, d);
                        let closest = &layout.closest[slots.clone()];
                        let rows = &layout.rows[slots.clone()];
                        if self.projection.is_some() {
                            // Projected distances: only those not above the threshold
                            // (or not finite) need the full distance.
                            let thresholds = &layout.thresholds[slots];
                            let mut survivors = (d.iter().zip(thresholds).enumerate())
                                .filter(|&(_, (&d, &threshold))| !(d.is_finite() && d > threshold))
                                .map(|(e, _)| e)
                                .peekable();
                            let (mut pairs, mut entries) =
                                ([(&[][..], &[][..]); PAIRS], [0; PAIRS]);
                            let mut full = [0f32; PAIRS];
                            while survivors.peek().is_some() {
                                let mut count = 0;
                                for e in survivors.by_ref().take(PAIRS) {
                                    pairs[count] = (self.row(rows[e]), *x);
                                    entries[count] = e;
                                    count += 1;
                                }
                                pair_distances(&pairs[..count], &mut full);
                                for (&e, &full) in entries[..count].iter().zip(&full) {
                                    if full < closest[e] {
                                        nearer.push((rows[e], full));
                                    }
                                }
                            }
                            continue;
                        }
                        for ((d, closest), rows) in (d.chunks_exact(GROUP))
                            .zip(closest.chunks_exact(GROUP))
                            .zip(rows.chunks_exact(GROUP))
                        {
                            let mut lanes = 0u32;
                            for lane in 0..GROUP {
                                lanes |= u32::from(d[lane] < closest[lane]) << lane;
                            }
                            while lanes != 0 {
                                let lane = lanes.trailing_zeros() as usize;
                                lanes &= lanes - 1;
                                nearer.push((rows[lane], d[lane]));
                            }
                        }
                    }
                }
                nearer
            })
            .reduce(empty, |mut all, part| {
                for (all, part) in all.iter_mut().zip(part) {
                    all.extend(part);
                }
                all
            })
    }

    /// The effect of adding a candidate centre nearer to the rows of `nearer` than their
    /// closest so far: the sums of the plain `squared_distance(row, candidate).min(closest)`.
    fn trial(&self, nearer: Vec<(usize, f32)>) -> Trial {
        // The rows taken, by chunk (a counting sort).
        let mut starts = vec![0usize; self.chunk_potentials.len() + 1];
        for &(i, _) in &nearer {
            starts[i / CHUNK_ROWS + 1] += 1;
        }
        for q in 1..starts.len() {
            starts[q] += starts[q - 1];
        }
        let mut by_chunk = vec![(0usize, 0f32); nearer.len()];
        let mut next = starts.clone();
        for &(i, d) in &nearer {
            by_chunk[next[i / CHUNK_ROWS]] = (i, d);
            next[i / CHUNK_ROWS] += 1;
        }
        let mut chunks = Vec::new();
        for (q, range) in starts.windows(2).enumerate().filter(|(_, r)| r[1] > r[0]) {
            let changed = &mut by_chunk[range[0]..range[1]];
            let (old, exponent) = (self.chunk_potentials[q], self.chunk_exponents[q]);
            let exponent = changed.iter().map(|&(_, d)| ulp_exponent(d)).fold(exponent, i32::min);
            let potential = if exact_sum(old, exponent) {
                // Every partial sum, before and after and in any order, is a multiple of
                // 2^exponent below 2^(exponent + 53): all of this is exact, as the sum in
                // order would be.
                let decrease: f64 =
                    changed.iter().map(|&(i, d)| self.closest[i] as f64 - d as f64).sum();
                old - decrease
            } else {
                changed.sort_unstable_by_key(|&(i, _)| i);
                let start = q * CHUNK_ROWS;
                let end = (start + CHUNK_ROWS).min(self.closest.len());
                let mut changed = changed.iter().peekable();
                let mut sum = 0f64;
                for i in start..end {
                    let d = match changed.next_if(|&&(row, _)| row == i) {
                        Some(&(_, d)) => d,
                        None => self.closest[i],
                    };
                    sum += d as f64;
                }
                sum
            };
            chunks.push((q, potential, exponent));
        }
        let mut updated = chunks.iter().peekable();
        let potential = (self.chunk_potentials.iter().enumerate())
            .map(|(q, &old)| updated.next_if(|update| update.0 == q).map_or(old, |update| update.1))
            .sum();
        Trial { potential, nearer, chunks }
    }

    /// Makes the candidate of `trial` centre number `step`.
    fn take(&mut self, trial: Trial, step: usize) {
        for &(i, d) in &trial.nearer {
            self.closest[i] = d;
            self.owner[i] = step;
            self.layout.closest[self.layout.slots[i]] = d;
        }
        for (q, potential, exponent) in trial.chunks {
            self.chunk_potentials[q] = potential;
            self.chunk_exponents[q] = exponent;
        }
    }
}

/// An exponent e such that `v` is a multiple of 2^e (`i32::MAX` for 0, which is a multiple of
/// anything).
fn ulp_exponent(v: f32) -> i32 {
    let biased = ((v.to_bits() >> 23) & 0xff) as i32;
    if v == 0.0 {
        i32::MAX
    } else {
        biased.max(1) - 127 - 23
    }
}

/// Whether an f64 sum, in any order, of non-negative multiples of 2^`exponent` totalling at most
/// `total` (times 1 + 2^-40, for a total that was itself summed in order) is exact.
fn exact_sum(total: f64, exponent: i32) -> bool {
    exponent == i32::MAX || total * (1.0 + 2f64.powi(-40)) < 2f64.powi(exponent.saturating_add(53))
}

/// The row where the running sum of `closest` first exceeds `target` (`0 <= target < total`).
/// Rows at distance 0 (already centres, or duplicates of one) are never chosen.
fn sample_by_potential(closest: &[f32], chunk_potentials: &[f64], target: f64) -> usize {
    let mut before = 0f64;
    for (c, &chunk_potential) in chunk_potentials.iter().enumerate() {
        if before + chunk_potential > target {
            let start = c * CHUNK_ROWS;
            let rows = &closest[start..(start + CHUNK_ROWS).min(closest.len())];
            let mut running = before;
            for (i, &d) in rows.iter().enumerate() {
                running += d as f64;
                if running > target {
                    return start + i;
                }
            }
            // Rounding made this chunk's running sum fall short of its total.
            return start + rows.iter().rposition(|&d| d > 0.0).unwrap_or(0);
        }
        before += chunk_potential;
    }
    // Rounding put the target past the last row.
    closest.iter().rposition(|&d| d > 0.0).unwrap_or(0)
}

/// Assignment step: nearest centre and squared distance of every row; returns how many labels
/// changed and the inertia.
///
/// Accelerated with Yinyang bounds (Ding et al. 2015) without changing any result. The centres
/// are split into fixed groups ([`CentreGroups`]); `bounds` holds, per row and group, a lower
/// bound on the exact distance from the row to every centre of the group other than the row's
/// own, lowered each round by how far the group's centres moved. The row's squared distance to
/// its own centre is always computed with [`squared_distance`]; a group is scanned only where
/// its bound does not prove every centre in it farther (in computed distance, with a margin for
/// rounding, see [`RoundingBound`]) than the best so far, and the nearest centre is the lowest
/// index among those at the smallest computed distance, as [`nearest_atom`] finds it. So
/// labels, distances, the changed count and the inertia are those of the plain assignment.
fn assign(
    data: &[f32],
    round: &Round<'_>,
    labels: &mut [usize],
    distances: &mut [f32],
    bounds: &mut [f32],
) -> (usize, f64) {
    let dim = round.layout.dim;
    let groups = round.layout.groups();
    let per_chunk: Vec<(usize, f64)> = data
        .par_chunks(CHUNK_ROWS * dim)
        .zip(labels.par_chunks_mut(CHUNK_ROWS))
        .zip(distances.par_chunks_mut(CHUNK_ROWS))
        .zip(bounds.par_chunks_mut(CHUNK_ROWS * groups))
        .map(|(((rows, labels), distances), bounds)| {
            let (mut changed, mut inertia) = (0, 0f64);
            let mut scratch = Scratch::new(&round.layout);
            let mut own = [0f32; PAIRS];
            let batches = (rows.chunks(PAIRS * dim).zip(labels.chunks_mut(PAIRS)))
                .zip(distances.chunks_mut(PAIRS).zip(bounds.chunks_mut(PAIRS * groups)));
            for ((rows, labels), (distances, bounds)) in batches {
                // The distances to the rows' own centres, several at once.
                let mut pairs: [(&[f32], &[f32]); PAIRS] = [(&[], &[]); PAIRS];
                for ((pair, row), &label) in
                    pairs.iter_mut().zip(rows.chunks_exact(dim)).zip(&*labels)
                {
                    *pair = (&round.centres[label * dim..(label + 1) * dim], row);
                }
                pair_distances(&pairs[..labels.len()], &mut own);
                let rows = rows.chunks_exact(dim).zip(labels).zip(distances);
                for ((((row, label), distance), bounds), &d) in
                    rows.zip(bounds.chunks_exact_mut(groups)).zip(&own)
                {
                    let (nearest, d) = round.nearest(row, *label, d, bounds, &mut scratch);
                    changed += usize::from(nearest != *label);
                    *label = nearest;
                    *distance = d;
                    inertia += d as f64;
                }
            }
            (changed, inertia)
        })
        .collect();
    per_chunk.iter().fold((0, 0.0), |(c, s), &(dc, ds)| (c + dc, s + ds))
}

/// Per-chunk working space of [`Round::nearest`].
struct Scratch {
    /// Per group, a lower bound on the distance from the row to the group.
    lowers: Vec<f32>,
    /// The groups scanned, with (smallest computed distance, its centre, second smallest).
    scanned: Vec<(usize, (f32, usize, f32))>,
    /// Distances to one group's slots.
    slots: Vec<f32>,
}

impl Scratch {
    fn new(layout: &AtomLayout) -> Self {
        let groups = layout.groups();
        Scratch {
            lowers: vec![0.0; groups],
            scanned: Vec::with_capacity(groups),
            slots: vec![0.0; layout.widest_group()],
        }
    }
}

/// The centres of one assignment step and what the bounds of [`assign`] need about them.
///
/// A row's stored bound for group g is at most (a lower bound on its exact distance to the
/// group's centres, its own excepted) + `travel[g]` at the time it was stored; `travel[g]` only
/// grows, by at least how far the group's centres move, so stored bound - `travel[g]` now is a
/// lower bound on the distance to the group now. Rows whose bounds do not change cost no write.
struct Round<'a> {
    centres: &'a [f32],
    layout: AtomLayout,
    bound: RoundingBound,
    /// Per group, an upper bound on how far its centres moved since the first round, in f64
    /// and rounded up to f32.
    travel: &'a [f64],
    travel_up: Vec<f32>,
    /// Per centre a and group g, a lower bound on the distance from a to the other centres of
    /// g (f32, rounded down): a row at distance at most u from a is at least that minus u from
    /// them (triangle inequality).
    near: Vec<f32>,
}

impl<'a> Round<'a> {
    fn new(centres: &'a [f32], dim: usize, grouping: &CentreGroups, travel: &'a [f64]) -> Self {
        let layout = AtomLayout::new(centres, dim, grouping);
        let bound = RoundingBound::new(dim);
        let groups = layout.groups();
        let mut near = vec![0f32; centres.len() / dim * groups];
        near.par_chunks_mut(groups).zip(centres.par_chunks(dim)).enumerate().for_each_init(
            || vec![0f32; layout.widest_group()],
            |slots, (a, (near, centre))| {
                for (g, near) in near.iter_mut().enumerate() {
                    let ids = layout.distances(g, centre, slots);
                    let nearest = (ids.iter().zip(&*slots))
                        .filter(|&(&j, _)| j != a)
                        .fold(f32::INFINITY, |m, (_, &d)| m.min(d));
                    *near = round_down(bound.lower(nearest));
                }
            },
        );
        let travel_up = travel.iter().map(|&t| round_up(t)).collect();
        Round { centres, layout, bound, travel, travel_up, near }
    }

    /// Bounds for a row at squared distance `d` from its centre `label` from the distances
    /// between centres alone.
    fn initial_bounds(&self, label: usize, d: f32, bounds: &mut [f32]) {
        let own = self.bound.upper(d);
        let near = &self.near[label * bounds.len()..(label + 1) * bounds.len()];
        for (g, (stored, &near)) in bounds.iter_mut().zip(near).enumerate() {
            *stored = self.store(g, f64::from(near) - own);
        }
    }

    /// The stored form of a lower bound on the distance to group `g` (see [`Round`]).
    fn store(&self, g: usize, lower: f64) -> f32 {
        let travel = self.travel[g];
        // Lowered past the rounding of the addition, and of a subtraction that made `lower`.
        round_down(lower + travel - (lower.abs() + travel) * 2f64.powi(-50))
    }

    /// The nearest centre to `row` and its squared distance, as [`nearest_atom`] gives them;
    /// `label` is the row's centre so far, `d` its squared distance to it, and `bounds` its
    /// group bounds, updated here.
    fn nearest(
        &self,
        row: &[f32],
        label: usize,
        d: f32,
        bounds: &mut [f32],
        scratch: &mut Scratch,
    ) -> (usize, f32) {
        let layout = &self.layout;
        let groups = layout.groups();
        let mut best = (label, d);
        // Most rows are settled by their stored bounds alone, without a square root.
        let stored = min_difference(bounds, &self.travel_up);
        if self.bound.beyond(unrounded(stored), d) {
            return best;
        }
        // Per group, the better of the stored bound and the one from the distances between
        // centres (both in f32, each within a relative 2^-24 of its exact value).
        let root = self.bound.upper(d);
        let own = round_up(root);
        let near = &self.near[label * groups..(label + 1) * groups];
        let nearest_other = lower_bounds(bounds, &self.travel_up, near, own, &mut scratch.lowers);
        // A computed distance is provably larger than best.1 from any centre whose lower
        // bound exceeds this.
        let mut clearance = self.bound.clearance(root);
        if nearest_other > clearance {
            return best;
        }
        let own = best;
        scratch.scanned.clear();
        for g in 0..groups {
            if scratch.lowers[g] > clearance {
                continue;
            }
            let ids = layout.distances(g, row, &mut scratch.slots);
            let slots = &mut scratch.slots[..ids.len()];
            // The nearest (lowest index among equals: the ids ascend) and the second nearest.
            let first = min_of(slots);
            let at = slots.iter().position(|&d| d == first).unwrap_or(0);
            slots[at] = f32::INFINITY;
            let group = (first, ids[at], min_of(slots));
            if group.0 < best.1 || (group.0 == best.1 && group.1 < best.0) {
                best = (group.1, group.0);
                clearance = self.bound.clearance(self.bound.upper(best.1));
            }
            scratch.scanned.push((g, group));
        }
        for &(g, (first, nearest, second)) in &scratch.scanned {
            let nearest_other = if nearest == best.0 { second } else { first };
            bounds[g] = self.store(g, self.bound.lower(nearest_other));
        }
        if best.0 != own.0 {
            // The old centre joins its group's bound (if that was not scanned).
            let g = layout.group_of[own.0];
            if scratch.scanned.iter().all(|&(scanned, _)| scanned != g) {
                let lower = unrounded(scratch.lowers[g]).min(self.bound.lower(own.1));
                bounds[g] = self.store(g, lower);
            }
        }
        best
    }
}

/// `min(a[g] - b[g])` over the groups (in 8 lanes, so that it vectorises).
fn min_difference(a: &[f32], b: &[f32]) -> f32 {
    const LANES: usize = 8;
    let mut minima = [f32::INFINITY; LANES];
    let (a_blocks, b_blocks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let mut min = f32::INFINITY;
    for (&x, &y) in a_blocks.remainder().iter().zip(b_blocks.remainder()) {
        let d = x - y;
        min = if d < min { d } else { min };
    }
    for (x, y) in a_blocks.zip(b_blocks) {
        for lane in 0..LANES {
            let d = x[lane] - y[lane];
            minima[lane] = if d < minima[lane] { d } else { minima[lane] };
        }
    }
    for &m in &minima {
        min = if m < min { m } else { min };
    }
    min
}

/// Per group, `lowers[g] = max(stored[g] - travel[g], near[g] - own)`; returns their minimum.
/// (In 8 lanes, so that it vectorises.)
fn lower_bounds(stored: &[f32], travel: &[f32], near: &[f32], own: f32, lowers: &mut [f32]) -> f32 {
    const LANES: usize = 8;
    let lower = |stored: f32, travel: f32, near: f32| {
        let (a, b) = (stored - travel, near - own);
        if a > b {
            a
        } else {
            b
        }
    };
    let mut minima = [f32::INFINITY; LANES];
    let blocks = stored.chunks_exact(LANES).zip(travel.chunks_exact(LANES));
    for ((s, t), (n, l)) in blocks.zip(near.chunks_exact(LANES).zip(lowers.chunks_exact_mut(LANES)))
    {
        for lane in 0..LANES {
            l[lane] = lower(s[lane], t[lane], n[lane]);
            minima[lane] = if l[lane] < minima[lane] { l[lane] } else { minima[lane] };
        }
    }
    let full = stored.len() - stored.len() % LANES;
    for g in full..stored.len() {
        lowers[g] = lower(stored[g], travel[g], near[g]);
        minima[0] = if lowers[g] < minima[0] { lowers[g] } else { minima[0] };
    }
    min_of(&minima)
}

/// The smallest value (+inf for none; no NaN expected). In 8 lanes, so that it vectorises.
fn min_of(values: &[f32]) -> f32 {
    const LANES: usize = 8;
    let mut minima = [f32::INFINITY; LANES];
    let blocks = values.chunks_exact(LANES);
    let mut min = blocks.remainder().iter().fold(f32::INFINITY, |m, &v| if v < m { v } else { m });
    for block in blocks {
        for lane in 0..LANES {
            minima[lane] = if block[lane] < minima[lane] { block[lane] } else { minima[lane] };
        }
    }
    for &m in &minima {
        min = if m < min { m } else { min };
    }
    min
}

/// A lower bound on the exact value of a correctly rounded f32 difference (within a relative
/// 2^-24 of it).
fn unrounded(v: f32) -> f64 {
    let v = f64::from(v);
    v - v.abs() * f64::from(f32::EPSILON)
}

/// The largest f32 not above `v`.
fn round_down(v: f64) -> f32 {
    let f = v as f32;
    if f64::from(f) <= v {
        f
    } else if f > 0.0 {
        f32::from_bits(f.to_bits() - 1)
    } else if f == 0.0 {
        -f32::from_bits(1)
    } else {
        f32::from_bits(f.to_bits() + 1)
    }
}

/// The smallest f32 not below `v >= 0`.
fn round_up(v: f64) -> f32 {
    debug_assert!(v >= 0.0);
    let f = v as f32;
    if f64::from(f) >= v {
        f
    } else {
        f32::from_bits(f.to_bits() + 1)
    }
}

/// Adds to `travel[g]` an upper bound on how far the centres of group `g` moved.
fn add_drift(
    previous: &[f32],
    centres: &[f32],
    dim: usize,
    grouping: &CentreGroups,
    travel: &mut [f64],
) {
    let mut drift = vec![0f64; travel.len()];
    for (j, (p, c)) in previous.chunks_exact(dim).zip(centres.chunks_exact(dim)).enumerate() {
        let squared: f64 =
            p.iter().zip(c).map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2)).sum();
        let g = grouping.group_of[j];
        drift[g] = drift[g].max(squared.sqrt());
    }
    // The f64 sum of squares, its root and the addition are within dim + 8 roundings of exact.
    let grow = 1.0 + (dim as f64 + 16.0) * f64::EPSILON;
    for (t, &d) in travel.iter_mut().zip(&drift) {
        *t = (*t + d) * grow;
    }
}

/// A fixed split of the centres into groups for the Yinyang bounds: about one group per 16
/// centres, formed by a few Lloyd iterations on the centres themselves from the first ones
/// (k-means++ picked those spread out). Any split gives the same results; a good one skips
/// more distances.
struct CentreGroups {
    /// The group of each centre.
    group_of: Vec<usize>,
    /// The centres of each group, ascending.
    members: Vec<Vec<usize>>,
}

impl CentreGroups {
    fn new(centres: &[f32], dim: usize) -> Self {
        let k = centres.len() / dim;
        let groups = (k / 16).max(1);
        let mut means: Vec<f64> = centres[..groups * dim].iter().map(|&v| f64::from(v)).collect();
        let mut group_of = vec![0usize; k];
        for _ in 0..5 {
            for (j, centre) in centres.chunks_exact(dim).enumerate() {
                let mut best = (0, f64::INFINITY);
                for (g, mean) in means.chunks_exact(dim).enumerate() {
                    let d: f64 =
                        centre.iter().zip(mean).map(|(&a, &b)| (f64::from(a) - b).powi(2)).sum();
                    if d < best.1 {
                        best = (g, d);
                    }
                }
                group_of[j] = best.0;
            }
            let mut sums = vec![0f64; groups * dim];
            let mut counts = vec![0usize; groups];
            for (j, centre) in centres.chunks_exact(dim).enumerate() {
                counts[group_of[j]] += 1;
                for (s, &v) in sums[group_of[j] * dim..].iter_mut().zip(centre) {
                    *s += f64::from(v);
                }
            }
            for ((mean, sum), &count) in
                means.chunks_exact_mut(dim).zip(sums.chunks_exact(dim)).zip(&counts)
            {
                if count > 0 {
                    for (m, &s) in mean.iter_mut().zip(sum) {
                        *m = s / count as f64;
                    }
                }
            }
        }
        let mut members = vec![Vec::new(); groups];
        for (j, &g) in group_of.iter().enumerate() {
            members[g].push(j);
        }
        // Drop empty groups, renumbering the others.
        members.retain(|m| !m.is_empty());
        for (g, m) in members.iter().enumerate() {
            for &j in m {
                group_of[j] = g;
            }
        }
        CentreGroups { group_of, members }
    }
}

/// How far a computed [`squared_distance`] can be from the exact squared distance `e` of its
/// two (f32) points: within `rel * e + abs`. The accelerated seeding and assignment use it to
/// turn exact-distance bounds (triangle inequality) into proofs about computed values. It is
/// generous, 4 times the classic bound on recursive summation of non-negative terms plus 1e-9
/// for the f64 arithmetic of the bounds, so that near ties always fall back to computing.
#[derive(Clone, Copy, Debug)]
struct RoundingBound {
    rel: f64,
    abs: f64,
}

impl RoundingBound {
    fn new(dim: usize) -> Self {
        // Longest chain of roundings behind one term: its difference and square, its lane
        // (dim / 8 additions), the 8-lane sum, the tail's additions and the final one.
        let chain = (dim / 8 + dim % 8 + 12) as f64;
        let unit = f64::from(f32::EPSILON) / 2.0;
        // Results in the subnormal range round with an absolute error up to 2^-150 each.
        RoundingBound { rel: 4.0 * chain * unit + 1e-9, abs: (chain + 8.0) * 2f64.powi(-140) }
    }

    /// An upper bound on the exact distance (not squared) behind a computed squared distance.
    fn upper(&self, squared: f32) -> f64 {
        ((f64::from(squared) + self.abs) / (1.0 - self.rel)).sqrt()
    }

    /// A lower bound on the exact distance behind a computed squared distance (0 when that
    /// overflowed).
    fn lower(&self, squared: f32) -> f64 {
        if squared.is_finite() {
            ((f64::from(squared) - self.abs).max(0.0) / (1.0 + self.rel)).sqrt()
        } else {
            0.0
        }
    }

    /// Whether every point at exact distance at least `distance` from a row has a computed
    /// squared distance to it strictly above `squared`.
    fn beyond(&self, distance: f64, squared: f32) -> bool {
        distance > 0.0 && distance * distance * (1.0 - self.rel) - self.abs > f64::from(squared)
    }

    /// A value c such that any centre with a lower bound on its exact distance from a row
    /// above c, that lower bound being an f32 within a relative 2^-24 of its exact value (a
    /// correctly rounded difference), has a computed squared distance strictly above the
    /// squared distance `squared` whose [`upper`](Self::upper) bound is `upper`.
    fn clearance(&self, upper: f64) -> f32 {
        // Exact distance e > upper = sqrt((squared + abs) / (1 - rel)) gives a computed
        // squared distance above e² (1 - rel) - abs > squared; the factor covers the
        // roundings of the bound and of the f64 root.
        round_up(upper * (1.0 + 2f64.powi(-22)))
    }
}

/// Atoms per block of [`AtomLayout`] (one 256-bit vector of f32).
const GROUP: usize = 8;

/// The centres in blocks of [`GROUP`], one [`CentreGroups`] group after the other (each padded
/// to whole blocks with infinite values, whose distances are infinite), dimension-major within
/// a block: value `i` of the atom in slot `b * GROUP + lane` is at `(b * dim + i) * GROUP +
/// lane`. One pass over a descriptor then gives its distances to a whole block.
struct AtomLayout {
    dim: usize,
    values: Vec<f32>,
    /// The centre in each slot (`usize::MAX` for padding).
    ids: Vec<usize>,
    /// The first block of each group, then the number of blocks.
    starts: Vec<usize>,
    /// The group of each centre.
    group_of: Vec<usize>,
}

impl AtomLayout {
    fn new(centres: &[f32], dim: usize, grouping: &CentreGroups) -> Self {
        let mut ids = Vec::new();
        let mut starts = vec![0];
        for members in &grouping.members {
            let blocks = members.len().div_ceil(GROUP);
            ids.extend_from_slice(members);
            ids.resize(ids.len() + blocks * GROUP - members.len(), usize::MAX);
            starts.push(starts[starts.len() - 1] + blocks);
        }
        let mut values = vec![f32::INFINITY; ids.len() * dim];
        for (slot, &j) in ids.iter().enumerate() {
            if j == usize::MAX {
                continue;
            }
            let block = &mut values[slot / GROUP * GROUP * dim..];
            for (i, &v) in centres[j * dim..(j + 1) * dim].iter().enumerate() {
                block[i * GROUP + slot % GROUP] = v;
            }
        }
        AtomLayout { dim, values, ids, starts, group_of: grouping.group_of.clone() }
    }

    fn groups(&self) -> usize {
        self.starts.len() - 1
    }

    /// The most slots of a group.
    fn widest_group(&self) -> usize {
        self.starts.windows(2).map(|w| (w[1] - w[0]) * GROUP).max().unwrap_or(0)
    }

    /// Fills `out` with the squared distances from `x` to the slots of group `g`, bit for bit
    /// those of [`squared_distance`], and returns the centres in those slots.
    fn distances(&self, g: usize, x: &[f32], out: &mut [f32]) -> &[usize] {
        let (first, end) = (self.starts[g], self.starts[g + 1]);
        let block_len = GROUP * self.dim;
        let blocks = &self.values[first * block_len..end * block_len];
        block_distances(blocks, x, &mut out[..(end - first) * GROUP]);
        &self.ids[first * GROUP..end * GROUP]
    }
}

/// Most pairs [`pair_distances`] computes at once.
const PAIRS: usize = 8;

/// `out[p] = squared_distance(pairs[p].0, pairs[p].1)` for up to [`PAIRS`] pairs of equal-length
/// rows, bit for bit: the pairs go through the same operations in the same order as
/// [`squared_distance`] (8 lane sums over the blocks of 8 values, the lanes added in order,
/// then the tail's sum), only interleaved, so that one pair's chain of additions does not wait
/// for the previous one. Uses 256-bit vectors where the CPU has AVX2.
fn pair_distances(pairs: &[(&[f32], &[f32])], out: &mut [f32]) {
    debug_assert!(pairs.len() <= PAIRS && out.len() >= pairs.len());
    #[cfg(target_arch = "x86_64")]
    {
        #[cfg(test)]
        let avx2 = std::arch::is_x86_feature_detected!("avx2")
            && !tests::PORTABLE_ONLY.load(std::sync::atomic::Ordering::Relaxed);
        #[cfg(not(test))]
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        if avx2 {
            // SAFETY: the CPU has AVX2, as just checked.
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
fn block_distances(blocks: &[f32], x: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        #[cfg(test)]
        let avx2 = std::arch::is_x86_feature_detected!("avx2")
            && !tests::PORTABLE_ONLY.load(std::sync::atomic::Ordering::Relaxed);
        #[cfg(not(test))]
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        if avx2 {
            // SAFETY: the CPU has AVX2, as just checked.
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
fn block_distances_portable(blocks: &[f32], x: &[f32], out: &mut [f32]) {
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

/// Update step: every centre becomes the mean of its rows (summed in row order, in f64).
/// A cluster left empty takes the row farthest from its centre (ties to the lowest row
/// index), taken from a cluster that keeps at least one row; `labels` is updated to match, and
/// the rows so moved are returned with the centres.
fn update_centres(
    data: &[f32],
    dim: usize,
    k: usize,
    labels: &mut [usize],
    distances: &[f32],
) -> (Vec<f32>, Vec<usize>) {
    let mut counts = vec![0u64; k];
    for &label in labels.iter() {
        counts[label] += 1;
    }
    // Each cluster's sums add its rows in row order, as one pass over the rows does; in
    // parallel by ranges of dimensions (whole cache lines, one range per thread), each range
    // passing over all rows in order.
    let width = dim.div_ceil(rayon::current_num_threads()).next_multiple_of(16);
    let ranges: Vec<Vec<f64>> = (0..dim.div_ceil(width))
        .into_par_iter()
        .map(|r| {
            let (start, end) = (r * width, ((r + 1) * width).min(dim));
            let width = end - start;
            let mut sums = vec![0f64; k * width];
            for (row, &label) in data.chunks_exact(dim).zip(labels.iter()) {
                let sum = &mut sums[label * width..(label + 1) * width];
                for (s, &v) in sum.iter_mut().zip(&row[start..end]) {
                    *s += v as f64;
                }
            }
            sums
        })
        .collect();
    let mut sums = vec![0f64; k * dim];
    for (r, range) in ranges.iter().enumerate() {
        let (start, end) = (r * width, ((r + 1) * width).min(dim));
        for (sum, part) in sums.chunks_exact_mut(dim).zip(range.chunks_exact(end - start)) {
            sum[start..end].copy_from_slice(part);
        }
    }
    let mut moved = Vec::new();
    if counts.contains(&0) {
        let mut farthest_first: Vec<usize> = (0..labels.len()).collect();
        farthest_first.sort_by(|&a, &b| distances[b].total_cmp(&distances[a]).then(a.cmp(&b)));
        let mut donors = farthest_first.into_iter();
        for empty in 0..k {
            if counts[empty] != 0 {
                continue;
            }
            let Some(row_index) = donors.by_ref().find(|&i| counts[labels[i]] > 1) else {
                break; // unreachable while n >= k: some cluster then has two rows
            };
            let row = &data[row_index * dim..(row_index + 1) * dim];
            let old = labels[row_index];
            counts[old] -= 1;
            for (s, &v) in sums[old * dim..(old + 1) * dim].iter_mut().zip(row) {
                *s -= v as f64;
            }
            counts[empty] = 1;
            for (s, &v) in sums[empty * dim..(empty + 1) * dim].iter_mut().zip(row) {
                *s = v as f64;
            }
            labels[row_index] = empty;
            moved.push(row_index);
        }
    }
    let centres = sums
        .chunks_exact(dim)
        .zip(&counts)
        .flat_map(|(sum, &count)| sum.iter().map(move |&s| (s / count.max(1) as f64) as f32))
        .collect();
    (centres, moved)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A standard normal sample (Box-Muller), for test data.
    pub(crate) fn normal(rng: &mut SplitMix64) -> f64 {
        let u1 = 1.0 - rng.next_f64(); // (0, 1]: ln stays finite
        let u2 = rng.next_f64();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// `per_cluster` rows around each of `centres`, noise `spread`, rows grouped by cluster.
    fn gaussian_blobs(centres: &[&[f32]], per_cluster: usize, spread: f64, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        let mut data = Vec::new();
        for centre in centres {
            for _ in 0..per_cluster {
                data.extend(centre.iter().map(|&c| c + (spread * normal(&mut rng)) as f32));
            }
        }
        data
    }

    fn random_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        (0..n * dim).map(|_| normal(&mut rng) as f32).collect()
    }

    /// FNV-1a over a sequence of words (bit patterns), for fingerprints.
    fn fnv(words: impl IntoIterator<Item = u64>) -> u64 {
        words.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, w| (h ^ w).wrapping_mul(0x100_0000_01b3))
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

    /// Fingerprint of a seeding and of a fitted codebook: (seeding hash, iterations, inertia
    /// bits, atoms hash, populations hash).
    fn fingerprint(data: &[f32], dim: usize, params: KMeansParams) -> (u64, usize, u64, u64, u64) {
        let params = params.check().unwrap();
        let seeding = seed_centres(&params, data, dim).unwrap();
        let codebook = fit_codebook(&params, data, dim).unwrap();
        (
            fnv(seeding.iter().map(|v| v.to_bits() as u64)),
            codebook.iterations(),
            codebook.inertia().to_bits(),
            fnv(codebook.atoms().iter().map(|v| v.to_bits() as u64)),
            fnv(codebook.populations().iter().copied()),
        )
    }

    /// Recorded with the plain (unaccelerated) k-means++ and Lloyd code: the accelerated code
    /// must give bit-identical codebooks.
    #[test]
    fn codebooks_match_the_recorded_fingerprints() {
        let dense = clustered_rows(5000, 25, 21);
        let sparse = sparse_histograms(3000, 22);
        let got = [
            fingerprint(&dense, 25, KMeansParams::new(64).seed(3)),
            // No tolerance: Lloyd runs to convergence, through many small updates.
            fingerprint(&dense, 25, KMeansParams::new(64).seed(5).tol(0.0)),
            fingerprint(&sparse, 208, KMeansParams::new(32).seed(4)),
            fingerprint(&sparse, 208, KMeansParams::new(32).seed(6).tol(0.0).max_iter(40)),
        ];
        let expected = [
            (
                0x7f72_1ac8_8b11_7064,
                15,
                0x413e_8083_1acd_0000,
                0xb8b8_e0b7_c41a_ac33,
                0x52b2_5a68_389c_4575,
            ),
            (
                0x66f1_6840_39e8_e3a7,
                23,
                0x413e_7d67_e038_8000,
                0xb541_03a7_5b50_566e,
                0x298a_9cd7_4074_4c99,
            ),
            (
                0xa7a7_f8f2_2b90_4c2b,
                13,
                0x4048_ef3e_1438_0000,
                0xcce7_623a_6ad3_22d9,
                0x349f_1a17_9ab2_cbc1,
            ),
            (
                0x3497_7568_8048_d85f,
                16,
                0x4048_e54e_a600_0000,
                0xf268_01b3_b9ca_9e33,
                0xfa9d_f10e_953c_020b,
            ),
        ];
        assert_eq!(got, expected);
    }

    /// The unaccelerated algorithm, as this module had it before the bounds: the reference the
    /// accelerated code must match bit for bit.
    mod plain {
        use super::super::{
            nearest_atom, sample_by_potential, squared_distance, CheckedKMeansParams, Codebook,
            CHUNK_ROWS,
        };

        pub fn seed(params: &CheckedKMeansParams, data: &[f32], dim: usize) -> Option<Vec<f32>> {
            let n = data.len() / dim;
            let mut rng = kernels_ref::rng::SplitMix64::new(params.seed());
            let first = rng.below(n);
            let mut centres = data[first * dim..(first + 1) * dim].to_vec();
            let mut closest = vec![0f32; n];
            let mut chunk_potentials = update_closest(data, dim, &centres, &mut closest, true);
            for _ in 1..params.k() {
                let potential: f64 = chunk_potentials.iter().sum();
                if potential <= 0.0 {
                    return None;
                }
                let candidates: Vec<usize> = (0..params.local_trials())
                    .map(|_| {
                        sample_by_potential(&closest, &chunk_potentials, rng.next_f64() * potential)
                    })
                    .collect();
                let best = if candidates.len() == 1 {
                    candidates[0]
                } else {
                    best_candidate(data, dim, &closest, &candidates)
                };
                let centre = &data[best * dim..(best + 1) * dim];
                chunk_potentials = update_closest(data, dim, centre, &mut closest, false);
                centres.extend_from_slice(centre);
            }
            Some(centres)
        }

        fn update_closest(
            data: &[f32],
            dim: usize,
            centre: &[f32],
            closest: &mut [f32],
            reset: bool,
        ) -> Vec<f64> {
            data.chunks(CHUNK_ROWS * dim)
                .zip(closest.chunks_mut(CHUNK_ROWS))
                .map(|(rows, closest)| {
                    let mut sum = 0f64;
                    for (row, c) in rows.chunks_exact(dim).zip(closest) {
                        let d = squared_distance(row, centre);
                        if reset || d < *c {
                            *c = d;
                        }
                        sum += *c as f64;
                    }
                    sum
                })
                .collect()
        }

        fn best_candidate(
            data: &[f32],
            dim: usize,
            closest: &[f32],
            candidates: &[usize],
        ) -> usize {
            let per_chunk: Vec<Vec<f64>> = data
                .chunks(CHUNK_ROWS * dim)
                .zip(closest.chunks(CHUNK_ROWS))
                .map(|(rows, closest)| {
                    (candidates.iter())
                        .map(|&c| {
                            let centre = &data[c * dim..(c + 1) * dim];
                            (rows.chunks_exact(dim).zip(closest))
                                .map(|(row, &d)| squared_distance(row, centre).min(d) as f64)
                                .sum::<f64>()
                        })
                        .collect()
                })
                .collect();
            let mut best = (candidates[0], f64::INFINITY);
            for (t, &candidate) in candidates.iter().enumerate() {
                let potential: f64 = per_chunk.iter().map(|chunk| chunk[t]).sum();
                if potential < best.1 {
                    best = (candidate, potential);
                }
            }
            best.0
        }

        /// The plain assignment step, with the changed count and the inertia.
        pub fn assign(
            data: &[f32],
            dim: usize,
            centres: &[f32],
            labels: &mut [usize],
            distances: &mut [f32],
        ) -> (usize, f64) {
            let per_chunk: Vec<(usize, f64)> = data
                .chunks(CHUNK_ROWS * dim)
                .zip(labels.chunks_mut(CHUNK_ROWS))
                .zip(distances.chunks_mut(CHUNK_ROWS))
                .map(|((rows, labels), distances)| {
                    let (mut changed, mut inertia) = (0, 0f64);
                    let rows = rows.chunks_exact(dim).zip(labels).zip(distances);
                    for ((row, label), distance) in rows {
                        let (j, d) = nearest_atom(centres, dim, row);
                        changed += usize::from(j != *label);
                        *label = j;
                        *distance = d;
                        inertia += d as f64;
                    }
                    (changed, inertia)
                })
                .collect();
            per_chunk.iter().fold((0, 0.0), |(c, s), &(dc, ds)| (c + dc, s + ds))
        }

        pub fn update_centres(
            data: &[f32],
            dim: usize,
            k: usize,
            labels: &mut [usize],
            distances: &[f32],
        ) -> Vec<f32> {
            let mut sums = vec![0f64; k * dim];
            let mut counts = vec![0u64; k];
            for (row, &label) in data.chunks_exact(dim).zip(labels.iter()) {
                counts[label] += 1;
                for (s, &v) in sums[label * dim..(label + 1) * dim].iter_mut().zip(row) {
                    *s += v as f64;
                }
            }
            if counts.contains(&0) {
                let mut farthest_first: Vec<usize> = (0..labels.len()).collect();
                farthest_first
                    .sort_by(|&a, &b| distances[b].total_cmp(&distances[a]).then(a.cmp(&b)));
                let mut donors = farthest_first.into_iter();
                for empty in 0..k {
                    if counts[empty] != 0 {
                        continue;
                    }
                    let Some(row_index) = donors.by_ref().find(|&i| counts[labels[i]] > 1) else {
                        break;
                    };
                    let row = &data[row_index * dim..(row_index + 1) * dim];
                    let old = labels[row_index];
                    counts[old] -= 1;
                    for (s, &v) in sums[old * dim..(old + 1) * dim].iter_mut().zip(row) {
                        *s -= v as f64;
                    }
                    counts[empty] = 1;
                    for (s, &v) in sums[empty * dim..(empty + 1) * dim].iter_mut().zip(row) {
                        *s = v as f64;
                    }
                    labels[row_index] = empty;
                }
            }
            sums.chunks_exact(dim)
                .zip(&counts)
                .flat_map(|(sum, &count)| {
                    sum.iter().map(move |&s| (s / count.max(1) as f64) as f32)
                })
                .collect()
        }

        pub fn fit(params: &CheckedKMeansParams, data: &[f32], dim: usize) -> Option<Codebook> {
            let (n, k) = (data.len() / dim, params.k());
            let mut centres = seed(params, data, dim)?;
            let (mut labels, mut distances) = (vec![0usize; n], vec![0f32; n]);
            let (_, mut inertia) = assign(data, dim, &centres, &mut labels, &mut distances);
            let mut iterations = 0;
            while iterations < params.max_iter() {
                iterations += 1;
                centres = update_centres(data, dim, k, &mut labels, &distances);
                let previous_inertia = inertia;
                let changed;
                (changed, inertia) = assign(data, dim, &centres, &mut labels, &mut distances);
                if changed == 0 || previous_inertia - inertia <= params.tol() * previous_inertia {
                    break;
                }
            }
            let mut populations = vec![0u64; k];
            for &label in &labels {
                populations[label] += 1;
            }
            // Built directly: very large data can leave non-finite atoms, which
            // `Codebook::new` refuses.
            Some(Codebook { dim, atoms: centres, populations, inertia, iterations })
        }
    }

    /// Bit patterns, for comparisons that NaN or -0 cannot fool.
    fn bits(values: &[f32]) -> Vec<u32> {
        values.iter().map(|v| v.to_bits()).collect()
    }

    /// Asserts that the accelerated fit gives the plain fit's codebook, bit for bit.
    fn assert_fit_matches_plain(data: &[f32], dim: usize, params: KMeansParams) {
        let params = params.check().unwrap();
        let want = plain::fit(&params, data, dim).expect("plain fit");
        let got = fit_codebook(&params, data, dim).expect("accelerated fit");
        assert_eq!(bits(got.atoms()), bits(want.atoms()), "atoms");
        assert_eq!(got.populations(), want.populations(), "populations");
        assert_eq!(got.inertia().to_bits(), want.inertia().to_bits(), "inertia");
        assert_eq!(got.iterations(), want.iterations(), "iterations");
    }

    /// Runs `iterations` Lloyd steps with the accelerated assignment (starting, as the fit
    /// does, from what the seeding found), checking after each that labels, distances, the
    /// changed count and the inertia equal the plain assignment's on the same centres.
    fn check_assignment_against_plain(data: &[f32], dim: usize, k: usize, iterations: usize) {
        let n = data.len() / dim;
        let params = KMeansParams::new(k).seed(0).check().unwrap();
        let Seeded { mut centres, mut labels, mut distances, chunk_sums } =
            seed(&params, data, dim).unwrap();
        assert_eq!(bits(&centres), bits(&plain::seed(&params, data, dim).unwrap()), "seeds");
        let (mut plain_labels, mut plain_distances) = (vec![0usize; n], vec![0f32; n]);
        let (_, inertia) =
            plain::assign(data, dim, &centres, &mut plain_labels, &mut plain_distances);
        assert_eq!(chunk_sums.iter().fold(0.0, |s, &c| s + c).to_bits(), inertia.to_bits());
        assert_eq!(labels, plain_labels, "labels after seeding");
        assert_eq!(bits(&distances), bits(&plain_distances), "distances after seeding");
        let grouping = CentreGroups::new(&centres, dim);
        let groups = grouping.members.len();
        let mut bounds = vec![0f32; n * groups];
        let mut travel = vec![0f64; groups];
        let first = Round::new(&centres, dim, &grouping, &travel);
        for ((bounds, &label), &d) in bounds.chunks_exact_mut(groups).zip(&labels).zip(&distances) {
            first.initial_bounds(label, d, bounds);
        }
        for iteration in 1..iterations {
            let mut plain_moved = labels.clone();
            let want_centres = plain::update_centres(data, dim, k, &mut plain_moved, &distances);
            let (updated, moved) = update_centres(data, dim, k, &mut labels, &distances);
            assert_eq!(bits(&updated), bits(&want_centres), "centres, iteration {iteration}");
            assert_eq!(labels, plain_moved, "empty-cluster moves, iteration {iteration}");
            for i in moved {
                bounds[i * groups..(i + 1) * groups].fill(0.0);
            }
            add_drift(&centres, &updated, dim, &grouping, &mut travel);
            centres = updated;
            let round = Round::new(&centres, dim, &grouping, &travel);
            plain_labels.copy_from_slice(&labels);
            let got = assign(data, &round, &mut labels, &mut distances, &mut bounds);
            let want = plain::assign(data, dim, &centres, &mut plain_labels, &mut plain_distances);
            assert_eq!(got.0, want.0, "changed count, iteration {iteration}");
            assert_eq!(got.1.to_bits(), want.1.to_bits(), "inertia, iteration {iteration}");
            assert_eq!(labels, plain_labels, "labels, iteration {iteration}");
            assert_eq!(bits(&distances), bits(&plain_distances), "iteration {iteration}");
        }
    }

    /// 208-value rows near a 24-dimensional subspace (mixtures of two of 24 sparse histograms,
    /// plus a little noise), L1-normalised: what the seeding's projection is for.
    fn low_rank_histograms(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        let prototypes: Vec<f64> = (0..24 * 208)
            .map(|_| if rng.next_f64() < 0.2 { rng.next_f64() } else { 0.0 })
            .collect();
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

    #[test]
    fn projected_seeding_equals_the_plain_one() {
        let data = low_rank_histograms(2500, 71);
        assert!(Projection::new(&data, 208).is_some(), "the projection is used");
        for (k, trials) in [(60, None), (20, Some(1))] {
            let mut params = KMeansParams::new(k).seed(k as u64);
            if let Some(trials) = trials {
                params = params.local_trials(trials);
            }
            let params = params.check().unwrap();
            let want = plain::seed(&params, &data, 208).unwrap();
            assert_eq!(bits(&seed_centres(&params, &data, 208).unwrap()), bits(&want));
        }
        assert_fit_matches_plain(&data, 208, KMeansParams::new(30).seed(9));
        // Large values: the bounds' margins scale with them.
        let large: Vec<f32> = data.iter().map(|v| v * 1e15).collect();
        assert_fit_matches_plain(&large, 208, KMeansParams::new(16).seed(10).max_iter(10));
    }

    /// Rows on a coarse integer grid: many exact ties between distances.
    fn grid_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        (0..n * dim).map(|_| rng.below(4) as f32).collect()
    }

    #[test]
    fn accelerated_assignment_equals_the_plain_one() {
        check_assignment_against_plain(&random_rows(2000, 3, 31), 3, 20, 10);
        check_assignment_against_plain(&clustered_rows(2500, 25, 32), 25, 48, 10);
        check_assignment_against_plain(&sparse_histograms(1200, 33), 208, 24, 8);
        check_assignment_against_plain(&random_rows(CHUNK_ROWS + 5, 11, 34), 11, 100, 8);
        // Ties everywhere (and duplicate rows), so that the lowest-index rule matters.
        let mut grid = grid_rows(2000, 2, 35);
        grid.extend_from_within(..200);
        check_assignment_against_plain(&grid, 2, 9, 10);
    }

    #[test]
    fn seeding_equals_the_plain_seeding() {
        let cases: [(Vec<f32>, usize, usize); 5] = [
            (random_rows(1500, 2, 41), 2, 40),
            (clustered_rows(2000, 25, 42), 25, 70),
            (sparse_histograms(1100, 43), 208, 20),
            (grid_rows(2000, 3, 44), 3, 40),
            (random_rows(2 * CHUNK_ROWS, 1, 45), 1, 50),
        ];
        for (data, dim, k) in &cases {
            for trials in [None, Some(1), Some(3)] {
                let mut params = KMeansParams::new(*k).seed(*k as u64);
                if let Some(trials) = trials {
                    params = params.local_trials(trials);
                }
                let params = params.check().unwrap();
                let want = plain::seed(&params, data, *dim).unwrap();
                assert_eq!(bits(&seed_centres(&params, data, *dim).unwrap()), bits(&want));
            }
        }
    }

    #[test]
    fn fits_equal_the_plain_fits() {
        assert_fit_matches_plain(&clustered_rows(2000, 25, 51), 25, KMeansParams::new(40).seed(2));
        assert_fit_matches_plain(&sparse_histograms(1100, 52), 208, KMeansParams::new(16).seed(3));
        assert_fit_matches_plain(&grid_rows(1500, 2, 53), 2, KMeansParams::new(12).tol(0.0));
        // Very large values: squared distances overflow f32.
        let huge: Vec<f32> = random_rows(600, 4, 54).iter().map(|v| v * 3e19).collect();
        assert_fit_matches_plain(&huge, 4, KMeansParams::new(6).max_iter(5));
        // Tiny values: squared distances in the subnormal range.
        let tiny: Vec<f32> = random_rows(600, 4, 55).iter().map(|v| v * 1e-21).collect();
        assert_fit_matches_plain(&tiny, 4, KMeansParams::new(6).max_iter(20));
    }

    /// Makes [`block_distances`] take its portable path (which gives the same bits), so that
    /// tests on an AVX2 machine cover it too.
    pub(crate) static PORTABLE_ONLY: std::sync::atomic::AtomicBool =
        std::sync::atomic::AtomicBool::new(false);

    #[test]
    fn portable_kernel_fits_equal_the_plain_fits() {
        PORTABLE_ONLY.store(true, std::sync::atomic::Ordering::Relaxed);
        assert_fit_matches_plain(&clustered_rows(1500, 25, 56), 25, KMeansParams::new(30).seed(4));
        assert_fit_matches_plain(&sparse_histograms(800, 57), 208, KMeansParams::new(12).seed(5));
        PORTABLE_ONLY.store(false, std::sync::atomic::Ordering::Relaxed);
    }

    #[test]
    fn block_distances_equal_squared_distance() {
        let mut rng = SplitMix64::new(61);
        for dim in (1..=40).chain([63, 64, 65, 208]) {
            let atoms: Vec<f32> = (0..3 * GROUP * dim)
                .map(|i| if i % 7 == 0 { 0.0 } else { (10.0 * normal(&mut rng)) as f32 })
                .collect();
            let x: Vec<f32> = (0..dim).map(|_| normal(&mut rng) as f32).collect();
            let mut blocked = vec![0f32; atoms.len()];
            for (j, atom) in atoms.chunks_exact(dim).enumerate() {
                for (i, &v) in atom.iter().enumerate() {
                    blocked[(j / GROUP * dim + i) * GROUP + j % GROUP] = v;
                }
            }
            let want: Vec<f32> = atoms.chunks_exact(dim).map(|a| squared_distance(a, &x)).collect();
            let mut got = vec![0f32; 3 * GROUP];
            block_distances(&blocked, &x, &mut got);
            assert_eq!(bits(&got), bits(&want), "dim {dim}");
            block_distances_portable(&blocked, &x, &mut got);
            assert_eq!(bits(&got), bits(&want), "portable, dim {dim}");
            // The same pairs, row-major, several at once.
            for count in [1, 3, PAIRS] {
                let pairs: Vec<(&[f32], &[f32])> =
                    atoms.chunks_exact(dim).take(count).map(|a| (a, &x[..])).collect();
                let mut got = [0f32; PAIRS];
                pair_distances(&pairs, &mut got);
                assert_eq!(bits(&got[..count]), bits(&want[..count]), "pairs, dim {dim}");
            }
        }
    }

    #[test]
    fn recovers_well_separated_gaussian_clusters() {
        let truth: [&[f32]; 4] =
            [&[0.0, 0.0, 0.0], &[10.0, 0.0, 0.0], &[0.0, 10.0, 0.0], &[0.0, 0.0, 10.0]];
        let data = gaussian_blobs(&truth, 50, 0.3, 11);
        let params = KMeansParams::new(4).seed(5).check().unwrap();
        let codebook = fit_codebook(&params, &data, 3).unwrap();
        for (c, centre) in truth.iter().enumerate() {
            let j = codebook.nearest(centre);
            // The mean of 50 points with sigma 0.3 is within ~0.04 per axis; 0.15 is > 3 sigma.
            for (a, t) in codebook.atom(j).iter().zip(centre.iter()) {
                assert!(
                    (a - t).abs() < 0.15,
                    "atom {j} = {:?}, centre {centre:?}",
                    codebook.atom(j)
                );
            }
            assert_eq!(codebook.populations()[j], 50);
            for row in data[c * 150..(c + 1) * 150].chunks_exact(3) {
                assert_eq!(codebook.nearest(row), j);
            }
        }
        let recomputed: f64 = data
            .chunks_exact(3)
            .map(|row| squared_distance(row, codebook.atom(codebook.nearest(row))) as f64)
            .sum();
        assert!((codebook.inertia() - recomputed).abs() <= 1e-9 * recomputed);
    }

    #[test]
    fn same_seed_same_codebook_whatever_the_thread_count() {
        // Several chunks of rows, so that the parallel split matters.
        let data = random_rows(3 * CHUNK_ROWS + 17, 5, 1);
        let params = KMeansParams::new(20).seed(9).check().unwrap();
        let fit_with = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| fit_codebook(&params, &data, 5).unwrap())
        };
        let one = fit_with(1);
        assert_eq!(one, fit_with(2));
        assert_eq!(one, fit_with(3));
        assert_eq!(one, fit_codebook(&params, &data, 5).unwrap());
        assert!(one.iterations() >= 1);
    }

    #[test]
    fn different_seeds_give_different_seedings() {
        let data = random_rows(500, 4, 2);
        let seeding =
            |seed| seed_centres(&KMeansParams::new(8).seed(seed).check().unwrap(), &data, 4);
        assert_eq!(seeding(1).unwrap(), seeding(1).unwrap());
        assert_ne!(seeding(1).unwrap(), seeding(2).unwrap());
    }

    #[test]
    fn seeding_picks_distinct_rows_and_plain_d2_works() {
        let data = random_rows(300, 2, 3);
        for trials in [1, 4] {
            let params = KMeansParams::new(30).local_trials(trials).seed(4).check().unwrap();
            let centres = seed_centres(&params, &data, 2).unwrap();
            let rows: HashSet<Vec<u32>> = centres
                .chunks_exact(2)
                .map(|c| {
                    assert!(data.chunks_exact(2).any(|row| row == c), "a centre is not a row");
                    c.iter().map(|v| v.to_bits()).collect()
                })
                .collect();
            assert_eq!(rows.len(), 30);
        }
    }

    #[test]
    fn d2_sampling_follows_the_running_sum() {
        // Potentials 0, 1, 0, 3: targets in [0, 1) pick row 1, in [1, 4) row 3.
        let closest = [0.0, 1.0, 0.0, 3.0];
        let chunks = [4.0];
        assert_eq!(sample_by_potential(&closest, &chunks, 0.0), 1);
        assert_eq!(sample_by_potential(&closest, &chunks, 0.99), 1);
        assert_eq!(sample_by_potential(&closest, &chunks, 1.0), 3);
        assert_eq!(sample_by_potential(&closest, &chunks, 3.99), 3);
        assert_eq!(sample_by_potential(&closest, &chunks, 4.5), 3);
    }

    #[test]
    fn empty_cluster_takes_the_farthest_row() {
        // Rows 0, 1, 2, 9 all in cluster 0; cluster 1 empty. Row 3 (value 9) is farthest.
        let data = [0.0, 1.0, 2.0, 9.0];
        let mut labels = vec![0, 0, 0, 0];
        let distances = [4.0, 1.0, 0.0, 49.0];
        let (centres, moved) = update_centres(&data, 1, 2, &mut labels, &distances);
        assert_eq!(labels, [0, 0, 0, 1]);
        assert_eq!(centres, [1.0, 9.0]);
        assert_eq!(moved, [3]);
    }

    #[test]
    fn stops_at_max_iter_and_populations_match_nearest() {
        let data = random_rows(2000, 3, 4);
        let params = KMeansParams::new(16).max_iter(1).check().unwrap();
        let codebook = fit_codebook(&params, &data, 3).unwrap();
        assert_eq!(codebook.iterations(), 1);
        let mut counts = [0u64; 16];
        for row in data.chunks_exact(3) {
            counts[codebook.nearest(row)] += 1;
        }
        assert_eq!(codebook.populations(), &counts[..]);
        assert_eq!(codebook.training_size(), 2000);
    }

    #[test]
    fn data_errors_are_input_errors() {
        let params = KMeansParams::new(3).check().unwrap();
        let input_err = |r: Result<Codebook>| matches!(r, Err(Error::Input { .. }));
        assert!(input_err(fit_codebook(&params, &[0.0, 1.0, 2.0, 3.0], 2)), "k > n");
        assert!(input_err(fit_codebook(&params, &[0.0, 1.0, f32::NAN, 3.0, 4.0, 5.0], 2)));
        assert!(input_err(fit_codebook(&params, &[0.0, 1.0, f32::INFINITY], 1)));
        assert!(input_err(fit_codebook(&params, &[0.0; 7], 2)), "length not a multiple");
        assert!(input_err(fit_codebook(&params, &[0.0; 6], 0)), "dim 0");
        // Six rows but only two distinct values.
        assert!(input_err(fit_codebook(&params, &[1.0, 1.0, 1.0, 2.0, 2.0, 2.0], 1)));
    }

    #[test]
    fn bad_parameters_are_parameter_errors() {
        let param_err = |p: KMeansParams| matches!(p.check(), Err(Error::Parameter { .. }));
        assert!(param_err(KMeansParams::new(0)));
        assert!(param_err(KMeansParams::new(2).max_iter(0)));
        assert!(param_err(KMeansParams::new(2).tol(-1e-3)));
        assert!(param_err(KMeansParams::new(2).tol(f64::NAN)));
        assert!(param_err(KMeansParams::new(2).local_trials(0)));
        assert!(KMeansParams::new(2).tol(0.0).local_trials(1).check().is_ok());
        assert_eq!(KMeansParams::new(1).check().unwrap().local_trials(), 2);
        assert_eq!(KMeansParams::new(512).check().unwrap().local_trials(), 8);
    }

    #[test]
    fn nearest_breaks_ties_to_the_lowest_index() {
        let codebook = Codebook::new(1, vec![-1.0, 1.0, 3.0], vec![1, 1, 1]).unwrap();
        assert_eq!(codebook.nearest(&[0.0]), 0);
        assert_eq!(codebook.nearest(&[2.0]), 1);
        assert_eq!(codebook.nearest(&[2.5]), 2);
        assert!(Codebook::new(2, vec![0.0; 3], vec![1]).is_err());
        assert!(Codebook::new(1, vec![0.0; 3], vec![1, 2]).is_err());
        assert!(Codebook::new(1, vec![f32::NAN], vec![1]).is_err());
    }

    #[test]
    fn codebook_serde_round_trip() {
        let data = random_rows(200, 3, 6);
        let codebook = fit_codebook(&KMeansParams::new(5).check().unwrap(), &data, 3).unwrap();
        let json = serde_json::to_string(&codebook).unwrap();
        let back: Codebook = serde_json::from_str(&json).unwrap();
        assert_eq!(back, codebook);
        let broken = json.replace("\"dim\":3", "\"dim\":4");
        assert!(serde_json::from_str::<Codebook>(&broken).is_err());
    }

    #[test]
    fn sample_is_distinct_bounded_and_deterministic() {
        // Every row distinct: frame f, row r holds [f, r]. Frame 3 is empty.
        let rows_in = |f: u32| if f == 3 { 0 } else { 100 + 13 * f };
        let frames: Vec<Vec<f32>> =
            (0..7).map(|f| (0..rows_in(f)).flat_map(|r| [f as f32, r as f32]).collect()).collect();
        let views: Vec<&[f32]> = frames.iter().map(Vec::as_slice).collect();
        let sample = sample_descriptors(&views, 2, 250, 42).unwrap();
        assert_eq!(sample.len(), 250 * 2);
        let keys: Vec<(u32, u32)> =
            sample.chunks_exact(2).map(|r| (r[0] as u32, r[1] as u32)).collect();
        assert!(keys.iter().all(|&(f, r)| f < 7 && r < rows_in(f)));
        // Distinct, and in frame order: strictly increasing keys.
        assert!(keys.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(sample, sample_descriptors(&views, 2, 250, 42).unwrap());
        assert_ne!(sample, sample_descriptors(&views, 2, 250, 43).unwrap());
        // Uniform over all rows: every non-empty frame is represented.
        let frames_hit: HashSet<u32> = keys.iter().map(|&(f, _)| f).collect();
        assert_eq!(frames_hit, HashSet::from([0, 1, 2, 4, 5, 6]));
        // No more rows than max_total: everything, in order.
        assert_eq!(sample_descriptors(&views[..4], 2, 10_000, 1).unwrap(), views[..4].concat());
        let total: usize = views.iter().map(|v| v.len() / 2).sum();
        assert_eq!(sample_descriptors(&views, 2, total, 1).unwrap(), views.concat());
        // One fewer than all: exactly one row left out.
        assert_eq!(sample_descriptors(&views, 2, total - 1, 1).unwrap().len(), (total - 1) * 2);
    }

    #[test]
    fn sample_errors() {
        let frame: &[f32] = &[0.0; 6];
        assert!(matches!(sample_descriptors(&[frame], 2, 0, 1), Err(Error::Parameter { .. })));
        assert!(matches!(sample_descriptors(&[frame], 4, 5, 1), Err(Error::Input { .. })));
        assert!(matches!(sample_descriptors(&[frame], 0, 5, 1), Err(Error::Input { .. })));
    }

    #[test]
    fn squared_distance_matches_the_plain_sum() {
        let a: Vec<f32> = (0..25).map(|i| i as f32 * 0.5).collect();
        let b: Vec<f32> = (0..25).map(|i| (i * i) as f32 * 0.01).collect();
        let plain: f64 = a.iter().zip(&b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
        assert!((squared_distance(&a, &b) as f64 - plain).abs() <= 1e-6 * plain);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn populations_count_nearest_rows(seed in 0u64..1000, n in 10usize..200, k in 1usize..8) {
            let data = random_rows(n, 2, seed);
            let params = KMeansParams::new(k).seed(seed).check().unwrap();
            let codebook = fit_codebook(&params, &data, 2).unwrap();
            let mut counts = vec![0u64; k];
            for row in data.chunks_exact(2) {
                counts[codebook.nearest(row)] += 1;
            }
            prop_assert_eq!(codebook.populations(), &counts[..]);
        }
    }
}
