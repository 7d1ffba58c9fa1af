//! SocketCAN transport on a real (virtual) interface.
//!
//! Needs a CAN interface named by `VCAN_IFACE` (e.g. `vcan0`: `ip link add
//! dev vcan0 type vcan && ip link set up vcan0`). Without `VCAN_IFACE` every
//! test prints a SKIPPED line and returns; with it set, failing to open the
//! interface is an error. Run: `VCAN_IFACE=vcan0 cargo test -p can-io --test socketcan`.
//! No timing assertions: timeouts only bound a failing run.
#![cfg(target_os = "linux")]

mod common;

use can_io::candump::{Reader, Recorder};
use can_io::transport::socketcan::SocketCanTransport;
use can_io::{decode, encode, Addresses, CanTransport, Frame, Rx, INSTANCES};
use common::{samples, Rng};
use embedded_can::{ExtendedId, Frame as _};
use std::io::{BufReader, Write};
use std::time::{Duration, Instant};

const PATIENCE: Duration = Duration::from_secs(5);

fn iface(test: &str) -> Option<String> {
    match std::env::var("VCAN_IFACE") {
        Ok(i) if !i.is_empty() => Some(i),
        _ => {
            let _ = writeln!(
                std::io::stderr(),
                "SKIPPED {test}: VCAN_IFACE is not set (needs a vcan/can interface; this kernel may lack AF_CAN, \
                 see tools/hil-vm)"
            );
            None
        }
    }
}

fn open(iface: &str) -> SocketCanTransport {
    SocketCanTransport::open(iface).unwrap_or_else(|e| panic!("VCAN_IFACE={iface} is set but: {e}"))
}

/// Receives until `want` shows up (other tests share the interface).
fn wait_for(rx: &mut SocketCanTransport, want: &Frame, blocking: bool) -> can_io::Received {
    let start = Instant::now();
    while start.elapsed() < PATIENCE {
        let got = if blocking {
            rx.recv_timeout(Duration::from_millis(200)).unwrap()
        } else {
            let r = rx.try_recv().unwrap();
            if r.is_none() {
                std::thread::sleep(Duration::from_millis(1));
            }
            r
        };
        if let Some(r) = got {
            if r.rx == Rx::Frame(*want) {
                return r;
            }
        }
    }
    panic!("frame {want:?} never arrived");
}

#[test]
fn frames_cross_the_interface_with_timestamps() {
    let Some(i) = iface("frames_cross_the_interface_with_timestamps") else {
        return;
    };
    let mut a = open(&i);
    let mut b = open(&i);
    let f = Frame::new(
        ExtendedId::new(0x1CFF_E001).unwrap(),
        &[1, 2, 3, 4, 5, 6, 7, 8],
    )
    .unwrap();
    a.send(&f).unwrap();
    let r = wait_for(&mut b, &f, true);
    assert!(r.at.as_micros() > 0);
    let _ = writeln!(
        std::io::stderr(),
        "{i}: kernel timestamps: {}",
        b.has_kernel_timestamps()
    );
}

#[test]
fn non_blocking_receive_returns_frames_and_none() {
    let Some(i) = iface("non_blocking_receive_returns_frames_and_none") else {
        return;
    };
    let mut a = open(&i);
    let mut b = open(&i);
    let f = Frame::new(ExtendedId::new(0x1CFF_E002).unwrap(), &[0xEE]).unwrap();
    a.send(&f).unwrap();
    wait_for(&mut b, &f, false);
    // A node never receives its own frames (no CAN_RAW_RECV_OWN_MSGS): once
    // b has c's frame, the kernel has delivered it to every socket, so
    // draining c without seeing it proves it was not looped back to c.
    let mut c = open(&i);
    let own = Frame::new(ExtendedId::new(0x1CFF_E004).unwrap(), &[0xC0]).unwrap();
    c.send(&own).unwrap();
    wait_for(&mut b, &own, false);
    while let Some(r) = c.try_recv().unwrap() {
        assert_ne!(r.rx, Rx::Frame(own), "a socket received its own frame");
    }
}

#[test]
fn recv_timeout_returns_none_when_nothing_comes() {
    let Some(i) = iface("recv_timeout_returns_none_when_nothing_comes") else {
        return;
    };
    let mut a = open(&i);
    // Drain whatever other tests sent, then expect a clean timeout at some point.
    let start = Instant::now();
    let mut saw_none = false;
    while start.elapsed() < PATIENCE {
        if a.recv_timeout(Duration::from_millis(20)).unwrap().is_none() {
            saw_none = true;
            break;
        }
    }
    assert!(saw_none, "recv_timeout never timed out");
}

/// A wait under a microsecond still times out: the socket's timeout counts
/// whole microseconds, and one of 0 would mean "block" (it blocked until a
/// frame came). On a thread, so that a blocking call fails the test.
#[test]
fn a_sub_microsecond_recv_timeout_still_times_out() {
    let Some(i) = iface("a_sub_microsecond_recv_timeout_still_times_out") else {
        return;
    };
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut a = open(&i);
        let start = Instant::now();
        // Frames of other tests may come first; a quiet moment must come.
        while start.elapsed() < PATIENCE {
            if a.recv_timeout(Duration::from_nanos(500)).unwrap().is_none() {
                let _ = tx.send(start.elapsed());
                return;
            }
        }
    });
    let took = rx
        .recv_timeout(PATIENCE + Duration::from_secs(5))
        .expect("recv_timeout(500 ns) blocked or never timed out");
    println!("a 500 ns wait timed out after {took:?} in all");
}

#[test]
fn every_message_round_trips_over_the_interface() {
    let Some(i) = iface("every_message_round_trips_over_the_interface") else {
        return;
    };
    let mut a = open(&i);
    let mut b = open(&i);
    let addrs = Addresses::DEFAULT;
    let mut rng = Rng(7);
    for inst in INSTANCES {
        for (msg, _) in samples(inst, 2, &mut rng) {
            let f = encode(&msg, &addrs).unwrap();
            a.send(&f).unwrap();
            let r = wait_for(&mut b, &f, true);
            let Rx::Frame(got) = r.rx else { unreachable!() };
            assert_eq!(decode(&got, &addrs).unwrap(), msg);
        }
    }
}

#[test]
fn recorder_on_socketcan_writes_a_readable_log() {
    let Some(i) = iface("recorder_on_socketcan_writes_a_readable_log") else {
        return;
    };
    let mut a = open(&i);
    let mut rec = Recorder::new(open(&i), Vec::new(), &i);
    let f = Frame::new(ExtendedId::new(0x1CFF_E003).unwrap(), &[3, 1, 4]).unwrap();
    a.send(&f).unwrap();
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < PATIENCE, "frame never arrived");
        if let Some(r) = rec.recv_timeout(Duration::from_millis(200)).unwrap() {
            if r.rx == Rx::Frame(f) {
                break;
            }
        }
    }
    let (_, log) = rec.into_parts();
    let entries: Vec<_> = Reader::new(BufReader::new(&log[..]))
        .collect::<Result<_, _>>()
        .unwrap();
    assert!(entries
        .iter()
        .any(|e| e.received.rx == Rx::Frame(f) && e.iface == i));
}
