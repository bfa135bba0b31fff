"""The ``robot`` section's schema (read by :mod:`.model`, the controller and the safety layer)."""

from __future__ import annotations

from pydantic import model_validator

from stoftsmc_base.config_schema import NonEmptyStr, Section, Vector, fail


class RobotConfig(Section):
    urdf: NonEmptyStr = "ur5"                               # "ur5" or a URDF file path
    torque_limit: Vector(0, lo_open=True) | None = None     # N·m; None = URDF effort limits
    # N·m/s, the most the law's torque may change per second (scaled by the real time since its
    # last output); None = the bus drives' rated joint torque per ms, none without a bus section
    torque_rate_limit: Vector(0, lo_open=True) | None = None
    velocity_limit: Vector(0, lo_open=True) | None = None   # rad/s; None = URDF velocity limits
    soft_lower: Vector() | None = None                      # rad; None = URDF position limits
    soft_upper: Vector() | None = None
    initial_position: Vector() = [0.0, -1.2, 1.4, -1.6, -1.57, 0.0]   # rad
    # kg·m², joint side: each drive's rotor + gear inertia × ratio², added to the diagonal of the
    # controller's M(q) (pinocchio's armature); None = the URDF's links alone
    armature: Vector(0) | None = None
    # The controller's model of elastic (two-mass) joints, separate from the plant's true values: the
    # spring between motor and link (N·m/rad, joint side) and the motor-side inertia (kg·m², × ratio²).
    # The elastic-joint law (sto-ftsmc-ej) adds motor_inertia to M(q); check-config analyses the spring.
    # None = rigid joints (controller.law auto then picks a rigid law).
    joint_stiffness: Vector(0, lo_open=True) | None = None
    motor_inertia: Vector(0, lo_open=True) | None = None

    @model_validator(mode="after")
    def _soft_limits_ordered(self) -> RobotConfig:
        if self.soft_lower is not None and self.soft_upper is not None:
            for i, (lo, hi) in enumerate(zip(self.soft_lower, self.soft_upper)):
                if lo >= hi:
                    raise fail(f"expected below soft_upper[{i}]", key=f"soft_lower[{i}]")
        return self
