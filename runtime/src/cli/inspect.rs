//! `excavator inspect fk|id`: the model's numbers, as JSON, for checking by hand.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use excavator_config::Config;
use planner_core::dynamics::{rnea, ExternalWrench};
use planner_core::kinematics::{forward_kinematics, heading, plane_coordinates, tip_jacobian_body};
use planner_core::model::{Data, Model};
use planner_core::params::{joint::NAMES, SoilSmoothing};
use planner_core::soil::bucket_soil;
use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
use planner_core::spatial::Transform;
use planner_core::terrain::DefaultTerrain;
use serde_json::{json, Value};

use super::parse_vector;

fn joints(s: &str) -> Result<[f64; 4], String> {
    parse_vector::<4>(s, "swing,boom,stick,bucket")
}

fn wrench(s: &str) -> Result<[f64; 6], String> {
    parse_vector::<6>(s, "fx,fy,fz,mx,my,mz in the tip frame, N and N m")
}

/// Which evaluation.
#[derive(Debug, Subcommand)]
pub enum Inspect {
    /// Link frames, tip pose, heading and tip Jacobian at q.
    Fk(FkArgs),
    /// Joint torques at (q, qd, qdd), with an optional tip wrench or soil.
    Id(IdArgs),
}

/// `inspect fk`.
#[derive(Debug, Args)]
pub struct FkArgs {
    /// Joint angles swing,boom,stick,bucket (rad).
    #[arg(long, value_parser = joints, allow_hyphen_values = true)]
    q: [f64; 4],
}

/// `inspect id`.
#[derive(Debug, Args)]
pub struct IdArgs {
    /// Joint angles swing,boom,stick,bucket (rad).
    #[arg(long, value_parser = joints, allow_hyphen_values = true)]
    q: [f64; 4],
    /// Joint velocities (rad/s); default zero.
    #[arg(long, value_parser = joints, allow_hyphen_values = true)]
    qd: Option<[f64; 4]>,
    /// Joint accelerations (rad/s^2); default zero.
    #[arg(long, value_parser = joints, allow_hyphen_values = true)]
    qdd: Option<[f64; 4]>,
    /// A wrench on the bucket at the tip frame B: fx,fy,fz,mx,my,mz (B's axes).
    #[arg(long, value_parser = wrench, allow_hyphen_values = true, conflicts_with = "soil")]
    tip_wrench: Option<[f64; 6]>,
    /// Soil preset of soils.toml for the paper's soil wrench (flat ground at
    /// z = 0 unless --scenario gives the terrain).
    #[arg(long)]
    soil: Option<String>,
    /// Scenario file (or name in config/scenarios): its terrain, and its soil
    /// unless --soil names another.
    #[arg(long)]
    scenario: Option<PathBuf>,
}

/// Runs `inspect`.
pub fn run(config: &Config, cmd: Inspect) -> Result<(), String> {
    let model = Model::new(&config.machine).map_err(|e| e.to_string())?;
    let mut data = Data::new(&model);
    let out = match cmd {
        Inspect::Fk(a) => fk(&model, &mut data, &a)?,
        Inspect::Id(a) => id(config, &model, &mut data, &a)?,
    };
    super::print_json(&out)
}

fn frame(t: &Transform) -> Value {
    let r = t.rotation;
    json!({
        "position": [t.translation.x, t.translation.y, t.translation.z],
        "rotation": [[r[(0, 0)], r[(0, 1)], r[(0, 2)]], [r[(1, 0)], r[(1, 1)], r[(1, 2)]], [r[(2, 0)], r[(2, 1)], r[(2, 2)]]],
    })
}

