"""A tiny stand-in for ``stoftsmc_daemon.plant.Plant`` (same API) for the driver tests.

Six decoupled joints, unit inertia (kg·m²), viscous damping 0.1 N·m·s/rad,
explicit Euler at h; ``measure()`` adds deterministic velocity noise. Also
usable from the simdrive process: ``--plant tests.stub_plant:StubPlant``
with the repository root on PYTHONPATH. Not a test module (pytest does not collect it).
"""

from __future__ import annotations

import numpy as np


class StubPlant:
    def __init__(self, h: float, n: int = 6, seed: int = 1, velocity_noise: float = 0.0):
        self.h, self.n = h, n
        self._q, self._v = np.zeros(n), np.zeros(n)
        self.t = 0.0
        self.steps = 0
        self.last_tau = np.zeros(n)
        self._rng = np.random.default_rng(seed)
        self._noise = velocity_noise

    @classmethod
    def from_config(cls, cfg, case: str = "I") -> StubPlant:
        return cls(cfg.h, seed=cfg.seed, velocity_noise=cfg.plant.velocity_noise)

    @property
    def q(self) -> np.ndarray:
        out = self._q.view()
        out.flags.writeable = False
        return out

    @property
    def v(self) -> np.ndarray:
        out = self._v.view()
        out.flags.writeable = False
        return out

    def reset(self, q0) -> None:
        self._q = np.array(q0, dtype=float)
        self._v = np.zeros(self.n)
        self.t = 0.0

    def step(self, tau) -> None:
        tau = np.asarray(tau, dtype=float)
        self.last_tau = tau.copy()
        self._v = self._v + self.h * (tau - 0.1 * self._v)
        self._q = self._q + self.h * self._v
        self.t += self.h
        self.steps += 1

    def clamp_joints(self, held, q_hold, qm_hold) -> None:
        """Closed brakes (the simulated drive's): held joints back where they closed, at rest."""
        self._q = np.where(held, q_hold, self._q)
        self._v = np.where(held, 0.0, self._v)

    def measure(self):
        return self._q.copy(), self._v + self._noise * self._rng.standard_normal(self.n)
