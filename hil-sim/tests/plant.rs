//! Plant-level tests without the CAN bus: static hold, relief, energy, NaN-free stepping.

mod common;

use common::*;
use hil_sim::PlantState;
use planner_core::dynamics::gravity_torque;
use planner_core::model::{Data, Model};

/// Started with both chambers of every axis at the same 8 MPa (not the
/// holding pressures), spools centred: the arm sags until the trapped oil's
/// pressures carry gravity, then holds still.
#[test]
fn static_pose_holds_with_spools_centred() {
    let cfg = config();
    for q0 in [CARRY, MID] {
        let mut p = plant(&cfg, "soft", q0);
        let mut s: PlantState = *p.state();
        for a in s.axes.iter_mut() {
            a.p_a = 8e6;
            a.p_b = 8e6;
        }
        p.set_state(s).unwrap();
        p.set_spool_commands([0.0; 4]);
        p.advance(3.0).unwrap();
        let q_settled = p.state().q;
        p.advance(2.0).unwrap();
        let st = *p.state();
        let model = Model::new(&cfg.machine).unwrap();
        let mut data = Data::new(&model);
        let g = gravity_torque(&model, &mut data, &st.q).unwrap();
        let tau = p.outputs().tau_actuator;
        println!("q0 {q0:?}\n  sag {:?} rad\n  drift over 2 s {:?} rad\n  tau_act {tau:?}\n  gravity {g:?}",
            (0..4).map(|j| st.q[j] - q0[j]).collect::<Vec<_>>(),
            (0..4).map(|j| st.q[j] - q_settled[j]).collect::<Vec<_>>());
        for j in 0..4 {
            assert_eq!(st.axes[j].spool, 0.0, "spool {j} centred");
            assert!(
                (st.q[j] - q_settled[j]).abs() < 2e-4,
                "joint {j} drifts: {} rad",
                st.q[j] - q_settled[j]
            );
            assert!(
                st.qd[j].abs() < 1e-3,
                "joint {j} still moving: {} rad/s",
                st.qd[j]
            );
            assert!(
                (st.q[j] - q0[j]).abs() < 0.05,
                "joint {j} sagged {} rad",
                st.q[j] - q0[j]
            );
        }
        for j in 1..4 {
            // Pressure force balances gravity up to the Coulomb friction band.
            let fc = cfg.machine.hydraulics.boom.friction_coulomb.max(3e3) * 2.0;
            let m = p.actuators()[j].displacement(st.q[j]).ds_dq.abs();
            assert!(
                (tau[j] - g[j]).abs() <= fc * m + 0.01 * g[j].abs(),
                "joint {j}: actuator {} vs gravity {} N m",
                tau[j],
                g[j]
            );
        }
    }
}

#[test]
fn natural_frequency_times_step_is_small() {
    let cfg = config();
    let mut worst = (0.0f64, 0usize, 0.0f64);
    let lim = cfg.machine.limits();
    for j in 1..4 {
        for k in 0..=20 {
            let mut q = MID;
            q[j] = lim[j].q_min + (lim[j].q_max - lim[j].q_min) * k as f64 / 20.0;
            let mut p = plant(&cfg, "soft", q);
            let w = p.natural_frequencies();
            for (i, &wi) in w.iter().enumerate() {
                if wi > worst.0 {
                    worst = (wi, i, q[j]);
                }
            }
        }
    }
    let dt = hil_sim::PlantSettings::default().dt;
    println!(
        "highest omega_h = {:.0} rad/s (axis {}), omega_h dt = {:.3}",
        worst.0,
        worst.1,
        worst.0 * dt
    );
    assert!(worst.0 * dt < 0.5);
}

/// Hard cases for the pressures: an axis driven into its end stop with the
/// spool open (the chamber stalls at the supply = relief pressure), and the
/// boom lowered at full spool then shut (the trapped oil is compressed by
/// the arm's momentum: the port relief must cap it).
#[test]
fn pressures_never_exceed_the_relief_setting() {
    let cfg = config();
    let relief = cfg.machine.hydraulics.supply_pressure;
    // Bucket curled into its stop.
    let mut p = plant(&cfg, "soft", MID);
    p.set_spool_commands([0.0, 0.0, 0.0, 1.0]);
    let mut max_p: f64 = 0.0;
    for _ in 0..3000 {
        p.advance(1e-3).unwrap();
        for a in &p.state().axes {
            max_p = max_p.max(a.p_a).max(a.p_b);
        }
    }
    println!(
        "bucket into its stop: q3 = {:.3} (range {:?}), max pressure {:.1} bar, relief steps {}",
        p.state().q[3],
        p.ranges()[3],
        max_p / 1e5,
        p.stats().relief_steps
    );
    assert!(max_p <= relief);
    assert!(
        max_p > 0.95 * relief,
        "the stalled chamber reaches the supply pressure"
    );
    // Boom dropped and stopped hard.
    let mut p = plant(&cfg, "soft", [0.0, 0.8, -1.2, -1.0]);
    p.set_spool_commands([0.0, -1.0, 0.0, 0.0]);
    p.advance(0.6).unwrap();
    p.set_spool_commands([0.0; 4]);
    let mut max_p: f64 = 0.0;
    for _ in 0..1000 {
        p.advance(1e-3).unwrap();
        for a in &p.state().axes {
            max_p = max_p.max(a.p_a).max(a.p_b);
        }
    }
    let st = p.stats();
    println!(
        "boom dropped and shut: max pressure {:.1} bar, port relief open in {} sub-steps ({:.2e} m^3)",
        max_p / 1e5, st.relief_steps, st.relief_volume
    );
    assert!(max_p <= relief && st.max_pressure <= relief);
}

