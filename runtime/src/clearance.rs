//! Ground clearance of the transfer moves.
//!
//! The planner checks the dig, keypoints a to the last lift keypoint,
//! against the terrain. The moves the cycle loop adds around it are straight
//! lines in joint space that nobody planned: dump pose to the entry, the
//! last lift keypoint to the dump pose, a stop pose to the dump pose. A
//! straight joint line draws a curved bucket path, which could cut through a
//! mound or the near wall of a pit on the way. So before a motion is handed
//! over, each such move is sampled and the bucket's tip, heel and pin must
//! stay above the ground, except within [`GROUND_MARGIN`] of the lower of
//! its two ends (a move onto the entry ends with the tip on the surface).
//! A move that fails is tried lifted over the pit ([`crate::transfer`]).

use planner_core::constraints::keypoint_geometry;
use planner_core::model::{Data, Model};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::Trajectory;

/// How far below the lower of its ends (or the surface) a transfer move
/// may take a bucket point, m: the tip's tracking error in a transfer is
/// of this order, and the entry itself lies on the surface to within the
/// planner's tolerance.
pub const GROUND_MARGIN: f64 = 0.02;

/// Samples per transfer move (and its two ends): at the loop's transfer
/// speeds a bucket point moves less than 5 cm between two.
pub const SAMPLES: usize = 100;

/// The lowest bucket point of a move, relative to the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lowest {
    /// Height above the ground, m (negative: below it).
    pub height: f64,
    /// Time into the move, s.
    pub time: f64,
    /// `tip`, `heel` or `pin`.
    pub part: &'static str,
    /// Where, m from the swing axis.
    pub r: f64,
}

/// The bucket points a transfer move is checked at.
const PARTS: [&str; 3] = ["tip", "heel", "pin"];

/// Height above `ground` and `r` of the tip, heel and pin at pose `q`, m.
fn heights(
    model: &Model,
    data: &mut Data,
    ground: &DefaultTerrain,
    q: &[f64; 4],
) -> [(f64, f64); 3] {
    let g = keypoint_geometry(model, data, q);
    [g.tip, g.heel, g.pin].map(|p| (p.z - ground.height(p.r), p.r))
}

/// Walks `transfer` at [`SAMPLES`] + 1 instants and returns the point
/// that most undercuts `floor` (per part, m above the ground), as the
/// height below the floor, and where it is.
fn deepest_below(
    model: &Model,
    data: &mut Data,
    ground: &DefaultTerrain,
    transfer: &Trajectory,
    floor: [f64; 3],
) -> Result<(f64, Lowest), String> {
    let total = transfer.total_time();
    let mut worst: Option<(f64, Lowest)> = None;
    for i in 0..=SAMPLES {
        // `total * i / SAMPLES` may round past `total` at the end.
        let t = (total * i as f64 / SAMPLES as f64).min(total);
        let (q, _, _) = transfer.sample(t).map_err(|e| e.to_string())?;
        for (p, (h, r)) in heights(model, data, ground, &q).into_iter().enumerate() {
            let under = floor[p] - h;
            // A NaN height (a broken pose) counts as the worst.
            if worst.is_none_or(|(w, _)| under.is_nan() || under > w) {
                let at = Lowest {
                    height: h,
                    time: t,
                    part: PARTS[p],
                    r,
                };
                worst = Some((under, at));
            }
        }
    }
    worst.ok_or_else(|| "empty transfer move".into())
}

/// The lowest bucket point along `transfer` (sampled [`SAMPLES`] times).
#[cfg(test)]
pub fn lowest_point(
    model: &Model,
    data: &mut Data,
    ground: &DefaultTerrain,
    transfer: &Trajectory,
) -> Result<Lowest, String> {
    deepest_below(model, data, ground, transfer, [0.0; 3]).map(|(_, low)| low)
}

