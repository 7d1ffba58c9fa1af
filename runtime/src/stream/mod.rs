//! The streaming thread: every period (default 10 ms) it wakes at an
//! absolute deadline, reads the CAN feedback, runs the watchdog and the
//! supervisor, picks the setpoint (the running motion, a controlled stop,
//! or the held pose), sends one E2E-protected setpoint per axis (and a
//! `SupervisorStatus` frame every `status_every` periods and at once on a
//! state change, with the transition's reason) and
//! publishes `excavator/state` (and `excavator/status` every N periods).
//! Operator commands from `excavator/command` (stop, resume, reset) reach
//! the supervisor at the start of the next period. A resume or a reset
//! waits until the machine is at rest: the running motion taken off and the
//! controlled stop ended, also when the stop came in the same period; a
//! later stop drops a waiting resume or reset.
//!
//! Nothing on this path locks or allocates: motions arrive through the
//! lock-free queues of [`handover`], statistics live in fixed storage, the
//! iceoryx2 samples are loaned shared memory. (The in-process CAN bus
//! itself uses a mutex; SocketCAN is a `write` syscall.)

pub mod deadline;
pub mod feedback;
pub mod handover;
pub mod jitter;
pub mod motion;
pub mod noted;
pub mod watchdog;

use core::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;

use can_io::{
    Addresses, CanTransport, EmergencyStop, HoldReason, Inbound, Inbox, Message, MessageKind, Node,
    NodeState, Rx, SetpointMode, StopReason, SupervisorStatus, Timestamp,
};
use excavator_config::SupervisorSettings;
use hil_sim::actuator::Actuator;
use hil_sim::stream::SetpointStreamer;
use planner_core::kinematics::forward_kinematics;
use planner_core::model::{Data, Model};
use planner_core::params::{JointLimits, MachineParams, SoilParams, SoilSmoothing, NJ};
use planner_core::soil::{bucket_soil, DefaultBucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};

use crate::ipc::{
    operator, CommandPayload, Ipc, Publisher, ServiceNames, StatePayload, StatusPayload, Subscriber,
};
use crate::stop_flag::SetOnDrop;
use crate::supervisor::{Outcome, State, Supervisor, Trigger};

use deadline::{realtime_setup, Deadline, RealtimeStatus};
use feedback::FeedbackView;
use handover::{DigRecord, Event, PlanKind, PlannerStats, StreamEnd};
use jitter::JitterStats;
use motion::{Motion, SegmentKind, StopRamp};
use watchdog::Watchdog;

/// A motion must start within this distance of the current setpoint, rad.
pub const START_TOLERANCE: f64 = 0.02;

/// Settings of the streaming thread.
#[derive(Debug, Clone)]
pub struct StreamSetup {
    /// Period, ns.
    pub period_ns: u64,
    /// Status publication every N periods.
    pub status_every: u32,
    /// SCHED_FIFO priority (0: none).
    pub realtime_priority: u8,
    /// mlockall.
    pub lock_memory: bool,
    /// Supervisor thresholds.
    pub supervisor: SupervisorSettings,
    /// Bus addresses.
    pub addresses: Addresses,
    /// The machine.
    pub machine: MachineParams,
    /// The planner's soil (feed-forward torque).
    pub soil: SoilParams,
    /// The machine's actuators (setpoint and feedback conversion).
    pub actuators: [Actuator; NJ],
    /// Joint ranges of the actuators.
    pub ranges: [(f64, f64); NJ],
    /// iceoryx2 service names (None: publish nothing).
    pub ipc: Option<ServiceNames>,
    /// Stop after this many periods (None: until the stop flag).
    pub max_periods: Option<u64>,
}

/// State shared with the other threads, lock-free.
#[derive(Debug, Default)]
pub struct Shared {
    /// Set to end the loop.
    pub stop: AtomicBool,
    /// Supervisor state code (`State::code`).
    pub state: AtomicU8,
    /// The current setpoint pose (f64 bits), valid once `pose_valid`.
    pub pose: [AtomicU64; NJ],
    /// Whether `pose` holds a pose.
    pub pose_valid: AtomicBool,
    /// Planner timings for the status service.
    pub planner: PlannerStats,
    /// Monotonic time (ns) at which the loop's clock (`time_s`) starts.
    pub start_ns: AtomicU64,
    /// Set when [`Streamer::run`] returns or unwinds: nothing streams
    /// setpoints any more, and the cycle loop stops waiting for it.
    pub streaming_ended: AtomicBool,
}

impl Shared {
    /// The current setpoint pose, if known.
    pub fn pose(&self) -> Option<[f64; NJ]> {
        self.pose_valid
            .load(Ordering::Acquire)
            .then(|| core::array::from_fn(|j| f64::from_bits(self.pose[j].load(Ordering::Relaxed))))
    }

