"""The ``control`` section: the command port (off unless ``socket`` or ``stoftsmc run --control`` names one).

``operators``: who may move the arm, reset faults, change gains or shut down: entries
``uid:N``, ``gid:N``, ``user:NAME`` or ``group:NAME``, matched against the connecting
process's SO_PEERCRED uid and gid (and its supplementary groups); empty: the daemon's own
uid only. Anyone who can open the socket may read state (the socket's mode and group decide who can).
"""

from __future__ import annotations

import grp
import os
import pwd

from pydantic import field_validator

from stoftsmc_base.config_schema import Choice, Number, Section, Vector, fail


class ControlSection(Section):
    socket: str | None = None                       # Unix socket path; None: no port (unless --control)
    operators: tuple[str, ...] = ()                 # uid:N, gid:N, user:NAME, group:NAME
    on_disconnect: Choice("hold", "finish") = "hold"   # when the lease holder leaves: stop and hold, or finish
    stream_timeout_ms: Number(1, 10000) = 100       # ms: stream's deadman, then decelerate and hold
    max_velocity: Vector(0, lo_open=True) = 1.0     # rad/s, the most a motion may ask for
    max_acceleration: Vector(0, lo_open=True) = 4.0   # rad/s²
    max_jerk: Vector(0, lo_open=True) = 40.0        # rad/s³

    @field_validator("operators")
    @classmethod
    def _entries(cls, v):
        for i, e in enumerate(v):
            kind, _, name = str(e).partition(":")
            if kind not in ("uid", "gid", "user", "group") or not name:
                raise fail(f"expected uid:N, gid:N, user:NAME or group:NAME, got {e!r}", key=f"[{i}]")
            if kind in ("uid", "gid") and not name.isdigit():
                raise fail(f"expected a number after {kind}:, got {e!r}", key=f"[{i}]")
        return v


def resolve_operators(entries: list[str]) -> tuple[frozenset[int], frozenset[int], list[str]]:
    """(uids, gids, warnings): names looked up now; an unknown name is a warning, not a match."""
    uids, gids, warn = set(), set(), []
    if not entries:
        uids.add(os.geteuid())
    for e in entries:
        kind, _, name = e.partition(":")
        try:
            if kind == "uid":
                uids.add(int(name))
            elif kind == "gid":
                gids.add(int(name))
            elif kind == "user":
                uids.add(pwd.getpwnam(name).pw_uid)
            else:
                gids.add(grp.getgrnam(name).gr_gid)
        except KeyError:
            warn.append(f"control.operators: {e}: no such {kind} on this host (ignored)")
    return frozenset(uids), frozenset(gids), warn
