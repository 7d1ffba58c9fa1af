//! One valve-controller ECU: receives its setpoints over CAN, closes a local
//! position loop on the spool, reports feedback and heartbeats.
//!
//! Behaviour per control tick ([`ValveEcu::tick`], 1 kHz in [`crate::rig`]):
//!
//! 1. **Receive**: every pending frame goes through `can_io::Inbox` (classify,
//!    E2E check of this axis' setpoint stream, decode). A usable setpoint for
//!    this axis becomes the target; its position is **clamped** to the axis
//!    range (the stroke, or swing angle, over the joint range) and the clamp
//!    is counted and flagged (`Saturated`, the protocol has no flag of its
//!    own for it). An `EmergencyStop` with `active` from any node latches
//!    the e-stop until [`ValveEcu::reset`]. Malformed frames are counted by
//!    the inbox (`RejectedFrames` in the heartbeat), never a panic; that
//!    includes a setpoint whose CRC is intact but whose values do not decode
//!    (e.g. an undefined `Mode`): it is not a usable setpoint and does not
//!    refresh the setpoint timeout.
//! 2. **Safe state**: spool centred, integrator cleared, when the e-stop is
//!    latched, the setpoint stream timed out (no usable setpoint for
//!    `setpoint_timeout_us`), the last setpoint frame failed E2E (CRC,
//!    repeated or out-of-order counter) until the next good one, the setpoint says `Hold`,
//!    or no setpoint came yet. The closed-centre spool traps the oil: the
//!    load is held.
//! 3. **Position loop** otherwise: the target is extrapolated from the last
//!    setpoint with its velocity, `v = v_ff + a t_lead + kp e + ki ∫e`
//!    (stroke m/s or swing rad/s; `a` from the last two setpoints'
//!    velocities over the stream's nominal period, the DBC's 10 ms unless
//!    [`EcuConfig::with_setpoint_period`] says otherwise, `t_lead` half the spool's
//!    time constant, which the flow lags the spool command by), and turned
//!    into a spool position by the valve's inverse flow characteristic at
//!    the measured pressures (pressure-compensated
//!    feed-forward: `x = A v / (Cd A_max sqrt(2 dp / rho))`, with `dp` of the
//!    meter-in edge for a resistive load and of the meter-out edge for an
//!    overrunning one; for the swing motor the flow includes its volumetric
//!    efficiency `e`, `A v / e` metered in, `e A v` metered out); saturated
//!    at |x| = 1 with anti-windup. Dynamic
//!    pressure feedback (`- k_pf HP(p_load - p_ff)`, high-passed so it
//!    leaves no static droop) damps the hydraulic resonance, which the
//!    pump-fed, closed-centre circuit hardly damps by itself.
//! 4. **Transmit**: `AxisFeedback` every 10 ms, `ValveFeedback` every 20 ms,
//!    `Heartbeat` every 100 ms (periods of the DBC).
//!
//! The setpoint's force (torque) feed-forward does not set the spool: a
//! flow-controlled valve sets speed and the force follows from the load.
//! It goes into the pressure feedback instead
//! ([`EcuConfig::load_feed_forward`]): `p_ff = F_ff / A_A` is the load
//! pressure the planned motion needs (the runtime sends `F_p`, the
//! generalised piston force, so `p_ff` and `p_load = F_p / A_A` compare
//! directly). Without it the feedback cannot tell the planned
//! acceleration's pressure from the resonance's and brakes every
//! acceleration by `k_pf p`: the swing, whose high-pass is 5 s, lagged its
//! setpoint by 30-90 mrad while accelerating. The filter is re-seeded when
//! the feed-forward comes or goes (tracking starts or stops), so the
//! predicted gravity load does not step through the high-pass.

use can_io::{
    encode, Addresses, AxisFeedback, AxisStatus, CanTransport, E2eSender, E2eStatus, Heartbeat,
    Inbound, Inbox, Message, MessageKind, Node, NodeState, Received, Rx, SetpointMode, Timestamp,
    ValveFaults, ValveFeedback,
};

pub use can_io::Axis;

