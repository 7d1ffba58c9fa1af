//! Independent cross-checks of the physics: the RNEA against a Lagrangian
//! written from scratch, the soil wrench against problem.md's formulas and
//! virtual work, and the soil derivatives against finite differences.
mod common;

use common::{machine, model, Rng};
use planner_core::dynamics::{rnea, ExternalWrench};
use planner_core::model::Data;
use planner_core::params::{MachineParams, NJ};

/// `(r, z)` of a point given as `(x, z)` in the frame of arm link `link`
/// (1 boom, 2 stick, 3 bucket), by hand from machine.toml's planar FK.
fn arm_point(m: &MachineParams, q: &[f64; NJ], link: usize, local: [f64; 2]) -> [f64; 2] {
    let lengths = [m.boom.length, m.stick.length, m.bucket.length];
    let mut p = m.boom_foot;
    let mut phi = 0.0;
    for k in 1..=link {
        phi += q[k];
        if k < link {
            p[0] += lengths[k - 1] * phi.cos();
            p[1] += lengths[k - 1] * phi.sin();
        }
    }
    let (s, c) = phi.sin_cos();
    [
        p[0] + local[0] * c - local[1] * s,
        p[1] + local[0] * s + local[1] * c,
    ]
}

/// `d (r, z) / d q` of [`arm_point`], by hand.
fn arm_point_jacobian(
    m: &MachineParams,
    q: &[f64; NJ],
    link: usize,
    local: [f64; 2],
) -> [[f64; 2]; NJ] {
    let lengths = [m.boom.length, m.stick.length, m.bucket.length];
    let mut phis = [0.0; 4];
    let mut phi = 0.0;
    for k in 1..=link {
        phi += q[k];
        phis[k] = phi;
    }
    // d p / d phi_k.
    let mut dphi = [[0.0; 2]; 4];
    for k in 1..link {
        dphi[k] = [
            -lengths[k - 1] * phis[k].sin(),
            lengths[k - 1] * phis[k].cos(),
        ];
    }
    let (s, c) = phis[link].sin_cos();
    dphi[link] = [-local[0] * s - local[1] * c, local[0] * c - local[1] * s];
    // phi_k = q_1 + .. + q_k: d p / d q_j = sum_{k >= j} d p / d phi_k.
    let mut out = [[0.0; 2]; NJ];
    for j in 1..=link {
        for k in j..=link {
            out[j][0] += dphi[k][0];
            out[j][1] += dphi[k][1];
        }
    }
    out
}

/// Kinetic and potential energy of the machine at `(q, qd)`, written from
/// machine.toml alone (no planner-core kinematics).
fn energies(m: &MachineParams, q: &[f64; NJ], qd: &[f64; NJ]) -> (f64, f64) {
    let g = m.gravity;
    let (s0, c0) = q[0].sin_cos();
    // World = Rz(q0) (r, y, z); velocity of a body point (r, 0, z) of the plane.
    let world_v = |r: f64, rd: f64, zd: f64| -> [f64; 3] {
        [rd * c0 - r * s0 * qd[0], rd * s0 + r * c0 * qd[0], zd]
    };
    let mut t = 0.0;
    let mut v = 0.0;
    // Swing: COM given in O at q0 = 0, principal axes = O axes.
    {
        let sw = &m.swing.mass;
        let c = sw.com;
        let vel = [
            -qd[0] * (c[0] * s0 + c[1] * c0),
            qd[0] * (c[0] * c0 - c[1] * s0),
            0.0,
        ];
        t += 0.5 * sw.mass * (vel[0] * vel[0] + vel[1] * vel[1]);
        t += 0.5 * sw.inertia_com[2] * qd[0] * qd[0];
        v += sw.mass * g * c[2];
    }
    let links = [&m.boom, &m.stick, &m.bucket];
    let mut phid = 0.0;
    for link in 1..=3 {
        let mp = &links[link - 1].mass;
        let local = [mp.com[0], mp.com[2]];
        let p = arm_point(m, q, link, local);
        let jac = arm_point_jacobian(m, q, link, local);
        let (mut rd, mut zd) = (0.0, 0.0);
        for j in 1..=link {
            rd += jac[j][0] * qd[j];
            zd += jac[j][1] * qd[j];
        }
        let vel = world_v(p[0], rd, zd);
        t += 0.5 * mp.mass * (vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2]);
        v += mp.mass * g * p[1];
        // Angular velocity: qd0 about +z plus phid about the plane's -y,
        // in the link's own axes (x along the link, y the joint axis, z across).
        phid += qd[link];
        let phi: f64 = (1..=link).map(|k| q[k]).sum();
        // Link axes in world: x = Rz (cos phi, 0, sin phi), y = Rz (0, 1, 0),
        // z = Rz (-sin phi, 0, cos phi); w = qd0 e_z - phid Rz e_y.
        // Components: w . x = qd0 sin phi, w . y = -phid, w . z = qd0 cos phi.
        let (sp, cp) = phi.sin_cos();
        let w = [qd[0] * sp, -phid, qd[0] * cp];
        let i = mp.inertia_com;
        t += 0.5 * (i[0] * w[0] * w[0] + i[1] * w[1] * w[1] + i[2] * w[2] * w[2]);
    }
    (t, v)
}

