#!/usr/bin/env python3
"""A cannelloni UDP peer (format version 2) on the standard library only.

Written from the format as cannelloni's own parser and encoder define it
(shared notes, "cannelloni, UDP format version 2"), not from the Rust code it
talks to. A datagram, all fields big-endian:

    u8 version = 2 | u8 op_code = 0 (DATA) | u8 seq_no | u16 count
    then `count` frames:  u32 can_id | u8 len | [u8 flags] | data[len & 0x7F]

can_id is Linux's canid_t (EFF 0x80000000, RTR 0x40000000, ERR 0x20000000,
then the 11- or 29-bit id); len bit 0x80 marks CAN FD and only then a flags byte
follows; a remote (RTR) frame carries no data bytes whatever its len. A datagram
holds at most 1472 bytes (an MTU of 1500 less 28). Like cannelloni, the peer
sends only to its configured peer, from the socket it binds, and takes datagrams
only from the peer's address.

Usage: cannelloni_peer.py BIND_HOST:PORT PEER_HOST:PORT N [--cross-check]

Binds BIND (port 0: the kernel picks one), says `ready HOST:PORT` on stderr,
receives datagrams until N frames have come, then answers each frame, in order,
with a frame of id + 1 (within its 11 or 29 bits), the same format, RTR flag,
len and data, in datagrams of at most 1472 bytes numbered from seq 0. Prints a
JSON summary on stdout: every datagram received (seq, count, bytes in hex) and
every frame (can_id with its flags, len, data in hex), and what was sent back.

--cross-check also runs the classical frames through can-cannelloni's frame
codec (PyPI `can-cannelloni`, a python-can backend). That package speaks
cannelloni's TCP variant only (the `CANNELLONIv1` banner, then frames back to
back without header, seq or count), not the UDP datagrams: its per-frame
encoding of data frames is the same, so only that is compared. Remote frames
are left out: its encoder writes len 0 for every RTR frame (a request for 8
bytes loses its DLC) and its decoder reads len data bytes after an RTR frame,
where cannelloni writes none.
"""

import json
import socket
import struct
import sys
import time

VERSION = 2
OP_DATA = 0
EFF = 0x80000000
RTR = 0x40000000
ERR = 0x20000000
SFF_MASK = 0x7FF
EFF_MASK = 0x1FFFFFFF
LEN_FD = 0x80
MAX_DATAGRAM = 1500 - 28
HEADER = struct.Struct("!BBBH")
FRAME = struct.Struct("!IB")


def addr(s):
    host, port = s.rsplit(":", 1)
    return host.strip("[]"), int(port)


class Malformed(Exception):
    pass


def parse(datagram):
    """(seq, [(can_id, len, data)]) of a datagram, or Malformed."""
    if len(datagram) < HEADER.size:
        raise Malformed("short")
    version, op, seq, count = HEADER.unpack_from(datagram, 0)
    if version != VERSION or op != OP_DATA:
        raise Malformed(f"version {version} op {op}")
    pos = HEADER.size
    frames = []
    for _ in range(count):
        if pos + FRAME.size > len(datagram):
            raise Malformed("frame header past the end")
        can_id, ln = FRAME.unpack_from(datagram, pos)
        pos += FRAME.size
        if ln & LEN_FD:
            raise Malformed("CAN FD")
        if can_id & ERR or ln > 8:
            raise Malformed(f"can_id {can_id:08X} len {ln}")
        n = 0 if can_id & RTR else ln
        if pos + n > len(datagram):
            raise Malformed("data past the end")
        frames.append((can_id, ln, datagram[pos : pos + n]))
        pos += n
    if pos != len(datagram):
        raise Malformed(f"{len(datagram) - pos} trailing bytes")
    return seq, frames


def frame_bytes(can_id, ln, data):
    return FRAME.pack(can_id, ln) + (b"" if can_id & RTR else data)


def answer(can_id, ln, data):
    """id + 1 within its width, everything else kept."""
    flags = can_id & (EFF | RTR)
    mask = EFF_MASK if can_id & EFF else SFF_MASK
    return flags | (((can_id & mask) + 1) & mask), ln, data


def datagrams(frames, first_seq):
    """Frames packed in order into datagrams of at most MAX_DATAGRAM bytes."""
    out, body, count, seq = [], b"", 0, first_seq
    for f in frames:
        b = frame_bytes(*f)
        if HEADER.size + len(body) + len(b) > MAX_DATAGRAM:
            out.append(HEADER.pack(VERSION, OP_DATA, seq & 0xFF, count) + body)
            body, count, seq = b"", 0, seq + 1
        body += b
        count += 1
    if count:
        out.append(HEADER.pack(VERSION, OP_DATA, seq & 0xFF, count) + body)
    return out


def cross_check(received, sent):
    """Compare the classical data frames with can-cannelloni's frame codec."""
    try:
        from importlib.metadata import version

        import can
        from can_cannelloni import protocol
    except Exception as e:  # ImportError, or a python-can it cannot load with
        return {"available": False, "why": f"{type(e).__name__}: {e}"}
    mismatches = []
    checked = 0
    for direction, frames in (("received", received), ("sent", sent)):
        for can_id, ln, data in frames:
            if can_id & RTR:
                continue
            ours = frame_bytes(can_id, ln, data)
            ext = bool(can_id & EFF)
            msg = can.Message(
                arbitration_id=can_id & (EFF_MASK if ext else SFF_MASK), is_extended_id=ext, data=data
            )
            theirs = protocol.encode_frames([msg])
            consumed, decoded = protocol.decode_stream(bytearray(ours))
            ok = (
                theirs == ours
                and consumed == len(ours)
                and len(decoded) == 1
                and decoded[0].arbitration_id == msg.arbitration_id
                and decoded[0].is_extended_id == ext
                and not decoded[0].is_remote_frame
                and bytes(decoded[0].data) == bytes(data)
            )
            checked += 1
            if not ok:
                mismatches.append({"direction": direction, "ours": ours.hex(), "theirs": theirs.hex()})
    return {
        "available": True,
        "version": version("can-cannelloni"),
        "python_can": can.__version__,
        "checked": checked,
        "mismatches": mismatches,
    }


def main():
    bind, peer, want = addr(sys.argv[1]), addr(sys.argv[2]), int(sys.argv[3])
    family = socket.AF_INET6 if ":" in bind[0] else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.bind(bind)
    peer = socket.getaddrinfo(peer[0], peer[1], family, socket.SOCK_DGRAM)[0][4]
    host, port = sock.getsockname()[:2]
    print(f"ready {host}:{port}", file=sys.stderr, flush=True)

    got, seen, foreign, malformed = [], [], 0, []
    deadline = time.monotonic() + 20
    while len(got) < want:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        sock.settimeout(left)
        try:
            data, src = sock.recvfrom(65536)
        except socket.timeout:
            break
        if src[:2] != peer[:2]:
            foreign += 1
            continue
        try:
            seq, frames = parse(data)
        except Malformed as e:
            malformed.append(str(e))
            continue
        seen.append({"seq": seq, "count": len(frames), "bytes": data.hex()})
        got.extend(frames)

    replies = [answer(*f) for f in got]
    out = datagrams(replies, 0)
    for d in out:
        sock.sendto(d, peer)
    summary = {
        "datagrams": seen,
        "frames": [{"can_id": c, "len": n, "data": d.hex()} for c, n, d in got],
        "foreign": foreign,
        "malformed": malformed,
        "reply_datagrams": [d.hex() for d in out],
        "python": sys.version.split()[0],
    }
    if "--cross-check" in sys.argv[4:]:
        summary["can_cannelloni"] = cross_check(got, replies)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
