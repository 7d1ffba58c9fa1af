//! The streaming loop on an in-process bus against scripted valve
//! controllers (fake ECUs that echo the setpoints as feedback, or go silent,
//! corrupt, report fault bits, freeze, or send an e-stop).

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use can_io::transport::inproc::{BusConfig, BusNode, Faults, InProcessBus, NodeId};
use can_io::{
    decode, encode, Addresses, Axis, AxisFeedback, AxisStatus, CanTransport, E2eSender,
    EmergencyStop, Message, Node, Rx, SetpointMode, StopReason, ValveFaults, ValveFeedback,
};
use excavator_config::Config;
use hil_sim::{Plant, PlantSettings};
use planner_core::params::NJ;

use super::handover::{CycleEnd, Event, Handover};
use super::motion::{dwell, joint_move, motion, Motion, Segment, SegmentKind};
use super::{Shared, StreamReport, StreamSetup, Streamer};
use crate::ipc::{e2e, E2E_STREAMS};
use crate::supervisor::{State, Trigger};

const AXES: [Axis; NJ] = [Axis::Swing, Axis::Boom, Axis::Stick, Axis::Bucket];

/// How the fake ECUs behave (changed by the test while the loop runs).
#[derive(Debug, Clone, Default)]
pub(crate) struct Script {
    /// Axis that sends nothing.
    silent: Option<usize>,
    /// Axis that sends no ValveFeedback (its AxisFeedback keeps coming).
    valve_silent: Option<usize>,
    /// (axis, n): the axis's next n `AxisFeedback` frames are lost on the
    /// way (its alive counter still advances); n counts down to 0.
    lose: Option<(usize, u32)>,
    /// Report this position for every axis instead of echoing the setpoint.
    frozen: bool,
    /// Valve fault bits on the stick.
    pub(crate) valve_faults: u8,
    /// Send an active e-stop from the boom ECU.
    estop: bool,
    /// Every ECU repeats the alive counter of its last frame: each frame
    /// arrives intact and is discarded as `Repeated`.
    repeat_counters: bool,
}

/// One received setpoint: (bus time us, counter, mode, position, velocity).
type SeenSetpoint = (u64, u8, SetpointMode, f32, f32);

/// Everything the fake ECUs received.
#[derive(Debug, Default)]
struct Seen {
    /// Per axis.
    setpoints: [Vec<SeenSetpoint>; NJ],
}

struct Fake {
    node: BusNode,
    addrs: Addresses,
    pos: [f32; NJ],
    tx: [E2eSender; 2 * NJ],
    /// The alive counter each stream sent last.
    last_counter: [u8; 2 * NJ],
    script: Arc<Mutex<Script>>,
    seen: Arc<Mutex<Seen>>,
}

