//! How far an approximate squared distance from one matrix product can be from the exact
//! kernel's value, as bounds that are linear in the product.

/// Lower and upper bounds on `e = squared_distance(c, x)` for a row x and an atom c (f32
/// vectors of d values), from n_x = |x|^2 and n_c = |c|^2 (f64) and g, the matrix
/// product's f32 value of x.c.
///
/// **Derivation.** Let D = |x - c|^2 in exact real arithmetic, s = n_x + n_c and
/// d~ = s - 2 g. With u = 2^-24, gamma_n = n u / (1 - n u), and gamma64_n the same with
/// u64 = 2^-53:
///
/// - *Matrix product*: any summation order of the d products, with or without fused
///   multiply-adds, makes at most d + 2 roundings on the path of each product, so
///   |g - x.c| <= gamma_{d+2} sum_i |x_i c_i| <= gamma_{d+2} |x| |c| (Cauchy-Schwarz), and
///   2 |x| |c| <= |x|^2 + |c|^2.
/// - *f64 part*: each square is exact in f64, so n_x and n_c are within gamma64_d of |x|^2
///   and |c|^2; the two operations of d~ add two roundings on values below about 2 s.
///   Together |d~ - D| <= a s =: E, with a = gamma_{d+2} + 4 gamma64_{d+2}.
/// - *Exact kernel*: it sums d non-negative terms, each a rounded difference squared (3
///   roundings), with at most d + 9 further roundings on any term's path in any of its lane
///   orders, so |e - D| <= b D with b = gamma_{d+12}; and D <= max(d~, 0) + E.
///
/// So |d~ - e| <= E + b (max(d~, 0) + E) = (1 + b) a s + b max(d~, 0). Doubling it (the
/// safety factor) gives eps = A s + B max(d~, 0) with A = 2 (1 + b) a, B = 2 b, and then
/// `d~ - eps <= e <= d~ + eps` with a margin of at least half of eps. To make the bounds
/// linear in g, max(d~, 0) is replaced by d~ + 2 a s, which is at least max(d~, 0) since
/// d~ >= -E (with E doubled for the roundings of d~ itself):
///
/// `lo = (1 - B) d~ - (A + 2 a B) s - underflow
///     = (1 - B - A') n_x + (1 - B - A') n_c - 2 (1 - B) g - underflow`,
/// `hi = (1 + B + A') n_x + (1 + B + A') n_c - 2 (1 + B) g + underflow`, with A' = A + 2 a B,
///
/// lo <= d~ - eps and hi >= d~ + eps. The `underflow` term covers products and squares
/// that fall into the subnormal range (each loses at most 2^-150, at most 4 d + 8 of them
/// along both computations, doubled). Evaluating lo and hi in f64 as [`low`](Self::low) and
/// [`high`](Self::high) do (in any grouping) rounds a few values below 2 s, by at most
/// 2^-50 s in all, while the margin is at least A s / 2 > 2^-24 s: the computed lo and hi
/// still enclose e. Values must be small enough that nothing overflows (the caller checks
/// `(|x| + |c|)^2` per block).
#[derive(Clone, Copy, Debug)]
pub(super) struct ScreenBound {
    /// 1 - B - A', the factor of n_x and n_c in lo.
    low_norms: f64,
    /// 1 + B + A', their factor in hi.
    high_norms: f64,
    /// 2 (1 - B), the factor of -g in lo.
    low_dot: f64,
    /// 2 (1 + B), the factor of -g in hi.
    high_dot: f64,
    underflow: f64,
}

impl ScreenBound {
    /// The bound for rows of `dim` values; None when `dim` is so large (over 2^16) that the
    /// bounds would mean little.
    pub(super) fn new(dim: usize) -> Option<Self> {
        if dim == 0 || dim > 1 << 16 {
            return None;
        }
        let gamma = |n: usize, unit: f64| n as f64 * unit / (1.0 - n as f64 * unit);
        let (unit, unit64) = (2f64.powi(-24), 2f64.powi(-53));
        let a = gamma(dim + 2, unit) + 4.0 * gamma(dim + 2, unit64);
        let b = gamma(dim + 12, unit);
        let (big_a, big_b) = (2.0 * (1.0 + b) * a, 2.0 * b);
        let widened = big_a + 2.0 * a * big_b;
        Some(ScreenBound {
            low_norms: 1.0 - big_b - widened,
            high_norms: 1.0 + big_b + widened,
            low_dot: 2.0 * (1.0 - big_b),
            high_dot: 2.0 * (1.0 + big_b),
            underflow: 2.0 * (4 * dim + 8) as f64 * 2f64.powi(-149),
        })
    }

    /// An atom's parts of lo and hi, from n_c.
    pub(super) fn atom_terms(&self, atom_norm: f64) -> (f64, f64) {
        (self.low_norms * atom_norm, self.high_norms * atom_norm)
    }

    /// A row's parts of lo and hi, from n_x.
    pub(super) fn row_terms(&self, row_norm: f64) -> (f64, f64) {
        (self.low_norms * row_norm - self.underflow, self.high_norms * row_norm + self.underflow)
    }

    /// lo without the row's part: `atom_low - 2 (1 - B) g`.
    #[inline(always)]
    pub(super) fn low(&self, atom_low: f64, dot: f32) -> f64 {
        atom_low - self.low_dot * f64::from(dot)
    }

    /// hi without the row's part: `atom_high - 2 (1 + B) g`.
    #[inline(always)]
    pub(super) fn high(&self, atom_high: f64, dot: f32) -> f64 {
        atom_high - self.high_dot * f64::from(dot)
    }
}
