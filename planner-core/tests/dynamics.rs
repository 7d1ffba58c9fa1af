//! Inverse dynamics: power balance, mass matrix, statics by hand, exact
//! derivatives against central differences, typed errors.
mod common;

use common::{model, rel_err, Rng};
use nalgebra::{Vector3, Vector4};
use planner_core::derivatives::rnea_derivatives;
use planner_core::dynamics::{
    crba, gravity_torque, kinetic_energy, potential_energy, rnea, ExternalWrench,
};
use planner_core::error::{StateError, StateQuantity};
use planner_core::kinematics::{bucket_twist, tip_jacobian_space};
use planner_core::model::{Data, JointVector, Model};
use planner_core::params::NJ;
use planner_core::spatial::Force;

fn random_tip_wrench(rng: &mut Rng) -> ExternalWrench {
    ExternalWrench::Tip {
        force: [
            rng.uniform(-1e5, 1e5),
            rng.uniform(-1e5, 1e5),
            rng.uniform(-1e5, 1e5),
        ],
        moment: [
            rng.uniform(-2e4, 2e4),
            rng.uniform(-2e4, 2e4),
            rng.uniform(-2e4, 2e4),
        ],
    }
}

#[test]
fn id_equals_mass_matrix_times_qdd_plus_bias() {
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(3);
    for _ in 0..300 {
        let q = rng.position(&model);
        let qd = rng.vector(0.8);
        let qdd = rng.vector(2.0);
        let tau = rnea(&model, &mut d, &q, &qd, &qdd, &ExternalWrench::None).unwrap();
        let b = rnea(&model, &mut d, &q, &qd, &[0.0; NJ], &ExternalWrench::None).unwrap();
        let m = crba(&model, &mut d, &q).unwrap();
        let pred = m * Vector4::from(qdd) + Vector4::from(b);
        assert!(rel_err(pred.as_slice(), &tau) < 1e-9);
    }
}

#[test]
fn mass_matrix_symmetric_positive_definite() {
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(8);
    for _ in 0..500 {
        let q = rng.position(&model);
        let m = crba(&model, &mut d, &q).unwrap();
        assert!((m - m.transpose()).abs().max() < 1e-9 * m.abs().max());
        let eig = m.symmetric_eigen();
        assert!(eig.eigenvalues.min() > 0.0, "M not PD at {q:?}");
    }
}

/// Planar statics by hand: tau_i = -sum_{links j >= i} m_j g (r_com_j - r_joint_i)
/// with our sign (positive torque lifts, gravity pulls down), at q0 = 0.
fn gravity_by_hand(model: &Model, q: &JointVector) -> [f64; 3] {
    let p = &model.params;
    let g = p.gravity;
    let phi = [q[1], q[1] + q[2], q[1] + q[2] + q[3]];
    let links = [&p.boom, &p.stick, &p.bucket];
    let mut joint_r = [p.boom_foot[0], 0.0, 0.0];
    let mut com_r = [0.0; 3];
    for i in 0..3 {
        let (s, c) = phi[i].sin_cos();
        let l = links[i];
        // COM in the link frame (x along the line, z turned +90 deg).
        com_r[i] = joint_r[i] + l.mass.com[0] * c - l.mass.com[2] * s;
        if i < 2 {
            joint_r[i + 1] = joint_r[i] + l.length * c;
        }
    }
    let mut tau = [0.0; 3];
    for i in 0..3 {
        for j in i..3 {
            tau[i] += links[j].mass.mass * g * (com_r[j] - joint_r[i]);
        }
    }
    tau
}

#[test]
fn gravity_torque_matches_planar_statics() {
    let model = model();
    let mut d = Data::new(&model);
    for q in [
        [0.0, 0.35161, -1.45451, -0.14451],
        [0.0, -0.5, -2.0, -1.0],
        [0.0, 0.9, -0.7, 0.3],
    ] {
        let tau = gravity_torque(&model, &mut d, &q).unwrap();
        let hand = gravity_by_hand(&model, &q);
        for i in 0..3 {
            // tau_i = sum m g (r_com - r_joint) (a COM ahead of the joint needs a lifting torque).
            assert!(
                (tau[i + 1] - hand[i]).abs() < 1e-8 * hand[i].abs().max(1.0),
                "{q:?} joint {}: {} vs {}",
                i + 1,
                tau[i + 1],
                hand[i]
            );
        }
        // No swing torque from gravity (the swing axis is vertical).
        assert!(tau[0].abs() < 1e-9);
    }
}