    /// Stores the current setpoint pose (the streaming thread, or a test
    /// that plays its part).
    pub(crate) fn set_pose(&self, q: &[f64; NJ]) {
        for j in 0..NJ {
            self.pose[j].store(q[j].to_bits(), Ordering::Relaxed);
        }
        self.pose_valid.store(true, Ordering::Release);
    }
}

/// What a finished run measured.
#[derive(Debug, Clone)]
pub struct StreamReport {
    /// Periods run.
    pub periods: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Period error p50, p99, max, us.
    pub period_error_us: [f64; 3],
    /// Wake-up to the last setpoint frame handed to the transport: p50, p99, max, us.
    pub write_latency_us: [f64; 3],
    /// Setpoint frames sent.
    pub setpoints_sent: u64,
    /// Frames the transport refused.
    pub send_errors: u64,
    /// State at the end.
    pub final_state: State,
    /// Supervisor transitions.
    pub transitions: u64,
    /// Events the cycle thread did not take in time (queue full).
    pub events_dropped: u64,
    /// Operator commands received on `excavator/command`.
    pub commands_received: u64,
    /// Of those, ignored: an unknown command value, or more in one period
    /// than [`OPERATOR_SLOTS`].
    pub commands_ignored: u64,
    /// What the real-time set-up obtained.
    pub realtime: RealtimeStatus,
}

/// Why the loop could not start.
#[derive(Debug, Clone, PartialEq)]
pub enum StreamError {
    /// Model or soil set-up.
    Setup(String),
    /// iceoryx2.
    Ipc(String),
}

impl core::fmt::Display for StreamError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StreamError::Setup(e) => write!(f, "streaming set-up: {e}"),
            StreamError::Ipc(e) => write!(f, "streaming IPC: {e}"),
        }
    }
}

/// The streaming thread's kinematics (the tip for the tracking error) and
/// the feed-forward torque it sends with every setpoint.
pub(crate) struct Dynamics {
    model: Model,
    data: Data,
    soil: SoilModel,
    elements: DefaultBucketElements,
}

impl Dynamics {
    /// For `machine` digging `soil` (the planner's soil model and bucket
    /// elements, as the plans are made with).
    pub(crate) fn new(machine: &MachineParams, soil: SoilParams) -> Result<Self, StreamError> {
        let model = Model::new(machine).map_err(|e| StreamError::Setup(format!("{e:?}")))?;
        let (soil, elements) = bucket_soil(machine, soil, SoilSmoothing::default())
            .map_err(|e| StreamError::Setup(e.to_string()))?;
        Ok(Self {
            data: Data::new(&model),
            model,
            soil,
            elements,
        })
    }

    /// Bucket tip at `q` (base frame, m).
    pub(crate) fn tip(&mut self, q: &[f64; NJ]) -> Option<[f64; 3]> {
        forward_kinematics(&self.model, &mut self.data, q).ok()?;
        let p = self.data.tip.translation;
        Some([p.x, p.y, p.z])
    }

    /// The feed-forward joint torques (N m) at the setpoint `(q, qd, qdd)`
    /// of motion `m`: rigid body and the soil force on the bucket where it
    /// is below `m.terrain` (planner-core's `rnea_with_soil`, the model the
    /// plans are optimised with). Zero without a motion, or where the pose
    /// cannot be evaluated.
    pub(crate) fn torque(
        &mut self,
        m: Option<&Motion>,
        q: &[f64; NJ],
        qd: &[f64; NJ],
        qdd: &[f64; NJ],
    ) -> [f64; NJ] {
        let Some(m) = m else {
            return [0.0; NJ];
        };
        let ctx = SoilContext {
            soil: &self.soil,
            surface: &m.terrain,
            elements: &self.elements,
        };
        rnea_with_soil(&self.model, &mut self.data, &ctx, q, qd, qdd)
            .map(|(t, _)| t)
            .unwrap_or([0.0; NJ])
    }
}

struct Running {
    motion: Motion,
    segment: usize,
    segment_start_s: f64,
}

struct Ports {
    _ipc: Ipc,
    state: Publisher<StatePayload>,
    status: Publisher<StatusPayload>,
    commands: Subscriber<CommandPayload>,
}

/// Operator commands taken per period (more in one period are ignored).
pub const OPERATOR_SLOTS: usize = 4;

