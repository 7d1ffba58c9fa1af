//! iceoryx2 publish-to-receive latency of the 31 kB `PlanPayload` (and, for
//! comparison, the 200 B `StatePayload`), publisher
//! and subscriber in two threads (each with its own node, as two processes
//! would have). `cargo bench -p runtime --bench ipc [-- SAMPLES]`.
//!
//! One sample is in flight at a time: the publisher stamps the send time
//! (ns since a shared start instant) into the payload (`solve_time_us` of a
//! plan, `feedback_age_us` of a state), publishes, and waits until the subscriber has taken it; the
//! subscriber records receive time minus send time. Two subscriber modes:
//! `poll` spins on `receive()` (the transport alone) and `event` blocks on
//! the listener until the publisher's notify wakes it (adds the wake-up).

#[path = "../src/ipc/mod.rs"]
mod ipc;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use ipc::{Ipc, PlanPayload, StatePayload, Topic};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Poll,
    Event,
}

/// How the bench stamps a payload: sequence and send time (ns) in, and the
/// send time back out.
trait Stamped: Topic + Default + Send {
    fn stamp(&mut self, sequence: u64, sent_ns: u64);
    fn sent_ns(&self) -> u64;
}

impl Stamped for PlanPayload {
    fn stamp(&mut self, sequence: u64, sent_ns: u64) {
        self.sequence = sequence;
        self.solve_time_us = sent_ns;
    }
    fn sent_ns(&self) -> u64 {
        self.solve_time_us
    }
}

impl Stamped for StatePayload {
    fn stamp(&mut self, sequence: u64, sent_ns: u64) {
        self.sequence = sequence;
        self.feedback_age_us = sent_ns;
    }
    fn sent_ns(&self) -> u64 {
        self.feedback_age_us
    }
}

fn run<T: Stamped>(mode: Mode, samples: u64) -> Result<Vec<f64>, ipc::IpcError> {
    let prefix = format!(
        "excavator-bench-{}-{mode:?}-{}",
        std::process::id(),
        core::mem::size_of::<T>()
    );
    let start = Instant::now();
    let taken = Arc::new(AtomicU64::new(0));
    let failed = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(Barrier::new(2));

    let sub = {
        let (prefix, taken, failed, ready) =
            (prefix.clone(), taken.clone(), failed.clone(), ready.clone());
        std::thread::spawn(move || -> Result<Vec<f64>, ipc::IpcError> {
            let node = Ipc::open(&prefix)?;
            let sub = node.subscriber::<T>();
            ready.wait();
            let sub = sub?;
            let mut latencies = Vec::with_capacity(samples as usize);
            while (latencies.len() as u64) < samples && !failed.load(Ordering::Relaxed) {
                let got = match mode {
                    Mode::Poll => sub.receive()?,
                    Mode::Event => sub.receive_timeout(Duration::from_millis(100))?,
                };
                if let Some(sample) = got {
                    let now = start.elapsed().as_nanos() as f64;
                    latencies.push(now - sample.sent_ns() as f64);
                    taken.store(sample.sequence(), Ordering::Release);
                }
            }
            Ok(latencies)
        })
    };

    let node = Ipc::open(&prefix)?;
    let publisher = node.publisher::<T>();
    ready.wait();
    let publisher = publisher.inspect_err(|_| failed.store(true, Ordering::Relaxed))?;
    let mut payload = T::default();
    // Wait for the subscriber's connection before timing anything.
    std::thread::sleep(Duration::from_millis(50));
    for seq in 1..=samples {
        payload.stamp(seq, start.elapsed().as_nanos() as u64);
        publisher
            .publish(&payload)
            .inspect_err(|_| failed.store(true, Ordering::Relaxed))?;
        let deadline = Instant::now() + Duration::from_secs(1);
        while taken.load(Ordering::Acquire) < seq {
            if Instant::now() > deadline {
                failed.store(true, Ordering::Relaxed);
                eprintln!("sample {seq} not received within 1 s");
                break;
            }
            std::thread::yield_now();
        }
        if failed.load(Ordering::Relaxed) {
            break;
        }
    }
    let lat = sub.join().expect("subscriber thread")?;
    Ok(lat)
}

/// One benchmark case: subscriber mode and sample count in, latencies (ns) out.
type Case = fn(Mode, u64) -> Result<Vec<f64>, ipc::IpcError>;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[(((sorted.len() - 1) as f64) * p).round() as usize]
}

fn main() {
    // `cargo bench` passes `--bench`; a bare number is the sample count.
    let samples = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<u64>().ok())
        .unwrap_or(10_000);
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    println!("{samples} samples per case, one in flight");
    let cases: [(&str, Mode, Case); 4] = [
        ("PlanPayload 31192 B", Mode::Poll, run::<PlanPayload>),
        ("PlanPayload 31192 B", Mode::Event, run::<PlanPayload>),
        ("StatePayload 200 B", Mode::Poll, run::<StatePayload>),
        ("StatePayload 200 B", Mode::Event, run::<StatePayload>),
    ];
    for (what, mode, run) in cases {
        match run(mode, samples) {
            Ok(mut lat) if !lat.is_empty() => {
                lat.sort_by(f64::total_cmp);
                println!(
                    "{what}, {mode:?}: median {:.2} us, p99 {:.2} us, max {:.2} us ({} samples)",
                    percentile(&lat, 0.5) / 1e3,
                    percentile(&lat, 0.99) / 1e3,
                    lat[lat.len() - 1] / 1e3,
                    lat.len()
                );
            }
            Ok(_) => println!("{what}, {mode:?}: no samples received"),
            Err(e) => println!("{what}, {mode:?}: error: {e}"),
        }
    }
}