/// Inverse dynamics from the Lagrangian by finite differences:
/// `tau = d/dt dT/dqd - dT/dq + dV/dq` along `q + qd t + qdd t^2 / 2`.
fn lagrange_torque(m: &MachineParams, q: &[f64; NJ], qd: &[f64; NJ], qdd: &[f64; NJ]) -> [f64; NJ] {
    let kin = |q: &[f64; NJ], qd: &[f64; NJ]| energies(m, q, qd).0;
    let pot = |q: &[f64; NJ]| energies(m, q, &[0.0; NJ]).1;
    // T is quadratic in qd: a central difference in qd is exact.
    let dt_dqd = |q: &[f64; NJ], qd: &[f64; NJ], i: usize| {
        let d = 0.5;
        let (mut a, mut b) = (*qd, *qd);
        a[i] += d;
        b[i] -= d;
        (kin(q, &a) - kin(q, &b)) / (2.0 * d)
    };
    let along = |t: f64| -> ([f64; NJ], [f64; NJ]) {
        (
            std::array::from_fn(|j| q[j] + qd[j] * t + 0.5 * qdd[j] * t * t),
            std::array::from_fn(|j| qd[j] + qdd[j] * t),
        )
    };
    // Fourth-order central difference.
    let d4 = |f: &dyn Fn(f64) -> f64, h: f64| {
        (8.0 * (f(h) - f(-h)) - (f(2.0 * h) - f(-2.0 * h))) / (12.0 * h)
    };
    std::array::from_fn(|i| {
        let ddt = d4(
            &|t| {
                let (qq, vv) = along(t);
                dt_dqd(&qq, &vv, i)
            },
            1e-3,
        );
        let shift = |x: f64| {
            let mut qq = *q;
            qq[i] += x;
            qq
        };
        let dtdq = d4(&|x| kin(&shift(x), qd), 1e-3);
        let dvdq = d4(&|x| pot(&shift(x)), 1e-3);
        ddt - dtdq + dvdq
    })
}

#[test]
fn hand_fk_matches_model_fk() {
    // The hand geometry above is what the Lagrangian stands on.
    let mp = machine();
    let mdl = model();
    let mut data = Data::new(&mdl);
    let mut rng = Rng(7);
    for _ in 0..50 {
        let q = rng.position(&mdl);
        planner_core::kinematics::forward_kinematics(&mdl, &mut data, &q).unwrap();
        let tip = arm_point(&mp, &q, 3, [mp.bucket.length, 0.0]);
        let p = data.tip.translation;
        let (s0, c0) = q[0].sin_cos();
        let expect = [tip[0] * c0, tip[0] * s0, tip[1]];
        for k in 0..3 {
            assert!(
                (p[k] - expect[k]).abs() < 1e-12,
                "{q:?}: {p:?} vs {expect:?}"
            );
        }
    }
}

