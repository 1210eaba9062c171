#!/usr/bin/python3
"""An MIT-mode master written from the protocol's published packing only (the
mini-cheetah motor firmware's float_to_uint / uint_to_float, CubeMars' AK-series
manual for the reply's temperature and error bytes), on python-can's SocketCAN
interface: a client that shares no code with the gateway, to drive `sim_drive`'s
emulated motors as it would drive real ones.

usage: mit_master.py IFACE
Prints one JSON object with what it saw.
"""
import json
import sys
import time

import can

P, V, KP, KD = (-12.5, 12.5), (-50.0, 50.0), (0.0, 500.0), (0.0, 5.0)
T = {1: (-18.0, 18.0), 2: (-15.0, 15.0)}  # AK80-9 shoulder, AK60-6 elbow
ENTER, EXIT = bytes([0xFF] * 7 + [0xFC]), bytes([0xFF] * 7 + [0xFD])


def f2u(x, r, bits):
    lo, hi = r
    x = min(max(x, lo), hi)
    return int((x - lo) * ((1 << bits) - 1) / (hi - lo))


def u2f(u, r, bits):
    lo, hi = r
    return u * (hi - lo) / ((1 << bits) - 1) + lo


def command(node, t):
    p, v, kp, kd, tt = f2u(0, P, 16), f2u(0, V, 12), f2u(0, KP, 12), f2u(0, KD, 12), f2u(t, T[node], 12)
    return bytes([p >> 8, p & 0xFF, v >> 4, (v & 0xF) << 4 | kp >> 8, kp & 0xFF, kd >> 4, (kd & 0xF) << 4 | tt >> 8,
                  tt & 0xFF])


def reply(data, node):
    p = data[1] << 8 | data[2]
    v = data[3] << 4 | data[4] >> 4
    t = (data[4] & 0xF) << 8 | data[5]
    return {"id": data[0], "p": u2f(p, P, 16), "v": u2f(v, V, 12), "t": u2f(t, T[node], 12),
            "temperature": data[6] - 40 if len(data) > 6 else None, "error": data[7] if len(data) > 7 else None}


def main():
    bus = can.interface.Bus(channel=sys.argv[1], interface="socketcan")
    out = {"enter": {}, "replies": {}, "exit": {}}

    def ask(node, data):
        bus.send(can.Message(arbitration_id=node, data=data, is_extended_id=False))
        got = []
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            m = bus.recv(0.02)
            if m is not None and m.arbitration_id == 0 and not m.is_extended_id:
                got.append(bytes(m.data))
                # One reply each: look a little longer for a second one.
                end = min(end, time.monotonic() + 0.01)
        return got

    for n in (1, 2):
        out["enter"][n] = [reply(d, n) for d in ask(n, ENTER)]
    torques = {1: 1.0, 2: -0.5}
    for n in (1, 2):
        out["replies"][n] = {"count": 0, "one_each": True, "t": [], "p": []}
    for _ in range(100):
        for n in (1, 2):
            got = ask(n, command(n, torques[n]))
            r = out["replies"][n]
            r["count"] += len(got)
            r["one_each"] &= len(got) == 1
            if got:
                rep = reply(got[0], n)
                r["t"].append(rep["t"])
                r["p"].append(rep["p"])
                r["len"] = len(got[0])
                r["id"] = rep["id"]
                r["temperature"] = rep["temperature"]
                r["error"] = rep["error"]
    for n in (1, 2):
        out["exit"][n] = [reply(d, n) for d in ask(n, EXIT)]
    for n in (1, 2):
        r = out["replies"][n]
        r["last_t"], r["first_p"], r["last_p"] = r["t"][-1], r["p"][0], r["p"][-1]
        del r["t"], r["p"]
    bus.shutdown()
    print(json.dumps(out))


main()