use crate::actuator::Actuator;
use crate::valve::ssqrt;

/// Tunables of one ECU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EcuConfig {
    /// Axis the ECU drives.
    pub axis: Axis,
    /// Bus addresses.
    pub addrs: Addresses,
    /// Nominal period of the setpoint stream, µs: the DBC's 10 ms unless
    /// the runtime streams at another `stream.rate_hz` (set both with
    /// [`EcuConfig::with_setpoint_period`]). The acceleration lead
    /// differentiates the setpoints' velocities over it.
    pub setpoint_period_us: u64,
    /// Setpoint stream timeout, µs ([`setpoint_timeout_us`] of the period).
    pub setpoint_timeout_us: u64,
    /// AxisFeedback period, µs.
    pub feedback_period_us: u64,
    /// ValveFeedback period, µs.
    pub valve_period_us: u64,
    /// Heartbeat period, µs.
    pub heartbeat_period_us: u64,
    /// Proportional gain, 1/s (velocity per position error).
    pub kp: f64,
    /// Integral gain, 1/s^2.
    pub ki: f64,
    /// `InPosition` tolerance, m (rad for the swing).
    pub in_position: f64,
    /// Smallest pressure drop the feed-forward divides by, Pa.
    pub min_dp: f64,
    /// Dynamic pressure feedback gain, (m/s)/Pa ((rad/s)/Pa for the swing):
    /// the speed command is lowered by `k_pf HP(p_load)`, `p_load = F_p / A_A`.
    pub pressure_feedback: f64,
    /// Time constant of the pressure feedback's high-pass filter, s.
    pub pressure_feedback_tau: f64,
    /// Feed the setpoint's force (torque) forward into the pressure
    /// feedback: the load pressure it predicts, `F_ff / A_A`, is taken off
    /// the measured one before the high-pass, so the feedback damps the
    /// resonance but no longer brakes the planned acceleration.
    pub load_feed_forward: bool,
    /// How far ahead the velocity feed-forward looks, in spool time
    /// constants: `v_ff + a lead`, with the acceleration `a` from the last
    /// two setpoints' velocities. The flow follows the spool with its
    /// first-order lag, so the speed lags the command by about one time
    /// constant; 0 turns the lead off.
    pub spool_lead: f64,
}

impl EcuConfig {
    /// Defaults for `axis`.
    pub fn new(axis: Axis) -> Self {
        Self {
            axis,
            addrs: Addresses::DEFAULT,
            setpoint_period_us: DBC_SETPOINT_PERIOD_US,
            setpoint_timeout_us: setpoint_timeout_us(DBC_SETPOINT_PERIOD_US),
            feedback_period_us: 10_000,
            valve_period_us: 20_000,
            heartbeat_period_us: 100_000,
            // The swing's loop is tuned for its own hydraulic resonance
            // (`SWING_*` below); the cylinders keep 8 1/s, 4 1/s^2.
            kp: if axis == Axis::Swing { SWING_KP } else { 8.0 },
            ki: if axis == Axis::Swing { SWING_KI } else { 4.0 },
            in_position: if axis == Axis::Swing { 0.005 } else { 0.003 },
            min_dp: 5.0e5,
            // Damps the hydraulic resonance by zeta ~ beta A k_pf / (V omega_h):
            // the swing's formula below with the piston area A for D i (the
            // stroke speed command drops k_pf per Pa of load pressure).
            pressure_feedback: match axis {
                Axis::Swing => SWING_PRESSURE_FEEDBACK,
                Axis::Boom => 2.0e-8,
                Axis::Stick => 5.0e-8,
                Axis::Bucket => 1.0e-7,
            },
            pressure_feedback_tau: if axis == Axis::Swing {
                SWING_PRESSURE_FEEDBACK_TAU
            } else {
                0.05
            },
            load_feed_forward: true,
            // Half the spool's lag: a full one cuts the tip's RMS a little
            // more but raises its max at the plans' acceleration steps
            // (hil-sim README, "ECU behaviour").
            spool_lead: 0.5,
        }
    }

