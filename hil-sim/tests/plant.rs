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
