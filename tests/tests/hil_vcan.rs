//! HIL process suite (issue 8): `excavator sim --can $VCAN_IFACE` and
//! `excavator run --can $VCAN_IFACE` as separate processes on a kernel CAN
//! bus, a recorder on the same bus (this test process), a Python watcher on
//! iceoryx2 and a fault injector as a third process (`hil-fault`, or
//! signals and `ip link` for the plant and the interface).
//!
//! Needs `VCAN_IFACE` naming an up vcan interface (else every test prints
//! `SKIPPED` and passes), the release binaries (`cargo build --release -p
//! runtime --bin excavator`; `hil-fault` comes with this crate), and root
//! for the interface-down case. `tools/vcan-tests` does all of that, in the
//! QEMU VM of `tools/hil-vm` where the host kernel has no AF_CAN.
//!
//! Detection is measured on the bus: from the fault's onset (the injector's
//! first frame, the plant's last feedback frame, the `ip link set down`) to
//! the runtime's first `SupervisorStatus` frame in a stopping state, in
//! streaming periods of 10 ms; and on iceoryx2, to the watcher's first
//! `excavator/state` sample in `fault`. Bounds are asserted only outside the
//! VM (`HIL_VM` unset): CPU-bound work under TCG is tens of times slower.

#![cfg(target_os = "linux")]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use can_io::transport::socketcan::SocketCanTransport;
use can_io::{
    decode, Addresses, AxisStatus, CanTransport, Frame, HoldReason, Message, MessageKind,
    NodeState, Rx,
};
use excavator_tests::{peer_available, python, repo_root};

/// Streaming period of config/runtime.toml (100 Hz), ms.
const PERIOD_MS: f64 = 10.0;
/// Detection bound after the fault's onset, streaming periods, for faults
/// the E2E check sees (5 errors in the window at 4 feedback streams).
const E2E_BOUND_PERIODS: f64 = 3.0;
/// ... and for silence: the feedback timeout (runtime.toml) plus 3 periods.
fn silence_bound_periods() -> f64 {
    let c = excavator_config::Config::load(&repo_root().join("config")).expect("config/");
    let rt = c.runtime().expect("runtime.toml");
    rt.supervisor.feedback_timeout * 1e3 / PERIOD_MS + 3.0
}

/// One test at a time: they share the bus and the iceoryx2 service names.
static BUS: Mutex<()> = Mutex::new(());

struct Hil {
    iface: String,
    dir: PathBuf,
    excavator: PathBuf,
    in_vm: bool,
    /// `--config` for `excavator run` (None: the repository's config/).
    config: Option<PathBuf>,
}

/// In the VM the SQP runs tens of times slower than on the host: a copy of
/// config/ whose runtime.toml gives the planner 10x its time budgets, so
/// that the cold plan converges as it does natively. With `relaxed` (the dig
/// cycle in the VM) also the timing-dependent supervisor limits: feedback
/// timeout 300 ms and tracking limit 2 m (the loader's maximum): on this
/// shared 2-core host the emulated plant runs at 0.6-0.8x real time while
/// the runtime streams on the wall clock, so the tip error there measures
/// the emulator, not the controller. The 5 cm RMS bound is asserted natively,
/// with config/ as it is.
fn vm_config(dir: &Path, relaxed: bool) -> PathBuf {
    let src = repo_root().join("config");
    let dst = dir.join("config-vm");
    std::fs::create_dir_all(dst.join("scenarios")).expect("config-vm");
    for sub in ["", "scenarios"] {
        for e in std::fs::read_dir(src.join(sub)).expect("config/").flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "toml") {
                std::fs::copy(&p, dst.join(sub).join(e.file_name())).expect("copy config");
            }
        }
    }
    let rt = dst.join("runtime.toml");
    let text = std::fs::read_to_string(&rt).expect("runtime.toml");
    let text = text
        .replace(
            "cold_time_budget_ms = 20000.0",
            "cold_time_budget_ms = 200000.0",
        )
        .replace(
            "warm_time_budget_ms = 8000.0",
            "warm_time_budget_ms = 80000.0",
        );
    assert!(
        text.contains("200000.0") && text.contains("80000.0"),
        "runtime.toml budgets moved"
    );
    let text = if relaxed {
        let t = text
            .replace("feedback_timeout_ms = 100.0", "feedback_timeout_ms = 300.0")
            .replace(
                "tracking_error_limit_m = 0.25",
                "tracking_error_limit_m = 2.0",
            );
        assert!(
            t.contains("= 300.0") && t.contains("= 2.0 "),
            "runtime.toml limits moved"
        );
        t
    } else {
        text
    };
    std::fs::write(&rt, text).expect("runtime.toml");
    dst
}

