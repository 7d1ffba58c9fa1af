#!/usr/bin/env python3
"""Python monitor of the excavator's iceoryx2 services.

Subscribes to ``<prefix>/plan`` and ``<prefix>/state`` (default prefix
``excavator``) with the PyPI ``iceoryx2`` package and prints each new sample's
sequence number, torque cost and supervisor state. The payloads are
``ctypes.Structure`` mirrors of the Rust ``#[repr(C)]`` types in
runtime/src/ipc/ (layouts in runtime/src/ipc/README.md); iceoryx2 matches the
services by the ``type_name()`` classmethods together with size and alignment.

    python tools/monitor/monitor.py                       # live, until Ctrl-C
    python tools/monitor/monitor.py --count 5 --timeout 10 --json

With ``--json`` it prints one JSON document with everything received and exits;
the exit code is 0 when ``--count`` plans and states arrived within
``--timeout`` seconds, 1 otherwise.
"""

import argparse
import ctypes
import json
import sys
import time

import iceoryx2 as iox2

F64 = ctypes.c_double
U64 = ctypes.c_uint64
U32 = ctypes.c_uint32
U8 = ctypes.c_uint8

MAX_KEYPOINTS = 10
MAX_INTERVALS = 9
MAX_PATH_SAMPLES = 640
SUPERVISOR_STATES = ["init", "ready", "active", "hold", "fault", "estop"]
PLAN_MODES = ["paper", "smooth"]
# StatePayload.feedback_age_us while an axis has never reported.
FEEDBACK_AGE_NEVER = 2**64 - 1


