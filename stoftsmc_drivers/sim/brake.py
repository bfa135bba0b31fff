"""Holding brakes: a drive's automatic brake control (simulated drive); its delays are ``bus.brake``.

Each joint has a spring-applied holding brake wired to its drive's brake output
(CiA 402 0x60FE:01 digital outputs, bit 0 "set brake"). The drive operates it itself
(automatic brake control, as CiA 402 drives with a brake output do), with the
configured delays:

* **entering Operation Enabled**: torque is applied at once (the commanded setpoint,
  the master sends the pose's holding torque); the brake is commanded open and is
  free ``release_s`` later. The master waits that long before it moves.
* **leaving Operation Enabled the controlled way** (disable operation 0x0007,
  shutdown 0x0006, disable voltage 0x0000): the brake is commanded closed, the drive
  keeps applying the commanded torque for ``engage_s`` (the brake's closing time)
  and only then leaves Operation Enabled, torque off. The arm never hangs on neither.
* **quick stop, fault reaction**: torque off at once (the simulated drive's stop
  ramps take one SYNC) and the brake commanded closed; it holds ``engage_s`` later.

Times are counted in SYNCs (the simulated drive runs in lockstep with the master):
``ceil(t / h)``. The plant side (a closed brake holds its joint where it closed) is
``Plant.clamp_joints``; the delays in ticks come from
:meth:`stoftsmc_drivers.bus_config.BrakeConfig.ticks`.
"""

from __future__ import annotations

from ..cia402.frames import State

# Controlled ways out of Operation Enabled (the drive waits for the brake before torque off).
_CONTROLLED_EXITS = (State.SWITCHED_ON, State.READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED)


class DriveBrake:
    """One joint's brake and its drive's automatic brake control, stepped once per SYNC.

    ``closed``: the brake holds the joint (mechanical state). ``set_brake``: the drive's
    brake output (0x60FE:01 bit 0). Starts closed (power off).
    """

    def __init__(self, engage_ticks: int, release_ticks: int):
        self.engage_ticks, self.release_ticks = int(engage_ticks), int(release_ticks)
        self.closed = True
        self.set_brake = True
        self._left = 0

    def _command(self, close: bool) -> None:
        if close != self.set_brake:
            self.set_brake = close
            self._left = self.engage_ticks if close else self.release_ticks
        if self._left == 0:
            self.closed = self.set_brake

    def step(self, prev: State, new: State, elapsed: int = 1) -> State:
        """The 402 transition ``prev -> new`` after ``elapsed`` SYNCs (0: a controlword written by SDO
        between SYNCs); returns the state the drive is in.

        A controlled way out of Operation Enabled is held back (the drive stays
        Operation Enabled, torque on) until the brake holds.
        """
        if self._left > 0 and elapsed:
            self._left -= 1
        if prev == State.OPERATION_ENABLED and new in _CONTROLLED_EXITS:
            self._command(True)
            return new if self.closed else State.OPERATION_ENABLED
        self._command(new != State.OPERATION_ENABLED)
        return new
