#!/usr/bin/env python3
"""CasADi + IPOPT peer of the planner: the NLP of /work/shared/design/problem.md
(paper mode) built symbolically in CasADi and solved by IPOPT.

Nothing here shares code with planner-core: only config/machine.toml,
config/soils.toml and config/scenarios/*.toml. The conventions (frames, link
COMs, inertias, the soil smoothing, the terrain blends, the trajectory states,
the constraint rows) follow problem.md and the Rust sources they are checked
against (see tools/peers/README.md, "CasADi + IPOPT peer").

    .venv/bin/python tools/peers/ipopt_plan.py --selfcheck [--scenario NAME|all]
    .venv/bin/python tools/peers/ipopt_plan.py --scenario NAME|all [--pump-flow on|off]
        [--terrain-smoothing W] [--hessian exact|lbfgs] [--json OUT]
    .venv/bin/python tools/peers/ipopt_plan.py --compare [--scenario NAME|all] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import tomllib

import casadi as ca
import numpy as np

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
CONFIG = os.path.join(REPO, "config")
# The Rust binary (checker, planner). Default: this checkout's release build.
EXCAVATOR = os.environ.get(
    "EXCAVATOR_BIN",
    str(pathlib.Path(__file__).resolve().parents[2] / "target" / "release" / "excavator"),
)

NJ = 4
JOINTS = ("swing", "boom", "stick", "bucket")
DIG_KEYPOINTS = (0, 1, 2, 4)  # a, b, c, d
SURFACE_BAND = 0.01  # m, constraint 3
STILL_TIP = 1e-3  # m: a shorter tip translation has no direction (planner-core/src/checker.rs)
GATE_CUTOFF = 40.0  # soil force exactly 0 above d / eps_h < -40 (planner-core/src/soil.rs)
EPS_V = 1e-3  # m/s, reference soil smoothing
EPS_H = 1e-3  # m
ELEMENTS_PER_PLATE = 10
GRID_STEP = 1e-3  # s, the checker's fine grid
FAMILIES = (
    "swept_volume", "depth", "on_surface", "entry_heading", "lift_heading",
    "penetration_direction", "heading_monotonic", "translation_monotonic",
    "velocity", "torque", "joint_limits", "interval_bounds", "pump_flow",
    "dig_zone", "lift_clearance",
)
DYNAMIC = ("velocity", "torque", "pump_flow")


# --------------------------------------------------------------------------
# Configuration


def load_toml(path):
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def scenario_names():
    d = os.path.join(CONFIG, "scenarios")
    return sorted(f[:-5] for f in os.listdir(d) if f.endswith(".toml"))


def load_scenario(name):
    path = name if name.endswith(".toml") else os.path.join(CONFIG, "scenarios", name + ".toml")
    return load_toml(path)


def waypoints_for_step(interval, step=0.02, qmax=64):
    """trajectory.rs waypoints_for_step: round(interval / step) clamped to 1..=64."""
    ratio = math.floor(interval / step + 0.5)  # libm::round (half away from zero), positive ratio
    return int(min(max(ratio, 1), qmax))


# --------------------------------------------------------------------------
# Terrain: piecewise linear s(r), constant outside [r_first, r_last]; with a
# width W > 0, every kink (both ends included) is rounded by the quadratic
# blend of terrain.rs smooth_height over a half-width min(W/2, half of each
# adjacent segment). Written as s(r) = z_0 + sum_k dm_k relu_w_k(r - r_k).


class Terrain:
    def __init__(self, points, width=0.0):
        self.pts = [(float(r), float(z)) for r, z in points]
        self.width = float(width)
        p = self.pts
        n = len(p)
        slopes = [(p[i + 1][1] - p[i][1]) / (p[i + 1][0] - p[i][0]) for i in range(n - 1)]
        self.kinks = []
        for k in range(n):
            ml = 0.0 if k == 0 else slopes[k - 1]
            mr = 0.0 if k == n - 1 else slopes[k]
            w = self.width / 2.0
            if k > 0:
                w = min(w, 0.5 * (p[k][0] - p[k - 1][0]))
            if k + 1 < n:
                w = min(w, 0.5 * (p[k + 1][0] - p[k][0]))
            if mr != ml:
                self.kinks.append((p[k][0], mr - ml, w if self.width > 0 else 0.0))

    def height_slope(self, r):
        """(s, s') for a CasADi (SX/MX) or float r."""
        s = self.pts[0][1]
        ds = 0.0
        for rk, dm, w in self.kinks:
            u = r - rk
            if w > 0:
                relu = ca.if_else(u <= -w, 0, ca.if_else(u >= w, u, (u + w) ** 2 / (4 * w)))
                step = ca.if_else(u <= -w, 0, ca.if_else(u >= w, 1, (u + w) / (2 * w)))
            else:
                relu = ca.fmax(u, 0)
                step = ca.if_else(u > 0, 1, 0)  # at a kink: the left segment's slope
            s = s + dm * relu
            ds = ds + dm * step
        return s, ds

    # exact float versions for the checker replica (same conventions as terrain.rs)
    def height_f(self, r):
        p = self.pts
        if r <= p[0][0]:
            return p[0][1]
        if r >= p[-1][0]:
            return p[-1][1]
        i = 0
        while i + 2 < len(p) and p[i + 1][0] < r:
            i += 1
        a, b = p[i], p[i + 1]
        return a[1] + (b[1] - a[1]) * (r - a[0]) / (b[0] - a[0])

    def slope_f(self, r):
        p = self.pts
        if r < p[0][0] or r > p[-1][0]:
            return 0.0
        i = 0
        while i + 2 < len(p) and p[i + 1][0] < r:
            i += 1
        a, b = p[i], p[i + 1]
        return (b[1] - a[1]) / (b[0] - a[0])

    def normal_f(self, r):
        m = self.slope_f(r)
        l = math.sqrt(1 + m * m)
        return np.array([-m / l, 1 / l])


def normal_sym(terrain, r):
    _, ds = terrain.height_slope(r)
    l = ca.sqrt(1 + ds * ds)
    return ca.vertcat(-ds / l, 1 / l)


# --------------------------------------------------------------------------
# Rigid-body model (Pinocchio conventions of tools/peers/pinocchio_model.py)


def rot_z(q):
    c, s = ca.cos(q), ca.sin(q)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rot_my(q):
    """Rotation by q about -y: +x turns towards +z."""
    c, s = ca.cos(q), ca.sin(q)
    return ca.vertcat(ca.horzcat(c, 0, -s), ca.horzcat(0, 1, 0), ca.horzcat(s, 0, c))


class Machine:
    def __init__(self, cfg):
        self.cfg = cfg
        sw, bo, st, bu = (cfg[n] for n in JOINTS)
        self.g = float(cfg["limits"]["gravity"])
        self.q_min = np.array([float(cfg[n]["q_min"]) for n in JOINTS])
        self.q_max = np.array([float(cfg[n]["q_max"]) for n in JOINTS])
        self.v_max = np.array([float(cfg[n]["velocity_max"]) for n in JOINTS])
        self.tau_max = np.array([float(cfg[n]["torque_max"]) for n in JOINTS])
        foot = bo["foot"]
        self.offsets = [
            np.zeros(3),
            np.array([foot[0], 0.0, foot[1]]),
            np.array([bo["length"], 0.0, 0.0]),
            np.array([st["length"], 0.0, 0.0]),
        ]
        self.mass = [float(sw["mass"])] + [float(l["mass"]) for l in (bo, st, bu)]
        self.com = [np.array(sw["com"], float)] + [
            np.array([l["com_along"] * l["length"], 0.0, l["com_offset"]]) for l in (bo, st, bu)
        ]
        self.inertia = [np.array(cfg[n]["inertia_com"], float) for n in JOINTS]
        self.axes = [np.array([0, 0, 1.0])] + [np.array([0, -1.0, 0])] * 3
        self.tip_local = np.array([bu["length"], 0.0, 0.0])
        self.heel_local = np.array([bu["heel"][0], 0.0, bu["heel"][1]])
        h = np.array(bu["heading"], float)
        h = h / math.hypot(*h)
        self.heading_local = np.array([h[0], 0.0, h[1]])
        self.width = float(bu["width"])
        self.capacity = float(bu["capacity"])
        self.elements = bucket_elements(bu, ELEMENTS_PER_PLATE)
        hy = cfg["hydraulics"]
        self.pump_flow_max = float(hy["pump_flow_max"])
        self.cyl = []
        for n in ("boom", "stick", "bucket"):
            c = hy[n]
            bore = math.pi / 4 * c["bore"] ** 2
            rod = math.pi / 4 * c["rod"] ** 2
            self.cyl.append(dict(a=float(c["a"]), b=float(c["b"]), alpha0=float(c["alpha0"]),
                                 sign=float(c["sign"]), head=c["count"] * bore,
                                 annulus=c["count"] * (bore - rod)))
        s = hy["swing"]
        self.swing_flow_per_rate = s["displacement"] * s["gear_ratio"] / s["efficiency"]

    def fk(self, q):
        """World rotations R_i, joint origins o_i (i = 0..3)."""
        R, o = [], []
        Rp, op = ca.DM.eye(3), ca.DM.zeros(3)
        for i in range(NJ):
            oi = op + Rp @ self.offsets[i]
            Ri = Rp @ (rot_z(q[i]) if i == 0 else rot_my(q[i]))
            R.append(Ri)
            o.append(oi)
            Rp, op = Ri, oi
        return R, o

    def rnea(self, q, qd, qdd, soil=None):
        """tau = ID(q, qd, qdd) - J^T R with the soil wrench on the bucket.
        soil(R3, o3, w3, v_o3) -> list of (p_e, f_e) world-frame element forces."""
        R, o = self.fk(q)
        w, wd, v, a = [], [], [], []
        wp, wdp = ca.DM.zeros(3), ca.DM.zeros(3)
        vp, ap = ca.DM.zeros(3), ca.DM([0, 0, self.g])  # base accelerates up: gravity
        op = ca.DM.zeros(3)
        z = []
        for i in range(NJ):
            zi = R[i] @ self.axes[i]
            dr = o[i] - op
            vi = vp + ca.cross(wp, dr)
            ai = ap + ca.cross(wdp, dr) + ca.cross(wp, ca.cross(wp, dr))
            wi = wp + zi * qd[i]
            wdi = wdp + zi * qdd[i] + ca.cross(wp, zi * qd[i])
            z.append(zi)
            w.append(wi)
            wd.append(wdi)
            v.append(vi)
            a.append(ai)
            wp, wdp, vp, ap, op = wi, wdi, vi, ai, o[i]
        f_next = ca.DM.zeros(3)
        n_next = ca.DM.zeros(3)
        o_next = None
        tau = [None] * NJ
        for i in reversed(range(NJ)):
            c = R[i] @ self.com[i]  # COM offset from o_i, world axes
            ac = a[i] + ca.cross(wd[i], c) + ca.cross(w[i], ca.cross(w[i], c))
            I = R[i] @ ca.diag(self.inertia[i]) @ R[i].T
            f = self.mass[i] * ac + f_next
            n = I @ wd[i] + ca.cross(w[i], I @ w[i]) + ca.cross(c, self.mass[i] * ac) + n_next
            if o_next is not None:
                n = n + ca.cross(o_next - o[i], f_next)
            if i == NJ - 1 and soil is not None:
                for p_e, f_e in soil(R[i], o[i], w[i], v[i]):
                    f = f - f_e
                    n = n - ca.cross(p_e - o[i], f_e)
            tau[i] = ca.dot(z[i], n)
            f_next, n_next, o_next = f, n, o[i]
        return ca.vertcat(*tau)

    def geometry(self, q):
        """Tip, heel, pin (r, z) and heading (r, z) in the excavation plane of q0."""
        R, o = self.fk(q)
        er = ca.vertcat(ca.cos(q[0]), ca.sin(q[0]), 0)
        tip = o[3] + R[3] @ self.tip_local
        heel = o[3] + R[3] @ self.heel_local
        pin = o[3]
        d = R[3] @ self.heading_local
        pl = lambda p: ca.vertcat(ca.dot(p, er), p[2])
        return pl(tip), pl(heel), pl(pin), pl(d)

    def piston_speeds(self, q, qd):
        out = []
        for i, c in enumerate(self.cyl):
            alpha = c["alpha0"] + c["sign"] * q[i + 1]
            l = ca.sqrt(c["a"] ** 2 + c["b"] ** 2 - 2 * c["a"] * c["b"] * ca.cos(alpha))
            m = c["a"] * c["b"] * ca.sin(alpha) / l
            out.append(c["sign"] * m * qd[i + 1])
        return out

    def pump_flow_f(self, q, qd):
        """Exact pump flow (linkage.rs): sum_j A_j |sdot_j| + swing motor, m^3/s."""
        total = self.swing_flow_per_rate * abs(qd[0])
        for i, c in enumerate(self.cyl):
            alpha = c["alpha0"] + c["sign"] * q[i + 1]
            l = math.sqrt(max(c["a"] ** 2 + c["b"] ** 2 - 2 * c["a"] * c["b"] * math.cos(alpha), 0.0))
            m = c["a"] * c["b"] * math.sin(alpha) / l if l > 0 else 0.0
            sdot = c["sign"] * m * qd[i + 1]
            total += c["head"] * sdot if sdot >= 0 else -c["annulus"] * sdot
        return total


def bucket_elements(bu, n):
    """soil.rs BucketElements::new: centres, outward normals, areas (bucket frame x, z)."""
    tip = np.array(bu["tip"], float)
    heel = np.array(bu["heel"], float)
    bottom = math.hypot(*(heel - tip))
    back = math.hypot(*heel)
    assert abs(bottom - bu["bottom_length"]) <= 2e-3 and abs(back - bu["back_length"]) <= 2e-3
    centroid = (tip + heel) / 3.0
    out = []
    for a, b, geo, stated in ((tip, heel, bottom, bu["bottom_length"]),
                              (heel, np.zeros(2), back, bu["back_length"])):
        t = (b - a) / geo
        normal = np.array([t[1], -t[0]])
        mid = (a + b) / 2
        if normal @ (mid - centroid) < 0:
            normal = -normal
        area = bu["width"] * stated / n
        for i in range(n):
            s = (i + 0.5) / n
            c = a + (b - a) * s
            out.append((np.array([c[0], 0, c[1]]), np.array([normal[0], 0, normal[1]]), area))
    return out


def make_soil(machine, soil, terrain):
    """The element forces of soil.rs (smoothed model) over `terrain`."""
    rho, kp, kv, ks = (float(soil[k]) for k in ("rho", "Kp", "Kv", "Ks"))
    g = machine.g

    def forces(R, o, w, v_o):
        out = []
        for c_loc, n_loc, area in machine.elements:
            p = o + R @ c_loc
            nrm = R @ n_loc
            vel = v_o + ca.cross(w, p - o)
            r = ca.sqrt(p[0] ** 2 + p[1] ** 2)
            s, _ = terrain.height_slope(r)
            d = s - p[2]
            u = d / EPS_H
            gate = 0.5 * (1 + ca.tanh(u / 2))  # sigmoid(u)
            sp = ca.fmax(u, 0) + ca.log1p(ca.exp(-ca.fabs(u)))  # softplus(u)
            h = EPS_H * sp
            pressure = rho * g * h
            vn = ca.dot(vel, nrm)
            an = ca.sqrt(vn * vn + EPS_V ** 2)
            vt = vel - vn * nrm
            bt = ca.sqrt(ca.dot(vt, vt) + EPS_V ** 2)
            mag = (kp * pressure + kv * an) * area
            direction = vn / an * nrm + ks * vt / bt
            f = ca.if_else(u < -GATE_CUTOFF, ca.DM.zeros(3), -gate * mag * direction)
            out.append((p, f))
        return out

    return forces


def torque_function(machine, soil, terrain, name="tau"):
    q, qd, qdd = ca.SX.sym("q", NJ), ca.SX.sym("qd", NJ), ca.SX.sym("qdd", NJ)
    tau = machine.rnea(q, qd, qdd, make_soil(machine, soil, terrain) if soil is not None else None)
    return ca.Function(name, [q, qd, qdd], [tau], ["q", "qd", "qdd"], ["tau"])


def pump_rows_function(machine):
    """The 8 rows sum_j c_j <= Q_max, c_j in {head_j sdot_j, -annulus_j sdot_j}: together
    exactly sum_j max(head_j sdot_j, -annulus_j sdot_j) = linkage.rs's pump flow (the
    swing term D i |qd0| / eta is 0: the swing is held)."""
    q, qd = ca.SX.sym("q", NJ), ca.SX.sym("qd", NJ)
    sd = machine.piston_speeds(q, qd)
    opts = [(c["head"] * s_, -c["annulus"] * s_) for c, s_ in zip(machine.cyl, sd)]
    rows = [c0 + c1 + c2 for c0 in opts[0] for c1 in opts[1] for c2 in opts[2]]
    return ca.Function("pump_rows", [q, qd], [ca.vertcat(*rows)])


def geometry_function(machine):
    q = ca.SX.sym("q", NJ)
    tip, heel, pin, d = machine.geometry(q)
    return ca.Function("geom", [q], [tip, heel, pin, d], ["q"], ["tip", "heel", "pin", "heading"])


# --------------------------------------------------------------------------
# Paper-mode trajectory states (trajectory.rs, problem.md)


def paper_states(K, T, Q):
    """K: list of M+1 keypoint column vectors (4), T: list of M intervals (CasADi or
    float). Returns (qs, qds, qdds, weights, kinds) in the order of trajectory.rs:
    waypoints i Q + j, the final keypoint, then the M + 1 junction-incoming states."""
    M = len(T)
    zero = ca.DM.zeros(NJ)
    v = [(K[i + 1] - K[i]) / T[i] for i in range(M)]
    h = [T[i] / Q for i in range(M)]

    def jacc(i):
        if i == 0:
            return v[0] / h[0]
        if i == M:
            return -v[M - 1] / h[M - 1]
        return (v[i] - v[i - 1]) / ((h[i - 1] + h[i]) / 2)

    qs, qds, qdds, ws, kinds = [], [], [], [], []
    for i in range(M):
        for j in range(Q):
            u = j / Q
            qs.append(K[i] + u * (K[i + 1] - K[i]))
            qds.append(v[i])
            qdds.append(jacc(i) if j == 0 else zero)
            ws.append(h[i])
            kinds.append(("waypoint", i, j))
    qs.append(K[M])
    qds.append(zero)
    qdds.append(jacc(M))
    ws.append(h[M - 1])
    kinds.append(("final", M, 0))
    for i in range(M + 1):
        qs.append(K[i])
        qds.append(zero if i == 0 else v[i - 1])
        qdds.append(jacc(i))
        ws.append(0.0)
        kinds.append(("incoming", i, 0))
    return qs, qds, qdds, ws, kinds, v


# --------------------------------------------------------------------------
# The NLP


TURN_EPS = 1e-4  # m, as planner-core's constraints/kinematic.rs


def monotonic_turn_row(ta, tb):
    """planner-core's monotonic row (translations, m^2, and unit headings): the cross product
    `ta x tb`, times `1 + u^2 / (1 - u)` where the turn is obtuse, `u = -ta . tb
    / P`, `P = sqrt((|ta|^2 + eps^2) (|tb|^2 + eps^2))`. The factor is 1 up to a
    right angle and unbounded towards a reversal, which the cross product
    alone lets pass (see README, findings). For the unit headings, eps bounds
    the factor at about 1e8."""
    c = ta[0] * tb[1] - ta[1] * tb[0]
    d = ca.dot(ta, tb)
    p = ca.sqrt((ca.dot(ta, ta) + TURN_EPS ** 2) * (ca.dot(tb, tb) + TURN_EPS ** 2))
    u = -d / p
    return ca.if_else(d < 0, c * (1 + u * u / (1 - u)), c)


def cone_normals(u, alpha):
    """n1 = R90 Rot(alpha) u, n2 = -R90 Rot(-alpha) u (constraints/kinematic.rs)."""
    def rot(x, a):
        c, s = math.cos(a), math.sin(a)
        return ca.vertcat(c * x[0] - s * x[1], s * x[0] + c * x[1])

    def r90(x):
        return ca.vertcat(-x[1], x[0])

    return r90(rot(u, alpha)), -r90(rot(u, -alpha))


class Problem:
    def __init__(self, machine, soils, scenario, pump_flow=True, smoothing=0.0):
        self.m = machine
        self.sc = scenario
        self.pump_flow = pump_flow
        self.smoothing = smoothing
        self.soil = soils[scenario["soil"]]
        self.terrain_true = Terrain(scenario["terrain"]["points"], 0.0)
        self.terrain = Terrain(scenario["terrain"]["points"], smoothing)
        self.k0 = np.array(scenario["initial"]["keypoints"], float)
        self.nk = self.k0.shape[0]
        self.M = self.nk - 1
        tm = scenario["timing"]
        self.T0 = float(tm["initial_interval"])
        self.fixed = tm["intervals"] == "fixed"
        self.Tmin, self.Tmax = float(tm["interval_min"]), float(tm["interval_max"])
        self.Q = waypoints_for_step(self.T0, 0.02)
        self.swing = self.k0[0, 0]
        if np.any(self.k0[:, 0] != self.swing):
            raise SystemExit("the swing angle must be the same at every initial keypoint")
        c = scenario["constraints"]
        self.alpha_entry = math.radians(c["entry_heading_tolerance_deg"])
        self.alpha_lift = math.radians(c["lift_heading_tolerance_deg"])
        self.lift = list(c["lift_keypoints"])
        self.zone = c["dig_zone_r"]
        t = scenario["task"]
        if t["volume_min"] > 1.25 * machine.capacity:
            raise SystemExit(f"task infeasible (swept_volume): volume_min {t['volume_min']} m^3 "
                             f"exceeds 1.25 x the bucket capacity {machine.capacity} m^3")

    # -- decision vector: arm joints of every keypoint (3 (M+1)), then T (if free)
    def n_x(self):
        return 3 * self.nk + (0 if self.fixed else self.M)

    def unpack(self, x):
        K = [ca.vertcat(self.swing, x[3 * m:3 * m + 3]) for m in range(self.nk)]
        if self.fixed:
            T = [self.T0] * self.M
        else:
            T = [x[3 * self.nk + l] for l in range(self.M)]
        return K, T

    def x_initial(self):
        x = list(self.k0[:, 1:].reshape(-1))
        if not self.fixed:
            x += [self.T0] * self.M
        return np.array(x)

    def x_bounds(self):
        lo = list(np.tile(self.m.q_min[1:], self.nk))
        hi = list(np.tile(self.m.q_max[1:], self.nk))
        if not self.fixed:
            lo += [self.Tmin] * self.M
            hi += [self.Tmax] * self.M
        return np.array(lo), np.array(hi)

    def build(self, expand=False):
        """Symbolic cost and constraint rows. Returns dict with the MX graph and
        row metadata (family, scale) for reporting."""
        t0 = time.perf_counter()
        m, sc = self.m, self.sc
        x = ca.MX.sym("x", self.n_x())
        K, T = self.unpack(x)
        qs, qds, qdds, ws, kinds, v = paper_states(K, T, self.Q)
        N = len(qs)
        tau_fn = torque_function(m, self.soil, self.terrain)
        geom_fn = geometry_function(m)
        Qs, Qd, Qdd = ca.horzcat(*qs), ca.horzcat(*qds), ca.horzcat(*qdds)
        TAU = tau_fn.map(N, "serial")(Qs, Qd, Qdd)
        W = ca.horzcat(*ws)
        J = ca.sum2(W * ca.sum1(TAU ** 2))
        J_SCALE = 1e-10  # IPOPT sees J / 1e10 (J ~ 1e11 N^2 m^2 s)

        rows, lo, hi, fam, scale = [], [], [], [], []

        def add(expr, l, u, family, s=1.0):
            expr = ca.vec(expr)
            n = expr.numel()
            rows.append(expr / s)
            lo.extend([l / s] * n if np.isscalar(l) else list(np.asarray(l) / s))
            hi.extend([u / s] * n if np.isscalar(u) else list(np.asarray(u) / s))
            fam.extend([family] * n)
            scale.extend([s] * n)

        G = [geom_fn(k) for k in K]  # (tip, heel, pin, heading)
        tip = [g[0] for g in G]
        ter = self.terrain
        tk = sc["task"]
        inf = ca.inf
        # 1 swept volume
        p = [tip[i] for i in DIG_KEYPOINTS]
        area = 0
        for i in range(4):
            a, b = p[i], p[(i + 1) % 4]
            area = area + b[0] * a[1] - a[0] * b[1]
        add(0.5 * m.width * area, tk["volume_min"], tk["volume_max"], "swept_volume")
        # 2 depth: tip window, heel <= Z2 at b, c
        for k in (1, 2):
            for pt, lower in ((G[k][0], tk["depth_min"]), (G[k][1], -inf)):
                s, _ = ter.height_slope(pt[0])
                add(s - pt[1], lower, tk["depth_max"], "depth")
        # 3 on the surface at a and d
        for k in (0, 4):
            s, _ = ter.height_slope(tip[k][0])
            add(tip[k][1] - s, -SURFACE_BAND, SURFACE_BAND, "on_surface")
        # 4 entry heading cone around -n(r_a)
        na = normal_sym(ter, tip[0][0])
        n1, n2 = cone_normals(-na, self.alpha_entry)
        add(ca.vertcat(ca.dot(G[0][3], n1), ca.dot(G[0][3], n2)), -inf, 0, "entry_heading")
        # 5 lift heading cone around +z
        l1, l2 = cone_normals(ca.DM([0, 1]), self.alpha_lift)
        for k in self.lift:
            add(ca.vertcat(ca.dot(G[k][3], l1), ca.dot(G[k][3], l2)), -inf, 0, "lift_heading")
        # 6 penetration
        add(ca.dot(tip[1] - tip[0], na), -inf, 0, "penetration_direction")
        # 7 monotonic heading (every pair) and translation (i = 0..2)
        for i in range(self.M):
            add(monotonic_turn_row(G[i][3], G[i + 1][3]), -inf, 0, "heading_monotonic")
        for i in range(3):
            ta, tb = tip[i + 1] - tip[i], tip[i + 2] - tip[i + 1]
            add(monotonic_turn_row(ta, tb), -inf, 0, "translation_monotonic")
        # 8 velocity: every state's qd is some v_i (or 0), so the distinct rows suffice
        for i in range(self.M):
            add(v[i][1:], -m.v_max[1:], m.v_max[1:], "velocity")
        # 9 torque at every state
        add(TAU, np.tile(-m.tau_max, N), np.tile(m.tau_max, N), "torque",
            s=1.0)  # scaled below per joint
        # per-joint scaling of the torque rows
        nt = 4 * N
        rows[-1] = rows[-1] / ca.DM(np.tile(m.tau_max, N))
        lo[-nt:] = [-1.0] * nt
        hi[-nt:] = [1.0] * nt
        scale[-nt:] = list(np.tile(m.tau_max, N))
        # 12 pump flow: sum_j max(head_j sdot_j, -annulus_j sdot_j) <= Q_max, exactly
        # as the 8 sign choices (the swing rate is 0: the swing is held)
        if self.pump_flow:
            pf_fn = pump_rows_function(m)
            add(pf_fn.map(N, "serial")(Qs, Qd), -inf, m.pump_flow_max, "pump_flow",
                s=m.pump_flow_max)
        # 13 dig zone
        for k in range(5):
            add(tip[k][0], self.zone[0], self.zone[1], "dig_zone")
        # 14 lift clearance
        for k in self.lift:
            for pt in G[k][:3]:
                s, _ = ter.height_slope(pt[0])
                add(pt[1] - s, 0, inf, "lift_clearance")
        g = ca.vertcat(*rows)
        self.graph = dict(x=x, f=J * J_SCALE, g=g, J=J, lbg=np.array(lo), ubg=np.array(hi),
                          family=fam, scale=np.array(scale), J_SCALE=J_SCALE, N=N,
                          tau_fn=tau_fn, geom_fn=geom_fn, kinds=kinds)
        self.build_time = time.perf_counter() - t0
        return self.graph

    def family_violations(self, gval):
        """Largest violation per family in the family's units (unscaled)."""
        gr = self.graph
        out = {}
        viol = np.maximum(gr["lbg"] - gval, gval - gr["ubg"]).clip(min=0) * gr["scale"]
        fam = np.array(gr["family"])
        for f in sorted(set(gr["family"])):
            out[f] = float(viol[fam == f].max())
        return out


# --------------------------------------------------------------------------
# Checker replica (checker.rs) on the true terrain, with this model


class Acc:
    def __init__(self):
        self.fam = {}

    @staticmethod
    def tol(family, limit):
        if family in DYNAMIC:
            return 1e-3 * abs(limit)
        return 1e-6 * max(abs(limit), 1.0)

    def put(self, family, value, lower, upper, where=None):
        margin = min(value - lower, upper - value)
        if math.isnan(margin):
            margin = -math.inf
        limit = lower if value - lower <= upper - value else upper
        score = margin / self.tol(family, limit)
        s = self.fam.setdefault(family, dict(rows=0, worst=None, score=math.inf))
        s["rows"] += 1
        if s["worst"] is None or score < s["score"]:
            s["worst"] = dict(value=value, lower=lower, upper=upper, margin=margin, limit=limit,
                              where=where)
            s["score"] = score


def turn(a, b):
    return math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])


