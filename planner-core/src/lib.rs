//! # planner-core
//!
//! The excavator's onboard planner as firmware: `#![no_std]`, no heap, `f64`.
//!
//! Where to start reading:
//!
//! * [`params`]: the machine, soil and task as plain numbers (filled by the
//!   host-side loader in `excavator-config`).
//! * [`model`]: [`model::Model`] is built once from [`params::MachineParams`];
//!   [`model::Data`] is the mutable scratch workspace. Algorithms are plain
//!   functions over the pair, in the style of Pinocchio:
//!   [`kinematics::forward_kinematics`], [`dynamics::rnea`],
//!   [`dynamics::crba`], [`derivatives::rnea_derivatives`].
//! * [`terrain`] and [`soil`]: the ground profile and the paper's soil-bucket
//!   wrench.
//!
//! Nothing here allocates or panics on bad numbers: fallible entry points
//! return a typed [`error::Error`].
#![no_std]
#![forbid(unsafe_code)]

pub mod params;
pub mod qp;
