#!/usr/bin/env python3
"""Read a candump log with python-can and print one line per message:
   <timestamp seconds, 6 decimals> <channel> <id hex> <ext 0|1> <err 0|1> <rtr 0|1> <data hex>
Usage: read_candump.py LOG"""
import sys

import can

for m in can.CanutilsLogReader(sys.argv[1]):
    print(
        f"{m.timestamp:.6f} {m.channel} {m.arbitration_id:x} {int(m.is_extended_id)} "
        f"{int(m.is_error_frame)} {int(m.is_remote_frame)} {bytes(m.data).hex() or '-'}"
    )