class PlanPayload(ctypes.Structure):
    """Mirror of runtime::ipc::PlanPayload (31 192 bytes, align 8)."""

    _fields_ = [
        ("sequence", U64),
        ("cycle", U32),
        ("mode", U8),
        ("status", U8),
        ("feasible", U8),
        ("_pad0", U8),
        ("n_keypoints", U32),
        ("n_intervals", U32),
        ("n_tip_path", U32),
        ("_pad1", U32),
        ("keypoints", (F64 * 4) * MAX_KEYPOINTS),
        ("intervals", F64 * MAX_INTERVALS),
        ("tip_path", (F64 * 2) * MAX_PATH_SAMPLES),
        ("torques", (F64 * 4) * MAX_PATH_SAMPLES),
        ("torque_cost", F64),
        ("total_time", F64),
        ("swept_volume", F64),
        ("iterations", U32),
        ("_pad2", U32),
        ("solve_time_us", U64),
        ("max_violation", F64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust side's `#[type_name]`."""
        return "excavator::PlanPayload"


class StatePayload(ctypes.Structure):
    """Mirror of runtime::ipc::StatePayload (200 bytes, align 8)."""

    _fields_ = [
        ("sequence", U64),
        ("time_s", F64),
        ("supervisor_state", U8),
        ("_pad0", U8 * 7),
        ("setpoint_q", F64 * 4),
        ("setpoint_qd", F64 * 4),
        ("setpoint_tau", F64 * 4),
        ("feedback_q", F64 * 4),
        ("feedback_qd", F64 * 4),
        ("feedback_age_us", U64),
        ("tracking_error", F64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust side's `#[type_name]`."""
        return "excavator::StatePayload"


# The same layout checks as the Rust side's compile-time assertions.
assert ctypes.sizeof(PlanPayload) == 31192 and ctypes.alignment(PlanPayload) == 8
assert PlanPayload.keypoints.offset == 32 and PlanPayload.torque_cost.offset == 31144
assert PlanPayload.max_violation.offset == 31184
assert ctypes.sizeof(StatePayload) == 200 and ctypes.alignment(StatePayload) == 8
assert StatePayload.setpoint_q.offset == 24 and StatePayload.tracking_error.offset == 192


def json_safe(v):
    """`v` with every non-finite float as None: strict JSON has no NaN or
    inf (a plan that could not be evaluated carries NaN), and `excavator
    plan --json` writes them as null too."""
    if isinstance(v, float):
        return v if v == v and abs(v) != float("inf") else None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def plan_dict(p: PlanPayload) -> dict:
    """The fields a monitor shows, as plain Python values."""
    n = min(p.n_keypoints, MAX_KEYPOINTS)
    return {
        "sequence": p.sequence,
        "cycle": p.cycle,
        "mode": PLAN_MODES[p.mode] if p.mode < len(PLAN_MODES) else p.mode,
        "status": p.status,
        "feasible": bool(p.feasible),
        "n_keypoints": p.n_keypoints,
        "keypoints": [list(p.keypoints[i]) for i in range(n)],
        "intervals": list(p.intervals[: min(p.n_intervals, MAX_INTERVALS)]),
        "n_tip_path": p.n_tip_path,
        "torque_cost": p.torque_cost,
        "total_time": p.total_time,
        "swept_volume": p.swept_volume,
        "iterations": p.iterations,
        "solve_time_us": p.solve_time_us,
        "max_violation": p.max_violation,
    }


def state_dict(s: StatePayload) -> dict:
    """The fields a monitor shows, as plain Python values."""
    v = s.supervisor_state
    return {
        "sequence": s.sequence,
        "time_s": s.time_s,
        "supervisor_state": SUPERVISOR_STATES[v] if v < len(SUPERVISOR_STATES) else v,
        "setpoint_q": list(s.setpoint_q),
        "feedback_q": list(s.feedback_q),
        # null, not an 18-digit count: "never" is no age, and a JSON reader
        # in doubles would not even keep u64::MAX exact.
        "feedback_age_us": None if s.feedback_age_us == FEEDBACK_AGE_NEVER else s.feedback_age_us,
        "tracking_error": s.tracking_error,
    }


def open_subscriber(node, name: str, payload, deadline: float):
    """Opens an existing service (the publisher creates it), retrying until `deadline`."""
    service_name = iox2.ServiceName.new(name)
    while True:
        try:
            service = node.service_builder(service_name).publish_subscribe(payload).open()
            return service.subscriber_builder().create()
        except iox2.PublishSubscribeOpenError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.05)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", default="excavator", help="service-name prefix (default: excavator)")
    ap.add_argument("--count", type=int, default=0, help="exit after this many plans and states (0: run until Ctrl-C)")
    ap.add_argument("--timeout", type=float, default=0.0, help="give up after this many seconds (0: never)")
    ap.add_argument("--json", action="store_true", help="print what was received as one JSON document at exit")
    a = ap.parse_args()

    start = time.monotonic()
    deadline = start + a.timeout if a.timeout > 0 else float("inf")
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    try:
        plans_sub = open_subscriber(node, f"{a.prefix}/plan", PlanPayload, deadline)
        states_sub = open_subscriber(node, f"{a.prefix}/state", StatePayload, deadline)
    except iox2.PublishSubscribeOpenError as e:
        print(f"error: services {a.prefix}/plan and {a.prefix}/state not available: {e}", file=sys.stderr)
        return 1

    plans, states = [], []
    cost, supervisor = None, None

    def done() -> bool:
        return a.count > 0 and len(plans) >= a.count and len(states) >= a.count

    try:
        while not done() and time.monotonic() < deadline:
            got = False
            while (sample := plans_sub.receive()) is not None:
                p = plan_dict(sample.payload().contents)
                sample.delete()
                plans.append(p)
                cost, got = p["torque_cost"], True
                if not a.json:
                    print(f"plan  seq {p['sequence']:6d}  cycle {p['cycle']}  cost {cost:.6g} N^2 m^2 s  feasible {p['feasible']}")
            while (sample := states_sub.receive()) is not None:
                s = state_dict(sample.payload().contents)
                sample.delete()
                states.append(s)
                supervisor, got = s["supervisor_state"], True
                if not a.json:
                    print(f"state seq {s['sequence']:6d}  t {s['time_s']:.3f} s  supervisor {supervisor}  cost {cost}")
            if not got:
                node.wait(iox2.Duration.from_millis(10))
    except (iox2.NodeWaitFailure, KeyboardInterrupt):
        pass

    if a.json:
        out = {"prefix": a.prefix, "plans": plans, "states": states}
        print(json.dumps(json_safe(out), indent=1, allow_nan=False))
    return 0 if a.count == 0 or done() else 1


if __name__ == "__main__":
    sys.exit(main())
