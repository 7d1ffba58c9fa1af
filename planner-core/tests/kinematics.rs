//! Forward kinematics against the planar closed form of `config/machine.toml`,
//! and the tip Jacobians against central differences of FK.
mod common;

use common::{model, Rng};
use nalgebra::{Matrix3, Vector3};
use planner_core::kinematics::{
    forward_kinematics, heading, tip_jacobian_body, tip_jacobian_space,
};
use planner_core::model::Data;
use planner_core::params::NJ;

/// The header formula: p_tip = foot + L1 (c1, s1) + L2 (c12, s12) + L3 (c123, s123), in (r, z).
fn planar_tip(m: &planner_core::params::MachineParams, q: &[f64; 4]) -> [f64; 2] {
    let (p1, p2, p3) = (q[1], q[1] + q[2], q[1] + q[2] + q[3]);
    let f = m.boom_foot;
    [
        f[0] + m.boom.length * p1.cos() + m.stick.length * p2.cos() + m.bucket.length * p3.cos(),
        f[1] + m.boom.length * p1.sin() + m.stick.length * p2.sin() + m.bucket.length * p3.sin(),
    ]
}

#[test]
fn tip_matches_planar_closed_form() {
    let model = model();
    let mut data = Data::new(&model);
    let mut rng = Rng(11);
    for _ in 0..500 {
        let q = rng.position(&model);
        forward_kinematics(&model, &mut data, &q).unwrap();
        let rz = planar_tip(&model.params, &q);
        let p = data.tip.translation;
        // Swing turns the excavation plane about +z.
        let (s0, c0) = q[0].sin_cos();
        let expect = Vector3::new(rz[0] * c0, rz[0] * s0, rz[1]);
        assert!((p - expect).norm() < 1e-12, "q {q:?}: {p:?} vs {expect:?}");
        // Heading: the bucket-frame heading turned by phi3 in the plane.
        let h = model.params.bucket_shape.heading;
        let phi3 = q[1] + q[2] + q[3];
        let hr = h[0] * phi3.cos() - h[1] * phi3.sin();
        let hz = h[0] * phi3.sin() + h[1] * phi3.cos();
        let dh = heading(&model, &data);
        assert!((dh - Vector3::new(hr * c0, hr * s0, hz)).norm() < 1e-12);
    }
}

#[test]
fn scenario_tips_match_stated_values() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = planner_core::model::Model::new(&cfg.machine).unwrap();
    let mut data = Data::new(&model);
    for path in cfg.scenario_paths().unwrap() {
        let s = excavator_config::load_scenario(&path, &cfg.soils).unwrap();
        let stated = s.initial.stated.as_ref().unwrap();
        for (k, q) in s.params.initial_keypoints.iter().enumerate() {
            forward_kinematics(&model, &mut data, q).unwrap();
            let p = data.tip.translation;
            let e = stated.tip[k];
            assert!(
                (p.x - e[0]).abs() < 1e-3 && (p.z - e[1]).abs() < 1e-3,
                "{} k{k}",
                s.name
            );
            let dh = heading(&model, &data);
            let ang = dh.z.atan2(dh.x).to_degrees();
            let d = (ang - stated.heading_deg[k] + 540.0).rem_euclid(360.0) - 180.0;
            assert!(
                d.abs() < 0.05,
                "{} k{k}: heading {ang} vs {}",
                s.name,
                stated.heading_deg[k]
            );
        }
    }
}

fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    let c = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let th = c.acos();
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    );
    if th < 1e-9 {
        v * 0.5
    } else {
        v * (th / (2.0 * th.sin()))
    }
}

#[test]
fn jacobians_match_central_differences() {
    let model = model();
    let mut data = Data::new(&model);
    let mut rng = Rng(5);
    let eps = 1e-6;
    for _ in 0..200 {
        let q = rng.position(&model);
        forward_kinematics(&model, &mut data, &q).unwrap();
        let js = tip_jacobian_space(&data);
        let jb = tip_jacobian_body(&data);
        let t0 = data.tip;
        for j in 0..NJ {
            let mut qp = q;
            let mut qm = q;
            qp[j] += eps;
            qm[j] -= eps;
            forward_kinematics(&model, &mut data, &qp).unwrap();
            let tp = data.tip;
            forward_kinematics(&model, &mut data, &qm).unwrap();
            let tm = data.tip;
            // Body twist: log(T0^-1 T(q+e)) / e, central.
            let dp_body = t0.rotation.transpose() * (tp.translation - tm.translation) / (2.0 * eps);
            let dw_body = (log_so3(&(t0.rotation.transpose() * tp.rotation))
                - log_so3(&(t0.rotation.transpose() * tm.rotation)))
                / (2.0 * eps);
            for r in 0..3 {
                assert!((jb[(r, j)] - dw_body[r]).abs() < 1e-7, "body w");
                assert!((jb[(r + 3, j)] - dp_body[r]).abs() < 1e-6, "body v");
            }
            // Space twist: w_s = R w_b, v_s = p_dot - w_s x p.
            let w_s = t0.rotation * dw_body;
            let v_s = (tp.translation - tm.translation) / (2.0 * eps) - w_s.cross(&t0.translation);
            for r in 0..3 {
                assert!((js[(r, j)] - w_s[r]).abs() < 1e-7, "space w");
                assert!((js[(r + 3, j)] - v_s[r]).abs() < 1e-6, "space v");
            }
        }
    }
}