/// `Ok` when `transfer` (called `what` in the error) keeps the bucket's
/// tip, heel and pin above `ground`, each to within [`GROUND_MARGIN`] below
/// the lower of its own two ends (a move from a stop in the dig starts in
/// the soil; a move onto the entry ends with the tip on the surface).
pub fn check_transfer(
    model: &Model,
    data: &mut Data,
    ground: &DefaultTerrain,
    what: &str,
    transfer: &Trajectory,
) -> Result<(), String> {
    let k = transfer.keypoints();
    let (Some(first), Some(last)) = (k.first(), k.last()) else {
        return Err(format!("{what}: no poses"));
    };
    let (a, b) = (
        heights(model, data, ground, first),
        heights(model, data, ground, last),
    );
    let floor: [f64; 3] = core::array::from_fn(|p| a[p].0.min(b[p].0).min(0.0) - GROUND_MARGIN);
    let (under, low) = deepest_below(model, data, ground, transfer, floor)?;
    if under <= 0.0 {
        return Ok(());
    }
    Err(format!(
        "{what} would take the bucket {} {:.3} m into the ground at r = {:.2} m, {:.2} s in",
        low.part, -low.height, low.r, low.time
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner_core::trajectory::InterpolationMode;

    /// The model, the dump pose and Exp I's initial keypoints.
    fn setup() -> (Model, [f64; 4], Vec<[f64; 4]>) {
        let cfg = excavator_config::Config::load_default().expect("config/");
        let model = Model::new(&cfg.machine).expect("model");
        let sc = cfg
            .scenario("exp1_constraint_satisfaction")
            .expect("scenario");
        let rt = cfg.runtime().expect("runtime.toml");
        let k = sc.params.initial_keypoints.to_vec();
        (model, rt.cycle.dump_pose, k)
    }

    fn transfer(a: [f64; 4], b: [f64; 4]) -> Trajectory {
        Trajectory::new(InterpolationMode::Smooth, 8, &[a, b], &[2.0]).expect("move")
    }

    #[test]
    fn the_move_from_the_dump_pose_onto_the_entry_clears_flat_ground() {
        let (model, dump, k) = setup();
        let entry = k[0];
        let mut data = Data::new(&model);
        let flat = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap();
        let m = transfer(dump, entry);
        check_transfer(&model, &mut data, &flat, "the move to the entry", &m).unwrap();
        // Its lowest point is the entry itself, the tip on the surface.
        let low = lowest_point(&model, &mut data, &flat, &m).unwrap();
        assert_eq!((low.part, low.time), ("tip", 2.0), "{low:?}");
        assert!(low.height.abs() < 1e-3, "{low:?}");
        check_transfer(
            &model,
            &mut data,
            &flat,
            "the move to the dump pose",
            &transfer(entry, dump),
        )
        .unwrap();
        // A duration whose last sample time rounds past the end (a
        // transfer of the shipped config's once did).
        let odd = Trajectory::new(
            InterpolationMode::Smooth,
            8,
            &[dump, entry],
            &[3.4576475987569038],
        )
        .unwrap();
        check_transfer(&model, &mut data, &flat, "the move to the entry", &odd).unwrap();
    }

    #[test]
    fn a_straight_move_between_two_surface_points_cuts_the_soil_and_is_named() {
        let (model, _, k) = setup();
        let mut data = Data::new(&model);
        let flat = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap();
        // Entry a (r = 7.37 m) to soil exit d (5.39 m), both on the surface:
        // in joint space a straight line, for the bucket a cut.
        let m = transfer(k[0], k[4]);
        let low = lowest_point(&model, &mut data, &flat, &m).unwrap();
        assert!(low.height < -0.1, "{low:?}");
        assert!(low.r > 5.39 && low.r < 7.37, "{low:?}");
        let e = check_transfer(&model, &mut data, &flat, "the move to the entry", &m).unwrap_err();
        assert!(
            e.starts_with("the move to the entry would take the bucket "),
            "{e}"
        );
        let r: f64 = e
            .split("at r = ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("no r in {e}"));
        assert!(r > 5.39 && r < 7.37, "{e}");
        // Lowered by more than that cut, the same ground passes.
        let pit = DefaultTerrain::new(&[
            [3.0, 0.0],
            [5.0, 0.0],
            [5.2, -2.0],
            [7.6, -2.0],
            [7.8, 0.0],
            [12.0, 0.0],
        ])
        .unwrap();
        let ends_in_air = check_transfer(&model, &mut data, &pit, "the move", &m);
        assert!(ends_in_air.is_ok(), "{ends_in_air:?}");
    }

    #[test]
    fn a_move_from_a_pose_in_the_ground_is_judged_against_its_own_ends() {
        let (model, dump, k) = setup();
        let entry = k[0];
        let mut data = Data::new(&model);
        // Ground 30 cm above the entry: the move to the dump pose starts
        // with the tip in the soil (as after a stop in a dig) and rises.
        let ground = DefaultTerrain::new(&[[3.0, 0.3], [12.0, 0.3]]).unwrap();
        let m = transfer(entry, dump);
        let low = lowest_point(&model, &mut data, &ground, &m).unwrap();
        assert!(low.height < -0.25 && low.time < 0.5, "{low:?}");
        check_transfer(&model, &mut data, &ground, "the move", &m).unwrap();
    }
}