#[test]
fn rnea_matches_an_independent_lagrangian() {
    let mp = machine();
    let mdl = model();
    let mut data = Data::new(&mdl);
    let mut rng = Rng(11);
    let mut worst: f64 = 0.0;
    for n in 0..60 {
        let mut q = rng.position(&mdl);
        if n % 3 == 0 {
            // At the joint limits too.
            for (j, l) in mdl.limits.iter().enumerate() {
                if rng.next_f64() < 0.5 {
                    q[j] = if rng.next_f64() < 0.5 {
                        l.q_min
                    } else {
                        l.q_max
                    };
                }
            }
        }
        let qd = rng.vector(0.8);
        let qdd = rng.vector(3.0);
        let tau = rnea(&mdl, &mut data, &q, &qd, &qdd, &ExternalWrench::None).unwrap();
        let (t, v) = energies(&mp, &q, &qd);
        let ke = planner_core::dynamics::kinetic_energy(&data);
        let pe = planner_core::dynamics::potential_energy(&mdl, &data);
        assert!((ke - t).abs() < 1e-9 * t.max(1.0), "KE {ke} vs {t}");
        assert!((pe - v).abs() < 1e-9 * v.abs().max(1.0), "PE {pe} vs {v}");
        let lag = lagrange_torque(&mp, &q, &qd, &qdd);
        for j in 0..NJ {
            let err = (tau[j] - lag[j]).abs();
            worst = worst.max(err);
            assert!(
                err < 1e-6 * lag[j].abs().max(1e3),
                "joint {j} at {q:?} {qd:?} {qdd:?}: rnea {} vs lagrange {}",
                tau[j],
                lag[j]
            );
        }
    }
    eprintln!("worst |rnea - lagrange| = {worst:e} N m");
}

/// The soil force on one element straight from problem.md (smoothed norms,
/// softplus depth, sigmoid gate), world frame.
#[allow(clippy::too_many_arguments)]
fn element_force_by_hand(
    soil: &planner_core::params::SoilParams,
    g: f64,
    eps_v: f64,
    eps_h: f64,
    depth: f64,
    v: [f64; 3],
    n: [f64; 3],
    area: f64,
) -> [f64; 3] {
    let u = depth / eps_h;
    let gate = 1.0 / (1.0 + (-u).exp());
    let h = eps_h * (u.max(0.0) + (-u.abs()).exp().ln_1p());
    let p = soil.rho * g * h;
    let vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
    let vt = [v[0] - vn * n[0], v[1] - vn * n[1], v[2] - vn * n[2]];
    let vn_s = (vn * vn + eps_v * eps_v).sqrt();
    let vt_s = (vt[0] * vt[0] + vt[1] * vt[1] + vt[2] * vt[2] + eps_v * eps_v).sqrt();
    let mag = (soil.kp * p + soil.kv * vn_s) * area;
    std::array::from_fn(|k| -gate * (mag * vn / vn_s * n[k] + soil.ks * mag * vt[k] / vt_s))
}

