//! # can-io
//!
//! The CAN protocol between the onboard runtime and the four hydraulic valve
//! controllers (swing, boom, stick, bucket), and the buses it runs on.
//!
//! ## Where to start
//!
//! 1. [`spec`]: the message and signal tables, the single source of truth
//!    (IDs, bit positions, scaling, ranges, saturate/reject policy). The DBC
//!    `config/excavator.dbc` is rendered from them.
//! 2. [`message`]: the messages as Rust structs in SI units.
//! 3. [`encode`] / [`decode`] / [`classify`]: frames <-> messages, with
//!    range checks and typed errors; `#![no_std]`, no heap.
//! 4. [`e2e`]: alive counter + CRC-8 protection, and the per-stream
//!    receiver state machine (Ok, Repeated, OutOfOrder, WrongSequence,
//!    CrcError, Timeout, NoNewData).
//! 5. [`Inbox`]: the receive path of one node (classify, E2E, decode,
//!    rejection counters, per-cycle stream status) built from 3 and 4.
//! 6. [`CanTransport`] and its implementations (feature `std`): the
//!    in-process bus with fault injection, SocketCAN, and the candump
//!    recorder/reader.
//!
//! ```
//! use can_io::{decode, encode, Addresses, Axis, E2eReceiver, E2eSender, Message, Setpoint,
//!              SetpointMode, Timestamp};
//! let addrs = Addresses::DEFAULT;
//! let mut tx = E2eSender::new();
//! let sp = Setpoint { axis: Axis::Boom, counter: tx.next_counter(), mode: SetpointMode::Track,
//!                     position: 1.25, velocity: 0.1, feed_forward: 12_000.0 };
//! let frame = encode(&Message::Setpoint(sp), &addrs).unwrap();
//! let inst = can_io::classify(&frame, &addrs).unwrap();
//! let mut rx = E2eReceiver::for_instance(inst, 50_000, Timestamp(0)).unwrap();
//! assert!(rx.check(Some(frame.data8()), Timestamp(10_000)).is_usable());
//! assert_eq!(decode(&frame, &addrs).unwrap(), Message::Setpoint(sp));
//! ```
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]

pub mod addr;
pub mod codec;
pub mod crc;
pub mod e2e;
pub mod frame;
pub mod inbox;
pub mod j1939;
pub mod message;
pub mod signal;
pub mod spec;
pub mod transport;

#[cfg(feature = "std")]
pub mod candump;
#[cfg(feature = "std")]
pub mod dbc;

pub use addr::{AddressError, Addresses, Axis, Node};
pub use codec::{classify, decode, encode, resealed_with_raw, DecodeError};
pub use e2e::{E2eCounters, E2eReceiver, E2eSender, E2eStatus};
pub use frame::{Frame, Timestamp};
pub use inbox::{Inbound, Inbox, RejectCounters, StreamStatus};
pub use message::*;
pub use signal::{EncodeError, Policy, SignalSpec};
pub use spec::{Instance, MessageKind, INSTANCES};
pub use transport::{BusEvent, CanTransport, Received, Rx};
