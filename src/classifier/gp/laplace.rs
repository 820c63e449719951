//! The Laplace approximation for multi-class GP classification with the softmax likelihood
//! (Rasmussen & Williams 2006, "Gaussian Processes for Machine Learning", section 3.5):
//! Newton mode finding with the approximate log marginal likelihood (Algorithm 3.3) and the
//! predictive distribution of the latent values at test points (Algorithm 3.4).
//!
//! Notation as in R&W: `n` training rows, `C` classes, latent vector `f` of length `Cn` held
//! here as an `n x C` matrix (column `c` is class `c`'s latent function at the training
//! rows), `π` the softmax of each row, `D = diag(π)`, `Π` the `Cn x n` stack of the
//! `diag(π^c)`, `W = D − ΠΠᵀ` the negative Hessian of the log likelihood (eq. 3.38), `K` the
//! block-diagonal prior covariance. All classes share one covariance function, so all `C`
//! blocks of `K` are the same `n x n` matrix `k`.
//!
//! Cost. A factorisation (the `C` Cholesky factors and inverses of Algorithm 3.3 and `M`)
//! costs about `C n³` flops, a product with `K` or with the `E_c` only `C n²`. The mode search
//! therefore spends factorisations sparingly (see [`find_mode`]): a Newton step
//! `a ← a + J⁻¹ ∇Ψ` (with `J = I + W K`) may take `J⁻¹` from a factorisation made at another
//! `f`, or under other hyperparameters, or in single precision (a chord or simplified Newton
//! step, Anderson-accelerated). Such a step still moves towards the same mode, only more
//! slowly; it is kept while it shrinks the gradient fast and does not lower Ψ, and otherwise
//! replaced by a Newton step with a new factorisation. The stopping rule (the gradient at
//! `f`, computed in double precision) does not depend on which steps led there, so the mode,
//! and `log q` from a double-precision factorisation at it, are those of plain Newton to
//! within the gradient tolerance. A search warm-started from the mode of nearby
//! hyperparameters typically needs that one factorisation and a few cheap steps.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{matmul as triangular_matmul, BlockStructure};
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{get_global_parallelism, Accum, Mat, MatMut, MatRef, Par};
use kernels_ref::rng::SplitMix64;
use rayon::prelude::*;

use crate::error::{Error, Result};

/// Newton steps allowed (exact and reused-factorisation ones together); from f = 0 the mode
/// usually takes fewer than 20 exact ones.
const MAX_NEWTON_ITERATIONS: usize = 200;

/// Newton stops once every component of the gradient of Ψ at `f = K a`, which is
/// `y − π − a` (eq. 3.36 with `K⁻¹f = a`), is below this; `a` lies in [−1, 1].
const GRADIENT_TOLERANCE: f64 = 1e-9;

/// Step halvings tried when a full Newton step lowers Ψ: Newton's method can overshoot far
/// from the mode, and the GPML and GPstuff implementations damp it the same way.
const MAX_STEP_HALVINGS: usize = 10;

/// A step with a reused factorisation costs `C n²`, a new (single-precision) factorisation
/// about as much as fifteen such steps; so a reused one is kept while its steps shrink the
/// largest gradient component by at least this factor, and a slower step makes the next one
/// a Newton step with a new factorisation. (On 840 x 539, 5-class problems 0.75 needed the
/// least work; 0.25 spent 60% more factorisations for 30% fewer steps.)
const REUSE_CONTRACTION: f64 = 0.75;

/// Ψ is a sum of `Cn` terms; closer to the mode than about `√ε` a step changes it by less
/// than its rounding error. A step that lowers Ψ by no more than this (relative) and still
/// shrinks the gradient is taken, so that the gradient tolerance can be reached.
const PSI_ROUNDING: f64 = 1e-12;

/// The floating-point types a [`Factorisation`] can be made in: `f64` for everything that
/// enters `log q` or the predictions, `f32` (half the time and memory traffic) for the
/// approximate Jacobians that only steer the mode search.
pub(super) trait Precision:
    faer::traits::ComplexField
    + Copy
    + Send
    + Sync
    + std::ops::Mul<Output = Self>
    + std::ops::Add<Output = Self>
    + std::ops::AddAssign
    + std::ops::MulAssign
{
    /// `x` rounded to this type.
    fn of(x: f64) -> Self;
    /// The value as `f64`.
    fn get(self) -> f64;
    /// Takes the calling thread's scratch matrix of this type (`put = None`) or returns it.
    fn scratch(put: Option<Mat<Self>>) -> Option<Mat<Self>>;
}

impl Precision for f64 {
    fn of(x: f64) -> f64 {
        x
    }
    fn get(self) -> f64 {
        self
    }
    fn scratch(put: Option<Mat<f64>>) -> Option<Mat<f64>> {
        SCRATCH_F64.with(|cell| match put {
            Some(m) => {
                cell.set(Some(m));
                None
            }
            None => cell.take(),
        })
    }
}