#[test]
fn soil_wrench_matches_problem_md_and_virtual_work() {
    use planner_core::params::SoilSmoothing;
    use planner_core::soil::BucketElements;
    use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
    use planner_core::terrain::DefaultTerrain;
    let cfg = excavator_config::Config::load_default().unwrap();
    let mp = cfg.machine;
    let mdl = model();
    let mut data = Data::new(&mdl);
    let sm = SoilSmoothing::default();
    let shape = mp.bucket_shape;
    for (soil_name, terrain_pts) in [
        ("soft", vec![[0.0, 0.0], [12.0, 0.0]]),
        (
            "hard",
            vec![[0.0, 0.3], [4.0, 0.3], [9.0, -0.6], [14.0, -0.6]],
        ),
    ] {
        let soil = cfg.soils[soil_name];
        let model_soil = planner_core::soil::SoilModel::new(soil, sm, mp.gravity).unwrap();
        let el = BucketElements::<40>::new(&shape, sm.elements_per_plate).unwrap();
        let terrain = DefaultTerrain::new(&terrain_pts).unwrap();
        let ctx = SoilContext {
            soil: &model_soil,
            surface: &terrain,
            elements: &el,
        };
        let mut rng = Rng(5);
        let mut submerged_states = 0;
        for _ in 0..200 {
            let q = [
                rng.uniform(-0.5, 0.5),
                rng.uniform(-0.3, 0.4),
                rng.uniform(-1.8, -1.0),
                rng.uniform(-1.8, 0.3),
            ];
            let qd = rng.vector(0.5);
            let qdd = rng.vector(1.0);
            // Elements by hand: centres at (i + 1/2) / n along tip -> heel and
            // heel -> pin, area W len / n, normal perpendicular to the plate.
            let n_e = sm.elements_per_plate;
            let (s0, c0) = q[0].sin_cos();
            let phi3 = q[1] + q[2] + q[3];
            let mut f_sum = [0.0; 3];
            let mut m_sum = [0.0; 3];
            let mut tau_soil = [0.0; NJ];
            let mut any = false;
            for (a, b, len) in [
                (shape.tip, shape.heel, shape.bottom_length),
                (shape.heel, [0.0, 0.0], shape.back_length),
            ] {
                let d = [b[0] - a[0], b[1] - a[1]];
                let dn = (d[0] * d[0] + d[1] * d[1]).sqrt();
                let nl = [d[1] / dn, -d[0] / dn];
                // Normal in the plane, then in the world.
                let (sp, cp) = phi3.sin_cos();
                let npl = [nl[0] * cp - nl[1] * sp, nl[0] * sp + nl[1] * cp];
                let nw = [npl[0] * c0, npl[0] * s0, npl[1]];
                for i in 0..n_e {
                    let s = (i as f64 + 0.5) / n_e as f64;
                    let local = [a[0] + d[0] * s, a[1] + d[1] * s];
                    let p = arm_point(&mp, &q, 3, local);
                    let jac = arm_point_jacobian(&mp, &q, 3, local);
                    // World Jacobian columns of the element centre.
                    let mut jw = [[0.0; 3]; NJ];
                    jw[0] = [-p[0] * s0, p[0] * c0, 0.0];
                    for j in 1..NJ {
                        jw[j] = [jac[j][0] * c0, jac[j][0] * s0, jac[j][1]];
                    }
                    let v: [f64; 3] =
                        std::array::from_fn(|k| (0..NJ).map(|j| jw[j][k] * qd[j]).sum());
                    let depth = terrain.height(p[0].abs()) - p[1];
                    if depth / sm.eps_h < -40.0 {
                        continue;
                    }
                    any |= depth > 0.0;
                    let f = element_force_by_hand(
                        &soil,
                        mp.gravity,
                        sm.eps_v,
                        sm.eps_h,
                        depth,
                        v,
                        nw,
                        shape.width * len / n_e as f64,
                    );
                    let pw = [p[0] * c0, p[0] * s0, p[1]];
                    let m = [
                        pw[1] * f[2] - pw[2] * f[1],
                        pw[2] * f[0] - pw[0] * f[2],
                        pw[0] * f[1] - pw[1] * f[0],
                    ];
                    for k in 0..3 {
                        f_sum[k] += f[k];
                        m_sum[k] += m[k];
                    }
                    // Virtual work: tau = ... - J^T R.
                    for j in 0..NJ {
                        tau_soil[j] -= (0..3).map(|k| jw[j][k] * f[k]).sum::<f64>();
                    }
                }
            }
            submerged_states += usize::from(any);
            let (tau, load) = rnea_with_soil(&mdl, &mut data, &ctx, &q, &qd, &qdd).unwrap();
            let scale = f_sum.iter().map(|x| x.abs()).fold(1.0, f64::max);
            for k in 0..3 {
                assert!(
                    (load.base.f[k] - f_sum[k]).abs() < 1e-9 * scale,
                    "{soil_name} {q:?}: force {:?} vs {f_sum:?}",
                    load.base.f
                );
                assert!(
                    (load.base.m[k] - m_sum[k]).abs() < 1e-8 * scale,
                    "{soil_name} {q:?}: moment {:?} vs {m_sum:?}",
                    load.base.m
                );
            }
            // Tip frame: force in B's axes, moment about the tip.
            let rt = data.tip.rotation.transpose();
            let pt = data.tip.translation;
            let fv = nalgebra::Vector3::from(f_sum);
            let mt = nalgebra::Vector3::from(m_sum) - pt.cross(&fv);
            assert!((load.tip.f - rt * fv).norm() < 1e-9 * scale);
            assert!((load.tip.m - rt * mt).norm() < 1e-8 * scale);
            let free = rnea(&mdl, &mut data, &q, &qd, &qdd, &ExternalWrench::None).unwrap();
            for j in 0..NJ {
                let expect = free[j] + tau_soil[j];
                assert!(
                    (tau[j] - expect).abs() < 1e-8 * scale.max(expect.abs()),
                    "{soil_name} joint {j}: {} vs {expect}",
                    tau[j]
                );
            }
        }
        assert!(submerged_states > 40, "{soil_name}: {submerged_states}");
    }
}

