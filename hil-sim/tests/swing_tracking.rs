//! The swing axis under closed-loop tracking: smooth trapezoidal swing
//! moves (0 -> 0.5 rad at 0.2 rad/s and 0 -> 1.2 rad at 0.6 rad/s, inside
//! the pump's ~1.47 rad/s),
//! streamed at 100 Hz through CAN and the swing ECU, the other axes held at
//! MID. Every other experiment holds the swing at 0, so without this test an
//! oscillating swing loop went unnoticed.

mod common;

use can_io::Addresses;
use common::*;
use hil_sim::ecu::{Axis, EcuConfig, ValveEcu, DBC_SETPOINT_PERIOD_US};
use hil_sim::rig::{position_ranges, LockStep};
use hil_sim::stream::SetpointStreamer;

/// A trapezoidal swing move from 0.
#[derive(Debug, Clone, Copy)]
struct Move {
    /// Distance, rad.
    dist: f64,
    /// Cruise speed, rad/s.
    v_max: f64,
    /// Acceleration and deceleration, rad/s^2.
    accel: f64,
}

/// The gentle move the test bounds tightly: 0 -> 0.5 rad at 0.2 rad/s.
const GENTLE: Move = Move {
    dist: 0.5,
    v_max: 0.2,
    accel: 0.4,
};

/// A brisk one: 0 -> 1.2 rad at 0.6 rad/s (of the swing's 0.785 rad/s
/// `velocity_max`), 0.6 rad/s^2 (half the ~1.2 rad/s^2 its 343 bar gives).
const FAST: Move = Move {
    dist: 1.2,
    v_max: 0.6,
    accel: 0.6,
};

/// Hold after the move, s.
const HOLD: f64 = 2.0;

impl Move {
    /// Duration of the move, s.
    fn duration(&self) -> f64 {
        self.dist / self.v_max + self.v_max / self.accel
    }

    /// Angle (rad), rate (rad/s) and acceleration (rad/s^2) at `t` (s).
    fn profile(&self, t: f64) -> (f64, f64, f64) {
        let (d, v, a) = (self.dist, self.v_max, self.accel);
        let ta = v / a;
        let tc = d / v; // cruise ends (accel + decel cover one ta at v)
        let tf = tc + ta;
        if t <= 0.0 {
            (0.0, 0.0, 0.0)
        } else if t < ta {
            (0.5 * a * t * t, a * t, a)
        } else if t < tc {
            (0.5 * a * ta * ta + v * (t - ta), v, 0.0)
        } else if t < tf {
            let r = tf - t;
            (d - 0.5 * a * r * r, a * r, -a)
        } else {
            (d, 0.0, 0.0)
        }
    }
}

/// What one run measured.
#[derive(Debug)]
struct SwingRun {
    /// RMS of the swing angle error over the whole run, rad.
    rms: f64,
    /// Largest |error|, rad.
    max: f64,
    /// Largest |error| over the last second (the hold), rad.
    last_second: f64,
    /// Other axes' largest drift from MID, rad.
    others_drift: f64,
    /// Control ticks each ECU spent in its safe state (joint order).
    safe_ticks: [u64; 4],
    /// The swing ECU's [`ValveEcu::setpoint_acceleration`] halfway up the
    /// move's acceleration ramp, rad/s^2.
    accel_read: f64,
}

/// How the streamed setpoints carry the swing's torque.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Torque {
    /// No torque (0 N m in every setpoint).
    None,
    /// The inertial torque `J qdd` of the profile (`J` at the pose; the
    /// other axes are held, so no coupling term).
    Inertial,
}

/// Streams the profile (angle + rate, and the torque `torque` says) at
/// 100 Hz; `swing_ecu` replaces the swing ECU's configuration (default:
/// the rig's).
fn run(
    mv: &Move,
    swing_ecu: Option<EcuConfig>,
    torque: Torque,
    trace: bool,
    pose: [f64; 4],
) -> SwingRun {
    let dbc = Stream {
        period_ms: 10,
        ecu_period_us: DBC_SETPOINT_PERIOD_US,
    };
    run_streamed(mv, swing_ecu, torque, trace, pose, dbc)
}