impl Precision for f32 {
    fn of(x: f64) -> f32 {
        x as f32
    }
    fn get(self) -> f64 {
        self as f64
    }
    fn scratch(put: Option<Mat<f32>>) -> Option<Mat<f32>> {
        SCRATCH_F32.with(|cell| match put {
            Some(m) => {
                cell.set(Some(m));
                None
            }
            None => cell.take(),
        })
    }
}

/// `m` in precision `T`.
pub(super) fn convert<T: Precision>(m: MatRef<'_, f64>) -> Mat<T> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| T::of(m[(i, j)]))
}

/// The matrices Algorithm 3.3 builds at one `f`, which Algorithm 3.4 reuses at the mode.
///
/// R&W's `E_c = D_c^½ (I + D_c^½ k D_c^½)⁻¹ D_c^½` is kept as its triangular square root:
/// with `L_c` the Cholesky factor of `B_c = I + D_c^½ k D_c^½`, `E_c = Y_cᵀ Y_c` for
/// `Y_c = L_c⁻¹ D_c^½` (lower triangular), so a product with `E_c` is two triangular products
/// and `E_c` itself is never formed.
#[derive(Clone)]
pub(super) struct Factorisation<T: Precision = f64> {
    /// `Y_c = L_c⁻¹ D_c^½`, one lower triangular `n x n` matrix per class (the strict upper
    /// triangle is not used).
    pub(super) y: Vec<Mat<T>>,
    /// Lower Cholesky factor of `Σ_c E_c` (R&W's `M`).
    pub(super) m_lower: Mat<T>,
    /// `½ log|I_Cn + W^½ K W^½|`.
    pub(super) half_log_det: f64,
}

/// Cholesky factor of the lower triangle of `a` in place, as `Mat::llt` computes it (the
/// strict upper triangle is left as it was and must not be read); `None` if `a` is not
/// positive definite.
fn cholesky_lower_in_place<T: Precision>(a: MatMut<'_, T>, par: Par) -> Option<()> {
    let n = a.nrows();
    let mut mem = MemBuffer::new(cholesky_in_place_scratch::<T>(n, par, Default::default()));
    cholesky_in_place(a, Default::default(), par, MemStack::new(&mut mem), Default::default())
        .ok()
        .map(|_| ())
}

thread_local! {
    /// A square scratch matrix per thread and precision for [`class_factor`], kept between
    /// calls: a fresh `n x n` allocation costs page faults comparable to a tenth of the
    /// factorisation.
    static SCRATCH_F64: std::cell::Cell<Option<Mat<f64>>> = const { std::cell::Cell::new(None) };
    static SCRATCH_F32: std::cell::Cell<Option<Mat<f32>>> = const { std::cell::Cell::new(None) };
}

/// One class's part of [`factorise`]: `Y_c` and `Σ_i log L_ii` for the Cholesky factor `L`
/// of `B_c = I + D_c^½ k D_c^½`, where `sqrt_pi` is the diagonal of `D_c^½`.
fn class_factor<T: Precision>(k: MatRef<'_, T>, sqrt_pi: &[T], par: Par) -> Result<(Mat<T>, f64)> {
    let n = sqrt_pi.len();
    let mut l = T::scratch(None)
        .filter(|m| m.nrows() == n && m.ncols() == n)
        .unwrap_or_else(|| Mat::zeros(n, n));
    // The lower triangle of B_c, then its Cholesky factor in place.
    for j in 0..n {
        let s_j = sqrt_pi[j];
        let k_j = k.col(j).try_as_col_major().expect("a column-major kernel matrix").as_slice();
        let l_j = l.col_as_slice_mut(j);
        for i in j..n {
            l_j[i] = sqrt_pi[i] * k_j[i] * s_j;
        }
        l_j[j] += T::of(1.0);
    }
    let factored = cholesky_lower_in_place(l.as_mut(), par);
    let result = factored
        .ok_or_else(|| {
            Error::input("GP Laplace: I + D^1/2 K D^1/2 is not positive definite (bad kernel)")
        })
        .map(|()| {
            let log_det = (0..n).map(|i| l[(i, i)].get().ln()).sum::<f64>();
            // Y_c = L⁻¹ D^½: the columns of L⁻¹ scaled.
            let mut y = Mat::<T>::zeros(n, n);
            invert_lower_triangular(y.as_mut(), l.as_ref(), par);
            for (j, &s_j) in sqrt_pi.iter().enumerate() {
                for v in &mut y.col_as_slice_mut(j)[j..] {
                    *v *= s_j;
                }
            }
            (y, log_det)
        });
    T::scratch(Some(l));
    result
}

