"""Unit scaling between the joint side (rad, rad/s, N·m) and a drive's own units.

One :class:`JointScaling` per drive, built once from its
:class:`~stoftsmc_drivers.bus_config.DriveConfig`. Conventions (shared by the master
and the simulated drive, so a round trip is exact up to quantisation):

* Position: ``q = direction · (counts − offset_counts) · 2π / counts_per_rev``.
  ``counts_per_rev`` counts one revolution of the *joint* (output side); a drive
  whose encoder sits on the motor is configured with its position factor
  (CiA 402 0x6091/0x608F) so that 0x6064 already counts at the joint.
* Velocity: 0x606C velocity actual in counts/s, same factor and direction.
* Motor position (a dual-encoder drive's 0x60E4:01): ``θm = direction · counts · 2π /
  motor_counts_per_rev``, the motor encoder's own counts per joint turn, zero at the joint's zero.
* Torque: joint torque = motor torque · gear_ratio · efficiency; motor torque =
  torque_constant · current. The drive's target torque 0x6071 is an int16 in
  per mille of the rated motor torque 0x6076. ``direction`` applies to torque
  as to position (a flipped encoder means a flipped motor).

Every method works on Python floats; the master vectorises over joints itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .bus_config import DriveConfig

INT16_MIN, INT16_MAX = -32768, 32767
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True)
class JointScaling:
    """Scale factors of one drive (all derived from its DriveConfig)."""

    direction: int
    offset_counts: int
    rad_per_count: float        # rad per encoder count at the joint
    rad_per_motor_count: float  # rad at the joint per count of 0x60E4:01, the motor encoder
    joint_per_motor: float      # N·m at the joint per N·m at the motor (gear · efficiency)
    torque_constant: float      # N·m/A at the motor
    rated_torque: float         # N·m at the motor (0x6076), the 1000 ‰ of 0x6071
    current_limit: float        # A

    @classmethod
    def from_drive(cls, d: DriveConfig) -> JointScaling:
        return cls(d.direction, d.offset_counts, 2.0 * math.pi / d.counts_per_rev,
                   2.0 * math.pi / d.motor_counts_per_rev, d.gear_ratio * d.efficiency, d.torque_constant,
                   d.rated_torque, d.current_limit)

    # -- position / velocity (0x6064, 0x606C)
    def counts_to_rad(self, counts: int) -> float:
        return self.direction * (counts - self.offset_counts) * self.rad_per_count

    def rad_to_counts(self, q: float) -> int:
        """Nearest encoder count for a joint angle, saturated to int32 (0x6064 is INTEGER32)."""
        c = round(self.direction * q / self.rad_per_count) + self.offset_counts
        return min(max(c, INT32_MIN), INT32_MAX)

    def rad_to_motor_counts(self, q: float) -> int:
        """0x60E4:01 for a motor angle (rad, joint side): the nearest motor encoder count, saturated to int32."""
        c = round(self.direction * q / self.rad_per_motor_count)
        return min(max(c, INT32_MIN), INT32_MAX)

    def counts_per_s_to_rad_per_s(self, cps: int) -> float:
        return self.direction * cps * self.rad_per_count

    def rad_per_s_to_counts_per_s(self, v: float) -> int:
        c = round(self.direction * v / self.rad_per_count)
        return min(max(c, INT32_MIN), INT32_MAX)

    # -- torque / current (0x6071, 0x6076)
    def joint_torque_to_current(self, tau: float) -> float:
        """Motor current (A, signed in the drive's sense) for a joint torque (N·m), unclamped."""
        return self.direction * tau / (self.joint_per_motor * self.torque_constant)

    def current_to_joint_torque(self, current: float) -> float:
        return self.direction * current * self.torque_constant * self.joint_per_motor

    def current_to_permille(self, current: float) -> int:
        """0x6071 target torque (‰ of 0x6076) for a motor current, clamped to the current limit."""
        i = min(max(current, -self.current_limit), self.current_limit)
        p = round(i * self.torque_constant / self.rated_torque * 1000.0)
        return min(max(p, INT16_MIN), INT16_MAX)

    def permille_to_current(self, permille: int) -> float:
        return permille * self.rated_torque / (1000.0 * self.torque_constant)

    @property
    def max_torque_permille(self) -> int:
        """0x6072 max torque (‰ of rated, UNSIGNED16) equivalent to the current limit."""
        return min(round(self.current_limit * self.torque_constant / self.rated_torque * 1000.0), 65535)