fn fk(model: &Model, data: &mut Data, a: &FkArgs) -> Result<Value, String> {
    forward_kinematics(model, data, &a.q).map_err(|e| format!("--q: {e}"))?;
    let links: serde_json::Map<String, Value> = NAMES
        .iter()
        .zip(data.link.iter())
        .map(|(n, t)| (n.to_string(), frame(t)))
        .collect();
    let dh = heading(model, data);
    let jb = tip_jacobian_body(data);
    let rz = plane_coordinates(&data.tip.translation);
    Ok(json!({
        "q": a.q,
        "units": "m, rad; frames in the base frame O (x forward, y left, z up)",
        "links": links,
        "tip": frame(&data.tip),
        "tip_plane_rz": rz,
        "heading": [dh.x, dh.y, dh.z],
        "heading_deg_from_r": dh.z.atan2(dh.x.hypot(dh.y)).to_degrees(),
        "tip_jacobian_body_rows_w_v": (0..6).map(|r| (0..4).map(|c| jb[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
    }))
}

fn id(config: &Config, model: &Model, data: &mut Data, a: &IdArgs) -> Result<Value, String> {
    let qd = a.qd.unwrap_or([0.0; 4]);
    let qdd = a.qdd.unwrap_or([0.0; 4]);
    let scenario = match &a.scenario {
        Some(p) => Some(
            config
                .scenario(&p.display().to_string())
                .map_err(|e| e.to_string())?,
        ),
        None => None,
    };
    let soil_name = a
        .soil
        .clone()
        .or_else(|| scenario.as_ref().map(|s| s.soil_name.clone()));
    let mut out = json!({ "q": a.q, "qd": qd, "qdd": qdd, "units": "N m; wrench N, N m" });
    let tau = if let Some(name) = soil_name {
        let soil = *config.soils.get(&name).ok_or_else(|| {
            format!(
                "--soil: {name:?} is not in soils.toml ({:?})",
                config.soils.keys().collect::<Vec<_>>()
            )
        })?;
        let smoothing = SoilSmoothing::default();
        let (sm, elements) =
            bucket_soil(&config.machine, soil, smoothing).map_err(|e| format!("{e:?}"))?;
        let points: Vec<[f64; 2]> = match &scenario {
            Some(s) => s.params.terrain.to_vec(),
            None => vec![[0.0, 0.0], [20.0, 0.0]],
        };
        let terrain = DefaultTerrain::new(&points).map_err(|e| format!("terrain: {e:?}"))?;
        let ctx = SoilContext {
            soil: &sm,
            surface: &terrain,
            elements: &elements,
        };
        let (tau, load) =
            rnea_with_soil(model, data, &ctx, &a.q, &qd, &qdd).map_err(|e| e.to_string())?;
        out["soil"] = json!({
            "preset": name,
            "smoothing": { "eps_v": smoothing.eps_v, "eps_h": smoothing.eps_h, "elements_per_plate": smoothing.elements_per_plate },
            "terrain": points,
            "wrench_tip_frame": { "force": [load.tip.f.x, load.tip.f.y, load.tip.f.z], "moment": [load.tip.m.x, load.tip.m.y, load.tip.m.z] },
            "wrench_base_frame": { "force": [load.base.f.x, load.base.f.y, load.base.f.z], "moment_about_origin": [load.base.m.x, load.base.m.y, load.base.m.z] },
        });
        tau
    } else {
        let ext = match a.tip_wrench {
            Some(w) => ExternalWrench::Tip {
                force: [w[0], w[1], w[2]],
                moment: [w[3], w[4], w[5]],
            },
            None => ExternalWrench::None,
        };
        if let Some(w) = a.tip_wrench {
            out["tip_wrench"] =
                json!({ "force": [w[0], w[1], w[2]], "moment": [w[3], w[4], w[5]] });
        }
        rnea(model, data, &a.q, &qd, &qdd, &ext).map_err(|e| e.to_string())?
    };
    let limits = &model.limits;
    out["torque"] = json!(tau);
    out["torque_limit"] = json!(limits.iter().map(|l| l.torque_max).collect::<Vec<_>>());
    out["tip"] = frame(&data.tip);
    Ok(out)
}