def check_replica(prob, keypoints, intervals, Q=None):
    """Re-evaluates a plan as checker.rs does: keypoint families as angles, a 1 ms
    grid, every junction with both velocities, the plan's own states; torque cost
    on the plan's waypoints. Uses the true piecewise-linear terrain."""
    m, sc = prob.m, prob.sc
    Q = Q or prob.Q
    ter = prob.terrain_true
    tau_fn = torque_function(m, prob.soil, ter, "tau_check")
    geom_fn = geometry_function(m)
    kp = [np.array(k, float) for k in keypoints]
    T = [float(t) for t in intervals]
    M = len(T)
    times = np.concatenate([[0.0], np.cumsum(T)])
    acc = Acc()
    poses = []
    for k in kp:
        tip, heel, pin, d = (np.array(a).ravel() for a in geom_fn(k))
        # checker.rs: r = hypot(x, y) for points (equal to the projection in front)
        poses.append(dict(tip=tip, heel=heel, pin=pin, heading=d))
    tk = sc["task"]
    area = 0.0
    for i in range(4):
        a = poses[DIG_KEYPOINTS[i]]["tip"]
        b = poses[DIG_KEYPOINTS[(i + 1) % 4]]["tip"]
        area += 0.5 * (b[0] - a[0]) * (a[1] + b[1])
    acc.put("swept_volume", m.width * area, tk["volume_min"], tk["volume_max"])
    depth = lambda p: ter.height_f(p[0]) - p[1]
    for k in (1, 2):
        acc.put("depth", depth(poses[k]["tip"]), tk["depth_min"], tk["depth_max"], f"k{k} tip")
        acc.put("depth", depth(poses[k]["heel"]), -math.inf, tk["depth_max"], f"k{k} heel")
    for k in (0, 4):
        acc.put("on_surface", -depth(poses[k]["tip"]), -SURFACE_BAND, SURFACE_BAND, f"k{k}")
    na = ter.normal_f(poses[0]["tip"][0])
    acc.put("entry_heading", abs(turn(poses[0]["heading"], -na)), -math.inf, prob.alpha_entry)
    for k in prob.lift:
        acc.put("lift_heading", abs(turn(poses[k]["heading"], [0, 1])), -math.inf,
                prob.alpha_lift, f"k{k}")
    d = poses[1]["tip"] - poses[0]["tip"]
    acc.put("penetration_direction", float(d @ na), -math.inf, 0.0)
    for i in range(len(kp) - 1):
        acc.put("heading_monotonic", turn(poses[i]["heading"], poses[i + 1]["heading"]),
                -math.inf, 0.0, f"k{i}")
    # A translation shorter than STILL_TIP has no direction: the turn is
    # measured across it (as planner-core's checker does).
    before = None
    for i in range(4):
        t = poses[i + 1]["tip"] - poses[i]["tip"]
        if math.hypot(t[0], t[1]) < STILL_TIP:
            continue
        if before is not None:
            acc.put("translation_monotonic", turn(before[1], t), -math.inf, 0.0, f"k{before[0]}")
        before = (i, t)
    for mi, q in enumerate(kp):
        for j in range(NJ):
            acc.put("joint_limits", q[j], m.q_min[j], m.q_max[j], f"k{mi} {JOINTS[j]}")
    for i, t in enumerate(T):
        acc.put("interval_bounds", t, prob.Tmin, prob.Tmax, f"T{i}")
    for k in range(5):
        acc.put("dig_zone", poses[k]["tip"][0], prob.zone[0], prob.zone[1], f"k{k}")
    for k in prob.lift:
        for part in ("tip", "heel", "pin"):
            acc.put("lift_clearance", -depth(poses[k][part]), 0.0, math.inf, f"k{k} {part}")

    # states: grid, junctions, the plan's own
    v = [(kp[i + 1] - kp[i]) / T[i] for i in range(M)]
    states = []
    total = times[-1]
    n_grid = total / GRID_STEP
    n_steps = math.floor(n_grid)
    last_on_grid = n_steps * GRID_STEP >= total
    for k in range(n_steps + 1 + (0 if last_on_grid else 1)):
        t = min(k * GRID_STEP, total) if k <= n_steps else total
        if t >= total:
            states.append((kp[M], np.zeros(NJ), np.zeros(NJ), 0.0, f"t={t:.3f}"))
            continue
        i = 0
        while i + 1 < M and t >= times[i + 1]:
            i += 1
        u = min(max((t - times[i]) / T[i], 0.0), 1.0)
        states.append((kp[i] + u * (kp[i + 1] - kp[i]), v[i], np.zeros(NJ), 0.0, f"t={t:.3f}"))
    for i in range(M + 1):
        vin = np.zeros(NJ) if i == 0 else v[i - 1]
        vout = np.zeros(NJ) if i == M else v[i]
        if i == 0:
            a = vout / (T[0] / Q)
        elif i == M:
            a = -vin / (T[M - 1] / Q)
        else:
            a = (vout - vin) / (0.5 * (T[i - 1] + T[i]) / Q)
        for vel in (vin, vout):
            states.append((kp[i], vel, a, 0.0, f"junction k{i}"))
    qs, qds, qdds, ws, kinds, _ = paper_states([ca.DM(k) for k in kp], T, Q)
    for q, qd, qdd, w, kd in zip(qs, qds, qdds, ws, kinds):
        states.append((np.array(q).ravel(), np.array(qd).ravel(), np.array(qdd).ravel(),
                       float(w), f"state {kd}"))
    RANGE_TOLERANCE = 1e-9  # model.rs check_position
    in_range = [bool(np.all(s[0] >= m.q_min - RANGE_TOLERANCE) and np.all(s[0] <= m.q_max + RANGE_TOLERANCE))
                for s in states]
    S = len(states)
    taus = np.array(tau_fn.map(S)(np.array([s[0] for s in states]).T,
                                  np.array([s[1] for s in states]).T,
                                  np.array([s[2] for s in states]).T))
    cost = 0.0
    out_of_range = 0
    for idx, (q, qd, qdd, w, where) in enumerate(states):
        for j in range(NJ):
            acc.put("velocity", qd[j], -m.v_max[j], m.v_max[j], f"{where} {JOINTS[j]}")
            acc.put("joint_limits", q[j], m.q_min[j], m.q_max[j], f"{where} {JOINTS[j]}")
        acc.put("pump_flow", m.pump_flow_f(q, qd), -math.inf, m.pump_flow_max, where)
        if not in_range[idx]:
            out_of_range += 1
            if w > 0:
                cost = math.nan
            continue
        for j in range(NJ):
            acc.put("torque", taus[j, idx], -m.tau_max[j], m.tau_max[j], f"{where} {JOINTS[j]}")
        if w > 0:
            cost += w * float(taus[:, idx] @ taus[:, idx])
    enforced = {f: (f != "pump_flow" or prob.pump_flow) for f in FAMILIES}
    feasible = all(
        (not enforced[f]) or acc.fam[f]["worst"]["margin"] >= -Acc.tol(f, acc.fam[f]["worst"]["limit"])
        for f in FAMILIES)
    return dict(torque_cost=cost, families=acc.fam, feasible=feasible,
                out_of_range_states=out_of_range, grid_states=n_steps + 1)


