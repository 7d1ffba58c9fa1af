//! candump log format: writer/reader round trip, the recorder on the
//! in-process bus, malformed lines, and (if available) python-can reading
//! our files.

mod common;

use can_io::candump::{format_line, parse_line, Reader, Recorder};
use can_io::transport::inproc::{BusConfig, InProcessBus};
use can_io::{
    decode, encode, Addresses, Axis, BusEvent, CanTransport, E2eSender, Frame, Message, Received,
    Rx, Setpoint, SetpointMode, Timestamp,
};
use common::skip;
use embedded_can::{ExtendedId, Frame as _, StandardId};
use std::io::BufReader;
use std::path::Path;
use std::process::Command;

fn rx(at: u64, rx: Rx) -> Received {
    Received {
        at: Timestamp(at),
        rx,
    }
}

#[test]
fn lines_look_like_candump() {
    let f = Frame::new(ExtendedId::new(0x18FF_1234).unwrap(), &[1, 2, 0xAB]).unwrap();
    assert_eq!(
        format_line("can0", &rx(1_700_000_000_123_456, Rx::Frame(f))),
        "(1700000000.123456) can0 18FF1234#0102AB"
    );
    let s = Frame::new(StandardId::new(0x7DF).unwrap(), &[]).unwrap();
    assert_eq!(
        format_line("vcan0", &rx(5, Rx::Frame(s))),
        "(0.000005) vcan0 7DF#"
    );
    let r = Frame::new_remote(StandardId::new(0x123).unwrap(), 2).unwrap();
    assert_eq!(
        format_line("can0", &rx(0, Rx::Frame(r))),
        "(0.000000) can0 123#R2"
    );
    assert_eq!(
        format_line("can0", &rx(0, Rx::Bus(BusEvent::BusOff))),
        "(0.000000) can0 20000040#0000000000000000"
    );
}

#[test]
fn every_kind_of_line_round_trips() {
    let items = [
        Rx::Frame(Frame::new(ExtendedId::new(0x08EF_2210).unwrap(), &[9; 8]).unwrap()),
        Rx::Frame(Frame::new(StandardId::new(0x001).unwrap(), &[0]).unwrap()),
        Rx::Frame(Frame::new_remote(ExtendedId::new(0x1FFF_FFFF).unwrap(), 8).unwrap()),
        Rx::Bus(BusEvent::BusOff),
        Rx::Bus(BusEvent::Restarted),
        Rx::Bus(BusEvent::ErrorPassive),
        Rx::Bus(BusEvent::ErrorWarning),
        Rx::Bus(BusEvent::ErrorActive),
        Rx::Bus(BusEvent::Overflow),
        Rx::Bus(BusEvent::Other(0x0000_0020)),
    ];
    for (i, item) in items.into_iter().enumerate() {
        let r = rx(1_700_000_000_000_000 + i as u64 * 1_001, item);
        let line = format_line("can0", &r);
        let e = parse_line(&line, 1).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert_eq!(e.received, r, "{line}");
        assert_eq!(e.iface, "can0");
    }
}

#[test]
fn malformed_lines_are_rejected_with_their_line_number() {
    let bad = [
        "",
        "1700000000.000000 can0 123#00",
        "(1700000000.00) can0 123#00",
        "(1700000000.000000) can0",
        "(1700000000.000000) can0 123-00",
        "(1700000000.000000) can0 1234#00",
        "(1700000000.000000) can0 800#00",
        "(1700000000.000000) can0 123#0",
        "(1700000000.000000) can0 123#001122334455667788",
        "(1700000000.000000) can0 123#ZZ",
        "(1700000000.000000) can0 40000000#00",
        "(1700000000.000000) can0 123#R9",
    ];
    for (i, line) in bad.iter().enumerate() {
        let err = parse_line(line, i + 1).expect_err(line);
        assert_eq!(err.line, i + 1);
    }
}

#[test]
fn signs_and_other_non_digits_are_rejected() {
    // `from_str_radix` and `str::parse` accept a leading `+`; candump never
    // writes one, so a line with one is damaged, not another frame.
    let cases = [
        ("(1.000000) can0 +12#+1+2", "(1.000000) can0 012#0102"),
        ("(1.000000) can0 012#+1+2", "(1.000000) can0 012#0102"),
        ("(1.000000) can0 +12#0102", "(1.000000) can0 012#0102"),
        ("(1.000000) can0 +8EF2210#00", "(1.000000) can0 08EF2210#00"),
        ("(+1.000000) can0 012#01", "(1.000000) can0 012#01"),
        ("(1.000000) can0 012#R+2", "(1.000000) can0 012#R2"),
    ];
    for (i, (bad, good)) in cases.iter().enumerate() {
        parse_line(good, i + 1).unwrap_or_else(|e| panic!("{good}: {e}"));
        let err = parse_line(bad, i + 1).expect_err(bad);
        assert_eq!(err.line, i + 1);
    }
}

