"""Raw lockstep exchange between two processes at 1 kHz: localcan against udp_multicast and a socketpair floor.

One run, one transport after the other. Per tick the master sends F frames (default 7) and
waits for the F frames the echo process sends back; the figure is that round trip (µs,
median / p99 / p99.9 / max over ``--ticks`` ticks, paced at 1 ms). Transports:

- ``socketpair``: a bare Unix SOCK_SEQPACKET socketpair, one 16-byte packet per frame (the floor);
- ``localcan``: ``can.Bus(interface="localcan")``, one ``send`` per frame each way;
- ``localcan-batch``: the same, each side's F frames in one ``send_batch`` (one wake-up);
- ``udp_multicast``: python-can's, one ``send`` per frame each way.

Asserts nothing. Figures vary between runs on a shared machine: compare within one run.

    python bench/exchange_bench.py [--ticks 5000] [--frames 7]
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time

import numpy as np

PCTS = (50, 99, 99.9, 100)


def _paced(ticks: int, exchange) -> np.ndarray:
    """Round-trip times (µs) of ``exchange()`` started at 1 ms absolute deadlines."""
    lat = np.zeros(ticks)
    t0 = time.monotonic_ns() + 10_000_000
    for k in range(ticks):
        target = t0 + k * 1_000_000
        while (rest := target - time.monotonic_ns()) > 0:
            if rest > 100_000:
                time.sleep((rest - 50_000) / 1e9)
        a = time.perf_counter_ns()
        exchange()
        lat[k] = time.perf_counter_ns() - a
    return lat / 1e3


def _socketpair(ticks: int, frames: int) -> np.ndarray:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    pid = os.fork()
    if pid == 0:
        a.close()
        while True:
            for _ in range(frames):
                if not b.recv(64):
                    os._exit(0)
            for _ in range(frames):
                b.send(b"x" * 16)
    b.close()

    def ex():
        for _ in range(frames):
            a.send(b"y" * 16)
        for _ in range(frames):
            a.recv(64)

    try:
        return _paced(ticks, ex)
    finally:
        a.close()
        os.waitpid(pid, 0)


def _python_can(ticks: int, frames: int, interface: str, channels: tuple[str, str], batch: bool) -> np.ndarray:
    import can

    def msgs(cob, n):
        return [can.Message(arbitration_id=cob, data=bytes(8), is_extended_id=False) for _ in range(n)]

    def send(bus, ms):
        if batch:
            bus.send_batch(ms)
        else:
            for m in ms:
                bus.send(m)

    ready_r, ready_w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(ready_r)
        rx = can.Bus(interface=interface, channel=channels[0])
        tx = can.Bus(interface=interface, channel=channels[1])
        os.write(ready_w, b"r")
        reply, got = msgs(0x181, frames), 0
        while True:
            m = rx.recv(5.0)
            if m is None:
                os._exit(0)
            if m.arbitration_id != 0x201:
                continue                  # udp_multicast hears its own frames
            got += 1
            if got == frames:
                got = 0
                send(tx, reply)
    os.close(ready_w)
    tx = can.Bus(interface=interface, channel=channels[0])
    rx = can.Bus(interface=interface, channel=channels[1])
    os.read(ready_r, 1)
    time.sleep(0.5)                       # the child's buses joined (multicast membership settles)
    out = msgs(0x201, frames)

    def ex():
        send(tx, out)
        got = 0
        while got < frames:
            m = rx.recv(1.0)
            if m is None:
                return
            if m.arbitration_id == 0x181:
                got += 1

    try:
        return _paced(ticks, ex)
    finally:
        tx.shutdown()
        rx.shutdown()
        os.waitpid(pid, 0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--frames", type=int, default=7, help="frames each way per tick (default 7)")
    args = ap.parse_args()
    k = 100 + os.getpid() % 100
    runs = [
        ("socketpair (floor)", lambda: _socketpair(args.ticks, args.frames)),
        ("localcan", lambda: _python_can(args.ticks, args.frames, "localcan",
                                         (f"xb{os.getpid()}-a", f"xb{os.getpid()}-b"), False)),
        ("localcan, send_batch", lambda: _python_can(args.ticks, args.frames, "localcan",
                                                     (f"xb{os.getpid()}-c", f"xb{os.getpid()}-d"), True)),
        ("udp_multicast", lambda: _python_can(args.ticks, args.frames, "udp_multicast",
                                              (f"239.77.{k}.2", f"239.77.{k}.3"), False)),
    ]
    print(f"exchange_bench: {args.ticks} ticks at 1 kHz, {args.frames} frames each way per tick, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}\n")
    print("| round trip, us | median | p99 | p99.9 | max |")
    print("|---|---:|---:|---:|---:|")
    for name, run in runs:
        p = np.percentile(run(), PCTS)
        print(f"| {name} | " + " | ".join(f"{v:.0f}" for v in p) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
