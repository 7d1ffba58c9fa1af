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
//!   force per bucket element; [`soil_dynamics`] carries it through the
//!   kinematics into the torques and their derivatives.
//! * [`spatial`]: the 6-D twist/wrench algebra everything is written in.
//! * [`trajectory`]: keypoints and intervals -> waypoints (paper and smooth
//!   modes) with exact derivatives.
//!
//! Nothing here allocates or panics on bad numbers: fallible entry points
//! return a typed error ([`error`]).
#![no_std]
#![forbid(unsafe_code)]

pub mod checker;
pub mod constraints;
pub mod derivatives;
pub mod dynamics;
pub mod error;
pub mod fork;
pub mod init;
pub mod kinematics;
pub mod linkage;
pub mod model;
pub mod params;
pub mod qp;
pub mod soil;
pub mod soil_dynamics;
pub mod spatial;
pub mod sqp;
pub mod terrain;
pub mod trajectory;
