//! Keypoint families: 1-7, 10 (paper mode), 11, 13, 14.

use super::geometry::{normal_at, surface_at, PlanePoint};
use super::{
    ConstraintRow, Family, Jacobians, Location, Part, Problem, VariableLayout, Workspace,
    DIG_KEYPOINTS, SURFACE_BAND,
};
use crate::params::NJ;
use crate::terrain::Surface;
use crate::trajectory::{InterpolationMode, Trajectory};

const INF: f64 = f64::INFINITY;

/// A tip translation shorter than this (m) makes the monotonic-translation
/// row across it active: twice the checker's `STILL_TIP`, so that the
/// solver holds the turn across every translation the checker may skip.
pub(crate) const STILL_TIP_BAND: f64 = 2.0 * crate::checker::STILL_TIP;

/// `R90 (r, z) = (-z, r)`.
pub(crate) fn r90(v: [f64; 2]) -> [f64; 2] {
    [-v[1], v[0]]
}

/// `v` turned by `a` (rad) from +r towards +z.
pub(crate) fn rot(v: [f64; 2], a: f64) -> [f64; 2] {
    let (s, c) = libm::sincos(a);
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Regularising length of [`monotonic_turn_row`]'s norms, m (far below
/// the checker's 1 mm `STILL_TIP`; for the unit heading vectors it bounds
/// the factor at about 1e8).
const TURN_EPS: f64 = 1e-4;

/// The monotonic row of the pair of directions `(a, b)` (two tip
/// translations, m^2, or two unit headings) and its gradients with respect
/// to `a` and `b`: the cross product `a x b`, times
/// `f(u) = 1 + u^2 / (1 - u)` where the turn is obtuse, `u = -a . b / P`,
/// `P = sqrt((|a|^2 + eps^2) (|b|^2 + eps^2))` (so `u` is about
/// `-cos(theta)` and below 1); `f = 1` elsewhere.
///
/// Why not `a x b` alone: it is zero at a reversal too (`theta = pi`,
/// which the checker's angle rejects), so a plan that runs its tip back
/// along its path met that row (IPOPT's Exp II plan; one random task in a
/// thousand for this solver), and a bucket that flips its heading between
/// two keypoints would meet it too. `f` grows without bound towards the reversal
/// (bounded by `eps`, which keeps `u < 1`), and is 1 with a zero slope at
/// a right angle, so every turn up to 90 deg keeps exactly the cross
/// product's row and Jacobian.
fn monotonic_turn_row(a: [f64; 2], b: [f64; 2]) -> (f64, [f64; 2], [f64; 2]) {
    let c = a[0] * b[1] - a[1] * b[0];
    let d = dot(a, b);
    let (mut ga, mut gb) = ([b[1], -b[0]], [-a[1], a[0]]);
    if d >= 0.0 {
        return (c, ga, gb);
    }
    let e2 = TURN_EPS * TURN_EPS;
    let (a2, b2) = (dot(a, a) + e2, dot(b, b) + e2);
    let p = libm::sqrt(a2 * b2);
    let u = -d / p;
    let f = 1.0 + u * u / (1.0 - u);
    let df = u * (2.0 - u) / ((1.0 - u) * (1.0 - u));
    // du/da = (-b + d b2 a / P^2) / P, du/db = (-a + d a2 b / P^2) / P.
    let (sa, sb) = (d * b2 / (p * p), d * a2 / (p * p));
    let k = c * df / p;
    for i in 0..2 {
        ga[i] = f * ga[i] + k * (sa * a[i] - b[i]);
        gb[i] = f * gb[i] + k * (sb * b[i] - a[i]);
    }
    (c * f, ga, gb)
}

/// The cone hyperplane normals `(n1, n2)` of half-angle `alpha` around `u`.
pub(crate) fn cone_normals(u: [f64; 2], alpha: f64) -> ([f64; 2], [f64; 2]) {
    let n1 = r90(rot(u, alpha));
    let m = r90(rot(u, -alpha));
    (n1, [-m[0], -m[1]])
}

/// Adds `cr dr/dq + cz dz/dq` of `p` (keypoint `m`) to `jac`.
fn add(jac: &mut [f64], layout: &VariableLayout, m: usize, p: &PlanePoint, cr: f64, cz: f64) {
    for j in 0..NJ {
        jac[layout.keypoint(m, j)] += cr * p.dr[j] + cz * p.dz[j];
    }
}

struct Emitter<'v, F: FnMut(&ConstraintRow)> {
    jac: bool,
    visit: &'v mut F,
}

impl<F: FnMut(&ConstraintRow)> Emitter<'_, F> {
    /// Fills `row` (Jacobian via `fill` if asked for) and visits it.
    fn emit(
        &mut self,
        row: &mut ConstraintRow,
        family: Family,
        location: Location,
        (value, lower, upper): (f64, f64, f64),
        fill: impl FnOnce(&mut [f64]),
    ) {
        row.family = family;
        row.location = location;
        row.value = value;
        row.lower = lower;
        row.upper = upper;
        if self.jac {
            row.jacobian.fill(0.0);
            fill(&mut row.jacobian);
        }
        (self.visit)(row);
    }
}

