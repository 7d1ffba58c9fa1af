//! The pump: a pressure-compensated variable pump shared by all four valves.
//!
//! The pump holds the supply line at the main relief setting `p_r`
//! (`supply_pressure` of `machine.toml`) as long as the valves together take
//! less than `pump_flow_max`. When they would take more, the pump is at full
//! displacement and the supply pressure drops to the `ps < p_r` at which the
//! valves' supply edges pass exactly `pump_flow_max` between them (each
//! edge's flow grows with `ps`, so that `ps` is unique; it is found by
//! bisection between the lowest chamber pressure, where no edge passes
//! anything, and `p_r`: with inlet chambers drained to the cavitation floor
//! it can lie below the tank pressure). The axis with the lightest load gets the most oil, as on a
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
    // The bracket's low end is the lowest chamber pressure (and at most the
    // tank's): there every supply edge has `dp <= 0` and passes nothing, so
    // the `ps` that passes `q_max` lies inside. Starting at the tank pressure
    // is not enough: inlet chambers drained to the cavitation floor by an
    // overrunning load take more than `q_max` even at `ps = p_tank`.
    let lowest = demands
        .iter()
        .map(|d| d.p_a.min(d.p_b))
        .fold(p_tank, f64::min);
    let (mut lo, mut hi) = (lowest, p_relief);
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

    /// Inlet chambers emptied by an overrunning load (make-up from the tank,
    /// near 0 bar): the open supply edges take more than the pump's flow
    /// even at tank pressure, so the supply pressure that shares exactly
    /// `q_max` between them lies below the tank pressure.
    #[test]
    fn flow_limit_holds_with_the_inlet_chambers_below_tank_pressure() {
        let v = Valve::new(0.62, 2e-4, 870.0, 2e5);
        let d = [
            Demand {
                valve: v,
                spool: -1.0,
                p_a: 1.2e7,
                p_b: 0.0,
            },
            Demand {
                valve: v,
                spool: 1.0,
                p_a: 0.0,
                p_b: 9e6,
            },
        ];
        let (p_tank, q_max) = (5e5, 7e-3);
        assert!(total(&d, p_tank) > q_max, "the case needs ps < p_tank");
        let s = supply(&d, 3.43e7, p_tank, q_max);
        assert!(s.flow_limited);
        assert!(
            (total(&d, s.pressure) - q_max).abs() < 1e-8,
            "the valves take {} m^3/s at {} Pa, the pump gives {q_max}",
            total(&d, s.pressure),
            s.pressure
        );
    }
}
