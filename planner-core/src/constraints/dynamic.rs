//! Per-state families: 8 velocity, 9 torque, 12 pump flow, and 10 joint
//! limits in smooth mode, streamed state by state.

use super::{
    state_location, ConstraintError, ConstraintRow, Family, Jacobians, Problem, VariableLayout,
    Workspace, MAX_VARIABLES,
};
use crate::params::NJ;
use crate::soil_dynamics::{rnea_derivatives_with_soil, rnea_with_soil, SoilContext};
use crate::terrain::Surface;
use crate::trajectory::{
    InterpolationMode, StateDerivatives, StateKind, Trajectory, TrajectoryState,
};

/// Torque at one trajectory state and its Jacobian with respect to the
/// decision variables ([`super::VariableLayout`] order).
#[derive(Debug, Clone, PartialEq)]
pub struct StateTorque {
    /// The state (q, qd, qdd, cost weight `h`, time, kind).
    pub state: TrajectoryState,
    /// Joint torques with the soil wrench, N m.
    pub tau: [f64; NJ],
    /// `d tau_j / d x`, row per joint.
    pub dtau_dx: [[f64; MAX_VARIABLES]; NJ],
    /// `d weight / d x` (nonzero only in interval columns), for the cost
    /// `J = sum weight ||tau||^2`: `dJ/dx = sum (2 w tau^T dtau/dx + ||tau||^2 dw/dx)`.
    pub dweight_dx: [f64; MAX_VARIABLES],
    /// The trajectory's coefficients for this state (what `dtau_dx` was built from).
    pub derivatives: StateDerivatives,
}

impl Default for StateTorque {
    fn default() -> Self {
        Self::new()
    }
}

impl StateTorque {
    /// Zeros.
    pub fn new() -> Self {
        Self {
            state: TrajectoryState {
                q: [0.0; NJ],
                qd: [0.0; NJ],
                qdd: [0.0; NJ],
                weight: 0.0,
                time: 0.0,
                segment: 0,
                kind: StateKind::Final,
            },
            tau: [0.0; NJ],
            dtau_dx: [[0.0; MAX_VARIABLES]; NJ],
            dweight_dx: [0.0; MAX_VARIABLES],
            derivatives: StateDerivatives::new(),
        }
    }

    /// `weight * ||tau||^2`, this state's share of the torque cost (N^2 m^2 s).
    pub fn cost(&self) -> f64 {
        self.state.weight * self.tau.iter().map(|t| t * t).sum::<f64>()
    }
}

fn soil_ctx<'a, S: Surface + ?Sized, const E: usize>(
    p: &Problem<'a, S, E>,
) -> SoilContext<'a, S, E> {
    SoilContext {
        soil: p.soil,
        surface: p.surface,
        elements: p.elements,
    }
}

/// `q` clamped into the joint range, and per joint 1 where it was inside
/// (0 where clamped: the clamped torque does not change with that joint).
fn clamp_to_range(model: &crate::model::Model, q: &[f64; NJ]) -> ([f64; NJ], [f64; NJ]) {
    let mut out = *q;
    let mut active = [1.0; NJ];
    for j in 0..NJ {
        let l = &model.limits[j];
        if q[j] < l.q_min {
            out[j] = l.q_min;
            active[j] = 0.0;
        } else if q[j] > l.q_max {
            out[j] = l.q_max;
            active[j] = 0.0;
        }
    }
    (out, active)
}

