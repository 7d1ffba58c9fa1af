#!/usr/bin/env python3
"""Decode frames produced by can-io's encoder with cantools and the DBC.

Usage: dbc_check.py DBC FRAMES

FRAMES has one frame per line:
    <message name> <29-bit id hex> <8 data bytes hex> <signal>=<value>,...
where <value> is the physical value can-io meant to encode. For every
frame this script checks, independently of can-io:
  * the DBC has a message with that extended id and that name;
  * cantools decodes exactly the listed signals (plus E2eCrc) to the listed
    values (tolerance: a millionth of the signal's scale);
  * cantools re-encodes the decoded signals to the same bytes;
  * for E2E-protected messages, byte 0 is the CRC-8 SAE J1850 over the
    data ID named in the DBC message comment and bytes 1..7 (computed here).
Prints a summary line and exits 1 on any mismatch, 2 on bad usage/input.
"""
import re
import sys

import cantools


def crc8_j1850(data):
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def main():
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    db = cantools.database.load_file(sys.argv[1])
    frames = signals = 0
    errors = []
    with open(sys.argv[2]) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            name, id_hex, data_hex, values = line.split(" ")
            frame_id = int(id_hex, 16)
            data = bytes.fromhex(data_hex)
            expected = dict((k, float(v)) for k, v in (kv.split("=") for kv in values.split(",")))
            try:
                msg = db.get_message_by_frame_id(frame_id)
            except KeyError:
                errors.append(f"line {n}: id {id_hex} not in DBC")
                continue
            if msg.name != name or not msg.is_extended_frame or msg.length != 8:
                errors.append(f"line {n}: id {id_hex} is {msg.name} (ext={msg.is_extended_frame}, len={msg.length}), expected {name}")
                continue
            decoded = msg.decode(data, decode_choices=False, scaling=True)
            got_names = set(decoded) - {"E2eCrc"}
            if got_names != set(expected):
                errors.append(f"line {n} {name}: signals differ: DBC-only {sorted(got_names - set(expected))}, code-only {sorted(set(expected) - got_names)}")
                continue
            for sig in msg.signals:
                if sig.name == "E2eCrc":
                    continue
                want = expected[sig.name]
                got = float(decoded[sig.name])
                tol = abs(sig.scale) * 1e-6 + 1e-12
                signals += 1
                if abs(got - want) > tol:
                    errors.append(f"line {n} {name}.{sig.name}: cantools {got!r}, can-io {want!r}")
            reencoded = msg.encode(decoded, scaling=True, strict=True)
            if reencoded != data:
                errors.append(f"line {n} {name}: cantools re-encodes to {reencoded.hex()}, can-io sent {data.hex()}")
            m = re.search(r"E2E data ID 0x([0-9A-Fa-f]{4})", msg.comment or "")
            if "E2eCrc" in decoded:
                if not m:
                    errors.append(f"line {n} {name}: protected message without data ID in its comment")
                else:
                    data_id = int(m.group(1), 16)
                    crc = crc8_j1850(bytes([data_id & 0xFF, data_id >> 8]) + data[1:])
                    if crc != data[0]:
                        errors.append(f"line {n} {name}: E2E CRC 0x{data[0]:02X}, expected 0x{crc:02X}")
            frames += 1
    for e in errors[:50]:
        print(e)
    print(f"dbc_check: {frames} frames, {signals} signals checked, {len(errors)} mismatches (cantools {cantools.__version__})")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