# --------------------------------------------------------------------------
# The Rust side


def have_excavator():
    return os.path.isfile(EXCAVATOR) and os.access(EXCAVATOR, os.X_OK)


def build_excavator():
    """Rebuilds the default binary, this checkout's release build (a no-op
    when it is fresh): a build left over from another commit or a scratch
    edit would otherwise fill our columns with another solver's plans.
    An explicit EXCAVATOR_BIN is used as given."""
    if "EXCAVATOR_BIN" in os.environ:
        return
    cmd = ["cargo", "build", "--release", "-p", "runtime", "--bin", "excavator"]
    try:
        r = subprocess.run(cmd, cwd=REPO)
    except FileNotFoundError:
        raise SystemExit("cargo not found: build the planner with `" + " ".join(cmd)
                         + "` and set EXCAVATOR_BIN to the binary")
    if r.returncode != 0:
        raise SystemExit("`" + " ".join(cmd) + f"` failed (exit {r.returncode}), see above")


def rust_check(scenario, plan_path=None, pump_flow=True, workdir=None):
    tag = os.path.splitext(os.path.basename(plan_path))[0] if plan_path else "initial"
    out = os.path.join(workdir or tempfile.mkdtemp(),
                       f"check_{scenario}_{tag}_{'on' if pump_flow else 'off'}.json")
    cmd = [EXCAVATOR, "--config", CONFIG, "check", "--scenario", scenario, "--json", out,
           "--pump-flow", "on" if pump_flow else "off"]
    if plan_path:
        cmd += ["--plan", plan_path]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode not in (0, 1) or not os.path.exists(out):
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()}")
    with open(out) as fh:
        return json.load(fh)


