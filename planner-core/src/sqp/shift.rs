//! Moves a plan onto a changed terrain for a warm-started replan.
//!
//! After a cycle the ground under the cut is lower by what the bucket took.
//! Replaying the old keypoints would dig air, so every dig keypoint
//! (`k0 ..= k4`, a to d) keeps its depth below the *local* surface: its tip
//! moves vertically by `s_new(r) - s_old(r)` at its own `r`, with the same `r`
//! and the same heading. Entry and exit, which sat on the old surface beside
//! the cut, stay on the new one; b and c sink by the depth that was dug
//! there. The lift keypoints stay. A keypoint whose full move would leave the
//! reach or the joint range moves half or a quarter of the way, or stays.
//! The SQP then repairs what the move breaks
//! (typically the volume window).

use crate::constraints::keypoint_geometry;
use crate::model::{Data, Model};
use crate::params::{MAX_KEYPOINTS, NJ};
use crate::terrain::Surface;

/// Keypoints moved (k0 ..= k4).
const DIG: core::ops::RangeInclusive<usize> = 0..=4;

/// Newton iterations per keypoint.
const MAX_NEWTON: usize = 30;

/// Why a plan could not be moved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShiftError {
    /// Fewer than five keypoints, or more than [`MAX_KEYPOINTS`].
    KeypointCount(usize),
    /// A keypoint or a terrain height is not finite.
    NonFinite {
        /// Keypoint index.
        keypoint: usize,
    },
}

impl core::fmt::Display for ShiftError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ShiftError::KeypointCount(n) => {
                write!(f, "shift: {n} keypoints (5 ..= {MAX_KEYPOINTS})")
            }
            ShiftError::NonFinite { keypoint } => write!(
                f,
                "shift: keypoint {keypoint} or the terrain under it is not finite"
            ),
        }
    }
}

/// Solves for boom, stick and bucket angles that put the tip at `(r, z)`
/// with heading `h` (unit, plane), from `q`; Newton on the analytic
/// keypoint geometry. Returns `None` if it does not converge or leaves the
/// joint range.
fn place(
    model: &Model,
    data: &mut Data,
    q: [f64; NJ],
    target: [f64; 2],
    h: [f64; 2],
) -> Option<[f64; NJ]> {
    let mut q = q;
    for _ in 0..MAX_NEWTON {
        let g = keypoint_geometry(model, data, &q);
        // Residual: tip position, and sin of the heading error.
        let f = [
            g.tip.r - target[0],
            g.tip.z - target[1],
            g.heading.r * h[1] - g.heading.z * h[0],
        ];
        if f.iter().all(|v| libm::fabs(*v) < 1e-11) {
            let inside =
                (1..NJ).all(|j| (model.limits[j].q_min..=model.limits[j].q_max).contains(&q[j]));
            return inside.then_some(q);
        }
        let mut a = [[0.0; 3]; 3];
        for (c, j) in (1..NJ).enumerate() {
            a[0][c] = g.tip.dr[j];
            a[1][c] = g.tip.dz[j];
            a[2][c] = g.heading.dr[j] * h[1] - g.heading.dz[j] * h[0];
        }
        let dq = solve3(&a, &[-f[0], -f[1], -f[2]])?;
        for (c, j) in (1..NJ).enumerate() {
            q[j] += dq[c].clamp(-0.3, 0.3);
        }
        if !q.iter().all(|v| v.is_finite()) {
            return None;
        }
    }
    None
}

/// Distance beyond the last disturbed ground at which a moved entry lands, m.
const ENTRY_CLEARANCE: f64 = 0.05;

/// Step of the search for undisturbed ground, m.
const SCAN_STEP: f64 = 0.01;

/// `r` itself if the ground around it was not touched, else the smallest
/// `r' > r` with the new ground equal to the old one over
/// `[r', r' + ENTRY_CLEARANCE]`, plus that clearance; `None` within 2 m.
fn undisturbed_from<A: Surface + ?Sized, B: Surface + ?Sized>(
    old: &A,
    new: &B,
    r: f64,
) -> Option<f64> {
    let same = |x: f64| {
        let (a, sa) = old.height_slope(x);
        let (b, sb) = new.height_slope(x);
        libm::fabs(a - b) < 1e-9 && libm::fabs(sa - sb) < 1e-9
    };
    let clear = |x: f64| same(x) && same(x + 0.5 * ENTRY_CLEARANCE) && same(x + ENTRY_CLEARANCE);
    if same(r - ENTRY_CLEARANCE) && clear(r) {
        return Some(r);
    }
    (0..200)
        .map(|i| r + i as f64 * SCAN_STEP)
        .find(|&x| clear(x))
        .map(|x| x + ENTRY_CLEARANCE)
}