/// The streaming loop (see the module doc).
pub struct Streamer<'q, T: CanTransport> {
    setup: StreamSetup,
    limits: [JointLimits; NJ],
    out: SetpointStreamer<T>,
    inbox: Inbox,
    fb: FeedbackView,
    /// Each feedback stream's last frame status this period (rows of
    /// [`instance_row`]); `None` before its first frame of the period.
    frame_status: [Option<can_io::E2eStatus>; 8],
    sup: Supervisor,
    watchdog: Watchdog,
    dyn_: Dynamics,
    ends: StreamEnd<'q>,
    shared: Arc<Shared>,
    jitter: JitterStats,
    latency: JitterStats,
    sp_q: [f64; NJ],
    sp_qd: [f64; NJ],
    sp_qdd: [f64; NJ],
    sp_tau: [f64; NJ],
    have_pose: bool,
    running: Option<Running>,
    last_terrain: Option<Motion>,
    dig: Option<DigRecord>,
    ramp: Option<StopRamp>,
    /// Operator commands received since the last period, oldest first.
    operator: heapless::Vec<Trigger, OPERATOR_SLOTS>,
    /// Resumes and resets that came while the machine was still being
    /// stopped, oldest first, for when it is at rest ([`Streamer::settling`]).
    deferred: heapless::Vec<Trigger, 2>,
    commands_received: u64,
    commands_ignored: u64,
    local_estop: bool,
    estop_counter: u8,
    time_s: f64,
    state_seq: u64,
    status_seq: u64,
    setpoints_sent: u64,
    send_errors: u64,
    events_dropped: u64,
    tracking_error: Option<f64>,
    /// Why the supervisor last changed state (SupervisorStatus on the bus).
    reason: (HoldReason, Option<can_io::Axis>),
    /// Which noted triggers are reported (repeats are not).
    noted: noted::NotedFilter,
    /// State in the last SupervisorStatus frame sent.
    status_sent: Option<State>,
    status_counter: u8,
    periods: u64,
}

impl<T: CanTransport> core::fmt::Debug for Streamer<'_, T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Streamer")
            .field("state", &self.sup.state())
            .field("time_s", &self.time_s)
            .finish_non_exhaustive()
    }
}

impl<'q, T: CanTransport> Streamer<'q, T> {
    /// A streaming loop on `transport`.
    pub fn new(
        setup: StreamSetup,
        transport: T,
        ends: StreamEnd<'q>,
        shared: Arc<Shared>,
    ) -> Result<Self, StreamError> {
        let dyn_ = Dynamics::new(&setup.machine, setup.soil)?;
        let now = transport.now();
        let inbox = Inbox::for_node(
            Node::Runtime,
            setup.addresses,
            feedback_e2e_timeout_us(&setup.supervisor),
            now,
        );
        Ok(Self {
            limits: setup.machine.limits(),
            out: SetpointStreamer::new(transport, setup.actuators, setup.addresses),
            inbox,
            fb: FeedbackView::new(setup.actuators, setup.ranges),
            frame_status: [None; 8],
            sup: Supervisor::new(),
            watchdog: Watchdog::new(setup.supervisor.clone(), now.0),
            dyn_,
            ends,
            shared,
            jitter: JitterStats::new(setup.period_ns),
            latency: JitterStats::new(0),
            sp_q: [0.0; NJ],
            sp_qd: [0.0; NJ],
            sp_qdd: [0.0; NJ],
            sp_tau: [0.0; NJ],
            have_pose: false,
            running: None,
            last_terrain: None,
            dig: None,
            ramp: None,
            operator: heapless::Vec::new(),
            deferred: heapless::Vec::new(),
            commands_received: 0,
            commands_ignored: 0,
            local_estop: false,
            estop_counter: 0,
            time_s: 0.0,
            state_seq: 0,
            status_seq: 0,
            setpoints_sent: 0,
            send_errors: 0,
            events_dropped: 0,
            tracking_error: None,
            reason: (HoldReason::None, None),
            noted: noted::NotedFilter::default(),
            status_sent: None,
            status_counter: 0,
            periods: 0,
            setup,
        })
    }

