"""Benchmark: the command port beside a 1 kHz loop, side by side in one run (prints figures, asserts nothing).

In this process: the loop in the main thread at h (SCHED_FIFO 50 where allowed, absolute-deadline
Ticker, as the daemon) that samples the port's LiveReference and steps the configured law (the
tick's own work, measured per tick), the port's server thread on a Unix socket and the live
view's. Phases of ``--seconds`` each:

1. ``quiet``: no client;
2. ``clients``: in other processes, a 50 Hz ``subscribe`` client, a 100 Hz ``stream`` client
   (operator, small setpoints around the pose), a ``state`` poller timing its round trips, and a
   Foxglove WebSocket client on the live view (50 Hz, when the extra ``telemetry`` is installed).

With ``--rounds N`` the two phases alternate N times (quiet, clients, quiet, clients...), so a
change in the machine's other load during the run falls on both. Printed: the state round trip
(median / p99), the ticks from a ``move_to`` request to its first tick, and per phase and round
the tick's own work (median / p99) and the ticks on time (work ended before the next deadline),
then both phases pooled. The machine may be shared: compare the phases of one run, not runs.
The bench runs as the daemon does: the collector frozen and off, PM QoS 0 µs.

Where a slower tick comes from, per phase, with ``--why``: the loop thread's CPU time over the
same work (equal to the work: it ran, slower; less: it was off the CPU) and the share of ticks
whose work held a context switch of the loop thread (a wait for the GIL is a voluntary one), and
the loop's wake-up after its deadline (the kernel's wake-up and the wait for the GIL after it). ``--spin`` adds a
control phase with no client and one process spinning beside the loop; ``--probe`` times a fixed
pure-Python probe after each tick's work (work / probe: the tick's cost in units of the CPU's
speed at that moment); ``--cpu N`` pins the loop to CPU N and everything else off it, as the unit.
The helper threads run as the daemon's (``realtime.helper_priority`` of the config, SCHED_FIFO below the
loop; ``--helper-priority 0``: normal policy, as before it); per phase the port thread's CPU share is
printed, and how often its duty cap made it sleep; ``--flood N`` adds N clients that never pause.

    python bench/port_bench.py [--config config/ur5.yaml] [--seconds 5] [--rounds 1]
                               [--why] [--spin] [--probe] [--cpu N] [--helper-priority P] [--flood N]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLIENT = r"""
import sys, time, json
import numpy as np
from stoftsmc_daemon.port.client import Client
role, path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
c = None if role == "foxglove" else Client(path)
end = time.monotonic() + seconds
if role == "subscribe":
    c.call("subscribe", rate_hz=50)
    n = 0
    while time.monotonic() < end:
        c.next_notification(); n += 1
    print(json.dumps({"notifications": n}))
elif role == "stream":
    from stoftsmc_daemon.port.client import RemoteError
    q0 = np.array(c.call("state")["q_ref"]); n = 0; i = 0; refused = 0
    while time.monotonic() < end:
        i += 1
        try:
            c.call("stream", q=(q0 + 0.01 * np.sin(0.05 * i)).tolist()); n += 1
        except RemoteError:
            refused += 1
        time.sleep(0.01)
    c.call("release")
    print(json.dumps({"setpoints": n, "refused": refused}))
elif role == "foxglove":
    import asyncio, websockets
    async def main():
        async with websockets.connect(path, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
            chans = {}
            while "/joint_states" not in chans:
                m = json.loads(await ws.recv())
                if m.get("op") == "advertise":
                    chans.update({c["topic"]: c["id"] for c in m["channels"]})
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": chans[t]}
                          for i, t in enumerate(("/joint_states", "/stoftsmc/cycle"))]}))
            n = 0
            while time.monotonic() < end:
                try:
                    msg = await asyncio.wait_for(ws.recv(), 1.0)
                except asyncio.TimeoutError:
                    continue
                n += isinstance(msg, bytes)
            return n
    print(json.dumps({"foxglove_messages": asyncio.run(main())}))
