//! `machine.toml` -> [`MachineParams`].

use std::path::Path;

use planner_core::params::{
    ArmLinkParams, BucketShape, CylinderParams, HydraulicParams, JointLimits, MachineParams,
    MassProperties, SwingMotorParams, SwingParams,
};
use serde::Deserialize;

use crate::check::Checker;
use crate::{parse_toml, read, ConfigError};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMachine {
    swing: RawSwing,
    boom: RawBoom,
    stick: RawLinkFields,
    bucket: RawBucket,
    limits: RawLimits,
    hydraulics: RawHydraulics,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSwing {
    mass: f64,
    com: [f64; 3],
    inertia_com: [f64; 3],
    q_min: f64,
    q_max: f64,
    velocity_max: f64,
    torque_max: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBoom {
    foot: [f64; 2],
    length: f64,
    mass: f64,
    com_along: f64,
    com_offset: f64,
    inertia_com: [f64; 3],
    q_min: f64,
    q_max: f64,
    velocity_max: f64,
    torque_max: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLinkFields {
    length: f64,
    mass: f64,
    com_along: f64,
    com_offset: f64,
    inertia_com: [f64; 3],
    q_min: f64,
    q_max: f64,
    velocity_max: f64,
    torque_max: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBucket {
    length: f64,
    mass: f64,
    com_along: f64,
    com_offset: f64,
    inertia_com: [f64; 3],
    q_min: f64,
    q_max: f64,
    velocity_max: f64,
    torque_max: f64,
    width: f64,
    bottom_length: f64,
    back_length: f64,
    heel: [f64; 2],
    tip: [f64; 2],
    heading: [f64; 2],
    capacity: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    gravity: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHydraulics {
    supply_pressure: f64,
    tank_pressure: f64,
    pump_flow_max: f64,
    oil_density: f64,
    bulk_modulus: f64,
    discharge_coefficient: f64,
    boom: RawCylinder,
    stick: RawCylinder,
    bucket: RawCylinder,
    swing: RawSwingMotor,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCylinder {
    a: f64,
    b: f64,
    alpha0: f64,
    sign: i64,
    bore: f64,
    rod: f64,
    count: i64,
    length_min: f64,
    length_max: f64,
    valve_area_max: f64,
    spool_time_constant: f64,
    friction_viscous: f64,
    friction_coulomb: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSwingMotor {
    displacement: f64,
    gear_ratio: f64,
    efficiency: f64,
}

/// Reads and validates a `machine.toml`.
pub fn load_machine(path: &Path) -> Result<MachineParams, ConfigError> {
    let text = read(path)?;
    parse_machine(&text, &path.display().to_string())
}

/// Parses and validates the text of a `machine.toml`; `file` names it in errors.
pub fn parse_machine(text: &str, file: &str) -> Result<MachineParams, ConfigError> {
    let raw: RawMachine = parse_toml(text, file)?;
    let c = Checker { file };
    let limits = |sec: &str, q_min, q_max, velocity_max, torque_max| {
        c.ordered(
            &format!("{sec}.q_min"),
            q_min,
            &format!("{sec}.q_max"),
            q_max,
        )?;
        Ok::<_, ConfigError>(JointLimits {
            q_min,
            q_max,
            velocity_max: c.positive(&format!("{sec}.velocity_max"), velocity_max)?,
            torque_max: c.positive(&format!("{sec}.torque_max"), torque_max)?,
        })
    };

    let s = &raw.swing;
    let swing = SwingParams {
        mass: MassProperties {
            mass: c.positive("swing.mass", s.mass)?,
            com: c.finite_array("swing.com", s.com)?,
            inertia_com: c.positive_array("swing.inertia_com", s.inertia_com)?,
        },
        limits: limits("swing", s.q_min, s.q_max, s.velocity_max, s.torque_max)?,
    };

    let arm = |sec: &str, l: &RawLinkFields| {
        let length = c.positive(&format!("{sec}.length"), l.length)?;
        let along = c.within(&format!("{sec}.com_along"), l.com_along, 0.0, 1.0)?;
        let offset = c.finite(&format!("{sec}.com_offset"), l.com_offset)?;
        Ok::<_, ConfigError>(ArmLinkParams {
            length,
            mass: MassProperties {
                mass: c.positive(&format!("{sec}.mass"), l.mass)?,
                // Link frame: x along the pin line, z = x turned +90 deg in the plane.
                com: [along * length, 0.0, offset],
                inertia_com: c.positive_array(&format!("{sec}.inertia_com"), l.inertia_com)?,
            },
            limits: limits(sec, l.q_min, l.q_max, l.velocity_max, l.torque_max)?,
        })
    };
    let rb = &raw.boom;
    let boom = arm(
        "boom",
        &RawLinkFields {
            length: rb.length,
            mass: rb.mass,
            com_along: rb.com_along,
            com_offset: rb.com_offset,
            inertia_com: rb.inertia_com,
            q_min: rb.q_min,
            q_max: rb.q_max,
            velocity_max: rb.velocity_max,
            torque_max: rb.torque_max,
        },
    )?;
    let stick = arm("stick", &raw.stick)?;
    let b = &raw.bucket;
    let bucket = arm(
        "bucket",
        &RawLinkFields {
            length: b.length,
            mass: b.mass,
            com_along: b.com_along,
            com_offset: b.com_offset,
            inertia_com: b.inertia_com,
            q_min: b.q_min,
            q_max: b.q_max,
            velocity_max: b.velocity_max,
            torque_max: b.torque_max,
        },
    )?;
    let bucket_shape = bucket_shape(&c, b)?;

    let h = &raw.hydraulics;
    let supply_pressure = c.positive("hydraulics.supply_pressure", h.supply_pressure)?;
    let tank_pressure = c.non_negative("hydraulics.tank_pressure", h.tank_pressure)?;
    if tank_pressure >= supply_pressure {
        return Err(c.invalid(
            "hydraulics.tank_pressure",
            tank_pressure,
            &format!("< hydraulics.supply_pressure = {supply_pressure}"),
        ));
    }
    let hydraulics = HydraulicParams {
        supply_pressure,
        tank_pressure,
        pump_flow_max: c.positive("hydraulics.pump_flow_max", h.pump_flow_max)?,
        oil_density: c.positive("hydraulics.oil_density", h.oil_density)?,
        bulk_modulus: c.positive("hydraulics.bulk_modulus", h.bulk_modulus)?,
        discharge_coefficient: c.within(
            "hydraulics.discharge_coefficient",
            h.discharge_coefficient,
            0.01,
            1.0,
        )?,
        boom: cylinder(&c, "hydraulics.boom", &h.boom)?,
        stick: cylinder(&c, "hydraulics.stick", &h.stick)?,
        bucket: cylinder(&c, "hydraulics.bucket", &h.bucket)?,
        swing: SwingMotorParams {
            displacement: c.positive("hydraulics.swing.displacement", h.swing.displacement)?,
            gear_ratio: c.positive("hydraulics.swing.gear_ratio", h.swing.gear_ratio)?,
            efficiency: c.within("hydraulics.swing.efficiency", h.swing.efficiency, 1e-3, 1.0)?,
        },
    };

    Ok(MachineParams {
        gravity: c.positive("limits.gravity", raw.limits.gravity)?,
        swing,
        boom_foot: c.finite_array("boom.foot", raw.boom.foot)?,
        boom,
        stick,
        bucket,
        bucket_shape,
        hydraulics,
    })
}

/// Tolerance on the stated plate lengths and heading against the heel and tip, m.
const SHAPE_TOL: f64 = 2e-3;

fn bucket_shape(c: &Checker<'_>, b: &RawBucket) -> Result<BucketShape, ConfigError> {
    let heel = c.finite_array("bucket.heel", b.heel)?;
    let tip = c.finite_array("bucket.tip", b.tip)?;
    let heading = c.finite_array("bucket.heading", b.heading)?;
    let width = c.positive("bucket.width", b.width)?;
    let bottom_length = c.positive("bucket.bottom_length", b.bottom_length)?;
    let back_length = c.positive("bucket.back_length", b.back_length)?;
    let capacity = c.positive("bucket.capacity", b.capacity)?;
    // The tip lies on the bucket frame's x axis at the link length.
    if (tip[0] - b.length).abs() > 1e-6 || tip[1].abs() > 1e-9 {
        return Err(c.invalid(
            "bucket.tip",
            format!("[{}, {}]", tip[0], tip[1]),
            &format!("[bucket.length = {}, 0.0]", b.length),
        ));
    }
    // Pin (origin), heel and tip must span a real triangle: the two plates.
    let cross = tip[0] * heel[1] - tip[1] * heel[0];
    let scale = b.length * b.length;
    if cross.abs() < 1e-3 * scale {
        return Err(c.invalid(
            "bucket.heel",
            format!("[{}, {}]", heel[0], heel[1]),
            "a point off the pin-tip line (pin, heel and tip must form a triangle)",
        ));
    }
    let d_bottom = ((tip[0] - heel[0]).powi(2) + (tip[1] - heel[1]).powi(2)).sqrt();
    if (d_bottom - bottom_length).abs() > SHAPE_TOL {
        return Err(c.invalid(
            "bucket.bottom_length",
            bottom_length,
            &format!("|tip - heel| = {d_bottom:.4} within {SHAPE_TOL} m"),
        ));
    }
    let d_back = (heel[0].powi(2) + heel[1].powi(2)).sqrt();
    if (d_back - back_length).abs() > SHAPE_TOL {
        return Err(c.invalid(
            "bucket.back_length",
            back_length,
            &format!("|heel - pin| = {d_back:.4} within {SHAPE_TOL} m"),
        ));
    }
    let ux = (tip[0] - heel[0]) / d_bottom;
    let uz = (tip[1] - heel[1]) / d_bottom;
    let hn = (heading[0].powi(2) + heading[1].powi(2)).sqrt();
    if hn < 1e-9
        || ((heading[0] / hn - ux).powi(2) + (heading[1] / hn - uz).powi(2)).sqrt() > SHAPE_TOL
    {
        return Err(c.invalid(
            "bucket.heading",
            format!("[{}, {}]", heading[0], heading[1]),
            &format!("the heel-to-tip direction [{ux:.4}, {uz:.4}]"),
        ));
    }
    Ok(BucketShape {
        width,
        bottom_length,
        back_length,
        heel,
        tip,
        heading: [heading[0] / hn, heading[1] / hn],
        capacity,
    })
}

fn cylinder(c: &Checker<'_>, sec: &str, h: &RawCylinder) -> Result<CylinderParams, ConfigError> {
    let k = |name: &str| format!("{sec}.{name}");
    if h.sign != 1 && h.sign != -1 {
        return Err(c.invalid(&k("sign"), h.sign, "+1 or -1"));
    }
    if !(1..=8).contains(&h.count) {
        return Err(c.invalid(&k("count"), h.count, "an integer in [1, 8]"));
    }
    let bore = c.positive(&k("bore"), h.bore)?;
    let rod = c.positive(&k("rod"), h.rod)?;
    if rod >= bore {
        return Err(c.invalid(&k("rod"), rod, &format!("< {} = {bore}", k("bore"))));
    }
    let length_min = c.positive(&k("length_min"), h.length_min)?;
    let length_max = c.positive(&k("length_max"), h.length_max)?;
    c.ordered(&k("length_min"), length_min, &k("length_max"), length_max)?;
    Ok(CylinderParams {
        a: c.positive(&k("a"), h.a)?,
        b: c.positive(&k("b"), h.b)?,
        alpha0: c.finite(&k("alpha0"), h.alpha0)?,
        sign: h.sign as f64,
        bore,
        rod,
        count: h.count as u32,
        length_min,
        length_max,
        valve_area_max: c.positive(&k("valve_area_max"), h.valve_area_max)?,
        spool_time_constant: c.positive(&k("spool_time_constant"), h.spool_time_constant)?,
        friction_viscous: c.non_negative(&k("friction_viscous"), h.friction_viscous)?,
        friction_coulomb: c.non_negative(&k("friction_coulomb"), h.friction_coulomb)?,
    })
}