/// Torque, its Jacobian and `d weight / dx` at trajectory state `index`:
/// `dtau/dx = dtau/dq dq/dx + dtau/dqd dqd/dx + dtau/dqdd dqdd/dx` with the
/// soil wrench of `problem` (on `problem.surface`). The result lives in `ws`
/// until the next call.
///
/// A state outside the joint range (a smooth-mode overshoot, an infeasible
/// iterate) is evaluated at the nearest position inside the range, with zero
/// derivative along the clamped joints, so an SQP iterate never stops the
/// evaluation; the joint-limit rows report the violation. Errors: a bad
/// index, a non-finite state, an overflow in the dynamics.
pub fn state_torque<'w, S: Surface + ?Sized, const E: usize>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    index: usize,
    ws: &'w mut Workspace,
) -> Result<&'w StateTorque, ConstraintError> {
    let layout = VariableLayout::new(trajectory.n_keypoints());
    let out = &mut ws.torque;
    let st = trajectory.state_derivatives(index, &mut out.derivatives)?;
    let ctx = soil_ctx(problem);
    let (q, active) = clamp_to_range(problem.model, &st.q);
    let (td, _) =
        rnea_derivatives_with_soil(problem.model, &mut ws.data, &ctx, &q, &st.qd, &st.qdd)
            .map_err(|error| ConstraintError::Dynamics {
                state: index,
                error,
            })?;
    let d = &out.derivatives;
    out.state = st;
    out.tau = td.tau;
    for j in 0..NJ {
        let row = &mut out.dtau_dx[j];
        row.fill(0.0);
        for m in d.keypoints.clone() {
            for c in 0..NJ {
                row[layout.keypoint(m, c)] = active[c] * td.dtau_dq[(j, c)] * d.dq_dk[m]
                    + td.dtau_dqd[(j, c)] * d.dqd_dk[m]
                    + td.dtau_dqdd[(j, c)] * d.dqdd_dk[m];
            }
        }
        for li in d.intervals.clone() {
            let mut s = 0.0;
            for c in 0..NJ {
                s += active[c] * td.dtau_dq[(j, c)] * d.dq_dt[li][c]
                    + td.dtau_dqd[(j, c)] * d.dqd_dt[li][c]
                    + td.dtau_dqdd[(j, c)] * d.dqdd_dt[li][c];
            }
            row[layout.interval(li)] = s;
        }
    }
    out.dweight_dx.fill(0.0);
    for li in 0..layout.n_intervals() {
        out.dweight_dx[layout.interval(li)] = d.dweight_dt[li];
    }
    Ok(&ws.torque)
}

/// Torques only (no derivatives) at a state.
fn torque_value<S: Surface + ?Sized, const E: usize>(
    problem: &Problem<'_, S, E>,
    data: &mut crate::model::Data,
    index: usize,
    st: &TrajectoryState,
) -> Result<[f64; NJ], ConstraintError> {
    let ctx = soil_ctx(problem);
    let (q, _) = clamp_to_range(problem.model, &st.q);
    rnea_with_soil(problem.model, data, &ctx, &q, &st.qd, &st.qdd)
        .map(|(t, _)| t)
        .map_err(|error| ConstraintError::Dynamics {
            state: index,
            error,
        })
}

/// Fills `jac` with `sum_c gq[c] dq_c/dx + gqd[c] dqd_c/dx`.
fn chain(
    jac: &mut [f64; MAX_VARIABLES],
    layout: &VariableLayout,
    d: &StateDerivatives,
    gq: &[f64; NJ],
    gqd: &[f64; NJ],
) {
    for m in d.keypoints.clone() {
        for c in 0..NJ {
            jac[layout.keypoint(m, c)] = gq[c] * d.dq_dk[m] + gqd[c] * d.dqd_dk[m];
        }
    }
    for li in d.intervals.clone() {
        let mut s = 0.0;
        for c in 0..NJ {
            s += gq[c] * d.dq_dt[li][c] + gqd[c] * d.dqd_dt[li][c];
        }
        jac[layout.interval(li)] = s;
    }
}

fn unit(j: usize) -> [f64; NJ] {
    core::array::from_fn(|c| if c == j { 1.0 } else { 0.0 })
}

