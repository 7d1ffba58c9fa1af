//! One signal of a message: where its bits are, how raw integers map to SI
//! values, its range, and what happens to out-of-range values.
//!
//! All signals are little-endian (Intel, DBC `@1`): `start` is the bit
//! number of the least significant bit, counting bit 0 of byte 0 as 0. The
//! physical value is `raw * factor + offset`.

/// What [`crate::encode`] does with a value outside a signal's range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Policy {
    /// Clamp to the nearest range end. Used where clamping is the safe
    /// direction (a velocity or force limit, a sensor reading at full scale).
    Saturate,
    /// Refuse with [`EncodeError::OutOfRange`]. Used for positions (a clipped
    /// position target would silently move the arm somewhere else), enums,
    /// and the alive counter.
    Reject,
    /// The Rust field's type already spans exactly the signal's range
    /// (`bool`, `u8` on 8 bits, `u32` on 32 bits), so nothing can be out of range.
    ByType,
}

impl Policy {
    /// Word used in the README table and the DBC comments.
    pub const fn as_str(self) -> &'static str {
        match self {
            Policy::Saturate => "saturate",
            Policy::Reject => "reject",
            Policy::ByType => "by type",
        }
    }
}

/// Why a value could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// A value outside the range of a signal whose policy is `Reject`.
    OutOfRange {
        /// Signal name as in the DBC.
        signal: &'static str,
    },
    /// NaN is rejected whatever the policy: it has no nearest range end.
    NotFinite {
        /// Signal name as in the DBC.
        signal: &'static str,
    },
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::OutOfRange { signal } => write!(f, "signal {signal}: value out of range"),
            EncodeError::NotFinite { signal } => write!(f, "signal {signal}: value is NaN"),
        }
    }
}

/// Static description of one signal. The tables in [`crate::spec`] are the
/// single source of truth: the codec packs with them and the DBC is rendered
/// from them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalSpec {
    /// DBC signal name.
    pub name: &'static str,
    /// LSB bit position (Intel).
    pub start: u8,
    /// Width in bits, 1..=32.
    pub len: u8,
    /// Two's complement?
    pub signed: bool,
    /// Physical units per raw count. f64, so the DBC states it exactly and
    /// the decoded f32 is the nearest one to `raw * factor` (0.1, not 0.099999994).
    pub factor: f64,
    /// Physical value at raw 0.
    pub offset: f64,
    /// Smallest valid raw value.
    pub raw_min: i64,
    /// Largest valid raw value.
    pub raw_max: i64,
    /// SI unit ("" for counts, enums and flags).
    pub unit: &'static str,
    /// Out-of-range handling on encode. Decode rejects raw values outside
    /// `raw_min..=raw_max` (a correct sender never produces them), with one
    /// exception: an emergency stop's `Reason`, where an unknown value
    /// decodes as `Unspecified` so that the stop still latches (see
    /// [`crate::codec`]).
    pub policy: Policy,
    /// One-line description (DBC `CM_`).
    pub comment: &'static str,
    /// Named raw values of an enum signal (DBC `VAL_`), empty otherwise.
    pub choices: &'static [(i64, &'static str)],
}

impl SignalSpec {
    /// Physical minimum.
    pub fn min(&self) -> f64 {
        self.raw_min as f64 * self.factor + self.offset
    }

    /// Physical maximum.
    pub fn max(&self) -> f64 {
        self.raw_max as f64 * self.factor + self.offset
    }

    /// Physical (f32, SI) to raw, applying the policy.
    pub fn raw_from_phys(&self, value: f32) -> Result<i64, EncodeError> {
        if value.is_nan() {
            return Err(EncodeError::NotFinite { signal: self.name });
        }
        let scaled = (f64::from(value) - self.offset) / self.factor;
        // Range test in float space, before any cast, so huge values and
        // infinities cannot wrap. Values that round onto the end points count
        // as inside.
        let lo = self.raw_min as f64 - 0.5;
        let hi = self.raw_max as f64 + 0.5;
        if scaled < lo || scaled >= hi {
            return match self.policy {
                Policy::Saturate => Ok(if scaled < lo {
                    self.raw_min
                } else {
                    self.raw_max
                }),
                Policy::Reject | Policy::ByType => {
                    Err(EncodeError::OutOfRange { signal: self.name })
                }
            };
        }
        let rounded = if scaled >= 0.0 {
            scaled + 0.5
        } else {
            scaled - 0.5
        };
        // |rounded| < 2^32 here, so the cast is exact truncation toward zero.
        Ok((rounded as i64).clamp(self.raw_min, self.raw_max))
    }

    /// Integer (counts, enums, flags) to raw, applying the policy.
    pub fn raw_from_int(&self, value: i64) -> Result<i64, EncodeError> {
        if value < self.raw_min || value > self.raw_max {
            return match self.policy {
                Policy::Saturate => Ok(value.clamp(self.raw_min, self.raw_max)),
                Policy::Reject | Policy::ByType => {
                    Err(EncodeError::OutOfRange { signal: self.name })
                }
            };
        }
        Ok(value)
    }

    /// Raw to physical (f32, SI).
    pub fn phys_from_raw(&self, raw: i64) -> f32 {
        self.phys_from_raw_f64(raw) as f32
    }

    /// Writes `raw` into the 64-bit little-endian frame word.
    pub fn pack(&self, word: &mut u64, raw: i64) {
        let mask = self.mask();
        *word &= !(mask << self.start);
        *word |= ((raw as u64) & mask) << self.start;
    }

    /// Raw to physical in f64 (tools and tests comparing against the DBC).
    pub fn phys_from_raw_f64(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// Reads the raw value (sign-extended if signed) from the frame word.
    pub fn unpack(&self, word: u64) -> i64 {
        let v = (word >> self.start) & self.mask();
        if self.signed && self.len < 64 && v & (1 << (self.len - 1)) != 0 {
            (v | !self.mask()) as i64
        } else {
            v as i64
        }
    }

    fn mask(&self) -> u64 {
        if self.len >= 64 {
            u64::MAX
        } else {
            (1u64 << self.len) - 1
        }
    }
}