/// The factorisations of each iteration of Algorithm 3.3: `E_c` (as `Y_c`), `M` and the log
/// determinant at the class probabilities `pi` (`n x C`), for the covariance `k`.
///
/// The log determinant is exact: with `Π = DR` and `Σ_c π_i^c = 1`,
/// `|I + KW| = Π_c |I + D_c^½ k D_c^½| · |Σ_c E_c|` (matrix determinant lemma, using
/// `E K D = D − E`), so `½ log|B| = Σ_c z_c + Σ_i log M_ii`, the same as GPstuff's
/// `gpla_softmax_e` computes. A unit test checks it against the dense determinant.
///
/// Each class costs a Cholesky factorisation, a triangular inverse and a triangular product
/// `Y_cᵀ Y_c` (`n³` flops in all, LAPACK's `potrf` and `potri`). The classes' factorisations
/// and inverses run in parallel, the products into `M` one after another, each in parallel.
pub(super) fn factorise<T: Precision>(
    k: MatRef<'_, T>,
    pi: MatRef<'_, f64>,
) -> Result<Factorisation<T>> {
    let (n, n_classes) = pi.shape();
    let par = get_global_parallelism();
    let sqrt_pi = |c: usize| -> Vec<T> { (0..n).map(|i| T::of(pi[(i, c)].sqrt())).collect() };
    let blocks: Vec<Result<(Mat<T>, f64)>> = match par {
        Par::Seq => (0..n_classes).map(|c| class_factor(k, &sqrt_pi(c), par)).collect(),
        Par::Rayon(_) => {
            (0..n_classes).into_par_iter().map(|c| class_factor(k, &sqrt_pi(c), Par::Seq)).collect()
        }
    };
    let mut y = Vec::with_capacity(n_classes);
    let mut half_log_det = 0.0;
    for block in blocks {
        let (y_c, log_det) = block?;
        half_log_det += log_det;
        y.push(y_c);
    }
    // M: the lower triangle of Σ_c Y_cᵀ Y_c, factorised in place.
    let mut m_lower = Mat::<T>::zeros(n, n);
    for y_c in &y {
        triangular_matmul(
            m_lower.as_mut(),
            BlockStructure::TriangularLower,
            Accum::Add,
            y_c.transpose(),
            BlockStructure::TriangularUpper,
            y_c.as_ref(),
            BlockStructure::TriangularLower,
            T::of(1.0),
            par,
        );
    }
    cholesky_lower_in_place(m_lower.as_mut(), par).ok_or_else(|| {
        Error::input("GP Laplace: sum of E_c is not positive definite (probabilities underflow)")
    })?;
    for j in 1..n {
        m_lower.col_as_slice_mut(j)[..j].fill(T::of(0.0));
    }
    half_log_det += (0..n).map(|i| m_lower[(i, i)].get().ln()).sum::<f64>();
    Ok(Factorisation { y, m_lower, half_log_det })
}

impl<T: Precision> Factorisation<T> {
    /// `(I + W K)⁻¹ v` for an `n x C` matrix `v`, where `W` is the one this factorisation was
    /// made at and `k` the covariance it was made for: `v − (K + W⁻¹)⁻¹ K v` with
    /// `(K + W⁻¹)⁻¹ = E − E R M⁻ᵀ M⁻¹ Rᵀ E` (the inner part of Algorithm 3.3's Newton step).
    /// At another `W` or covariance it is an approximate inverse of `I + W K`.
    pub(super) fn solve_jacobian(&self, k: MatRef<'_, T>, v: MatRef<'_, f64>) -> Mat<f64> {
        let (n, n_classes) = v.shape();
        let par = get_global_parallelism();
        let v_t = convert::<T>(v);
        let mut kv = Mat::<T>::zeros(n, n_classes);
        matmul(kv.as_mut(), Accum::Replace, k, v_t.as_ref(), T::of(1.0), par);
        // c = E K v, block by block.
        let c = self.times_e(kv.as_ref());
        // s = M⁻ᵀ M⁻¹ Rᵀ c; Rᵀ c sums the classes' blocks.
        let mut s = Mat::from_fn(n, 1, |i, _| {
            let mut total = T::of(0.0);
            for cls in 0..n_classes {
                total += c[(i, cls)];
            }
            total
        });
        solve_lower_triangular_in_place(self.m_lower.as_ref(), s.as_mut(), par);
        solve_upper_triangular_in_place(self.m_lower.as_ref().transpose(), s.as_mut(), par);
        let s_all = Mat::from_fn(n, n_classes, |i, _| s[(i, 0)]);
        let d = self.times_e(s_all.as_ref());
        Mat::from_fn(n, n_classes, |i, cls| v[(i, cls)] - c[(i, cls)].get() + d[(i, cls)].get())
    }

    /// Column `c` of the result is `E_c v_c` (the classes in parallel: each product reads a
    /// whole `Y_c`).
    fn times_e(&self, v: MatRef<'_, T>) -> Mat<T> {
        let n = v.nrows();
        let each = |(c, out_c): (usize, faer::ColMut<'_, T>)| {
            let y_c = self.y[c].as_ref();
            let mut u = Mat::<T>::zeros(n, 1);
            triangular_matmul(
                u.as_mut(),
                BlockStructure::Rectangular,
                Accum::Replace,
                y_c,
                BlockStructure::TriangularLower,
                v.col(c).as_mat(),
                BlockStructure::Rectangular,
                T::of(1.0),
                Par::Seq,
            );
            triangular_matmul(
                out_c.as_mat_mut(),
                BlockStructure::Rectangular,
                Accum::Replace,
                y_c.transpose(),
                BlockStructure::TriangularUpper,
                u.as_ref(),
                BlockStructure::Rectangular,
                T::of(1.0),
                Par::Seq,
            );
        };
        let mut out = Mat::<T>::zeros(n, v.ncols());
        match get_global_parallelism() {
            Par::Seq => out.col_iter_mut().enumerate().for_each(each),
            Par::Rayon(_) => out.par_col_iter_mut().enumerate().for_each(each),
        }
        out
    }

