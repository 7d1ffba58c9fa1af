//! The triangle linkage: moment arm = sign dl/dq, lengths inside the strokes,
//! and the pump flow of the reference initial trajectories (check_machine.py).
mod common;

use planner_core::linkage::Linkage;

#[test]
fn moment_arm_is_sign_dl_dq_and_lengths_fit_the_strokes() {
    let p = common::machine();
    let lk = Linkage::new(&p.hydraulics);
    let lims = p.limits();
    for (i, c) in lk.cylinders.iter().enumerate() {
        let l = lims[i + 1];
        for k in 0..=400 {
            let q = l.q_min + (l.q_max - l.q_min) * k as f64 / 400.0;
            let st = c.at(q);
            let h = 1e-6;
            let dl = (c.at(q + h).length - c.at(q - h).length) / (2.0 * h);
            assert!(
                (c.params.sign * dl - st.moment_arm).abs() < 1e-8,
                "axis {i} q {q}"
            );
            let dm = (c.at(q + h).moment_arm - c.at(q - h).moment_arm) / (2.0 * h);
            assert!((dm - st.dmoment_arm_dq).abs() < 1e-6, "axis {i} dm/dq");
            assert!(st.moment_arm > 0.0);
            assert!(
                st.length >= c.params.length_min && st.length <= c.params.length_max,
                "axis {i}: l({q}) = {} outside [{}, {}]",
                st.length,
                c.params.length_min,
                c.params.length_max
            );
        }
    }
}

#[test]
fn initial_trajectories_fit_the_pump_as_check_machine_reports() {
    // check_machine.py --scenarios: peaks 5.86 (exp3), 6.78 (slope), 6.72 (trench) l/s.
    let cfg = excavator_config::Config::load_default().unwrap();
    let lk = Linkage::new(&cfg.machine.hydraulics);
    for (name, expect) in [
        ("exp3_soft_soil", 5.86e-3),
        ("slope_bank_15deg", 6.78e-3),
        ("trench_near_edge", 6.72e-3),
    ] {
        let s = cfg.scenario(name).unwrap();
        let k = &s.params.initial_keypoints;
        let t = s.params.timing.initial_interval;
        let mut peak: f64 = 0.0;
        for seg in 0..k.len() - 1 {
            let mut qd = [0.0; 4];
            for j in 0..4 {
                qd[j] = (k[seg + 1][j] - k[seg][j]) / t;
            }
            for n in 0..=20 {
                let s = n as f64 / 20.0;
                let mut q = [0.0; 4];
                for j in 0..4 {
                    q[j] = k[seg][j] + s * (k[seg + 1][j] - k[seg][j]);
                }
                let f = lk.pump_flow(&q, &qd);
                // Gradient against central differences.
                let h = 1e-6;
                for j in 1..4 {
                    let (mut qp, mut qm) = (q, q);
                    qp[j] += h;
                    qm[j] -= h;
                    let fd =
                        (lk.pump_flow(&qp, &qd).total - lk.pump_flow(&qm, &qd).total) / (2.0 * h);
                    assert!((fd - f.dq[j]).abs() < 1e-9);
                }
                peak = peak.max(f.total);
            }
        }
        assert!(
            (peak - expect).abs() < 0.01e-3,
            "{name}: peak {peak} vs {expect}"
        );
        assert!(peak <= lk.pump_flow_max);
    }
}
