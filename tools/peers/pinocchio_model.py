"""Build the reference excavator of config/machine.toml as a Pinocchio model.

This is the independent peer of planner-core's own rigid-body model: it reads
the same TOML file and builds the same four-joint chain with Pinocchio's
generic machinery, so that the two implementations share nothing but the
input numbers.

Frames and conventions (see the header of config/machine.toml):

* Base frame O (Pinocchio's "universe"): x forward, y left, z up, origin on the
  swing axis at ground level. Gravity is (0, 0, -limits.gravity).
* Joint 0 "swing": revolute about +z through the origin (JointModelRZ).
  Body "swing": mass swing.mass, COM swing.com, inertia about the COM
  diag(swing.inertia_com) along the swing frame axes (= O's at q0 = 0).
* Joints 1..3 "boom", "stick", "bucket": revolute about the -y axis
  (JointModelRevoluteUnaligned with axis (0, -1, 0)), so a positive angle turns
  the link's +x towards +z (raises it). Their frames coincide in orientation
  with O at q = 0; the origins are the pins:
      boom   at (boom.foot[0], 0, boom.foot[1]) in the swing frame,
      stick  at (boom.length, 0, 0)             in the boom frame,
      bucket at (stick.length, 0, 0)            in the stick frame.
  Each link's x axis runs along its pin-to-pin (or pin-to-tip) line.
  Link COM: (com_along * length, 0, com_offset) in the link frame; inertia
  about the COM diag(inertia_com) = [about the link line x, about y (the joint
  axis direction), about z (in-plane, across the link)].
* Tip frame "tip" (B): an OP_FRAME on the bucket joint at
  (bucket.length, 0, 0), with the bucket frame's orientation.

Joint limits (q_min/q_max, velocity_max, torque_max) are stored in the model's
lowerPositionLimit / upperPositionLimit / velocityLimit / effortLimit.

Usage:
    from pinocchio_model import build
    model, tip_frame_id = build("config/machine.toml")
"""

from __future__ import annotations

import tomllib

import numpy as np
import pinocchio as pin

JOINTS = ("swing", "boom", "stick", "bucket")
ARM_AXIS = np.array([0.0, -1.0, 0.0])


def load_machine(machine_toml_path: str) -> dict:
    """Return the parsed machine.toml as a dict."""
    with open(machine_toml_path, "rb") as fh:
        return tomllib.load(fh)


def _vec(values) -> np.ndarray:
    return np.array([float(v) for v in values], dtype=float)


def _bounds(section: dict):
    return (
        np.array([float(section["torque_max"])]),
        np.array([float(section["velocity_max"])]),
        np.array([float(section["q_min"])]),
        np.array([float(section["q_max"])]),
    )


def _link_inertia(section: dict) -> pin.Inertia:
    length = float(section["length"])
    com = np.array([float(section["com_along"]) * length, 0.0, float(section["com_offset"])])
    return pin.Inertia(float(section["mass"]), com, np.diag(_vec(section["inertia_com"])))


def build_from_dict(cfg: dict):
    """Build the model from an already parsed machine.toml dict."""
    model = pin.Model()
    model.name = "excavator"
    g = float(cfg["limits"]["gravity"])
    model.gravity = pin.Motion(np.array([0.0, 0.0, -g]), np.zeros(3))

    swing, boom, stick, bucket = (cfg[name] for name in JOINTS)

    # Joint 0: swing about +z through O.
    j0 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "swing", *_bounds(swing))
    model.appendBodyToJoint(
        j0,
        pin.Inertia(float(swing["mass"]), _vec(swing["com"]), np.diag(_vec(swing["inertia_com"]))),
        pin.SE3.Identity(),
    )

    # Joints 1..3: about -y at the pins; each parent link's x runs to the next pin.
    foot = _vec(boom["foot"])
    placements = (
        np.array([foot[0], 0.0, foot[1]]),          # boom foot in the swing frame
        np.array([float(boom["length"]), 0.0, 0.0]),  # stick pin in the boom frame
        np.array([float(stick["length"]), 0.0, 0.0]),  # bucket pin in the stick frame
    )
    parent = j0
    for name, section, offset in zip(JOINTS[1:], (boom, stick, bucket), placements):
        jid = model.addJoint(
            parent,
            pin.JointModelRevoluteUnaligned(ARM_AXIS),
            pin.SE3(np.eye(3), offset),
            name,
            *_bounds(section),
        )
        model.appendBodyToJoint(jid, _link_inertia(section), pin.SE3.Identity())
        parent = jid

    # Tip frame B: on the bucket at (bucket.length, 0, 0), bucket orientation.
    tip_placement = pin.SE3(np.eye(3), np.array([float(bucket["length"]), 0.0, 0.0]))
    tip_id = model.addFrame(pin.Frame("tip", parent, tip_placement, pin.FrameType.OP_FRAME))
    return model, tip_id


def build(machine_toml_path: str):
    """Return (model, tip_frame_id) for the machine described in machine_toml_path."""
    return build_from_dict(load_machine(machine_toml_path))


def tip_wrench_to_joint_force(model: pin.Model, tip_frame_id: int, force, moment) -> pin.Force:
    """Convert a wrench applied ON the bucket at B (expressed in B's axes) to the
    bucket joint's local frame, as Pinocchio's fext expects.

    The result is a pin.Force(linear, angular) about the bucket joint origin:
    linear = R f, angular = R m + p x (R f) with (R, p) = placement of B in the
    bucket joint frame. Pinocchio's convention is tau = rnea(q, v, a, fext)
    = M a + b - J^T fext, i.e. fext is the force the environment exerts on the
    body; this is exactly the soil-on-bucket wrench.
    """
    frame = model.frames[tip_frame_id]
    f_tip = pin.Force(np.asarray(force, dtype=float), np.asarray(moment, dtype=float))
    return frame.placement.act(f_tip)


def external_forces(model: pin.Model, tip_frame_id: int, force, moment) -> pin.StdVec_Force:
    """fext vector (one pin.Force per joint, universe included) carrying only
    the tip wrench on the bucket joint."""
    fext = pin.StdVec_Force()
    for _ in range(model.njoints):
        fext.append(pin.Force.Zero())
    fext[model.frames[tip_frame_id].parentJoint] = tip_wrench_to_joint_force(
        model, tip_frame_id, force, moment
    )
    return fext