/// The setpoint stream's period and the one the ECUs are commissioned for.
#[derive(Debug, Clone, Copy)]
struct Stream {
    /// Setpoint period, ms.
    period_ms: u64,
    /// [`EcuConfig::setpoint_period_us`] of every ECU, µs.
    ecu_period_us: u64,
}

/// [`run`] with the setpoints every `stream.period_ms`.
fn run_streamed(
    mv: &Move,
    swing_ecu: Option<EcuConfig>,
    torque: Torque,
    trace: bool,
    pose: [f64; 4],
    stream: Stream,
) -> SwingRun {
    let cfg = config();
    let plant = plant(&cfg, "soft", pose);
    let acts = *plant.actuators();
    let ranges = position_ranges(&plant);
    let mut plant = plant;
    let wn = plant.natural_frequencies()[0];
    let j_swing = plant.mass_matrix()[(0, 0)];
    if trace {
        println!("swing hydraulic natural frequency {wn:.2} rad/s, inertia {j_swing:.0} kg m^2 (all axes: {:.1?} rad/s)", plant.natural_frequencies());
    }
    let mut ls = LockStep::with_setpoint_period(plant, stream.ecu_period_us);
    if let Some(c) = swing_ecu {
        ls.rig.ecus[0] = ValveEcu::new(c, acts[0], ranges[0], ls.connect("ecu-swing-alt"));
    }
    let mut rt = SetpointStreamer::new(ls.connect("runtime"), acts, Addresses::DEFAULT);
    let duration = mv.duration() + HOLD;
    let n = (duration * 1000.0).round() as u64;
    let (mut sum2, mut count, mut max, mut last, mut drift) = (0.0, 0u64, 0.0f64, 0.0f64, 0.0f64);
    let mid_ramp = (0.5 * mv.v_max / mv.accel * 1000.0).round() as u64;
    let mut accel_read = 0.0;
    for k in 0..n {
        let t = k as f64 * 1e-3;
        let (q0, qd0, qdd0) = mv.profile(t);
        if k % stream.period_ms == 0 {
            let mut q = pose;
            q[0] = q0;
            let mut qd = [0.0; 4];
            qd[0] = qd0;
            let mut tau = [0.0; 4];
            if torque == Torque::Inertial {
                tau[0] = j_swing * qdd0;
            }
            rt.send(&q, &qd, &tau).expect("setpoints sent");
        }
        ls.step().expect("plant steps");
        if k == mid_ramp {
            accel_read = ls.rig.ecus[0].setpoint_acceleration();
        }
        let st = ls.rig.plant.state();
        let (r, _, _) = mv.profile(st.time);
        let e = r - st.q[0];
        sum2 += e * e;
        count += 1;
        max = max.max(e.abs());
        if st.time >= duration - 1.0 {
            last = last.max(e.abs());
        }
        if trace && k % 50 == 0 {
            let a = &st.axes[0];
            println!(
                "t {:.2} ref {:.4} q {:.4} qd {:.3} pa {:.1} pb {:.1} spool {:.3}",
                st.time,
                r,
                st.q[0],
                st.qd[0],
                a.p_a / 1e5,
                a.p_b / 1e5,
                a.spool
            );
        }
        for j in 1..4 {
            drift = drift.max((st.q[j] - pose[j]).abs());
        }
    }
    SwingRun {
        rms: (sum2 / count.max(1) as f64).sqrt(),
        max,
        last_second: last,
        others_drift: drift,
        safe_ticks: ls.rig.ecus.each_ref().map(|e| e.stats().safe_ticks),
        accel_read,
    }
}

fn report(mv: &Move, r: &SwingRun) {
    println!(
        "swing 0 -> {} rad at {} rad/s, {} rad/s^2: RMS {:.1} mrad, max {:.1} mrad, \
         last second max {:.1} mrad, other axes' drift {:.1} mrad",
        mv.dist,
        mv.v_max,
        mv.accel,
        r.rms * 1e3,
        r.max * 1e3,
        r.last_second * 1e3,
        r.others_drift * 1e3
    );
}

