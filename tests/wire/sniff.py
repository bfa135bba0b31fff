"""A listen-only node on one localcan channel, in its own process (a slow test process must not lose frames).

    python -m tests.wire.sniff CHANNEL OUT.jsonl

Prints ``ready`` once it has joined, records every frame until SIGTERM, then writes one JSON
line per frame ``[cob_id, data_hex, is_error_frame]`` in receipt order and exits.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys

import can


def main() -> int:
    channel, out = sys.argv[1], sys.argv[2]
    # above a busy host's ordinary processes, below the daemon's loop (rt_priority 50): a sniffer
    # scheduled away for tens of ms overflows its connections (hundreds of frames) and loses frames
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(40))
    bus = can.Bus(interface="localcan", channel=channel)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    frames = []
    print("ready", flush=True)
    while not stop:
        msg = bus.recv(0.05)
        if msg is not None:
            frames.append((msg.arbitration_id, bytes(msg.data).hex(), msg.is_error_frame))
    while (msg := bus.recv(0.0)) is not None:
        frames.append((msg.arbitration_id, bytes(msg.data).hex(), msg.is_error_frame))
    bus.shutdown()
    with open(out, "w") as f:
        for fr in frames:
            f.write(json.dumps(fr) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
