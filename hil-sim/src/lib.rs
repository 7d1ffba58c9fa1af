//! # hil-sim
//!
//! The hydraulic plant and valve-controller ECUs that stand in for the machine.
