"""A localcan node in its own process, for tests/test_localcan_bus.py.

    python -m tests.localcan_node CHANNEL ID ROUNDS [PEER_ID ...]   (IDs: frame identifiers)

Prints ``ready SLOT``, then per round waits for the go frame (0x7E0, data = round number) and
answers with four frames of identifier ID: two single sends and one batch of two, data =
(round, index). Collects every other frame it sees; after the last round, and once it has
seen ``4 * ROUNDS`` frames of every PEER_ID, prints one JSON line
``{"seen": [[id, round, index], ...], "own": n}`` and exits.
With ROUNDS = 0 it only joins and waits to be killed.
"""

from __future__ import annotations

import json
import sys
import time

import can

GO = 0x7E0


def main() -> int:
    channel, ident, rounds = sys.argv[1], int(sys.argv[2], 0), int(sys.argv[3])
    peers = {int(p, 0) for p in sys.argv[4:]}
    bus = can.Bus(interface="localcan", channel=channel)
    print(f"ready {bus._slot}", flush=True)
    if rounds == 0:
        time.sleep(3600)
    seen, own, done = [], 0, 0
    t_end = time.monotonic() + 60.0
    while time.monotonic() < t_end:
        msg = bus.recv(0.5)
        if msg is None:
            continue
        if msg.arbitration_id == GO:
            k = msg.data[0]
            frames = [can.Message(arbitration_id=ident, data=bytes((k, i)), is_extended_id=False) for i in range(4)]
            bus.send(frames[0])
            bus.send(frames[1])
            bus.send_batch(frames[2:])
            done = k + 1
        elif msg.arbitration_id == ident:
            own += 1
        else:
            seen.append([msg.arbitration_id, msg.data[0], msg.data[1]])
        if done == rounds and all(sum(1 for s in seen if s[0] == p) == 4 * rounds for p in peers):
            break
    print(json.dumps({"seen": seen, "own": own}), flush=True)
    bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
