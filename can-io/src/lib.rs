//! # can-io
//!
//! The valve-controller CAN protocol and its transports.
#![cfg_attr(not(feature = "std"), no_std)]
