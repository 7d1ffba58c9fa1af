//! Shared test fixtures: the reference machine from `config/`, random states.
#![allow(dead_code)]

use planner_core::model::{JointVector, Model};
use planner_core::params::{MachineParams, NJ};

pub fn machine() -> MachineParams {
    excavator_config::Config::load_default()
        .expect("config/ loads")
        .machine
}

pub fn model() -> Model {
    Model::new(&machine()).expect("model builds")
}

/// Small deterministic generator (xorshift64*), so failures reproduce.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (x >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    /// A position inside the joint range (kept 1 % away from the limits).
    pub fn position(&mut self, m: &Model) -> JointVector {
        let mut q = [0.0; NJ];
        for (j, l) in m.limits.iter().enumerate() {
            let pad = 0.01 * (l.q_max - l.q_min);
            q[j] = self.uniform(l.q_min + pad, l.q_max - pad);
        }
        q
    }
    pub fn vector(&mut self, scale: f64) -> JointVector {
        let mut v = [0.0; NJ];
        for x in v.iter_mut() {
            *x = self.uniform(-scale, scale);
        }
        v
    }
}

/// max |a - b| / max(1, |b|) over all entries.
pub fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f64::max)
}
