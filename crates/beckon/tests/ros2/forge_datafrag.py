"""Forged RTPS DATA_FRAG packets over a plain UDP socket (no DDS library): each declares a huge
sample (up to 4 GiB - 1) from a writer GUID never seen before, to the SPDP built-in reader on every
participant's metatraffic unicast port and to any reader on its user-traffic unicast port, as an
attacker on the same machine or network could. Loopback only.

While it sends, it samples the victim's resident memory (/proc/PID/status) and writes, as JSON to
--out: the packets sent, VmRSS when it began, and the highest VmRSS seen while sending and for a
second after.

Usage: forge_datafrag.py --domain N --pid PID --seconds S --out FILE [--rate PACKETS_PER_S]
"""

import argparse
import json
import os
import socket
import struct
import sys
import time

SPDP_READER = bytes([0x00, 0x01, 0x00, 0xC7])
SPDP_WRITER = bytes([0x00, 0x01, 0x00, 0xC2])
UNKNOWN_READER = bytes(4)
DATA_FRAG = 0x16
SIZES = [0xFFFFFFFF, 1 << 30, (64 << 20) + 1, 8 << 20, 1 << 20]


def packet(reader, writer, sn, sample_size):
    prefix = os.urandom(12)
    header = b"RTPS" + bytes([2, 3]) + bytes([0x01, 0x0F]) + prefix
    payload = os.urandom(16)
    body = struct.pack("<HH", 0, 28) + reader + writer
    body += struct.pack("<iI", 0, sn)
    body += struct.pack("<IHHI", 1, 1, 1024, sample_size)
    body += payload
    # Flags: little endian (E).
    return header + struct.pack("<BBH", DATA_FRAG, 0x01, len(body)) + body


def rss_kb(pid):
    """The victim's VmRSS, or None once it has exited."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--pid", type=int, required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--rate", type=float, default=200.0)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    base = 7400 + 250 * args.domain
    targets = []
    for participant in range(4):
        targets.append((base + 10 + 2 * participant, SPDP_READER, SPDP_WRITER))
        # A user-defined writer entity (kind 0x02, keyed) of a GUID no reader has matched.
        targets.append((base + 11 + 2 * participant, UNKNOWN_READER, None))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    start_rss = rss_kb(args.pid)
    if start_rss is None:
        sys.exit(f"no process {args.pid}")
    peak = start_rss
    sent = 0
    began = time.monotonic()
    next_sample = began
    while time.monotonic() - began < args.seconds:
        port, reader, writer = targets[sent % len(targets)]
        writer = writer or (os.urandom(3) + b"\x02")
        size = SIZES[sent % len(SIZES)]
        sock.sendto(packet(reader, writer, 1 + sent, size), ("127.0.0.1", port))
        sent += 1
        if time.monotonic() >= next_sample:
            rss = rss_kb(args.pid)
            if rss is None:
                break  # the victim has ended its run
            peak = max(peak, rss)
            next_sample += 0.05
        time.sleep(1.0 / args.rate)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rss = rss_kb(args.pid)
        if rss is None:
            break
        peak = max(peak, rss)
        time.sleep(0.05)
    with open(args.out, "w") as f:
        json.dump({"sent": sent, "start_rss_kb": start_rss, "peak_rss_kb": peak}, f)


if __name__ == "__main__":
    main()