def rust_has_plan():
    if not have_excavator():
        return False
    r = subprocess.run([EXCAVATOR, "--config", CONFIG, "plan", "--help"], capture_output=True, text=True)
    return r.returncode == 0


def rust_plan(scenario, pump_flow, workdir):
    out = os.path.join(workdir, f"ours_{scenario}_{'on' if pump_flow else 'off'}.json")
    cmd = [EXCAVATOR, "--config", CONFIG, "plan", "--scenario", scenario, "--mode", "paper",
           "--pump-flow", "on" if pump_flow else "off", "--init", "scenario", "--json", out]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if not os.path.exists(out):
        return dict(error=f"exit {r.returncode}: {r.stderr.strip()[-400:]}", wall_s=wall)
    with open(out) as fh:
        d = json.load(fh)
    d["wall_s"] = wall
    return d


# --------------------------------------------------------------------------
# Self-check


def smooth_height_literal(pts, r, width):
    """terrain.rs Terrain::smooth_height transcribed line by line (for the self-check of
    the closed form used in Terrain.height_slope)."""
    n = len(pts)
    seg = lambda i: (pts[i + 1][1] - pts[i][1]) / (pts[i + 1][0] - pts[i][0])
    k_ = sum(1 for p in pts if p[0] < r)
    i = min(max(k_, 1), n - 1) - 1
    for k in (i, i + 1):
        w = width / 2
        if k > 0:
            w = min(w, 0.5 * (pts[k][0] - pts[k - 1][0]))
        if k + 1 < n:
            w = min(w, 0.5 * (pts[k + 1][0] - pts[k][0]))
        rk = pts[k][0]
        if abs(r - rk) < w:
            ml = 0.0 if k == 0 else seg(k - 1)
            mr = 0.0 if k + 1 == n else seg(k)
            x = r - rk + w
            return pts[k][1] + ml * (r - rk) + (mr - ml) * x * x / (4 * w), ml + (mr - ml) * x / (2 * w)
    t = Terrain(pts)
    return t.height_f(r), t.slope_f(r)


