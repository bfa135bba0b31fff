"""The CiA 402 master's state: scaling, per-tick buffers, preallocated frames, heartbeat timing.

:class:`~.drive_master.Cia402Master` is this plus one mixin per subject (frame decoding, the
per-tick exchange, the heartbeat producer, SDO set-up, the 402 state machine, state texts).
"""

from __future__ import annotations

import threading

import can
import numpy as np

from stoftsmc_base.errors import DriveError

from ..bus_config import BusConfig
from ..master_base import DriveMasterBase
from . import frames as c
from .heartbeat import HeartbeatConsumer
from .sdo_setup import cia402_options, dual_encoder

NOT_OWED = -1          # _owed1/_owed3: no answer owed (a tick number below every tick)


class Cia402State(DriveMasterBase):
    """Everything the subjects of the CiA 402 master share, set up for ``len(bus_cfg.drives)`` joints."""

    def __init__(self, bus_cfg: BusConfig, h: float):
        super().__init__(bus_cfg, h)
        n = self.n
        d = bus_cfg.drives
        # 1-based, as the safety checks name joints
        self._where = [f"joint {x.joint + 1} (node {x.node_id} on {x.channel})" for x in d]
        # Scaling per drive (float64, (n,)), for the compiled conversions of :mod:`.rt_kernels`.
        s = self.scaling
        self._offset = np.array([x.offset_counts for x in s], dtype=np.int64)
        self._k_pos = np.array([x.direction * x.rad_per_count for x in s])
        self._k_motor = np.array([x.direction * x.rad_per_motor_count for x in s])
        self._amp_per_nm = np.array([x.direction / (x.joint_per_motor * x.torque_constant) for x in s])
        self._limit = np.array([x.current_limit for x in s])
        self._permille_per_amp = np.array([x.torque_constant / x.rated_torque * 1000.0 for x in s])
        # Raw per-tick feedback written by _on_frame.
        self._pos = np.zeros(n, dtype=np.int64)
        self._vel = np.zeros(n, dtype=np.int64)
        self._posm = np.zeros(n, dtype=np.int64)            # 0x60E4:01, TPDO3 (feedback dual)
        self._got1 = [False] * n
        self._got2 = [False] * n
        self._got3 = [False] * n
        # owed: the last tick in which the answer to a SYNC the drive missed may still come (NOT_OWED: none);
        # held: it missed the last one (RtExchange.collect)
        self._owed1 = [NOT_OWED] * n
        self._owed3 = [NOT_OWED] * n
        self._hold1 = [False] * n
        self._hold3 = [False] * n
        self._sw_every_sync = cia402_options(bus_cfg).statusword == "every_sync"
        self._dual = dual_encoder(bus_cfg)
        # feedback frames per drive per tick: TPDO1 [+ TPDO2 every_sync] [+ TPDO3 dual]
        self._per_tick = 1 + int(self._sw_every_sync) + int(self._dual)
        self._sw_seen = [False] * n                         # a TPDO2 arrived since configure()
        self._pending = 0
        self._in_tick = False
        self._tmp = np.zeros(n)
        self.statusword = np.zeros(n, dtype=np.uint16)    # 0x6041 per drive: the last one received
        self._hold_permille = np.zeros(n)     # torque sent while enable() steps the drives (‰ of 0x6076)
        self._cw = [int(c.Cw.DISABLE_VOLTAGE)] * n
        # Preallocated outgoing frames, mutated in place each tick.
        self._rpdo = [can.Message(arbitration_id=c.RPDO1_BASE + x.node_id, data=bytearray(4),
                                  is_extended_id=False) for x in d]
        # SYNC with the CiA 301 counter (0x1019 = OVERFLOW, written by configure()); mutated in place.
        self._sync_msg = can.Message(arbitration_id=c.SYNC_ID, data=bytearray(1), is_extended_id=False)
        self.sync_counter = 0                   # counter of the last SYNC sent (0: none since configure)
        self._hb_msg = can.Message(arbitration_id=c.HEARTBEAT_BASE + bus_cfg.master_node_id,
                                   data=bytes([c.NmtState.OPERATIONAL]), is_extended_id=False)
        self._hb_period_ns = bus_cfg.heartbeat_producer_ms * 1_000_000
        self._hb_next_ns = 0
        self._hb_lock = threading.Lock()
        self._hb_idle = threading.Event()       # set: outside the cyclic loop, the thread heartbeats
        self._hb_quit = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self._drive_bus: list[can.BusABC] = []
        self._rpdo_groups: list[tuple[can.BusABC, list[can.Message]]] = []
        self._tables: dict[can.BusABC, dict[int, tuple[int, int]]] = {}
        self._done = self._pdo_done
        self._sdo_inbox: list[bytes | None] = [None] * n
        self._nmt_state = [-1] * n              # last heartbeat state per drive (-1: none yet)
        # each drive's heartbeat, consumed with the drives' own consumer time (0x1016 semantics)
        self.heartbeats = HeartbeatConsumer(n, bus_cfg.heartbeat_consumer_ms)
        self._last_emcy = [(-1, 0)] * n         # (code, error register) of each drive's last EMCY

    def _need_open(self) -> None:
        if not self.buses:
            raise DriveError("drive master: not open (call open() first)")

    def _pdo_done(self) -> bool:
        return self._pending <= 0

    def _tick_complete(self) -> bool:
        return self._done()