impl Fake {
    fn run(mut self, until: Instant, stop: &std::sync::atomic::AtomicBool) {
        let mut k: u64 = 0;
        let mut next = Instant::now();
        let mut estop_counter = 0u8;
        while Instant::now() < until && !stop.load(Ordering::Acquire) {
            self.step(k, &mut estop_counter);
            k += 1;
            next += Duration::from_millis(10);
            if let Some(d) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
    }

    /// Stream `i`'s next alive counter, or its last one again.
    fn counter(&mut self, i: usize, repeat: bool) -> u8 {
        if !repeat {
            self.last_counter[i] = self.tx[i].next_counter();
        }
        self.last_counter[i]
    }

    /// One 10 ms step `k` of the ECUs: take the setpoints received, send
    /// the axis feedback (and the valve feedback every second step).
    fn step(&mut self, k: u64, estop_counter: &mut u8) {
        while let Ok(Some(r)) = self.node.try_recv() {
            if let Rx::Frame(f) = r.rx {
                if let Ok(Message::Setpoint(sp)) = decode(&f, &self.addrs) {
                    let j = sp.axis as usize;
                    let sc = self.script.lock().unwrap().clone();
                    if !sc.frozen {
                        self.pos[j] = sp.position;
                    }
                    self.seen.lock().unwrap().setpoints[j].push((
                        r.at.0,
                        sp.counter,
                        sp.mode,
                        sp.position,
                        sp.velocity,
                    ));
                }
            }
        }
        let sc = self.script.lock().unwrap().clone();
        for j in 0..NJ {
            if sc.silent == Some(j) {
                continue;
            }
            let counter = self.counter(j, sc.repeat_counters);
            if let Some((axis, n @ 1..)) = sc.lose {
                if axis == j {
                    self.script.lock().unwrap().lose = Some((axis, n - 1));
                    continue;
                }
            }
            let fb = Message::AxisFeedback(AxisFeedback {
                axis: AXES[j],
                counter,
                mode: SetpointMode::Track,
                position: self.pos[j],
                velocity: 0.0,
                status: AxisStatus::EMPTY,
            });
            let _ = self.node.send(&encode(&fb, &self.addrs).unwrap());
            if k.is_multiple_of(2) && sc.valve_silent != Some(j) {
                let vf = Message::ValveFeedback(ValveFeedback {
                    axis: AXES[j],
                    counter: self.counter(NJ + j, sc.repeat_counters),
                    pressure_a: 5e6,
                    pressure_b: 5e6,
                    spool: 0.0,
                    faults: if j == 2 {
                        ValveFaults::from_bits(sc.valve_faults)
                    } else {
                        ValveFaults::EMPTY
                    },
                });
                let _ = self.node.send(&encode(&vf, &self.addrs).unwrap());
            }
        }
        if sc.estop {
            *estop_counter = estop_counter.wrapping_add(1);
            let m = Message::EmergencyStop(EmergencyStop {
                sender: Node::Ecu(Axis::Boom),
                active: true,
                reason: StopReason::Operator,
                counter: *estop_counter,
            });
            let _ = self.node.send(&encode(&m, &self.addrs).unwrap());
        }
    }
}

pub(crate) struct Env {
    setup: StreamSetup,
    q0: [f64; NJ],
    pos0: [f32; NJ],
}

/// The shipped configuration on `exp3_soft_soil`, the ECUs at its first
/// keypoint (also the cycle loop's tests, `crate::cycle::tests`).
pub(crate) fn env() -> Env {
    let cfg = Config::load_default().unwrap();
    let rt = cfg.runtime().unwrap();
    let sc = cfg.scenario("exp3_soft_soil").unwrap();
    let q0 = sc.params.initial_keypoints[0];
    let plant = Plant::new(
        &cfg.machine,
        sc.params.soil,
        &sc.params.terrain,
        q0,
        PlantSettings::default(),
    )
    .unwrap();
    let acts = *plant.actuators();
    let pos0 = core::array::from_fn(|j| {
        if j == 0 {
            q0[0] as f32
        } else {
            acts[j].displacement(q0[j]).s as f32
        }
    });
    Env {
        setup: StreamSetup {
            period_ns: 10_000_000,
            status_every: 10,
            realtime_priority: 0,
            lock_memory: false,
            supervisor: rt.supervisor.clone(),
            addresses: Addresses::DEFAULT,
            machine: cfg.machine,
            soil: sc.params.soil,
            actuators: acts,
            ranges: *plant.ranges(),
            ipc: None,
            max_periods: None,
        },
        q0,
        pos0,
    }
}

/// [`env`] publishing on iceoryx2 under services of this process and `tag`
/// (concurrent tests never share them), and their names.
fn env_with_ipc(tag: &str) -> (Env, crate::ipc::ServiceNames) {
    let mut e = env();
    let names = crate::ipc::ServiceNames::with_prefix(&format!(
        "excavator-test-{}-{tag}",
        std::process::id()
    ));
    e.setup.ipc = Some(names.clone());
    (e, names)
}

/// What a test's driver gets.
pub(crate) struct Ctx<'c, 'q> {
    pub(crate) cycle: &'c mut CycleEnd<'q>,
    pub(crate) shared: &'c Shared,
    pub(crate) script: &'c Mutex<Script>,
    bus: &'c InProcessBus,
    runtime: NodeId,
    ecus: NodeId,
    log: &'c mut Vec<Event>,
}

pub(crate) struct Outcome<R> {
    report: StreamReport,
    seen: Seen,
    events: Vec<Event>,
    pub(crate) result: R,
}

/// Runs the loop and the fake ECUs; `drive` gets the cycle end, the shared
/// state, the script and the bus, and returns when the test is done.
pub(crate) fn run_loop<R>(env: &Env, drive: impl FnOnce(Ctx<'_, '_>) -> R) -> Outcome<R> {
    let bus = InProcessBus::new(BusConfig::default());
    let mut rt_node = bus.connect("runtime");
    let fake_node = bus.connect("ecus");
    let (runtime, ecus) = (rt_node.id(), fake_node.id());
    let shared = Arc::new(Shared::default());
    let script = Arc::new(Mutex::new(Script::default()));
    let seen = Arc::new(Mutex::new(Seen::default()));
    let fake_stop = std::sync::atomic::AtomicBool::new(false);
    let mut handover = Handover::new();
    let (mut cycle, stream) = handover.split();
    // The loop borrows the node: frames still in arbitration when it ends
    // are delivered (a dropped node's pending frames are discarded).
    let streamer =
        Streamer::new(env.setup.clone(), &mut rt_node, stream, Arc::clone(&shared)).unwrap();
    let fake = Fake {
        node: fake_node,
        addrs: Addresses::DEFAULT,
        pos: env.pos0,
        tx: Default::default(),
        last_counter: [0; 2 * NJ],
        script: Arc::clone(&script),
        seen: Arc::clone(&seen),
    };
    let mut events = Vec::new();
    let (report, result) = std::thread::scope(|s| {
        let h = s.spawn(|| streamer.run().unwrap());
        let f = s.spawn(|| fake.run(Instant::now() + Duration::from_secs(60), &fake_stop));
        // A failing assertion in `drive` must still stop the threads.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            drive(Ctx {
                cycle: &mut cycle,
                shared: &shared,
                script: &script,
                bus: &bus,
                runtime,
                ecus,
                log: &mut events,
            })
        }));
        shared.stop.store(true, Ordering::Release);
        let report = h.join();
        // Let the fake ECUs read the last frames.
        std::thread::sleep(Duration::from_millis(50));
        fake_stop.store(true, Ordering::Release);
        let result = result.unwrap_or_else(|p| std::panic::resume_unwind(p));
        let report = report.unwrap();
        f.join().unwrap();
        (report, result)
    });
    while let Some(e) = cycle.events.dequeue() {
        events.push(e);
    }
    let seen = std::mem::take(&mut *seen.lock().unwrap());
    Outcome {
        report,
        seen,
        events,
        result,
    }
}

/// Drains events into `log` until `pred` matches one or `timeout` passes.
fn wait_event(
    cycle: &mut CycleEnd<'_>,
    log: &mut Vec<Event>,
    timeout: Duration,
    pred: impl Fn(&Event) -> bool,
) -> Option<Event> {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        while let Some(e) = cycle.events.dequeue() {
            log.push(e);
            if pred(&e) {
                return Some(e);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    None
}

fn wait_state(shared: &Shared, s: State, timeout: Duration) -> bool {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if shared.state.load(Ordering::Acquire) == s.code() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    false
}

fn transitions(events: &[Event]) -> Vec<(State, State)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Transition { transition: t, .. } => Some((t.from, t.to)),
            _ => None,
        })
        .collect()
}

fn simple_motion(
    env: &Env,
    id: u64,
    from: [f64; NJ],
    to: [f64; NJ],
    terrain: &[[f64; 2]],
) -> Motion {
    let limits = env.setup.machine.limits();
    let linkage = planner_core::linkage::Linkage::new(&env.setup.machine.hydraulics);
    let t = planner_core::terrain::DefaultTerrain::new(terrain).unwrap();
    motion(
        id,
        id as u32,
        t,
        [
            Segment::forward(
                SegmentKind::ToDump,
                joint_move(&from, &to, &limits, &linkage, 0.5).unwrap(),
            ),
            Segment::forward(SegmentKind::Dwell, dwell(&to, 0.05).unwrap()),
        ],
    )
    .unwrap()
}

const FLAT: [[f64; 2]; 2] = [[3.0, 0.0], [12.0, 0.0]];

#[test]
fn streams_one_setpoint_per_axis_per_period_with_monotonic_alive_counters() {
    let mut e = env();
    e.setup.max_periods = Some(60);
    let out = run_loop(&e, |c| {
        // The loop stops itself after 60 periods.
        while c.shared.state.load(Ordering::Acquire) == State::Init.code() {
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(800));
    });
    let r = &out.report;
    assert_eq!(r.periods, 60);
    assert_eq!(r.send_errors, 0);
    assert_eq!(r.final_state, State::Ready);
    // Setpoints start with the period of the self test, then one per period.
    let per_axis = r.setpoints_sent / NJ as u64;
    assert_eq!(r.setpoints_sent % NJ as u64, 0);
    assert!(
        per_axis >= 50,
        "streaming started late: {per_axis} of 60 periods"
    );
    std::thread::sleep(Duration::from_millis(20));
    for j in 0..NJ {
        let s = &out.seen.setpoints[j];
        assert_eq!(s.len() as u64, per_axis, "axis {j}");
        for w in s.windows(2) {
            assert_eq!(
                w[1].1,
                (w[0].1 + 1) % 16,
                "axis {j}: alive counter {} -> {}",
                w[0].1,
                w[1].1
            );
            assert!(w[1].0 >= w[0].0, "receive times not monotonic");
        }
        // Holding the measured pose: position = the reported feedback.
        assert!(s
            .iter()
            .all(|x| (x.3 - e.pos0[j]).abs() < 1e-3 && x.2 == SetpointMode::Track));
    }
    assert_eq!(
        transitions(&out.events),
        vec![(State::Init, State::Ready)],
        "{:?}",
        out.events
    );
}