pub(crate) fn rows<S: Surface + ?Sized, const E: usize, F: FnMut(&ConstraintRow)>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    states: core::ops::Range<usize>,
    layout: &VariableLayout,
    ws: &mut Workspace,
    jacobians: Jacobians,
    visit: &mut F,
) -> Result<(), ConstraintError> {
    let limits = problem.model.limits;
    let jac = jacobians == Jacobians::Yes;
    let smooth = trajectory.mode() == InterpolationMode::Smooth;
    let zero = [0.0; NJ];
    for index in states.start..states.end.min(trajectory.n_states()) {
        // State, its coefficients and (with Jacobians) the torque Jacobian.
        let tau = if jac {
            state_torque(problem, trajectory, index, ws)?.tau
        } else {
            let st = trajectory.state(index)?;
            ws.torque.state = st;
            torque_value(problem, &mut ws.data, index, &st)?
        };
        let st = ws.torque.state;
        let d = &ws.torque.derivatives;
        let row = &mut ws.row;

        // 8. Velocity.
        let repeated = matches!(
            st.kind,
            StateKind::Waypoint { j } if j > 0
        ) || matches!(st.kind, StateKind::JunctionIncoming { .. });
        let skip_velocity = problem.settings.distinct_velocity_rows_only && !smooth && repeated;
        if !skip_velocity {
            for j in 0..NJ {
                row.family = Family::Velocity;
                row.location = state_location(index, &st, Some(j));
                row.value = st.qd[j];
                row.lower = -limits[j].velocity_max;
                row.upper = limits[j].velocity_max;
                if jac {
                    row.jacobian.fill(0.0);
                    chain(&mut row.jacobian, layout, d, &zero, &unit(j));
                }
                visit(row);
            }
        }

        // 9. Torque.
        for j in 0..NJ {
            row.family = Family::Torque;
            row.location = state_location(index, &st, Some(j));
            row.value = tau[j];
            row.lower = -limits[j].torque_max;
            row.upper = limits[j].torque_max;
            if jac {
                row.jacobian = ws.torque.dtau_dx[j];
            }
            visit(row);
        }

        // 10. Joint limits at every waypoint (smooth mode).
        if smooth {
            for j in 0..NJ {
                row.family = Family::JointLimits;
                row.location = state_location(index, &st, Some(j));
                row.value = st.q[j];
                row.lower = limits[j].q_min;
                row.upper = limits[j].q_max;
                if jac {
                    row.jacobian.fill(0.0);
                    chain(&mut row.jacobian, layout, d, &unit(j), &zero);
                }
                visit(row);
            }
        }

        // 12. Pump flow.
        if problem.settings.pump_flow {
            let pf = problem.linkage.pump_flow(&st.q, &st.qd);
            row.family = Family::PumpFlow;
            row.location = state_location(index, &st, None);
            row.value = pf.total;
            row.lower = f64::NEG_INFINITY;
            row.upper = problem.linkage.pump_flow_max;
            if jac {
                row.jacobian.fill(0.0);
                chain(&mut row.jacobian, layout, d, &pf.dq, &pf.dqd);
            }
            visit(row);
            if problem.settings.pump_flow_reversal_rows {
                for (k, cylinder) in problem.linkage.cylinders.iter().enumerate() {
                    let j = k + 1;
                    let flow = pf.per_axis[j];
                    // The opposite direction's area over this one's: the
                    // flipped term is `-ratio * flow_k`.
                    let ratio = if cylinder.piston_speed(st.q[j], st.qd[j]) >= 0.0 {
                        cylinder.annulus_area / cylinder.head_area
                    } else {
                        cylinder.head_area / cylinder.annulus_area
                    };
                    row.location = state_location(index, &st, Some(j));
                    row.value = pf.total - (1.0 + ratio) * flow;
                    if jac {
                        row.jacobian.fill(0.0);
                        let mut gq = pf.dq;
                        let mut gqd = pf.dqd;
                        gq[j] *= -ratio;
                        gqd[j] *= -ratio;
                        chain(&mut row.jacobian, layout, d, &gq, &gqd);
                    }
                    visit(row);
                }
            }
        }
    }
    Ok(())
}
