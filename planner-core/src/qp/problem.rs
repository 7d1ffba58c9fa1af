//! The QP data as the SQP fills it, and its objective in original units.

/// Bounds at or beyond this magnitude are treated as infinite (as Clarabel's
/// presolve does): `row_upper = 1e20` is the same as `f64::INFINITY`.
pub const INFINITY_BOUND: f64 = 1e20;

/// A dense convex QP with soft (exact l1-penalised) rows, capacity `N`
/// variables and `M` rows:
///
/// ```text
/// minimise   0.5 x'Hx + g'x + sum_{i: w_i > 0} w_i dist(a_i'x, [l_i, u_i])
/// subject to l_i <= a_i'x <= u_i            for every hard row (w_i = 0)
///            x_lower <= x <= x_upper
/// ```
///
/// Only the leading `n` x `n` block of `hessian`, the first `n` entries of
/// the vectors and the first `m` rows are read. The symmetric part
/// `(H + H')/2` of `hessian` is used; it must be positive semi-definite on the
/// free (not pinned) variables. `l_i = -inf`, `u_i = +inf` are allowed,
/// `l_i = u_i` is an equality, `x_lower[j] = x_upper[j]` pins `x_j`.
#[derive(Clone, Debug)]
pub struct QpProblem<const N: usize, const M: usize> {
    /// Number of variables in use, `n <= N`.
    pub n: usize,
    /// Number of general rows in use, `m <= M`.
    pub m: usize,
    /// Hessian `H` (row-major; the symmetric part is used).
    pub hessian: [[f64; N]; N],
    /// Gradient `g`.
    pub gradient: [f64; N],
    /// Row `i` is `a_i`.
    pub rows: [[f64; N]; M],
    /// Row lower bounds `l_i` (`-inf` allowed).
    pub row_lower: [f64; M],
    /// Row upper bounds `u_i` (`+inf` allowed).
    pub row_upper: [f64; M],
    /// Exact l1 penalty `w_i >= 0` on the row's violation; `0` makes it hard.
    pub row_penalty: [f64; M],
    /// Variable lower bounds (`-inf` allowed).
    pub x_lower: [f64; N],
    /// Variable upper bounds (`+inf` allowed).
    pub x_upper: [f64; N],
}

impl<const N: usize, const M: usize> QpProblem<N, M> {
    /// An all-zero problem with `n = m = 0`. `const`, so it can initialise a
    /// `static` or a field of a larger workspace without a stack copy.
    pub const fn zeroed() -> Self {
        Self {
            n: 0,
            m: 0,
            hessian: [[0.0; N]; N],
            gradient: [0.0; N],
            rows: [[0.0; N]; M],
            row_lower: [0.0; M],
            row_upper: [0.0; M],
            row_penalty: [0.0; M],
            x_lower: [0.0; N],
            x_upper: [0.0; N],
        }
    }

    /// Clears the problem in place to `n` variables and `m` rows: zero
    /// Hessian, gradient and rows, free rows (`-inf..inf`, hard), free
    /// variables. Sizes above the capacity are stored as given and rejected
    /// by [`super::solve`] with [`super::QpError::DimensionTooLarge`].
    pub fn reset(&mut self, n: usize, m: usize) {
        self.n = n;
        self.m = m;
        for r in self.hessian.iter_mut() {
            r.fill(0.0);
        }
        for r in self.rows.iter_mut() {
            r.fill(0.0);
        }
        self.gradient.fill(0.0);
        self.row_lower.fill(f64::NEG_INFINITY);
        self.row_upper.fill(f64::INFINITY);
        self.row_penalty.fill(0.0);
        self.x_lower.fill(f64::NEG_INFINITY);
        self.x_upper.fill(f64::INFINITY);
    }

    /// The objective `0.5 x'Hx + g'x + sum_i w_i dist(a_i'x, [l_i, u_i])` at
    /// `x` (its first `n` entries), in original units. Hard rows and bounds
    /// are not included (see [`Self::max_violation`]). Returns NaN if the
    /// sizes exceed the capacity or `x` is too short.
    pub fn objective(&self, x: &[f64]) -> f64 {
        let (n, m) = (self.n, self.m);
        if n > N || m > M || x.len() < n {
            return f64::NAN;
        }
        let mut f = 0.0;
        for i in 0..n {
            let mut hx = 0.0;
            for j in 0..n {
                hx += 0.5 * (self.hessian[i][j] + self.hessian[j][i]) * x[j];
            }
            f += x[i] * (0.5 * hx + self.gradient[i]);
        }
        for i in 0..m {
            let w = self.row_penalty[i];
            if w > 0.0 {
                let ax = dot(&self.rows[i][..n], &x[..n]);
                f += w * dist(ax, self.row_lower[i], self.row_upper[i]);
            }
        }
        f
    }

    /// Largest violation of a hard row or a variable bound at `x`, in
    /// original units (0 when feasible). NaN on bad sizes.
    pub fn max_violation(&self, x: &[f64]) -> f64 {
        let (n, m) = (self.n, self.m);
        if n > N || m > M || x.len() < n {
            return f64::NAN;
        }
        let mut v: f64 = 0.0;
        for j in 0..n {
            v = v.max(dist(x[j], self.x_lower[j], self.x_upper[j]));
        }
        for i in 0..m {
            if self.row_penalty[i] == 0.0 {
                let ax = dot(&self.rows[i][..n], &x[..n]);
                v = v.max(dist(ax, self.row_lower[i], self.row_upper[i]));
            }
        }
        v
    }
}

/// Distance from `v` to the interval `[lo, hi]`.
pub(crate) fn dist(v: f64, lo: f64, hi: f64) -> f64 {
    if v > hi {
        v - hi
    } else if v < lo {
        lo - v
    } else {
        0.0
    }
}

/// Dot product of two equally long slices.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