#[test]
fn plans_handed_over_while_a_replan_runs_execute_in_order_without_gaps() {
    let e = env();
    let a = e.q0;
    let mut b = a;
    b[0] += 0.15;
    b[3] += 0.1;
    let n_motions = 6u64;
    let out = run_loop(&e, |c| {
        let (cycle, shared, log) = (c.cycle, c.shared, c.log);
        assert!(wait_state(shared, State::Ready, Duration::from_secs(2)));
        // The "replan": the checker on the scenario's initial plan (a test
        // workload of planner size) runs between hand-overs, concurrently
        // with the streaming of the previous motion.
        let cfg = Config::load_default().unwrap();
        let sc = cfg.scenario("exp3_soft_soil").unwrap();
        let model = planner_core::model::Model::new(&cfg.machine).unwrap();
        let mut data = planner_core::model::Data::new(&model);
        let kp = sc.params.initial_keypoints.clone();
        let iv = vec![1.0; kp.len() - 1];
        let settings = planner_core::checker::CheckSettings::new(
            planner_core::trajectory::InterpolationMode::Paper,
            50,
        );
        let mut checks = 0;
        for id in 1..=n_motions {
            let (from, to) = if id % 2 == 1 { (a, b) } else { (b, a) };
            while cycle
                .motions
                .enqueue(simple_motion(&e, id, from, to, &FLAT))
                .is_err()
            {
                std::thread::sleep(Duration::from_millis(1));
            }
            // Replan k+1 while motion k streams.
            let r =
                planner_core::checker::check(&model, &mut data, &sc.params, &kp, &iv, &settings)
                    .unwrap();
            assert!(r.feasible());
            checks += 1;
            // Hand the next one over only when this one has started.
            assert!(
                wait_event(cycle, log, Duration::from_secs(5), |ev| matches!(ev, Event::SegmentStarted { motion, index: 0, .. } if *motion == id)).is_some(),
                "motion {id} never started"
            );
        }
        assert!(wait_event(
            cycle,
            log,
            Duration::from_secs(10),
            |ev| matches!(ev, Event::MotionDone { motion, .. } if *motion == n_motions)
        )
        .is_some());
        assert!(wait_state(shared, State::Ready, Duration::from_secs(1)));
        checks
    });
    assert_eq!(out.result, n_motions as usize);
    let done: Vec<u64> = out
        .events
        .iter()
        .filter_map(|e| match e {
            Event::MotionDone { motion, .. } => Some(*motion),
            _ => None,
        })
        .collect();
    assert_eq!(done, (1..=n_motions).collect::<Vec<_>>());
    assert!(!out
        .events
        .iter()
        .any(|e| matches!(e, Event::MotionAborted { .. })));
    // Seamless: each motion starts in the period its predecessor ended (or
    // the machine waited at rest, Active -> Ready -> Active); setpoints never jump.
    // Swing: the commanded rate stays within half its limit, and each step
    // is what that rate covers in the time between the frames.
    let s = &out.seen.setpoints[0];
    let v_max = 0.5 * 0.785;
    assert!(s.iter().all(|x| f64::from(x.4.abs()) <= v_max * 1.001));
    for w in s.windows(2) {
        let dt = (w[1].0 - w[0].0).max(10_000) as f64 * 1e-6;
        let step = f64::from((w[1].3 - w[0].3).abs());
        assert!(
            step <= v_max * dt * 1.2 + 1e-5,
            "swing jumps {step} rad in {dt} s"
        );
    }
    for j in 1..NJ {
        let s = &out.seen.setpoints[j];
        let max_step = s
            .windows(2)
            .map(|w| (w[1].3 - w[0].3).abs())
            .fold(0.0, f32::max);
        assert!(max_step <= 0.02, "axis {j}: setpoint step {max_step} m");
    }
    let tr = transitions(&out.events);
    assert_eq!(tr.first(), Some(&(State::Init, State::Ready)));
    assert!(
        tr.iter().all(|t| matches!(
            t,
            (State::Init, State::Ready)
                | (State::Ready, State::Active)
                | (State::Active, State::Ready)
        )),
        "{tr:?}"
    );
}

/// Starts a long motion, applies `fault` once it runs, and returns the
/// outcome; the loop must reach `expect`.
fn fault_during_motion(expect: State, fault: impl FnOnce(&mut Ctx<'_, '_>)) -> Outcome<()> {
    let e = env();
    let a = e.q0;
    let mut b = a;
    b[0] += 1.0;
    let m = simple_motion(&e, 1, a, b, &FLAT);
    run_loop(&e, move |mut c| {
        assert!(wait_state(c.shared, State::Ready, Duration::from_secs(2)));
        assert!(c.cycle.motions.enqueue(m).is_ok());
        assert!(wait_state(c.shared, State::Active, Duration::from_secs(1)));
        std::thread::sleep(Duration::from_millis(1500));
        fault(&mut c);
        if !wait_state(c.shared, expect, Duration::from_secs(2)) {
            while let Some(e) = c.cycle.events.dequeue() {
                c.log.push(e);
            }
            panic!("state {} not reached; events {:?}", expect.name(), c.log);
        }
        // Let the controlled stop finish.
        std::thread::sleep(Duration::from_millis(700));
    })
}

fn assert_controlled_stop(out: &Outcome<()>, decel: f64) {
    // Swing setpoint velocity: it was moving, then decreases monotonically to 0
    // at no more than the configured deceleration (per 10 ms period).
    let s = &out.seen.setpoints[0];
    let moving = s
        .iter()
        .position(|x| x.4.abs() > 0.05)
        .expect("never moved");
    let peak = s[moving..].iter().map(|x| x.4.abs()).fold(0.0, f32::max);
    let last = s.last().unwrap();
    assert_eq!(last.4, 0.0, "not stopped at the end");
    let after_peak = s.iter().rposition(|x| x.4.abs() >= peak * 0.999).unwrap();
    for w in s[after_peak..].windows(2) {
        let dv = (w[0].4.abs() - w[1].4.abs()) as f64;
        assert!(
            dv >= -1e-4,
            "speed grew while stopping: {} -> {}",
            w[0].4,
            w[1].4
        );
        assert!(
            dv <= decel * 0.01 * 1.05 + 1e-4,
            "decelerated faster than {decel}: {dv}"
        );
    }
    assert!(out
        .events
        .iter()
        .any(|e| matches!(e, Event::MotionAborted { motion: 1, .. })));
}

