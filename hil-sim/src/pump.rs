//! The pump: a pressure-compensated variable pump shared by all four valves.
//!
//! The pump holds the supply line at the main relief setting `p_r`
//! (`supply_pressure` of `machine.toml`) as long as the valves together take
//! less than `pump_flow_max`. When they would take more, the pump is at full
//! displacement and the supply pressure drops to the `ps < p_r` at which the
//! valves' supply edges pass exactly `pump_flow_max` between them (each
//! edge's flow grows with `ps`, so that `ps` is unique; it is found by
//! bisection). The axis with the lightest load gets the most oil, as on a
//! real machine without flow sharing. The supply line's own compressibility
//! is neglected (quasi-static): its time constant is far below the step.

use crate::valve::Valve;

/// One valve's share of the demand: the valve, its spool and chamber pressures.
#[derive(Debug, Clone, Copy)]
pub struct Demand {
    /// The valve.
    pub valve: Valve,
    /// Spool position, [-1, 1].
    pub spool: f64,
    /// Chamber A pressure, Pa.
    pub p_a: f64,
    /// Chamber B pressure, Pa.
    pub p_b: f64,
}

/// The supply state for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supply {
    /// Supply pressure, Pa.
    pub pressure: f64,
    /// True when the pump's flow limit sets the pressure (below the relief setting).
    pub flow_limited: bool,
}

fn total(demands: &[Demand], ps: f64) -> f64 {
    demands
        .iter()
        .map(|d| d.valve.supply_demand(d.spool, ps, d.p_a, d.p_b))
        .sum()
}

/// The supply pressure for the valves' demands (see the module doc).
pub fn supply(demands: &[Demand], p_relief: f64, p_tank: f64, q_max: f64) -> Supply {
    if total(demands, p_relief) <= q_max {
        return Supply {
            pressure: p_relief,
            flow_limited: false,
        };
    }
    let (mut lo, mut hi) = (p_tank, p_relief);
    for _ in 0..48 {
        let mid = 0.5 * (lo + hi);
        if total(demands, mid) > q_max {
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
            Demand {
                valve: v,
                spool: 1.0,
                p_a: 5e6,
                p_b: 1e6,
            },
            Demand {
                valve: v,
                spool: -1.0,
                p_a: 1e6,
                p_b: 8e6,
            },
        ];
        let s = supply(&d, 3.43e7, 5e5, 7e-3);
        assert!(s.flow_limited);
        assert!(s.pressure < 3.43e7);
        assert!((total(&d, s.pressure) - 7e-3).abs() < 1e-8);
        let idle = supply(&d[..1], 3.43e7, 5e5, 1.0);
        assert!(!idle.flow_limited);
        assert_eq!(idle.pressure, 3.43e7);
    }
}
