//! `hil-fault --can IFACE --kind corrupt|replay|babble --duration S`: a
//! third node on a SocketCAN bus that injects faults into the axis-feedback
//! streams of a running `excavator sim` (used by `tests/tests/hil_vcan.rs`).
//!
//! - `corrupt`: after every axis-feedback frame it sees, sends a copy with
//!   one payload bit flipped (bytes 1..7: as if damaged before the CAN CRC,
//!   so only the E2E CRC can tell);
//! - `replay`: sends every axis-feedback frame again 1 ms later (a stale
//!   alive counter: the E2E receiver sees `Repeated`);
//! - `babble`: a stuck transmitter: one captured boom feedback frame sent
//!   back to back as fast as the socket takes it (vcan has no arbitration,
//!   so this floods every receiver's queue rather than starving the bus).
//!
//! `--delay S` waits before injecting (the process is up, its socket open).
//! Prints one JSON line at the end: kind, frames sent, first and last
//! injection time (µs since the epoch; the SocketCAN stamps of the other
//! processes count on the monotonic clock from the wall-clock time of their
//! start, so the two agree to within the system time's corrections since).
//! Linux only.

#[cfg(target_os = "linux")]
fn main() -> std::process::ExitCode {
    match linux::run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hil-fault: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn main() -> std::process::ExitCode {
    eprintln!("hil-fault: SocketCAN needs Linux");
    std::process::ExitCode::FAILURE
}

#[cfg(target_os = "linux")]
mod linux {
    use std::time::{Duration, Instant};

    use can_io::transport::socketcan::SocketCanTransport;
    use can_io::{classify, Addresses, CanTransport, Frame, MessageKind, Node, Rx};

    struct Args {
        can: String,
        kind: String,
        duration: f64,
        delay: f64,
    }

    fn args() -> Result<Args, String> {
        let mut a = Args {
            can: String::new(),
            kind: String::new(),
            duration: 1.0,
            delay: 0.0,
        };
        let mut it = std::env::args().skip(1);
        while let Some(k) = it.next() {
            let v = it.next().ok_or_else(|| format!("{k} needs a value"))?;
            match k.as_str() {
                "--can" => a.can = v,
                "--kind" => a.kind = v,
                "--duration" => {
                    a.duration = v
                        .parse()
                        .ok()
                        .filter(|d: &f64| d.is_finite() && *d > 0.0)
                        .ok_or_else(|| format!("--duration {v}: not a positive number"))?
                }
                "--delay" => {
                    a.delay = v
                        .parse()
                        .ok()
                        .filter(|d: &f64| d.is_finite() && *d >= 0.0)
                        .ok_or_else(|| format!("--delay {v}: not a number >= 0"))?
                }
                _ => return Err(format!("unknown option {k}")),
            }
        }
        if a.can.is_empty() || !["corrupt", "replay", "babble"].contains(&a.kind.as_str()) {
            return Err(
                "usage: hil-fault --can IFACE --kind corrupt|replay|babble --duration S [--delay S]"
                    .into(),
            );
        }
        Ok(a)
    }

    fn is_axis_feedback(f: &Frame) -> Option<Node> {
        match classify(f, &Addresses::DEFAULT) {
            Ok(i) if i.kind == MessageKind::AxisFeedback => Some(i.node),
            _ => None,
        }
    }

    fn embedded_id(f: &Frame) -> embedded_can::Id {
        embedded_can::Frame::id(f)
    }

    fn now_us(t: &SocketCanTransport) -> u64 {
        t.now().0
    }

    pub fn run() -> Result<(), String> {
        let a = args()?;
        let mut bus = SocketCanTransport::open(&a.can).map_err(|e| format!("{e:?}"))?;
        // Start-up (exec, page faults) away from the injection: under TCG it
        // costs the other processes tens of milliseconds.
        std::thread::sleep(Duration::from_secs_f64(a.delay));
        while let Ok(Some(_)) = bus.try_recv() {}
        let start = Instant::now();
        let end = start + Duration::from_secs_f64(a.duration);
        let (mut sent, mut first, mut last, mut errors) = (0u64, 0u64, 0u64, 0u64);
        let mut pending: Vec<(Instant, Frame)> = Vec::new();
        let mut seed: u32 = 0x9E37_79B9;
        let mut stuck: Option<Frame> = None;
        while Instant::now() < end {
            let mut out: Vec<Frame> = Vec::new();
            if a.kind == "babble" {
                if let Some(f) = stuck {
                    out.push(f);
                } else if let Ok(Some(r)) = bus.recv_timeout(Duration::from_millis(5)) {
                    if let Rx::Frame(f) = r.rx {
                        if is_axis_feedback(&f) == Some(Node::Ecu(can_io::Axis::Boom)) {
                            stuck = Some(f);
                        }
                    }
                }
            } else {
                let wait = pending
                    .first()
                    .map(|(t, _)| t.saturating_duration_since(Instant::now()))
                    .unwrap_or(Duration::from_millis(5))
                    .max(Duration::from_micros(100));
                if let Ok(Some(r)) = bus.recv_timeout(wait) {
                    if let Rx::Frame(f) = r.rx {
                        if is_axis_feedback(&f).is_some() {
                            if a.kind == "corrupt" {
                                let mut d = [0u8; 8];
                                d.copy_from_slice(f.data8());
                                seed ^= seed << 13;
                                seed ^= seed >> 17;
                                seed ^= seed << 5;
                                let bit = 8 + (seed % 56) as usize; // bytes 1..7
                                d[bit / 8] ^= 1 << (bit % 8);
                                out.push(Frame::with_data8(embedded_id(&f), d));
                            } else {
                                pending.push((Instant::now() + Duration::from_millis(1), f));
                            }
                        }
                    }
                }
                let now = Instant::now();
                while pending.first().is_some_and(|(t, _)| *t <= now) {
                    out.push(pending.remove(0).1);
                }
            }
            for f in out {
                match bus.send(&f) {
                    Ok(()) => {
                        last = now_us(&bus);
                        if first == 0 {
                            first = last;
                        }
                        sent += 1;
                    }
                    Err(_) => errors += 1,
                }
            }
        }
        println!(
            "{{\"kind\":\"{}\",\"sent\":{sent},\"send_errors\":{errors},\"first_us\":{first},\"last_us\":{last}}}",
            a.kind
        );
        Ok(())
    }
}
