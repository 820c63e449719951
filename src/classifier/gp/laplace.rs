//! The Laplace approximation for multi-class GP classification with the softmax likelihood
//! (Rasmussen & Williams 2006, "Gaussian Processes for Machine Learning", section 3.5):
//! Newton mode finding with the approximate log marginal likelihood (Algorithm 3.3). The
//! matrices each exact Newton step makes are in `factorisation`; the predictive distribution
//! of the latent values at test points (Algorithm 3.4) is in `posterior`.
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

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{get_global_parallelism, Accum, Mat, MatRef, Par};

use super::factorisation::{cholesky_lower_in_place, convert, factorise, Factorisation, Precision};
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
pub(super) fn times_k(k: MatRef<'_, f64>, a: MatRef<'_, f64>) -> Mat<f64> {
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
    let mut l = f64::take_scratch(n);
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
    f64::put_scratch(l);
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
