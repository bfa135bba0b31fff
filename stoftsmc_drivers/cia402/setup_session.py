"""The drives' set-up [non-RT]: NMT, device-type check, the SDO write plan, NMT start."""

from __future__ import annotations

import time
from typing import Any

import can

from stoftsmc_base.errors import DriveError

from . import frames as c
from . import sdo
from .heartbeat_producer import HeartbeatProducer
from .master_state import NOT_OWED
from .sdo_setup import ObjectWrite, SdoWrite, cia402_options, setup_writes, vendor_writes
from .sync_counter import sync_writes

_SDO_ATTEMPTS = 3          # a drive still booting (or a slow QEMU guest) may miss the first request


class SdoSetUp(HeartbeatProducer):
    def _nmt(self, j: int, cmd: c.NmtCommand) -> None:
        d = self.cfg.drives[j]
        self._send(self._drive_bus[j], can.Message(arbitration_id=c.NMT_ID, data=c.NMT.pack(cmd, d.node_id),
                                                   is_extended_id=False))

    def configure(self) -> None:
        """[non-RT] NMT pre-operational, check 0x1000, write :func:`vendor_writes` then
        :func:`setup_writes` (canopen's SDO client, :mod:`stoftsmc_drivers.cia402.od_client`), NMT start.

        All drives are configured concurrently (one outstanding SDO per drive). Raises
        ConfigError for a vendor write the drive's EDS/DCF refuses (before any frame), else
        DriveError naming the joint, node, object and abort code.
        """
        from .od_client import SetupSession

        self._need_open()
        sync = sync_writes(self.h, cia402_options(self.cfg).sync_window_ms)   # 0x1006/0x1019/0x1007, CiA 301 order
        plans: list[list[SdoWrite | ObjectWrite]] = [[*vendor_writes(d, self.cfg), *setup_writes(d, self.cfg), *sync]
                                                     for d in self.cfg.drives]
        for j in range(self.n):
            self._sw_seen[j] = False    # re-mapped below; each drive sends TPDO2 on NMT start
            # no SYNC before set-up is owed after it
            self._owed1[j] = self._owed3[j] = NOT_OWED
            self._hold1[j] = self._hold3[j] = False
        for j in range(self.n):
            self._nmt(j, c.NmtCommand.PRE_OPERATIONAL)
        SetupSession(self, self.cfg.sdo_timeout, _SDO_ATTEMPTS).run(lambda j, client: self._set_up(j, client, plans[j]))
        self.sync_counter = 0          # the counter restarts at 1 with the first SYNC after set-up
        for j in range(self.n):
            self._nmt(j, c.NmtCommand.START)
        self.heartbeats.start(time.monotonic_ns())   # the master's consumer times each drive from NMT start
        # A drive's consumer watches from the first heartbeat it receives: send one now, not up to a
        # producer time later (a start-up that then stops would never be noticed by the drives).
        with self._hb_lock:
            self._hb_next_ns = 0
        self._heartbeat_if_due(time.monotonic_ns())

    def _set_up(self, j: int, client: Any, plan: list[SdoWrite | ObjectWrite]) -> None:
        """One drive's set-up on its own thread: device type, then every write of ``plan`` in order."""
        from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

        what = "read of 0x1000 device type"
        try:
            raw = client.upload(c.OD_DEVICE_TYPE, 0)
            dtype = int.from_bytes(raw.ljust(4, b"\0")[:4], "little")
            if dtype & 0xFFFF != c.PROFILE_402:
                raise DriveError(f"{self._where[j]}: device type 0x{dtype:08X} is not a CiA 402 drive "
                                 f"(expected profile 0x0192 in 0x1000)")
            for w in plan:
                what = f"write {w}"
                client.download(w.index, w.sub, w.data)
        except SdoAbortedError as exc:
            raise DriveError(f"{self._where[j]}: {what} refused: {sdo.abort_text(exc.code)}") from None
        except SdoCommunicationError as exc:
            raise DriveError(f"{self._where[j]}: no SDO response to {what} within "
                             f"{_SDO_ATTEMPTS} x {self.cfg.sdo_timeout:g} s ({exc})") from None