def terrain_selfcheck(names):
    worst = 0.0
    for name in names:
        pts = load_scenario(name)["terrain"]["points"]
        for width in (0.0, 0.2, 0.5, 2.0):
            t = Terrain(pts, width)
            r = ca.SX.sym("r")
            f = ca.Function("s", [r], list(t.height_slope(r)))
            for rv in np.linspace(pts[0][0] - 1.5, pts[-1][0] + 1.5, 4001):
                s_lit, ds_lit = smooth_height_literal(pts, rv, width) if width > 0 else (
                    Terrain(pts).height_f(rv), Terrain(pts).slope_f(rv))
                s_c, ds_c = (float(v) for v in f(rv))
                worst = max(worst, abs(s_c - s_lit), abs(ds_c - ds_lit))
    return worst


# Probe plans of the NLP-row check: keypoint spreads (rad) and seeds. The
# spreads put every family's boundary in reach (1 cm surface band at 0.01 rad,
# depth window and cones at 0.05-0.1 rad); the seeds make it deterministic.
PROBE_SIGMAS = (0.01, 0.03, 0.06, 0.1)
PROBE_SEEDS = range(101, 104)
# Torque and pump flow: the checker also evaluates the 1 ms grid between the
# NLP's states, so it may find a violation the states miss; only one above
# this fraction of the limit must show in the NLP rows too.
PROBE_GRID_SLACK = 0.05