fn reason_of(out: &Outcome<()>, to: State) -> Trigger {
    out.events
        .iter()
        .find_map(|e| match e {
            Event::Transition { transition: t, .. } if t.to == to => Some(t.reason),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no transition to {}: {:?}", to.name(), out.events))
}

#[test]
fn feedback_timeout_faults_with_a_controlled_stop() {
    let out = fault_during_motion(State::Fault, |c| c.script.lock().unwrap().silent = Some(2));
    assert!(matches!(
        reason_of(&out, State::Fault),
        Trigger::FeedbackTimeout {
            axis: Axis::Stick,
            ..
        }
    ));
    assert_controlled_stop(&out, 1.0);
}

/// An ECU whose ValveFeedback stops while its AxisFeedback keeps coming
/// faults the machine: its fault bits would otherwise be the last ones it
/// sent, for good.
#[test]
fn a_valve_feedback_that_stops_faults_with_a_controlled_stop() {
    let out = fault_during_motion(State::Fault, |c| {
        c.script.lock().unwrap().valve_silent = Some(3);
    });
    match reason_of(&out, State::Fault) {
        Trigger::FeedbackTimeout {
            axis: Axis::Bucket,
            stream: can_io::MessageKind::ValveFeedback,
            age_s,
        } => assert!((0.2..0.25).contains(&age_s), "{age_s} s"),
        t => panic!("{t}"),
    }
    assert_controlled_stop(&out, 1.0);
}

#[test]
fn e2e_errors_over_the_threshold_fault() {
    let out = fault_during_motion(State::Fault, |c| {
        // Corrupt every frame the ECUs send: CRC errors on every stream.
        c.bus.set_faults(
            c.ecus,
            Faults {
                corrupt_rate: 1.0,
                ..Faults::default()
            },
        );
    });
    assert!(matches!(
        reason_of(&out, State::Fault),
        Trigger::E2eErrors { .. } | Trigger::FeedbackTimeout { .. }
    ));
    let first_fault = out.events.iter().find_map(|e| match e {
        Event::Transition { transition: t, .. } if t.to == State::Fault => Some(t.reason),
        _ => None,
    });
    // CRC errors arrive every period, the timeout only after 50 ms: E2E wins.
    assert!(
        matches!(
            first_fault,
            Some(Trigger::E2eErrors {
                count: 5..,
                limit: 5
            })
        ),
        "{first_fault:?}"
    );
    assert_controlled_stop(&out, 1.0);
}

#[test]
fn a_stream_of_discarded_frames_is_counted_as_timed_out_in_the_status() {
    // Every frame arrives and is discarded (a repeated alive counter). Once
    // the feedback timeout has passed, the receivers judge each such frame
    // `Timeout`, and the published counters must say so, although no cycle
    // is silent.
    let (e, names) = env_with_ipc("stream-repeat-timeouts");
    let timeouts = std::cell::Cell::new(0u64);
    run_loop(&e, |c| {
        let ipc = crate::ipc::Ipc::with_names(names.clone()).unwrap();
        let status = ipc.status_subscriber().unwrap();
        assert!(wait_state(c.shared, State::Ready, Duration::from_secs(2)));
        c.script.lock().unwrap().repeat_counters = true;
        assert!(wait_state(c.shared, State::Fault, Duration::from_secs(2)));
        // Well past the feedback timeout, and several status periods.
        std::thread::sleep(Duration::from_millis(500));
        let s = status.receive().unwrap().expect("a status sample");
        let p = &*s;
        timeouts.set((0..E2E_STREAMS).map(|r| p.e2e[r][e2e::TIMEOUT]).sum());
        assert!(
            (0..E2E_STREAMS).all(|r| p.e2e[r][e2e::REPEATED] > 0),
            "{:?}",
            p.e2e
        );
    });
    assert!(timeouts.get() > 0, "no timeout counted");
}

#[test]
fn a_stream_of_corrupt_frames_is_counted_as_timed_out_in_the_status() {
    // Every ECU frame arrives with a flipped bit, so every check is a CRC
    // error and no frame is ever accepted. Past the feedback timeout each
    // cycle's end judges the streams `Timeout`: the published TIMEOUT
    // column must say so, although a frame came in every cycle (the
    // cycle's CRC error is counted, and the timeout must be too).
    let (e, names) = env_with_ipc("stream-crc-timeouts");
    let got = std::cell::Cell::new([0u64; 2]);
    run_loop(&e, |c| {
        let ipc = crate::ipc::Ipc::with_names(names.clone()).unwrap();
        let status = ipc.status_subscriber().unwrap();
        assert!(wait_state(c.shared, State::Ready, Duration::from_secs(2)));
        c.bus.set_faults(
            c.ecus,
            Faults {
                corrupt_rate: 1.0,
                ..Faults::default()
            },
        );
        assert!(wait_state(c.shared, State::Fault, Duration::from_secs(2)));
        // Well past the feedback timeout, and several status periods.
        std::thread::sleep(Duration::from_millis(500));
        let s = status.receive().unwrap().expect("a status sample");
        let p = &*s;
        got.set([
            (0..E2E_STREAMS).map(|r| p.e2e[r][e2e::TIMEOUT]).sum(),
            (0..E2E_STREAMS).map(|r| p.e2e[r][e2e::CRC_ERROR]).sum(),
        ]);
    });
    let [timeouts, crc] = got.get();
    assert!(crc > 0, "no CRC error counted");
    // Past its timeout every period of a stream is a Timeout, whether a
    // corrupt frame came in it or none did. Only the CRC errors before the
    // timeouts come without one: 10 per AxisFeedback stream (100 ms at 100
    // Hz) and 10 per ValveFeedback stream (200 ms at 50 Hz), 80 in all,
    // and 8 x 15 leaves slack. Counting only the frameless periods (the
    // defect) gave 80 timeouts for 288 CRC errors.
    assert!(
        timeouts + 8 * 15 >= crc,
        "{timeouts} timeouts counted for {crc} CRC errors"
    );
}

#[test]
fn twenty_lost_feedback_frames_under_a_long_feedback_timeout_count_as_a_timeout() {
    // The VM's HIL configuration waits 300 ms for feedback before it faults:
    // 30 periods of AxisFeedback, past the wrap of its 4-bit alive counter.
    // The E2E receiver must still restart the stream after the gap (at 140
    // ms), or 20 lost frames pass for 4 and 16 for none.
    let (mut e, names) = env_with_ipc("stream-long-gap");
    e.setup.supervisor.feedback_timeout = 0.3;
    let got = std::cell::Cell::new([0u64; 2]);
    run_loop(&e, |c| {
        let ipc = crate::ipc::Ipc::with_names(names.clone()).unwrap();
        let status = ipc.status_subscriber().unwrap();
        assert!(wait_state(c.shared, State::Ready, Duration::from_secs(2)));
        c.script.lock().unwrap().lose = Some((2, 20));
        let until = Instant::now() + Duration::from_secs(2);
        while c.script.lock().unwrap().lose != Some((2, 0)) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(
            c.script.lock().unwrap().lose,
            Some((2, 0)),
            "frames not lost"
        );
        // A few status periods (100 ms) after the gap.
        std::thread::sleep(Duration::from_millis(300));
        assert!(
            c.shared.state.load(Ordering::Acquire) == State::Ready.code(),
            "a 210 ms gap under a 300 ms feedback timeout faulted"
        );
        let s = status.receive().unwrap().expect("a status sample");
        got.set([s.e2e[2][e2e::TIMEOUT], s.e2e[2][e2e::LOST]]);
    });
    let [timeouts, lost] = got.get();
    assert!(
        timeouts >= 1,
        "stick AxisFeedback: no timeout counted, {lost} lost"
    );
}

#[test]
fn bus_off_faults() {
    let out = fault_during_motion(State::Fault, |c| c.bus.set_bus_off(c.runtime, true));
    assert_eq!(reason_of(&out, State::Fault), Trigger::BusOff);
    assert!(out
        .events
        .iter()
        .any(|e| matches!(e, Event::MotionAborted { motion: 1, .. })));
}

#[test]
fn valve_fault_bits_fault() {
    let out = fault_during_motion(State::Fault, |c| {
        c.script.lock().unwrap().valve_faults = ValveFaults::SPOOL.bits()
    });
    assert!(
        matches!(reason_of(&out, State::Fault), Trigger::ValveFault { axis: Axis::Stick, bits } if bits & ValveFaults::SPOOL.bits() != 0)
    );
    assert_controlled_stop(&out, 1.0);
}

#[test]
fn tracking_error_holds() {
    let out = fault_during_motion(State::Hold, |c| c.script.lock().unwrap().frozen = true);
    assert!(matches!(
        reason_of(&out, State::Hold),
        Trigger::TrackingError { .. }
    ));
    assert_controlled_stop(&out, 1.0);
}

#[test]
fn emergency_stop_frame_stops_at_once_in_hold_mode() {
    let out = fault_during_motion(State::EStop, |c| c.script.lock().unwrap().estop = true);
    assert!(matches!(
        reason_of(&out, State::EStop),
        Trigger::EmergencyStop { sender: 0x22 }
    ));
    let s = &out.seen.setpoints[1];
    assert_eq!(s.last().unwrap().2, SetpointMode::Hold);
    assert!(out
        .events
        .iter()
        .any(|e| matches!(e, Event::MotionAborted { motion: 1, .. })));
}

#[test]
fn planner_failure_and_rejected_plan_without_fallback_hold() {
    for t in [
        Trigger::PlannerFailure {
            cycle: 2,
            reason: "infeasible",
            fallback: false,
        },
        Trigger::PlanRejected {
            cycle: 2,
            family: "torque",
            fallback: false,
        },
    ] {
        let out = fault_during_motion(State::Hold, |c| assert!(c.cycle.control.enqueue(t).is_ok()));
        assert_eq!(reason_of(&out, State::Hold), t);
        assert_controlled_stop(&out, 1.0);
    }
}

#[test]
fn operator_stop_then_resume_then_new_motion() {
    let e = env();
    let a = e.q0;
    let mut b = a;
    b[0] += 1.0;
    let m = simple_motion(&e, 1, a, b, &FLAT);
    let m2_of = |here| simple_motion(&e, 2, here, a, &FLAT);
    let out = run_loop(&e, |c| {
        let (cycle, shared) = (c.cycle, c.shared);
        assert!(wait_state(shared, State::Ready, Duration::from_secs(2)));
        assert!(cycle.motions.enqueue(m).is_ok());
        assert!(wait_state(shared, State::Active, Duration::from_secs(1)));
        std::thread::sleep(Duration::from_millis(500));
        assert!(cycle.control.enqueue(Trigger::OperatorStop).is_ok());
        assert!(wait_state(shared, State::Hold, Duration::from_secs(1)));
        std::thread::sleep(Duration::from_millis(800));
        assert!(cycle.control.enqueue(Trigger::Resume).is_ok());
        assert!(wait_state(shared, State::Ready, Duration::from_secs(1)));
        // A new motion from where the stop left the machine.
        let here = shared.pose().unwrap();
        let m2 = m2_of(here);
        assert!(cycle.motions.enqueue(m2).is_ok());
        assert!(wait_state(shared, State::Active, Duration::from_secs(1)));
        assert!(wait_state(shared, State::Ready, Duration::from_secs(8)));
    });
    assert_eq!(
        transitions(&out.events),
        vec![
            (State::Init, State::Ready),
            (State::Ready, State::Active),
            (State::Active, State::Hold),
            (State::Hold, State::Ready),
            (State::Ready, State::Active),
            (State::Active, State::Ready),
        ]
    );
}

#[test]
fn operator_commands_over_iceoryx2_a_resume_waits_for_the_stop_to_end_and_a_cut_dig_is_reported() {
    let (e, names) = env_with_ipc("stream-operator");
    let a = e.q0;
    let mut b = a;
    b[0] += 1.0;
    // The swing move labelled as a dig: the stop cuts a dig short.
    let mut m = simple_motion(&e, 1, a, b, &FLAT);
    m.segments[0].kind = SegmentKind::Dig;
    let out = run_loop(&e, |c| {
        let ipc = crate::ipc::Ipc::with_names(names.clone()).unwrap();
        let commands = ipc.command_publisher().unwrap();
        let send = |sequence, command| {
            let p = crate::ipc::CommandPayload {
                sequence,
                command,
                sender_pid: 1,
            };
            assert_eq!(
                commands.publish(&p).unwrap(),
                1,
                "the streaming thread listens"
            );
        };
        assert!(wait_state(c.shared, State::Ready, Duration::from_secs(2)));
        assert!(c.cycle.motions.enqueue(m).is_ok());
        assert!(wait_state(c.shared, State::Active, Duration::from_secs(1)));
        std::thread::sleep(Duration::from_millis(1500));
        send(1, crate::ipc::operator::STOP);
        assert!(wait_state(c.shared, State::Hold, Duration::from_secs(1)));
        // At once, while the swing still decelerates.
        send(2, crate::ipc::operator::RESUME);
        assert!(wait_state(c.shared, State::Ready, Duration::from_secs(3)));
        std::thread::sleep(Duration::from_millis(100));
    });
    // Resuming mid-ramp would have dropped the swing speed to 0 at once.
    assert_controlled_stop(&out, 1.0);
    assert_eq!(
        transitions(&out.events),
        vec![
            (State::Init, State::Ready),
            (State::Ready, State::Active),
            (State::Active, State::Hold),
            (State::Hold, State::Ready),
        ]
    );
    let cut: Vec<_> = out
        .events
        .iter()
        .filter_map(|e| match e {
            Event::DigDone(d) => Some((d.motion, d.complete, d.end_s > d.start_s)),
            _ => None,
        })
        .collect();
    assert_eq!(
        cut,
        vec![(1, false, true)],
        "the dig up to the stop, marked cut short"
    );
    assert_eq!(
        (out.report.commands_received, out.report.commands_ignored),
        (2, 0)
    );
}

#[test]
fn a_motion_that_does_not_start_at_the_current_pose_is_rejected() {
    let e = env();
    let mut far = e.q0;
    far[0] += 0.5;
    let mut farther = far;
    farther[0] += 0.2;
    let m = simple_motion(&e, 7, far, farther, &FLAT);
    let out = run_loop(&e, move |c| {
        assert!(wait_state(c.shared, State::Ready, Duration::from_secs(2)));
        assert!(c.cycle.motions.enqueue(m).is_ok());
        assert!(wait_state(c.shared, State::Hold, Duration::from_secs(1)));
    });
    assert!(matches!(
        reason_of(&out, State::Hold),
        Trigger::PlanRejected {
            family: "start pose",
            fallback: false,
            ..
        }
    ));
}

#[test]
fn the_streaming_path_does_not_allocate() {
    let e = env();
    let bus = InProcessBus::new(BusConfig::default());
    let mut rt_node = bus.connect("runtime");
    let fake_node = bus.connect("ecus");
    let shared = Arc::new(Shared::default());
    let fake = Fake {
        node: fake_node,
        addrs: Addresses::DEFAULT,
        pos: e.pos0,
        tx: Default::default(),
        last_counter: [0; 2 * NJ],
        script: Arc::new(Mutex::new(Script::default())),
        seen: Arc::new(Mutex::new(Seen::default())),
    };
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut handover = Handover::new();
    let (mut cycle, stream) = handover.split();
    let mut s = Streamer::new(e.setup.clone(), &mut rt_node, stream, Arc::clone(&shared)).unwrap();
    // A motion with a dig segment: dig record, cycle markers, events.
    let limits = e.setup.machine.limits();
    let linkage = planner_core::linkage::Linkage::new(&e.setup.machine.hydraulics);
    let mut b = e.q0;
    b[3] -= 0.3;
    let m = motion(
        1,
        0,
        planner_core::terrain::DefaultTerrain::new(&FLAT).unwrap(),
        [
            Segment::forward(
                SegmentKind::Dig,
                joint_move(&e.q0, &b, &limits, &linkage, 0.5).unwrap(),
            ),
            Segment::forward(SegmentKind::Dwell, dwell(&b, 0.2).unwrap()),
        ],
    )
    .unwrap();
    let dt = 0.01;
    let (allocs, state_after) = std::thread::scope(|sc| {
        sc.spawn(|| fake.run(Instant::now() + Duration::from_secs(30), &stop));
        let start = Instant::now();
        let mut k = 0u64;
        let tick = |s: &mut Streamer<'_, &mut BusNode>, k: &mut u64| {
            *k += 1;
            let due = start + Duration::from_millis(10 * *k);
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
            s.period(start.elapsed().as_secs_f64(), dt);
        };
        // Warm-up: self test, buffers at their working size.
        for _ in 0..40 {
            tick(&mut s, &mut k);
        }
        assert_eq!(shared.state.load(Ordering::Acquire), State::Ready.code());
        assert!(cycle.motions.enqueue(m).is_ok());
        let before = crate::alloc_count::count();
        // Motion start, dig, dig end, dwell, motion end, back to Ready.
        for _ in 0..250 {
            tick(&mut s, &mut k);
        }
        let allocs = crate::alloc_count::count() - before;
        stop.store(true, Ordering::Release);
        (allocs, shared.state.load(Ordering::Acquire))
    });
    let mut events = Vec::new();
    while let Some(ev) = cycle.events.dequeue() {
        events.push(ev);
    }
    assert!(
        events
            .iter()
            .any(|e| matches!(e, Event::DigDone(d) if d.complete)),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| matches!(e, Event::MotionDone { motion: 1, .. })),
        "{events:?}"
    );
    assert_eq!(state_after, State::Ready.code());
    assert_eq!(
        allocs, 0,
        "the streaming thread allocated {allocs} times over 250 periods"
    );
}