/// A smooth trajectory q(t) = q0 + a sin(w t + phase), with its derivatives.
fn traj(q0: &JointVector, amp: &JointVector, w: &JointVector, t: f64) -> [JointVector; 3] {
    let mut out = [[0.0; NJ]; 3];
    for j in 0..NJ {
        let (s, c) = (w[j] * t + j as f64).sin_cos();
        out[0][j] = q0[j] + amp[j] * s;
        out[1][j] = amp[j] * w[j] * c;
        out[2][j] = -amp[j] * w[j] * w[j] * s;
    }
    out
}

#[test]
fn power_balance_along_random_smooth_trajectories() {
    // tau . qd = d/dt (T + U) - power of the tip wrench on the bucket,
    // i.e. the actuators supply the energy change plus what the load takes.
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(21);
    for _ in 0..20 {
        let mut q0 = rng.position(&model);
        for (j, l) in model.limits.iter().enumerate() {
            q0[j] = 0.5 * (l.q_min + l.q_max) + 0.3 * (q0[j] - 0.5 * (l.q_min + l.q_max));
        }
        let amp = rng.vector(0.2);
        let w = [
            rng.uniform(0.5, 2.0),
            rng.uniform(0.5, 2.0),
            rng.uniform(0.5, 2.0),
            rng.uniform(0.5, 2.0),
        ];
        let ext = random_tip_wrench(&mut rng);
        for k in 0..20 {
            let t = 0.37 * k as f64;
            let [q, qd, qdd] = traj(&q0, &amp, &w, t);
            let tau = rnea(&model, &mut d, &q, &qd, &qdd, &ext).unwrap();
            let wrench = ext.to_base(&d);
            let twist = bucket_twist(&d, &qd);
            let load_power = twist.dot(&wrench);
            let p_in: f64 = tau.iter().zip(qd.iter()).map(|(a, b)| a * b).sum();
            // d/dt energy by central difference of the analytic trajectory.
            let h = 1e-5;
            let energy = |tt: f64, d: &mut Data| {
                let [q, qd, _] = traj(&q0, &amp, &w, tt);
                rnea(&model, d, &q, &qd, &[0.0; NJ], &ExternalWrench::None).unwrap();
                kinetic_energy(d) + potential_energy(&model, d)
            };
            let de = (energy(t + h, &mut d) - energy(t - h, &mut d)) / (2.0 * h);
            let scale = p_in.abs().max(load_power.abs()).max(1e3);
            assert!(
                (p_in - (de - load_power)).abs() < 1e-6 * scale,
                "{p_in} vs {de} - {load_power}"
            );
        }
    }
}

#[test]
fn tip_wrench_enters_as_minus_j_transpose_r() {
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(4);
    for _ in 0..100 {
        let q = rng.position(&model);
        let qd = rng.vector(0.5);
        let qdd = rng.vector(1.0);
        let ext = random_tip_wrench(&mut rng);
        let t1 = rnea(&model, &mut d, &q, &qd, &qdd, &ext).unwrap();
        let w = ext.to_base(&d);
        let t0 = rnea(&model, &mut d, &q, &qd, &qdd, &ExternalWrench::None).unwrap();
        let js = tip_jacobian_space(&d);
        let wv = nalgebra::Vector6::new(w.m.x, w.m.y, w.m.z, w.f.x, w.f.y, w.f.z);
        let jt = js.transpose() * wv;
        for j in 0..NJ {
            assert!((t1[j] - (t0[j] - jt[j])).abs() < 1e-7 * t1[j].abs().max(1.0));
        }
    }
}

