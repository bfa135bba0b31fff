"""The config a run log carries (``/stoftsmc/config``'s ``config``), parsed by this build.

Read by ``replay --check`` (the controller as the run built it) and by the re-run's gain
switches (:mod:`.logged_gains`: the gain sets a ``set_gains`` named).
"""

from __future__ import annotations

from stoftsmc_base.errors import ConfigError, LogFormatError

from .config import parse_config

# Keys older logs carry that this build's schema no longer has, with what replaced them. Each
# describes only the simulated plant (what it measured, not what the law computed), so the re-run
# of the logged records does not depend on it; it is dropped before the config is parsed.
RETIRED_KEYS = {("plant", "position_sensor"): "bus.cia402.feedback"}


def _current_keys(config: dict) -> dict:
    """``config`` without :data:`RETIRED_KEYS` (a copy where one was present)."""
    out = config
    for (section, key) in RETIRED_KEYS:
        if isinstance(out.get(section), dict) and key in out[section]:
            out = {**out, section: {k: v for k, v in out[section].items() if k != key}}
    return out


def logged_config(meta: dict):
    """The logged config (``/stoftsmc/config``'s ``config``), parsed; LogFormatError if this build cannot."""
    try:
        return parse_config(_current_keys(meta["config"]), "/stoftsmc/config")
    except ConfigError as exc:
        raise LogFormatError(f"logged config does not load: {exc}") from None
