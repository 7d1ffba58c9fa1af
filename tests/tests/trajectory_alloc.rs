//! `planner_core::trajectory` allocates nothing: update, state,
//! state_derivatives and sample run under a counting global allocator.
use excavator_tests::alloc::{allocations_in, Counting};
use planner_core::params::NJ;
use planner_core::trajectory::{InterpolationMode, StateDerivatives, Trajectory};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_counter_sees_allocations() {
    let n = allocations_in(|| {
        let v: Vec<f64> = std::hint::black_box(vec![1.0; 100]);
        std::hint::black_box(&v);
    });
    assert!(n >= 1, "counting allocator saw {n} allocations of a Vec");
}

#[test]
fn update_state_derivatives_and_sample_allocate_nothing() {
    let sc = excavator_config::Config::load_default()
        .unwrap()
        .scenario("exp1_constraint_satisfaction")
        .unwrap();
    let k: [[f64; NJ]; 7] = core::array::from_fn(|i| sc.params.initial_keypoints[i]);
    let t = [1.0; 6];
    let mut k2 = k;
    k2[3][2] += 0.05;
    let t2 = [0.9, 1.1, 1.0, 1.3, 0.8, 1.2];
    for mode in [InterpolationMode::Paper, InterpolationMode::Smooth] {
        let mut tr = Trajectory::new(mode, 50, &k, &t).unwrap();
        let mut d = StateDerivatives::new();
        let mut checksum = 0.0;
        let n = allocations_in(|| {
            for (kk, tt) in [(&k2[..], &t2[..]), (&k[..4], &t[..3]), (&k[..], &t[..])] {
                tr.update(kk, tt).unwrap();
                for i in 0..tr.n_states() {
                    let s = tr.state(i).unwrap();
                    let s2 = tr.state_derivatives(i, &mut d).unwrap();
                    checksum += s.q[1] + s2.qdd[2] + d.dqd_dk[0] + d.dq_dt[0][1];
                }
                let steps = (tr.total_time() * 1000.0) as usize;
                for step in 0..=steps {
                    let (q, qd, qdd) = tr.sample(step as f64 / 1000.0).unwrap();
                    checksum += q[1] + qd[2] + qdd[3];
                }
            }
            // Error paths allocate nothing either.
            assert!(tr.update(&k[..1], &[]).is_err());
            assert!(tr.state(usize::MAX).is_err());
            assert!(tr.sample(f64::NAN).is_err());
        });
        assert_eq!(n, 0, "{mode:?}: {n} allocations");
        assert!(std::hint::black_box(checksum).is_finite());
    }
}