/// Runs `mv` from MID with the default swing ECU, reports it, and checks
/// the RMS error `< rms`, the last second's error `< last_second` (rad) and
/// the held axes' drift `< 0.01` rad.
fn assert_tracks(mv: &Move, rms: f64, last_second: f64) {
    let r = run(mv, None, Torque::None, false, MID);
    report(mv, &r);
    assert!(r.rms < rms, "swing RMS error {} rad", r.rms);
    assert!(
        r.last_second < last_second,
        "swing still moving at the end: {} rad",
        r.last_second
    );
    assert!(
        r.others_drift < 0.01,
        "held axes drift {} rad",
        r.others_drift
    );
}

/// A real swing controller tracks a gentle 0.2 rad/s move to within a
/// centiradian RMS and is still at the end: RMS < 15 mrad (0.2 rad/s x 75 ms
/// of lag), last second within 5 mrad (the ECU's `InPosition` tolerance).
#[test]
fn swing_tracks_a_smooth_move_without_oscillating() {
    assert_tracks(&GENTLE, 0.015, 0.005);
}

/// The brisk move is tracked more loosely (the acceleration's lag: the
/// pressure feedback lowers the speed command by `k_pf p` while the
/// acceleration pressure builds, and the overshoot meets the relief) but
/// must settle: RMS < 50 mrad, last second within 10 mrad.
#[test]
fn swing_settles_after_a_brisk_move() {
    assert_tracks(&FAST, 0.05, 0.01);
}

/// With the profile's inertial torque in the setpoints, the ECU takes the
/// acceleration pressure it predicts off the pressure feedback, which then
/// no longer brakes the planned acceleration: both moves track at least
/// 1.5 x tighter than without the torque (RMS and max), the gentle one
/// within 10 mrad RMS, the brisk one within 25 mrad RMS and 60 mrad max.
#[test]
fn the_torque_fed_forward_removes_most_of_the_acceleration_lag() {
    for (mv, rms, max) in [(GENTLE, 0.010, 0.025), (FAST, 0.025, 0.060)] {
        let none = run(&mv, None, Torque::None, false, MID);
        let fed = run(&mv, None, Torque::Inertial, false, MID);
        report(&mv, &fed);
        assert!(
            fed.rms * 1.5 < none.rms && fed.max * 1.5 < none.max,
            "feed-forward {fed:?} against none {none:?}"
        );
        assert!(fed.rms < rms && fed.max < max, "{fed:?}");
        assert!(fed.last_second < 0.005, "{fed:?}");
        assert!(fed.others_drift < 0.01, "{fed:?}");
    }
}

/// The velocity feed-forward's lead (`EcuConfig::spool_lead`, half the
/// spool's time constant) makes up part of the spool's lag: with the
/// torque fed forward, both moves track at least 10 % tighter (RMS) than
/// with the lead off.
#[test]
fn the_velocity_lead_makes_up_part_of_the_spool_lag() {
    let mut no_lead = EcuConfig::new(Axis::Swing);
    no_lead.spool_lead = 0.0;
    for mv in [GENTLE, FAST] {
        let lead = run(&mv, None, Torque::Inertial, false, MID);
        let lag = run(&mv, Some(no_lead), Torque::Inertial, false, MID);
        report(&mv, &lag);
        assert!(
            lead.rms < 0.9 * lag.rms,
            "with the lead {lead:?}, without {lag:?}"
        );
        assert!(lead.last_second < 0.005, "{lead:?}");
    }
}

/// Exploration hook: `SWING_KP`, `SWING_KI`, `SWING_KPF`, `SWING_TAU` override
/// the swing ECU's gains, `SWING_LEAD` its velocity lead (spool time
/// constants), `SWING_FF=off` turns its load feed-forward off,
/// `SWING_TORQUE=inertial` streams the profile's torque, `SWING_POSE=carry` tucks the arm, `SWING_MOVE=fast` runs
/// the brisk move, `SWING_TRACE`
/// prints the run every 50 ms (run with `--ignored --nocapture`).
#[test]
#[ignore]
fn swing_gain_sweep() {
    let mut c = EcuConfig::new(Axis::Swing);
    let get = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    if let Some(kp) = get("SWING_KP") {
        c.kp = kp;
    }
    if let Some(ki) = get("SWING_KI") {
        c.ki = ki;
    }
    if let Some(kpf) = get("SWING_KPF") {
        c.pressure_feedback = kpf;
    }
    if let Some(tau) = get("SWING_TAU") {
        c.pressure_feedback_tau = tau;
    }
    // SWING_POSE=carry: arm tucked in (the smallest swing inertia).
    let pose = if std::env::var("SWING_POSE").is_ok_and(|p| p == "carry") {
        CARRY
    } else {
        MID
    };
    let mv = if std::env::var("SWING_MOVE").is_ok_and(|m| m == "fast") {
        FAST
    } else {
        GENTLE
    };
    if let Some(lead) = get("SWING_LEAD") {
        c.spool_lead = lead;
    }
    if std::env::var("SWING_FF").is_ok_and(|f| f == "off") {
        c.load_feed_forward = false;
    }
    let torque = if std::env::var("SWING_TORQUE").is_ok_and(|t| t == "inertial") {
        Torque::Inertial
    } else {
        Torque::None
    };
    let r = run(
        &mv,
        Some(c),
        torque,
        std::env::var("SWING_TRACE").is_ok(),
        pose,
    );
    println!("{c:?}\n{r:?}");
}

