"""The gain switches a log records (the command port's ``set_gains``), rebuilt for a re-run.

Each switch is an event of kind ``gains`` with ``data {gains, previous, tick}``: from tick
``tick`` on, the law ran on gain set ``gains`` of the logged config. The re-run applies the same
:class:`~.control.gain_switch.GainSwitch` before that tick's step, so ``replay --check`` re-runs
such a log bit for bit. A series whose first files retention deleted starts from the logged
config's gain set: a switch recorded only in a deleted file is not known.
"""

from __future__ import annotations

import numpy as np

from stoftsmc_base.errors import LogFormatError

from .control.gain_switch import GainSwitch
from .logged_config import logged_config


def logged_switches(run, ctrl, ticks: np.ndarray) -> dict[int, GainSwitch]:
    """Row index (into ``ticks``, the re-run's tick numbers) -> the switch to apply before that row's step."""
    events = [e for e in run.events if e.get("kind") == "gains"]
    if not events:
        return {}
    cfg = logged_config(run.config)
    switches: list[tuple[int, str]] = []
    for e in events:
        d = e.get("data") or {}
        name, tick = d.get("gains"), d.get("tick")
        if not isinstance(name, str) or isinstance(tick, bool) or not isinstance(tick, int):
            raise LogFormatError(f"gains event at tick {e.get('tick')}: expected data {{gains: NAME, tick: K}}, "
                                 f"got {d!r}")
        if name not in cfg.gain_sets:
            raise LogFormatError(f"gains event at tick {tick}: no gain set {name!r} in the logged config")
        switches.append((tick, name))
    out: dict[int, GainSwitch] = {}
    old = run.config["gains"]
    for tick, name in sorted(switches):
        row = int(np.searchsorted(ticks, tick))
        if row < len(ticks):
            out[row] = GainSwitch(ctrl.law, cfg.gains(old), cfg.gains(name))
        old = name
    return out
