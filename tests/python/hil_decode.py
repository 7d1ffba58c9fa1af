#!/usr/bin/env python3
"""Decode a candump log of the HIL bus with config/excavator.dbc (cantools)
and check the E2E protection of every protected stream: CRC-8 SAE J1850 over
the data ID (from the DBC comment) and bytes 1..7, and the 4-bit alive
counter (+1 mod 16 per frame of the same stream).

    hil_decode.py DBC LOG     -> one JSON document on stdout

Counts per message name: frames, decoded, decode errors; per E2E stream: CRC
errors, counter errors (repeated or jumped). Frames with IDs the DBC does not
know are counted as "unknown". Exit status 0 (the checks are the caller's)."""
import json
import re
import sys

import can
import cantools


def crc8_j1850(data):
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def main():
    db = cantools.database.load_file(sys.argv[1])
    by_id = {m.frame_id: m for m in db.messages}
    data_ids = {}
    for m in db.messages:
        hit = re.search(r"E2E data ID 0x([0-9A-Fa-f]{4})", m.comment or "")
        if hit:
            data_ids[m.frame_id] = int(hit.group(1), 16)
    out = {"frames": 0, "unknown": 0, "decode_errors": 0, "crc_errors": 0,
           "counter_errors": 0, "messages": {}, "first_s": None, "last_s": None,
           "supervisor": []}
    last_counter = {}
    for f in can.CanutilsLogReader(sys.argv[2]):
        if f.is_error_frame or not f.is_extended_id:
            out["unknown"] += 1
            continue
        out["frames"] += 1
        out["first_s"] = f.timestamp if out["first_s"] is None else out["first_s"]
        out["last_s"] = f.timestamp
        m = by_id.get(f.arbitration_id)
        if m is None:
            out["unknown"] += 1
            continue
        row = out["messages"].setdefault(m.name, {"frames": 0, "decoded": 0, "crc_errors": 0, "counter_errors": 0})
        row["frames"] += 1
        data = bytes(f.data)
        try:
            sig = m.decode(data, decode_choices=False)
            row["decoded"] += 1
        except Exception:  # noqa: BLE001 - any cantools error is a decode error
            out["decode_errors"] += 1
            continue
        if m.name == "SupervisorStatus":
            out["supervisor"].append([f.timestamp, int(sig["State"]), int(sig["HoldReason"]), int(sig["ReasonAxis"])])
        if f.arbitration_id in data_ids:
            did = data_ids[f.arbitration_id]
            if crc8_j1850(bytes([did & 0xFF, did >> 8]) + data[1:]) != data[0]:
                row["crc_errors"] += 1
                out["crc_errors"] += 1
                continue
            c = data[1] & 0x0F
            prev = last_counter.get(f.arbitration_id)
            if prev is not None and c != (prev + 1) % 16:
                row["counter_errors"] += 1
                out["counter_errors"] += 1
            last_counter[f.arbitration_id] = c
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
