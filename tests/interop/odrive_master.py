#!/usr/bin/python3
"""An ODrive CANSimple master written from ODrive's published protocol table only
(docs.odriverobotics.com "CAN Protocol", firmware 0.6), on python-can's SocketCAN
interface: a client that shares no code with the gateway, to drive `sim_drive`'s
emulated axes as it would drive real ones.

usage: odrive_master.py IFACE ENCODER_RATE_ENDPOINT
Prints one JSON object with what it saw.
"""
import json
import struct
import sys
import time

import can

HEARTBEAT, RX_SDO, TX_SDO, SET_AXIS_STATE, ESTIMATES, SET_CONTROLLER_MODE, SET_INPUT_TORQUE = (
    0x01, 0x04, 0x05, 0x07, 0x09, 0x0B, 0x0E)
IDLE, CLOSED_LOOP = 1, 8
NODES = (1, 2)


def cid(node, cmd):
    return node << 5 | cmd


def main():
    iface, rate_endpoint = sys.argv[1], int(sys.argv[2])
    bus = can.interface.Bus(channel=iface, interface="socketcan")
    out = {"heartbeats": {}, "estimates": {}, "read_back": {}, "states": {}}

    def send(node, cmd, data):
        bus.send(can.Message(arbitration_id=cid(node, cmd), data=data, is_extended_id=False))

    def recv_until(pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = bus.recv(0.05)
            if m is not None and not m.is_extended_id and pred(m):
                return m
        return None

    # 1. Every axis heartbeats: axis_error u32 @0, axis_state u8 @4.
    for n in NODES:
        m = recv_until(lambda m, n=n: m.arbitration_id == cid(n, HEARTBEAT), 3.0)
        err, state = struct.unpack_from("<IB", m.data, 0)
        out["heartbeats"][n] = {"error": err, "state": state}
    # 2. encoder_msg_rate_ms = 1 through RxSdo (opcode 1 write, endpoint u16 @1,
    #    value @4), read back (opcode 0): TxSdo carries endpoint @1 and value @4.
    for n in NODES:
        send(n, RX_SDO, struct.pack("<BHBI", 1, rate_endpoint, 0, 1))
        send(n, RX_SDO, struct.pack("<BHBI", 0, rate_endpoint, 0, 0))
        m = recv_until(lambda m, n=n: m.arbitration_id == cid(n, TX_SDO), 1.0)
        _, ep, _, value = struct.unpack("<BHBI", m.data)
        out["read_back"][n] = {"endpoint": ep, "value": value}
    # 3. Torque control (1), passthrough (1); closed loop; wait for it in a heartbeat.
    for n in NODES:
        send(n, SET_CONTROLLER_MODE, struct.pack("<II", 1, 1))
        send(n, SET_AXIS_STATE, struct.pack("<I", CLOSED_LOOP))
    for n in NODES:
        m = recv_until(lambda m, n=n: m.arbitration_id == cid(n, HEARTBEAT) and m.data[4] == CLOSED_LOOP, 2.0)
        out["states"][n] = CLOSED_LOOP if m is not None else None
    # 4. 0.4 N·m on axis 1, 0 on axis 2, every 2 ms for 0.5 s; collect the estimates
    #    (pos f32 turns @0, vel f32 turns/s @4) as they come on the axes' timers.
    est = {n: [] for n in NODES}
    start = time.monotonic()
    next_cmd = start
    while time.monotonic() - start < 0.5:
        now = time.monotonic()
        if now >= next_cmd:
            send(1, SET_INPUT_TORQUE, struct.pack("<f", 0.4))
            send(2, SET_INPUT_TORQUE, struct.pack("<f", 0.0))
            next_cmd += 0.002
        m = bus.recv(0.0005)
        if m is not None and not m.is_extended_id and m.arbitration_id & 0x1F == ESTIMATES:
            n = m.arbitration_id >> 5
            if n in est:
                pos, vel = struct.unpack("<ff", m.data)
                est[n].append((time.monotonic() - start, pos, vel))
    for n in NODES:
        e = est[n]
        out["estimates"][n] = {
            "count": len(e),
            "seconds": (e[-1][0] - e[0][0]) if len(e) > 1 else 0.0,
            "first_pos": e[0][1] if e else None,
            "last_pos": e[-1][1] if e else None,
            "last_vel": e[-1][2] if e else None,
        }
    # 5. Idle; the next heartbeat says so.
    for n in NODES:
        send(n, SET_AXIS_STATE, struct.pack("<I", IDLE))
    for n in NODES:
        m = recv_until(lambda m, n=n: m.arbitration_id == cid(n, HEARTBEAT) and m.data[4] == IDLE, 2.0)
        out["states"][str(n) + "_after"] = IDLE if m is not None else None
    bus.shutdown()
    print(json.dumps(out))


main()