def nlp_verdicts(prob, gval, x):
    """Per family: does some NLP row (or variable bound) violate it, by the
    checker's tolerance of that family (problem.md: 1e-6 relative for the
    geometric families, 0.1 % of the limit for velocity, torque, pump flow)?"""
    gr = prob.graph
    fam = np.array(gr["family"])
    lo, hi = gr["lbg"] * gr["scale"], gr["ubg"] * gr["scale"]
    val = gval * gr["scale"]
    out = {}
    for f in sorted(set(gr["family"])):
        sel = fam == f
        bad = False
        for v, l, u in zip(val[sel], lo[sel], hi[sel]):
            lim = l if v - l <= u - v else u
            if min(v - l, u - v) < -Acc.tol(f, lim):
                bad = True
                break
        out[f] = bad
    lbx, ubx = prob.x_bounds()
    nk3 = 3 * prob.nk
    out["joint_limits"] = bool(np.any(x[:nk3] < lbx[:nk3] - 1e-9) or np.any(x[:nk3] > ubx[:nk3] + 1e-9))
    if not prob.fixed:
        t, tl, tu = x[nk3:], lbx[nk3:], ubx[nk3:]
        out["interval_bounds"] = bool(np.any(t < tl - 1e-6 * np.maximum(tl, 1))
                                      or np.any(t > tu + 1e-6 * np.maximum(tu, 1)))
    return out


def probe_rows(machine, soils, name, workdir):
    """The NLP's own rows (as IPOPT sees them) against `excavator check` on
    probe plans around the initial trajectory: every family present in the
    NLP must be judged violated exactly when the checker judges it violated
    (torque and pump flow: see PROBE_GRID_SLACK). At the initial trajectory
    alone most families are far from their bounds, so an NLP row with a wrong
    bound or sign (an easier or a different problem) would pass unseen.
    Returns (ok, per-family counts of probes the checker found violated,
    probes, mismatches)."""
    sc = load_scenario(name)
    prob = Problem(machine, soils, sc, pump_flow=True, smoothing=0.0)
    gr = prob.build()
    fg = ca.Function("g_probe", [gr["x"]], [gr["g"]])
    hits, mismatches, n = {}, [], 0
    for sigma in PROBE_SIGMAS:
        for seed in PROBE_SEEDS:
            rng = np.random.default_rng(seed)
            kp = prob.k0.copy()
            kp[:, 1:] += rng.normal(0, sigma, kp[:, 1:].shape)
            kp = np.clip(kp, machine.q_min, machine.q_max)
            T = [prob.T0] * prob.M if prob.fixed else list(rng.uniform(0.25, 1.6, prob.M))
            x = np.array(list(kp[:, 1:].reshape(-1)) + ([] if prob.fixed else T))
            path = os.path.join(workdir, f"probe_{name}_{sigma}_{seed}.json")
            with open(path, "w") as fh:
                json.dump(dict(keypoints=kp.tolist(), intervals=T, mode="paper",
                               waypoints_per_segment=prob.Q), fh)
            rc = rust_check(name, path, workdir=workdir)
            nlp = nlp_verdicts(prob, np.array(fg(x)).ravel(), x)
            n += 1
            for f in rc["families"]:
                fn = f["family"]
                if fn not in nlp:
                    continue
                rust_bad = not f["satisfied"]
                hits[fn] = hits.get(fn, 0) + int(rust_bad)
                if nlp[fn] == rust_bad:
                    continue
                if fn in ("torque", "pump_flow") and rust_bad and not nlp[fn]:
                    lim = abs(f["worst"]["limit"])
                    if f["max_violation"] <= PROBE_GRID_SLACK * lim:
                        continue
                mismatches.append(f"{fn} (sigma {sigma}, seed {seed}): checker "
                                  f"{'violated' if rust_bad else 'satisfied'}, NLP rows "
                                  f"{'violated' if nlp[fn] else 'satisfied'}")
    return not mismatches, hits, n, mismatches


def selfcheck(machine, soils, names, workdir):
    tw = terrain_selfcheck(names)
    print(f"terrain: closed form vs terrain.rs smooth_height/height/slope (W = 0, 0.2, 0.5, 2 m, "
          f"4001 r per scenario): max |diff| {tw:.2e} {'ok' if tw < 1e-12 else 'MISMATCH'}")
    if not have_excavator():
        raise SystemExit(f"{EXCAVATOR} not found: build it with cargo build --release -p runtime")
    ok = tw < 1e-12
    results = []
    for name in names:
        sc = load_scenario(name)
        prob = Problem(machine, soils, sc, pump_flow=True, smoothing=0.0)
        T = [prob.T0] * prob.M
        mine = check_replica(prob, prob.k0, T)
        rust = rust_check(name, workdir=workdir)
        rel = abs(mine["torque_cost"] - rust["torque_cost"]) / abs(rust["torque_cost"])
        good = bool(rel < 1e-6)
        print(f"\n== {name}: torque_cost ours-peer {mine['torque_cost']:.10e} "
              f"rust {rust['torque_cost']:.10e} rel {rel:.2e} (abs {abs(mine['torque_cost'] - rust['torque_cost']):.3g}) {'ok' if good else 'MISMATCH'}")
        ok &= good
        fam_res = {}
        for f in rust["families"]:
            fn = f["family"]
            rv = f["worst"]["value"]
            mv = mine["families"][fn]["worst"]["value"]
            d = abs(mv - rv)
            tol = 1e-6 * max(abs(rv), 1.0)
            if fn == "torque":
                tol = 1e-6 * abs(rv)
            fok = bool(d <= tol)
            ok &= fok
            fam_res[fn] = dict(rust=rv, peer=mv, abs_diff=d, ok=fok,
                               rows_rust=f["checked"], rows_peer=mine["families"][fn]["rows"])
            print(f"  {fn:22s} rust {rv: .10g}  peer {mv: .10g}  |diff| {d:.2e}  "
                  f"rows {f['checked']}/{mine['families'][fn]['rows']}  {'ok' if fok else 'MISMATCH'}"
                  f"  [{mine['families'][fn]['worst']['where'] or ''}]")
        # the NLP's own rows at the same point (cost on the solver's surface)
        gr = prob.build()
        fg = ca.Function("fg", [gr["x"]], [gr["J"], gr["g"]])
        Jn, gn = fg(prob.x_initial())
        gn = np.array(gn).ravel()
        viol = prob.family_violations(gn)
        relJ = abs(float(Jn) - rust["torque_cost"]) / rust["torque_cost"]
        print(f"  NLP cost {float(Jn):.10e} (rel {relJ:.2e} vs rust); NLP rows violated: "
              + (", ".join(f"{k} {v:.3g}" for k, v in viol.items() if v > 1e-9) or "none"))
        ok &= relJ < 1e-6
        fv_rust = {"on_surface" if v.endswith("_on_surface") else v for v in rust["violated"]}
        fv_nlp = {k for k, v in viol.items() if v > 1e-6}
        print(f"  violated families: rust {sorted(fv_rust)}, NLP rows {sorted(fv_nlp)}")
        ok &= (fv_rust == fv_nlp)
        # a perturbed plan (keypoints moved, intervals 0.7..1.4 s): exercises T != 1,
        # other velocities and accelerations; compared through `check --plan`
        rng = np.random.default_rng(11)
        kp = prob.k0.copy()
        kp[:, 1:] += rng.normal(0, 0.02, kp[:, 1:].shape)
        kp = np.clip(kp, machine.q_min, machine.q_max)
        Tp = list(rng.uniform(0.7, 1.4, prob.M))
        plan_path = os.path.join(workdir, f"perturbed_{name}.json")
        with open(plan_path, "w") as fh:
            json.dump(dict(keypoints=kp.tolist(), intervals=Tp, mode="paper",
                           waypoints_per_segment=prob.Q), fh)
        rp = rust_check(name, plan_path, workdir=workdir)
        mp = check_replica(prob, kp, Tp)
        relp = abs(mp["torque_cost"] - rp["torque_cost"]) / abs(rp["torque_cost"])
        worst_fam = 0.0
        for f in rp["families"]:
            rv, mv = f["worst"]["value"], mp["families"][f["family"]]["worst"]["value"]
            sc_ = abs(rv) if f["family"] == "torque" else max(abs(rv), 1.0)
            worst_fam = max(worst_fam, abs(mv - rv) / sc_)
        rv_set = {"on_surface" if v.endswith("_on_surface") else v for v in rp["violated"]}
        mv_set = {f for f in FAMILIES if mp["families"][f]["worst"]["margin"]
                  < -Acc.tol(f, mp["families"][f]["worst"]["limit"])}
        pok = bool(relp < 1e-6 and worst_fam < 1e-6 and rv_set == mv_set)
        ok &= pok
        print(f"  perturbed plan: torque_cost rust {rp['torque_cost']:.10e} peer "
              f"{mp['torque_cost']:.10e} rel {relp:.2e}; worst family |diff| (rel) {worst_fam:.2e}; "
              f"violated rust {sorted(rv_set)} peer {sorted(mv_set)} {'ok' if pok else 'MISMATCH'}")
        rok, hits, nprobe, mism = probe_rows(machine, soils, name, workdir)
        ok &= rok
        print(f"  NLP rows vs checker on {nprobe} probe plans: "
              + ", ".join(f"{f} {k}" for f, k in sorted(hits.items()))
              + f" violated (by the checker); {'ok' if rok else 'MISMATCH'}")
        for m_ in mism:
            print(f"    MISMATCH {m_}")
        results.append(dict(scenario=name, torque_cost_rust=rust["torque_cost"],
                            probes=dict(plans=nprobe, checker_violated=hits, mismatches=mism),
                            perturbed=dict(torque_cost_rust=rp["torque_cost"],
                                           torque_cost_peer=mp["torque_cost"], rel=relp,
                                           worst_family_rel_diff=worst_fam,
                                           violated_rust=sorted(rv_set), violated_peer=sorted(mv_set)),
                            torque_cost_peer=mine["torque_cost"], torque_cost_rel=rel,
                            nlp_cost=float(Jn), families=fam_res, rust_violated=sorted(fv_rust),
                            nlp_violated=sorted(fv_nlp)))
    print("\nSELFCHECK", "PASSED" if ok else "FAILED")
    ok = bool(ok)
    return ok, results


