"""Peer check of protocol/dbc/moca_base.dbc against frames encoded by the Rust encoder.

stdin: one JSON object a line: {"id": int, "data": hex, "name": str, "signals": {name: int}}.
For each: cantools must find the message by id with that name, decode the bytes to exactly
those signals (same names, same values), and encode those signals to exactly the same bytes.
Invoked by protocol/tests/can_dbc.rs.
"""
import json
import sys

import cantools

db = cantools.database.load_file(sys.argv[1])
ok = bad = 0
for line in sys.stdin:
    line = line.strip()
    if not line:
        continue
    f = json.loads(line)
    data = bytes.fromhex(f["data"])
    try:
        m = db.get_message_by_frame_id(f["id"])
        errs = []
        if m.name != f["name"]:
            errs.append(f"name {m.name} != {f['name']}")
        if m.length != len(data):
            errs.append(f"DBC length {m.length} != {len(data)}")
        dec = db.decode_message(f["id"], data, decode_choices=False, scaling=False)
        if dec != f["signals"]:
            errs.append(f"decoded {dec} != expected {f['signals']}")
        enc = m.encode(f["signals"], scaling=False)
        if enc != data:
            errs.append(f"cantools encodes {enc.hex()} != rust {data.hex()}")
    except Exception as e:  # a missing id or a decode failure is a failure
        errs = [repr(e)]
    if errs:
        bad += 1
        if bad <= 20:
            print(f"MISMATCH id={f['id']:#x} data={f['data']}: " + "; ".join(errs))
    else:
        ok += 1
print(f"dbc: {ok} passed, {bad} failed")
sys.exit(1 if bad or ok == 0 else 0)
