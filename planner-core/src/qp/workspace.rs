//! All scratch memory of the solver, sized by the capacities `N` and `M`.

/// Row flag: the row has an upper slot `a'x - t <= u`.
pub(crate) const HAS_U: u8 = 1;
/// Row flag: the row has a lower slot `-a'x - t <= -l`.
pub(crate) const HAS_L: u8 = 2;
/// Row flag: the row is soft (elastic variable `t >= 0` with cost `w t`).
pub(crate) const SOFT: u8 = 4;
/// Row flag: a hard equality `a'x = u` (zero cone, stored in the `u` slot).
pub(crate) const EQ: u8 = 8;

/// One number per inequality slot: upper / lower row slots, the elastic
/// variables' `t >= 0` slots, and upper / lower variable bounds (indexed by
/// free variable). Entries of slots that do not exist are kept at zero.
#[derive(Clone, Debug)]
pub(crate) struct Slots<const N: usize, const M: usize> {
    pub u: [f64; M],
    pub l: [f64; M],
    pub t: [f64; M],
    pub xu: [f64; N],
    pub xl: [f64; N],
}

impl<const N: usize, const M: usize> Slots<N, M> {
    pub const fn zeroed() -> Self {
        Self {
            u: [0.0; M],
            l: [0.0; M],
            t: [0.0; M],
            xu: [0.0; N],
            xl: [0.0; N],
        }
    }
    pub fn fill(&mut self, v: f64) {
        self.u.fill(v);
        self.l.fill(v);
        self.t.fill(v);
        self.xu.fill(v);
        self.xl.fill(v);
    }
}

/// A vector of the KKT system: primal part `(x, t)` and one entry per slot.
#[derive(Clone, Debug)]
pub(crate) struct KVec<const N: usize, const M: usize> {
    pub x: [f64; N],
    pub t: [f64; M],
    pub z: Slots<N, M>,
}

impl<const N: usize, const M: usize> KVec<N, M> {
    pub const fn zeroed() -> Self {
        Self {
            x: [0.0; N],
            t: [0.0; M],
            z: Slots::zeroed(),
        }
    }
    pub fn fill(&mut self, v: f64) {
        self.x.fill(v);
        self.t.fill(v);
        self.z.fill(v);
    }
}

/// The scaled, reduced problem the interior point works on (free variables
/// only, compacted to `0..nf`; rows keep their original index).
#[derive(Clone, Debug)]
pub(crate) struct Scaled<const N: usize, const M: usize> {
    /// Original number of variables and rows.
    pub n: usize,
    pub m: usize,
    /// Number of free (not pinned) variables.
    pub nf: usize,
    /// Free index -> original index.
    pub free: [usize; N],
    /// Scaled `c D H D` on the free variables (full symmetric).
    pub h: [[f64; N]; N],
    /// Scaled `c D (g + H x_fixed)`.
    pub q: [f64; N],
    /// Scaled rows `E A D` on the free columns.
    pub a: [[f64; N]; M],
    /// Scaled penalty `c w / E` (0 for hard rows).
    pub w: [f64; M],
    /// Right-hand side of every slot (`G y + s = b`).
    pub b: Slots<N, M>,
    /// Row flags (`HAS_U`, `HAS_L`, `SOFT`, `EQ`).
    pub rflag: [u8; M],
    /// Free-variable bound flags (`HAS_U`, `HAS_L`).
    pub xflag: [u8; N],
    /// Column scaling `D` per free variable, row scaling `E`, cost scaling `c`.
    pub dcol: [f64; N],
    pub erow: [f64; M],
    pub cost: f64,
    /// Number of cone (inequality) slots, for the barrier parameter.
    pub ncone: usize,
}

/// The factorised reduced KKT matrix and the per-slot weights.
#[derive(Clone, Debug)]
pub(crate) struct Kkt<const N: usize, const M: usize> {
    /// Upper Cholesky factor `U` (row-major, `U'U`) of the normal matrix.
    pub u: [[f64; N]; N],
    /// True slot scaling `W = s / z` (0 for equalities).
    pub w: Slots<N, M>,
    /// Regularised inverse `D = 1 / (W + delta)`.
    pub d: Slots<N, M>,
    /// Per soft row: `d_u + d_l + d_t` and `d_l - d_u`.
    pub htt: [f64; M],
    pub cpl: [f64; M],
    /// Effective weight of row `i` in the normal matrix.
    pub erw: [f64; M],
    /// Number of pivots raised by the dynamic regularisation.
    pub bumped: usize,
}