# --------------------------------------------------------------------------
# Solve


def solve(machine, soils, name, pump_flow=True, smoothing=0.0, hessian="exact", tol=1e-8,
          max_iter=3000, expand=True, workdir=None, verbose=False, mu_strategy="monotone",
          init_from=None):
    sc = load_scenario(name)
    prob = Problem(machine, soils, sc, pump_flow=pump_flow, smoothing=smoothing)
    t0 = time.perf_counter()
    gr = prob.build()
    opts = {
        "ipopt.tol": tol,
        "ipopt.constr_viol_tol": 1e-8,
        "ipopt.max_iter": max_iter,
        "ipopt.print_level": 5 if verbose else 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.mu_strategy": mu_strategy,
    }
    if hessian == "lbfgs":
        opts["ipopt.hessian_approximation"] = "limited-memory"
    if expand:
        opts["expand"] = True
    solver = ca.nlpsol("ipopt_plan", "ipopt", {"x": gr["x"], "f": gr["f"], "g": gr["g"]}, opts)
    t_build = time.perf_counter() - t0
    lbx, ubx = prob.x_bounds()
    x0 = prob.x_initial()
    if init_from:
        # start from another plan (e.g. our SQP's): its arm joints and, if free, intervals
        with open(init_from) as fh:
            pl = json.load(fh)
        kp = np.array(pl["keypoints"], float)
        x0 = list(kp[:, 1:].reshape(-1))
        if not prob.fixed:
            x0 += list(pl["intervals"])
        x0 = np.clip(np.array(x0), lbx, ubx)
    t1 = time.perf_counter()
    res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=gr["lbg"], ubg=gr["ubg"])
    t_solve = time.perf_counter() - t1
    st = solver.stats()
    x_raw = np.array(res["x"]).ravel()
    # IPOPT relaxes bounds by bound_relax_factor (1e-8); the checker's joint range has a
    # 1e-9 rad tolerance, so the solution is projected onto the bounds (moves <= ~1e-8).
    x = np.clip(x_raw, lbx, ubx)
    clip = float(np.max(np.abs(x - x_raw)))
    gval = np.array(ca.Function("g", [gr["x"]], [gr["g"]])(x)).ravel()
    K, T = prob.unpack(ca.DM(x))
    keypoints = [list(map(float, np.array(k).ravel())) for k in K]
    intervals = [float(t) for t in T]
    fJ = ca.Function("J", [gr["x"]], [gr["J"]])
    J = float(fJ(x))
    viol = prob.family_violations(gval)
    bound_viol = float(max(np.max(lbx - x), np.max(x - ubx), 0.0))
    out = dict(
        scenario=name, solver="casadi-ipopt", casadi_version=ca.__version__, mode="paper",
        waypoints_per_segment=prob.Q, pump_flow=pump_flow, terrain_smoothing=smoothing,
        soil_smoothing=dict(eps_v=EPS_V, eps_h=EPS_H, elements_per_plate=ELEMENTS_PER_PLATE),
        hessian=hessian, tol=tol, intervals_fixed=prob.fixed, expand=expand,
        mu_strategy=mu_strategy,
        status=st.get("return_status"), success=bool(st.get("success")),
        iterations=int(st.get("iter_count", -1)),
        torque_cost=J, total_time=float(sum(intervals)),
        max_constraint_violation=max(max(viol.values()), bound_viol),
        max_violation_by_family=viol,
        build_time_s=t_build, solve_time_s=t_solve,
        function_eval_wall_s=float(sum(v for k, v in st.items() if k.startswith("t_wall_nlp_"))),
        function_eval_wall_by_kind={k[7:]: float(v) for k, v in st.items() if k.startswith("t_wall_nlp_")},
        projection_onto_bounds=clip,
        n_variables=prob.n_x(), n_constraints=int(gr["g"].numel()),
        keypoints=keypoints, intervals=intervals,
        initial_torque_cost=float(fJ(x0)), init_from=init_from,
    )
    # Independent check: the replica here, and the Rust checker when available.
    rep = check_replica(prob, keypoints, intervals)
    out["peer_check"] = dict(feasible=rep["feasible"], torque_cost=rep["torque_cost"],
                             violated=[f for f in FAMILIES if rep["families"][f]["worst"]["margin"]
                                       < -Acc.tol(f, rep["families"][f]["worst"]["limit"])
                                       and (f != "pump_flow" or pump_flow)])
    if have_excavator():
        wd = workdir or tempfile.mkdtemp()
        plan_path = os.path.join(wd, f"ipopt_{name}_{'on' if pump_flow else 'off'}.json")
        with open(plan_path, "w") as fh:
            json.dump(dict(keypoints=keypoints, intervals=intervals, mode="paper",
                           waypoints_per_segment=prob.Q), fh)
        chk = rust_check(name, plan_path, pump_flow=pump_flow, workdir=wd)
        out["rust_check"] = dict(feasible=chk["feasible"], violated=chk["violated"],
                                 torque_cost=chk["torque_cost"], plan_file=plan_path)
    return out


def fmt_row(r):
    rc = r.get("rust_check", {})
    return (f"| {r['scenario']} | {'on' if r['pump_flow'] else 'off'} | {r['status']} | "
            f"{r['iterations']} | {r['build_time_s']:.2f} | {r['solve_time_s']:.2f} | "
            f"{r['torque_cost']:.6e} | {r['initial_torque_cost']:.4e} | {r['total_time']:.3f} | "
            f"{r['max_constraint_violation']:.1e} | {rc.get('feasible', 'n/a')} |")


TABLE_HEAD = ("| scenario | pump | IPOPT status | iter | build s | solve s | torque_cost | "
              "initial cost | total time s | max viol | rust check feasible |\n"
              "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|")


