//! Codec and E2E cost per frame: `cargo bench -p can-io --bench codec`.

use can_io::{
    classify, decode, encode, Addresses, Axis, AxisFeedback, AxisStatus, E2eReceiver, Message,
    Setpoint, SetpointMode, Timestamp,
};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn setpoint(counter: u8) -> Message {
    Message::Setpoint(Setpoint {
        axis: Axis::Boom,
        counter,
        mode: SetpointMode::Track,
        position: 1.234,
        velocity: -0.25,
        feed_forward: 45_000.0,
    })
}

fn benches(c: &mut Criterion) {
    let addrs = Addresses::DEFAULT;
    let frame = encode(&setpoint(1), &addrs).unwrap();
    let fb = Message::AxisFeedback(AxisFeedback {
        axis: Axis::Stick,
        counter: 2,
        mode: SetpointMode::Track,
        position: 0.8,
        velocity: 0.1,
        status: AxisStatus::IN_POSITION,
    });

    c.bench_function("encode setpoint", |b| {
        b.iter(|| encode(black_box(&setpoint(1)), &addrs))
    });
    c.bench_function("encode axis feedback", |b| {
        b.iter(|| encode(black_box(&fb), &addrs))
    });
    c.bench_function("decode setpoint", |b| {
        b.iter(|| decode(black_box(&frame), &addrs))
    });
    c.bench_function("classify + e2e check", |b| {
        let mut rx = E2eReceiver::new(0x0A11, 1_000_000, Timestamp(0));
        let mut t = 0;
        b.iter(|| {
            t += 1;
            let inst = classify(black_box(&frame), &addrs).unwrap();
            black_box(inst);
            rx.check(Some(frame.data8()), Timestamp(t))
        })
    });
    c.bench_function("encode + decode + e2e check (setpoint)", |b| {
        let mut rx = E2eReceiver::new(0x0A11, 1_000_000, Timestamp(0));
        let mut n: u64 = 0;
        b.iter(|| {
            n += 1;
            let f = encode(black_box(&setpoint((n % 16) as u8)), &addrs).unwrap();
            let inst = classify(&f, &addrs).unwrap();
            let st = rx.check(Some(f.data8()), Timestamp(n));
            black_box(inst);
            (st, decode(&f, &addrs))
        })
    });
}

criterion_group!(codec, benches);
criterion_main!(codec);