fn check_derivatives(ext_of: impl Fn(&mut Rng) -> ExternalWrench, seed: u64) {
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(seed);
    for _ in 0..200 {
        let q = rng.position(&model);
        let qd = rng.vector(0.8);
        let qdd = rng.vector(2.0);
        let ext = ext_of(&mut rng);
        let der = rnea_derivatives(&model, &mut d, &q, &qd, &qdd, &ext).unwrap();
        let tau = rnea(&model, &mut d, &q, &qd, &qdd, &ext).unwrap();
        assert!(rel_err(&der.tau, &tau) < 1e-12);
        let scale = tau.iter().fold(1e3_f64, |a, b| a.max(b.abs()));
        for j in 0..NJ {
            for (which, h) in [(0, 1e-4), (1, 1e-3), (2, 1e-2)] {
                let (mut p, mut m) = ([q, qd, qdd], [q, qd, qdd]);
                p[which][j] += h;
                m[which][j] -= h;
                let tp = rnea(&model, &mut d, &p[0], &p[1], &p[2], &ext).unwrap();
                let tm = rnea(&model, &mut d, &m[0], &m[1], &m[2], &ext).unwrap();
                let an = match which {
                    0 => der.dtau_dq,
                    1 => der.dtau_dqd,
                    _ => der.dtau_dqdd,
                };
                for i in 0..NJ {
                    let fd = (tp[i] - tm[i]) / (2.0 * h);
                    let err = (an[(i, j)] - fd).abs();
                    // Relative 1e-6, floored at 1e-3 of the column's largest entry
                    // (an exact zero next to 1e5 N m/rad sees only FD round-off).
                    let col = (0..NJ).fold(1.0_f64, |a, r| a.max(an[(r, j)].abs()));
                    // Plus the round-off floor of the difference quotient itself.
                    let roundoff = 1e-13 * scale / h;
                    assert!(
                        err <= 1e-6 * fd.abs().max(an[(i, j)].abs()).max(1e-3 * col) + roundoff,
                        "d tau_{i}/d x{which}_{j}: analytic {} vs fd {fd}",
                        an[(i, j)]
                    );
                }
            }
        }
    }
}

#[test]
fn derivatives_match_central_differences_without_wrench() {
    check_derivatives(|_| ExternalWrench::None, 31);
}

#[test]
fn derivatives_match_central_differences_with_tip_wrench() {
    check_derivatives(random_tip_wrench, 32);
}

#[test]
fn derivatives_match_with_base_wrench() {
    check_derivatives(
        |r| {
            ExternalWrench::Base(Force {
                m: Vector3::new(
                    r.uniform(-1e4, 1e4),
                    r.uniform(-1e4, 1e4),
                    r.uniform(-1e4, 1e4),
                ),
                f: Vector3::new(
                    r.uniform(-1e5, 1e5),
                    r.uniform(-1e5, 1e5),
                    r.uniform(-1e5, 1e5),
                ),
            })
        },
        33,
    );
}

#[test]
fn bad_states_give_typed_errors() {
    let model = model();
    let mut d = Data::new(&model);
    let ok = [0.0, 0.3, -1.2, -0.8];
    let z = [0.0; NJ];
    let mut q = ok;
    q[2] = f64::NAN;
    assert!(matches!(
        rnea(&model, &mut d, &q, &z, &z, &ExternalWrench::None),
        Err(StateError::NonFinite {
            quantity: StateQuantity::Position,
            joint: 2
        })
    ));
    let mut q = ok;
    q[1] = 2.0;
    assert!(matches!(
        rnea(&model, &mut d, &q, &z, &z, &ExternalWrench::None),
        Err(StateError::OutOfRange { joint: 1, .. })
    ));
    let qd = [0.0, f64::INFINITY, 0.0, 0.0];
    assert!(matches!(
        rnea_derivatives(&model, &mut d, &ok, &qd, &z, &ExternalWrench::None),
        Err(StateError::NonFinite {
            quantity: StateQuantity::Velocity,
            joint: 1
        })
    ));
    let ext = ExternalWrench::Tip {
        force: [0.0, f64::NAN, 0.0],
        moment: [0.0; 3],
    };
    assert!(matches!(
        rnea(&model, &mut d, &ok, &z, &z, &ext),
        Err(StateError::NonFinite {
            quantity: StateQuantity::Wrench,
            joint: 1
        })
    ));
}