elif role.startswith("flood"):       # 64 state requests pipelined at a time, never pausing
    batch = b"".join(b'{"jsonrpc":"2.0","id":%d,"method":"state"}\n' % i for i in range(64))
    n = 0
    while time.monotonic() < end:
        c.sock.sendall(batch)
        for _ in range(64):
            c.read_message()
        n += 64
    print(json.dumps({role: n}))
else:
    rt = []
    while time.monotonic() < end:
        t0 = time.perf_counter_ns(); c.call("state"); rt.append(time.perf_counter_ns() - t0)
        time.sleep(0.002)
    rt = np.array(rt) / 1000.0
    time.sleep(1.0)                      # the streamer has released the lease
    q = np.array(c.call("state")["q_ref"])
    ticks = []
    for k in range(1, 21):
        try:
            ticks.append(c.call("move_to", q=(q + 0.001 * k).tolist())["ticks_to_start"])
        except Exception as exc:
            ticks.append(str(exc)[:40])
    print(json.dumps({"rt_us": [round(x, 1) for x in rt.tolist()], "move_to_ticks": ticks}))
"""

SPIN = "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "config/ur5.yaml"))
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--switch-interval", type=float, default=None, metavar="S",
                    help="sys.setswitchinterval while the port runs (default: the daemon's, port.attach)")
    ap.add_argument("--rounds", type=int, default=1, help="quiet / clients pairs, alternating (default 1)")
    ap.add_argument("--cpu-latency-us", type=int, default=0, metavar="US",
                    help="PM QoS request while the bench runs, as `stoftsmc run --cpu-latency-us` "
                         "(default %(default)s as the daemon's; -1 = none)")
    ap.add_argument("--cpu", type=int, default=None, metavar="N",
                    help="as the shipped unit (CPUAffinity= the others, run --cpu N): the process, its helper "
                         "threads and the clients on the other CPUs, the loop alone pinned to CPU N")
    ap.add_argument("--flood", type=int, default=0, metavar="N",
                    help="N more clients in the clients phase, each pipelining 64 state requests at a time "
                         "without a pause (a flood: what the port thread's duty cap bounds)")
    ap.add_argument("--spin", action="store_true",
                    help="a third phase per round: no client, one process spinning in Python for the phase "
                         "(on the other CPUs with --cpu): what any busy neighbour costs the tick, port or not")
    ap.add_argument("--why", action="store_true",
                    help="also the loop thread's CPU time over each tick's work and its context switches there "
                         "(two syscalls and a getrusage around the work: they slow the work itself, ~+60 %% here)")
    ap.add_argument("--probe", action="store_true",
                    help="after each tick's work, time a fixed pure-Python probe (sum(range(300)), caches warm): "
                         "the CPU's speed at that moment; work / probe cancels what slows every instruction "
                         "(the host, the other vCPU) and keeps what is the tick's own (cold caches)")
    ap.add_argument("--helper-priority", type=int, default=None, metavar="P",
                    help="the port's and the live view's publishing threads at SCHED_FIFO P below the loop's 50, "
                         "as the daemon's realtime.helper_priority (default: the config's); 0: normal policy")
    args = ap.parse_args()

    from stoftsmc_base.helper_sched import leave_realtime_to_loop
    from stoftsmc_daemon.config import load_config
    from stoftsmc_daemon.control.controller import Controller
    from stoftsmc_daemon.log.schema import record_view_dtype, ring_dtype
    from stoftsmc_daemon.loop import Ticker, freeze_gc, hold_cpu_latency, setup_realtime
    from stoftsmc_daemon.model import RobotModel
    from stoftsmc_daemon.port.attach import SWITCH_INTERVAL_S
    from stoftsmc_daemon.port.handover import LiveReference
    from stoftsmc_daemon.port.lease import Lease
    from stoftsmc_daemon.port.methods import Methods
    from stoftsmc_daemon.port.planner import Planner
    from stoftsmc_daemon.port.server import Server, listen_socket
    from stoftsmc_daemon.port.view import LoopView
    from stoftsmc_daemon.reference.kinds import Hold
    from stoftsmc_daemon.safety import Cause, State

    cfg = load_config(args.config)
    h = cfg.h
    model = RobotModel.of_robot(cfg.robot)
    ctrl = Controller.from_config(cfg, model)
    q0 = np.array([0.0, -1.2, 1.4, -1.6, -1.57, 0.0])
    ctrl.reset(q0)
    rec = np.zeros(1, record_view_dtype(ring_dtype(0)))

    class _Safety:
        state, cause, reason = State.RUN, Cause.NONE, ""

    view = LoopView(rec, _Safety(), ctrl.law_name, cfg.controller.gains, lambda *a, **k: None)
    ref = LiveReference(Hold(q0), h)
    c = cfg.control
    pl = Planner(model.lower, model.upper, c.max_velocity, c.max_acceleration, c.max_jerk, model.joint_names, h)
    methods = Methods(view, ref, pl, Lease(frozenset({os.geteuid()}), frozenset()),
                      stream_timeout_s=c.stream_timeout_ms / 1000, on_disconnect="hold", gain_sets=list(cfg.gain_sets))
    z = np.zeros(6)
    pl.move_to((q0, z, z), q0)
    pl.stream((q0, z, z), q0, z, 0.1)
    path = os.path.join(tempfile.mkdtemp(), "bench.sock")
    listener, unlink = listen_socket(path)
    srv = Server(listener, methods, lambda *a: None, unlink=unlink)
    # as the daemon: its main thread is the loop, made real-time before the live view and the port
    # start (their threads go below it, off its CPU: leave_realtime_to_loop)
    loop_cpus = None
    if args.cpu is not None:
        others = os.sched_getaffinity(0) - {args.cpu}
        if not others:
            sys.exit(f"--cpu {args.cpu}: no other CPU left for the port and the clients")
        os.sched_setaffinity(0, others)          # the unit's CPUAffinity=: what the helpers go back to
        loop_cpus = {args.cpu}
    helper_priority = cfg.realtime.helper_priority if args.helper_priority is None else args.helper_priority
    for w in setup_realtime(50, loop_cpus, False, helper_priority=helper_priority):
        print(f"warning: {w}", file=sys.stderr)
    fox = None
    try:
        from stoftsmc_daemon.telemetry import Foxglove, FoxgloveSection
        fox = Foxglove(FoxgloveSection(port=0, rate_hz=50), view, model.joint_names).start()
    except Exception as exc:             # the extra is missing: bench without it
        print(f"note: no Foxglove server ({exc})", file=sys.stderr)
    switch = SWITCH_INTERVAL_S if args.switch_interval is None else args.switch_interval
    sys.setswitchinterval(switch)
    srv.start()
    port_clock = time.pthread_getcpuclockid(srv.thread.ident)
    port_cpu: dict[str, list[float]] = {}        # phase -> the port thread's CPU share in each round

    def port_share(kind: str, c0: int, t0: int) -> None:
        port_cpu.setdefault(kind, []).append((time.clock_gettime_ns(port_clock) - c0) / (time.monotonic_ns() - t0))

    def marks_now() -> tuple[int, int]:
        return time.clock_gettime_ns(port_clock), time.monotonic_ns()

    n_max = int(args.rounds * ((3 if args.spin else 2) * args.seconds + 5) / h) + 1000
    work = np.zeros(n_max, dtype=np.int64)
    oncpu = np.zeros(n_max, dtype=np.int64)      # the loop thread's CPU time over the same work
    switched = np.zeros(n_max, dtype=np.int8)    # context switches of the loop thread inside the work
    probe = np.zeros(n_max, dtype=np.int64)
    late = np.zeros(n_max, dtype=np.int64)       # the loop's wake-up after its deadline, the GIL's wait included
    probe_range = range(300)
    on_time = np.zeros(n_max, dtype=bool)
    marks: dict[str, int] = {}
    phases: list[tuple[str, int, int]] = []      # (quiet | clients, first tick index, end index)
    stop = threading.Event()
    qr, vr, ar = np.zeros(6), np.zeros(6), np.zeros(6)
    v0 = np.zeros(6)

    def loop():
        tk = Ticker(round(h * 1e9))
        tk.start()
        i = 0
        clock = time.monotonic_ns
        cpu = time.thread_time_ns
        ru, me = resource.getrusage, resource.RUSAGE_THREAD
        why = args.why
        while not stop.is_set() and i < n_max:
            tk.wait()
            k = tk.k
            if why:
                u = ru(me)
                s0 = u.ru_nvcsw + u.ru_nivcsw
                c0 = cpu()
            view.begin = k
            t0 = clock()
            ref.sample(k * h, qr, vr, ar)
            ctrl.step(qr, v0, qr, vr, ar)
            r = rec[0]
            r["tick"], r["t"], r["q"], r["q_ref"], r["v_ref"], r["a_ref"] = k, k * h, qr, qr, vr, ar
            t1 = clock()
            view.end = k
            if why:
                c1 = cpu()
                u = ru(me)
                switched[i] = u.ru_nvcsw + u.ru_nivcsw - s0
                oncpu[i] = c1 - c0
            work[i] = t1 - t0
            late[i] = tk.late_ns
            if args.probe:
                p0 = clock()
                sum(probe_range)
                probe[i] = clock() - p0
            on_time[i] = t1 < tk.deadline_ns + tk.period_ns
            i += 1
            tk.finish()
        marks["end"] = i

    # as the daemon runs: collector frozen and off (a collection triggered by the port's allocations
    # runs in whichever thread allocates, GIL held), idle CPUs kept out of halt (a halted vCPU takes
    # tens of us to wake, for the loop and for each request)
    freeze_gc()
    pm_fd = None
    if args.cpu_latency_us >= 0:
        pm_fd, w = hold_cpu_latency(args.cpu_latency_us)
        if w:
            print(f"warning: {w}", file=sys.stderr)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    roles = {"subscribe": path, "stream": path, "state": path}
    if fox is not None:
        roles["foxglove"] = f"ws://127.0.0.1:{fox.port}"
    roles.update({f"flood{i}": path for i in range(args.flood)})
    rounds: list[dict[str, str]] = []

    def drive():
        """The phases, in a thread of normal policy (the clients it starts inherit it)."""
        leave_realtime_to_loop(0)
        try:
            time.sleep(0.5)
            for _ in range(args.rounds):
                a, m = int(np.count_nonzero(work)), marks_now()
                time.sleep(args.seconds)
                phases.append(("quiet", a, int(np.count_nonzero(work))))
                port_share("quiet", *m)
                procs = {role: subprocess.Popen([sys.executable, "-c", CLIENT, role, where, str(args.seconds)],
                                                env=env, stdout=subprocess.PIPE, text=True)
                         for role, where in roles.items()}
                time.sleep(1.0)                  # the clients' imports
                a, m = int(np.count_nonzero(work)), marks_now()
                rounds.append({role: p.communicate()[0] for role, p in procs.items()})
                phases.append(("clients", a, int(np.count_nonzero(work))))
                port_share("clients", *m)
                if args.spin:
                    p = subprocess.Popen([sys.executable, "-c", SPIN, str(args.seconds + 1.0)])
                    time.sleep(1.0)
                    a, m = int(np.count_nonzero(work)), marks_now()
                    p.wait()
                    phases.append(("spin", a, int(np.count_nonzero(work))))
                    port_share("spin", *m)
        finally:
            stop.set()

    threading.Thread(target=drive, daemon=True).start()
    loop()
    throttled = srv.duty.throttled
    tid = srv.thread.native_id
    policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK, os.sched_getparam(tid).sched_priority
    srv.close()
    if fox is not None:
        fox.close()
    if pm_fd is not None:
        os.close(pm_fd)

    import json
    sts = [json.loads(o["state"].strip().splitlines()[-1]) for o in rounds]
    rt = np.concatenate([np.array(x["rt_us"]) for x in sts])
    print(f"command port bench: h = {h * 1e3:g} ms, law {ctrl.law_name}, {args.seconds:g} s per phase, "
          f"switch interval {switch * 1e6:g} us, PM QoS "
          f"{'none' if pm_fd is None else f'{args.cpu_latency_us} us'} "
          f"(python {sys.version.split()[0]}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f})")
    print(f"state round trip: median {np.median(rt):.0f} us, p99 {np.percentile(rt, 99):.0f} us over {len(rt)} "
          f"calls (goal: 200 / 1000); per round: "
          + ", ".join(f"{np.median(x['rt_us']):.0f} / {np.percentile(x['rt_us'], 99):.0f}" for x in sts))
    for x in sts:
        print(f"move_to request to its first tick: {x['move_to_ticks']} ticks (goal <= 2 after the tick read)")
    for o in rounds:
        print(f"clients: {' '.join(v.strip() for r, v in o.items() if r != 'state')}")
    print(f"the port thread at {f'SCHED_FIFO {policy[1]}' if policy[0] == os.SCHED_FIFO else 'normal policy'} "
          f"(realtime.helper_priority {helper_priority}); its CPU share per round: "
          + "; ".join(f"{k} " + " / ".join(f"{100 * x:.2f} %" for x in v) for k, v in port_cpu.items())
          + f"; its duty cap ({100 * srv.duty.share:g} % of {srv.duty.window_ns / 1e6:g} ms) made it sleep "
            f"{throttled} times")
    print("\nper-tick reference sample, this process, 20000 calls each (us, median / p99):")
    from stoftsmc_daemon.reference.kinds import TimedWaypoints
    qa, va, aa = np.zeros(6), np.zeros(6), np.zeros(6)
    live_idle = LiveReference(Hold(q0), h)
    live_move = LiveReference(Hold(q0), h)
    live_move.active = pl.move_to((q0, z, z), q0 + 0.5).started(1, 0, h)
    live_follow = LiveReference(Hold(q0), h)
    pts = [{"t": 2.0 * (i + 1), "q": q0 + 0.05 * ((-1) ** i)} for i in range(50)] + [{"t": 102.0, "q": q0}]
    live_follow.active = pl.follow((q0, z, z), pts).started(2, 0, h)
    for name, r in (("Hold (no port)", Hold(q0)),
                    ("TimedWaypoints, 51 points (no port)", TimedWaypoints(q0, [p["t"] for p in pts],
                                                                           [p["q"] for p in pts])),
                    ("LiveReference, initial hold", live_idle), ("LiveReference, move_to in force", live_move),
                    ("LiveReference, follow of 51 points", live_follow)):
        tt = np.empty(20000)
        for i in range(20000):
            t0 = time.perf_counter_ns()
            r.sample(i * h, qa, va, aa)
            tt[i] = time.perf_counter_ns() - t0
        print(f"  {name:40s} {np.median(tt) / 1000:6.2f} / {np.percentile(tt, 99) / 1000:6.2f}")
    print()
    print("| phase | round | ticks | tick's own work median us | p99 us | ticks on time % |"
          + (" on CPU median us | p99 us | switched out mid-work % | wake late median us | p99 us |"
             if args.why else "")
          + (" probe median us | work / probe |" if args.probe else ""))
    print("|---|---:|---:|---:|---:|---:|" + ("---:|---:|---:|---:|---:|" if args.why else "")
          + ("---:|---:|" if args.probe else ""))
    busy = ("50 Hz subscriber + 100 Hz stream + state poller" + (" + Foxglove client" if fox is not None else "")
            + (f" + {args.flood} flooding" if args.flood else ""))
    for kind in ("quiet", "clients", "spin"):
        sel = [(a, b) for name, a, b in phases if name == kind]
        rows = [(str(r + 1), slice(a, b)) for r, (a, b) in enumerate(sel)]
        if len(sel) > 1:
            rows.append(("all", np.r_[tuple(slice(a, b) for a, b in sel)]))
        for label, ix in rows:
            w, oc = work[ix] / 1000.0, oncpu[ix] / 1000.0
            print(f"| {busy if kind == 'clients' else kind} | {label} | {len(w)} | {np.median(w):.1f} | "
                  f"{np.percentile(w, 99):.1f} | {100 * on_time[ix].mean():.2f} |"
                  + (f" {np.median(oc):.1f} | {np.percentile(oc, 99):.1f} | {100 * (switched[ix] > 0).mean():.2f} |"
                     f" {np.median(late[ix]) / 1000:.1f} | {np.percentile(late[ix], 99) / 1000:.1f} |"
                     if args.why else "")
                  + (f" {np.median(probe[ix]) / 1000:.2f} | {np.median(work[ix] / probe[ix]):.2f} |" if args.probe
                     else ""))


if __name__ == "__main__":
    main()
