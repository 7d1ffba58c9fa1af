//! Shared set-up of the hil-sim tests: the repository's configuration.
#![allow(dead_code)]

use excavator_config::{Config, Scenario};
use hil_sim::{Plant, PlantSettings};
use planner_core::dynamics::{crba_pass, potential_energy};
use planner_core::kinematics::forward_kinematics_unchecked;
use planner_core::model::{Data, Model};

pub fn config() -> Config {
    Config::load_default().expect("config/ loads")
}

pub fn scenario(cfg: &Config, name: &str) -> Scenario {
    cfg.scenario(name).expect("scenario loads")
}

/// A plant on the exp3 terrain with soil `soil`, at rest at `q0`.
pub fn plant(cfg: &Config, soil: &str, q0: [f64; 4]) -> Plant {
    plant_with(cfg, soil, q0, PlantSettings::default())
}

/// [`plant`] with its own `settings`.
pub fn plant_with(cfg: &Config, soil: &str, q0: [f64; 4], settings: PlantSettings) -> Plant {
    let sc = scenario(cfg, "exp3_soft_soil");
    Plant::new(
        &cfg.machine,
        cfg.soils[soil],
        &sc.params.terrain,
        q0,
        settings,
    )
    .expect("plant builds")
}

/// The arm's kinetic plus potential energy at `(q, qd)`, J, from
/// planner-core's rigid-body model (independent of the plant's books).
pub fn arm_energy(model: &Model, data: &mut Data, q: &[f64; 4], qd: &[f64; 4]) -> f64 {
    forward_kinematics_unchecked(model, data, q);
    let pe = potential_energy(model, data);
    let m = crba_pass(data);
    let v = nalgebra::Vector4::from(*qd);
    0.5 * (v.transpose() * m * v)[0] + pe
}

/// A carry pose above the ground (exp3's last keypoint).
pub const CARRY: [f64; 4] = [0.0, 0.28485, -1.46297, -2.37312];
/// A mid pose: arm out, bucket open, above the ground.
pub const MID: [f64; 4] = [0.0, 0.45, -1.6, -1.2];