    /// The same ECU commissioned for a setpoint stream of `period_us` µs:
    /// the period and the timeout that follows from it.
    pub fn with_setpoint_period(self, period_us: u64) -> Self {
        Self {
            setpoint_period_us: period_us,
            setpoint_timeout_us: setpoint_timeout_us(period_us),
            ..self
        }
    }
}

/// The setpoint period of the DBC (`Setpoint`'s cycle time), µs.
pub const DBC_SETPOINT_PERIOD_US: u64 = MessageKind::Setpoint.period_ms() as u64 * 1000;

/// The setpoint timeout for a stream of `period_us` µs: 50 ms (5 of the
/// DBC's periods), but at least 5 periods, so a slow stream does not time
/// out between two of its own frames, and at most
/// [`can_io::e2e::MAX_TIMEOUT_PERIODS`] (14), so that a silence the 4-bit
/// alive counter could wrap across always times out first and the next
/// frame re-synchronises the receiver instead of passing as the next in
/// sequence ([`can_io::e2e::wrap_safe_timeout_us`]). 14 periods is 50 ms at
/// 280 Hz.
pub const fn setpoint_timeout_us(period_us: u64) -> u64 {
    let floor = period_us.saturating_mul(5);
    let timeout = if floor > 50_000 { floor } else { 50_000 };
    can_io::e2e::wrap_safe_timeout_us(timeout, period_us)
}

// Swing ECU tuning, from the swing's hydraulic resonance (README, "Swing
// loop"): `D i` = 4.30e-3 m^3/rad, port volume `V` = 4e-3 m^3 each,
// `beta` = 1.2e9 Pa, swing inertia `J` ~ 1.05e5 kg m^2 at MID, so
// `omega_h = sqrt(2 beta (D i)^2 / (V J))` ~ 10.3 rad/s (the boom's is 28,
// the bucket's 146 at MID). With the flow-controlled
// valve the loop is `kp / s` times that lightly damped resonance times the
// spool's 80 ms lag.
//
// - The pressure feedback must be *proportional* at `omega_h` to damp it:
//   `dp/dt = 2 beta D i / V (v_cmd - w)` with `v_cmd = u - k_pf p` gives
//   `zeta = beta D i k_pf / (V omega_h)`. The cylinders' 50 ms high-pass
//   (corner 20 rad/s) lies *above* the swing's 10 rad/s, where it is a
//   derivative, `k_pf tau dp/dt`, which does not damp but divides the
//   hydraulic stiffness by `1 + 2 beta D i k_pf tau / V` (13.9 with the old
//   1e-7): `omega_h` fell to ~2.7 rad/s (0.44 Hz), below `kp` = 8 1/s, and the
//   loop was unstable (growing ±0.45 rad, 0.43 Hz, pressures at the relief).
//   A 5 s time constant (corner 0.2 rad/s, 50 x below `omega_h`) keeps it
//   proportional at the resonance and still drains a held load pressure.
// - `k_pf` = 5e-9 (rad/s)/Pa gives `zeta` ~ 0.6 at MID (100 bar of
//   swing pressure lowers the speed command by 0.05 rad/s); without it
//   (`k_pf` = 0) the loop oscillates, at 2e-8 the acceleration pressure's
//   feedback costs tracking.
// - `kp` = 4 1/s ~ 0.4 `omega_h`, below the usual ~0.5 bound for a position
//   loop around a hydraulic resonance with a spool lag of `1 / (12.5 rad/s)`:
//   5 1/s tracks the gentle move slightly better but oscillates on a brisk
//   0.6 rad/s one, where the pressures reach the relief;
//   `ki` = 1 1/s^2 puts the integrator's corner (0.25 rad/s) well below it.
//
// Swept in `tests/swing_tracking.rs` (`swing_gain_sweep`, README "Swing
// loop").
/// Swing position gain, 1/s.
pub const SWING_KP: f64 = 4.0;
/// Swing integral gain, 1/s^2.
pub const SWING_KI: f64 = 1.0;
/// Swing dynamic pressure feedback gain, (rad/s)/Pa.
pub const SWING_PRESSURE_FEEDBACK: f64 = 5.0e-9;
/// Swing pressure-feedback high-pass time constant, s.
pub const SWING_PRESSURE_FEEDBACK_TAU: f64 = 5.0;

