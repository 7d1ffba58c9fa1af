#!/usr/bin/env python3
"""Reference data for planner-core's rigid-body model, computed with Pinocchio.

    .venv/bin/python tools/peers/pinocchio_ref.py --machine config/machine.toml \
        --n 1000 --seed 7 --out out/pinocchio_ref.json
    .venv/bin/python tools/peers/pinocchio_ref.py --machine config/machine.toml --selfcheck

The model is built by pinocchio_model.build() from machine.toml (no numbers in
this file are machine data). For each of n random states it records the
joint torques with and without a tip wrench, the mass matrix, the gravity
torque, the tip pose, three tip Jacobians and the RNEA derivatives.

Random draws (numpy.random.default_rng(seed), in this order, each as one
(n, k) array): q uniform in [q_min, q_max] per joint; qd uniform in
+-velocity_max; qdd uniform in +-2 rad/s^2; tip force uniform in +-1e5 N per
component; tip moment uniform in +-2e4 N m per component. The output is
deterministic for a given seed (and numpy / pinocchio version): floats are
written with Python's shortest round-trip repr.

The tip wrench (tip_force, tip_moment) acts ON the bucket at the tip frame B
and is expressed in B's axes (the soil's force on the bucket). It is fixed in
the bucket body: its derivatives with respect to q (dtau_dq_wrench) are those of
a body-fixed wrench, which is what Pinocchio's computeRNEADerivatives with fext
computes (fext is constant in the joint's local frame).

--selfcheck verifies the model independently of Pinocchio's own algorithms:
  (a) tip position at q = 0 equals (foot_r + L1 + L2 + L3, 0, foot_z);
  (b) the gravity torque rnea(q, 0, 0) at three poses equals a hand planar
      statics computation;
  (c) central finite differences of rnea match computeRNEADerivatives (with and
      without the wrench);
and, in addition, (d) the tip pose against the planar closed form of the
machine.toml header (with swing), (e) the three Jacobians against finite
differences of the tip pose, (f) mass matrix symmetry / positive definiteness,
crba == dtau_dqdd and rnea == M qdd + rnea(q, qd, 0), (g) the wrench sign:
tau_wrench - tau == -J_body^T [f; m]. Exits 1 on any failure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np
import pinocchio as pin

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import pinocchio_model as pm  # noqa: E402

QDD_MAX = 2.0          # rad/s^2
FORCE_MAX = 1.0e5      # N
MOMENT_MAX = 2.0e4     # N m

CONVENTIONS = {
    "units": "SI (m, kg, rad, s, N, N m)",
    "frames": "O: base, x forward, y left, z up, gravity (0,0,-g); B: tip frame on the bucket "
              "at (bucket.length,0,0) in the bucket frame, bucket orientation",
    "joint_order": ["swing", "boom", "stick", "bucket"],
    "matrices": "row-major lists of rows; dtau_dx[i][j] = d tau_i / d x_j",
    "tau": "rnea(q, qd, qdd) without wrench = M qdd + b(q, qd)",
    "tau_wrench": "rnea(q, qd, qdd, fext) = M qdd + b - J_body^T [tip_force; tip_moment]",
    "tip_wrench": "tip_force, tip_moment act ON the bucket at B, expressed in B's axes "
                  "(body-fixed wrench)",
    "mass_matrix": "crba(q), symmetrised (M + M^T)/2",
    "gravity_torque": "rnea(q, 0, 0)",
    "tip_rotation": "R_OB: column k = B's axis k expressed in O",
    "tip_position": "origin of B in O",
    "tip_jacobian_row_order": ["vx", "vy", "vz", "wx", "wy", "wz"],
    "tip_jacobian_body": "pin LOCAL: [v; w] = B-origin velocity and angular velocity, "
                         "both in B's axes",
    "tip_jacobian_world_aligned": "pin LOCAL_WORLD_ALIGNED: [v; w] = B-origin velocity and "
                                  "angular velocity, both in O's axes",
    "tip_jacobian_space": "pin WORLD: [v; w] spatial twist in O (v = velocity of the body "
                          "point at O's origin = v_B - w x p_B); Modern Robotics' J_s with "
                          "the two 3-row blocks swapped",
    "dtau_dq": "computeRNEADerivatives without wrench, d tau / d q",
    "dtau_dqd": "d tau / d qd",
    "dtau_dqdd": "d tau / d qdd (= mass matrix, symmetrised)",
    "dtau_dq_wrench": "computeRNEADerivatives with fext, wrench fixed in the bucket body",
    "dtau_dqd_wrench": "with fext (the wrench does not depend on qd)",
}


def _rows(a: np.ndarray) -> list:
    return np.asarray(a, dtype=float).tolist()


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)


class Peer:
    """Model + data + the tip frame, with the evaluations used here."""

    def __init__(self, machine: str):
        self.cfg = pm.load_machine(machine)
        self.model, self.tip = pm.build_from_dict(self.cfg)
        self.data = self.model.createData()
        self.bucket_joint = self.model.frames[self.tip].parentJoint

    def fext(self, force, moment) -> pin.StdVec_Force:
        return pm.external_forces(self.model, self.tip, force, moment)

    def tau(self, q, qd, qdd, fext=None) -> np.ndarray:
        if fext is None:
            return pin.rnea(self.model, self.data, q, qd, qdd).copy()
        return pin.rnea(self.model, self.data, q, qd, qdd, fext).copy()

    def derivatives(self, q, qd, qdd, fext=None):
        if fext is None:
            out = pin.computeRNEADerivatives(self.model, self.data, q, qd, qdd)
        else:
            out = pin.computeRNEADerivatives(self.model, self.data, q, qd, qdd, fext)
        return tuple(np.array(x, dtype=float) for x in out)

    def mass_matrix(self, q) -> np.ndarray:
        return _sym(np.array(pin.crba(self.model, self.data, q), dtype=float))

    def tip_pose(self, q):
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        oMb = self.data.oMf[self.tip]
        return oMb.rotation.copy(), oMb.translation.copy()

    def jacobians(self, q):
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        rf = pin.ReferenceFrame
        return {
            name: np.array(pin.getFrameJacobian(self.model, self.data, self.tip, ref), dtype=float)
            for name, ref in (
                ("tip_jacobian_body", rf.LOCAL),
                ("tip_jacobian_world_aligned", rf.LOCAL_WORLD_ALIGNED),
                ("tip_jacobian_space", rf.WORLD),
            )
        }

    def state(self, q, qd, qdd, force, moment) -> dict:
        nv = self.model.nv
        zero = np.zeros(nv)
        fext = self.fext(force, moment)
        rot, pos = self.tip_pose(q)
        d_q, d_qd, d_qdd = self.derivatives(q, qd, qdd)
        dw_q, dw_qd, _ = self.derivatives(q, qd, qdd, fext)
        rec = {
            "q": _rows(q),
            "qd": _rows(qd),
            "qdd": _rows(qdd),
            "tip_force": _rows(force),
            "tip_moment": _rows(moment),
            "tau": _rows(self.tau(q, qd, qdd)),
            "tau_wrench": _rows(self.tau(q, qd, qdd, fext)),
            "mass_matrix": _rows(self.mass_matrix(q)),
            "gravity_torque": _rows(self.tau(q, zero, zero)),
            "tip_rotation": _rows(rot),
            "tip_position": _rows(pos),
        }
        rec.update({k: _rows(v) for k, v in self.jacobians(q).items()})
        rec.update({
            "dtau_dq": _rows(d_q),
            "dtau_dqd": _rows(d_qd),
            "dtau_dqdd": _rows(_sym(d_qdd)),
            "dtau_dq_wrench": _rows(dw_q),
            "dtau_dqd_wrench": _rows(dw_qd),
        })
        return rec

    def draw(self, n: int, seed: int):
        rng = np.random.default_rng(seed)
        m = self.model
        nv = m.nv
        q = rng.uniform(m.lowerPositionLimit, m.upperPositionLimit, size=(n, nv))
        qd = rng.uniform(-m.velocityLimit, m.velocityLimit, size=(n, nv))
        qdd = rng.uniform(-QDD_MAX, QDD_MAX, size=(n, nv))
        force = rng.uniform(-FORCE_MAX, FORCE_MAX, size=(n, 3))
        moment = rng.uniform(-MOMENT_MAX, MOMENT_MAX, size=(n, 3))
        return q, qd, qdd, force, moment


# --------------------------------------------------------------------------
# Self-check


class Checker:
    def __init__(self):
        self.failures = 0

    def check(self, label: str, err: float, tol: float):
        ok = bool(np.isfinite(err)) and err <= tol
        print(f"  [{'ok' if ok else 'FAIL'}] {label}: {err:.3e} (tol {tol:.0e})")
        if not ok:
            self.failures += 1


def rel_err(a, b) -> float:
    """max |a - b| / max(max |b|, 1): relative to the size of the reference."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1.0))


