//! The plant's use of planner_core::linkage: moment arm = d(length)/dq and
//! strokes within the cylinders over each joint range.

mod common;

use common::*;

#[test]
fn moment_arm_is_the_numerical_derivative_of_the_stroke() {
    let cfg = config();
    let p = plant(&cfg, "soft", MID);
    let lim = cfg.machine.limits();
    for j in 1..4 {
        let a = &p.actuators()[j];
        let h = 1e-6;
        for k in 0..=50 {
            let q = lim[j].q_min + (lim[j].q_max - lim[j].q_min) * k as f64 / 50.0;
            let num = (a.displacement(q + h).s - a.displacement(q - h).s) / (2.0 * h);
            let ana = a.displacement(q).ds_dq;
            assert!(
                (num - ana).abs() < 1e-6,
                "joint {j} q {q}: ds/dq {ana} vs numerical {num}"
            );
        }
    }
}

#[test]
fn strokes_stay_within_the_cylinders_over_each_joint_range() {
    let cfg = config();
    let p = plant(&cfg, "soft", MID);
    let lim = cfg.machine.limits();
    for j in 1..4 {
        let a = &p.actuators()[j];
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for k in 0..=200 {
            let q = lim[j].q_min + (lim[j].q_max - lim[j].q_min) * k as f64 / 200.0;
            let d = a.displacement(q);
            lo = lo.min(d.s);
            hi = hi.max(d.s);
            // The moment arm keeps its sign (no toggle point inside the range).
            assert!(
                d.ds_dq.abs() > 0.0
                    && d.ds_dq.signum() == a.displacement(lim[j].q_min).ds_dq.signum()
            );
        }
        println!(
            "joint {j}: stroke {lo:.3} .. {hi:.3} m of 0 .. {:.3}",
            a.stroke
        );
        assert!(lo >= 0.0 && hi <= a.stroke, "joint {j} leaves its stroke");
    }
}

/// The joint torque the plant applies is the pressure force through the
/// moment arm with the linkage's sign (tau = sign m F): checked by holding a
/// pose, where that torque must equal gravity.
#[test]
fn actuator_torque_uses_the_linkage_sign_and_arm() {
    let cfg = config();
    let mut p = plant(&cfg, "soft", CARRY);
    p.advance(0.01).unwrap();
    let st = *p.state();
    let out = *p.outputs();
    for j in 1..4 {
        let a = &p.actuators()[j];
        let cyl = planner_core::linkage::Cylinder::new(match j {
            1 => cfg.machine.hydraulics.boom,
            2 => cfg.machine.hydraulics.stick,
            _ => cfg.machine.hydraulics.bucket,
        });
        let f = st.axes[j].p_a * a.area_a - st.axes[j].p_b * a.area_b;
        let (fric, _) = a.friction(
            a.displacement(st.q[j]).ds_dq * st.qd[j],
            p.settings().coulomb_velocity,
        );
        let expect = cyl.torque(st.q[j], f + fric);
        assert!((out.tau_actuator[j] - expect).abs() <= 1e-6 * expect.abs().max(1.0));
    }
}
