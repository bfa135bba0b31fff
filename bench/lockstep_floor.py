"""The host's floor for two processes in lockstep at 1 kHz: the daemon's tick rules with no work in them.

Two processes on the built-in bus, shaped as ``stoftsmc run`` and ``stoftsmc simdrive``:

- the master, at SCHED_FIFO 50 with the PM QoS request held, wakes on the daemon's own
  :class:`stoftsmc_daemon.loop.Ticker`, sends a SYNC carrying the tick's number, takes the six
  answers that carry it until 0.6 ms after its wake-up (the daemon's feedback deadline), sends six
  setpoint frames in one batch and ends the tick by the Ticker's overrun rule (work past the next
  deadline skips ``ceil(lag / period)`` ticks);
- the echo, at SCHED_FIFO 40, answers each SYNC with six frames in one batch.

No law, no plant, no log, no parsing. A tick is lost as :mod:`stoftsmc_daemon.tick_report` counts it:
skipped, answered after the deadline (stale), or the first one run after an overrun. Whatever such a
pair loses is what any design of two processes in lockstep loses on this host before it does any
work; ``bench/loop_bench.py`` runs it beside a cyclictest, as it runs the daemon.

    python bench/lockstep_floor.py [--seconds 30]      (alone: no cyclictest beside it)

Asserts nothing. Needs root (CAP_SYS_NICE) for SCHED_FIFO; without it the figures are a normal process's.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

H_NS = 1_000_000
BUDGET_NS = 600_000        # the daemon's feedback deadline after wake-up: 0.6 h
ANSWERS = 6                # six drives answer each SYNC (two channels of three in the daemon's config)
SYNC_ID, ANSWER_ID, SETPOINT_ID = 0x080, 0x181, 0x201


@dataclass
class FloorRun:
    span: int                  # ticks from the first to the last, skipped ones included
    skipped: int
    stale: int                 # executed ticks whose six answers missed the deadline
    after_overrun: int         # executed ticks right after an overrun's skip
    lost: int                  # not on time, each tick once (a stale tick right after an overrun is one)
    exchange_us: np.ndarray    # per executed tick: wake-up to the sixth answer (the deadline if it missed)
    late_us: np.ndarray        # per executed tick: wake-up lateness

    @property
    def lost_share(self) -> float:
        return self.lost / self.span if self.span else float("nan")

    def line(self) -> str:
        return (f"lockstep floor: {self.lost} of {self.span} ticks lost ({self.lost_share * 100:.2f} %): "
                f"skipped {self.skipped}, stale {self.stale}, right after an overrun {self.after_overrun}")


def _echo(channels: tuple[str, str], ready) -> None:
    import can

    from stoftsmc_daemon.loop import setup_realtime

    setup_realtime(40, lock_memory=False)
    rx = can.Bus(interface="localcan", channel=channels[0])
    tx = can.Bus(interface="localcan", channel=channels[1])
    answers = [can.Message(arbitration_id=ANSWER_ID + i, data=bytearray(8), is_extended_id=False)
               for i in range(ANSWERS)]
    ready.send(True)
    while (m := rx.recv(2.0)) is not None:
        if m.arbitration_id == SYNC_ID:
            for a in answers:
                a.data[0] = m.data[0]
            tx.send_batch(answers)
    rx.shutdown()
    tx.shutdown()


def _master(channels: tuple[str, str], seconds: float, out, spin: bool) -> None:
    import can

    from stoftsmc_daemon.loop import Ticker, hold_cpu_latency, setup_realtime

    setup_realtime(50)
    qos_fd, _ = hold_cpu_latency(0)
    tx = can.Bus(interface="localcan", channel=channels[0])
    rx = can.Bus(interface="localcan", channel=channels[1])
    sync = can.Message(arbitration_id=SYNC_ID, data=bytearray(1), is_extended_id=False)
    setpoints = [can.Message(arbitration_id=SETPOINT_ID + i, data=bytearray(8), is_extended_id=False)
                 for i in range(ANSWERS)]
    n = int(seconds * 1000)
    ran = np.zeros(n + 1000, dtype=bool)
    stale = np.zeros_like(ran)
    after = np.zeros_like(ran)
    exchange = np.zeros(len(ran), dtype=np.int64)
    late = np.zeros(len(ran), dtype=np.int64)
    tk = Ticker(H_NS)
    tk.start(time.monotonic_ns() + 100 * H_NS)
    skipped_before = False
    while tk.k < n:
        late_ns = tk.wait()
        k = tk.k
        sync.data[0] = k & 0xFF
        tx.send(sync)
        due = tk.wake_ns + BUDGET_NS
        got = 0
        while got < ANSWERS:
            rest = due - time.monotonic_ns()
            if rest <= 0:
                break
            m = rx.recv(0.0 if spin else rest / 1e9)
            if m is None:
                if spin:
                    continue
                break
            if m.data[0] == k & 0xFF:      # an answer to an earlier SYNC, come late, is not this tick's
                got += 1
        exchange[k] = min(time.monotonic_ns(), due) - tk.wake_ns
        tx.send_batch(setpoints)
        ran[k], stale[k], after[k], late[k] = True, got < ANSWERS, skipped_before, late_ns
        skipped_before = tk.finish() > 0
    tx.shutdown()
    rx.shutdown()
    if qos_fd is not None:
        os.close(qos_fd)
    span = int(np.flatnonzero(ran)[-1]) + 1
    ran, stale, after = ran[:span], stale[:span], after[:span]
    skipped = int((~ran).sum())
    run = FloorRun(span=span, skipped=skipped, stale=int(stale.sum()), after_overrun=int(after.sum()),
                   lost=skipped + int((stale | after).sum()),
                   exchange_us=exchange[:span][ran] / 1e3, late_us=late[:span][ran] / 1e3)
    out.send(run)


def floor_run(seconds: float, spin: bool = False) -> FloorRun:
    """Run the pair for ``seconds`` s on fresh localcan channels and return what the master counted."""
    ctx = mp.get_context("fork")
    channels = (f"floor{os.getpid()}-a", f"floor{os.getpid()}-b")
    ready_r, ready_w = ctx.Pipe(duplex=False)
    out_r, out_w = ctx.Pipe(duplex=False)
    echo = ctx.Process(target=_echo, args=(channels, ready_w), daemon=True)
    echo.start()
    if not ready_r.poll(30):
        echo.kill()
        raise RuntimeError("lockstep floor: the echo process did not start within 30 s")
    ready_r.recv()
    master = ctx.Process(target=_master, args=(channels, seconds, out_w, spin))
    master.start()
    try:
        if not out_r.poll(seconds + 60):
            raise RuntimeError(f"lockstep floor: the master sent no result within {seconds + 60:g} s")
        return out_r.recv()
    finally:
        master.join(10)
        echo.join(10)          # its recv times out 2 s after the last SYNC
        for p in (master, echo):
            if p.is_alive():
                p.kill()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="length of the run (default 30)")
    ap.add_argument("--spin", action="store_true",
                    help="the master polls for the answers instead of sleeping in recv (one wake-up fewer per tick)")
    args = ap.parse_args()
    run = floor_run(args.seconds, spin=args.spin)
    print(run.line())
    for name, x in (("exchange (wake-up to the sixth answer)", run.exchange_us), ("wake-up lateness", run.late_us)):
        p = np.percentile(x, (50, 99, 99.9, 100))
        print(f"{name}, us: median {p[0]:.0f}, p99 {p[1]:.0f}, p99.9 {p[2]:.0f}, max {p[3]:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
