//! Shared set-up of the hil-sim tests: the repository's configuration.
#![allow(dead_code)]

use excavator_config::{Config, Scenario};
use hil_sim::{Plant, PlantSettings};

pub fn config() -> Config {
    Config::load_default().expect("config/ loads")
}

pub fn scenario(cfg: &Config, name: &str) -> Scenario {
    cfg.scenario(name).expect("scenario loads")
}

/// A plant on the exp3 terrain with soil `soil`, at rest at `q0`.
pub fn plant(cfg: &Config, soil: &str, q0: [f64; 4]) -> Plant {
    let sc = scenario(cfg, "exp3_soft_soil");
    Plant::new(
        &cfg.machine,
        cfg.soils[soil],
        &sc.params.terrain,
        q0,
        PlantSettings::default(),
    )
    .expect("plant builds")
}

/// A carry pose above the ground (exp3's last keypoint).
pub const CARRY: [f64; 4] = [0.0, 0.28485, -1.46297, -2.37312];
/// A mid pose: arm out, bucket open, above the ground.
pub const MID: [f64; 4] = [0.0, 0.45, -1.6, -1.2];