/// Uniform numbers in [-1, 1) from a xorshift64 generator seeded with `seed`.
fn xorshift(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// One checkpoint of [`random_spool_books`], J.
#[derive(Debug, Clone, Copy)]
struct Books {
    /// Time, s.
    t: f64,
    /// Pump energy in (`PlantStats::hydraulic_energy`).
    pump: f64,
    /// What the arm gained from the actuators: `d(KE + PE) - end-stop work`.
    mech_out: f64,
    /// Oil compression energy gained.
    stored: f64,
    /// Throttling, relief, make-up, motor leakage and torque loss, friction.
    losses: f64,
    /// Throttling alone.
    throttling: f64,
    /// `∫ p^2 dV / (2 beta)`: the linear chamber model's stored energy
    /// `V p^2 / (2 beta)` grows by this much more than the flows and the
    /// piston work put in (plant module doc).
    volume_term: f64,
    /// Residual of the hydraulic books alone: pump - (piston work + stored
    /// - volume term + throttling + relief + make-up + leakage).
    hydraulic_residual: f64,
    /// Smallest single loss (each must be >= 0).
    least_loss: f64,
    /// Work exchanged between oil and arm either way, `∫ sum |F_p sdot| dt`.
    exchanged: f64,
}

impl Books {
    /// `pump - (mech_out + (stored - volume_term) + losses)`.
    fn residual(&self) -> f64 {
        self.pump - (self.mech_out + self.stored - self.volume_term + self.losses)
    }
}

/// 4 s of random spool commands (a new one every 0.1 s) from MID, above
/// the ground, at sub-step `dt`, with the books at every command.
fn random_spool_books(dt: f64) -> Vec<Books> {
    let cfg = config();
    let settings = hil_sim::PlantSettings {
        dt,
        ..Default::default()
    };
    let mut p = plant_with(&cfg, "soft", MID, settings);
    let model = Model::new(&cfg.machine).unwrap();
    let mut data = Data::new(&model);
    let beta = p.bulk_modulus();
    let (e0, arm0) = (
        p.stored_energy(),
        arm_energy(&model, &mut data, &p.state().q, &p.state().qd),
    );
    let mut rnd = xorshift(0x1234_5678_u64);
    let mut volume_term = 0.0;
    let mut exchanged = 0.0;
    let mut out = Vec::new();
    let n = (0.1 / dt).round() as usize;
    for _ in 0..40 {
        let cmd = [0.3 * rnd(), 0.6 * rnd(), 0.6 * rnd(), 0.6 * rnd()];
        p.set_spool_commands(cmd);
        for _ in 0..n {
            let before = *p.state();
            p.step().unwrap();
            let after = p.state();
            let o = p.outputs();
            exchanged += (0..4)
                .map(|j| (o.piston_force[j] * o.piston_speed[j]).abs())
                .sum::<f64>()
                * dt;
            assert_eq!(
                p.outputs().soil_force,
                [0.0; 3],
                "the bucket stays clear of the soil"
            );
            for (j, a) in p.actuators().iter().enumerate() {
                let (va0, vb0) = a.volumes(a.displacement(before.q[j]).s);
                let (va1, vb1) = a.volumes(a.displacement(after.q[j]).s);
                let ax = after.axes[j];
                volume_term +=
                    (ax.p_a * ax.p_a * (va1 - va0) + ax.p_b * ax.p_b * (vb1 - vb0)) / (2.0 * beta);
            }
        }
        let st = *p.stats();
        let s = p.state();
        let stored = p.stored_energy() - e0;
        let each = [
            st.throttling_energy,
            st.relief_energy,
            st.makeup_energy,
            st.motor_leakage_energy,
            st.motor_torque_loss_energy,
            st.friction_energy,
        ];
        out.push(Books {
            t: s.time,
            pump: st.hydraulic_energy,
            mech_out: arm_energy(&model, &mut data, &s.q, &s.qd) - arm0 - st.end_stop_energy,
            stored,
            losses: each.iter().sum(),
            throttling: st.throttling_energy,
            volume_term,
            hydraulic_residual: st.hydraulic_energy
                - (st.mechanical_energy
                    + stored
                    + st.throttling_energy
                    + st.relief_energy
                    + st.makeup_energy
                    + st.motor_leakage_energy
                    - volume_term),
            least_loss: each.iter().cloned().fold(f64::INFINITY, f64::min),
            exchanged,
        });
    }
    out
}

/// Where the pump's energy goes, over 4 s of random spool commands: the
/// arm's mechanical energy (kinetic + potential from planner-core's model,
/// less the end stops' work), the oil's compression energy and the losses
/// (throttling, relief, make-up, motor leakage and torque loss, friction)
/// add up to it. Checked at every command (0.1 s):
///
/// - the hydraulic books follow the integrator exactly, to 1e-9: pump =
///   piston work + d(stored) - volume term + throttling + relief + make-up
///   plus leakage (the volume term `∫ p^2 dV / (2 beta)`, at most
///   `p / (2 beta)` = 1.4 % of the displacement work, is the linear chamber
///   model's, see the plant module doc);
/// - no loss is negative (none of them makes energy);
/// - pump = mech out + d(stored) - volume term + losses to 1 % of the work
///   exchanged between oil and arm either way (`∫ sum |F_p sdot| dt`, 191 kJ
///   over the run, where the integrator's error lives; measured <= 0.44 %,
///   and <= 1.1e-4 of the pump energy). What is left is the integrator's:
///   the pressures see the old `sdot` and the arm the new pressures
///   (symplectic Euler, first order), an `O(omega_h dt)` (<= 0.05) share of
///   the exchanged work per oscillation that does not all cancel;
/// - the residual halves with dt: extrapolated to dt = 0 (`2 r(dt/2) - r(dt)`)
///   it is within 1e-5 of the pump energy (measured <= 1.1e-6), so no energy
///   term is missing or made up (one would not shrink with the step).
///
/// The old check (`in >= out + stored`) had 97 % slack: 514 kJ in, 15 kJ out.
#[test]
fn pump_energy_balances_mechanical_out_stored_and_losses() {
    let dt = hil_sim::PlantSettings::default().dt;
    let coarse = random_spool_books(dt);
    let fine = random_spool_books(0.5 * dt);
    for (c, f) in coarse.iter().zip(&fine) {
        assert!(
            c.hydraulic_residual.abs() <= 1e-9 * c.pump,
            "t = {:.1} s: the hydraulic books miss {} J",
            c.t,
            c.hydraulic_residual
        );
        assert!(
            c.least_loss >= -1e-9 * c.pump,
            "t = {:.1} s: a loss is negative ({} J): energy made",
            c.t,
            c.least_loss
        );
        assert!(
            c.residual().abs() <= 0.01 * c.exchanged,
            "t = {:.1} s: pump {} J != mech out {} + stored {} - volume term {} + losses {} J \
             (residual {} J)",
            c.t,
            c.pump,
            c.mech_out,
            c.stored,
            c.volume_term,
            c.losses,
            c.residual()
        );
        // Richardson: the first-order residual extrapolated to dt = 0.
        assert!(
            (2.0 * f.residual() - c.residual()).abs() <= 1e-5 * c.pump,
            "t = {:.1} s: the residual does not halve with dt ({} J at dt, {} J at dt/2): \
             an energy term is missing or made up",
            c.t,
            c.residual(),
            f.residual()
        );
    }
    let (c, f) = (coarse.last().unwrap(), fine.last().unwrap());
    println!(
        "4 s of random spools: pump {:.1} kJ = mech out {:.2} kJ + stored {:+.2} kJ - volume term {:.3} kJ \
         + losses {:.1} kJ (throttling {:.1} kJ); residual {:.1} J = {:.1e} of the pump's, {:.1e} of \
         the {:.0} kJ exchanged ({:.1} J at dt/2, extrapolated {:.2} J); hydraulic books {:.1e} J",
        c.pump / 1e3,
        c.mech_out / 1e3,
        c.stored / 1e3,
        c.volume_term / 1e3,
        c.losses / 1e3,
        c.throttling / 1e3,
        c.residual(),
        c.residual() / c.pump,
        c.residual() / c.exchanged,
        c.exchanged / 1e3,
        f.residual(),
        2.0 * f.residual() - c.residual(),
        c.hydraulic_residual
    );
}

/// The pump never delivers more than `pump_flow_max` in a step: checked on
/// the flow the supply edges actually pass (`pump_flow`, the linearly
/// implicit `Q + dQ/dp dp`, which the energy books bill), not on the
/// start-of-step `Q` (`pump_flow_at_start`). Cases: an overrunning load
/// that drains the inlet chambers to the cavitation floor (all spools fully
/// open with the arm falling: make-up oil from the tank, inlet chambers near
/// 0 bar, so the supply edges would pass more than the pump's flow even at
/// tank pressure), all spools at -1, and 4 s of random full-range spools.
///
/// With the split made on the start-of-step flows (the plant before this
/// test) the valves passed up to 15.0 % more than the pump gives (8.05 l/s,
/// overrunning), 7.3 % (all at -1) and 9.7 % (random): inlet chambers whose
/// pressure falls in the step take more than `Q`. Now: <= 7.000000 l/s in
/// every step, while the start-of-step flow reaches 7.55 l/s.
///
/// While the pump is at its limit it also gives its flow, on average to
/// 0.1 % (measured: short by <= 0.03 %, random spools). In about 2 % of
/// those steps it gives less (down to 6.49 l/s in one step): the split
/// lands on a chamber whose pressure equals the supply pressure, whose
/// load check is judged at the step's start, so that edge's flow jumps
/// from 0 to `dQ/dp dp` as `ps` crosses the chamber pressure.
#[test]
fn pump_flow_never_exceeds_its_limit() {
    let cfg = config();
    let q_max = cfg.machine.hydraulics.pump_flow_max;
    let mut rnd = xorshift(0x9e37_79b9_u64);
    let random: Vec<[f64; 4]> = (0..40).map(|_| [rnd(), rnd(), rnd(), rnd()]).collect();
    // (name, initial pose, spool commands at step k)
    type Case<'a> = (&'a str, [f64; 4], &'a dyn Fn(usize) -> [f64; 4]);
    let cases: [Case; 3] = [
        ("overrunning", [0.0, 0.8, -1.2, -1.0], &|_| {
            [1.0, -1.0, 1.0, -1.0]
        }),
        ("all at -1", MID, &|_| [-1.0; 4]),
        ("random spools", MID, &|k| random[(k / 400).min(39)]),
    ];
    for (name, q0, cmd) in cases {
        let mut p = plant(&cfg, "soft", q0);
        let (mut worst, mut at, mut least, mut start) = (0.0f64, 0.0, f64::INFINITY, 0.0f64);
        let (mut limited_volume, mut limited_steps, mut short) = (0.0, 0u32, 0u32);
        for k in 0..16_000 {
            p.set_spool_commands(cmd(k));
            p.step().unwrap();
            let o = p.outputs();
            start = start.max(o.pump_flow_at_start);
            if o.pump_flow > worst {
                (worst, at) = (o.pump_flow, o.supply_pressure);
            }
            if o.pump_limited {
                least = least.min(o.pump_flow);
                (limited_volume, limited_steps) = (limited_volume + o.pump_flow, limited_steps + 1);
                short += (o.pump_flow < q_max * (1.0 - 1e-6)) as u32;
            }
        }
        println!(
            "{name}: highest pump flow passed {:.6} l/s (limit {:.1}) at {:.2} bar supply; \
             start-of-step flow up to {:.3} l/s; at the limit in {limited_steps} of 16000 steps, \
             mean {:.6} l/s there, lowest {:.3} l/s, {short} steps short by > 1e-6",
            worst * 1e3,
            q_max * 1e3,
            at / 1e5,
            start * 1e3,
            limited_volume / limited_steps.max(1) as f64 * 1e3,
            least * 1e3,
        );
        assert!(
            worst <= q_max * (1.0 + 1e-9),
            "{name}: the valves pass {worst} m^3/s in a step, the pump gives {q_max}"
        );
        let mean = limited_volume / limited_steps.max(1) as f64;
        assert!(
            limited_steps > 1000 && mean >= q_max * (1.0 - 1e-3),
            "{name}: at its limit the pump delivers {mean} m^3/s of {q_max} on average"
        );
    }
}

/// A step that fails leaves the plant as it was, its counters included: a
/// chamber above the relief pressure (the relief would count oil) and a
/// joint speed that overflows the integration.
#[test]
fn a_failed_step_changes_neither_the_state_nor_the_counters() {
    let cfg = config();
    let mut p = plant(&cfg, "soft", MID);
    p.advance(0.1).unwrap();
    let mut s: PlantState = *p.state();
    s.axes[1].p_a = 1e9;
    s.qd[1] = 1e300;
    p.set_state(s).unwrap();
    let (state, stats) = (*p.state(), *p.stats());
    assert!(p.step().is_err(), "the step overflows");
    assert_eq!(*p.state(), state);
    assert_eq!(*p.stats(), stats);
}