    /// The same factorisation in precision `U`.
    pub(super) fn to_precision<U: Precision>(&self) -> Factorisation<U> {
        let cast = |m: &Mat<T>| {
            Mat::from_fn(m.nrows(), m.ncols(), |i, j| {
                if i >= j {
                    U::of(m[(i, j)].get())
                } else {
                    U::of(0.0)
                }
            })
        };
        Factorisation {
            y: self.y.iter().map(cast).collect(),
            m_lower: cast(&self.m_lower),
            half_log_det: self.half_log_det,
        }
    }
}

impl Factorisation<f64> {
    /// `E_c b` and `bᵀ E_c b` (per column) for class `c` and an `n x m` matrix `b`.
    fn e_times(&self, c: usize, b: MatRef<'_, f64>, par: Par) -> (Mat<f64>, Vec<f64>) {
        let y_c = self.y[c].as_ref();
        let mut u = Mat::<f64>::zeros(b.nrows(), b.ncols());
        triangular_matmul(
            u.as_mut(),
            BlockStructure::Rectangular,
            Accum::Replace,
            y_c,
            BlockStructure::TriangularLower,
            b,
            BlockStructure::Rectangular,
            1.0,
            par,
        );
        let quad = (0..b.ncols()).map(|j| u.col(j).squared_norm_l2()).collect();
        let mut out = Mat::<f64>::zeros(b.nrows(), b.ncols());
        triangular_matmul(
            out.as_mut(),
            BlockStructure::Rectangular,
            Accum::Replace,
            y_c.transpose(),
            BlockStructure::TriangularUpper,
            u.as_ref(),
            BlockStructure::Rectangular,
            1.0,
            par,
        );
        (out, quad)
    }
}

/// The softmax of every row of `f` (eq. 3.34), shifted by the row maximum so that `exp`
/// cannot overflow.
pub(super) fn softmax_rows(f: MatRef<'_, f64>) -> Mat<f64> {
    let (n, n_classes) = f.shape();
    let mut pi = Mat::<f64>::zeros(n, n_classes);
    for i in 0..n {
        let max = (0..n_classes).map(|c| f[(i, c)]).fold(f64::NEG_INFINITY, f64::max);
        let mut total = 0.0;
        for c in 0..n_classes {
            let e = (f[(i, c)] - max).exp();
            pi[(i, c)] = e;
            total += e;
        }
        for c in 0..n_classes {
            pi[(i, c)] /= total;
        }
    }
    pi
}

/// `log Σ_c exp(v_c)` without overflow.
fn log_sum_exp(v: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = v.clone().fold(f64::NEG_INFINITY, f64::max);
    max + v.map(|x| (x - max).exp()).sum::<f64>().ln()
}

/// `Ψ(f) = −½ aᵀf + yᵀf − Σ_i log Σ_c exp f_i^c` for `f = K a` (eq. 3.35 up to the constant
/// `−½ log|K| − Cn/2 log 2π`, with `fᵀK⁻¹f = aᵀf` so that K need not be invertible).
fn psi(a: MatRef<'_, f64>, f: MatRef<'_, f64>, labels: &[usize]) -> f64 {
    let (n, n_classes) = f.shape();
    let mut quadratic = 0.0;
    for c in 0..n_classes {
        for i in 0..n {
            quadratic += a[(i, c)] * f[(i, c)];
        }
    }
    let data: f64 =
        (0..n).map(|i| f[(i, labels[i])] - log_sum_exp((0..n_classes).map(|c| f[(i, c)]))).sum();
    -0.5 * quadratic + data
}

/// `k a` for an `n x C` matrix `a`: all blocks of `K` are `k`.
fn times_k(k: MatRef<'_, f64>, a: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), a.ncols());
    matmul(out.as_mut(), Accum::Replace, k, a, 1.0, get_global_parallelism());
    out
}

/// The gradient of Ψ at `f = K a` with `π = softmax(f)`: `y − π − a`.
fn gradient(a: MatRef<'_, f64>, pi: MatRef<'_, f64>, labels: &[usize]) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols(), |i, c| {
        let y = if labels[i] == c { 1.0 } else { 0.0 };
        y - pi[(i, c)] - a[(i, c)]
    })
}

/// Largest absolute entry.
fn max_abs(m: MatRef<'_, f64>) -> f64 {
    let mut worst: f64 = 0.0;
    for c in 0..m.ncols() {
        for i in 0..m.nrows() {
            worst = worst.max(m[(i, c)].abs());
        }
    }
    worst
}

/// Relative jitter of [`solve_jittered`].
const JITTER: f64 = 1e-8;

