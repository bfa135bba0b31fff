"""ControlTick on a FakeMaster for in-process tick tests (demo.yaml's arm, the real law, Case I; ``cfg``
another config of the same arm and tick)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from stoftsmc_daemon.config import load_config, packaged_config
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.log.schema import RECORD_DTYPE
from stoftsmc_daemon.reference.kinds import make_reference
from stoftsmc_daemon.safety import Safety, State
from stoftsmc_daemon.tick import ControlTick
from tests.fake_master import FakeMaster

CFG = load_config(packaged_config("demo.yaml"))
H = CFG.h
Q0 = np.array(CFG.robot.initial_position, dtype=float)


class Rig:
    """ControlTick on a FakeMaster; ``records`` holds a copy of every committed record."""

    def __init__(self, model, script=None, *, missing_ticks=3, ramp_ticks=4, keep=True, cfg=CFG):
        self.master = FakeMaster(cfg.bus, H, q0=Q0, script=script)
        self.master.enable()
        self.ctrl = Controller.from_config(cfg, model)
        self.ctrl.reset(Q0)
        self.ref = make_reference(cfg.cases["I"].reference, Q0, model=model, h=H, duration=6.0)
        self.safety = Safety(model.lower, model.upper, model.velocity_limit, missing_ticks=missing_ticks,
                             overrun_ticks=5, ramp_ticks=ramp_ticks)
        self.record = np.zeros(1, RECORD_DTYPE)
        self.records = []
        self.keep = keep
        self.tick = ControlTick(self.master, self.ctrl, self.ref, self.safety, self.record, self._commit, h=H,
                                budget_ns=1_000_000)
        self.timing = SimpleNamespace(wake_ns=0, late_ns=0, last_overrun=False, consecutive_overruns=0)

    def _commit(self):
        if self.keep:
            self.records.append(self.record.copy())

    def run(self, k: int) -> State:
        return self.tick.run(k, self.timing)

    def until_final(self, first: int = 0, limit: int = 100) -> list[int]:
        ks = []
        for k in range(first, first + limit):
            ks.append(k)
            if self.run(k) in (State.FAULT, State.STOPPED):
                break
        return ks

    @property
    def log(self) -> np.ndarray:
        return np.concatenate(self.records)
