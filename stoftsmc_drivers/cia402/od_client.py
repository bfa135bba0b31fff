"""The master's SDO client for the drives' set-up: canopen's ``SdoClient`` on the master's own buses.

Set-up only (``configure()``), never the per-tick path. canopen's client blocks on a response
queue that its ``Network`` fills from a ``can.Notifier`` thread; here there is no ``Network``
and no notifier: one receive thread of ours drains the master's buses (its ``_poll``, so
heartbeats and EMCYs are decoded as in a tick) and hands each drive's SDO responses to that
drive's client, while one thread per drive runs the drive's writes, so the drives are set up
concurrently (one outstanding SDO per drive). Bus access is serialised by one lock. Every
thread has ended when :meth:`SetupSession.run` returns, before the real-time loop starts. They start
after the loop's real-time set-up, so each first leaves the loop's priority and CPU to it, as the
other helpers do (:func:`~stoftsmc_base.helper_sched.leave_realtime_to_loop`).
"""

from __future__ import annotations

import select
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from stoftsmc_base.errors import DriveError, StoftsmcError
from stoftsmc_base.helper_sched import leave_realtime_to_loop

from . import frames as c

_DRAIN_WAIT_S = 0.001      # s the receive thread waits for frames between drains (lock released)


class _Network:
    """What canopen's ``SdoClient`` calls on its network: ``send_message`` -> the master's bus."""

    def __init__(self, session: SetupSession, bus: can.BusABC):
        self.session, self.bus = session, bus

    def send_message(self, can_id: int, data: bytes | bytearray, remote: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False)
        with self.session.lock:
            self.session.master._send(self.bus, msg)


class SetupSession:
    """Run ``work(j, client)`` for every joint j concurrently; ``client`` is its canopen ``SdoClient``."""

    def __init__(self, master: Any, timeout_s: float, attempts: int) -> None:
        from canopen import ObjectDictionary
        from canopen.sdo.client import SdoClient

        self.master = master
        self.lock = threading.Lock()
        self.clients: list[Any] = []
        for j, d in enumerate(master.cfg.drives):
            cl: Any = SdoClient(c.SDO_RX_BASE + d.node_id, c.SDO_TX_BASE + d.node_id, ObjectDictionary())
            cl.network = _Network(self, master._drive_bus[j])
            cl.RESPONSE_TIMEOUT = timeout_s
            cl.MAX_RETRIES = attempts
            self.clients.append(cl)
        self._stop = threading.Event()

    def _receive(self) -> None:
        leave_realtime_to_loop()
        m, fds = self.master, self.master._fds
        while not self._stop.is_set():
            with self.lock:
                m._poll(0, until_done=False)
                for j, resp in enumerate(m._sdo_inbox):
                    if resp is not None:
                        m._sdo_inbox[j] = None
                        self.clients[j].on_response(self.clients[j].tx_cobid, resp, 0.0)
            if fds is not None:
                select.select(fds, (), (), _DRAIN_WAIT_S)
            else:
                time.sleep(50e-6)

    def run(self, work: Callable[[int, object], None]) -> None:
        """Every joint's ``work`` on its own thread; the first error (joint order) is raised after all end."""
        errors: dict[int, BaseException] = {}

        def one(j: int) -> None:
            try:
                leave_realtime_to_loop()
                work(j, self.clients[j])
            except BaseException as exc:
                errors[j] = exc

        rx = threading.Thread(target=self._receive, name="sdo-setup-rx", daemon=True)
        rx.start()
        workers = [threading.Thread(target=one, args=(j,), name=f"sdo-setup-{j}", daemon=True)
                   for j in range(len(self.clients))]
        try:
            for t in workers:
                t.start()
            for t in workers:
                t.join()
        finally:
            self._stop.set()
            rx.join()
        if errors:
            exc = errors[min(errors)]
            if isinstance(exc, StoftsmcError):
                raise exc
            raise DriveError(f"{self.master._where[min(errors)]}: set-up failed: {exc}") from exc