/// Interior-point iterates and scratch vectors.
#[derive(Clone, Debug)]
pub(crate) struct Iterates<const N: usize, const M: usize> {
    /// `(x, t)` and the duals `z`.
    pub v: KVec<N, M>,
    /// Slacks `s`.
    pub s: Slots<N, M>,
    pub tau: f64,
    pub kappa: f64,
    /// Search direction `(dx, dt, dz)`, `ds`, `dtau`, `dkappa`.
    pub dv: KVec<N, M>,
    pub ds: Slots<N, M>,
    pub dtau: f64,
    pub dkappa: f64,
    /// Solution of `K (u2, v2) = (-q, b)`.
    pub c2: KVec<N, M>,
    /// Right-hand side and solution of one KKT solve.
    pub rhs: KVec<N, M>,
    pub sol: KVec<N, M>,
    /// Iterative-refinement residual and correction.
    pub ir_r: KVec<N, M>,
    pub ir_c: KVec<N, M>,
    /// Residuals `r1 = P y + G'z + q tau`, `r2 = G y + s - b tau`.
    pub res: KVec<N, M>,
    pub r3: f64,
    /// `P x` (scaled) and the row products `a_i'x`.
    pub px: [f64; N],
    pub ax: [f64; M],
    /// Mehrotra corrector `ds_aff * dz_aff`.
    pub corr: Slots<N, M>,
}

/// The solver's workspace: scaled problem copy, factorisation, iterates,
/// the solution in original units and the warm-start memory.
///
/// Its size is exactly [`QpWorkspace::BYTES`] bytes, on a 64-bit host
///
/// ```text
/// 8 (2 N^2 + N M + 45 N + 60 M + 14) + (N + M rounded up to a multiple of 8)
/// ```
///
/// (two `N x N` matrices, the scaled rows, about 60 vectors of length `M`
/// and 45 of length `N`): 193 944 bytes for `N = 40, M = 192`,
/// 49 408 bytes for `N = 27, M = 40`. Construct
/// it with the `const fn` [`QpWorkspace::new`] (in a `static`, or boxed on a
/// host) so it is never copied on the stack.
#[derive(Clone, Debug)]
pub struct QpWorkspace<const N: usize, const M: usize> {
    pub(crate) p: Scaled<N, M>,
    pub(crate) k: Kkt<N, M>,
    pub(crate) it: Iterates<N, M>,
    /// Solution in original units: x, row multipliers, bound multipliers.
    pub(crate) x_out: [f64; N],
    pub(crate) y_out: [f64; M],
    pub(crate) zb_out: [f64; N],
    /// Warm-start memory (original units): x and the slot duals.
    pub(crate) warm_valid: bool,
    pub(crate) warm_n: usize,
    pub(crate) warm_m: usize,
    pub(crate) wx: [f64; N],
    pub(crate) wz: Slots<N, M>,
}

impl<const N: usize, const M: usize> QpWorkspace<N, M> {
    /// Exact size of the workspace in bytes (see the type's documentation):
    /// the scaled problem, the factorisation, the iterates and the outputs,
    /// each padded to the 8-byte alignment of `f64`.
    pub const BYTES: usize = {
        let us = core::mem::size_of::<usize>();
        let scaled = 8 * (N * N + N * M + 4 * N + 5 * M + 1) + us * (N + 4) + (N + M);
        let kkt = 8 * (N * N + 4 * N + 9 * M) + us;
        let iterates = 8 * (31 * N + 42 * M + 5);
        let outer = 8 * (5 * N + 4 * M) + 2 * us + 1;
        scaled.div_ceil(8) * 8 + kkt.div_ceil(8) * 8 + iterates + outer.div_ceil(8) * 8
    };