/// A setpoint stream slower than the DBC's 100 Hz (`stream.rate_hz` is
/// 10-1000 Hz) needs ECUs commissioned for its period: at one setpoint
/// every 60 ms, ECUs left at the DBC's 10 ms time out (50 ms) before every
/// frame and drop into their safe state, and take no acceleration from
/// the setpoints (the previous one is older than their timeout); ECUs
/// set to 60 ms never time out once tracking started and follow the move
/// about as well as at 100 Hz.
#[test]
fn a_slower_setpoint_stream_needs_ecus_commissioned_for_its_period() {
    let at = |period_ms, ecu_period_us| Stream {
        period_ms,
        ecu_period_us,
    };
    let fast = run(&GENTLE, None, Torque::Inertial, false, MID);
    let set = run_streamed(&GENTLE, None, Torque::Inertial, false, MID, at(60, 60_000));
    let unset = run_streamed(
        &GENTLE,
        None,
        Torque::Inertial,
        false,
        MID,
        at(60, DBC_SETPOINT_PERIOD_US),
    );
    println!("100 Hz: {fast:?}\n60 ms, commissioned: {set:?}\n60 ms, DBC's period: {unset:?}");
    // Safe only for the tick or two before the first setpoints reach them.
    assert!(set.safe_ticks.iter().all(|&t| t <= 2), "{set:?}");
    assert!(unset.safe_ticks.iter().all(|&t| t > 500), "{unset:?}");
    assert!(
        set.rms < 1.5 * fast.rms + 1e-3,
        "{set:?} vs 100 Hz {fast:?}"
    );
    assert!(set.last_second < 0.005, "{set:?}");
    assert!(set.others_drift < 0.01, "{set:?}");
}

/// The acceleration lead differentiates the setpoints' velocities over the
/// period the ECU is commissioned for: halfway up the brisk move's ramp
/// (0.6 rad/s^2) an ECU set to the 50 Hz stream's 20 ms reads the ramp's
/// acceleration, one left at the DBC's 10 ms twice it, as at 100 Hz
/// the DBC's ECU reads it right.
#[test]
fn the_acceleration_lead_uses_the_commissioned_period() {
    let stream = |ecu_period_us| Stream {
        period_ms: 20,
        ecu_period_us,
    };
    let at_100_hz = run(&FAST, None, Torque::Inertial, false, MID);
    let set = run_streamed(&FAST, None, Torque::Inertial, false, MID, stream(20_000));
    let unset = run_streamed(
        &FAST,
        None,
        Torque::Inertial,
        false,
        MID,
        stream(DBC_SETPOINT_PERIOD_US),
    );
    println!("100 Hz: {at_100_hz:?}\n50 Hz, commissioned: {set:?}\n50 Hz, DBC's period: {unset:?}");
    let a = FAST.accel;
    assert!((at_100_hz.accel_read - a).abs() < 0.02 * a, "{at_100_hz:?}");
    assert!((set.accel_read - a).abs() < 0.02 * a, "{set:?}");
    assert!((unset.accel_read - 2.0 * a).abs() < 0.04 * a, "{unset:?}");
    for r in [&set, &unset] {
        assert!(r.safe_ticks.iter().all(|&t| t <= 2), "{r:?}");
        assert!(r.last_second < 0.005, "{r:?}");
    }
}