    /// Runs until the stop flag or `max_periods`; real-time set-up first.
    pub fn run(mut self) -> Result<StreamReport, StreamError> {
        let shared = Arc::clone(&self.shared);
        let _ended = SetOnDrop(&shared.streaming_ended);
        let rt = realtime_setup(self.setup.realtime_priority, self.setup.lock_memory);
        let ports = match &self.setup.ipc {
            Some(names) => {
                let ipc =
                    Ipc::with_names(names.clone()).map_err(|e| StreamError::Ipc(e.to_string()))?;
                let state = ipc
                    .state_publisher()
                    .map_err(|e| StreamError::Ipc(e.to_string()))?;
                let status = ipc
                    .status_publisher()
                    .map_err(|e| StreamError::Ipc(e.to_string()))?;
                let commands = ipc
                    .command_subscriber()
                    .map_err(|e| StreamError::Ipc(e.to_string()))?;
                Some(Ports {
                    _ipc: ipc,
                    state,
                    status,
                    commands,
                })
            }
            None => None,
        };
        // Frames queued since the transport was opened (while the planner was
        // built) are stale: drop them, and start the E2E and watchdog clocks now.
        while let Ok(Some(_)) = self.out.transport_mut().try_recv() {}
        let now = self.out_now();
        self.inbox = Inbox::for_node(
            Node::Runtime,
            self.setup.addresses,
            feedback_e2e_timeout_us(&self.setup.supervisor),
            now,
        );
        self.watchdog.restart(now.0);
        let mut deadline = Deadline::new(self.setup.period_ns);
        self.shared
            .start_ns
            .store(deadline.start_ns(), Ordering::Release);
        let dt = self.setup.period_ns as f64 * 1e-9;
        loop {
            let wake = deadline.wait();
            self.jitter.record(wake.woke_ns, wake.missed);
            if let Some(p) = &ports {
                self.take_commands(&p.commands);
            }
            if let Some(d) = self.dig.as_mut() {
                d.deadline_misses += u64::from(wake.missed);
            }
            self.period((wake.woke_ns - deadline.start_ns()) as f64 * 1e-9, dt);
            let written = deadline::now_ns();
            self.latency
                .add_error_us(written.saturating_sub(wake.woke_ns) as f64 * 1e-3);
            if let Some(p) = &ports {
                self.publish(p, wake.period);
            }
            let done = self.shared.stop.load(Ordering::Acquire)
                || self.setup.max_periods.is_some_and(|n| wake.period >= n);
            if done {
                break;
            }
        }
        if let Some(p) = &ports {
            self.publish_status(p);
        }
        Ok(StreamReport {
            periods: self.jitter.periods() + 1,
            deadline_misses: self.jitter.misses(),
            period_error_us: [
                self.jitter.quantile_us(0.5),
                self.jitter.quantile_us(0.99),
                self.jitter.max_us(),
            ],
            write_latency_us: [
                self.latency.quantile_us(0.5),
                self.latency.quantile_us(0.99),
                self.latency.max_us(),
            ],
            setpoints_sent: self.setpoints_sent,
            send_errors: self.send_errors,
            final_state: self.sup.state(),
            transitions: self.sup.transitions(),
            events_dropped: self.events_dropped,
            commands_received: self.commands_received,
            commands_ignored: self.commands_ignored,
            realtime: rt,
        })
    }

    /// A trigger from the cycle thread or the operator. A resume or a reset
    /// that comes while the machine is still being stopped
    /// ([`Self::settling`]) waits until it is at rest: leaving Hold or Fault
    /// mid-ramp would drop the velocity setpoints to zero in one period
    /// (Init and Ready hold; and, with the stop in the same period, the
    /// running motion would stay in place, so that no other motion would
    /// ever start). A later stop drops it ([`Self::trigger`]). The
    /// supervisor decides on it when it is applied (a reset while the fault
    /// is present again is refused then).
    fn take_trigger(&mut self, t: Trigger) {
        match t {
            Trigger::Resume | Trigger::Reset if self.settling() => {
                if !self.deferred.contains(&t) {
                    // At most one of each kind: never full.
                    let _ = self.deferred.push(t);
                }
            }
            _ => self.trigger(t),
        }
    }

    /// Whether the supervisor stops the machine and it is not at rest yet:
    /// the running motion is not taken off (the stop came this period), or
    /// a setpoint velocity is not 0 (the controlled stop still runs).
    fn settling(&self) -> bool {
        self.sup.state().stopping()
            && (self.running.is_some()
                || self.sp_qd.iter().any(|&v| v != 0.0)
                || self.ramp.as_ref().is_some_and(|r| !r.stands()))
    }

    /// Queues the operator's commands for the next period's supervisor step.
    fn take_commands(&mut self, sub: &Subscriber<CommandPayload>) {
        let taken = sub.receive_each(|c| {
            self.commands_received += 1;
            let t = match c.command {
                operator::STOP => Trigger::OperatorStop,
                operator::RESUME => Trigger::Resume,
                operator::RESET => Trigger::Reset,
                other => {
                    self.commands_ignored += 1;
                    // The logger formats on the stack: no allocation here.
                    log::warn!(
                        target: "runtime::stream",
                        "operator command {other} from pid {} ignored: not stop (1), resume (2) or reset (3)",
                        c.sender_pid
                    );
                    return;
                }
            };
            if self.operator.push(t).is_err() {
                self.commands_ignored += 1;
                log::warn!(target: "runtime::stream", "operator command {t} ignored: more than {OPERATOR_SLOTS} in one period");
            }
        });
        if let Err(e) = taken {
            log::warn!(target: "runtime::stream", "operator commands not received: {e}");
        }
    }

    fn emit(&mut self, e: Event) {
        if self.ends.events.enqueue(e).is_err() {
            self.events_dropped += 1;
        }
    }

    /// A trigger for the supervisor during the running motion, if any.
    fn trigger(&mut self, t: Trigger) {
        let during = self.running.as_ref().map(|r| r.motion.cycle);
        self.trigger_for(t, during);
    }