fn setup(name: &str) -> Option<Hil> {
    let Ok(iface) = std::env::var("VCAN_IFACE") else {
        println!("SKIPPED {name}: VCAN_IFACE is not set (see README: vcan tests)");
        return None;
    };
    if !Path::new("/sys/class/net").join(&iface).exists() {
        println!("SKIPPED {name}: interface {iface} does not exist");
        return None;
    }
    let root = repo_root();
    let excavator = std::env::var_os("HIL_EXCAVATOR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target/release/excavator"));
    assert!(
        excavator.exists(),
        "{} missing: cargo build --release -p runtime --bin excavator",
        excavator.display()
    );
    let base = std::env::var_os("HIL_ARTIFACTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("excavator-hil"));
    let dir = base.join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("artefact dir");
    let in_vm = std::env::var("HIL_VM").is_ok_and(|v| v == "1");
    Some(Hil {
        config: in_vm.then(|| vm_config(&dir, name == "dig_cycle_over_vcan")),
        iface,
        dir,
        excavator,
        in_vm,
    })
}

fn now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Every frame on the bus, with its receive timestamp (stamped as the
/// recorder reads it, on the transport's monotonic clock), also written as a
/// candump log (`candump -L` format).
struct Capture {
    stop: Arc<AtomicBool>,
    frames: Arc<Mutex<Vec<(u64, Frame)>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    log: PathBuf,
}

impl Capture {
    fn start(hil: &Hil) -> Self {
        let mut bus = SocketCanTransport::open(&hil.iface).expect("recorder socket");
        let stop = Arc::new(AtomicBool::new(false));
        let frames = Arc::new(Mutex::new(Vec::new()));
        let log = hil.dir.join("bus.log");
        let mut out = std::io::BufWriter::new(std::fs::File::create(&log).expect("bus.log"));
        let iface = hil.iface.clone();
        let (s, f) = (Arc::clone(&stop), Arc::clone(&frames));
        let thread = std::thread::spawn(move || {
            while !s.load(Ordering::Acquire) {
                match bus.recv_timeout(Duration::from_millis(20)) {
                    Ok(Some(r)) => {
                        if let Rx::Frame(fr) = r.rx {
                            let _ = writeln!(out, "{}", can_io::candump::format_line(&iface, &r));
                            f.lock().unwrap().push((r.at.0, fr));
                        }
                    }
                    Ok(None) => {}
                    // ENETDOWN while the interface is down: keep listening.
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
            let _ = out.flush();
        });
        Self {
            stop,
            frames,
            thread: Some(thread),
            log,
        }
    }

    fn snapshot(&self) -> Vec<(u64, Frame)> {
        self.frames.lock().unwrap().clone()
    }

    /// SupervisorStatus frames: (time us, state, reason, axis code).
    fn statuses(&self) -> Vec<(u64, NodeState, HoldReason)> {
        self.snapshot()
            .iter()
            .filter_map(|(t, f)| match decode(f, &Addresses::DEFAULT) {
                Ok(Message::SupervisorStatus(s)) => Some((*t, s.state, s.hold_reason)),
                _ => None,
            })
            .collect()
    }

    /// Waits until a SupervisorStatus in `state` arrives after `since` us.
    fn wait_state(&self, state: NodeState, since: u64, timeout: Duration) -> Option<u64> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Some((t, ..)) = self
                .statuses()
                .into_iter()
                .find(|(t, s, _)| *t >= since && *s == state)
            {
                return Some(t);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    fn finish(mut self) -> (Vec<(u64, Frame)>, PathBuf) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        (self.snapshot(), self.log.clone())
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A child process killed on drop.
struct Proc {
    child: Child,
    name: &'static str,
    out: PathBuf,
}

impl Proc {
    fn spawn(hil: &Hil, name: &'static str, cmd: &mut Command) -> Self {
        let out = hil.dir.join(format!("{name}.out"));
        let f = std::fs::File::create(&out).expect("process log");
        let child = cmd
            .stdout(Stdio::from(f.try_clone().expect("dup")))
            .stderr(Stdio::from(f))
            .stdin(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Self { child, name, out }
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([sig, &self.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "kill {sig} {}", self.name);
    }

    /// Waits for the exit; kills after `timeout`. Returns (exit ok, output).
    fn wait(&mut self, timeout: Duration) -> (Option<bool>, String) {
        let end = Instant::now() + timeout;
        let status = loop {
            if let Ok(Some(s)) = self.child.try_wait() {
                break Some(s.success());
            }
            if Instant::now() >= end {
                let _ = self.child.kill();
                let _ = self.child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        (
            status,
            std::fs::read_to_string(&self.out).unwrap_or_default(),
        )
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn sim(hil: &Hil) -> Proc {
    // In the VM the emulated CPU cannot run the plant's 0.25 ms sub-step in
    // real time; 1 ms keeps it paced (HIL_SIM_SUBSTEP_MS overrides).
    // HIL_SIM_FIFO=PRIO runs it SCHED_FIFO (root; measured worse in the VM:
    // it starves the other processes of the 2 emulated CPUs).
    let substep = std::env::var("HIL_SIM_SUBSTEP_MS")
        .ok()
        .or(hil.in_vm.then(|| "1".to_string()));
    let fifo = std::env::var("HIL_SIM_FIFO").ok().filter(|p| p != "0");
    // In the VM a nice level of -10 (HIL_SIM_NICE) gives the plant ten times
    // the CPU share of the runtime's planner thread.
    let nice = std::env::var("HIL_SIM_NICE")
        .ok()
        .or(hil.in_vm.then(|| "-10".to_string()))
        .filter(|n| n != "0");
    let mut c = match (&fifo, &nice) {
        (Some(p), _) => {
            let mut c = Command::new("chrt");
            c.args(["-f", p]).arg(&hil.excavator);
            c
        }
        (None, Some(n)) => {
            let mut c = Command::new("nice");
            c.args(["-n", n]).arg(&hil.excavator);
            c
        }
        (None, None) => Command::new(&hil.excavator),
    };
    c.args(["sim", "--can", &hil.iface, "--log"])
        .arg(hil.dir.join("plant.csv"));
    if let Some(ms) = substep {
        c.args(["--substep-ms", &ms]);
    }
    Proc::spawn(hil, "sim", &mut c)
}

fn run(hil: &Hil, name: &'static str, cycles: u32) -> Proc {
    let mut c = Command::new(&hil.excavator);
    if let Some(dir) = &hil.config {
        c.arg("--config").arg(dir);
    }
    c.args(["run", "--can", &hil.iface, "--cycles", &cycles.to_string()])
        .arg("--json")
        .arg(hil.dir.join(format!("{name}.json")));
    Proc::spawn(hil, name, &mut c)
}

/// The iceoryx2 watcher (Python); None when the peer is missing and not required.
struct Watch {
    proc: Proc,
}

impl Watch {
    fn start(hil: &Hil) -> Option<Self> {
        if !peer_available(&["iceoryx2"]) {
            return None;
        }
        let script = repo_root().join("tests/python/hil_watch.py");
        let mut c = Command::new(python());
        c.arg(script).args(["--duration", "600"]);
        let proc = Proc::spawn(hil, "watch", &mut c);
        // Wait for its first line (iceoryx2 imported, node created).
        let end = Instant::now() + Duration::from_secs(60);
        while Instant::now() < end {
            if std::fs::read_to_string(&proc.out).is_ok_and(|s| s.contains("\"ready\"")) {
                return Some(Self { proc });
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("iceoryx2 watcher did not start");
    }

    /// (wall time us, state name, hold reason code) per state change.
    fn stop(mut self) -> Vec<(u64, String)> {
        self.proc.signal("-TERM");
        let (_, out) = self.proc.wait(Duration::from_secs(10));
        out.lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| {
                Some((
                    (v.get("wall_s")?.as_f64()? * 1e6) as u64,
                    v.get("state")?.as_str()?.to_string(),
                ))
            })
            .collect()
    }
}

/// cantools + python-can decode of a candump log (tests/python/hil_decode.py).
fn decode_log(log: &Path) -> Option<serde_json::Value> {
    if !peer_available(&["cantools", "can"]) {
        return None;
    }
    let root = repo_root();
    let out = Command::new(python())
        .arg(root.join("tests/python/hil_decode.py"))
        .arg(root.join("config/excavator.dbc"))
        .arg(log)
        .output()
        .expect("python");
    assert!(
        out.status.success(),
        "hil_decode.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).expect("decoder JSON"))
}

fn ip_link(iface: &str, updown: &str) -> bool {
    Command::new("ip")
        .args(["link", "set", iface, updown])
        .status()
        .is_ok_and(|s| s.success())
}

/// One dig cycle: the runtime plans, streams and finishes; the plant tracks
/// the plan; the bus capture decodes with the DBC without E2E errors.
#[test]
fn dig_cycle_over_vcan() {
    let _bus = BUS.lock().unwrap_or_else(|e| e.into_inner());
    let Some(hil) = setup("dig_cycle_over_vcan") else {
        return;
    };
    let cap = Capture::start(&hil);
    let mut plant = sim(&hil);
    std::thread::sleep(Duration::from_millis(300));
    // In the VM the Python watcher costs the emulated plant CPU it lacks;
    // iceoryx2 is checked by the fault cases there.
    let watch = if hil.in_vm { None } else { Watch::start(&hil) };
    let mut rt = run(&hil, "run", 1);
    let (ok, out) = rt.wait(Duration::from_secs(600));
    plant.signal("-TERM");
    let _ = plant.wait(Duration::from_secs(5));
    let states = watch.map(Watch::stop);
    let (frames, log) = cap.finish();
    println!("run output:\n{out}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(hil.dir.join("run.json")).unwrap_or_else(|_| "{}".into()),
    )
    .unwrap_or_default();
    let cycle = &summary["cycles"][0];
    let rms = cycle["feedback_tracking_rms_m"].as_f64();
    let max = cycle["feedback_tracking_max_m"].as_f64();
    println!(
        "HIL dig cycle: tip tracking RMS {:?} m, max {:?} m, plan {} ms, final state {}, {} frames captured",
        rms,
        max,
        cycle["plan_time_ms"],
        summary["stream"]["final_state"],
        frames.len()
    );
    // The capture decodes with the DBC, every E2E stream without a CRC or
    // alive-counter error (asserted in the VM too).
    if let Some(d) = decode_log(&log) {
        println!("cantools decode of {}: {d}", log.display());
        assert!(d["frames"].as_u64().unwrap_or(0) > 1000, "{d}");
        assert_eq!(d["decode_errors"], 0, "{d}");
        assert_eq!(d["unknown"], 0, "{d}");
        assert_eq!(d["crc_errors"], 0, "{d}");
        assert_eq!(d["counter_errors"], 0, "{d}");
        for m in [
            "Setpoint_Swing",
            "Setpoint_Boom",
            "Setpoint_Stick",
            "Setpoint_Bucket",
            "AxisFeedback_Boom",
            "ValveFeedback_Bucket",
            "Heartbeat_Stick",
            "CycleMarker",
            "SupervisorStatus",
        ] {
            assert!(
                d["messages"][m]["decoded"].as_u64().unwrap_or(0) > 0,
                "no {m} decoded: {d}"
            );
        }
    }
    assert_eq!(cycle["feasible"], true, "plan not feasible: {cycle}");
    let st = statuses(&frames);
    assert!(
        st.iter().any(|s| s.1 == NodeState::Active),
        "no Active status on the bus"
    );
    let stop = st
        .iter()
        .find(|s| matches!(s.1, NodeState::Fault | NodeState::Hold))
        .copied();
    if hil.in_vm && ok != Some(true) {
        // The emulated plant falls behind the wall clock (0.6-0.8x real
        // time on this shared host): the runtime must then stop for the
        // tracking error and say so; the full cycle is asserted natively.
        let stop = stop.unwrap_or_else(|| panic!("run failed without a stop on the bus:\n{out}"));
        assert_eq!(stop.2, HoldReason::TrackingError, "{stop:?}\n{out}");
        println!(
            "HIL dig cycle in the VM: stopped for the tracking error (plant behind real time); \
             full cycle and tip RMS are asserted natively"
        );
        return;
    }
    assert_eq!(ok, Some(true), "excavator run failed:\n{out}");
    let rms = rms.expect("no tracking record of the dig");
    if hil.in_vm {
        println!("HIL dig cycle in the VM: tip RMS {rms:.3} m not asserted (emulated plant)");
    } else {
        assert!(rms < 0.05, "tip tracking RMS {rms} m >= 5 cm");
    }
    assert!(
        summary["stream"]["final_state"] == "ready",
        "final state {}",
        summary["stream"]["final_state"]
    );
    assert!(stop.is_none(), "a stop on the bus: {stop:?}");
    if let Some(states) = states {
        let names: Vec<&str> = states.iter().map(|(_, s)| s.as_str()).collect();
        println!("iceoryx2 state changes: {names:?}");
        assert!(names.contains(&"active"), "watcher saw {names:?}");
        assert!(!names.contains(&"fault"), "watcher saw {names:?}");
    }
}

fn statuses(frames: &[(u64, Frame)]) -> Vec<(u64, NodeState, HoldReason)> {
    frames
        .iter()
        .filter_map(|(t, f)| match decode(f, &Addresses::DEFAULT) {
            Ok(Message::SupervisorStatus(s)) => Some((*t, s.state, s.hold_reason)),
            _ => None,
        })
        .collect()
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    Silence,
    Corrupt,
    Replay,
    Babble,
    LinkDown,
}

/// The fault matrix: inject once the runtime has been up (Ready or Active)
/// for 1 s, measure detection on the bus and on iceoryx2, check the reason,
/// that the runtime does not resume by itself (Fault needs an operator
/// Reset), that the valve controllers hold, and that a restarted runtime
/// (the operator's reset) passes its self test once the fault has cleared.
fn fault_case(fault: Fault, name: &'static str) {
    let _bus = BUS.lock().unwrap_or_else(|e| e.into_inner());
    let Some(hil) = setup(name) else {
        return;
    };
    if fault == Fault::LinkDown && !ip_link(&hil.iface, "up") {
        panic!(
            "`ip link set {} up` failed: this case needs root",
            hil.iface
        );
    }
    let cap = Capture::start(&hil);
    let mut plant = sim(&hil);
    std::thread::sleep(Duration::from_millis(300));
    let watch = Watch::start(&hil);
    let t0 = now_us();
    let mut rt = run(&hil, "run", 1);
    let up = cap
        .wait_state(NodeState::Ready, t0, Duration::from_secs(120))
        .expect("runtime never reported Ready on the bus");
    std::thread::sleep(Duration::from_secs(1));
    let hit_state = cap
        .statuses()
        .last()
        .map(|s| s.1)
        .expect("no SupervisorStatus");
    let _ = up;
    let fault_exe = PathBuf::from(env!("CARGO_BIN_EXE_hil-fault"));
    let onset: u64;
    let clear: u64;
    match fault {
        Fault::Silence => {
            plant.signal("-STOP");
            let stopped = now_us();
            std::thread::sleep(Duration::from_secs(1));
            plant.signal("-CONT");
            clear = now_us();
            // Onset: the plant's last axis feedback before the stop.
            onset = cap
                .snapshot()
                .iter()
                .filter(|(t, f)| {
                    *t <= stopped
                        && can_io::classify(f, &Addresses::DEFAULT)
                            .is_ok_and(|i| i.kind == MessageKind::AxisFeedback)
                })
                .map(|(t, _)| *t)
                .next_back()
                .unwrap_or(stopped);
        }
        Fault::Corrupt | Fault::Replay | Fault::Babble => {
            let kind = match fault {
                Fault::Corrupt => "corrupt",
                Fault::Replay => "replay",
                _ => "babble",
            };
            let out = Command::new(&fault_exe)
                .args(["--can", &hil.iface, "--kind", kind, "--duration", "1"])
                .args(["--delay", "1"])
                .output()
                .expect("hil-fault");
            assert!(
                out.status.success(),
                "hil-fault: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("hil-fault JSON");
            println!("injector: {v}");
            assert!(v["sent"].as_u64().unwrap_or(0) > 0, "nothing injected: {v}");
            onset = v["first_us"].as_u64().unwrap_or(0);
            clear = v["last_us"].as_u64().unwrap_or(0);
        }
        Fault::LinkDown => {
            assert!(ip_link(&hil.iface, "down"), "ip link set down");
            let down = now_us();
            std::thread::sleep(Duration::from_secs(1));
            assert!(ip_link(&hil.iface, "up"), "ip link set up");
            clear = now_us();
            // Onset: the last frame on the bus before it went down (starting
            // `ip` takes long under TCG).
            onset = cap
                .snapshot()
                .iter()
                .filter(|(t, _)| *t <= down)
                .map(|(t, _)| *t)
                .next_back()
                .unwrap_or(down);
        }
    }
    // The runtime ends its session after the stop (controlled stop first).
    let (ok, out) = rt.wait(Duration::from_secs(300));
    let states = watch.map(Watch::stop);
    // The operator's reset: a new runtime process once the fault is gone.
    let t_reset = now_us();
    let mut rt2 = run(&hil, "run-after-reset", 1);
    let ready_again = cap.wait_state(NodeState::Ready, t_reset, Duration::from_secs(120));
    rt2.signal("-INT");
    let _ = rt2.wait(Duration::from_secs(120));
    plant.signal("-TERM");
    let _ = plant.wait(Duration::from_secs(5));
    let (frames, _log) = cap.finish();
    println!("run output:\n{out}");

    let st: Vec<_> = statuses(&frames)
        .into_iter()
        .filter(|s| s.0 >= t0 && s.0 < t_reset)
        .collect();
    let first_stop = st
        .iter()
        .find(|s| s.0 >= onset && matches!(s.1, NodeState::Fault | NodeState::Hold))
        .copied();
    let expected = match fault {
        Fault::Silence | Fault::LinkDown => HoldReason::FeedbackTimeout,
        _ => HoldReason::E2eError,
    };
    let bus_ms = first_stop.map(|s| (s.0 as f64 - onset as f64) * 1e-3);
    let ipc_ms = states.as_ref().and_then(|v| {
        v.iter()
            .find(|(t, s)| *t >= onset && s == "fault")
            .map(|(t, _)| (*t as f64 - onset as f64) * 1e-3)
    });
    // The valve controllers' view after the runtime stopped: holding.
    let ecu_safe = frames.iter().rev().find_map(|(t, f)| {
        if *t >= t_reset {
            return None;
        }
        match decode(f, &Addresses::DEFAULT) {
            Ok(Message::AxisFeedback(a)) => Some(a.status.contains(AxisStatus::SETPOINT_TIMEOUT)),
            _ => None,
        }
    });
    println!(
        "HIL-FAULT | {name} | hit in {hit_state:?} | onset->bus {} | onset->iceoryx2 {} | reason {:?} | fault lasted {:.0} ms | ECUs holding after exit: {ecu_safe:?} | restarted runtime Ready: {}",
        bus_ms.map_or("-".into(), |m| format!("{m:.1} ms ({:.1} periods)", m / PERIOD_MS)),
        ipc_ms.map_or("-".into(), |m| format!("{m:.1} ms ({:.1} periods)", m / PERIOD_MS)),
        first_stop.map(|s| s.2),
        (clear as f64 - onset as f64) * 1e-3,
        ready_again.is_some(),
    );
    let stop = first_stop.unwrap_or_else(|| panic!("no stop reported on the bus; statuses {st:?}"));
    assert_eq!(stop.1, NodeState::Fault, "{stop:?}");
    assert_eq!(stop.2, expected, "reason on the bus");
    // No resumption by itself: every later status of this process is a stop.
    assert!(
        st.iter()
            .filter(|s| s.0 > stop.0)
            .all(|s| s.1 == NodeState::Fault),
        "the runtime left Fault without a reset: {st:?}"
    );
    assert_ne!(
        ok,
        Some(true),
        "excavator run reported success after a fault:\n{out}"
    );
    assert!(
        out.contains("fault"),
        "the runtime's output does not name the fault:\n{out}"
    );
    if let Some(states) = &states {
        assert!(
            states.iter().any(|(_, s)| s == "fault"),
            "iceoryx2 watcher saw {states:?}"
        );
    }
    assert!(
        ready_again.is_some(),
        "a restarted runtime did not pass its self test after the fault cleared"
    );
    if !hil.in_vm {
        let bound = if matches!(fault, Fault::Silence | Fault::LinkDown) {
            silence_bound_periods()
        } else {
            E2E_BOUND_PERIODS
        };
        let ms = ipc_ms.or(bus_ms).unwrap_or(f64::INFINITY);
        assert!(
            ms <= bound * PERIOD_MS + PERIOD_MS,
            "{name}: detected after {ms:.1} ms > {bound} periods (+1 for the report)"
        );
    }
}

#[test]
fn fault_plant_feedback_stops() {
    fault_case(Fault::Silence, "fault_plant_feedback_stops");
}

#[test]
fn fault_corrupted_frames() {
    fault_case(Fault::Corrupt, "fault_corrupted_frames");
}

#[test]
fn fault_replayed_counters() {
    fault_case(Fault::Replay, "fault_replayed_counters");
}

#[test]
fn fault_babbling_node() {
    fault_case(Fault::Babble, "fault_babbling_node");
}

#[test]
fn fault_interface_down_and_up() {
    fault_case(Fault::LinkDown, "fault_interface_down_and_up");
}
