#!/usr/bin/env python3
# File: tests/fuzz/make_service_corpus.py
# Writes the service harness's seed corpus (corpus/service/), whose inputs are binary: each
# a few calls (selector byte, 2-byte little-endian length, the request message), encoded
# here by hand in protobuf's wire format so that no protobuf package is needed. Rerun it
# after changing the harness's input layout; the field numbers are radiosity.proto's.
import os
import struct
import sys


def varint(n):
    out = b""
    while True:
        b = n & 0x7F
        n >>= 7
        out += bytes([b | (0x80 if n else 0)])
        if not n:
            return out


def key(field, wire):
    return varint(field << 3 | wire)


def s(field, value):  # string, bytes or embedded message
    value = value.encode() if isinstance(value, str) else value
    return key(field, 2) + varint(len(value)) + value


def u(field, value):  # varint
    return key(field, 0) + varint(value)


def d(field, value):  # double
    return key(field, 1) + struct.pack("<d", value)


def call(selector, message):
    return bytes([selector]) + struct.pack("<H", len(message)) + message


def upload(parts):
    return b"".join(bytes([len(p)]) + p for p in parts)


here = os.path.dirname(os.path.abspath(__file__))
data = os.path.join(here, "..", "service", "data")
out = os.path.join(here, "corpus", "service")
os.makedirs(out, exist_ok=True)
room_obj = open(os.path.join(data, "room.obj"), "rb").read()
room_mtl = open(os.path.join(data, "room.mtl"), "rb").read()


def chunks(name, text, size=200):
    return [s(2, s(1, name) + s(2, text[i:i + size])) for i in range(0, len(text), size)]


header = s(1, s(1, "room.obj") + d(2, 0))
start = s(1, "@") + s(2, u(1, 1) + s(4, s(1, "reflectance")) + u(5, 7)) + s(3, u(1, 5000))
seeds = {
    "upload_room": call(0, upload([header] + chunks("room.obj", room_obj) +
                                  chunks("room.mtl", room_mtl))),
    "upload_no_header": call(0, upload(chunks("room.obj", room_obj))),
    "upload_bad_mtl": call(0, upload([header] + chunks("room.obj", room_obj) +
                                     [s(2, s(1, "room.mtl") + s(2, "newmtl wall\nKd 1.5 0 0\n"))])),
    "builtin": call(1, s(1, "builtin:cornell:light=0.25") + d(2, 0.5)),
    "builtin_bad": call(1, s(1, "builtin:box:w=-1") + d(2, -1)),
    "list_get_delete_scene": call(2, b"") + call(3, s(1, "@")) + call(4, s(1, "scene-999")),
    "start_watch_cancel": call(5, start) + call(11, s(1, "@") + u(4, 2)) + call(9, s(1, "@")),
    "start_update": call(5, start) + call(8, s(1, "@") + s(2, s(1, "constant:0.5")) +
                                          u(7, 1000) + u(6, 1)) + call(6, s(1, "@")),
    "start_walk_change": call(5, start) + call(8, s(1, "@") + s(8, u(1, 2) + s(4, "patches:0-2"))),
    "start_adaptive": call(5, s(1, "@") + s(2, s(11, u(1, 1) + u(2, 100) + d(4, 0.5)) + u(3, 2)) +
                           s(3, u(1, 2000))),
    "start_predict_alpha": call(5, s(1, "@") + s(2, s(4, s(2, struct.pack("<6f", *[0.5] * 6)))) +
                                s(3, d(2, 0.1)) + u(5, 1)),
    "start_gathering_region": call(5, s(1, "@") + s(2, u(1, 2) + u(2, 2) + s(8, "material:floor") +
                                                   u(9, 1)) + s(3, u(1, 1000))),
    "result_export": call(5, start) + call(9, s(1, "@")) + call(12, s(1, "@") + s(2, u(2, 1) + u(3, 3))) +
                     call(12, s(1, "@") + u(2, 2) + u(3, 8) + u(4, 8) + b"\x00"),
    "list_delete_solve": call(7, b"") + call(10, s(1, "@")) + call(10, s(1, "")),
}
for name, payload in seeds.items():
    with open(os.path.join(out, name), "wb") as f:
        f.write(payload)
print("wrote", len(seeds), "inputs to", out, file=sys.stderr)