/// An approximation of `k⁻¹ b`: `(k + ε I)⁻¹ b` with `ε` = [`JITTER`] times the mean
/// diagonal, which keeps the Cholesky factorisation of a singular or ill-conditioned `k` (a
/// linear kernel with fewer features than rows, a long RBF length scale) well defined;
/// `None` if it still fails. It only serves as a start: the caller recomputes `f = k a`.
fn solve_jittered(k: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let n = k.nrows();
    let mean_diagonal = (0..n).map(|i| k[(i, i)]).sum::<f64>() / n as f64;
    let jitter = JITTER * mean_diagonal.max(f64::MIN_POSITIVE);
    let par = get_global_parallelism();
    let mut l = f64::scratch(None)
        .filter(|m| m.nrows() == n && m.ncols() == n)
        .unwrap_or_else(|| Mat::zeros(n, n));
    for j in 0..n {
        let k_j = k.col(j).try_as_col_major().expect("a column-major kernel matrix").as_slice();
        let l_j = l.col_as_slice_mut(j);
        l_j[j..].copy_from_slice(&k_j[j..]);
        l_j[j] += jitter;
    }
    let solved = cholesky_lower_in_place(l.as_mut(), par).map(|()| {
        let mut x = b.to_owned();
        solve_lower_triangular_in_place(l.as_ref(), x.as_mut(), par);
        solve_upper_triangular_in_place(l.as_ref().transpose(), x.as_mut(), par);
        x
    });
    f64::scratch(Some(l));
    solved.filter(|x| x.as_ref().is_all_finite())
}

/// A point of the mode search with what the stopping rule and the next step need.
struct Iterate {
    a: Mat<f64>,
    f: Mat<f64>,
    psi: f64,
    pi: Mat<f64>,
    g: Mat<f64>,
    g_max: f64,
}

impl Iterate {
    fn new(a: Mat<f64>, f: Mat<f64>, labels: &[usize]) -> Iterate {
        let psi = psi(a.as_ref(), f.as_ref(), labels);
        let pi = softmax_rows(f.as_ref());
        let g = gradient(a.as_ref(), pi.as_ref(), labels);
        let g_max = max_abs(g.as_ref());
        Iterate { a, f, psi, pi, g, g_max }
    }
}

/// Steps with a reused factorisation, kept for Anderson acceleration.
const ANDERSON_DEPTH: usize = 4;

/// Anderson acceleration (Walker & Ni 2011) of the fixed-point iteration `a ← a + r(a)`
/// with `r = J̃⁻¹ (y − π − a)` for a fixed approximate Jacobian `J̃`: it combines the last
/// steps so as to minimise the linearised next step, which near the mode is GMRES on the
/// Newton equation preconditioned by `J̃`. An extrapolated point is only a candidate: the
/// mode search keeps it only if it improves like a plain step must.
#[derive(Default)]
struct Anderson {
    /// Earlier points `a_i` and their steps `r_i`, the newest last.
    points: Vec<(Mat<f64>, Mat<f64>)>,
}

impl Anderson {
    fn clear(&mut self) {
        self.points.clear();
    }

    fn push(&mut self, a: Mat<f64>, r: Mat<f64>) {
        if self.points.len() == ANDERSON_DEPTH {
            self.points.remove(0);
        }
        self.points.push((a, r));
    }

    /// `a + r − Σ_i γ_i ((a + r) − (a_i + r_i))` with `γ` minimising
    /// `|r − Σ_i γ_i (r − r_i)|`; `None` without history or for a degenerate fit.
    fn extrapolate(&self, a: MatRef<'_, f64>, r: MatRef<'_, f64>) -> Option<Mat<f64>> {
        let m = self.points.len();
        if m == 0 {
            return None;
        }
        let (rows, cols) = r.shape();
        let dr: Vec<Mat<f64>> = self.points.iter().map(|(_, r_i)| r - r_i).collect();
        let dot = |x: MatRef<'_, f64>, y: MatRef<'_, f64>| -> f64 {
            (0..cols).map(|c| (0..rows).map(|i| x[(i, c)] * y[(i, c)]).sum::<f64>()).sum()
        };
        let mut gram = Mat::from_fn(m, m, |i, j| dot(dr[i].as_ref(), dr[j].as_ref()));
        let trace = (0..m).map(|i| gram[(i, i)]).sum::<f64>();
        if !(trace > 0.0 && trace.is_finite()) {
            return None;
        }
        for i in 0..m {
            gram[(i, i)] += 1e-12 * trace;
        }
        let rhs = Mat::from_fn(m, 1, |i, _| dot(dr[i].as_ref(), r));
        let mut gamma = rhs;
        let llt = gram.llt(faer::Side::Lower).ok()?;
        solve_lower_triangular_in_place(llt.L(), gamma.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(llt.L().transpose(), gamma.as_mut(), Par::Seq);
        let mut next = Mat::from_fn(rows, cols, |i, c| a[(i, c)] + r[(i, c)]);
        for (k, (a_k, r_k)) in self.points.iter().enumerate() {
            let gk = gamma[(k, 0)];
            for c in 0..cols {
                for i in 0..rows {
                    next[(i, c)] -= gk * (a[(i, c)] + r[(i, c)] - a_k[(i, c)] - r_k[(i, c)]);
                }
            }
        }
        next.as_ref().is_all_finite().then_some(next)
    }
}

/// The posterior mode and what Algorithm 3.3 returns with it.
pub(super) struct Mode {
    /// `a` with `f̂ = K a`; at convergence `a = y − π̂`.
    pub(super) alpha: Mat<f64>,
    /// `f̂`, `n x C`.
    pub(super) latent: Mat<f64>,
    /// `log q(y | X, θ) = Ψ(f̂) − ½ log|I + W^½ K W^½|` (eq. 3.44 with the constants of
    /// Ψ cancelled).
    pub(super) log_marginal_likelihood: f64,
    /// Newton steps taken (exact and with a reused factorisation).
    pub(super) newton_iterations: usize,
    /// Algorithm 3.3's matrices at `f̂`, which the predictions need.
    pub(super) factorisation: Factorisation,
    /// The covariance in single precision, for a later search that starts from this mode.
    pub(super) kernel_f32: Mat<f32>,
}

/// Where a mode search may start: a mode found under another covariance `kernel`, and its
/// factorisation (both in single precision: they only steer the search).
#[derive(Clone, Copy)]
pub(super) struct WarmStart<'a> {
    /// `a` of the mode.
    pub(super) alpha: MatRef<'a, f64>,
    /// `f̂ = K_warm a`.
    pub(super) latent: MatRef<'a, f64>,
    pub(super) kernel: MatRef<'a, f32>,
    pub(super) factorisation: &'a Factorisation<f32>,
}

