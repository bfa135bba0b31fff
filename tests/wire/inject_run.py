"""``stoftsmc run`` with a fault injected at the master's input: what the drive layer hands the tick.

    python -m tests.wire.inject_run WHAT:JOINT@RECORD=VALUE run --config ... (the CLI's arguments)

WHAT: ``v`` (the joint's reported velocity, rad/s), ``q`` (its position, rad; ``nan``/``inf``),
``sw`` (the statusword the master last received, e.g. 0x0008 Fault, 0x0233 Switched on: decoded by
the master's own path into enabled/fault), ``stall`` (write() sleeps VALUE ms: the tick overruns).
From loop record RECORD on (0 = the first tick), every tick. The real master underneath does the
bus; the wrapper only changes what it reports, so the daemon's own checks must catch it.
Not a test module.
"""

from __future__ import annotations

import sys
import time


class Injecting:
    """The project's drive master with one input overridden from loop record ``at`` on."""

    def __init__(self, inner, what: str, joint: int, at: int, value: float):
        self.inner, self.what, self.joint, self.at, self.value = inner, what, joint, at, value
        self.sync0: int | None = None

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _record(self) -> int:
        # in the loop each record sends one SYNC: record r's collect() sees feedback.tick = sync0 + r + 1
        return -1 if self.sync0 is None else self.inner.feedback.tick - self.sync0 - 1

    def set_cyclic(self, on: bool) -> None:
        if on and self.sync0 is None:
            self.sync0 = self.inner.feedback.tick
        self.inner.set_cyclic(on)

    def collect(self, deadline_ns: int):
        on = self._record() >= self.at
        if on and self.what == "sw":
            self.inner.statusword[self.joint] = int(self.value)
        fb = self.inner.collect(deadline_ns)
        if on and self.what in ("q", "v"):
            getattr(fb, self.what)[self.joint] = self.value
        return fb

    def write(self, tau):
        if self.what == "stall" and self._record() >= self.at:
            time.sleep(self.value / 1000.0)
        return self.inner.write(tau)


def main(argv: list[str]) -> int:
    spec, rest = argv[0], argv[1:]
    what, tail = spec.split(":", 1)
    joint, tail = tail.split("@", 1)
    at, value = tail.split("=", 1)
    import stoftsmc_drivers.master as drive_master
    from stoftsmc_daemon.cli import main as cli

    real = drive_master.DriveMaster

    def factory(bus_cfg, h):
        return Injecting(real(bus_cfg, h), what, int(joint), int(at), float(int(value, 0) if what == "sw" else value))

    drive_master.DriveMaster = factory      # the daemon looks its default master factory up at construction
    return cli(rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