/// Cramer's rule for a 3x3 system; `None` when singular.
fn solve3(a: &[[f64; 3]; 3], b: &[f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    if libm::fabs(d).is_nan() || libm::fabs(d) <= 1e-14 {
        return None;
    }
    let mut out = [0.0; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let mut m = *a;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        *o = det(&m) / d;
    }
    Some(out)
}

/// The plan `keypoints` moved from `old` to `new` terrain (see the module
/// documentation); `data` is scratch.
pub fn shift_onto_terrain<A: Surface + ?Sized, B: Surface + ?Sized>(
    model: &Model,
    data: &mut Data,
    old: &A,
    new: &B,
    keypoints: &[[f64; NJ]],
) -> Result<heapless::Vec<[f64; NJ], MAX_KEYPOINTS>, ShiftError> {
    let n = keypoints.len();
    if !(5..=MAX_KEYPOINTS).contains(&n) {
        return Err(ShiftError::KeypointCount(n));
    }
    let mut out: heapless::Vec<[f64; NJ], MAX_KEYPOINTS> = keypoints.iter().copied().collect();
    for m in DIG {
        let q = keypoints[m];
        if !q.iter().all(|v| v.is_finite()) {
            return Err(ShiftError::NonFinite { keypoint: m });
        }
        let g = keypoint_geometry(model, data, &q);
        let (r, z) = (g.tip.r, g.tip.z);
        let dz = new.height_slope(r).0 - old.height_slope(r).0;
        if !dz.is_finite() {
            return Err(ShiftError::NonFinite { keypoint: m });
        }
        let mut target = [r, z + dz];
        if m == 0 {
            // The entry sat on the edge of what was dug: there the new ground
            // kinks and its normal (the axis of the entry cone) is undefined.
            // Step outwards onto undisturbed ground.
            if let Some(r_out) = undisturbed_from(old, new, r) {
                target = [r_out, z + new.height_slope(r_out).0 - old.height_slope(r).0];
            }
        }
        if libm::fabs(target[0] - r) < 1e-12 && libm::fabs(target[1] - z) < 1e-9 {
            continue;
        }
        let h = [g.heading.r, g.heading.z];
        // Best effort: where the full move leaves the reach or the joint
        // range (a deep trench), move part of the way; the SQP repairs the rest.
        for fraction in [1.0, 0.5, 0.25] {
            let t = [
                r + fraction * (target[0] - r),
                z + fraction * (target[1] - z),
            ];
            if let Some(moved) = place(model, data, q, t, h) {
                out[m] = moved;
                break;
            }
        }
    }
    Ok(out)
}

/// Points of a dug profile ([`dug_profile`]).
pub const MAX_CUT_POINTS: usize = 48;

/// Width of the bins of [`dug_profile`] at least, m.
pub const CUT_BIN: f64 = 0.05;

/// The ground a plan leaves behind, as a cut for
/// [`crate::terrain::Terrain::lower`]: the lowest tip height per bin of `r`
/// over the dig segments (`k0` to `k4`) of `trajectory`, `r` increasing.
/// Bins are [`CUT_BIN`] wide, or wider so that at most
/// [`MAX_CUT_POINTS`] cover the cut.
pub fn dug_profile(
    model: &Model,
    data: &mut Data,
    trajectory: &crate::trajectory::Trajectory,
) -> Result<heapless::Vec<[f64; 2], MAX_CUT_POINTS>, ShiftError> {
    use crate::kinematics::{forward_kinematics_unchecked, plane_coordinates, tip_position};
    let dig_segments = 4.min(trajectory.n_segments());
    let q_per = trajectory.waypoints_per_segment();
    let n = dig_segments * q_per + 1;
    let tip = |data: &mut Data, i: usize| -> Result<[f64; 2], ShiftError> {
        let st = trajectory.state(i).map_err(|_| ShiftError::NonFinite {
            keypoint: i / q_per.max(1),
        })?;
        forward_kinematics_unchecked(model, data, &st.q);
        let p = plane_coordinates(&tip_position(data));
        if p.iter().all(|v| v.is_finite()) {
            Ok(p)
        } else {
            Err(ShiftError::NonFinite {
                keypoint: i / q_per.max(1),
            })
        }
    };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        let p = tip(data, i)?;
        lo = lo.min(p[0]);
        hi = hi.max(p[0]);
    }
    let span = hi - lo;
    let bins = ((span / CUT_BIN) as usize).clamp(1, MAX_CUT_POINTS - 1);
    let width = span / bins as f64;
    let mut z = [f64::INFINITY; MAX_CUT_POINTS];
    for i in 0..n {
        let p = tip(data, i)?;
        let b = if width > 0.0 {
            (((p[0] - lo) / width + 0.5) as usize).min(bins)
        } else {
            0
        };
        z[b] = z[b].min(p[1]);
    }
    let mut out = heapless::Vec::new();
    for (b, zb) in z.iter().enumerate().take(bins + 1) {
        if zb.is_finite() {
            let _ = out.push([lo + b as f64 * width, *zb]);
        }
    }
    Ok(out)
}