    /// A trigger for the supervisor; its events belong to dig cycle `cycle`
    /// (the motion's that runs, starts or ends), or to the cycle the
    /// trigger names ([`Event::cycle`]).
    fn trigger_for(&mut self, t: Trigger, cycle: Option<u32>) {
        let cycle = t.cycle().or(cycle);
        let out = self.sup.handle(t, self.time_s);
        // A stop after a waiting resume or reset wins: the operator's or an e-stop
        // (also when already stopped), or any transition into a stop.
        if matches!(t, Trigger::OperatorStop | Trigger::EmergencyStop { .. })
            || matches!(out, Outcome::Changed(tr) if tr.to.stopping())
        {
            self.deferred.clear();
        }
        let e = Event::of_outcome(out, t, self.time_s, self.sup.state(), cycle);
        if let (
            Outcome::Changed(tr),
            Trigger::EmergencyStop {
                sender: crate::supervisor::OPERATOR,
            },
        ) = (out, t)
        {
            self.local_estop = tr.to == State::EStop;
        }
        if let Outcome::Changed(tr) = out {
            self.reason = hold_reason(&tr.reason);
            if tr.to == State::Init {
                let now = self.out_now();
                self.watchdog.restart(now.0);
                self.local_estop = false;
            }
        }
        // Fault triggers and e-stop frames repeat while their condition
        // lasts: each is reported once per stay (`noted`).
        let report = match out {
            Outcome::Changed(tr) => {
                self.noted.transition(&tr.reason);
                true
            }
            _ => self.noted.report(&t, self.sup.state()),
        };
        if report {
            self.emit(e);
        }
    }

    fn out_now(&mut self) -> Timestamp {
        self.out.transport_mut().now()
    }

