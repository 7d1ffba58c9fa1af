//! Typed errors of the model and the algorithms.

use core::fmt;

use crate::params::joint::NAMES;

/// Why a [`crate::model::Model`] could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelError {
    /// A parameter is non-finite or non-physical.
    InvalidParameter {
        /// Which parameter (link or field name).
        name: &'static str,
        /// What is required of it.
        what: &'static str,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::InvalidParameter { name, what } => {
                write!(f, "machine parameter {name}: {what}")
            }
        }
    }
}

/// Which part of a state an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateQuantity {
    /// Joint positions `q`.
    Position,
    /// Joint velocities `qd`.
    Velocity,
    /// Joint accelerations `qdd`.
    Acceleration,
    /// The external (tip) wrench.
    Wrench,
}

impl fmt::Display for StateQuantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StateQuantity::Position => "q",
            StateQuantity::Velocity => "qd",
            StateQuantity::Acceleration => "qdd",
            StateQuantity::Wrench => "tip wrench",
        })
    }
}

/// A state the algorithms refuse: non-finite, or outside the joint range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateError {
    /// NaN or infinite entry.
    NonFinite {
        /// Which vector.
        quantity: StateQuantity,
        /// Joint (or wrench component) index.
        joint: usize,
    },
    /// Finite inputs so large that a result is not finite.
    Overflow,
    /// A joint angle outside `[q_min, q_max]`.
    OutOfRange {
        /// Joint index.
        joint: usize,
        /// The angle, rad.
        value: f64,
        /// Lower limit, rad.
        min: f64,
        /// Upper limit, rad.
        max: f64,
    },
}

impl fmt::Display for StateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            StateError::NonFinite { quantity, joint } => {
                let name = if quantity == StateQuantity::Wrench {
                    "component"
                } else {
                    NAMES.get(joint).copied().unwrap_or("?")
                };
                write!(f, "{quantity}[{joint}] ({name}) is not finite")
            }
            StateError::Overflow => f.write_str("the result overflowed (state far too large)"),
            StateError::OutOfRange {
                joint,
                value,
                min,
                max,
            } => write!(
                f,
                "q[{joint}] ({}) = {value} rad is outside [{min}, {max}]",
                NAMES.get(joint).copied().unwrap_or("?")
            ),
        }
    }
}
