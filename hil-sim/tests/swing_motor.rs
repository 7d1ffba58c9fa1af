//! The swing motor's efficiency (`machine.toml`: `e` applied to torque and
//! flow) applied with the direction of the power flow: the motor takes
//! `D i w / e` while it drives the swing, and a swing that drives the motor
//! against its closed ports puts at most `e^2` of the energy it loses into
//! the oil, never more than it loses.

mod common;

use common::*;
use hil_sim::{Plant, PlantSettings, PlantState};
use planner_core::model::{Data, Model};

/// Oil compression energy in the swing motor's two ports, J.
fn swing_oil(p: &Plant) -> f64 {
    let v = p.actuators()[0].dead_volume;
    let a = p.state().axes[0];
    v * (a.p_a * a.p_a + a.p_b * a.p_b) / (2.0 * p.bulk_modulus())
}

/// The swing coasts at `w0` into its closed valve (spools centred, no swing
/// friction): its inertia drives the motor as a pump against the trapped
/// oil until it stops, then the oil drives it back. Up to the stop the
/// oil gains `e^2` of what the arm loses (torque `dp D i / e` taken,
/// `e D i w` delivered); at no instant more than the arm lost. The old
/// plant, with `T = e dp D i` whichever way the power flowed and no flow
/// loss, put `1/e` of it into the oil.
#[test]
fn a_coasting_swing_puts_no_more_energy_into_the_oil_than_it_loses() {
    let cfg = config();
    let e = cfg.machine.hydraulics.swing.efficiency;
    let settings = PlantSettings {
        swing_friction_viscous: 0.0,
        swing_friction_coulomb: 0.0,
        ..PlantSettings::default()
    };
    let mut p = plant_with(&cfg, "soft", MID, settings);
    let model = Model::new(&cfg.machine).unwrap();
    let mut data = Data::new(&model);
    let m00 = p.mass_matrix()[(0, 0)];
    // 600 J of swing kinetic energy into ports at 150 bar: about 120 bar
    // either way, below the relief and above the cavitation floor.
    let w0 = (2.0 * 600.0 / m00).sqrt();
    let mut s: PlantState = *p.state();
    s.qd[0] = w0;
    s.axes[0].p_a = 1.5e7;
    s.axes[0].p_b = 1.5e7;
    p.set_state(s).unwrap();
    p.set_spool_commands([0.0; 4]);
    let (arm0, oil0, all_oil0) = (
        arm_energy(&model, &mut data, &s.q, &s.qd),
        swing_oil(&p),
        p.stored_energy(),
    );
    let mut worst_excess = f64::NEG_INFINITY;
    let mut at_stop = None;
    for _ in 0..8000 {
        p.step().unwrap();
        let st = *p.state();
        let arm_loss = arm0 - arm_energy(&model, &mut data, &st.q, &st.qd);
        // Every chamber's oil: the cylinders' take a little of the arm's
        // energy too (the swing's centrifugal load on the boom).
        let oil_gain = p.stored_energy() - all_oil0;
        worst_excess = worst_excess.max(oil_gain - arm_loss);
        if at_stop.is_none() && st.qd[0] <= 0.0 {
            at_stop = Some((arm_loss, swing_oil(&p) - oil0, st.axes[0]));
        }
    }
    let (arm_loss, oil_gain, ports) = at_stop.expect("the trapped oil stops the swing");
    println!(
        "swing coasting at {w0:.3} rad/s (M00 {m00:.0} kg m^2) into its closed ports: at the stop \
         the arm lost {arm_loss:.1} J, the swing's oil gained {oil_gain:.1} J (ratio {:.4}, e^2 = {:.4}), \
         ports {:.1} / {:.1} bar; largest (oil gain - arm loss) over 2 s {worst_excess:.2} J; \
         motor losses over 2 s: torque {:.1} J, leakage {:.1} J; relief steps {}, cavitation steps {}",
        oil_gain / arm_loss,
        e * e,
        ports.p_a / 1e5,
        ports.p_b / 1e5,
        p.stats().motor_torque_loss_energy,
        p.stats().motor_leakage_energy,
        p.stats().relief_steps,
        p.stats().cavitation_steps,
    );
    assert_eq!(p.stats().relief_steps, 0, "the case keeps off the relief");
    assert_eq!(p.stats().cavitation_steps, 0, "and off the floor");
    assert!(
        arm_loss > 500.0,
        "the swing gave up its energy: {arm_loss} J"
    );
    assert!(
        worst_excess <= 1e-3 * arm_loss,
        "the oil gained {worst_excess} J more than the arm lost"
    );
    assert!(
        (oil_gain / arm_loss - e * e).abs() < 0.01,
        "pumping: the oil gets e^2 = {} of the arm's energy, not {}",
        e * e,
        oil_gain / arm_loss
    );
}

/// Driven by the oil (spool partly open, the swing's inertia and friction
/// the load), the motor takes `D i w / e` from the pump, the flow
/// `machine.toml` states and the planner's pump-flow constraint uses. Over
/// a window the oil into port A is the motor's flow plus what compresses in
/// the port: `∫ Q_P dt = (D i / e) d(theta) + (V / beta) d(p_A)`.
#[test]
fn a_motoring_swing_takes_its_displacement_flow_over_the_efficiency() {
    let cfg = config();
    let h = &cfg.machine.hydraulics.swing;
    let di = h.displacement * h.gear_ratio;
    let mut p = plant(&cfg, "soft", MID);
    let v = p.actuators()[0].dead_volume;
    let beta = p.bulk_modulus();
    let w_s = p.settings().motor_power_scale;
    p.set_spool_commands([0.2, 0.0, 0.0, 0.0]);
    p.advance(0.3).unwrap();
    let s0 = *p.state();
    let mut oil_in = 0.0;
    let mut least_power = f64::INFINITY;
    for _ in 0..4000 {
        p.step().unwrap();
        let o = p.outputs();
        oil_in += o.pump_flow * p.settings().dt;
        least_power = least_power.min(o.piston_force[0] * o.piston_speed[0]);
    }
    let s1 = *p.state();
    let swept = di * (s1.q[0] - s0.q[0]);
    let compressed = v / beta * (s1.axes[0].p_a - s0.axes[0].p_a);
    let ratio = (oil_in - compressed) / swept;
    println!(
        "motoring 1 s from {:.3} to {:.3} rad/s: oil into port A {:.3} l, compressed {:.4} l, \
         D i dtheta {:.3} l: ratio {ratio:.5} (1/e = {:.5}); least motor power {:.0} W",
        s0.qd[0],
        s1.qd[0],
        oil_in * 1e3,
        compressed * 1e3,
        swept * 1e3,
        1.0 / h.efficiency,
        least_power
    );
    assert!(swept > 0.0 && s1.qd[0] > 0.2, "the swing runs");
    assert!(least_power > 20.0 * w_s, "motoring all the way");
    assert!(
        (ratio * h.efficiency - 1.0).abs() < 1e-3,
        "the motor takes {ratio} D i w, machine.toml says 1/e = {}",
        1.0 / h.efficiency
    );
}
