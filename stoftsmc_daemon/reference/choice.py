"""Which reference ``stoftsmc run`` follows: a case, a trajectory file, or hold (nothing named).

Motion only when asked: with neither ``--case`` nor ``--trajectory`` the daemon holds
the measured pose. A trajectory file is one of the reference kinds of
:mod:`.kinds` (one implementation of each):

``*.csv``
    ``t,q1,…,q6`` rows (s, rad), ``#`` comments, an optional header line: kind ``csv``,
    rest-to-rest quintics between the timed waypoints from the measured pose at t = 0.
``*.yaml`` / ``*.yml``
    a mapping ``{segment_time: S, waypoints: [[q1..q6], ...]}`` (s, rad): kind
    ``quintic``, each waypoint reached ``segment_time`` after the previous one.
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml
from pydantic import ValidationError

from stoftsmc_base.config_schema import N_JOINTS, error_lines
from stoftsmc_base.errors import ConfigError, InputError

from .kinds import CsvRef, HoldRef, QuinticRef, read_waypoint_csv


def reference_config(cfg, case: str | None, trajectory: str | os.PathLike | None):
    """The reference section the daemon builds from: the case's, the file's, or hold."""
    if case is not None:
        return cfg.cases[case].reference
    if trajectory is None:
        return HoldRef(kind="hold")
    path = Path(trajectory)
    if not path.is_file():
        raise InputError(f"--trajectory {path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        read_waypoint_csv(str(path), N_JOINTS)      # bad rows are an input error now, not after enable
        return CsvRef(kind="csv", path=str(path))
    if suffix not in (".yaml", ".yml"):
        raise InputError(f"--trajectory {path}: expected a .csv (t,q1..q6 rows) or .yaml (segment_time, "
                         f"waypoints) file, got {suffix or 'no suffix'}")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise InputError(f"--trajectory {path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"--trajectory {path}: expected a mapping with segment_time and waypoints")
    try:
        return QuinticRef.model_validate({"kind": "quintic", **data})
    except ValidationError as exc:
        raise ConfigError(f"--trajectory {path}: " + "; ".join(error_lines(exc))) from None
