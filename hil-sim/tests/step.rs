//! A position step on each axis through CAN and the ECU's loop: reaches its
//! target, no faster than the pump's flow allows, pressures within the relief.

mod common;

use can_io::Addresses;
use common::*;
use hil_sim::rig::{position_ranges, LockStep};
use hil_sim::stream::SetpointStreamer;

struct StepResult {
    reach_time: Option<f64>,
    /// True if the actuator works against gravity (or only inertia: swing).
    resistive: bool,
    /// Mean speed between 10 % and 90 % of the step.
    mean_speed: f64,
    max_speed: f64,
    pump_speed: f64,
    max_pressure: f64,
    energy_in: f64,
    energy_out: f64,
    stored: f64,
}

/// Steps axis `j` by `delta` (stroke m, swing rad) from MID, holding the others.
fn step_axis(j: usize, delta: f64) -> StepResult {
    let cfg = config();
    let plant = plant(&cfg, "soft", MID);
    let acts = *plant.actuators();
    let ranges = position_ranges(&plant);
    let stored0 = plant.stored_energy();
    let model = planner_core::model::Model::new(&cfg.machine).unwrap();
    let mut data = planner_core::model::Data::new(&model);
    let g = planner_core::dynamics::gravity_torque(&model, &mut data, &MID).unwrap();
    let dq_sign = delta.signum() * acts[j].displacement(MID[j]).ds_dq.signum();
    let resistive = j == 0 || g[j] * dq_sign > 0.0;
    let mut ls = LockStep::new(plant);
    let mut rt = SetpointStreamer::new(ls.connect("runtime"), acts, Addresses::DEFAULT);
    let s0 = acts[j].displacement(MID[j]).s;
    let target = (s0 + delta).clamp(ranges[j].0, ranges[j].1);
    let a_in = if delta > 0.0 {
        acts[j].area_a
    } else {
        acts[j].area_b
    };
    // The pump's whole flow into the inlet side: `Q / A` for a cylinder;
    // the swing motor, motoring, takes `D i w / e` (its cross-port leak), so
    // it turns at most at `e Q / (D i)`.
    let pump_speed = acts[j].volumetric_efficiency() * cfg.machine.hydraulics.pump_flow_max / a_in;
    let mut reach = None;
    let mut t10 = None;
    let mut t90 = None;
    let mut max_speed: f64 = 0.0;
    let mut max_p: f64 = 0.0;
    for k in 0..5000u64 {
        if k % 10 == 0 {
            let mut sps = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4]);
            sps[j].position = target as f32;
            for sp in sps {
                rt.send_message(&can_io::Message::Setpoint(sp)).unwrap();
            }
        }
        ls.step().unwrap();
        let p = &ls.rig.plant;
        let st = p.state();
        let d = acts[j].displacement(st.q[j]);
        max_speed = max_speed.max((d.ds_dq * st.qd[j]).abs());
        for a in &st.axes {
            max_p = max_p.max(a.p_a).max(a.p_b);
        }
        let frac = (d.s - s0) / (target - s0);
        if t10.is_none() && frac >= 0.1 {
            t10 = Some(st.time);
        }
        if t90.is_none() && frac >= 0.9 {
            t90 = Some(st.time);
        }
        if reach.is_none() && (d.s - target).abs() < 5e-3 {
            reach = Some(st.time);
        }
    }
    let p = &ls.rig.plant;
    let mean_speed = match (t10, t90) {
        (Some(a), Some(b)) if b > a => 0.8 * (target - s0).abs() / (b - a),
        _ => 0.0,
    };
    StepResult {
        reach_time: reach,
        resistive,
        mean_speed,
        max_speed,
        pump_speed,
        max_pressure: max_p,
        energy_in: p.stats().hydraulic_energy,
        energy_out: p.stats().mechanical_energy,
        stored: p.stored_energy() - stored0,
    }
}

#[test]
fn step_on_each_axis_is_pump_limited_and_reaches_its_target() {
    let cfg = config();
    let relief = cfg.machine.hydraulics.supply_pressure;
    for (j, delta) in [
        (0, 0.3),
        (1, 0.25),
        (2, 0.25),
        (3, 0.25),
        (1, -0.2),
        (3, -0.2),
    ] {
        let r = step_axis(j, delta);
        // Pump-limited minimum time to come within the 5 mm tolerance.
        let t_min = (delta.abs() - 5e-3) / r.pump_speed;
        println!(
            "axis {j} step {delta:+} ({}): reached in {:?} s (pump-limited minimum {t_min:.2} s), \
             mean speed 10-90 % {:.3}, peak {:.3} (pump allows {:.3}), max pressure {:.1} bar, \
             E_in {:.0} J, E_mech {:.0} J, dE_stored {:.0} J",
            if r.resistive {
                "against gravity"
            } else {
                "gravity helps"
            },
            r.reach_time,
            r.mean_speed,
            r.max_speed,
            r.pump_speed,
            r.max_pressure / 1e5,
            r.energy_in,
            r.energy_out,
            r.stored
        );
        let t = r.reach_time.expect("reaches its target");
        assert!(t <= t_min * 2.0 + 1.0, "too slow: {t} s");
        assert!(r.max_pressure <= relief, "pressure above relief");
        assert!(
            r.energy_in >= r.energy_out + r.stored,
            "hydraulic energy in < mechanical out"
        );
        // Against gravity (or the swing's inertia alone) the pump's flow bounds
        // the speed. With gravity helping (an overrunning load) the meter-out
        // edge sets the speed and the make-up valve feeds the inlet chamber
        // from the tank, so the pump's flow is no bound there.
        if !r.resistive {
            continue;
        }
        assert!(t >= t_min * 0.98, "faster than the pump allows");
        // The peak may overshoot it: the lightly damped hydraulic spring
        // swings the arm past the flow-limited speed and the anti-cavitation
        // make-up refills the expanding chamber. The mean cannot.
        assert!(
            r.mean_speed <= r.pump_speed * 1.02,
            "mean speed above the pump's flow limit"
        );
        assert!(
            r.mean_speed >= r.pump_speed * 0.3,
            "far slower than the pump allows"
        );
    }
}
