#!/usr/bin/env python3
"""Watch `<prefix>/state` (iceoryx2) of a running `excavator run` and print
one JSON line per supervisor-state change (and the first sample):
{"wall_s": time.time(), "time_s": runtime clock, "state": name, "sequence": n,
"hold_reason": code, "reason_axis": code}. Ends after --duration s, or on SIGTERM.
Uses the payload mirrors of tools/monitor/monitor.py."""
import argparse
import json
import os
import signal
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools", "monitor"))
import iceoryx2 as iox2  # noqa: E402
import monitor  # noqa: E402

stop = False


def on_term(*_):
    global stop
    stop = True


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--prefix", default="excavator")
    ap.add_argument("--duration", type=float, default=600.0)
    a = ap.parse_args()
    signal.signal(signal.SIGTERM, on_term)
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    end = time.monotonic() + a.duration
    print(json.dumps({"ready": True, "wall_s": time.time()}), flush=True)
    sub = None
    last = None
    while not stop and time.monotonic() < end:
        if sub is None:
            try:
                sub = monitor.open_subscriber(node, f"{a.prefix}/state", monitor.StatePayload, time.monotonic())
            except iox2.PublishSubscribeOpenError:
                time.sleep(0.05)
                continue
        got = False
        while (sample := sub.receive()) is not None:
            s = sample.payload().contents
            st = s.supervisor_state
            pad = bytes(s._pad0) if hasattr(s, "_pad0") else b""
            row = {"wall_s": time.time(), "time_s": s.time_s, "sequence": s.sequence,
                   "state": monitor.SUPERVISOR_STATES[st] if st < len(monitor.SUPERVISOR_STATES) else st,
                   "hold_reason": getattr(s, "hold_reason", pad[0] if pad else None),
                   "reason_axis": getattr(s, "reason_axis", pad[1] if len(pad) > 1 else None)}
            sample.delete()
            got = True
            if last is None or row["state"] != last:
                print(json.dumps(row), flush=True)
                last = row["state"]
        if not got:
            try:
                node.wait(iox2.Duration.from_millis(5))
            except iox2.NodeWaitFailure:
                break
    return 0


if __name__ == "__main__":
    sys.exit(main())
