#!/usr/bin/python3
"""Two MIT-mode motors (CubeMars AK80-9 at id 1, AK60-6 at id 2) written from the
protocol's published packing only (the mini-cheetah motor firmware's float_to_uint /
uint_to_float, CubeMars' manual for the reply's temperature and error bytes), on
python-can's SocketCAN interface: a device that shares no code with the gateway, for
the gateway to drive. They hold still (no plant: the position each reports is its
start), apply what they are told in motor mode, and answer every frame once.

usage: mit_motors.py IFACE   (SIGTERM ends it; prints one JSON object with what it saw)
"""
import json
import math
import signal
import sys

import can

P, V, KP, KD = (-12.5, 12.5), (-50.0, 50.0), (0.0, 500.0), (0.0, 5.0)
T = {1: (-18.0, 18.0), 2: (-15.0, 15.0)}
START = {1: math.radians(60.0), 2: math.radians(100.0)}
SPECIAL = bytes([0xFF] * 7)


def f2u(x, r, bits):
    lo, hi = r
    x = min(max(x, lo), hi)
    return int((x - lo) * ((1 << bits) - 1) / (hi - lo))


def u2f(u, r, bits):
    lo, hi = r
    return u * (hi - lo) / ((1 << bits) - 1) + lo


stop = False


def on_term(*_):
    global stop
    stop = True


def main():
    signal.signal(signal.SIGTERM, on_term)
    bus = can.interface.Bus(channel=sys.argv[1], interface="socketcan",
                            can_filters=[{"can_id": 1, "can_mask": 0x7FF}, {"can_id": 2, "can_mask": 0x7FF}])
    print("ready", file=sys.stderr, flush=True)
    motor = {n: {"mode": False, "t": 0.0, "frames": 0, "commands": 0, "enter": 0, "exit": 0, "nonzero": 0,
                 "max_abs_t": 0.0, "after_exit_t": None} for n in (1, 2)}
    while not stop:
        m = bus.recv(0.05)
        if m is None or m.is_extended_id or m.arbitration_id not in motor or len(m.data) != 8:
            continue
        n, d, s = m.arbitration_id, bytes(m.data), motor[m.arbitration_id]
        s["frames"] += 1
        if d[:7] == SPECIAL and d[7] == 0xFC:
            s["mode"], s["enter"] = True, s["enter"] + 1
        elif d[:7] == SPECIAL and d[7] == 0xFD:
            s["mode"], s["t"], s["exit"] = False, 0.0, s["exit"] + 1
        elif d[:7] == SPECIAL and d[7] == 0xFE:
            pass
        else:
            s["commands"] += 1
            kp = u2f((d[3] & 0xF) << 8 | d[4], KP, 12)
            kd = u2f(d[5] << 4 | d[6] >> 4, KD, 12)
            t = u2f((d[6] & 0xF) << 8 | d[7], T[n], 12)
            if s["mode"]:
                s["t"] = t
                if abs(t) > 0.01:
                    s["nonzero"] += 1
                s["max_abs_t"] = max(s["max_abs_t"], abs(t))
            s["kp_kd"] = [kp, kd]
        p, v, t = f2u(START[n], P, 16), f2u(0.0, V, 12), f2u(s["t"] if s["mode"] else 0.0, T[n], 12)
        reply = bytes([n, p >> 8, p & 0xFF, v >> 4, (v & 0xF) << 4 | t >> 8, t & 0xFF, 25 + 40, 0])
        bus.send(can.Message(arbitration_id=0, data=reply, is_extended_id=False))
        if not s["mode"] and s["exit"]:
            s["after_exit_t"] = u2f(t, T[n], 12)
    bus.shutdown()
    for s in motor.values():
        s.pop("t")
    print(json.dumps(motor), flush=True)


main()
