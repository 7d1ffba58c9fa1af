//! Fuzz harness (proptest) for the decoder and the E2E receiver.
//!
//! Case count: `CAN_IO_FUZZ_CASES`, default 1 000 000 in release builds and
//! 20 000 in debug builds (so a plain `cargo test` stays quick). The full run:
//!
//! ```text
//! cargo test -p can-io --release --test fuzz          # 1e6 cases per property
//! CAN_IO_FUZZ_CASES=10000000 cargo test -p can-io --release --test fuzz
//! ```
//!
//! Inputs are biased towards the interesting part of the space: besides
//! random identifiers, frames carry our own IDs, and for protected messages
//! a correct CRC over random payloads, so the range and enum checks behind
//! the CRC are reached too.

use can_io::crc::e2e_crc;
use can_io::{
    classify, decode, encode, Addresses, E2eReceiver, E2eStatus, Frame, Timestamp, INSTANCES,
};
use embedded_can::{ExtendedId, Frame as _, Id, StandardId};
use proptest::prelude::*;
use proptest::test_runner::Config;

fn cases() -> u32 {
    std::env::var("CAN_IO_FUZZ_CASES")
        .ok()
        .and_then(|v| v.replace('_', "").parse().ok())
        .unwrap_or(if cfg!(debug_assertions) {
            20_000
        } else {
            1_000_000
        })
}

fn config() -> Config {
    Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    }
}

#[derive(Clone, Debug)]
enum IdChoice {
    Ours { index: usize, flip: Option<u8> },
    Extended(u32),
    Standard(u16),
}

fn id_strategy() -> impl Strategy<Value = IdChoice> {
    prop_oneof![
        6 => (0..INSTANCES.len(), proptest::option::weighted(0.2, 0u8..29))
            .prop_map(|(index, flip)| IdChoice::Ours { index, flip }),
        2 => (0u32..(1 << 29)).prop_map(IdChoice::Extended),
        1 => (0u16..0x800).prop_map(IdChoice::Standard),
    ]
}

fn frame_strategy() -> impl Strategy<Value = Frame> {
    (
        id_strategy(),
        any::<[u8; 8]>(),
        0usize..=8,
        prop::bool::weighted(0.9),
        prop::bool::weighted(0.02),
    )
        .prop_map(|(idc, mut data, dlc_pick, full, remote)| {
            let addrs = Addresses::DEFAULT;
            let id: Id = match idc {
                IdChoice::Ours { index, flip } => {
                    let inst = INSTANCES[index];
                    if let Some(d) = inst.data_id() {
                        data[0] = e2e_crc(d, &data[1..]);
                    }
                    let raw = inst.id(&addrs).as_raw() ^ flip.map_or(0, |b| 1 << b);
                    ExtendedId::new(raw).map_or(Id::Extended(ExtendedId::ZERO), Id::Extended)
                }
                IdChoice::Extended(raw) => {
                    ExtendedId::new(raw).map_or(Id::Extended(ExtendedId::ZERO), Id::Extended)
                }
                IdChoice::Standard(raw) => {
                    StandardId::new(raw).map_or(Id::Standard(StandardId::ZERO), Id::Standard)
                }
            };
            let dlc = if full { 8 } else { dlc_pick };
            if remote {
                Frame::new_remote(id, dlc).unwrap_or_else(|| Frame::with_data8(id, data))
            } else {
                Frame::new(id, &data[..dlc]).unwrap_or_else(|| Frame::with_data8(id, data))
            }
        })
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn decoder_never_panics_and_accepted_frames_round_trip(frame in frame_strategy()) {
        let addrs = Addresses::DEFAULT;
        match decode(&frame, &addrs) {
            Ok(msg) => {
                prop_assert_eq!(classify(&frame, &addrs), Ok(msg.instance()));
                let again = encode(&msg, &addrs).expect("a decoded message must re-encode");
                prop_assert_eq!(decode(&again, &addrs), Ok(msg));
                prop_assert_eq!(again.raw_id(), frame.raw_id());
            }
            Err(e) => {
                // Every error names itself without panicking.
                prop_assert!(!e.to_string().is_empty());
            }
        }
    }

    #[test]
    fn e2e_receiver_never_panics_and_counts_every_check(
        ops in prop::collection::vec((prop::option::weighted(0.8, any::<[u8; 8]>()), 0u64..20_000, any::<bool>()), 1..64),
        data_id in any::<u16>(),
    ) {
        let mut rx = E2eReceiver::new(data_id, 15_000, Timestamp(0));
        let mut now = 0u64;
        for (payload, dt, seal) in &ops {
            now += dt;
            let p = payload.map(|mut p| {
                if *seal {
                    p[0] = e2e_crc(data_id, &p[1..]);
                }
                p
            });
            let st = rx.check(p.as_ref(), Timestamp(now));
            match (&p, st) {
                (None, s) => prop_assert!(matches!(s, E2eStatus::NoNewData | E2eStatus::Timeout)),
                (Some(p), E2eStatus::CrcError) => prop_assert_ne!(p[0], e2e_crc(data_id, &p[1..])),
                (Some(p), s) => {
                    prop_assert_eq!(p[0], e2e_crc(data_id, &p[1..]));
                    prop_assert!(!matches!(s, E2eStatus::NoNewData));
                }
            }
        }
        prop_assert_eq!(rx.counters().total(), ops.len() as u64);
    }
}
