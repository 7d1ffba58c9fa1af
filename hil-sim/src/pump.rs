//! The pump: a pressure-compensated variable pump shared by all four valves.
//!
//! The pump holds the supply line at the main relief setting `p_r`
//! (`supply_pressure` of `machine.toml`) as long as the valves together take
//! less than `pump_flow_max`. When they would take more, the pump is at full
//! displacement and the supply pressure drops to the `ps < p_r` at which the
//! valves' supply edges pass exactly `pump_flow_max` between them. The axis
//! with the lightest load gets the most oil, as on a real machine without
//! flow sharing. The supply line's own compressibility is neglected
//! (quasi-static): its time constant is far below the step.
//!
//! ## The flow a step actually passes
//!
//! The plant updates each chamber pressure linearly implicitly
//! ([`Chamber::dp`]), so over a step a supply edge passes
//! `Q + dQ/dp dp`, not the `Q` at the step's start pressures. With an
//! inlet chamber whose pressure falls in the step (a piston accelerating
//! away from the oil, `dp < 0`, `dQ/dp < 0`), that is more than `Q`:
//! splitting `pump_flow_max` on the start-of-step flows let the valves pass
//! up to 15 % more than the pump gives (`tests/plant.rs`). So the split is
//! made on the flow each valve passes *in the step*: for a trial `ps`, each
//! inlet chamber's `dp` is the plant's own implicit update at that `ps`, and
//! the pump's flow is the sum of `Q + dQ/dp dp` over the supply edges. This
//! is exactly the flow the plant then applies (the same expressions on the
//! same numbers), so the limit holds on it to rounding.
//!
//! The `ps` is found by bisection between the lowest chamber pressure, where
//! no supply edge is open (each has a load check) and the valves pass
//! nothing, and `p_r`; with inlet chambers drained to the cavitation floor
//! it can lie below the tank pressure. The bisection keeps the valves'
//! flow at the low end `<= pump_flow_max` and returns that end, so the
//! limit holds even where the implicit flow is not monotonic in `ps` (a
//! large `dp` can make the linearisation's slope term dominate).

use crate::valve::Valve;

/// One chamber over one step of the linearly implicit pressure update
/// `dp = c (Q_v + q_other) / (1 - c (dQ_v/dp + g_other))` (plant module doc).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Chamber {
    /// Pressure at the step's start, Pa.
    pub p: f64,
    /// `dt beta / V`: pressure change per volume of oil let in, Pa/m^3
    /// (0 gives the quasi-static split on the start-of-step flows).
    pub c: f64,
    /// Flow into the chamber other than the valve's, m^3/s: the piston's
    /// `-A sdot` (A side) or `+A sdot` (B side) and the swing motor's
    /// cross-port leak.
    pub q_other: f64,
    /// Its slope in the chamber's own pressure, m^3/(s Pa) (`<= 0`: the leak
    /// out of the higher port grows with its pressure).
    pub g_other: f64,
}

impl Chamber {
    /// The step's pressure change, Pa, for valve flow `q_valve` into the
    /// chamber (m^3/s) and its slope `g_valve = dQ_v/dp <= 0` (m^3/(s Pa)).
    /// With `c >= 0` and both slopes `<= 0` the denominator is `>= 1`.
    pub fn dp(&self, q_valve: f64, g_valve: f64) -> f64 {
        self.c * (q_valve + self.q_other) / (1.0 - self.c * (g_valve + self.g_other))
    }
}

/// One valve's share of the demand: the valve, its spool and its two chambers.
#[derive(Debug, Clone, Copy)]
pub struct Demand {
    /// The valve.
    pub valve: Valve,
    /// Spool position, [-1, 1].
    pub spool: f64,
    /// Chamber A (head side / motor port A).
    pub a: Chamber,
    /// Chamber B (rod side / motor port B).
    pub b: Chamber,
}

impl Demand {
    /// A demand at chamber pressures `p_a`, `p_b` (Pa) that ignores the
    /// step's pressure change (`c = 0`): the start-of-step flows.
    pub fn quasi_static(valve: Valve, spool: f64, p_a: f64, p_b: f64) -> Self {
        let ch = |p| Chamber {
            p,
            ..Default::default()
        };
        Self {
            valve,
            spool,
            a: ch(p_a),
            b: ch(p_b),
        }
    }

    /// Supply flow the valve passes in the step at supply pressure `ps` and
    /// tank pressure `pt` (Pa), m^3/s: the inlet chamber's valve flow
    /// `Q + dQ/dp dp` with its implicit `dp` (module doc). Only the supply
    /// edge is open to the inlet chamber, so that is the supply edge's flow.
    pub fn passed(&self, ps: f64, pt: f64) -> f64 {
        let x = self.spool;
        let fl = self.valve.flows(x, ps, pt, self.a.p, self.b.p);
        if x > 0.0 {
            fl.into_a() + fl.dqa_dpa * self.a.dp(fl.into_a(), fl.dqa_dpa)
        } else if x < 0.0 {
            fl.into_b() + fl.dqb_dpb * self.b.dp(fl.into_b(), fl.dqb_dpb)
        } else {
            0.0
        }
    }
}

/// The supply state for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supply {
    /// Supply pressure, Pa.
    pub pressure: f64,
    /// True when the pump's flow limit sets the pressure (below the relief setting).
    pub flow_limited: bool,
}

