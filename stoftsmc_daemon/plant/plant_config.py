"""The ``plant:`` config section: the simulated "true" arm and its drives.

Two profiles. ``ideal`` is the rigid arm driven by the exact commanded torque
(zero-order hold, no delay): the plant of the paper's eq. 5, plus model error,
friction and encoder quantization. ``realistic`` adds what a real arm's drive
chain does between the setpoint and the link (each effect below, with where its
default comes from in config/ur5.yaml): the CSx actuation delay, the current
loop's lag, harmonic-drive joint elasticity (two-mass joints), stiction with a
Stribeck curve, the drive's own velocity estimate and optional torque ripple.
``actuation_delay_ticks`` applies to both profiles.

Units are SI: rad, rad/s, N·m, kg·m², s, Hz where a name ends in ``_hz``.
Per-joint keys are a number (all joints) or six numbers; joint-side values
(inertia, stiffness, damping, friction) are reflected through the gear.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import model_validator

from stoftsmc_base.config_schema import Number, Section, Vector

PROFILES = ("realistic", "ideal")
# the CSx delay of a CiA 402 drive: a setpoint received after SYNC k acts from SYNC k+1
REALISTIC_DELAY_TICKS = 1


class PlantConfig(Section):
    """Validated ``plant:`` section (see config/ur5.yaml for each default's source)."""

    profile: Literal["realistic", "ideal"] = "ideal"
    integrator: Literal["continuous", "discrete"] = "continuous"
    substeps: Number(lo=1, integer=True) = 10
    mass_scale: Vector(lo=0, lo_open=True) = 1.0
    inertia_scale: Vector(lo=0, lo_open=True) = 1.0
    viscous: Vector(lo=0) = 0.0                       # N·m·s/rad
    coulomb: Vector(lo=0) = 0.0                       # N·m, kinetic (Coulomb) friction
    coulomb_velocity: Number(lo=0, lo_open=True) = 0.01   # rad/s, tanh width (ideal profile)
    encoder_counts_per_rev: Number(lo=0, integer=True) = 2**19
    position_noise: Number(lo=0) = 0.0                # rad, std
    velocity_noise: Number(lo=0) = 0.0                # rad/s, std of the drive's velocity-actual
    # --- the drive chain (both profiles; None = the profile's default)
    actuation_delay_ticks: Number(lo=0, hi=10, integer=True) | None = None
    # --- realistic profile only
    current_bandwidth_hz: Number(lo=0, lo_open=True) = 1000.0     # Hz, first-order torque-loop lag
    # two-mass joints (else rigid, motor inertia added to M); None = the profile's: on in realistic
    elastic_joints: bool | None = None
    # defaults: the UR5 values of config/ur5.yaml, where their sources are given
    motor_inertia: Vector(lo=0, lo_open=True) = [0.6, 0.6, 0.6, 0.045, 0.045, 0.045]  # kg·m², × ratio²
    joint_stiffness: Vector(lo=0, lo_open=True) = [2.5e4, 2.5e4, 2.5e4, 5.0e3, 5.0e3, 5.0e3]  # N·m/rad
    joint_damping: Vector(lo=0) = [20.0, 20.0, 20.0, 1.5, 1.5, 1.5]                 # N·m·s/rad
    stiction: Vector(lo=0) | None = None                         # N·m breakaway; None = coulomb
    stribeck_velocity: Number(lo=0, lo_open=True) = 0.01         # rad/s
    velocity_estimate: Literal["ideal", "filtered"] = "filtered"
    velocity_filter_hz: Number(lo=0, lo_open=True) = 500.0       # Hz, drive's velocity low-pass
    motor_encoder_counts_per_rev: Number(lo=1, integer=True) = 827392   # per joint turn, via the gear
    torque_ripple: Number(lo=0, hi=1) = 0.0                      # fraction of the torque
    torque_ripple_periods: Number(lo=0) = 0.0                    # ripple periods per joint revolution

    @model_validator(mode="after")
    def _stiction_above_coulomb(self) -> PlantConfig:
        if self.stiction is not None:
            bad = np.nonzero(self.stiction < self.coulomb)[0]
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"stiction[{i}] {self.stiction[i]:g} N·m is below coulomb[{i}] "
                                 f"{self.coulomb[i]:g} N·m (breakaway >= kinetic friction)")
        return self

    @property
    def realistic(self) -> bool:
        return self.profile == "realistic"

    @property
    def elastic(self) -> bool:
        """Two-mass joints: ``elastic_joints``, by default on in the realistic profile (the ideal arm is rigid)."""
        return self.realistic if self.elastic_joints is None else bool(self.elastic_joints)

    @property
    def delay_ticks(self) -> int:
        """Actuation delay in ticks: the override, else 1 (realistic) or 0 (ideal)."""
        if self.actuation_delay_ticks is not None:
            return int(self.actuation_delay_ticks)
        return REALISTIC_DELAY_TICKS if self.realistic else 0

    @property
    def breakaway(self) -> np.ndarray:
        """Stiction (N·m), defaulting to the Coulomb level (no Stribeck peak)."""
        return self.coulomb if self.stiction is None else self.stiction