def compare(machine, soils, names, pumps, args, workdir):
    has_plan = rust_has_plan()
    if not has_plan:
        print(f"NOTE: `{EXCAVATOR} plan` does not exist (yet): the table shows IPOPT only; "
              "rerun --compare once the planner command is on main.", file=sys.stderr)
        print(f"NOTE: `{EXCAVATOR} plan` does not exist (yet): only the IPOPT columns are filled.")
    reuse = {}
    if args.ipopt_json:
        with open(args.ipopt_json) as fh:
            for r in json.load(fh):
                r = r.get("ipopt", r)
                reuse[(r["scenario"], r["pump_flow"])] = r
    rows = []
    for name in names:
        for pf in pumps:
            if (name, pf) in reuse:
                r = dict(reuse[(name, pf)])
                # re-check the reused plan with the current binary
                plan_path = os.path.join(workdir, f"ipopt_{name}_{'on' if pf else 'off'}.json")
                with open(plan_path, "w") as fh:
                    json.dump(dict(keypoints=r["keypoints"], intervals=r["intervals"], mode="paper",
                                   waypoints_per_segment=r["waypoints_per_segment"]), fh)
                chk = rust_check(name, plan_path, pump_flow=pf, workdir=workdir)
                r["rust_check"] = dict(feasible=chk["feasible"], violated=chk["violated"],
                                       torque_cost=chk["torque_cost"], plan_file=plan_path)
            else:
                r = solve(machine, soils, name, pump_flow=pf, smoothing=args.terrain_smoothing,
                          hessian=args.hessian, tol=args.tol, expand=args.expand, workdir=workdir,
                          mu_strategy=args.mu_strategy)
            ours = rust_plan(name, pf, workdir) if has_plan else None
            if ours is not None and "error" not in ours and ours.get("keypoints"):
                p = os.path.join(workdir, f"ours_{name}_{'on' if pf else 'off'}.json")
                try:
                    oc = rust_check(name, p, pump_flow=pf, workdir=workdir)
                    ours["checker_feasible"] = oc["feasible"]
                    ours["checker_torque_cost"] = oc["torque_cost"]
                    ours["checker_violated"] = oc["violated"]
                except RuntimeError as e:
                    ours["checker_feasible"] = f"check failed: {e}"
            if ours is not None:  # keep the scalars and the plan, not the series
                keep = ("keypoints", "intervals", "violated", "checker_violated", "smoothing")
                ours = {k: v for k, v in ours.items()
                        if k in keep or not isinstance(v, (list, dict))}
            rows.append(dict(ipopt=r, ours=ours))
            # A reused result's time is the earlier run's, not a solve now.
            how = f"reused from {args.ipopt_json}, solved" if (name, pf) in reuse else "solved"
            print(f"[{name} pump {'on' if pf else 'off'}] IPOPT {r['status']} J={r['torque_cost']:.6e} "
                  f"{how} in {r['solve_time_s']:.2f} s", file=sys.stderr)
    print("\n| scenario | pump | ours time ms | ours cost | ours feasible (checker) | IPOPT time s "
          "(build + solve) | IPOPT cost | IPOPT feasible (checker) | cost ratio ours/IPOPT | "
          "ours T s | IPOPT T s |")
    print("|---|---|---:|---:|---|---:|---:|---|---:|---:|---:|")
    for row in rows:
        r, o = row["ipopt"], row["ours"]
        ipf = r.get("rust_check", {}).get("feasible", "n/a")
        if o is None:
            ot = oc_ = of = ratio = oT = "n/a (no `excavator plan`)"
        elif "error" in o:
            ot = oc_ = of = ratio = oT = f"error: {o['error'][:60]}"
        else:
            ot = f"{o.get('solve_time_us', float('nan')) / 1000:.1f}"
            oc_ = f"{o.get('torque_cost', float('nan')):.6e}"
            of = f"{o.get('checker_feasible', 'n/a')} (own: {o.get('feasible')}, {o.get('status')})"
            ratio = f"{o['torque_cost'] / r['torque_cost']:.4f}" if o.get("torque_cost") else "n/a"
            if o.get("checker_torque_cost") and o.get("torque_cost") and abs(
                    o["checker_torque_cost"] - o["torque_cost"]) > 1e-6 * abs(o["torque_cost"]):
                oc_ += f" (checker {o['checker_torque_cost']:.6e})"
            oT = f"{o.get('total_time', float('nan')):.3f}"
        print(f"| {r['scenario']} | {'on' if r['pump_flow'] else 'off'} | {ot} | {oc_} | {of} | "
              f"{r['build_time_s']:.2f} + {r['solve_time_s']:.2f} | {r['torque_cost']:.6e} | {ipf} "
              f"({r['status']}) | {ratio} | {oT} | {r['total_time']:.3f} |")
    return rows


def merge_best(paths):
    """Per (scenario, pump): the lowest torque cost among the checker-feasible solutions
    of several runs (different IPOPT settings reach different local optima); if none is
    feasible, the lowest cost. Each record gets `selected_from` and `alternatives`."""
    best = {}
    for path in paths:
        with open(path) as fh:
            for r in json.load(fh):
                r = dict(r.get("ipopt", r))
                r["source_file"] = os.path.relpath(path, REPO)
                best.setdefault((r["scenario"], r["pump_flow"]), []).append(r)
    out = []
    for key in sorted(best, key=lambda k: (k[0], not k[1])):
        cands = best[key]
        feas = [c for c in cands if c.get("rust_check", {}).get("feasible")]
        pick = min(feas or cands, key=lambda c: c["torque_cost"])
        pick = dict(pick)
        pick["alternatives"] = [dict(source_file=c["source_file"], mu_strategy=c.get("mu_strategy"),
                                     hessian=c.get("hessian"), torque_cost=c["torque_cost"],
                                     status=c["status"], iterations=c["iterations"],
                                     checker_feasible=c.get("rust_check", {}).get("feasible"))
                                for c in cands]
        out.append(pick)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="all", help="scenario name (config/scenarios) or all")
    ap.add_argument("--selfcheck", action="store_true", help="compare cost and every family with `excavator check` at the initial trajectories")
    ap.add_argument("--compare", action="store_true", help="also run `excavator plan` and print a side-by-side table (pump on and off)")
    ap.add_argument("--pump-flow", choices=("on", "off", "both"), default="on")
    ap.add_argument("--terrain-smoothing", type=float, default=0.0, help="blend width W of the solver's terrain, m (0: true piecewise-linear terrain)")
    ap.add_argument("--hessian", choices=("exact", "lbfgs"), default="exact")
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--no-expand", dest="expand", action="store_false", help="keep the MX graph (mapped SX torque functions) instead of expanding it to SX: cheaper to build, ~5x slower per iteration")
    ap.add_argument("--mu-strategy", choices=("monotone", "adaptive"), default="monotone")
    ap.add_argument("--verbose", action="store_true", help="IPOPT print_level 5")
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--init-from", metavar="PLAN.json", help="start IPOPT from this plan's keypoints (and intervals) instead of the scenario's initial trajectory")
    ap.add_argument("--merge", nargs="+", metavar="RUN.json", help="write (to --json) the best checker-feasible IPOPT result per scenario and pump over several --json runs")
    ap.add_argument("--ipopt-json", help="--compare: reuse the IPOPT results of an earlier --json run instead of solving again")
    ap.add_argument("--workdir", help="directory for plan/check JSON files (default: a temp dir)")
    args = ap.parse_args()

    machine = Machine(load_toml(os.path.join(CONFIG, "machine.toml")))
    soils = load_toml(os.path.join(CONFIG, "soils.toml"))
    names = scenario_names() if args.scenario == "all" else [args.scenario]
    workdir = args.workdir or tempfile.mkdtemp(prefix="ipopt_plan_")
    os.makedirs(workdir, exist_ok=True)
    pumps = {"on": [True], "off": [False], "both": [True, False]}[args.pump_flow]

    if args.merge:
        merged = merge_best(args.merge)
        for r in merged:
            print(f"{r['scenario']:30s} pump {'on ' if r['pump_flow'] else 'off'} {r['torque_cost']:.6e} "
                  f"from {r['source_file']} ({r.get('mu_strategy')}); alternatives "
                  + ", ".join(f"{a['torque_cost']:.4e}{'' if a['checker_feasible'] else ' (infeasible)'}"
                              for a in r["alternatives"]))
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(merged, fh, indent=1)
        return
    if args.selfcheck or args.compare:
        build_excavator()
    if args.selfcheck:
        ok, res = selfcheck(machine, soils, names, workdir)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(dict(selfcheck=res, passed=ok), fh, indent=1)
        sys.exit(0 if ok else 1)
    if args.compare:
        if args.pump_flow == "on" and "--pump-flow" not in sys.argv:
            pumps = [True, False]
        rows = compare(machine, soils, names, pumps, args, workdir)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(rows, fh, indent=1)
        return
    results = []
    print(TABLE_HEAD)
    for name in names:
        for pf in pumps:
            r = solve(machine, soils, name, pump_flow=pf, smoothing=args.terrain_smoothing,
                      hessian=args.hessian, tol=args.tol, expand=args.expand, workdir=workdir,
                      verbose=args.verbose, mu_strategy=args.mu_strategy, init_from=args.init_from)
            results.append(r)
            print(fmt_row(r), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
