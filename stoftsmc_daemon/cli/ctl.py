"""``stoftsmc ctl``: a running daemon's command port from the shell (docs/command-port.md).

Verbs: ``state`` (one JSON object), ``watch`` (state lines at ``--rate`` Hz until Ctrl-C),
``move Q1..Q6`` (rad; waits until there), ``follow FILE`` (a trajectory file as ``run
--trajectory`` reads it: .csv ``t,q1..q6`` or .yaml; waits), ``hold``, ``reset-faults``,
``gains NAME`` (switch to gain set NAME of the config: only while holding, from a tick
boundary on, bumpless within the torque-rate limit), ``shutdown``. Exit 0 on success, 1 when
the daemon answers with an error (its code and message printed), 2 for bad input or no daemon
at the socket.
"""

from __future__ import annotations

import argparse
import json
import sys

from stoftsmc_base.errors import InputError

DEFAULT_SOCKET = "/run/stoftsmc/stoftsmc.sock"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--socket", default=DEFAULT_SOCKET, metavar="PATH",
                   help="the daemon's command socket (default %(default)s)")
    p.add_argument("--rate", type=float, default=10.0, metavar="HZ", help="watch: state lines per second")
    p.add_argument("--timeout", type=float, default=120.0, metavar="S", help="move/follow: wait at most S s")
    p.add_argument("action", choices=("state", "watch", "move", "follow", "hold", "reset-faults", "gains", "shutdown"))
    p.description = ("Talk to a running daemon's command port. gains NAME switches the law to gain set NAME of "
                     "the daemon's config: only while holding (not while a motion runs, stopping or in fault); it "
                     "takes effect at a tick boundary, the law's state carried over, the torque moving by at most "
                     "the torque-rate limit; the reply names that tick (k_start).")
    p.add_argument("args", nargs="*", help="move: Q1..Q6 (rad); follow: FILE; gains: NAME (a gain set of the config)")


def _points(path: str) -> list[dict]:
    import numpy as np

    from stoftsmc_base.config_schema import N_JOINTS

    from ..reference.choice import reference_config
    from ..reference.kinds import read_waypoint_csv

    rc = reference_config(None, None, path)        # no case named: the config is not read
    if rc.kind == "csv":
        times, pts = read_waypoint_csv(path, N_JOINTS)
    else:
        pts = np.array(rc.waypoints)
        times = rc.segment_time * np.arange(1, len(pts) + 1)
    return [{"t": float(t), "q": [float(x) for x in q]} for t, q in zip(times, pts)]


def run(args: argparse.Namespace) -> int:
    from ..port.client import Client, RemoteError

    try:
        c = Client(args.socket, timeout=max(30.0, args.timeout + 5.0))
    except OSError as exc:
        raise InputError(f"--socket {args.socket}: no daemon there ({exc.strerror or exc})") from None
    try:
        with c:
            return _verb(c, args)
    except RemoteError as exc:
        print(f"stoftsmc ctl {args.action}: error {exc.code}: {exc.message}", file=sys.stderr)
        return 1
    except (ConnectionError, OSError) as exc:
        print(f"stoftsmc ctl {args.action}: connection lost ({exc})", file=sys.stderr)
        return 1


def _verb(c, args) -> int:
    v, a = args.action, args.args
    want = {"move": 6, "follow": 1, "gains": 1}.get(v, 0)
    if len(a) != want:
        raise InputError(f"ctl {v}: expected {want} argument(s), got {len(a)}")
    if v == "state":
        print(json.dumps(c.call("state")))
    elif v == "watch":
        c.call("subscribe", rate_hz=args.rate)
        try:
            while True:
                s = c.next_notification()["params"]
                print(f"tick {s['tick']} {s['mode']} q " + " ".join(f"{x:+.4f}" for x in s["q"])
                      + f" max|e1| {s['max_abs_e1']:.2e}", flush=True)
        except KeyboardInterrupt:
            return 0
    elif v in ("move", "follow"):
        if v == "move":
            try:
                q = [float(x) for x in a]
            except ValueError:
                raise InputError(f"ctl move: expected 6 numbers (rad), got {' '.join(a)}") from None
            m = c.call("move_to", q=q)
        else:
            m = c.call("follow", points=_points(a[0]))
        print(f"motion {m['motion_id']}: starts at tick {m['k_start']}, {m['duration']:.3f} s")
        w = c.call("wait", motion_id=m["motion_id"], timeout_s=args.timeout)
        print(f"motion {m['motion_id']}: {w['status']} at tick {w['tick']}")
        return 0 if w["status"] == "done" else 1
    elif v == "hold":
        print(json.dumps(c.call("hold")))
    elif v == "reset-faults":
        print(json.dumps(c.call("reset_faults")))
    elif v == "gains":
        print(json.dumps(c.call("set_gains", name=a[0])))
    elif v == "shutdown":
        print(json.dumps(c.call("shutdown")))
    return 0
