//! Plain parameter structs: the machine, the soil and the dig task as numbers.
//!
//! These are what a host-side loader (`excavator-config`) fills from
//! `config/*.toml`; planner-core itself never parses text. Every field is in
//! SI units. Frames and angle conventions are those of the header of
//! `config/machine.toml`:
//!
//! * base frame O: origin on the swing axis at ground level, x forward, y left,
//!   z up;
//! * joint 0 (swing) rotates about +z; joints 1..3 (boom, stick, bucket) about
//!   the excavation plane's -y axis, so a positive angle turns a link from +r
//!   towards +z;
//! * each arm link's frame sits on its proximal pin, x along the pin-to-pin
//!   line, z = x turned +90 deg in the excavation plane, y = z x x.

/// Number of joints: swing, boom, stick, bucket.
pub const NJ: usize = 4;

/// Index of each joint in joint vectors.
pub mod joint {
    /// Swing (about +z).
    pub const SWING: usize = 0;
    /// Boom (about -y, on the boom foot pin).
    pub const BOOM: usize = 1;
    /// Stick (about -y, on the stick pin).
    pub const STICK: usize = 2;
    /// Bucket (about -y, on the bucket pin).
    pub const BUCKET: usize = 3;
    /// Names, in joint order, as used in reports and error messages.
    pub const NAMES: [&str; super::NJ] = ["swing", "boom", "stick", "bucket"];
}

/// Position, speed and effort limits of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limit, rad.
    pub q_min: f64,
    /// Upper position limit, rad.
    pub q_max: f64,
    /// Speed limit |qd|, rad/s.
    pub velocity_max: f64,
    /// Torque limit |tau|, N m.
    pub torque_max: f64,
}

/// Mass properties of one rigid link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the link frame, m.
    pub com: [f64; 3],
    /// Principal moments of inertia about the COM along the link frame axes
    /// (x, y, z), kg m^2.
    pub inertia_com: [f64; 3],
}

/// The upper structure (cabin, counterweight) turning with joint 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingParams {
    /// Mass properties in the swing frame (= O at q0 = 0).
    pub mass: MassProperties,
    /// Joint limits.
    pub limits: JointLimits,
}

/// One arm link (boom, stick or bucket) as a line from its proximal pin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmLinkParams {
    /// Pin-to-pin length (bucket: pin to tooth tip), m.
    pub length: f64,
    /// Mass properties in the link frame.
    pub mass: MassProperties,
    /// Joint limits.
    pub limits: JointLimits,
}

/// Bucket geometry in the bucket link frame (x: pin to tip, z: back shell side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BucketShape {
    /// Width normal to the excavation plane, m.
    pub width: f64,
    /// Length of the bottom (separation) plate, tip to heel, m.
    pub bottom_length: f64,
    /// Length of the back plate, heel to pin, m.
    pub back_length: f64,
    /// Heel (x, z), m.
    pub heel: [f64; 2],
    /// Tooth tip (x, z), m.
    pub tip: [f64; 2],
    /// Heading direction d_h^B (along the tooth, heel to tip), unit (x, z).
    pub heading: [f64; 2],
    /// Nominal heaped capacity, m^3.
    pub capacity: f64,
}

/// One arm cylinder and its triangle linkage (see `machine.toml` `[hydraulics]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderParams {
    /// Joint to cylinder base pin on the parent link, m.
    pub a: f64,
    /// Joint to rod-end pin on the child link, m.
    pub b: f64,
    /// Triangle angle at q = 0, rad: alpha = alpha0 + sign q.
    pub alpha0: f64,
    /// +1 if extending the cylinder increases q, else -1.
    pub sign: f64,
    /// Piston diameter, m.
    pub bore: f64,
    /// Rod diameter, m.
    pub rod: f64,
    /// Number of cylinders acting in parallel.
    pub count: u32,
    /// Pin-to-pin length at the retracted end stop, m.
    pub length_min: f64,
    /// Pin-to-pin length at the extended end stop, m.
    pub length_max: f64,
    /// Orifice area of one metering edge at full spool stroke, m^2.
    pub valve_area_max: f64,
    /// First-order spool lag, s.
    pub spool_time_constant: f64,
    /// Viscous friction at the rod, N s/m.
    pub friction_viscous: f64,
    /// Coulomb friction at the rod, N.
    pub friction_coulomb: f64,
}

/// The swing drive: hydraulic motor through a reduction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingMotorParams {
    /// Motor displacement, m^3/rad.
    pub displacement: f64,
    /// Motor rad per swing rad.
    pub gear_ratio: f64,
    /// Efficiency applied to torque and flow (0, 1].
    pub efficiency: f64,
}

