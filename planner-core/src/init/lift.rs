//! The least-oil first lift point: where `k5` can go from the exit `d`.
//!
//! The search's fixed lift options put `k5` just above the exit. Far from
//! the machine that pose needs the stick steeply down to curl the bucket
//! into the lift cone, and the move from `d` then needs more oil than the
//! pump gives in one interval. The oil a move takes is at least
//! `sum_j A_j |l_j(q5_j) - l_j(qd_j)|` (each cylinder's length change times
//! the area it fills: the head side when extending, the annulus when
//! retracting), however it is timed, so the pose of the lift cone that
//! needs the least of it is the one to try.
//!
//! [`least_oil_lifts`] grids the boom and stick around the exit (every
//! joint within its speed limit for one interval); for each pair the bucket
//! angle nearest the exit's that puts the heading in the cone and tip, heel
//! and pin above the ground is the least-oil one, since a cylinder's length
//! is monotonic in its joint angle. The `K` poses of least oil come back,
//! best first, for the search's speed and pump checks. Bounded:
//! `(2 n + 1)^2` boom-stick pairs (`n = ceil(reach / LIFT_GRID_STEP)`), each
//! scanning at most the cone's width in bucket steps.

use super::ik::PlanarArm;
use crate::linkage::Linkage;
use crate::model::Model;
use crate::params::NJ;
use crate::terrain::DefaultTerrain;

/// Grid step of the boom, stick and bucket angles, rad.
pub const LIFT_GRID_STEP: f64 = 0.05;

/// The lift cone for `k5` as bounds on the unwrapped heading angle
/// `q1 + q2 + q3 + beta`, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct HeadingWindow {
    pub lo: f64,
    pub hi: f64,
}

impl HeadingWindow {
    /// The part of the lift cone `[cone_lo, cone_hi]` (any multiple of
    /// 2 pi) that a clockwise turn of `margin ..= pi - margin` from the
    /// exit's unwrapped heading `from` reaches, or `None`. The turn window
    /// is shorter than pi and the cone narrower than pi, so at most one copy
    /// of the cone meets it.
    pub fn clockwise_from(from: f64, cone_lo: f64, cone_hi: f64, margin: f64) -> Option<Self> {
        let (w_lo, w_hi) = (from - core::f64::consts::PI + margin, from - margin);
        let tau = core::f64::consts::TAU;
        let k = libm::floor((w_hi - cone_lo) / tau);
        for shift in [k, k - 1.0] {
            let lo = (cone_lo + shift * tau).max(w_lo);
            let hi = (cone_hi + shift * tau).min(w_hi);
            if lo <= hi {
                return Some(Self { lo, hi });
            }
        }
        None
    }
}

/// What a lift pose must meet besides the heading.
#[derive(Debug, Clone, Copy)]
pub(super) struct LiftLimits {
    /// Largest `|q5_j - qd_j|` per joint, rad (speed limit times interval).
    pub reach: [f64; NJ],
    /// Least height of tip, heel and pin above the terrain, m.
    pub clearance: f64,
}

/// A candidate `k5` and the least oil a move to it from the exit takes, m^3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct LiftPose {
    pub q: [f64; NJ],
    pub oil: f64,
}

/// Oil to move cylinder `c` from length `from` to `to`, m^3.
fn stroke_oil(c: &crate::linkage::Cylinder, from: f64, to: f64) -> f64 {
    let dl = to - from;
    if dl >= 0.0 {
        c.head_area * dl
    } else {
        -c.annulus_area * dl
    }
}