def _u(phi: float) -> np.ndarray:
    return np.array([math.cos(phi), math.sin(phi)])


def _rot2(phi: float, v) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def planar_chain(cfg: dict, q):
    """Hand planar kinematics in the excavation plane (r, z):
    joint points, link COMs and masses of boom, stick, bucket, and the tip."""
    foot = np.array([float(x) for x in cfg["boom"]["foot"]])
    joints, coms, masses = [], [], []
    p = foot
    phi = 0.0
    for k, name in enumerate(("boom", "stick", "bucket")):
        s = cfg[name]
        phi += float(q[k + 1])
        L = float(s["length"])
        joints.append(p)
        coms.append(p + _rot2(phi, (float(s["com_along"]) * L, float(s["com_offset"]))))
        masses.append(float(s["mass"]))
        p = p + L * _u(phi)
    return joints, coms, masses, p, phi


def hand_gravity_torque(cfg: dict, q) -> np.ndarray:
    """Planar statics: the torque that holds the arm still against gravity.

    tau_0 = 0 (vertical swing axis, gravity has no moment about it);
    tau_i = sum_{j >= i} m_j g (r_com_j - r_joint_i) for the arm joints.
    Sign: positive tau raises the arm (turns +r towards +z). The weight of a
    COM in front of the joint (r_com > r_joint) turns the link down, so holding
    it needs a positive torque. (Joint axis -y: the moment of (0,0,-m g) at
    lever (dr, 0, dz) about -y is -m g dr; the holding torque is its negative.)
    """
    g = float(cfg["limits"]["gravity"])
    joints, coms, masses, _, _ = planar_chain(cfg, q)
    tau = np.zeros(4)
    for i in range(3):
        tau[i + 1] = sum(masses[j] * g * (coms[j][0] - joints[i][0]) for j in range(i, 3))
    return tau


