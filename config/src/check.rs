//! Range checks that turn a bad value into a [`ConfigError::Invalid`] naming
//! file, key, value and the allowed range.

use crate::ConfigError;

/// Longest keypoint interval a scenario may set, s: a whole dig cycle lasts
/// 15-20 s.
pub const MAX_INTERVAL_S: f64 = 60.0;

/// Collects the file name so each check only names its key.
pub(crate) struct Checker<'a> {
    pub file: &'a str,
}

impl Checker<'_> {
    pub fn invalid(&self, key: &str, value: impl ToString, allowed: &str) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }

    pub fn finite(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "a finite number"))
        }
    }

    pub fn positive(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "a finite number > 0"))
        }
    }

    pub fn non_negative(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "a finite number >= 0"))
        }
    }

    /// `lo <= v <= hi`.
    pub fn within(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(v)
        } else {
            Err(self.invalid(key, v, &format!("[{lo}, {hi}]")))
        }
    }

    pub fn finite_array<const K: usize>(
        &self,
        key: &str,
        v: [f64; K],
    ) -> Result<[f64; K], ConfigError> {
        for (i, x) in v.iter().enumerate() {
            if !x.is_finite() {
                return Err(self.invalid(&format!("{key}[{i}]"), x, "a finite number"));
            }
        }
        Ok(v)
    }

    pub fn positive_array<const K: usize>(
        &self,
        key: &str,
        v: [f64; K],
    ) -> Result<[f64; K], ConfigError> {
        for (i, x) in v.iter().enumerate() {
            self.positive(&format!("{key}[{i}]"), *x)?;
        }
        Ok(v)
    }

    /// A keypoint interval: `0 < v <= MAX_INTERVAL_S`.
    pub fn within_interval(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 && v <= MAX_INTERVAL_S {
            Ok(v)
        } else {
            Err(self.invalid(key, v, &format!("(0, {MAX_INTERVAL_S}] s")))
        }
    }

    /// `lo <= v < hi`.
    pub fn within_half_open(
        &self,
        key: &str,
        v: f64,
        lo: f64,
        hi: f64,
    ) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= lo && v < hi {
            Ok(v)
        } else {
            Err(self.invalid(key, v, &format!("[{lo}, {hi})")))
        }
    }

    /// `lo < hi`, both finite; the error names the lower key.
    pub fn ordered(&self, lo_key: &str, lo: f64, hi_key: &str, hi: f64) -> Result<(), ConfigError> {
        self.finite(lo_key, lo)?;
        self.finite(hi_key, hi)?;
        if lo < hi {
            Ok(())
        } else {
            Err(self.invalid(lo_key, lo, &format!("< {hi_key} = {hi}")))
        }
    }
}