pub(crate) fn rows<S: Surface + ?Sized, const E: usize, F: FnMut(&ConstraintRow)>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    layout: &VariableLayout,
    ws: &mut Workspace,
    jacobians: Jacobians,
    visit: &mut F,
) {
    let sc = problem.scenario;
    let surf = problem.surface;
    let g = &ws.geometry;
    let row = &mut ws.row;
    let times = trajectory.keypoint_times();
    let n = trajectory.n_keypoints();
    let mut out = Emitter {
        jac: jacobians == Jacobians::Yes,
        visit,
    };
    let l = *layout;

    // 1. Swept volume: W * clockwise shoelace area of a, b, c, d.
    {
        let width = problem.model.bucket.width;
        let p: [[f64; 2]; 4] = core::array::from_fn(|i| g[DIG_KEYPOINTS[i]].tip.rz());
        let mut area = 0.0;
        for i in 0..4 {
            let (a, b) = (p[i], p[(i + 1) % 4]);
            area += b[0] * a[1] - a[0] * b[1];
        }
        let v = 0.5 * width * area;
        out.emit(
            row,
            Family::SweptVolume,
            Location::keypoint(0, 0.0, Part::Tip),
            (v, sc.task.volume_min, sc.task.volume_max),
            |jac| {
                for i in 0..4 {
                    let (prev, next) = (p[(i + 3) % 4], p[(i + 1) % 4]);
                    let cr = 0.5 * width * (prev[1] - next[1]);
                    let cz = 0.5 * width * (next[0] - prev[0]);
                    add(jac, &l, DIG_KEYPOINTS[i], &g[DIG_KEYPOINTS[i]].tip, cr, cz);
                }
            },
        );
    }

    // 2. Depth of the tip (window) and the heel (<= Z2) at b and c.
    for m in [1usize, 2] {
        for (part, lower) in [(Part::Tip, sc.task.depth_min), (Part::Heel, -INF)] {
            let p = if part == Part::Tip {
                &g[m].tip
            } else {
                &g[m].heel
            };
            let (s, ds, _) = surface_at(surf, p.r);
            out.emit(
                row,
                Family::Depth,
                Location::keypoint(m, times[m], part),
                (s - p.z, lower, sc.task.depth_max),
                |jac| add(jac, &l, m, p, ds, -1.0),
            );
        }
    }

    // 3. Entry (a) and exit (d) on the surface.
    for m in [0usize, 4] {
        let p = &g[m].tip;
        let (s, ds, _) = surface_at(surf, p.r);
        out.emit(
            row,
            Family::OnSurface,
            Location::keypoint(m, times[m], Part::Tip),
            (p.z - s, -SURFACE_BAND, SURFACE_BAND),
            |jac| add(jac, &l, m, p, -ds, 1.0),
        );
    }

    // 4. Entry heading cone around -n(r_a).
    let (na, dna) = normal_at(surf, g[0].tip.r);
    {
        let u = [-na[0], -na[1]];
        let du = [-dna[0], -dna[1]];
        let alpha = sc.constraints.entry_heading_tolerance;
        let (n1, n2) = cone_normals(u, alpha);
        let (dn1, dn2) = cone_normals(du, alpha);
        let d = &g[0].heading;
        for (k, (nk, dnk)) in [(n1, dn1), (n2, dn2)].into_iter().enumerate() {
            out.emit(
                row,
                Family::EntryHeading,
                Location::keypoint(0, times[0], Part::Hyperplane(k as u8 + 1)),
                (dot(d.rz(), nk), -INF, 0.0),
                |jac| {
                    add(jac, &l, 0, d, nk[0], nk[1]);
                    // Through the normal: d . dn/dr * dr_a/dq.
                    add(jac, &l, 0, &g[0].tip, dot(d.rz(), dnk), 0.0);
                },
            );
        }
    }

    // 5. Lift heading cone around +z.
    {
        let (n1, n2) = cone_normals([0.0, 1.0], sc.constraints.lift_heading_tolerance);
        for &m in sc.constraints.lift_keypoints.iter() {
            let d = &g[m].heading;
            for (k, nk) in [n1, n2].into_iter().enumerate() {
                out.emit(
                    row,
                    Family::LiftHeading,
                    Location::keypoint(m, times[m], Part::Hyperplane(k as u8 + 1)),
                    (dot(d.rz(), nk), -INF, 0.0),
                    |jac| add(jac, &l, m, d, nk[0], nk[1]),
                );
            }
        }
    }

    // 6. Penetration into the soil: (p(k1) - p(k0)) . n(r_a) <= 0.
    {
        let (p0, p1) = (&g[0].tip, &g[1].tip);
        let t = [p1.r - p0.r, p1.z - p0.z];
        out.emit(
            row,
            Family::PenetrationDirection,
            Location::keypoint(0, times[0], Part::Tip),
            (dot(t, na), -INF, 0.0),
            |jac| {
                add(jac, &l, 1, p1, na[0], na[1]);
                add(jac, &l, 0, p0, -na[0], -na[1]);
                add(jac, &l, 0, p0, dot(t, dna), 0.0);
            },
        );
    }

    // 7. Monotonic heading over every consecutive pair: d_i x d_{i+1}
    // (= d_{i+1} . R90 d_i) <= 0, with the factor that excludes a reversal
    // ([`monotonic_turn_row`]; 1 up to a right angle, so the row and its
    // Jacobian are the cross product's there).
    for i in 0..n - 1 {
        let (a, b) = (&g[i].heading, &g[i + 1].heading);
        let (value, ga, gb) = monotonic_turn_row(a.rz(), b.rz());
        out.emit(
            row,
            Family::HeadingMonotonic,
            Location::keypoint(i, times[i], Part::None),
            (value, -INF, 0.0),
            |jac| {
                add(jac, &l, i + 1, b, gb[0], gb[1]);
                add(jac, &l, i, a, ga[0], ga[1]);
            },
        );
    }
    // Monotonic translation inside the soil, t_k = p(k_{k+1}) - p(k_k),
    // k = 0..3: the pair (t_i, t_j) gives `(t_i x t_j) f <= upper`, with
    // `f` 1 up to a right angle and unbounded towards a reversal
    // ([`monotonic_turn_row`]).
    let mut translation_turn = |i: usize, j: usize, upper: f64| {
        let t = |k: usize| {
            let (a, b) = (&g[k].tip, &g[k + 1].tip);
            [b.r - a.r, b.z - a.z]
        };
        let (value, ga, gb) = monotonic_turn_row(t(i), t(j));
        out.emit(
            row,
            Family::TranslationMonotonic,
            Location::keypoint(i, times[i], Part::Tip),
            (value, -INF, upper),
            |jac| {
                // t_i = p_{i+1} - p_i, t_j = p_{j+1} - p_j (`add` accumulates
                // where j = i + 1 shares a keypoint).
                add(jac, &l, j + 1, &g[j + 1].tip, gb[0], gb[1]);
                add(jac, &l, j, &g[j].tip, -gb[0], -gb[1]);
                add(jac, &l, i + 1, &g[i + 1].tip, ga[0], ga[1]);
                add(jac, &l, i, &g[i].tip, -ga[0], -ga[1]);
            },
        );
    };
    for i in 0..3 {
        translation_turn(i, i + 1, 0.0);
    }
    // Across a still tip: where t_{i+1} is shorter than STILL_TIP_BAND, the
    // pair (t_i, t_{i+2}) gets the same row. The checker gives a translation
    // shorter than 1 mm no direction and measures the turn across it; the
    // two rows above are then both near zero whatever t_i and t_{i+2} do,
    // and a converged plan could turn back counter-clockwise across the
    // still tip (exp3_hard_soil, paper mode, pump off: 0.09 rad). Elsewhere
    // the row is free (infinite bounds), so that it never restricts a
    // cumulative turn the checker allows.
    for i in 0..2 {
        let (a, b) = (&g[i + 1].tip, &g[i + 2].tip);
        let still = libm::hypot(b.r - a.r, b.z - a.z) < STILL_TIP_BAND;
        translation_turn(i, i + 2, if still { 0.0 } else { INF });
    }

    // 10. Joint limits at the keypoints (paper mode; smooth mode: per waypoint).
    if trajectory.mode() == InterpolationMode::Paper {
        for (m, k) in trajectory.keypoints().iter().enumerate() {
            for (j, lim) in problem.model.limits.iter().enumerate() {
                let mut loc = Location::keypoint(m, times[m], Part::None);
                loc.joint = Some(j);
                out.emit(
                    row,
                    Family::JointLimits,
                    loc,
                    (k[j], lim.q_min, lim.q_max),
                    |jac| jac[l.keypoint(m, j)] = 1.0,
                );
            }
        }
    }

    // 11. Interval bounds.
    for (i, &t) in trajectory.intervals().iter().enumerate() {
        out.emit(
            row,
            Family::IntervalBounds,
            Location::keypoint(i, times[i], Part::None),
            (t, sc.timing.interval_min, sc.timing.interval_max),
            |jac| jac[l.interval(i)] = 1.0,
        );
    }

    // 13. Dig zone: tip radius of k0..k4.
    for m in 0..5 {
        let p = &g[m].tip;
        let z = sc.constraints.dig_zone_r;
        out.emit(
            row,
            Family::DigZone,
            Location::keypoint(m, times[m], Part::Tip),
            (p.r, z[0], z[1]),
            |jac| add(jac, &l, m, p, 1.0, 0.0),
        );
    }

    // 14. Lift clearance: tip, heel, pin above the terrain.
    for &m in sc.constraints.lift_keypoints.iter() {
        for (part, p) in [
            (Part::Tip, &g[m].tip),
            (Part::Heel, &g[m].heel),
            (Part::Pin, &g[m].pin),
        ] {
            let (s, ds, _) = surface_at(surf, p.r);
            out.emit(
                row,
                Family::LiftClearance,
                Location::keypoint(m, times[m], part),
                (p.z - s, 0.0, INF),
                |jac| add(jac, &l, m, p, -ds, 1.0),
            );
        }
    }
}