def hand_tip_pose(cfg: dict, q):
    """Planar closed form of the machine.toml header, rotated by the swing angle."""
    _, _, _, p_rz, phi3 = planar_chain(cfg, q)
    c0, s0 = math.cos(q[0]), math.sin(q[0])
    pos = np.array([p_rz[0] * c0, p_rz[0] * s0, p_rz[1]])
    rz = np.array([[c0, -s0, 0.0], [s0, c0, 0.0], [0.0, 0.0, 1.0]])
    c3, s3 = math.cos(phi3), math.sin(phi3)
    ry = np.array([[c3, 0.0, -s3], [0.0, 1.0, 0.0], [s3, 0.0, c3]])  # about -y by phi3
    return rz @ ry, pos


def selfcheck(machine: str) -> int:
    peer = Peer(machine)
    cfg, model = peer.cfg, peer.model
    nv = model.nv
    zero = np.zeros(nv)
    chk = Checker()
    print(f"pinocchio {pin.__version__}, machine {machine}")

    # (a) stretched-out tip position.
    print("(a) tip position at q = 0")
    _, pos = peer.tip_pose(np.zeros(nv))
    foot = cfg["boom"]["foot"]
    L = sum(float(cfg[k]["length"]) for k in ("boom", "stick", "bucket"))
    expect = np.array([float(foot[0]) + L, 0.0, float(foot[1])])
    print(f"      pin {pos.tolist()}  expected {expect.tolist()}")
    chk.check("tip position at q = 0", float(np.max(np.abs(pos - expect))), 1e-12)

    # (b) gravity torque against hand planar statics.
    print("(b) gravity torque rnea(q, 0, 0) vs hand planar statics")
    poses = (
        np.array([0.0, 0.3, -1.2, -0.8]),
        np.array([1.1, -0.6, -2.2, 0.4]),
        np.array([-2.5, 0.9, -0.7, -1.9]),
    )
    for q in poses:
        g_pin = peer.tau(q, zero, zero)
        g_hand = hand_gravity_torque(cfg, q)
        print(f"      q {q.tolist()}: pin {np.round(g_pin, 3).tolist()}  hand {np.round(g_hand, 3).tolist()}")
        chk.check(f"gravity torque at q={q.tolist()}", rel_err(g_pin, g_hand), 1e-12)
    # Sign: at the stretched-out pose the boom must need a positive (raising) torque.
    g0 = peer.tau(np.zeros(nv), zero, zero)
    chk.check("boom holding torque at q = 0 is positive (raising)", 0.0 if g0[1] > 0 else 1.0, 0.0)

    # (c) finite differences of rnea vs computeRNEADerivatives.
    print("(c) central finite differences of rnea vs computeRNEADerivatives")
    q_s, qd_s, qdd_s, f_s, m_s = peer.draw(20, 12345)
    worst = {}
    for k in range(len(q_s)):
        q, qd, qdd = q_s[k], qd_s[k], qdd_s[k]
        for label, fext in (("", None), ("_wrench", peer.fext(f_s[k], m_s[k]))):
            d_q, d_qd, d_qdd = peer.derivatives(q, qd, qdd, fext)
            for name, analytic, which, h in (
                ("dtau_dq", d_q, 0, 1e-5),
                ("dtau_dqd", d_qd, 1, 1e-4),
                ("dtau_dqdd", d_qdd, 2, 1e-2),
            ):
                fd = np.zeros((nv, nv))
                for j in range(nv):
                    args_p = [q.copy(), qd.copy(), qdd.copy()]
                    args_m = [q.copy(), qd.copy(), qdd.copy()]
                    args_p[which][j] += h
                    args_m[which][j] -= h
                    fd[:, j] = (peer.tau(*args_p, fext) - peer.tau(*args_m, fext)) / (2 * h)
                key = name + label
                worst[key] = max(worst.get(key, 0.0), rel_err(analytic, fd))
    for key, err in worst.items():
        chk.check(f"{key} vs central FD (20 random states)", err, 1e-6)

    # (d) tip pose against the planar closed form with swing.
    print("(d) tip pose vs the planar closed form of the machine.toml header")
    q_s, qd_s, qdd_s, f_s, m_s = peer.draw(200, 99)
    e_pos = e_rot = 0.0
    for q in q_s:
        rot, pos = peer.tip_pose(q)
        rot_h, pos_h = hand_tip_pose(cfg, q)
        e_pos = max(e_pos, float(np.max(np.abs(pos - pos_h))))
        e_rot = max(e_rot, float(np.max(np.abs(rot - rot_h))))
    chk.check("tip position (200 random poses), m", e_pos, 1e-12)
    chk.check("tip rotation (200 random poses)", e_rot, 1e-13)

    # (e) Jacobians against finite differences of the tip pose.
    print("(e) tip Jacobians vs central finite differences of the tip pose")
    e_j = {"tip_jacobian_body": 0.0, "tip_jacobian_world_aligned": 0.0, "tip_jacobian_space": 0.0}
    h = 1e-6
    for q in q_s[:20]:
        rot, pos = peer.tip_pose(q)
        jac = peer.jacobians(q)
        lwa = np.zeros((6, nv))
        for j in range(nv):
            qp, qm = q.copy(), q.copy()
            qp[j] += h
            qm[j] -= h
            rp, pp = peer.tip_pose(qp)
            rm, pm_ = peer.tip_pose(qm)
            lwa[:3, j] = (pp - pm_) / (2 * h)
            w_hat = (rp - rm) / (2 * h) @ rot.T           # dR/dq R^T = [w]x
            lwa[3:, j] = [w_hat[2, 1], w_hat[0, 2], w_hat[1, 0]]
        body = np.vstack([rot.T @ lwa[:3], rot.T @ lwa[3:]])
        space = np.vstack([lwa[:3] - np.cross(lwa[3:].T, pos).T, lwa[3:]])
        for name, ref in (("tip_jacobian_body", body), ("tip_jacobian_world_aligned", lwa),
                          ("tip_jacobian_space", space)):
            e_j[name] = max(e_j[name], rel_err(jac[name], ref))
    for name, err in e_j.items():
        chk.check(f"{name} vs FD (20 poses)", err, 1e-8)

    # (f) mass matrix properties and consistency.
    print("(f) mass matrix")
    e_sym = e_crba = e_split = 0.0
    min_eig = math.inf
    for k in range(50):
        q, qd, qdd = q_s[k], qd_s[k], qdd_s[k]
        M_raw = np.array(pin.crba(model, peer.data, q), dtype=float)
        e_sym = max(e_sym, rel_err(M_raw, M_raw.T))
        M = _sym(M_raw)
        min_eig = min(min_eig, float(np.min(np.linalg.eigvalsh(M))))
        e_crba = max(e_crba, rel_err(_sym(peer.derivatives(q, qd, qdd)[2]), M))
        e_split = max(e_split, rel_err(peer.tau(q, qd, qdd), M @ qdd + peer.tau(q, qd, zero)))
    chk.check("crba symmetric", e_sym, 1e-14)
    chk.check("crba positive definite (smallest eigenvalue > 0; shown: -min eig)", -min_eig, 0.0)
    print(f"      smallest eigenvalue over 50 poses: {min_eig:.6g}")
    chk.check("crba == dtau_dqdd", e_crba, 1e-12)
    chk.check("rnea(q,qd,qdd) == M qdd + rnea(q,qd,0)", e_split, 1e-12)

    # (g) wrench conversion and sign.
    print("(g) tip wrench: tau_wrench - tau == -J_body^T [f; m]")
    e_w = 0.0
    for k in range(50):
        q, qd, qdd = q_s[k], qd_s[k], qdd_s[k]
        wrench = np.concatenate([f_s[k], m_s[k]])
        d_tau = peer.tau(q, qd, qdd, peer.fext(f_s[k], m_s[k])) - peer.tau(q, qd, qdd)
        e_w = max(e_w, rel_err(d_tau, -peer.jacobians(q)["tip_jacobian_body"].T @ wrench))
    chk.check("wrench via fext vs -J_body^T w (50 states)", e_w, 1e-12)
    # A pure upward soil force on the bucket (at q = 0, B axes = O axes) helps
    # lift the arm: the holding torques must drop.
    up = peer.tau(np.zeros(nv), zero, zero, peer.fext([0.0, 0.0, 1.0e4], [0.0, 0.0, 0.0]))
    chk.check("upward tip force lowers the boom holding torque", 0.0 if up[1] < g0[1] else 1.0, 0.0)

    print(f"selfcheck: {'FAILED (' + str(chk.failures) + ')' if chk.failures else 'all passed'}")
    return 1 if chk.failures else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--machine", default="config/machine.toml", help="path to machine.toml")
    ap.add_argument("--n", type=int, default=1000, help="number of random states")
    ap.add_argument("--seed", type=int, default=7, help="seed for numpy.random.default_rng")
    ap.add_argument("--out", help="output JSON file")
    ap.add_argument("--selfcheck", action="store_true", help="run the self-check and exit")
    args = ap.parse_args(argv)

    if args.selfcheck:
        return selfcheck(args.machine)
    if not args.out:
        ap.error("--out is required (unless --selfcheck)")
    if args.n < 1:
        ap.error("--n must be >= 1")

    peer = Peer(args.machine)
    draws = peer.draw(args.n, args.seed)
    states = [peer.state(*(d[k] for d in draws)) for k in range(args.n)]
    doc = {
        "machine": args.machine,
        "n": args.n,
        "seed": args.seed,
        "pinocchio_version": pin.__version__,
        "conventions": CONVENTIONS,
        "states": states,
    }
    out_dir = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(out_dir, exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(doc, fh, allow_nan=False, separators=(",", ":"))
        fh.write("\n")
    print(f"wrote {args.n} states to {args.out} (pinocchio {pin.__version__}, seed {args.seed})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
