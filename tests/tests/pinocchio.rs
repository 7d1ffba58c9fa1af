//! Our model against Pinocchio (PyPI `pin`) on 1000 random states: joint
//! torques with and without a tip wrench, the mass matrix, the gravity
//! torque, the tip pose, both tip Jacobians and the RNEA derivatives, all to
//! 1e-9 relative (max-norm of the difference over max-norm of Pinocchio's
//! value, per quantity and state). The peer model is built from the same
//! `config/machine.toml` by `tools/peers/pinocchio_model.py`.
use std::process::Command;

use excavator_tests::{peer_available, python, repo_root, scratch_dir};
use nalgebra::Matrix4;
use planner_core::derivatives::rnea_derivatives;
use planner_core::dynamics::{crba, gravity_torque, rnea, ExternalWrench};
use planner_core::kinematics::{forward_kinematics, tip_jacobian_body, tip_jacobian_space};
use planner_core::model::{Data, Model};
use serde::Deserialize;

#[derive(Deserialize)]
struct Reference {
    n: usize,
    pinocchio_version: String,
    states: Vec<State>,
}

#[derive(Deserialize)]
struct State {
    q: [f64; 4],
    qd: [f64; 4],
    qdd: [f64; 4],
    tip_force: [f64; 3],
    tip_moment: [f64; 3],
    tau: [f64; 4],
    tau_wrench: [f64; 4],
    mass_matrix: [[f64; 4]; 4],
    gravity_torque: [f64; 4],
    tip_rotation: [[f64; 3]; 3],
    tip_position: [f64; 3],
    tip_jacobian_body: [[f64; 4]; 6],
    tip_jacobian_space: [[f64; 4]; 6],
    dtau_dq: [[f64; 4]; 4],
    dtau_dqd: [[f64; 4]; 4],
    dtau_dq_wrench: [[f64; 4]; 4],
    dtau_dqd_wrench: [[f64; 4]; 4],
}

const TOL: f64 = 1e-9;

/// max |ours - theirs| / max |theirs| (floored at 1 in SI units).
fn rel(ours: &[f64], theirs: &[f64]) -> f64 {
    let scale = theirs.iter().fold(1.0_f64, |a, b| a.max(b.abs()));
    ours.iter()
        .zip(theirs)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
        / scale
}

fn flat4(m: &[[f64; 4]; 4]) -> Vec<f64> {
    m.iter().flatten().copied().collect()
}

fn ours4(m: &Matrix4<f64>) -> Vec<f64> {
    (0..4)
        .flat_map(|i| (0..4).map(move |j| m[(i, j)]))
        .collect()
}

#[test]
fn model_agrees_with_pinocchio_on_1000_random_states() {
    if !peer_available(&["pinocchio", "numpy"]) {
        return;
    }
    let out = scratch_dir("pinocchio").join("reference.json");
    let root = repo_root();
    let status = Command::new(python())
        .current_dir(&root)
        .args([
            "tools/peers/pinocchio_ref.py",
            "--machine",
            "config/machine.toml",
        ])
        .args(["--n", "1000", "--seed", "7", "--out"])
        .arg(&out)
        .status()
        .expect("run pinocchio_ref.py");
    assert!(status.success(), "pinocchio_ref.py failed");
    let reference: Reference =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).expect("reference JSON");
    assert_eq!(reference.n, 1000);
    assert_eq!(reference.states.len(), 1000);

    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let mut d = Data::new(&model);
    let mut worst = [0.0_f64; 10];
    let names = [
        "tau",
        "tau_wrench",
        "M",
        "gravity",
        "tip pose",
        "J_space",
        "J_body",
        "dtau_dq",
        "dtau_dqd",
        "dtau_dq_wrench",
    ];
    for s in &reference.states {
        let ext = ExternalWrench::Tip {
            force: s.tip_force,
            moment: s.tip_moment,
        };
        let none = ExternalWrench::None;
        let tau = rnea(&model, &mut d, &s.q, &s.qd, &s.qdd, &none).unwrap();
        let tau_w = rnea(&model, &mut d, &s.q, &s.qd, &s.qdd, &ext).unwrap();
        let m = crba(&model, &mut d, &s.q).unwrap();
        let g = gravity_torque(&model, &mut d, &s.q).unwrap();
        forward_kinematics(&model, &mut d, &s.q).unwrap();
        let r = d.tip.rotation;
        let pose: Vec<f64> = (0..3)
            .flat_map(|i| (0..3).map(move |j| r[(i, j)]))
            .chain(d.tip.translation.iter().copied())
            .collect();
        let pose_ref: Vec<f64> = s
            .tip_rotation
            .iter()
            .flatten()
            .chain(s.tip_position.iter())
            .copied()
            .collect();
        // Pinocchio's Jacobian rows are [v; w], ours [w; v].
        let reorder = |j: &nalgebra::Matrix6x4<f64>| -> Vec<f64> {
            [3, 4, 5, 0, 1, 2]
                .iter()
                .flat_map(|&r| (0..4).map(move |c| j[(r, c)]))
                .collect()
        };
        let js = reorder(&tip_jacobian_space(&d));
        let jb = reorder(&tip_jacobian_body(&d));
        let der = rnea_derivatives(&model, &mut d, &s.q, &s.qd, &s.qdd, &none).unwrap();
        let der_w = rnea_derivatives(&model, &mut d, &s.q, &s.qd, &s.qdd, &ext).unwrap();
        assert!(rel(&ours4(&der_w.dtau_dqd), &flat4(&s.dtau_dqd_wrench)) <= TOL);
        let errs = [
            rel(&tau, &s.tau),
            rel(&tau_w, &s.tau_wrench),
            rel(&ours4(&m), &flat4(&s.mass_matrix)),
            rel(&g, &s.gravity_torque),
            rel(&pose, &pose_ref),
            rel(
                &js,
                &s.tip_jacobian_space
                    .iter()
                    .flatten()
                    .copied()
                    .collect::<Vec<_>>(),
            ),
            rel(
                &jb,
                &s.tip_jacobian_body
                    .iter()
                    .flatten()
                    .copied()
                    .collect::<Vec<_>>(),
            ),
            rel(&ours4(&der.dtau_dq), &flat4(&s.dtau_dq)),
            rel(&ours4(&der.dtau_dqd), &flat4(&s.dtau_dqd)),
            rel(&ours4(&der_w.dtau_dq), &flat4(&s.dtau_dq_wrench)),
        ];
        for (k, e) in errs.iter().enumerate() {
            worst[k] = worst[k].max(*e);
            assert!(
                *e <= TOL,
                "{}: relative error {e:.2e} at q {:?}",
                names[k],
                s.q
            );
        }
    }
    eprintln!(
        "pinocchio {}: worst relative errors over 1000 states:",
        reference.pinocchio_version
    );
    for (n, w) in names.iter().zip(worst) {
        eprintln!("  {n:16} {w:.2e}");
    }
}