    /// A fresh workspace holding no warm start.
    pub const fn new() -> Self {
        Self {
            p: Scaled {
                n: 0,
                m: 0,
                nf: 0,
                free: [0; N],
                h: [[0.0; N]; N],
                q: [0.0; N],
                a: [[0.0; N]; M],
                w: [0.0; M],
                b: Slots::zeroed(),
                rflag: [0; M],
                xflag: [0; N],
                dcol: [0.0; N],
                erow: [0.0; M],
                cost: 1.0,
                ncone: 0,
            },
            k: Kkt {
                u: [[0.0; N]; N],
                w: Slots::zeroed(),
                d: Slots::zeroed(),
                htt: [0.0; M],
                cpl: [0.0; M],
                erw: [0.0; M],
                bumped: 0,
            },
            it: Iterates {
                v: KVec::zeroed(),
                s: Slots::zeroed(),
                tau: 1.0,
                kappa: 1.0,
                dv: KVec::zeroed(),
                ds: Slots::zeroed(),
                dtau: 0.0,
                dkappa: 0.0,
                c2: KVec::zeroed(),
                rhs: KVec::zeroed(),
                sol: KVec::zeroed(),
                ir_r: KVec::zeroed(),
                ir_c: KVec::zeroed(),
                res: KVec::zeroed(),
                r3: 0.0,
                px: [0.0; N],
                ax: [0.0; M],
                corr: Slots::zeroed(),
            },
            x_out: [0.0; N],
            y_out: [0.0; M],
            zb_out: [0.0; N],
            warm_valid: false,
            warm_n: 0,
            warm_m: 0,
            wx: [0.0; N],
            wz: Slots::zeroed(),
        }
    }

    /// Zeroes every scratch vector and iterate, so that nothing a previous
    /// solve left (in particular a non-finite value after a breakdown) can
    /// leak into this one through entries of slots that do not exist.
    pub(crate) fn reset_scratch(&mut self) {
        let it = &mut self.it;
        for v in [
            &mut it.v,
            &mut it.dv,
            &mut it.c2,
            &mut it.rhs,
            &mut it.sol,
            &mut it.ir_r,
            &mut it.ir_c,
            &mut it.res,
        ] {
            v.fill(0.0);
        }
        for s in [
            &mut it.s,
            &mut it.ds,
            &mut it.corr,
            &mut self.k.w,
            &mut self.k.d,
        ] {
            s.fill(0.0);
        }
        it.px.fill(0.0);
        it.ax.fill(0.0);
        (it.tau, it.kappa, it.dtau, it.dkappa, it.r3) = (1.0, 1.0, 0.0, 0.0, 0.0);
    }

    /// The last solve's primal solution `x` (length `n`), original units.
    /// Meaningful after `Solved`, `AlmostSolved`, `IterationLimit` and
    /// `Stalled` (the last iterate); zero after an infeasibility verdict.
    pub fn x(&self) -> &[f64] {
        &self.x_out[..self.p.n.min(N)]
    }

    /// Row multipliers `lambda` (length `m`): `H x + g + A' lambda + mu = 0`,
    /// `lambda_i > 0` where the upper side binds, `< 0` at the lower side;
    /// `|lambda_i| <= w_i` for soft rows.
    pub fn row_multipliers(&self) -> &[f64] {
        &self.y_out[..self.p.m.min(M)]
    }

    /// Bound multipliers `mu` (length `n`), same sign convention as
    /// [`Self::row_multipliers`]; for a pinned variable, the reduced gradient.
    pub fn bound_multipliers(&self) -> &[f64] {
        &self.zb_out[..self.p.n.min(N)]
    }

    /// Whether the workspace holds a solution usable by `WarmStart::FromWorkspace`.
    pub fn has_warm_start(&self) -> bool {
        self.warm_valid
    }

    /// Forgets the warm start (the next `FromWorkspace` solve starts cold).
    pub fn clear_warm_start(&mut self) {
        self.warm_valid = false;
    }
}

impl<const N: usize, const M: usize> Default for QpWorkspace<N, M> {
    fn default() -> Self {
        Self::new()
    }
}