/// A factorisation that Newton steps use for `J⁻¹`, with the covariance it was made for.
enum Jacobian<'a> {
    Single(&'a Factorisation<f32>, MatRef<'a, f32>),
    Double(&'a Factorisation<f64>, MatRef<'a, f64>),
}

impl Jacobian<'_> {
    fn solve(&self, v: MatRef<'_, f64>) -> Mat<f64> {
        match self {
            Jacobian::Single(fac, k) => fac.solve_jacobian(*k, v),
            Jacobian::Double(fac, k) => fac.solve_jacobian(*k, v),
        }
    }
}

/// A factorisation made during the search: in single precision unless that failed.
enum Made {
    Single(Factorisation<f32>),
    Double(Factorisation<f64>),
}

/// Algorithm 3.3: Newton's method for the mode of `p(f | X, y)` under the covariance `k`
/// (shared by all classes).
///
/// With a warm start it starts from the best (largest Ψ) of `f = 0`, `f = K a_warm` and
/// `f = f̂_warm` (with `a = (K + εI)⁻¹ f̂_warm`, then `f = K a`), else from `f = 0`. Ψ is
/// concave with one maximum, so every start reaches the same mode; a good one only saves
/// steps.
///
/// Each step is `a ← a + J⁻¹ (y − π − a)`, the Newton step of R&W Algorithm 3.3 (there
/// written `a = J⁻¹ (W f + y − π)`, the same vector) with `J = I + W K`. `J⁻¹` comes from a
/// [`Factorisation`]: a new one made at the current `f` in single precision (then the step
/// is Newton's to about single precision, and is halved while it lowers Ψ as in GPML), or
/// the one last made, or the warm start's, while steps with it (Anderson-accelerated) shrink
/// the gradient by at least [`REUSE_CONTRACTION`] and do not lower Ψ. The gradient itself,
/// `f = K a` and Ψ are always computed in double precision, so which factorisations steered
/// the search only changes how fast it converges: it stops when every gradient component is
/// at most [`GRADIENT_TOLERANCE`], or when not even a new factorisation's step improves `f`
/// any more, and `log q` comes from a new double-precision factorisation at the final `f`.
pub(super) fn find_mode(
    k: MatRef<'_, f64>,
    labels: &[usize],
    n_classes: usize,
    warm_start: Option<WarmStart<'_>>,
) -> Result<Mode> {
    let n = k.nrows();
    let k32 = convert::<f32>(k);
    let mut a = Mat::<f64>::zeros(n, n_classes);
    let mut f = Mat::<f64>::zeros(n, n_classes);
    let mut psi_now = psi(a.as_ref(), f.as_ref(), labels);
    if let Some(start) = warm_start {
        // Besides f = 0: the warm start's a under the new covariance (f = K a), and the warm
        // start's f itself, whose class probabilities, and so W, are those of the warm
        // start's factorisation.
        let f_same_a = times_k(k, start.alpha);
        let mut candidates = vec![(start.alpha.to_owned(), f_same_a)];
        if let Some(a_same_f) = solve_jittered(k, start.latent) {
            let f_same_f = times_k(k, a_same_f.as_ref());
            candidates.push((a_same_f, f_same_f));
        }
        for (a_try, f_try) in candidates {
            let psi_try = psi(a_try.as_ref(), f_try.as_ref(), labels);
            if psi_try > psi_now {
                a = a_try;
                f = f_try;
                psi_now = psi_try;
            }
        }
    }
    let mut pi = softmax_rows(f.as_ref());
    let mut g = gradient(a.as_ref(), pi.as_ref(), labels);
    let mut g_max = max_abs(g.as_ref());
    let mut iterations = 0;
    // The factorisation made last, and whether the next step must make a new one.
    let mut made: Option<Made> = None;
    let mut refactorise = warm_start.is_none();
    let mut history = Anderson::default();
    let evaluate = |a_new: Mat<f64>| -> Iterate {
        let f_new = times_k(k, a_new.as_ref());
        Iterate::new(a_new, f_new, labels)
    };
    while iterations < MAX_NEWTON_ITERATIONS && g_max > GRADIENT_TOLERANCE {
        let exact = refactorise;
        if exact {
            made = Some(match factorise::<f32>(k32.as_ref(), pi.as_ref()) {
                Ok(fac) => Made::Single(fac),
                Err(_) => Made::Double(factorise::<f64>(k, pi.as_ref())?),
            });
            history.clear();
        }
        let jacobian = match (&made, warm_start) {
            (Some(Made::Single(fac)), _) => Jacobian::Single(fac, k32.as_ref()),
            (Some(Made::Double(fac)), _) => Jacobian::Double(fac, k),
            (None, Some(start)) => Jacobian::Single(start.factorisation, start.kernel),
            (None, None) => unreachable!("the first step without a warm start makes one"),
        };
        let step = jacobian.solve(g.as_ref());
        let slack = PSI_ROUNDING * psi_now.abs().max(1.0);
        let improves = |next: &Iterate| {
            next.psi > psi_now || (next.psi >= psi_now - slack && next.g_max < g_max)
        };
        // With a reused factorisation, first the Anderson extrapolation of the last steps.
        let mut next = history
            .extrapolate(a.as_ref(), step.as_ref())
            .map(evaluate)
            .filter(|next| improves(next));
        if next.is_none() {
            let mut plain = evaluate(&a + &step);
            if exact {
                let mut halvings = 0;
                // f = K a is linear in a, so halving a halves the step in f too.
                while (plain.psi < psi_now - slack || plain.psi.is_nan())
                    && halvings < MAX_STEP_HALVINGS
                {
                    let a_half =
                        Mat::from_fn(n, n_classes, |i, c| 0.5 * (a[(i, c)] + plain.a[(i, c)]));
                    let f_half =
                        Mat::from_fn(n, n_classes, |i, c| 0.5 * (f[(i, c)] + plain.f[(i, c)]));
                    plain = Iterate::new(a_half, f_half, labels);
                    halvings += 1;
                }
            }
            next = Some(plain).filter(|next| improves(next));
        }
        let Some(next) = next else {
            if exact {
                // No step increases Ψ in floating point any more: this is the mode as closely
                // as it can be computed.
                break;
            }
            refactorise = true;
            continue;
        };
        iterations += 1;
        refactorise = next.g_max > REUSE_CONTRACTION * g_max;
        history.push(a, step);
        a = next.a;
        f = next.f;
        psi_now = next.psi;
        pi = next.pi;
        g = next.g;
        g_max = next.g_max;
    }
    let factorisation = factorise::<f64>(k, pi.as_ref())?;
    let log_marginal_likelihood = psi_now - factorisation.half_log_det;
    if !log_marginal_likelihood.is_finite() {
        return Err(Error::input("GP Laplace: log marginal likelihood is not finite"));
    }
    Ok(Mode {
        alpha: a,
        latent: f,
        log_marginal_likelihood,
        newton_iterations: iterations,
        factorisation,
        kernel_f32: k32,
    })
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::DenseSolveCore;
    use faer::Side;

    /// A small RBF kernel matrix on random 2-D points and labels.
    fn problem(n: usize, n_classes: usize, seed: u64) -> (Mat<f64>, Vec<usize>) {
        let mut rng = SplitMix64::new(seed);
        let points: Vec<[f64; 2]> =
            (0..n).map(|_| [rng.next_f64() * 3.0, rng.next_f64() * 3.0]).collect();
        let labels: Vec<usize> =
            (0..n).map(|i| if i < n_classes { i } else { rng.below(n_classes) }).collect();
        let k = Mat::from_fn(n, n, |i, j| {
            let d2 = (points[i][0] - points[j][0]).powi(2) + (points[i][1] - points[j][1]).powi(2);
            2.0 * (-d2 / 2.0).exp()
        });
        (k, labels)
    }

    /// The Cn x Cn block-diagonal matrix with `n_classes` copies of `k`.
    fn dense_block_diagonal(k: MatRef<'_, f64>, n_classes: usize) -> Mat<f64> {
        let n = k.nrows();
        let big = n * n_classes;
        Mat::from_fn(big, big, |p, q| if p / n == q / n { k[(p % n, q % n)] } else { 0.0 })
    }

    /// W = D - Pi Pi^T (R&W eq. 3.38) as a dense Cn x Cn matrix, class-major.
    fn dense_w(pi: MatRef<'_, f64>, n: usize, n_classes: usize) -> Mat<f64> {
        let big = n * n_classes;
        Mat::from_fn(big, big, |p, q| {
            let (c, i, d, j) = (p / n, p % n, q / n, q % n);
            if i != j {
                0.0
            } else {
                (if c == d { pi[(i, c)] } else { 0.0 }) - pi[(i, c)] * pi[(i, d)]
            }
        })
    }

    #[test]
    fn log_determinant_matches_dense_computation() {
        let (n, n_classes) = (7, 3);
        let (k, _) = problem(n, n_classes, 1);
        let mut rng = SplitMix64::new(2);
        let f = Mat::from_fn(n, n_classes, |_, _| 2.0 * rng.next_f64() - 1.0);
        let pi = softmax_rows(f.as_ref());
        let fac = factorise(k.as_ref(), pi.as_ref()).unwrap();
        // |I + KW| = |K| |K⁻¹ + W| with the dense Cn x Cn block-diagonal K and W = D − ΠΠᵀ.
        let k_big = dense_block_diagonal(k.as_ref(), n_classes);
        let w = dense_w(pi.as_ref(), n, n_classes);
        let log_det = |m: &Mat<f64>| {
            let l = m.llt(Side::Lower).unwrap();
            2.0 * (0..m.nrows()).map(|i| l.L()[(i, i)].ln()).sum::<f64>()
        };
        let k_inv = k_big.llt(Side::Lower).unwrap().inverse();
        let dense = log_det(&k_big) + log_det(&(&k_inv + &w));
        assert!(
            (2.0 * fac.half_log_det - dense).abs() < 1e-8,
            "{} vs {dense}",
            2.0 * fac.half_log_det
        );
    }

    #[test]
    fn warm_and_cold_starts_reach_the_same_mode() {
        let (k, labels) = problem(30, 3, 3);
        let cold = find_mode(k.as_ref(), &labels, 3, None).unwrap();
        let nudged = Mat::from_fn(30, 3, |i, c| cold.alpha[(i, c)] * 0.7);
        let nudged_latent = times_k(k.as_ref(), nudged.as_ref());
        let single = cold.factorisation.to_precision::<f32>();
        let start = WarmStart {
            alpha: nudged.as_ref(),
            latent: nudged_latent.as_ref(),
            kernel: cold.kernel_f32.as_ref(),
            factorisation: &single,
        };
        let warm = find_mode(k.as_ref(), &labels, 3, Some(start)).unwrap();
        assert!(warm.newton_iterations < cold.newton_iterations);
        assert!((warm.log_marginal_likelihood - cold.log_marginal_likelihood).abs() < 1e-9);
        for c in 0..3 {
            for i in 0..30 {
                assert!((warm.latent[(i, c)] - cold.latent[(i, c)]).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn predictive_covariance_matches_dense_formula() {
        let (n, n_classes) = (6, 3);
        let (k, labels) = problem(n + 1, n_classes, 4);
        // The last point is the test point.
        let k_train = Mat::from_fn(n, n, |i, j| k[(i, j)]);
        let k_star = Mat::from_fn(n, 1, |i, _| k[(i, n)]);
        let mode = find_mode(k_train.as_ref(), &labels[..n], n_classes, None).unwrap();
        let pi = softmax_rows(mode.latent.as_ref());
        let posterior = Posterior::new(mode.latent.as_ref(), &labels[..n], mode.factorisation);
        let (_, covs) = posterior.latent_moments(k_star.as_ref(), &[k[(n, n)]]);
        // cov(f*) = k** I − Q*ᵀ W (I + K W)⁻¹ Q* with everything dense.
        let big = n * n_classes;
        let k_big = dense_block_diagonal(k_train.as_ref(), n_classes);
        let w = dense_w(pi.as_ref(), n, n_classes);
        let i_plus_kw = Mat::from_fn(big, big, |p, q| if p == q { 1.0 } else { 0.0 }) + &k_big * &w;
        let inverse = i_plus_kw.partial_piv_lu().inverse();
        let middle = &w * &inverse;
        let q_star =
            Mat::from_fn(big, n_classes, |p, c| if p / n == c { k_star[(p % n, 0)] } else { 0.0 });
        let reduction = q_star.transpose() * &middle * &q_star;
        for c in 0..n_classes {
            for d in 0..n_classes {
                let dense = if c == d { k[(n, n)] } else { 0.0 } - reduction[(c, d)];
                assert!((covs[0][c * n_classes + d] - dense).abs() < 1e-9, "{c},{d}");
            }
        }
    }

    #[test]
    fn expected_softmax_of_a_point_mass_is_the_softmax() {
        let mean = [0.5, -1.0, 2.0];
        let p = expected_softmax(&mean, &[0.0; 9], 10, 1);
        let exact = softmax_rows(Mat::from_fn(1, 3, |_, c| mean[c]).as_ref());
        for c in 0..3 {
            assert!((p[c] - exact[(0, c)]).abs() < 1e-15);
        }
        // A wide, symmetric spread pulls the probabilities towards each other.
        let wide = expected_softmax(&[1.0, 0.0], &[25.0, 0.0, 0.0, 25.0], 2000, 2);
        assert!(wide[0] > 0.5 && wide[0] < 0.6, "{wide:?}");
        assert!((wide.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