/// Up to `K` poses for `k5`, least oil first, from the exit `from`:
/// heading in `window`, joints inside their ranges and within
/// `limits.reach` of `from`, tip, heel and pin `limits.clearance` above
/// `terrain`. The swing stays at `from[0]`. Empty when none of the grid's
/// poses qualifies.
pub(super) fn least_oil_lifts<const K: usize>(
    arm: &PlanarArm,
    terrain: &DefaultTerrain,
    model: &Model,
    linkage: &Linkage,
    from: &[f64; NJ],
    window: HeadingWindow,
    limits: &LiftLimits,
) -> heapless::Vec<LiftPose, K> {
    let mut best: heapless::Vec<LiftPose, K> = heapless::Vec::new();
    let lim = &model.limits;
    let [boom, stick, bucket] = &linkage.cylinders;
    let l_from = [
        boom.at(from[1]).length,
        stick.at(from[2]).length,
        bucket.at(from[3]).length,
    ];
    let range = |j: usize| {
        (
            (from[j] - limits.reach[j]).max(lim[j].q_min),
            (from[j] + limits.reach[j]).min(lim[j].q_max),
        )
    };
    let steps = |j: usize| libm::ceil(limits.reach[j] / LIFT_GRID_STEP).clamp(0.0, 64.0) as i32;
    let (r1, r2, r3) = (range(1), range(2), range(3));
    let clear = |q: &[f64; NJ]| {
        let pose = arm.pose(q);
        [pose.tip, pose.heel, pose.pin]
            .iter()
            .all(|p| p[1] >= terrain.height(p[0]) + limits.clearance)
    };
    let (n1, n2) = (steps(1), steps(2));
    for i1 in -n1..=n1 {
        let q1 = from[1] + i1 as f64 * LIFT_GRID_STEP;
        if !(q1 >= r1.0 && q1 <= r1.1) {
            continue;
        }
        let oil1 = stroke_oil(boom, l_from[0], boom.at(q1).length);
        for i2 in -n2..=n2 {
            let q2 = from[2] + i2 as f64 * LIFT_GRID_STEP;
            if !(q2 >= r2.0 && q2 <= r2.1) {
                continue;
            }
            let oil12 = oil1 + stroke_oil(stick, l_from[1], stick.at(q2).length);
            if best.is_full() && best.last().is_some_and(|w| oil12 >= w.oil) {
                continue;
            }
            let lo = (window.lo - arm.beta - q1 - q2).max(r3.0);
            let hi = (window.hi - arm.beta - q1 - q2).min(r3.1);
            // A NaN bound (from a NaN exit) skips the pair.
            if lo.partial_cmp(&hi).is_none_or(|o| o.is_gt()) {
                continue;
            }
            // Outwards from the bucket angle nearest the exit's: the first
            // clear one is the grid's smallest bucket move for this pair,
            // by angle (curling and opening fill different areas, so the
            // least oil may be a step further on the other side).
            let q3_near = from[3].clamp(lo, hi);
            let n3 = libm::ceil((hi - lo) / LIFT_GRID_STEP).clamp(0.0, 128.0) as i32;
            let found = (0..=n3).find_map(|k| {
                let d = k as f64 * LIFT_GRID_STEP;
                [q3_near - d, q3_near + d]
                    .into_iter()
                    .take(if k == 0 { 1 } else { 2 })
                    .filter(|q3| *q3 >= lo && *q3 <= hi)
                    .map(|q3| [from[0], q1, q2, q3])
                    .find(|q| clear(q))
            });
            let Some(q) = found else { continue };
            let oil = oil12 + stroke_oil(bucket, l_from[2], bucket.at(q[3]).length);
            insert_sorted(&mut best, LiftPose { q, oil });
        }
    }
    best
}

/// Keeps `best` the `K` least-oil poses, sorted.
fn insert_sorted<const K: usize>(best: &mut heapless::Vec<LiftPose, K>, pose: LiftPose) {
    if !pose.oil.is_finite() {
        return;
    }
    let at = best
        .iter()
        .position(|w| pose.oil < w.oil)
        .unwrap_or(best.len());
    if at >= K {
        return;
    }
    if best.is_full() {
        best.pop();
    }
    // `at <= len < K` here, so the insert has room.
    let _ = best.insert(at, pose);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_takes_the_cone_copy_the_turn_reaches() {
        let cone = (
            -1.5 * core::f64::consts::PI - 0.5,
            -1.5 * core::f64::consts::PI + 0.5,
        );
        // Exit heading about -200 deg: the cone around -270 deg is 20-130 deg clockwise.
        let from = -200f64.to_radians();
        let w = HeadingWindow::clockwise_from(from, cone.0, cone.1, 0.02).unwrap();
        assert!((w.hi - cone.1).abs() < 1e-12 && (w.lo - cone.0).abs() < 1e-12);
        // The same exit heading written 2 pi higher: the cone copy follows.
        let w2 = HeadingWindow::clockwise_from(from + core::f64::consts::TAU, cone.0, cone.1, 0.02)
            .unwrap();
        assert!((w2.lo - w.lo - core::f64::consts::TAU).abs() < 1e-12);
        // Only the part of the cone within pi of the exit.
        let w3 = HeadingWindow::clockwise_from(-100f64.to_radians(), cone.0, cone.1, 0.02).unwrap();
        assert!((w3.lo - (-100f64.to_radians() - core::f64::consts::PI + 0.02)).abs() < 1e-12);
        assert!((w3.hi - cone.1).abs() < 1e-12);
        // A cone already passed (counter-clockwise of the exit) is out of reach.
        assert!(
            HeadingWindow::clockwise_from(-300f64.to_radians(), cone.0 + 0.6, cone.1, 0.02)
                .is_none()
        );
    }

    #[test]
    fn insert_keeps_the_least_sorted() {
        let mut best: heapless::Vec<LiftPose, 3> = heapless::Vec::new();
        for oil in [5.0, 1.0, f64::NAN, 4.0, 3.0, 0.5, 9.0] {
            insert_sorted(&mut best, LiftPose { q: [0.0; NJ], oil });
        }
        let oils: heapless::Vec<f64, 3> = best.iter().map(|p| p.oil).collect();
        assert_eq!(oils.as_slice(), &[0.5, 1.0, 3.0]);
    }
}