/// The loop driven period by period from the test's thread on a bus with a
/// simulated clock, the fake ECUs stepped in between: deterministic, and
/// every period's setpoint can be read from the streamer itself.
struct Sim<'q> {
    bus: InProcessBus,
    s: Streamer<'q, BusNode>,
    fake: Fake,
    cycle: CycleEnd<'q>,
    script: Arc<Mutex<Script>>,
    log: Vec<Event>,
    k: u64,
    estop_counter: u8,
    time_s: f64,
}

impl Sim<'_> {
    /// One 10 ms period: the ECUs answer the last setpoints, their frames
    /// cross the bus, the loop runs its period, its frames cross the bus.
    fn tick(&mut self) {
        self.fake.step(self.k, &mut self.estop_counter);
        self.k += 1;
        self.bus.advance(5_000);
        self.s.period(self.time_s, 0.01);
        self.bus.advance(5_000);
        self.time_s += 0.01;
        while let Some(e) = self.cycle.events.dequeue() {
            self.log.push(e);
        }
    }

    fn state(&self) -> State {
        self.s.sup.state()
    }

    /// Ticks until `pred` holds, at most `periods` times.
    fn until(&mut self, periods: usize, what: &str, pred: impl Fn(&Self) -> bool) {
        for _ in 0..periods {
            if pred(self) {
                return;
            }
            self.tick();
        }
        assert!(
            pred(self),
            "{what}: not within {periods} periods; state {}, events {:?}",
            self.state().name(),
            self.log
        );
    }

    /// One period of a controlled stop: the swing's setpoint speed may only
    /// fall, by at most `decel` rad/s^2. Returns the speed after it.
    fn tick_stopping(&mut self, decel: f64) -> f64 {
        let prev = self.s.sp_qd[0].abs();
        self.tick();
        let v = self.s.sp_qd[0].abs();
        assert!(
            v <= prev + 1e-12,
            "swing speed grew while stopping: {prev} -> {v} rad/s"
        );
        assert!(
            prev - v <= decel * 0.01 * (1.0 + 1e-9),
            "swing speed fell {prev} -> {v} rad/s in one period (limit {decel} rad/s^2), now {}",
            self.state().name()
        );
        v
    }

    /// [`Self::tick_stopping`] until the supervisor leaves `state`, at most
    /// `periods` times. Returns the speed of the last period in `state`.
    fn ramp_in(&mut self, state: State, decel: f64, periods: usize) -> f64 {
        let mut prev = self.s.sp_qd[0].abs();
        for _ in 0..periods {
            let v = self.tick_stopping(decel);
            if self.state() != state {
                return prev;
            }
            prev = v;
        }
        panic!(
            "still {} after {periods} periods; events {:?}",
            state.name(),
            self.log
        );
    }

    fn transitions(&self) -> Vec<(State, State)> {
        transitions(&self.log)
    }
}

