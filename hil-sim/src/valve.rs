//! The 4-way proportional spool valve: metering-edge orifice flows.
//!
//! A closed-centre spool with position `x` in `[-1, 1]` (fraction of full
//! travel, `+` = flow to chamber A, the cylinder head side / motor port A).
//! Each metering edge opens `|x| A_max`; for `x > 0` the edges P->A and
//! B->T are open, for `x < 0` P->B and A->T; at `x = 0` every edge is shut
//! (zero leakage: the load is held by the trapped oil). Each edge passes
//!
//! ```text
//! Q = Cd A(x) sqrt(2 / rho) ssqrt(dp),   ssqrt(dp) = dp / (dp^2 + dp_t^2)^(1/4)
//! ```
//!
//! `ssqrt` is the signed square root regularised near `dp = 0`: linear
//! (laminar) for `|dp| << dp_t`, `sign(dp) sqrt(|dp|)` for `|dp| >> dp_t`,
//! smooth and strictly increasing, so its slope (the edge's conductance) is
//! finite everywhere. The supply edges carry a load-check valve: oil never
//! flows back from a chamber into the supply line.

/// Regularised signed square root and its derivative, `dp` and `dp_t` in Pa.
pub fn ssqrt(dp: f64, dp_t: f64) -> (f64, f64) {
    let s = dp * dp + dp_t * dp_t;
    let r = s.sqrt().sqrt(); // (dp^2 + dp_t^2)^(1/4)
    let f = dp / r;
    let df = (0.5 * dp * dp + dp_t * dp_t) / (s * r);
    (f, df)
}

/// Flows through the four metering edges at one instant, m^3/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EdgeFlows {
    /// Supply -> chamber A (>= 0, load check).
    pub p_to_a: f64,
    /// Supply -> chamber B (>= 0, load check).
    pub p_to_b: f64,
    /// Chamber A -> tank (negative = tank feeds A).
    pub a_to_t: f64,
    /// Chamber B -> tank.
    pub b_to_t: f64,
    /// d(net flow into A)/d p_A, m^3/(s Pa), <= 0.
    pub dqa_dpa: f64,
    /// d(net flow into B)/d p_B, <= 0.
    pub dqb_dpb: f64,
}

impl EdgeFlows {
    /// Net flow into chamber A.
    pub fn into_a(&self) -> f64 {
        self.p_to_a - self.a_to_t
    }
    /// Net flow into chamber B.
    pub fn into_b(&self) -> f64 {
        self.p_to_b - self.b_to_t
    }
    /// Flow taken from the supply.
    pub fn from_supply(&self) -> f64 {
        self.p_to_a + self.p_to_b
    }
    /// Flow returned to the tank.
    pub fn to_tank(&self) -> f64 {
        self.a_to_t + self.b_to_t
    }
}

/// A valve's fixed data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Valve {
    /// `Cd A_max sqrt(2 / rho)`, m^3/(s sqrt(Pa)).
    pub gain: f64,
    /// Regularisation pressure `dp_t`, Pa.
    pub transition: f64,
}

impl Valve {
    /// From discharge coefficient, edge area at full travel (m^2), oil
    /// density (kg/m^3) and the regularisation pressure (Pa).
    pub fn new(cd: f64, area_max: f64, rho: f64, transition: f64) -> Self {
        Self {
            gain: cd * area_max * (2.0 / rho).sqrt(),
            transition,
        }
    }

    /// Edge flows at spool `x` (clamped to [-1, 1]), supply `ps`, tank `pt`
    /// and chamber pressures `pa`, `pb` (Pa).
    pub fn flows(&self, x: f64, ps: f64, pt: f64, pa: f64, pb: f64) -> EdgeFlows {
        let x = x.clamp(-1.0, 1.0);
        let k = self.gain * x.abs();
        let mut out = EdgeFlows::default();
        if x > 0.0 {
            let (f, df) = ssqrt(ps - pa, self.transition);
            if f > 0.0 {
                out.p_to_a = k * f;
                out.dqa_dpa -= k * df;
            }
            let (f, df) = ssqrt(pb - pt, self.transition);
            out.b_to_t = k * f;
            out.dqb_dpb -= k * df;
        } else if x < 0.0 {
            let (f, df) = ssqrt(ps - pb, self.transition);
            if f > 0.0 {
                out.p_to_b = k * f;
                out.dqb_dpb -= k * df;
            }
            let (f, df) = ssqrt(pa - pt, self.transition);
            out.a_to_t = k * f;
            out.dqa_dpa -= k * df;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ssqrt_limits_and_slope() {
        let (f, _) = ssqrt(1e7, 2e5);
        assert!((f - 1e7_f64.sqrt()).abs() / 1e7_f64.sqrt() < 1e-3);
        let (f0, df0) = ssqrt(0.0, 2e5);
        assert_eq!(f0, 0.0);
        assert!((df0 - 1.0 / 2e5_f64.sqrt()).abs() < 1e-12);
        for dp in [-1e7, -1e3, 0.0, 1e3, 1e7] {
            let h = 1.0;
            let num = (ssqrt(dp + h, 2e5).0 - ssqrt(dp - h, 2e5).0) / (2.0 * h);
            assert!((num - ssqrt(dp, 2e5).1).abs() < 1e-6 * num.abs().max(1e-6));
        }
    }

    #[test]
    fn centred_spool_passes_nothing() {
        let v = Valve::new(0.62, 2e-4, 870.0, 2e5);
        let f = v.flows(0.0, 3.4e7, 5e5, 1e7, 2e6);
        assert_eq!(f, EdgeFlows::default());
    }
}
