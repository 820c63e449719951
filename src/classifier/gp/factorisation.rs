//! The matrices of one Newton step of R&W Algorithm 3.3 ([`Factorisation`]), in double or
//! single precision, and the products and solves made with them.

use std::cell::Cell;
use std::thread::LocalKey;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{matmul as triangular_matmul, BlockStructure};
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{get_global_parallelism, Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::error::{Error, Result};

/// The floating-point types a [`Factorisation`] can be made in: `f64` for everything that
/// enters `log q` or the predictions, `f32` (half the time and memory traffic) for the
/// approximate Jacobians that only steer the mode search.
pub(super) trait Precision:
    faer::traits::ComplexField
    + Copy
    + Send
    + Sync
    + 'static
    + std::ops::Mul<Output = Self>
    + std::ops::Add<Output = Self>
    + std::ops::AddAssign
    + std::ops::MulAssign
{
    /// `x` rounded to this type.
    fn of(x: f64) -> Self;
    /// The value as `f64`.
    fn get(self) -> f64;
    /// The calling thread's scratch matrix of this type.
    fn scratch_cell() -> &'static LocalKey<Cell<Option<Mat<Self>>>>;

    /// The calling thread's scratch matrix if it is `n x n`, else a new one (of zeros); give
    /// it back with [`Precision::put_scratch`].
    fn take_scratch(n: usize) -> Mat<Self> {
        Self::scratch_cell()
            .with(Cell::take)
            .filter(|m| m.nrows() == n && m.ncols() == n)
            .unwrap_or_else(|| Mat::zeros(n, n))
    }

    /// Keeps `m` as the calling thread's scratch matrix.
    fn put_scratch(m: Mat<Self>) {
        Self::scratch_cell().with(|cell| cell.set(Some(m)));
    }
}

impl Precision for f64 {
    fn of(x: f64) -> f64 {
        x
    }
    fn get(self) -> f64 {
        self
    }
    fn scratch_cell() -> &'static LocalKey<Cell<Option<Mat<f64>>>> {
        &SCRATCH_F64
    }
}

impl Precision for f32 {
    fn of(x: f64) -> f32 {
        x as f32
    }
    fn get(self) -> f64 {
        self as f64
    }
    fn scratch_cell() -> &'static LocalKey<Cell<Option<Mat<f32>>>> {
        &SCRATCH_F32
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
pub(super) fn cholesky_lower_in_place<T: Precision>(a: MatMut<'_, T>, par: Par) -> Option<()> {
    let n = a.nrows();
    let mut mem = MemBuffer::new(cholesky_in_place_scratch::<T>(n, par, Default::default()));
    cholesky_in_place(a, Default::default(), par, MemStack::new(&mut mem), Default::default())
        .ok()
        .map(|_| ())
}

thread_local! {
    /// A square scratch matrix per thread and precision for the Cholesky factorisations of
    /// [`class_factor`] and of the mode search's jittered solve, kept between calls: a fresh `n x n` allocation costs page faults comparable to a tenth of the
    /// factorisation.
    static SCRATCH_F64: Cell<Option<Mat<f64>>> = const { Cell::new(None) };
    static SCRATCH_F32: Cell<Option<Mat<f32>>> = const { Cell::new(None) };
}

/// One class's part of [`factorise`]: `Y_c` and `Σ_i log L_ii` for the Cholesky factor `L`
/// of `B_c = I + D_c^½ k D_c^½`, where `sqrt_pi` is the diagonal of `D_c^½`.
fn class_factor<T: Precision>(k: MatRef<'_, T>, sqrt_pi: &[T], par: Par) -> Result<(Mat<T>, f64)> {
    let n = sqrt_pi.len();
    let mut l = T::take_scratch(n);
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
    T::put_scratch(l);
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
            e_product(self.y[c].as_ref(), v.col(c).as_mat(), out_c.as_mat_mut(), Par::Seq);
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
    pub(super) fn e_times(&self, c: usize, b: MatRef<'_, f64>, par: Par) -> (Mat<f64>, Vec<f64>) {
        let mut out = Mat::<f64>::zeros(b.nrows(), b.ncols());
        let u = e_product(self.y[c].as_ref(), b, out.as_mut(), par);
        let quad = (0..b.ncols()).map(|j| u.col(j).squared_norm_l2()).collect();
        (out, quad)
    }
}

/// `out = E_c b = Y_cᵀ (Y_c b)` for the triangular root `y_c` of `E_c` (see
/// [`Factorisation`]); returns `Y_c b`, whose squared column norms are `bᵀ E_c b`.
fn e_product<T: Precision>(
    y_c: MatRef<'_, T>,
    b: MatRef<'_, T>,
    out: MatMut<'_, T>,
    par: Par,
) -> Mat<T> {
    let mut u = Mat::<T>::zeros(b.nrows(), b.ncols());
    triangular_matmul(
        u.as_mut(),
        BlockStructure::Rectangular,
        Accum::Replace,
        y_c,
        BlockStructure::TriangularLower,
        b,
        BlockStructure::Rectangular,
        T::of(1.0),
        par,
    );
    triangular_matmul(
        out,
        BlockStructure::Rectangular,
        Accum::Replace,
        y_c.transpose(),
        BlockStructure::TriangularUpper,
        u.as_ref(),
        BlockStructure::Rectangular,
        T::of(1.0),
        par,
    );
    u
}