fn record_demo_traffic(path: &Path) -> Vec<Frame> {
    let bus = InProcessBus::new(BusConfig::simulated());
    let file = std::fs::File::create(path).unwrap();
    let mut runtime = Recorder::new(
        bus.connect("runtime"),
        std::io::BufWriter::new(file),
        "inproc0",
    );
    let mut ecu = bus.connect("ecu-boom");
    let mut tx = E2eSender::new();
    let mut sent = Vec::new();
    for i in 0..20 {
        let sp = Setpoint {
            axis: Axis::Boom,
            counter: tx.next_counter(),
            mode: SetpointMode::Track,
            position: 0.1 * i as f32,
            velocity: 0.05,
            feed_forward: 5_000.0,
        };
        let f = encode(&Message::Setpoint(sp), &Addresses::DEFAULT).unwrap();
        runtime.send(&f).unwrap();
        sent.push(f);
        let echo = Frame::new(ExtendedId::new(0x18FF_F000 + i).unwrap(), &[i as u8]).unwrap();
        ecu.send(&echo).unwrap();
        bus.advance(10_000);
        while runtime.try_recv().unwrap().is_some() {}
    }
    bus.set_bus_off(runtime.inner().id(), true);
    while runtime.try_recv().unwrap().is_some() {}
    runtime.flush().unwrap();
    assert_eq!(runtime.io_errors(), 0);
    assert_eq!(runtime.lines(), 41);
    sent
}

#[test]
fn recorder_logs_sent_and_received_and_the_log_replays() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.log");
    let sent = record_demo_traffic(&path);
    let entries: Vec<_> = Reader::new(BufReader::new(std::fs::File::open(&path).unwrap()))
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(entries.len(), 41);
    let decoded: Vec<Message> = entries
        .iter()
        .filter_map(|e| match e.received.rx {
            Rx::Frame(f) => decode(&f, &Addresses::DEFAULT).ok(),
            Rx::Bus(_) => None,
        })
        .collect();
    assert_eq!(decoded.len(), sent.len());
    assert_eq!(
        entries.last().unwrap().received.rx,
        Rx::Bus(BusEvent::BusOff)
    );
    let times: Vec<u64> = entries.iter().map(|e| e.received.at.as_micros()).collect();
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]),
        "log not in time order"
    );
}

#[test]
fn python_can_reads_our_logs() {
    let py = std::env::var_os("EXCAVATOR_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"));
    let ok = Command::new(&py)
        .args(["-c", "import can"])
        .output()
        .map(|o| o.status.success());
    if ok.as_ref().map_or(true, |s| !s) {
        return skip(
            "python_can_reads_our_logs",
            &format!(
                "{} cannot import python-can (installed with cantools by tools/setup)",
                py.display()
            ),
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.log");
    record_demo_traffic(&path);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_candump.py");
    let out = Command::new(&py).arg(script).arg(&path).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(str::to_string)
        .collect();
    let ours: Vec<String> = Reader::new(BufReader::new(std::fs::File::open(&path).unwrap()))
        .map(|e| {
            let e = e.unwrap();
            let ts = e.received.at.as_micros();
            let ts = format!("{}.{:06}", ts / 1_000_000, ts % 1_000_000);
            match e.received.rx {
                Rx::Frame(f) => {
                    let data: String = f.data().iter().map(|b| format!("{b:02x}")).collect();
                    let data = if data.is_empty() {
                        "-".to_string()
                    } else {
                        data
                    };
                    format!(
                        "{ts} {} {:x} {} 0 {} {data}",
                        e.iface,
                        f.raw_id(),
                        u8::from(f.is_extended()),
                        u8::from(f.is_remote_frame())
                    )
                }
                // python-can only treats error frames with CAN_ERR_BUSERROR
                // as such; others (bus-off, restarted, controller) it reads
                // as extended data frames with the class bits as ID. We
                // keep the kernel's encoding, so expect exactly that.
                Rx::Bus(ev) => {
                    let (class, d) = ev.to_error_frame();
                    let data: String = d.iter().map(|b| format!("{b:02x}")).collect();
                    format!("{ts} {} {class:x} 1 0 0 {data}", e.iface)
                }
            }
        })
        .collect();
    assert_eq!(theirs, ours);
}

/// Found by the fuzz harness: an error frame whose `can_id` also has the RTR
/// flag set must keep only the error-class bits, so that it formats and
/// parses back to the same entry.
#[test]
fn error_frame_with_rtr_flag_round_trips() {
    let e = can_io::candump::parse_line("(0.000000) a 6aaaA6aA#A0", 1).unwrap();
    let again = can_io::candump::format_line(&e.iface, &e.received);
    assert_eq!(can_io::candump::parse_line(&again, 1), Ok(e));
}
