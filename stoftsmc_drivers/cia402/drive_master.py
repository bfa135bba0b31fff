"""CiA 402 cyclic-synchronous-torque master over raw python-can frames.

Set-up (non-RT) uses canopen's SDO client (expedited and segmented transfers) on the buses
this master already owns, with threads of its own that end before the first tick
(:mod:`stoftsmc_drivers.cia402.od_client`); the per-tick path is raw frames:
SYNC out, TPDO1 (position, velocity) [and TPDO3, the motor encoder, with
``bus.cia402.feedback: dual``] in, RPDO1 out, packed with the
precompiled structs of :mod:`stoftsmc_drivers.cia402.frames`. The statusword comes in TPDO2,
event-driven (sent by the drive when it changes, and once on NMT start) with
``bus.cia402.statusword: on_change`` (default), or every SYNC with ``every_sync``.
See :mod:`stoftsmc_drivers.master_base` for the life cycle.

With ``on_change`` a tick is complete when every drive's TPDO1 (and TPDO3) is in; TPDO2
is decoded whenever it arrives (between ticks too: never "late"), and the
master keeps the last statusword (``master.statusword``), from which
``fb.enabled`` and ``fb.fault`` follow. On a real bus TPDO2 (0x280 + n) loses
arbitration to every TPDO1 (0x180 + n), so a changed statusword may reach the
feedback one tick after the SYNC that changed it; EMCYs are decoded at once.

A TPDO carries no SYNC counter. A drive that missed a SYNC owes that answer: drained before the
next SYNC it is counted late (``fb.late``). If it comes after, it comes first: in the tick just
after the miss the drive's first TPDO1 does not complete the tick, and whenever a drive that owes
an answer sends two in a tick, the second is the tick's own and the first is counted late (not a
duplicate, and not used as this tick's feedback). A single one stays ambiguous and is kept as the
tick's (after a lost frame it is).

A tick as the daemon runs it::

    master.sync()                       # drain stale frames, SYNC on every channel
    fb = master.collect(deadline_ns)    # TPDO1s of this SYNC -> fb.q, fb.v, fb.missing; enabled/fault
                                        # (TPDO3s -> fb.q_motor)
                                        # from the latest statusword; EMCYs -> fb.events
    tau = law(...)
    current = master.write(tau)         # RPDOs; the drives apply them at the next SYNC
"""

from __future__ import annotations

import threading

from ..bus_config import BusConfig
from ..framespec import FrameSpec
from . import frames as c
from . import load_frames
from . import rt_kernels as K
from .frame_decoding import RX_EMCY, RX_HEARTBEAT, RX_OWN, RX_SDO, RX_TPDO1, RX_TPDO2, RX_TPDO3, FrameDecoding
from .power_states import PowerStates
from .setup_session import SdoSetUp


class Cia402Master(PowerStates, SdoSetUp, FrameDecoding):
    """Master for CiA 402 drives in mode 10 (cyclic synchronous torque), one SYNC per channel."""

    # ------------------------------------------------------------------ bus load
    @classmethod
    def tick_frames(cls, bus_cfg: BusConfig, channel: str) -> list[FrameSpec]:
        return load_frames.tick_frames(bus_cfg, channel)

    @classmethod
    def event_frames(cls, bus_cfg: BusConfig, channel: str) -> list[tuple[FrameSpec, str]]:
        return load_frames.event_frames(bus_cfg, channel)

    # ------------------------------------------------------------------ life cycle
    def open(self) -> None:
        """[non-RT] Open the buses and build the receive tables (identifier -> what and which joint)."""
        # Compile (or load) the per-tick kernels before any timing starts: a first compile takes
        # seconds (tens in a slow guest), holding the interpreter while heartbeats go unanswered.
        K.warm_up()
        super().open()
        self._tables = {b: {} for b in self._bus_list}
        for b in self._bus_list:
            t = self._tables[b]
            for own in (c.NMT_ID, c.SYNC_ID, c.HEARTBEAT_BASE + self.cfg.master_node_id):
                t[own] = (RX_OWN, -1)
        self._drive_bus = []
        for j, d in enumerate(self.cfg.drives):
            b = self.buses[d.channel]
            self._drive_bus.append(b)
            n = d.node_id
            self._tables[b].update({
                c.TPDO1_BASE + n: (RX_TPDO1, j), c.TPDO2_BASE + n: (RX_TPDO2, j), c.EMCY_BASE + n: (RX_EMCY, j),
                **({c.TPDO3_BASE + n: (RX_TPDO3, j)} if self._dual else {}),
                c.HEARTBEAT_BASE + n: (RX_HEARTBEAT, j), c.SDO_TX_BASE + n: (RX_SDO, j),
                c.RPDO1_BASE + n: (RX_OWN, j), c.SDO_RX_BASE + n: (RX_OWN, j),
            })
        # Per bus, its drives' RPDO1s: sent as one batch where the bus can (one wake-up of the drives).
        self._rpdo_groups = [(b, [m for m, db in zip(self._rpdo, self._drive_bus) if db is b])
                             for b in self._bus_list]
        # The master's heartbeat from now on: start-up (SDO set-up, enable, brake release) can pause
        # between SYNCs for longer than the drives' consumer time.
        self._hb_quit.clear()
        self._hb_idle.set()
        self._hb_thread = threading.Thread(target=self._heartbeat_thread, name="stoftsmc-heartbeat", daemon=True)
        self._hb_thread.start()

    def close(self) -> None:
        """[non-RT] Stop the heartbeat thread, then as :meth:`DriveMasterBase.close`."""
        self._hb_quit.set()
        self._hb_idle.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=1.0)
            self._hb_thread = None
        super().close()

    def set_cyclic(self, on: bool) -> None:
        """[non-RT] In the cyclic loop sync() produces the heartbeat; outside it, the heartbeat thread."""
        if on:
            self._hb_idle.clear()
        else:
            self._hb_idle.set()

    def _goodbye(self) -> None:
        # Reset communication: drives drop back to their default (no heartbeat consumer), so a
        # clean exit does not end in a heartbeat-loss fault.
        self.heartbeats.stop()
        for j, _d in enumerate(self.cfg.drives):
            self._nmt(j, c.NmtCommand.RESET_COMMUNICATION)
