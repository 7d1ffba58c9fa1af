//! `excavator`: the onboard process.
fn main() {}