    fn receive(&mut self) {
        self.frame_status = [None; 8];
        loop {
            let r = match self.out.transport_mut().try_recv() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(_) => break,
            };
            let frame = match r.rx {
                Rx::Frame(f) => f,
                Rx::Bus(can_io::BusEvent::BusOff) => {
                    self.trigger(Trigger::BusOff);
                    continue;
                }
                Rx::Bus(_) => continue,
            };
            match self.inbox.receive(&frame, r.at) {
                Ok(Inbound::Message { message, e2e }) => {
                    if let Some(st) = e2e {
                        self.count_stream(message_stream(&message), st);
                    }
                    match message {
                        Message::AxisFeedback(fb) => self.fb.axis_feedback(&fb, r.at),
                        Message::ValveFeedback(vf) => self.fb.valve_feedback(&vf, r.at),
                        Message::EmergencyStop(EmergencyStop { sender, active, .. })
                            if sender != Node::Runtime =>
                        {
                            let addr = self.setup.addresses.of(sender);
                            if active {
                                self.trigger(Trigger::EmergencyStop { sender: addr });
                            } else {
                                self.trigger(Trigger::EStopReleased { sender: addr });
                            }
                        }
                        _ => {}
                    }
                }
                Ok(Inbound::Discarded { instance, e2e }) => {
                    let row = instance_row(instance.kind, instance.node);
                    self.count_stream(row, e2e);
                }
                Err(_) => {} // counted by the inbox
            }
        }
        let now = self.out_now();
        // A stream's frames were counted as they came. The cycle's status is
        // the last frame's unless there was none, or unless a period of
        // unusable frames (CRC errors, old counters) ran into the timeout:
        // only then is it news.
        for s in self.inbox.end_cycle(now).into_iter().flatten() {
            let row = instance_row(s.instance.kind, s.instance.node);
            if row.is_some_and(|r| self.frame_status[r] != Some(s.status)) {
                self.count_stream(row, s.status);
            }
        }
    }

    fn count_stream(&mut self, row: Option<usize>, st: can_io::E2eStatus) {
        let Some(r) = row else { return };
        self.frame_status[r] = Some(st);
        let s = can_io::StreamStatus {
            instance: can_io::Instance {
                kind: if r < 4 {
                    MessageKind::AxisFeedback
                } else {
                    MessageKind::ValveFeedback
                },
                node: Node::Ecu(AXES[r % 4]),
            },
            status: st,
        };
        let errors = self.fb.count_e2e(&s);
        if errors > 0 {
            let now = self.out_now().0;
            self.watchdog.add_e2e_errors(now, errors);
        }
    }

    /// One period's work (see the module doc) at loop time `time_s`; `dt` =
    /// the period, s.
    pub fn period(&mut self, time_s: f64, dt: f64) {
        self.time_s = time_s;
        // What waited for the machine to come to rest first (the oldest),
        // then this period's triggers (see `take_trigger`).
        if !self.settling() {
            for t in core::mem::take(&mut self.deferred) {
                self.trigger(t);
            }
        }
        while let Some(t) = self.ends.control.dequeue() {
            if t == (Trigger::EmergencyStop {
                sender: crate::supervisor::OPERATOR,
            }) {
                self.local_estop = true;
            }
            self.take_trigger(t);
        }
        for t in core::mem::take(&mut self.operator) {
            self.take_trigger(t);
        }
        self.receive();
        // Tracking: the previous setpoint against the feedback now.
        let following = self.sup.state() == State::Active && self.running.is_some();
        self.tracking_error = None;
        let fb_q = self.fb.q();
        if self.fb.all_reported() && self.have_pose {
            let fb_tip = self.dyn_.tip(&fb_q);
            if following {
                let sp = self.dyn_.tip(&self.sp_q);
                if let (Some(a), Some(b)) = (sp, fb_tip) {
                    let e = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2))
                        .sqrt();
                    self.tracking_error = Some(e);
                    if let Some(d) = self.dig.as_mut() {
                        d.record(b[0].hypot(b[1]), b[2], e);
                    }
                }
            }
        }
        let now = self.out_now().0;
        let (triggers, fault) =
            self.watchdog
                .check(self.sup.state(), &self.fb, now, self.tracking_error);
        self.sup.set_fault_active(fault);
        let before = self.sup.state();
        for t in triggers {
            self.trigger(t);
        }
        if before == State::Init && self.sup.state() == State::Ready {
            self.sp_q = fb_q;
            self.sp_qd = [0.0; NJ];
            self.sp_qdd = [0.0; NJ];
            self.have_pose = true;
        }
        self.advance(dt);
        if self.have_pose {
            self.send();
            self.shared.set_pose(&self.sp_q);
        }
        self.shared
            .state
            .store(self.sup.state().code(), Ordering::Release);
    }

    /// Motion logic for the supervisor's current state.
    fn advance(&mut self, dt: f64) {
        let state = self.sup.state();
        if state.stopping() {
            if let Some(r) = self.running.take() {
                // What was dug up to here is gone from the ground all the
                // same: the cycle thread lowers its terrain by it, and the
                // plant (or a real machine's logger) closes its work cycle.
                if let Some(mut d) = self.dig.take() {
                    d.end_s = self.time_s;
                    let (cycle, dug_s) = (r.motion.cycle, d.end_s - d.start_s);
                    if self
                        .out
                        .cycle_marker(can_io::CycleEvent::End, cycle, dug_s)
                        .is_err()
                    {
                        self.send_errors += 1;
                    }
                    self.emit(Event::DigDone(d));
                }
                self.emit(Event::MotionAborted {
                    motion: r.motion.id,
                    cycle: r.motion.cycle,
                    time_s: self.time_s,
                });
                self.last_terrain = Some(r.motion);
            }
            while let Some(m) = self.ends.motions.dequeue() {
                self.emit(Event::MotionAborted {
                    motion: m.id,
                    cycle: m.cycle,
                    time_s: self.time_s,
                });
            }
            if state == State::EStop {
                self.ramp = None;
                self.sp_qd = [0.0; NJ];
                self.sp_qdd = [0.0; NJ];
                return;
            }
            let ramp = self.ramp.get_or_insert(StopRamp::new(
                self.sp_q,
                self.sp_qd,
                self.setup.supervisor.stop_deceleration,
            ));
            self.sp_qdd = ramp.step(dt, &self.limits);
            self.sp_q = ramp.q;
            self.sp_qd = ramp.qd;
            return;
        }
        self.ramp = None;
        if state == State::Ready && self.running.is_none() {
            if let Some(m) = self.ends.motions.dequeue() {
                self.start_motion(m);
            }
        }
        if self.sup.state() != State::Active {
            self.sp_qd = [0.0; NJ];
            self.sp_qdd = [0.0; NJ];
            return;
        }
        let t = self.time_s;
        while let Some(r) = self.running.as_mut() {
            let seg = &r.motion.segments[r.segment];
            let local = t - r.segment_start_s;
            let total = seg.duration();
            if local < total {
                if let Ok((q, qd, qdd)) = seg.sample(local.max(0.0)) {
                    self.sp_q = q;
                    self.sp_qd = qd;
                    self.sp_qdd = qdd;
                }
                break;
            }
            // Segment over: end exactly on its last keypoint, then the next.
            if let Ok((q, _, _)) = seg.sample(total) {
                self.sp_q = q;
            }
            self.sp_qd = [0.0; NJ];
            self.sp_qdd = [0.0; NJ];
            let kind = seg.kind;
            let end_s = r.segment_start_s + total;
            if kind == SegmentKind::Dig {
                // The plant (or a real machine's logger) closes its work cycle.
                let cycle = r.motion.cycle;
                if self
                    .out
                    .cycle_marker(can_io::CycleEvent::End, cycle, total)
                    .is_err()
                {
                    self.send_errors += 1;
                }
                if let Some(mut d) = self.dig.take() {
                    d.end_s = end_s;
                    d.complete = true;
                    self.emit(Event::DigDone(d));
                }
            }
            let r = self.running.as_mut().unwrap_or_else(|| unreachable!());
            r.segment += 1;
            r.segment_start_s = end_s;
            if r.segment < r.motion.segments.len() {
                let (id, cycle, index) = (r.motion.id, r.motion.cycle, r.segment);
                let kind = r.motion.segments[index].kind;
                self.segment_started(id, cycle, index, kind, end_s);
                continue;
            }
            let done = self.running.take().unwrap_or_else(|| unreachable!());
            let cycle = done.motion.cycle;
            self.emit(Event::MotionDone {
                motion: done.motion.id,
                cycle,
                time_s: end_s,
            });
            self.last_terrain = Some(done.motion);
            match self.ends.motions.dequeue() {
                Some(m) => {
                    if !self.continue_with(m, end_s) {
                        break;
                    }
                }
                None => {
                    // Back to Ready because this motion ended: its cycle's.
                    self.trigger_for(Trigger::MotionFinished, Some(cycle));
                    break;
                }
            }
        }
    }

    fn starts_here(&self, m: &Motion) -> bool {
        m.start()
            .is_some_and(|s| (0..NJ).all(|j| (s[j] - self.sp_q[j]).abs() <= START_TOLERANCE))
    }

    fn start_motion(&mut self, m: Motion) {
        if !self.starts_here(&m) {
            self.reject(m);
            return;
        }
        // The motion is not running yet: the start is its cycle's all the same.
        self.trigger_for(Trigger::Start, Some(m.cycle));
        if self.sup.state() == State::Active {
            self.begin(m, self.time_s);
        }
    }

    fn continue_with(&mut self, m: Motion, at: f64) -> bool {
        if !self.starts_here(&m) {
            let cycle = m.cycle;
            self.reject(m);
            self.trigger_for(Trigger::MotionFinished, Some(cycle));
            return false;
        }
        self.begin(m, at);
        true
    }

    fn reject(&mut self, m: Motion) {
        self.emit(Event::MotionAborted {
            motion: m.id,
            cycle: m.cycle,
            time_s: self.time_s,
        });
        self.trigger(Trigger::PlanRejected {
            cycle: m.cycle,
            family: "start pose",
            fallback: false,
        });
    }

    fn begin(&mut self, m: Motion, at: f64) {
        let (id, cycle) = (m.id, m.cycle);
        let kind = m.segments.first().map(|s| s.kind);
        self.running = Some(Running {
            motion: m,
            segment: 0,
            segment_start_s: at,
        });
        if let Some(kind) = kind {
            self.segment_started(id, cycle, 0, kind, at);
        }
    }

    fn segment_started(&mut self, id: u64, cycle: u32, index: usize, kind: SegmentKind, at: f64) {
        if kind == SegmentKind::Dig {
            self.dig = Some(DigRecord::new(id, cycle, at));
            if self
                .out
                .cycle_marker(can_io::CycleEvent::Start, cycle, 0.0)
                .is_err()
            {
                self.send_errors += 1;
            }
        }
        self.emit(Event::SegmentStarted {
            motion: id,
            cycle,
            index,
            kind,
            time_s: at,
        });
    }

    fn send(&mut self) {
        let terrain = self
            .running
            .as_ref()
            .map(|r| &r.motion)
            .or(self.last_terrain.as_ref());
        self.sp_tau = self
            .dyn_
            .torque(terrain, &self.sp_q, &self.sp_qd, &self.sp_qdd);
        let mode = match self.sup.state() {
            State::EStop | State::Init => SetpointMode::Hold,
            _ => SetpointMode::Track,
        };
        let mut sps = self.out.setpoints(&self.sp_q, &self.sp_qd, &self.sp_tau);
        for sp in sps.iter_mut() {
            sp.mode = mode;
            if mode == SetpointMode::Hold {
                sp.velocity = 0.0;
            }
            match self.out.send_message(&Message::Setpoint(*sp)) {
                Ok(()) => self.setpoints_sent += 1,
                Err(_) => self.send_errors += 1,
            }
        }
        self.send_status();
        if self.local_estop {
            self.estop_counter = self.estop_counter.wrapping_add(1);
            let m = Message::EmergencyStop(EmergencyStop {
                sender: Node::Runtime,
                active: true,
                reason: StopReason::Operator,
                counter: self.estop_counter,
            });
            if self.out.send_message(&m).is_err() {
                self.send_errors += 1;
            }
        }
    }

    /// SupervisorStatus on the bus: every `status_every` periods and at once
    /// when the state changed, with the reason of the last transition.
    fn send_status(&mut self) {
        self.periods += 1;
        let state = self.sup.state();
        let due = self
            .periods
            .is_multiple_of(u64::from(self.setup.status_every.max(1)));
        if !due && self.status_sent == Some(state) {
            return;
        }
        let (hold_reason, reason_axis) = if state.stopping() {
            self.reason
        } else {
            (HoldReason::None, None)
        };
        let m = Message::SupervisorStatus(SupervisorStatus {
            state: match state {
                State::Init => NodeState::Init,
                State::Ready => NodeState::Ready,
                State::Active => NodeState::Active,
                State::Hold => NodeState::Hold,
                State::Fault | State::EStop => NodeState::Fault,
            },
            estop_latched: state == State::EStop,
            hold_reason,
            reason_axis,
            speed_scale: if state.stopping() { 0.0 } else { 1.0 },
            counter: self.status_counter,
        });
        match self.out.send_message(&m) {
            Ok(()) => {
                self.status_counter = self.status_counter.wrapping_add(1);
                self.status_sent = Some(state);
            }
            Err(_) => self.send_errors += 1,
        }
    }

    fn publish(&mut self, p: &Ports, period: u64) {
        self.state_seq += 1;
        let now = self.out_now();
        let (_, age) = self.fb.oldest(now);
        let s = StatePayload {
            sequence: self.state_seq,
            time_s: self.time_s,
            supervisor_state: self.sup.state().code(),
            _pad0: [0; 7],
            setpoint_q: self.sp_q,
            setpoint_qd: self.sp_qd,
            setpoint_tau: self.sp_tau,
            feedback_q: self.fb.q(),
            feedback_qd: self.fb.qd(),
            feedback_age_us: age,
            tracking_error: self.tracking_error.unwrap_or(0.0),
        };
        // A full subscriber buffer or a dead subscriber must not stop the loop.
        let _ = p.state.publish(&s);
        if period.is_multiple_of(u64::from(self.setup.status_every)) {
            self.publish_status(p);
        }
    }

    fn publish_status(&mut self, p: &Ports) {
        self.status_seq += 1;
        let (cold_plans, cold) = self.shared.planner.get(PlanKind::Cold);
        let (warm_plans, warm) = self.shared.planner.get(PlanKind::Warm);
        let (retried_plans, retried) = self.shared.planner.get(PlanKind::Retried);
        let s = StatusPayload {
            sequence: self.status_seq,
            cold_plans,
            warm_plans,
            cold_plan_time_us: cold,
            warm_plan_time_us: warm,
            e2e: self.fb.e2e,
            deadline_misses: self.jitter.misses(),
            periods: self.jitter.periods(),
            jitter_histogram: self.jitter.histogram(),
            period_error_p50_us: self.jitter.quantile_us(0.5),
            period_error_p99_us: self.jitter.quantile_us(0.99),
            period_error_max_us: self.jitter.max_us(),
            retried_plans,
            retried_plan_time_us: retried,
        };
        let _ = p.status.publish(&s);
    }
}