#[test]
fn soil_torque_derivatives_match_differences_at_the_surface_and_the_stops() {
    // Bucket half in the ground on a kinked terrain (smoothed over 0.5 m),
    // any swing angle, joints within 1e-3 rad of their stops.
    use planner_core::params::SoilSmoothing;
    use planner_core::soil::{BucketElements, SoilModel};
    use planner_core::soil_dynamics::{rnea_derivatives_with_soil, rnea_with_soil, SoilContext};
    use planner_core::terrain::{DefaultTerrain, SmoothedTerrain};
    let cfg = excavator_config::Config::load_default().unwrap();
    let mdl = model();
    let mut data = Data::new(&mdl);
    let sm = SoilSmoothing {
        eps_v: 0.05,
        eps_h: 0.05,
        elements_per_plate: 10,
    };
    let soil = SoilModel::new(cfg.soils["hard"], sm, cfg.machine.gravity).unwrap();
    let el = BucketElements::<40>::new(&cfg.machine.bucket_shape, 10).unwrap();
    let mut rng = Rng(99);
    for n in 0..60 {
        let mut q = rng.position(&mdl);
        q[0] = rng.uniform(-3.0, 3.0);
        // Near a stop, with room for the difference steps inside the range.
        let j_stop = 1 + (n % 3);
        let l = mdl.limits[j_stop];
        q[j_stop] = if n % 2 == 0 {
            l.q_min + 1e-3
        } else {
            l.q_max - 1e-3
        };
        planner_core::kinematics::forward_kinematics(&mdl, &mut data, &q).unwrap();
        let tip = data.tip.translation;
        let heel = planner_core::kinematics::bucket_point(&data, cfg.machine.bucket_shape.heel);
        let r_tip = (tip.x * tip.x + tip.y * tip.y).sqrt();
        let r_heel = (heel.x * heel.x + heel.y * heel.y).sqrt();
        // A kinked profile with its kink between tip and heel, cutting the bucket.
        let rk = 0.5 * (r_tip + r_heel);
        let zk = 0.5 * (tip.z + heel.z);
        let raw =
            DefaultTerrain::new(&[[rk - 20.0, zk + 4.0], [rk, zk], [rk + 20.0, zk - 3.0]]).unwrap();
        let surf = SmoothedTerrain::new(&raw, 0.5);
        let ctx = SoilContext {
            soil: &soil,
            surface: &surf,
            elements: &el,
        };
        let qd = rng.vector(0.6);
        let qdd = rng.vector(2.0);
        let (der, load) = rnea_derivatives_with_soil(&mdl, &mut data, &ctx, &q, &qd, &qdd).unwrap();
        assert!(load.base.f.norm() > 0.0);
        let tau_at = |data: &mut Data, q: &[f64; 4], qd: &[f64; 4]| {
            rnea_with_soil(&mdl, data, &ctx, q, qd, &qdd).unwrap().0
        };
        let scale = der
            .tau
            .iter()
            .fold(1e4_f64, |a, b| a.max(b.abs()))
            .max(20.0 * load.base.m.norm());
        for c in 0..NJ {
            for which in 0..2 {
                let h = 1e-5;
                let fd = |data: &mut Data, s: f64| {
                    let (mut qp, mut qdp, mut qm, mut qdm) = (q, qd, q, qd);
                    if which == 0 {
                        qp[c] += s;
                        qm[c] -= s;
                    } else {
                        qdp[c] += s;
                        qdm[c] -= s;
                    }
                    let (a, b) = (tau_at(data, &qp, &qdp), tau_at(data, &qm, &qdm));
                    std::array::from_fn::<f64, 4, _>(|i| (a[i] - b[i]) / (2.0 * s))
                };
                let (d1, d2) = (fd(&mut data, h), fd(&mut data, 2.0 * h));
                for i in 0..NJ {
                    let rich = (4.0 * d1[i] - d2[i]) / 3.0;
                    let an = if which == 0 {
                        der.dtau_dq[(i, c)]
                    } else {
                        der.dtau_dqd[(i, c)]
                    };
                    assert!(
                        (an - rich).abs() < 1e-5 * scale,
                        "d tau_{i}/d {}_{c} at {q:?} {qd:?}: {an} vs {rich}",
                        if which == 0 { "q" } else { "qd" }
                    );
                }
            }
        }
    }
}