/// Supply flow all valves pass in the step at `ps`, m^3/s.
pub fn total(demands: &[Demand], ps: f64, p_tank: f64) -> f64 {
    demands.iter().map(|d| d.passed(ps, p_tank)).sum()
}

/// The supply pressure for the valves' demands (see the module doc):
/// relief `p_relief` and tank `p_tank` pressures in Pa, the pump's flow
/// limit `q_max` in m^3/s.
pub fn supply(demands: &[Demand], p_relief: f64, p_tank: f64, q_max: f64) -> Supply {
    if total(demands, p_relief, p_tank) <= q_max {
        return Supply {
            pressure: p_relief,
            flow_limited: false,
        };
    }
    // The bracket's low end is the lowest chamber pressure (and at most the
    // tank's): there every supply edge has `dp <= 0` and passes nothing, so
    // the `ps` that passes `q_max` lies inside. Starting at the tank pressure
    // is not enough: inlet chambers drained to the cavitation floor by an
    // overrunning load take more than `q_max` even at `ps = p_tank`.
    let lowest = demands
        .iter()
        .map(|d| d.a.p.min(d.b.p))
        .fold(p_tank, f64::min);
    let (mut lo, mut hi) = (lowest, p_relief);
    for _ in 0..48 {
        let mid = 0.5 * (lo + hi);
        if total(demands, mid, p_tank) > q_max {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Supply {
        pressure: lo,
        flow_limited: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flow_limit_lowers_the_supply_pressure() {
        let v = Valve::new(0.62, 2e-4, 870.0, 2e5);
        let d = [
            Demand::quasi_static(v, 1.0, 5e6, 1e6),
            Demand::quasi_static(v, -1.0, 1e6, 8e6),
        ];
        let s = supply(&d, 3.43e7, 5e5, 7e-3);
        assert!(s.flow_limited);
        assert!(s.pressure < 3.43e7);
        assert!((total(&d, s.pressure, 5e5) - 7e-3).abs() < 1e-8);
        let idle = supply(&d[..1], 3.43e7, 5e5, 1.0);
        assert!(!idle.flow_limited);
        assert_eq!(idle.pressure, 3.43e7);
    }

    /// Inlet chambers emptied by an overrunning load (make-up from the tank,
    /// near 0 bar): the open supply edges take more than the pump's flow
    /// even at tank pressure, so the supply pressure that shares exactly
    /// `q_max` between them lies below the tank pressure.
    #[test]
    fn flow_limit_holds_with_the_inlet_chambers_below_tank_pressure() {
        let v = Valve::new(0.62, 2e-4, 870.0, 2e5);
        let d = [
            Demand::quasi_static(v, -1.0, 1.2e7, 0.0),
            Demand::quasi_static(v, 1.0, 0.0, 9e6),
        ];
        let (p_tank, q_max) = (5e5, 7e-3);
        assert!(
            total(&d, p_tank, p_tank) > q_max,
            "the case needs ps < p_tank"
        );
        let s = supply(&d, 3.43e7, p_tank, q_max);
        assert!(s.flow_limited);
        assert!(
            (total(&d, s.pressure, p_tank) - q_max).abs() < 1e-8,
            "the valves take {} m^3/s at {} Pa, the pump gives {q_max}",
            total(&d, s.pressure, p_tank),
            s.pressure
        );
    }

    /// Inlet chambers whose pressure falls in the step (pistons running
    /// away from the oil): the implicit update passes `Q + dQ/dp dp > Q`.
    /// Split on the start-of-step flows, the valves pass more than the
    /// pump's flow in the step; split on the step's flows, exactly it.
    #[test]
    fn flow_limit_holds_on_the_flow_the_step_passes() {
        let v = Valve::new(0.62, 2e-4, 870.0, 2e5);
        let (p_relief, p_tank, q_max) = (3.43e7, 5e5, 7e-3);
        // dt beta / V = 2.5e-4 s * 1.2e9 Pa / 3e-3 m^3; the pistons take
        // 8 l/s each out of their inlet chambers (more than the valves give)
        // and push as much into their outlet chambers.
        let c = 2.5e-4 * 1.2e9 / 3e-3;
        let ch = |p: f64, q_other: f64| Chamber {
            p,
            c,
            q_other,
            g_other: 0.0,
        };
        let d = [
            Demand {
                valve: v,
                spool: 1.0,
                a: ch(1.5e7, -8e-3),
                b: ch(2e6, 8e-3),
            },
            Demand {
                valve: v,
                spool: -0.8,
                a: ch(3e6, 8e-3),
                b: ch(1e7, -8e-3),
            },
        ];
        let start: Vec<Demand> = d
            .iter()
            .map(|x| Demand::quasi_static(x.valve, x.spool, x.a.p, x.b.p))
            .collect();
        let old = supply(&start, p_relief, p_tank, q_max);
        assert!(old.flow_limited);
        let over = total(&d, old.pressure, p_tank) / q_max - 1.0;
        assert!(
            over > 0.01,
            "the case needs the start-of-step split to over-deliver ({over})"
        );
        let s = supply(&d, p_relief, p_tank, q_max);
        assert!(s.flow_limited && s.pressure < old.pressure);
        let passed = total(&d, s.pressure, p_tank);
        assert!(
            passed <= q_max,
            "{passed} m^3/s passed, the pump gives {q_max}"
        );
        assert!(
            passed >= q_max * (1.0 - 1e-9),
            "{passed} m^3/s: the pump's flow not used"
        );
    }
}