/// What the ECU's sensors read this tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Stroke from fully retracted (m) or swing angle (rad).
    pub position: f64,
    /// Its rate.
    pub velocity: f64,
    /// Chamber A pressure, Pa.
    pub p_a: f64,
    /// Chamber B pressure, Pa.
    pub p_b: f64,
    /// Supply pressure, Pa.
    pub p_supply: f64,
    /// Tank pressure, Pa.
    pub p_tank: f64,
    /// Spool position, [-1, 1].
    pub spool: f64,
    /// A chamber at the relief setting.
    pub over_pressure: bool,
}

/// Counters of one ECU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EcuStats {
    /// Setpoints accepted.
    pub setpoints: u64,
    /// Setpoints whose position was clamped to the axis range.
    pub clamped: u64,
    /// Setpoint frames discarded by E2E (CRC, repeated, out of order, late).
    pub e2e_discarded: u64,
    /// Ticks spent in the safe state.
    pub safe_ticks: u64,
    /// Frames that could not be sent (transport error) or encoded.
    pub tx_errors: u64,
    /// Bus events (error passive, bus-off, ...).
    pub bus_events: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Target {
    position: f64,
    velocity: f64,
    /// Load pressure the setpoint's force feed-forward predicts, Pa.
    load_pressure: f64,
    /// Acceleration from this and the previous setpoint's velocity (m/s^2,
    /// rad/s^2), 0 when there is no recent previous one.
    accel: f64,
    /// The setpoint's alive counter.
    counter: u8,
    at: Timestamp,
    mode: SetpointMode,
    /// Its position was clamped to the range (its velocity then reads 0).
    clamped: bool,
}

/// One valve controller on the bus (see the module doc).
#[derive(Debug)]
pub struct ValveEcu<T: CanTransport> {
    cfg: EcuConfig,
    actuator: Actuator,
    range: (f64, f64),
    transport: T,
    inbox: Inbox,
    tx_axis: E2eSender,
    tx_valve: E2eSender,
    hb_counter: u8,
    target: Option<Target>,
    integral: f64,
    p_load_lp: Option<f64>,
    p_ff_active: bool,
    estop: bool,
    timed_out: bool,
    e2e_error: bool,
    clamped: bool,
    saturated: bool,
    next_feedback: u64,
    next_valve: u64,
    next_heartbeat: u64,
    cycle_events: Vec<can_io::CycleMarker>,
    stats: EcuStats,
}

impl<T: CanTransport> ValveEcu<T> {
    /// An ECU for `actuator` on `transport`; `range` = the axis' position range
    /// (stroke or angle) setpoints are clamped to.
    pub fn new(cfg: EcuConfig, actuator: Actuator, range: (f64, f64), transport: T) -> Self {
        let now = transport.now();
        let inbox = Inbox::for_node(Node::Ecu(cfg.axis), cfg.addrs, cfg.setpoint_timeout_us, now);
        Self {
            cfg,
            actuator,
            range,
            transport,
            inbox,
            tx_axis: E2eSender::new(),
            tx_valve: E2eSender::new(),
            hb_counter: 0,
            target: None,
            integral: 0.0,
            p_load_lp: None,
            p_ff_active: false,
            estop: false,
            timed_out: false,
            e2e_error: false,
            clamped: false,
            saturated: false,
            next_feedback: now.0,
            next_valve: now.0,
            next_heartbeat: now.0,
            cycle_events: Vec::new(),
            stats: EcuStats::default(),
        }
    }

    /// Clears the latched e-stop and the target (a power cycle).
    pub fn reset(&mut self) {
        self.estop = false;
        self.target = None;
        self.integral = 0.0;
    }

