"""Live telemetry in Foxglove: a Foxglove WebSocket server (``foxglove-sdk``, extra ``telemetry``), off by default.

``telemetry.foxglove: {host: 127.0.0.1, port: 8765, rate_hz: 50}`` turns it on. A thread of its
own copies the last finished tick's record (the sequence lock of :class:`.port.view.LoopView`:
the loop writes two ints per tick and nothing else for it) at ``rate_hz`` and publishes it on
``/joint_states`` and ``/stoftsmc/cycle``; the daemon's events go out on ``/stoftsmc/events``
and ``/rosout`` as they are logged. Same topics and CDR schemas as the log, so
``layouts/foxglove.json`` works live. The tick pays nothing: no call into the server from the loop.

The publishing thread runs at ``realtime.helper_priority`` below the loop (:mod:`stoftsmc_base.helper_sched`)
and caps its CPU share (:class:`~stoftsmc_base.duty.DutyCap`: what it costs grows with the viewers). The
server's own threads (its runtime's, no Python in them) stay at normal policy: their work is the clients'.
"""

from __future__ import annotations

import logging
import threading
import time

from stoftsmc_base.config_schema import NonEmptyStr, Number, Section
from stoftsmc_base.duty import DutyCap
from stoftsmc_base.helper_sched import leave_realtime_to_loop
from stoftsmc_base.threads import leave_signals_to_main

from .log import codec
from .log.ros2 import SCHEMAS, joint_state_msg, log_msg, string_msg
from .log.schema import CYCLE_SCHEMA_NAME, TOPIC_CYCLE, TOPIC_EVENTS, TOPIC_JOINTS, TOPIC_ROSOUT, ros2msg_definition

log = logging.getLogger(__name__)


class FoxgloveSection(Section):
    host: NonEmptyStr = "127.0.0.1"                  # listen address (keep it local; no authentication)
    port: Number(0, 65535, integer=True) = 8765      # 0: any free port
    rate_hz: Number(0, 1000, lo_open=True) = 50      # /joint_states and /stoftsmc/cycle per second


class TelemetrySection(Section):
    foxglove: FoxgloveSection | None = None          # None: no live server


class Foxglove:
    """The live server. ``view``: a LoopView (record + begin/end); ``names``: the URDF's joint names."""

    def __init__(self, section: FoxgloveSection, view, names: list[str], origin_ns: int | None = None):
        try:
            import foxglove
        except ImportError:
            from stoftsmc_base.errors import InputError
            raise InputError("telemetry.foxglove: needs the foxglove-sdk package (pip install 'stoftsmc[telemetry]')") \
                from None
        self.view, self.names, self.period = view, list(names), 1.0 / float(section.rate_hz)
        self.origin = time.time_ns() if origin_ns is None else origin_ns
        self.ctx = foxglove.Context()
        self.server = _start_normal(lambda: foxglove.start_server(host=section.host, port=int(section.port),
                                                                  context=self.ctx, name="stoftsmc"))

        def channel(topic: str, schema: str, text: str):
            return foxglove.Channel(topic, schema=foxglove.Schema(name=schema, encoding="ros2msg", data=text.encode()),
                                    message_encoding="cdr", context=self.ctx)
        self.joints = channel(TOPIC_JOINTS, "sensor_msgs/msg/JointState", SCHEMAS["sensor_msgs/msg/JointState"])
        self.cycle = channel(TOPIC_CYCLE, CYCLE_SCHEMA_NAME, ros2msg_definition())
        self.events = channel(TOPIC_EVENTS, "std_msgs/msg/String", SCHEMAS["std_msgs/msg/String"])
        self.rosout = channel(TOPIC_ROSOUT, "rcl_interfaces/msg/Log", SCHEMAS["rcl_interfaces/msg/Log"])
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stoftsmc-foxglove", daemon=True)
        self.published = 0
        self.duty = DutyCap(sleep=self._stop.wait)          # close() ends a throttled sleep

    @property
    def port(self) -> int:
        return int(self.server.port)

    def start(self) -> Foxglove:
        self._thread.start()
        return self

    def _run(self) -> None:
        leave_signals_to_main()
        leave_realtime_to_loop()
        last = -1
        nxt = time.monotonic()
        while not self._stop.is_set():
            nxt += self.period
            self._stop.wait(max(0.0, nxt - time.monotonic()))
            rec = self.view.record_copy()
            if rec is None or int(rec["tick"][0]) == last:
                continue
            last = int(rec["tick"][0])
            r = rec[0]
            stamp = self.origin + round(float(r["t"]) * 1e9)
            try:
                self.joints.log(joint_state_msg(self.names, stamp, r["q"], r["v"], r["tau"]), log_time=stamp)
                self.cycle.log(codec.encode_cycles(rec)[0], log_time=stamp)
                self.published += 1
            except Exception as exc:        # a viewer's trouble must not end the run
                log.warning("stoftsmc run: warning: foxglove: %s", exc)
            self.duty.check()

    def event(self, ev: dict) -> None:
        """One logged event, as the log writes it (``/stoftsmc/events`` JSON text, ``/rosout``)."""
        stamp = self.origin + round(float(ev.get("t") or 0.0) * 1e9)
        try:
            self.events.log(string_msg(codec.json_dumps(ev).decode()), log_time=stamp)
            self.rosout.log(log_msg(ev, stamp), log_time=stamp)
        except Exception as exc:
            log.warning("stoftsmc run: warning: foxglove: %s", exc)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self.server.stop()


def _start_normal(start):
    """``start()`` in a thread of normal policy off the loop's CPU: the server's own threads (its runtime's)
    inherit that, not the loop's SCHED_FIFO priority and CPU (the daemon's main thread is the loop), nor
    the helpers' (they run no Python, and nothing caps what the viewers make them do)."""
    out: dict = {}

    def run():
        leave_realtime_to_loop(0)
        try:
            out["server"] = start()
        except BaseException as exc:     # raised in the caller's thread below
            out["error"] = exc
    t = threading.Thread(target=run, name="stoftsmc-foxglove-start", daemon=True)
    t.start()
    t.join()
    if "error" in out:
        raise out["error"]
    return out["server"]


def tee_events(logger, fox: Foxglove) -> None:
    """[start-up] Every ``logger.event`` from now on is also published live."""
    original = logger.event

    def event(level, kind, reason, tick=None, *, t=None, data=None):
        ok = original(level, kind, reason, tick, t=t, data=data)
        rec_t = float(logger.record["t"][0])
        ev = {"tick": int(logger.record["tick"][0]) if tick is None else int(tick),
              "t": rec_t if t is None else float(t), "level": level, "kind": str(kind), "reason": str(reason)}
        if data:
            ev["data"] = data
        fox.event(ev)
        return ok
    logger.event = event

