"""A lossy bus between the simulated drives and the master: the ``sim.lossy`` section and its draws.

What a bad CAN bus does to a drive's feedback, injected by the simulated drive
(:mod:`.simdrive`) on its synchronous TPDOs (TPDO1: position and velocity); an
event-driven statusword is never touched:

* **drop**: a drive's TPDOs of a SYNC are not sent, each drive independently
  with ``drop_probability`` per SYNC (frames destroyed by noise past the
  retransmission limit, a drive's full transmit queue);
* **bursts**: every drive's TPDOs are missing for ``burst.length`` consecutive
  SYNCs out of every ``burst.every``: plant ticks k with
  ``k mod every >= every − length`` (a connector losing contact, EMI from a
  switching load), so the first burst ends one tick before tick ``every``;
* **delay**: with ``delay.probability`` per drive per SYNC its TPDOs go out
  ``delay.ms`` late, past the master's feedback deadline (a drive's firmware
  busy with something else), where the master finds them in a later cycle;
* **error frames**: with ``error_frames.probability`` per channel per SYNC an
  error frame (python-can ``is_error_frame``) goes out on that channel before
  its TPDOs (a frame destroyed and retransmitted), or one every
  ``error_frames.every`` SYNCs.

Draws come from ``numpy.random.default_rng(seed)`` (``sim.lossy.seed``, default
the config's ``seed``) in a fixed order per answered SYNC, whatever is enabled,
so the same config and SYNC sequence give the same losses.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, model_validator

from stoftsmc_base.config_schema import Number, Section, fail

DEFAULT_DELAY_MS = 1.0     # ms: past a 1 ms tick's feedback deadline (0.6 h), into the next cycle
ERROR_FRAME_ID = 0x20000000 | 0x08   # SocketCAN's CAN_ERR_FLAG | CAN_ERR_PROT (protocol violation)
ERROR_FRAME_DATA = bytes([0, 0, 0x08, 0, 0, 0, 0, 0])   # data[2]: CAN_ERR_PROT_BIT0 ("unable to send dominant bit")


class BurstConfig(Section):
    """``sim.lossy.burst``: every drive's TPDOs missing ``length`` SYNCs out of every ``every``."""

    length: Number(1, integer=True)
    every: Number(2, integer=True)

    @model_validator(mode="after")
    def _shorter_than_period(self) -> BurstConfig:
        if self.length >= self.every:
            raise fail(f"expected below every ({self.every}), got {self.length}", key="length")
        return self


class DelayConfig(Section):
    """``sim.lossy.delay``: a drive's TPDOs sent ``ms`` late with ``probability`` per SYNC."""

    probability: Number(0, 1) = 0.0
    ms: Number(0, 100, lo_open=True) = DEFAULT_DELAY_MS


class ErrorFrameConfig(Section):
    """``sim.lossy.error_frames``: error frames on a channel, with ``probability`` per SYNC or ``every`` N SYNCs."""

    probability: Number(0, 1) = 0.0
    every: Number(1, integer=True) | None = None


class LossyConfig(Section):
    """``sim.lossy``: see the module docstring; all off by default."""

    drop_probability: Number(0, 1) = 0.0
    burst: BurstConfig | None = None
    delay: DelayConfig = Field(default_factory=DelayConfig)
    error_frames: ErrorFrameConfig = Field(default_factory=ErrorFrameConfig)
    seed: Number(0, integer=True) | None = None      # None: the config's seed

    @property
    def active(self) -> bool:
        ef = self.error_frames
        return bool(self.drop_probability or self.burst or self.delay.probability or ef.probability or ef.every)


class SimConfig(Section):
    """``sim``: the simulated drive's own settings (what its bus does to the frames)."""

    lossy: LossyConfig = Field(default_factory=LossyConfig)


class LossyBus:
    """The draws of one run: call :meth:`draw` once per answered SYNC, then read the arrays."""

    def __init__(self, cfg: LossyConfig, n_drives: int, n_channels: int, seed: int) -> None:
        self.cfg = cfg
        self._rng = np.random.default_rng(cfg.seed if cfg.seed is not None else seed)
        self._n, self._nch = n_drives, n_channels
        self.drop = np.zeros(n_drives, dtype=bool)         # this SYNC: the drive's TPDOs are not sent
        self.delay = np.zeros(n_drives, dtype=bool)        # this SYNC: they are sent delay_s late
        self.error = np.zeros(n_channels, dtype=bool)      # this SYNC: an error frame on the channel
        self.delay_s = cfg.delay.ms / 1000.0
        self.dropped = self.delayed = self.error_frames = 0   # totals, for the log line

    def draw(self, k: int) -> None:
        """The losses of plant tick ``k`` (the SYNC being answered)."""
        cfg = self.cfg
        u = self._rng.random(2 * self._n + self._nch)       # always drawn: enabling one kind keeps the others' draws
        n = self._n
        np.less(u[:n], cfg.drop_probability, out=self.drop)
        if cfg.burst is not None and k % cfg.burst.every >= cfg.burst.every - cfg.burst.length:
            self.drop[:] = True
        np.less(u[n:2 * n], cfg.delay.probability, out=self.delay)
        self.delay &= ~self.drop
        np.less(u[2 * n:], cfg.error_frames.probability, out=self.error)
        every = cfg.error_frames.every
        if every is not None and k % every == every - 1:
            self.error[:] = True
        self.dropped += int(self.drop.sum())
        self.delayed += int(self.delay.sum())
        self.error_frames += int(self.error.sum())
