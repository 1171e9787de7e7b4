#!/usr/bin/env python3
"""LCM peer built from lcm-gen's Python output (PyPI `lcm` runtime).

Usage (PYTHONPATH must hold the `lcm-gen --python --ppath DIR` output):
  peer.py decode TYPE       stdin: message bytes  -> stdout: JSON of every field
  peer.py encode TYPE       stdin: JSON of fields -> stdout: message bytes
  peer.py fingerprint TYPE  -> stdout: the packed fingerprint as 16 hex digits
  peer.py decode-batch TYPE stdin: JSON list of hex messages -> JSON list of field objects
  peer.py encode-batch TYPE stdin: JSON list of field objects -> JSON list of hex messages

TYPE is `package.struct`, e.g. drake.lcmt_panda_status. Doubles travel in
JSON as {"f64": "<16 hex digits of the IEEE-754 bits>"} so that the
comparison is bit-exact. Fields are read and written by name through the
generated class's __slots__, so nothing here knows any message layout.
"""
import importlib
import json
import struct
import sys


def load(type_name):
    pkg, name = type_name.rsplit(".", 1)
    return getattr(importlib.import_module(f"{pkg}.{name}"), name)


def f64_to_json(x):
    return {"f64": struct.pack(">d", x).hex()}


def f64_from_json(v):
    return struct.unpack(">d", bytes.fromhex(v["f64"]))[0]


def value_to_json(v):
    if isinstance(v, bool):
        return v
    if isinstance(v, float):
        return f64_to_json(v)
    if isinstance(v, (list, tuple)):
        return [value_to_json(x) for x in v]
    return v  # int, str


def value_from_json(v):
    if isinstance(v, dict):
        return f64_from_json(v)
    if isinstance(v, list):
        return [value_from_json(x) for x in v]
    return v


def decode(cls, data):
    msg = cls.decode(data)
    return {name: value_to_json(getattr(msg, name)) for name in cls.__slots__}


def encode(cls, fields):
    msg = cls()
    for name in cls.__slots__:
        setattr(msg, name, value_from_json(fields[name]))
    return msg.encode()


def main():
    cmd, type_name = sys.argv[1], sys.argv[2]
    cls = load(type_name)
    if cmd == "decode":
        json.dump(decode(cls, sys.stdin.buffer.read()), sys.stdout)
    elif cmd == "encode":
        sys.stdout.buffer.write(encode(cls, json.load(sys.stdin)))
    elif cmd == "decode-batch":
        json.dump([decode(cls, bytes.fromhex(h)) for h in json.load(sys.stdin)], sys.stdout)
    elif cmd == "encode-batch":
        json.dump([encode(cls, f).hex() for f in json.load(sys.stdin)], sys.stdout)
    elif cmd == "fingerprint":
        print(cls._get_packed_fingerprint().hex())
    else:
        sys.exit(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
