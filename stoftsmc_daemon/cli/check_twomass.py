"""``check-config`` [6], elastic joints: each law's closed loop on the two-mass joint of the controller's
model (``robot.joint_stiffness``, ``robot.motor_inertia``) at the controller's delay (:mod:`..control.twomass`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config import Config

_FLAG = {"stable": "ok", "marginal": "MARG", "unstable": "UNST"}


def two_mass_section(cfg: Config, out: Any) -> dict[str, Any] | None:
    """Print the table (nothing without a spring in the controller's model); its JSON, or None."""
    from stoftsmc_base.errors import ConfigError

    from ..control import twomass
    from ..control.laws import LAWS
    from ..model import RobotModel

    r = cfg.robot
    if r.joint_stiffness is None or r.motor_inertia is None:
        return None
    p = lambda s="": print(s, file=out)  # noqa: E731
    d = int(cfg.controller.actuation_delay_ticks)
    try:
        inertia = np.diag(RobotModel.of_robot(r).mass_matrix(np.asarray(r.initial_position))).copy()
    except ConfigError:
        p("    elastic joints: not analysed (the robot model does not load)")
        return None
    rep = twomass.report(LAWS, cfg.gains(), cfg.h, cfg.controller.relaxation, inertia, r.motor_inertia,
                         r.joint_stiffness, r.armature, d)
    p(f"    elastic joints (robot.joint_stiffness, robot.motor_inertia; two-mass joint at q0, no spring damping,"
      f" delay {d}; dual-encoder feedback, the motor-only laws on the motor encoder):")
    p(f"    {'law':<18}" + "".join(f"{'J' + str(i + 1):>8}" for i in range(len(inertia))) + "     max")
    for name, row in rep.items():
        if row is None:
            p(f"    {name:<18}  not analysed (no two-mass loop, or the gain set lacks its keys)")
            continue
        p(f"    {name:<18}" + "".join(f"{x:>8.4f}" for x in row["radius"]) +
          f" {row['max']:>7.4f} {_FLAG[row['verdict']]}")
    law = cfg.controller.law
    at = rep.get(law)
    if at is None:
        p(f"    configured law {law} on elastic joints: not analysed")
    else:
        p(f"    configured law {law} on elastic joints: radius {at['max']:.4f}, "
          f"{at['verdict'].upper() if at['verdict'] != 'stable' else 'stable: ok'}")
    p()
    return {k: v for k, v in rep.items()}