/// Runs `f` on a [`Sim`] of `env`'s loop.
fn sim<R>(env: &Env, f: impl FnOnce(&mut Sim<'_>) -> R) -> R {
    let bus = InProcessBus::new(BusConfig::simulated());
    let rt_node = bus.connect("runtime");
    let script = Arc::new(Mutex::new(Script::default()));
    let fake = Fake {
        node: bus.connect("ecus"),
        addrs: Addresses::DEFAULT,
        pos: env.pos0,
        tx: Default::default(),
        last_counter: [0; 2 * NJ],
        script: Arc::clone(&script),
        seen: Arc::new(Mutex::new(Seen::default())),
    };
    let mut handover = Handover::new();
    let (cycle, stream) = handover.split();
    let s = Streamer::new(
        env.setup.clone(),
        rt_node,
        stream,
        Arc::new(Shared::default()),
    )
    .unwrap();
    let mut sim = Sim {
        bus,
        s,
        fake,
        cycle,
        script,
        log: Vec::new(),
        k: 0,
        estop_counter: 0,
        time_s: 0.0,
    };
    sim.until(50, "self test", |s| s.state() == State::Ready);
    f(&mut sim)
}

/// Starts a 1 rad swing move and runs until the swing is at speed.
fn swing_at_speed(e: &Env, sim: &mut Sim<'_>) {
    let mut b = e.q0;
    b[0] += 1.0;
    assert!(sim
        .cycle
        .motions
        .enqueue(simple_motion(e, 1, e.q0, b, &FLAT))
        .is_ok());
    sim.until(300, "swing at speed", |s| s.s.sp_qd[0] > 0.3);
    assert_eq!(sim.state(), State::Active);
}

#[test]
fn a_stop_and_a_resume_in_one_period_stop_under_control_and_the_next_motion_runs() {
    let e = env();
    let decel = e.setup.supervisor.stop_deceleration[0];
    sim(&e, |sim| {
        swing_at_speed(&e, sim);
        // Both in the queue for the same period.
        assert!(sim.cycle.control.enqueue(Trigger::OperatorStop).is_ok());
        assert!(sim.cycle.control.enqueue(Trigger::Resume).is_ok());
        let last = sim.ramp_in(State::Active, decel, 1);
        assert!(last > 0.3, "{last}");
        assert_eq!(sim.state(), State::Hold);
        // The resume waits until the stop has brought the swing to rest.
        assert_eq!(sim.ramp_in(State::Hold, decel, 100), 0.0);
        assert_eq!(sim.state(), State::Ready);
        assert!(
            sim.log
                .iter()
                .any(|e| matches!(e, Event::MotionAborted { motion: 1, .. })),
            "{:?}",
            sim.log
        );
        // Nothing is left running: a motion from here starts and ends.
        let here = sim.s.sp_q;
        assert!(sim
            .cycle
            .motions
            .enqueue(simple_motion(&e, 2, here, e.q0, &FLAT))
            .is_ok());
        sim.until(3, "second motion started", |s| s.state() == State::Active);
        sim.until(1000, "second motion done", |s| {
            s.log
                .iter()
                .any(|e| matches!(e, Event::MotionDone { motion: 2, .. }))
        });
        assert_eq!(sim.state(), State::Ready);
        assert_eq!(
            sim.transitions(),
            vec![
                (State::Init, State::Ready),
                (State::Ready, State::Active),
                (State::Active, State::Hold),
                (State::Hold, State::Ready),
                (State::Ready, State::Active),
                (State::Active, State::Ready),
            ]
        );
    });
}

#[test]
fn a_stop_after_a_waiting_resume_drops_the_resume() {
    let e = env();
    let decel = e.setup.supervisor.stop_deceleration[0];
    sim(&e, |sim| {
        swing_at_speed(&e, sim);
        assert!(sim.cycle.control.enqueue(Trigger::OperatorStop).is_ok());
        sim.tick();
        assert_eq!(sim.state(), State::Hold);
        sim.tick();
        assert!(sim.cycle.control.enqueue(Trigger::Resume).is_ok());
        sim.tick();
        // The operator stops again while the resume waits for the ramp.
        assert!(sim.cycle.control.enqueue(Trigger::OperatorStop).is_ok());
        sim.tick();
        assert!(sim.s.sp_qd[0] > 0.1, "the ramp ended early");
        sim.until(100, "at rest", |s| s.s.sp_qd[0] == 0.0);
        for _ in 0..20 {
            sim.tick();
        }
        assert_eq!(sim.state(), State::Hold, "{:?}", sim.log);
        // A resume now, at rest, is taken at once.
        assert!(sim.cycle.control.enqueue(Trigger::Resume).is_ok());
        let _ = sim.ramp_in(State::Hold, decel, 1);
        assert_eq!(sim.state(), State::Ready);
    });
}

#[test]
fn a_reset_during_a_faults_stop_ramp_waits_until_the_machine_stands() {
    let mut e = env();
    // A slow ramp: the fault's cause clears long before the machine stands.
    let decel = 0.2;
    e.setup.supervisor.stop_deceleration = [decel; NJ];
    sim(&e, |sim| {
        swing_at_speed(&e, sim);
        sim.script.lock().unwrap().valve_faults = ValveFaults::SPOOL.bits();
        sim.until(5, "valve fault", |s| s.state() == State::Fault);
        for _ in 0..3 {
            sim.tick_stopping(decel);
        }
        sim.script.lock().unwrap().valve_faults = 0;
        // The watchdog sees the bits cleared (valve feedback every 20 ms).
        for _ in 0..5 {
            sim.tick_stopping(decel);
        }
        assert_eq!(sim.state(), State::Fault);
        assert_eq!(sim.s.fb.axes[2].valve_faults, 0, "fault still present");
        assert!(sim.s.sp_qd[0] > 0.2, "the ramp ended early");
        assert!(sim.cycle.control.enqueue(Trigger::Reset).is_ok());
        assert_eq!(sim.ramp_in(State::Fault, decel, 300), 0.0);
        // The self test may pass in the reset's own period.
        assert!(
            matches!(sim.state(), State::Init | State::Ready),
            "{}",
            sim.state().name()
        );
        sim.until(50, "self test after the reset", |s| {
            s.state() == State::Ready
        });
        assert_eq!(
            sim.transitions(),
            vec![
                (State::Init, State::Ready),
                (State::Ready, State::Active),
                (State::Active, State::Fault),
                (State::Fault, State::Init),
                (State::Init, State::Ready),
            ]
        );
    });
}

#[test]
fn events_name_the_cycle_whose_motion_produced_them_or_the_one_their_trigger_names() {
    let e = env();
    sim(&e, |sim| {
        // Motion 3 (cycle 3) from Ready to its end: the start and the end
        // are cycle 3's, also the Start that comes before it runs.
        let mut b = e.q0;
        b[0] += 0.2;
        assert!(sim
            .cycle
            .motions
            .enqueue(simple_motion(&e, 3, e.q0, b, &FLAT))
            .is_ok());
        sim.until(1000, "motion 3 done", |s| {
            s.state() == State::Ready
                && s.log
                    .iter()
                    .any(|e| matches!(e, Event::MotionDone { motion: 3, .. }))
        });
        let tagged = |log: &[Event], to: State| {
            log.iter().find_map(|e| match e {
                Event::Transition { transition, cycle } if transition.to == to => Some(*cycle),
                _ => None,
            })
        };
        assert_eq!(
            tagged(&sim.log, State::Active),
            Some(Some(3)),
            "{:?}",
            sim.log
        );
        assert_eq!(
            tagged(&sim.log, State::Ready),
            Some(None),
            "the self test ran before any motion"
        );
        let finished = sim.log.iter().rev().find_map(|e| match e {
            Event::Transition { transition, cycle }
                if transition.reason == Trigger::MotionFinished =>
            {
                Some(*cycle)
            }
            _ => None,
        });
        assert_eq!(finished, Some(Some(3)));
        sim.log.clear();
        // Motion 4 runs; the planner's failure for cycle 5 comes meanwhile
        // (the cycle loop plans the next cycle while a motion runs), then
        // a valve fault stops it.
        assert!(sim
            .cycle
            .motions
            .enqueue(simple_motion(&e, 4, b, e.q0, &FLAT))
            .is_ok());
        sim.until(3, "motion 4 started", |s| s.state() == State::Active);
        let failure = Trigger::PlannerFailure {
            cycle: 5,
            reason: "test",
            fallback: true,
        };
        assert!(sim.cycle.control.enqueue(failure).is_ok());
        sim.tick();
        sim.script.lock().unwrap().valve_faults = ValveFaults::SPOOL.bits();
        sim.until(5, "valve fault", |s| s.state() == State::Fault);
        assert_eq!(tagged(&sim.log, State::Active), Some(Some(4)));
        assert_eq!(
            tagged(&sim.log, State::Fault),
            Some(Some(4)),
            "{:?}",
            sim.log
        );
        let noted = sim.log.iter().find_map(|e| match e {
            Event::Noted { trigger, cycle, .. } if *trigger == failure => Some(*cycle),
            _ => None,
        });
        assert_eq!(noted, Some(Some(5)), "{:?}", sim.log);
        for e in &sim.log {
            if let Event::MotionAborted { motion, .. } = e {
                assert_eq!((*motion, e.cycle()), (4, Some(4)));
            }
        }
    });
}

/// Noted triggers of `log` for which `pick` holds.
fn noted(log: &[Event], pick: impl Fn(&Trigger) -> bool) -> Vec<Trigger> {
    log.iter()
        .filter_map(|e| match e {
            Event::Noted { trigger, .. } if pick(trigger) => Some(*trigger),
            _ => None,
        })
        .collect()
}

/// An ECU's e-stop frames come every 20 ms while it is pressed. Held for
/// 5 s, the transition into EStop is their one event: each frame was one
/// (499 in 5 s, each a log line and an entry of the cycle's record, and
/// the 255-slot event queue overflowed while the cycle thread planned).
#[test]
fn a_held_e_stop_is_one_event_not_one_per_frame() {
    let e = env();
    sim(&e, |sim| {
        sim.script.lock().unwrap().estop = true;
        for _ in 0..500 {
            sim.tick();
        }
        assert_eq!(sim.state(), State::EStop);
        assert!(sim.transitions().contains(&(State::Ready, State::EStop)));
        let repeats = noted(&sim.log, |t| matches!(t, Trigger::EmergencyStop { .. }));
        assert!(repeats.is_empty(), "{} noted e-stop frames", repeats.len());
        assert_eq!(sim.s.events_dropped, 0);
    });
}

/// A second, different fault while the supervisor is already in Fault (the
/// boom's ECU falls silent after the stick's valve fault) is reported, once
/// per feedback stream, though it repeats every period; before, no noted
/// fault was reported at all, and a reset was refused with nothing saying
/// why.
#[test]
fn a_second_fault_while_faulted_is_reported_once() {
    let e = env();
    sim(&e, |sim| {
        sim.script.lock().unwrap().valve_faults = ValveFaults::SPOOL.bits();
        sim.until(20, "fault", |s| s.state() == State::Fault);
        let n0 = sim.log.len();
        {
            let mut script = sim.script.lock().unwrap();
            script.valve_faults = 0;
            script.silent = Some(1);
        }
        for _ in 0..100 {
            sim.tick();
        }
        assert_eq!(sim.state(), State::Fault);
        let timeouts = noted(&sim.log[n0..], |t| {
            matches!(t, Trigger::FeedbackTimeout { .. })
        });
        assert!(
            (1..=2).contains(&timeouts.len())
                && timeouts.iter().all(|t| matches!(
                    t,
                    Trigger::FeedbackTimeout {
                        axis: Axis::Boom,
                        ..
                    }
                )),
            "{timeouts:?}"
        );
        // The stick's fault that caused the transition is not repeated.
        assert!(noted(&sim.log[n0..], |t| matches!(t, Trigger::ValveFault { .. })).is_empty());
    });
}