/// Hydraulic supply and the actuators of every axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HydraulicParams {
    /// Main relief / supply pressure, Pa.
    pub supply_pressure: f64,
    /// Tank pressure, Pa.
    pub tank_pressure: f64,
    /// Pump flow limit, m^3/s.
    pub pump_flow_max: f64,
    /// Oil density, kg/m^3.
    pub oil_density: f64,
    /// Effective bulk modulus, Pa.
    pub bulk_modulus: f64,
    /// Orifice discharge coefficient.
    pub discharge_coefficient: f64,
    /// Boom cylinders.
    pub boom: CylinderParams,
    /// Stick cylinder.
    pub stick: CylinderParams,
    /// Bucket cylinder (equivalent triangle of the four-bar).
    pub bucket: CylinderParams,
    /// Swing motor.
    pub swing: SwingMotorParams,
}

/// The whole reference machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MachineParams {
    /// Gravitational acceleration (acts along -z), m/s^2.
    pub gravity: f64,
    /// Upper structure.
    pub swing: SwingParams,
    /// Boom foot pin (r, z) in the excavation plane, m.
    pub boom_foot: [f64; 2],
    /// Boom.
    pub boom: ArmLinkParams,
    /// Stick.
    pub stick: ArmLinkParams,
    /// Bucket.
    pub bucket: ArmLinkParams,
    /// Bucket shape.
    pub bucket_shape: BucketShape,
    /// Hydraulics.
    pub hydraulics: HydraulicParams,
}

impl MachineParams {
    /// Joint limits in joint order.
    pub fn limits(&self) -> [JointLimits; NJ] {
        [
            self.swing.limits,
            self.boom.limits,
            self.stick.limits,
            self.bucket.limits,
        ]
    }
}

/// Coefficients of the paper's soil-bucket force model (Table 2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoilParams {
    /// Soil density, kg/m^3.
    pub rho: f64,
    /// Scale of the hydrostatic pressure term.
    pub kp: f64,
    /// Velocity coefficient, Pa s/m.
    pub kv: f64,
    /// Friction coefficient.
    pub ks: f64,
}

/// Smoothing scales of the soil model (problem.md: reference 1e-3 each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoilSmoothing {
    /// Velocity norm smoothing, m/s: |v| -> sqrt(|v|^2 + eps_v^2).
    pub eps_v: f64,
    /// Depth smoothing, m: softplus depth and the sigmoid gate.
    pub eps_h: f64,
    /// Elements per bucket plate.
    pub elements_per_plate: usize,
}

impl Default for SoilSmoothing {
    fn default() -> Self {
        Self {
            eps_v: 1e-3,
            eps_h: 1e-3,
            elements_per_plate: 10,
        }
    }
}

/// Most points a terrain profile may have.
pub const MAX_TERRAIN_POINTS: usize = 64;
/// Most keypoints a trajectory may have.
pub const MAX_KEYPOINTS: usize = 10;

/// The dig: swept-volume and depth windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskParams {
    /// Lower bound of the swept volume, m^3.
    pub volume_min: f64,
    /// Upper bound of the swept volume, m^3.
    pub volume_max: f64,
    /// Z1: least depth of b and c below the terrain, m.
    pub depth_min: f64,
    /// Z2: greatest depth of b and c below the terrain, m.
    pub depth_max: f64,
}

/// Geometric constraint settings the paper leaves open.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintParams {
    /// Half-angle of the entry heading cone around -n, rad.
    pub entry_heading_tolerance: f64,
    /// Half-angle of the lift heading cone around +z, rad.
    pub lift_heading_tolerance: f64,
    /// Keypoint indices where the bucket lifts (heading up, clear of terrain).
    pub lift_keypoints: heapless::Vec<usize, MAX_KEYPOINTS>,
    /// Radial range [r_min, r_max] of the cut, m.
    pub dig_zone_r: [f64; 2],
}

/// Whether the time intervals between keypoints are optimised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntervalMode {
    /// Every interval stays at its initial value.
    Fixed,
    /// Intervals are decision variables within their bounds.
    Variable,
}

/// Timing of the keypoint trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingParams {
    /// Fixed or variable intervals.
    pub mode: IntervalMode,
    /// Every T_i at the start, s.
    pub initial_interval: f64,
    /// Lower bound of each T_i, s.
    pub interval_min: f64,
    /// Upper bound of each T_i, s.
    pub interval_max: f64,
}

/// One excavation scenario as numbers (the text fields stay on the host).
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioParams {
    /// Soil coefficients.
    pub soil: SoilParams,
    /// Terrain surface (r, z) in the excavation plane, r strictly increasing, m.
    pub terrain: heapless::Vec<[f64; 2], MAX_TERRAIN_POINTS>,
    /// Volume and depth windows.
    pub task: TaskParams,
    /// Heading cones, lift keypoints, dig zone.
    pub constraints: ConstraintParams,
    /// Intervals.
    pub timing: TimingParams,
    /// The scenario's own initial trajectory: keypoints [q0, q1, q2, q3], rad.
    pub initial_keypoints: heapless::Vec<[f64; NJ], MAX_KEYPOINTS>,
}
