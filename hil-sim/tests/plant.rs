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

/// Over moves driven by random spool commands, the circuit takes at least
/// the energy the pressures put into the pistons plus what the oil stores.
#[test]
fn hydraulic_power_in_covers_mechanical_power_out() {
    let cfg = config();
    let mut p = plant(&cfg, "soft", MID);
    let e0 = p.stored_energy();
    let mut seed = 0x1234_5678_u64;
    let mut rnd = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for k in 0..40 {
        let cmd = [0.3 * rnd(), 0.6 * rnd(), 0.6 * rnd(), 0.6 * rnd()];
        p.set_spool_commands(cmd);
        p.advance(0.1).unwrap();
        let st = p.stats();
        let de = p.stored_energy() - e0;
        assert!(
            st.hydraulic_energy >= st.mechanical_energy + de - 1e-3 * st.hydraulic_energy.abs(),
            "after {} s: in {} J < out {} J + stored {} J",
            (k + 1) as f64 * 0.1,
            st.hydraulic_energy,
            st.mechanical_energy,
            de
        );
    }
    let st = p.stats();
    println!(
        "4 s of random spools: hydraulic energy in {:.0} kJ, mechanical out {:.0} kJ, stored {:+.1} kJ",
        st.hydraulic_energy / 1e3, st.mechanical_energy / 1e3, (p.stored_energy() - e0) / 1e3
    );
}

/// The pump never delivers more than `pump_flow_max`, even when overrunning
/// loads drain the inlet chambers down to the cavitation floor (all spools
/// fully open with the arm falling: make-up oil from the tank, inlet chambers
/// near 0 bar, so the supply edges would pass more than the pump's flow even
/// at tank pressure).
#[test]
fn pump_flow_never_exceeds_its_limit() {
    let cfg = config();
    let q_max = cfg.machine.hydraulics.pump_flow_max;
    for (q0, cmd) in [
        ([0.0, 0.8, -1.2, -1.0], [1.0, -1.0, 1.0, -1.0]),
        (MID, [-1.0; 4]),
    ] {
        let mut p = plant(&cfg, "soft", q0);
        p.set_spool_commands(cmd);
        let (mut worst, mut at) = (0.0f64, 0.0);
        for _ in 0..12_000 {
            p.step().unwrap();
            let o = p.outputs();
            if o.pump_flow > worst {
                (worst, at) = (o.pump_flow, o.supply_pressure);
            }
        }
        println!(
            "from {q0:?} spools {cmd:?}: highest pump flow {:.3} l/s (limit {:.1}) at {:.2} bar supply",
            worst * 1e3,
            q_max * 1e3,
            at / 1e5
        );
        assert!(
            worst <= q_max * (1.0 + 1e-9),
            "the pump delivers {worst} m^3/s, its limit is {q_max}"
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