    /// One control tick of `dt` seconds: receive, control, transmit. Returns
    /// the spool command, [-1, 1].
    pub fn tick(&mut self, m: &Measurement, dt: f64) -> f64 {
        self.receive();
        let now = self.transport.now();
        for s in self.inbox.end_cycle(now).into_iter().flatten() {
            if s.instance.kind == MessageKind::Setpoint && s.status == E2eStatus::Timeout {
                self.timed_out = true;
            }
        }
        // Load pressure (less what the feed-forward predicts) and its
        // high-pass part (the resonance's signature).
        let p_ff = match self.target {
            Some(t) if self.cfg.load_feed_forward && !self.in_safe_state() => Some(t.load_pressure),
            _ => None,
        };
        if p_ff.is_some() != self.p_ff_active {
            // Re-seed on the switch, or the predicted load pressure (the
            // boom's gravity alone is 39 bar at MID) would step through the
            // high-pass into a speed command.
            self.p_ff_active = p_ff.is_some();
            self.p_load_lp = None;
        }
        let p_load = (m.p_a * self.actuator.area_a - m.p_b * self.actuator.area_b)
            / self.actuator.area_a
            - p_ff.unwrap_or(0.0);
        let lp = self.p_load_lp.unwrap_or(p_load);
        let hp = p_load - lp;
        let lp = lp + (dt / self.cfg.pressure_feedback_tau).min(1.0) * hp;
        self.p_load_lp = lp.is_finite().then_some(lp);
        let hp = if hp.is_finite() { hp } else { 0.0 };
        let spool = match self.target {
            Some(t) if !self.in_safe_state() => self.control(&t, m, now, dt, hp),
            _ => {
                self.integral = 0.0;
                self.saturated = false;
                self.stats.safe_ticks += 1;
                0.0
            }
        };
        self.transmit(m, now, spool);
        spool
    }

    /// The acceleration the ECU reads from its last two setpoints' velocities
    /// over its commissioned period (m/s^2, rad/s^2 for the swing), which
    /// its velocity lead multiplies; 0 before a second setpoint, for a
    /// clamped one and the one after it, or after a gap longer than the
    /// timeout.
    pub fn setpoint_acceleration(&self) -> f64 {
        self.target.map_or(0.0, |t| t.accel)
    }

    /// True while the spool is held centred.
    pub fn in_safe_state(&self) -> bool {
        self.estop
            || self.timed_out
            || self.e2e_error
            || !matches!(self.target, Some(t) if t.mode == SetpointMode::Track)
    }