/// The feedback streams' E2E receive timeout, µs: the supervisor's
/// feedback timeout, but at most [`can_io::e2e::MAX_TIMEOUT_PERIODS`]
/// periods of the faster feedback stream (`AxisFeedback`, 10 ms: 140 ms).
/// Past that the 4-bit alive counter can wrap within the timeout and a loss
/// of 16 frames pass for none. The fault itself stays the watchdog's, on
/// the feedback's age against `feedback_timeout`; a shorter receive timeout
/// only restarts the stream's sequence after the gap and counts it as a
/// timeout.
pub fn feedback_e2e_timeout_us(sv: &SupervisorSettings) -> u64 {
    let period_ms = MessageKind::AxisFeedback
        .period_ms()
        .min(MessageKind::ValveFeedback.period_ms());
    can_io::e2e::wrap_safe_timeout_us(
        (sv.feedback_timeout * 1e6) as u64,
        u64::from(period_ms) * 1000,
    )
}

const AXES: [can_io::Axis; NJ] = [
    can_io::Axis::Swing,
    can_io::Axis::Boom,
    can_io::Axis::Stick,
    can_io::Axis::Bucket,
];

/// The SupervisorStatus `HoldReason` (and axis) of a transition's trigger.
fn hold_reason(t: &Trigger) -> (HoldReason, Option<can_io::Axis>) {
    match *t {
        Trigger::FeedbackTimeout { axis, .. } | Trigger::StartupTimeout { axis, .. } => {
            (HoldReason::FeedbackTimeout, Some(axis))
        }
        Trigger::E2eErrors { .. } => (HoldReason::E2eError, None),
        Trigger::BusOff => (HoldReason::BusOff, None),
        Trigger::TrackingError { .. } => (HoldReason::TrackingError, None),
        Trigger::OperatorStop => (HoldReason::Operator, None),
        Trigger::EmergencyStop { .. } => (HoldReason::EmergencyStop, None),
        Trigger::PlanRejected { .. } | Trigger::PlannerFailure { .. } => {
            (HoldReason::PlannerNotReady, None)
        }
        // The protocol has no valve-fault reason: the axis says which ECU.
        Trigger::ValveFault { axis, .. } => (HoldReason::None, Some(axis)),
        _ => (HoldReason::None, None),
    }
}

fn instance_row(kind: MessageKind, node: Node) -> Option<usize> {
    match (kind, node) {
        (MessageKind::AxisFeedback, Node::Ecu(a)) => Some(a as usize),
        (MessageKind::ValveFeedback, Node::Ecu(a)) => Some(4 + a as usize),
        _ => None,
    }
}

fn message_stream(m: &Message) -> Option<usize> {
    match m {
        Message::AxisFeedback(f) => Some(f.axis as usize),
        Message::ValveFeedback(f) => Some(4 + f.axis as usize),
        _ => None,
    }
}

#[cfg(test)]
pub(crate) mod tests;
