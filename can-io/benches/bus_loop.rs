//! A 1 kHz control loop over the in-process bus (wall clock): the runtime
//! thread sends an E2E-protected setpoint every 1 ms (absolute deadlines),
//! the ECU thread decodes and checks it and answers with an axis feedback,
//! and the runtime measures the round trip until that feedback has arrived
//! and passed its own E2E check. Prints the latency distribution.
//!
//! `cargo bench -p can-io --bench bus_loop` (iterations: `BUS_LOOP_ITERS`,
//! default 5000 per bitrate). The round trip includes the simulated wire
//! time of both frames (2 x 160 bits worst case: 640 µs at 500 kbit/s,
//! 320 µs at 1 Mbit/s), so it is not just scheduler noise.

use can_io::transport::inproc::{BusConfig, InProcessBus};
use can_io::{
    classify, decode, encode, Addresses, Axis, AxisFeedback, AxisStatus, CanTransport, E2eReceiver,
    E2eSender, E2eStatus, Message, Rx, Setpoint, SetpointMode,
};
use std::time::{Duration, Instant};

fn run(bitrate: u32, iters: usize) {
    let addrs = Addresses::DEFAULT;
    let bus = InProcessBus::new(BusConfig {
        bitrate,
        ..BusConfig::default()
    });
    let mut runtime = bus.connect("runtime");
    let mut ecu = bus.connect("ecu-boom");
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let ecu_thread = std::thread::spawn(move || {
        let mut rx = E2eReceiver::new(0x0A11, 50_000, ecu.now());
        let mut tx = E2eSender::new();
        let mut bad = 0u32;
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            let Some(r) = ecu.recv_timeout(Duration::from_millis(20)).unwrap() else {
                continue;
            };
            let Rx::Frame(f) = r.rx else { continue };
            let Ok(_) = classify(&f, &addrs) else {
                continue;
            };
            if !rx.check(Some(f.data8()), r.at).is_usable() {
                bad += 1;
            }
            let Ok(Message::Setpoint(sp)) = decode(&f, &addrs) else {
                continue;
            };
            let fb = AxisFeedback {
                axis: Axis::Boom,
                counter: tx.next_counter(),
                mode: sp.mode,
                position: sp.position,
                velocity: sp.velocity,
                status: AxisStatus::IN_POSITION,
            };
            ecu.send(&encode(&Message::AxisFeedback(fb), &addrs).unwrap())
                .unwrap();
        }
        bad
    });

    let mut tx = E2eSender::new();
    let mut rx = E2eReceiver::new(0x0A21, 50_000, runtime.now());
    let mut rtt_us = Vec::with_capacity(iters);
    let mut not_ok = 0u32;
    let mut misses = 0u32;
    let period = Duration::from_millis(1);
    let mut deadline = Instant::now() + period;
    for i in 0..iters {
        let sp = Setpoint {
            axis: Axis::Boom,
            counter: tx.next_counter(),
            mode: SetpointMode::Track,
            position: 1.0 + (i % 1000) as f32 * 1e-3,
            velocity: 0.1,
            feed_forward: 10_000.0,
        };
        let t0 = Instant::now();
        runtime
            .send(&encode(&Message::Setpoint(sp), &addrs).unwrap())
            .unwrap();
        loop {
            match runtime.recv_timeout(Duration::from_millis(50)).unwrap() {
                Some(r) => {
                    if let Rx::Frame(f) = r.rx {
                        if rx.check(Some(f.data8()), r.at) != E2eStatus::Ok {
                            not_ok += 1;
                        }
                        break;
                    }
                }
                None => {
                    not_ok += 1;
                    break;
                }
            }
        }
        rtt_us.push(t0.elapsed().as_secs_f64() * 1e6);
        let now = Instant::now();
        if now > deadline {
            misses += 1;
            deadline = now + period;
        } else {
            std::thread::sleep(deadline - now);
            deadline += period;
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let ecu_bad = ecu_thread.join().unwrap();
    rtt_us.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| rtt_us[((rtt_us.len() - 1) as f64 * p).round() as usize];
    println!(
        "bus_loop {} kbit/s, {iters} cycles at 1 kHz: round trip setpoint->feedback p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; \
         wire time {} µs; E2E not-Ok: runtime {not_ok}, ecu {ecu_bad}; deadline misses {misses}",
        bitrate / 1000,
        q(0.5),
        q(0.99),
        rtt_us[rtt_us.len() - 1],
        2 * 160 * 1_000_000 / u64::from(bitrate),
    );
}

fn main() {
    let iters = std::env::var("BUS_LOOP_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5000);
    for bitrate in [500_000, 1_000_000] {
        run(bitrate, iters);
    }
}