    fn receive(&mut self) {
        loop {
            let r: Received = match self.transport.try_recv() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(_) => {
                    self.stats.bus_events += 1;
                    break;
                }
            };
            let frame = match r.rx {
                Rx::Frame(f) => f,
                Rx::Bus(_) => {
                    self.stats.bus_events += 1;
                    continue;
                }
            };
            match self.inbox.receive(&frame, r.at) {
                Ok(Inbound::Message { message, .. }) => self.handle(message, r.at),
                Ok(Inbound::Discarded { instance, .. }) => {
                    if instance.kind == MessageKind::Setpoint {
                        self.e2e_error = true;
                        self.stats.e2e_discarded += 1;
                    }
                }
                Err(_) => {} // counted by the inbox
            }
        }
    }

    fn handle(&mut self, msg: Message, at: Timestamp) {
        match msg {
            Message::Setpoint(sp) if sp.axis == self.cfg.axis => {
                let p = f64::from(sp.position);
                let clamped = p.clamp(self.range.0, self.range.1);
                self.clamped = clamped != p;
                self.stats.clamped += self.clamped as u64;
                self.stats.setpoints += 1;
                let load_pressure = f64::from(sp.feed_forward) / self.actuator.area_a;
                // Over the setpoints' nominal period times the alive
                // counter's step (up to two lost frames), not the arrival
                // gap, whose jitter a difference would amplify; only from a
                // setpoint that came within the timeout (an older one
                // belongs to another motion).
                // A clamped setpoint's velocity reads 0, so a difference
                // with it on either side is no acceleration of the stream.
                let accel = match self.target {
                    Some(prev) if !self.clamped && !prev.clamped => {
                        let steps = sp.counter.wrapping_sub(prev.counter) & 0x0f;
                        let gap_us = at.0.saturating_sub(prev.at.0);
                        if (1..=3).contains(&steps) && gap_us <= self.cfg.setpoint_timeout_us {
                            let period = self.cfg.setpoint_period_us as f64 * 1e-6;
                            (f64::from(sp.velocity) - prev.velocity) / (f64::from(steps) * period)
                        } else {
                            0.0
                        }
                    }
                    _ => 0.0,
                };
                let accel = if accel.is_finite() { accel } else { 0.0 };
                self.target = Some(Target {
                    accel,
                    counter: sp.counter,
                    position: clamped,
                    velocity: if self.clamped {
                        0.0
                    } else {
                        f64::from(sp.velocity)
                    },
                    load_pressure: if load_pressure.is_finite() {
                        load_pressure
                    } else {
                        0.0
                    },
                    at,
                    mode: sp.mode,
                    clamped: self.clamped,
                });
                self.timed_out = false;
                self.e2e_error = false;
            }
            Message::EmergencyStop(e) if e.active => self.estop = true,
            Message::CycleMarker(c) => self.cycle_events.push(c),
            _ => {}
        }
    }

    fn control(&mut self, t: &Target, m: &Measurement, now: Timestamp, dt: f64, hp: f64) -> f64 {
        let age = now.0.saturating_sub(t.at.0) as f64 * 1e-6;
        let reference = (t.position + t.velocity * age).clamp(self.range.0, self.range.1);
        let e = reference - m.position;
        let lead = self.cfg.spool_lead * self.actuator.spool_time_constant;
        let v = t.velocity + t.accel * lead + self.cfg.kp * e + self.cfg.ki * self.integral
            - self.cfg.pressure_feedback * hp;
        let x = self.spool_for(v, m);
        self.saturated = x.abs() >= 1.0;
        if !self.saturated {
            self.integral += e * dt;
        }
        x.clamp(-1.0, 1.0)
    }

    /// Inverse valve characteristic: spool for piston speed `v` (m/s, rad/s
    /// for the swing) at the measured pressures (Pa).
    ///
    /// The swing motor's volumetric efficiency `e` (the actuator's
    /// parameters, as a real ECU has them from the motor's data sheet) is in
    /// the flow: motoring (a resistive load, metered in) the motor takes
    /// `D i w / e`, pumping (an overrunning one, metered out) it delivers
    /// `e D i w` to the outlet ([`crate::actuator`] module doc). For a
    /// cylinder `e` = 1.
    fn spool_for(&self, v: f64, m: &Measurement) -> f64 {
        let a = &self.actuator;
        let e = a.volumetric_efficiency();
        let f_p = m.p_a * a.area_a - m.p_b * a.area_b;
        let dp = |d: f64| ssqrt(d.max(self.cfg.min_dp), a.valve.transition).0;
        let k = a.valve.gain;
        if v >= 0.0 {
            // extend: P->A in, B->T out
            if f_p >= 0.0 {
                a.area_a * v / (e * k * dp(m.p_supply - m.p_a))
            } else {
                e * a.area_b * v / (k * dp(m.p_b - m.p_tank))
            }
        } else if f_p <= 0.0 {
            // retract, resistive: P->B in
            a.area_b * v / (e * k * dp(m.p_supply - m.p_b))
        } else {
            e * a.area_a * v / (k * dp(m.p_a - m.p_tank))
        }
    }

    fn status(&self, m: &Measurement) -> AxisStatus {
        let mut s = AxisStatus::EMPTY;
        if let Some(t) = &self.target {
            s.set(
                AxisStatus::IN_POSITION,
                (t.position - m.position).abs() <= self.cfg.in_position,
            );
        }
        s.set(AxisStatus::AT_LIMIT_LOW, m.position <= self.range.0 + 1e-3);
        s.set(AxisStatus::AT_LIMIT_HIGH, m.position >= self.range.1 - 1e-3);
        s.set(AxisStatus::SETPOINT_TIMEOUT, self.timed_out);
        s.set(AxisStatus::SETPOINT_E2E_ERROR, self.e2e_error);
        s.set(AxisStatus::ESTOP_LATCHED, self.estop);
        s.set(AxisStatus::SATURATED, self.saturated || self.clamped);
        s.set(AxisStatus::VALVE_FAULT, m.over_pressure);
        s
    }

    fn node_state(&self) -> NodeState {
        if self.target.is_none() && !self.estop {
            NodeState::Ready
        } else if self.in_safe_state() {
            NodeState::Hold
        } else {
            NodeState::Active
        }
    }

    fn send(&mut self, msg: Message) {
        let ok = encode(&msg, &self.cfg.addrs)
            .ok()
            .is_some_and(|f| self.transport.send(&f).is_ok());
        if !ok {
            self.stats.tx_errors += 1;
        }
    }

    fn transmit(&mut self, m: &Measurement, now: Timestamp, spool: f64) {
        let axis = self.cfg.axis;
        let finite = |x: f64| if x.is_finite() { x as f32 } else { 0.0 };
        if now.0 >= self.next_feedback {
            self.next_feedback = now.0 + self.cfg.feedback_period_us;
            let mode = if self.in_safe_state() {
                SetpointMode::Hold
            } else {
                SetpointMode::Track
            };
            let position = if axis == Axis::Swing {
                wrap_angle(finite(m.position))
            } else {
                finite(m.position).clamp(0.0, 3.2)
            };
            let fb = AxisFeedback {
                axis,
                counter: self.tx_axis.next_counter(),
                mode,
                position,
                velocity: finite(m.velocity),
                status: self.status(m),
            };
            self.send(Message::AxisFeedback(fb));
        }
        if now.0 >= self.next_valve {
            self.next_valve = now.0 + self.cfg.valve_period_us;
            let mut faults = ValveFaults::EMPTY;
            faults.set(ValveFaults::OVER_PRESSURE, m.over_pressure);
            let vf = ValveFeedback {
                axis,
                counter: self.tx_valve.next_counter(),
                pressure_a: finite(m.p_a),
                pressure_b: finite(m.p_b),
                spool: finite(spool),
                faults,
            };
            self.send(Message::ValveFeedback(vf));
        }
        if now.0 >= self.next_heartbeat {
            self.next_heartbeat = now.0 + self.cfg.heartbeat_period_us;
            let (crc, seq, to, rej) = self.inbox.heartbeat_counts();
            let hb = Heartbeat {
                node: Node::Ecu(axis),
                state: self.node_state(),
                counter: self.hb_counter,
                can_rx_errors: 0,
                can_tx_errors: 0,
                crc_errors: crc,
                sequence_errors: seq,
                timeouts: to,
                rejected_frames: rej,
            };
            self.hb_counter = self.hb_counter.wrapping_add(1);
            self.send(Message::Heartbeat(hb));
        }
    }

    /// Cycle markers received since the last call.
    pub fn take_cycle_events(&mut self) -> Vec<can_io::CycleMarker> {
        core::mem::take(&mut self.cycle_events)
    }

    /// Counters.
    pub fn stats(&self) -> &EcuStats {
        &self.stats
    }

    /// Frames rejected by the receive path (unknown ID, DLC, CRC of unwatched streams, range).
    pub fn rejected_frames(&self) -> u32 {
        self.inbox.rejected().total()
    }

    /// True once an e-stop was received (until [`ValveEcu::reset`]).
    pub fn estop_latched(&self) -> bool {
        self.estop
    }

    /// The axis.
    pub fn axis(&self) -> Axis {
        self.cfg.axis
    }

    /// The transport (e.g. to read its clock).
    pub fn transport(&self) -> &T {
        &self.transport
    }
}

/// Wraps an angle to [-pi, pi], rad (+pi only where the f32 rounding of
/// the wrap lands on it; the signal's range holds it).
pub fn wrap_angle(a: f32) -> f32 {
    use core::f32::consts::PI;
    ((a + PI).rem_euclid(2.0 * PI) - PI).clamp(-PI, PI)
}
