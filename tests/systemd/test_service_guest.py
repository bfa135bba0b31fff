"""The daemon as a real systemd service: a QEMU guest with systemd as PID 1 and vcan0/vcan1.

One guest boot per session (``scripts/systemd-guest/run.sh``, root built once by
``scripts/systemd-guest/setup.sh``) runs ``tests/systemd/scenario.sh``: ``stoftsmc install-systemd``
writes the unit and the networkd files (which create vcan0/vcan1), ``simdrive`` runs as a transient
unit, and stoftsmc.service goes through a controlled stop, a watchdog kill of a SIGSTOPped loop and an
EMCY fault; then two arms (``install-systemd --instance a`` and ``b``) with command ports are started by
socket activation, answer at once, refuse a non-operator and shut down over the socket. The tests
below assert on the facts it recorded and on the decoded JSON-RPC replies (``port-*.jsonl``, written
by tests/systemd/port_client.py). Python in the TCG guest is ~10x slower
than on the host, so the tick is long (GUEST_H); Case I's reference is replaced by a hold, which is
what the shipped unit does (no reference named); the tick and thresholds are in GUEST_CONFIG. The
guest's only unit change is a drop-in with TimeoutStartSec=900s and WatchdogSec=5s; every hardening
setting is as installed.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from tests.helpers.daemon_run import SLOW_GUEST_HOLD, daemon_config

pytestmark = pytest.mark.systemd

REPO = Path(__file__).resolve().parents[2]
RUNNER = REPO / "scripts" / "systemd-guest" / "run.sh"
ROOT = Path(os.environ.get("STOFTSMC_SYSTEMD_ROOT", REPO / ".cache" / "systemd-root"))
HEARTBEAT_EMCY = 0x8130
# h = 80 ms: the simulated arm has no brakes, and the first tick after enable acts with zero torque,
# so at h = 100 ms the shoulder fell to 3.4 rad/s in that one tick (over the 3.15 rad/s limit; seen
# in this guest); at 50 ms the loaded guest's compute (44-64 ms median) overran, skipped ticks and
# the hold diverged within 30 ticks (seen twice). Measured under load (another TCG guest on the same 2 cores): wake-up to
# setpoints sent 94 ms median, so ticks overrun and are skipped (the lockstep plant waits for SYNC),
# and the master's heartbeat once paused > 300 ms between enable and the first tick. Hence fault
# thresholds a slow guest does not trip; none of the assertions depends on them.
GUEST_H = 0.08
GUEST_CONFIG = {
    **SLOW_GUEST_HOLD,                        # PD + gravity on soft gains, exact model (tests/test_daemon_e2e.py)
    "cases.I.reference": {"kind": "hold"},    # what the shipped unit does: no reference named
    "safety.overrun_ticks": 100000,
    "safety.feedback_missing_ticks": 30,
    "bus.heartbeat_consumer_ms": 2000,        # drives fault 2 s after the master falls silent
    # Under load the skipped ticks made the hold oscillate into the 3.15 rad/s limit by tick 13 (seen
    # here, with an equivalent-control law); this test is about the service's life cycle: a wide speed limit.
    "robot.velocity_limit": [20.0] * 6,
}
NODES = {(ch, n) for ch in ("vcan0", "vcan1") for n in (1, 2, 3)}
# Run D: two daemons and two simulated drives share the guest's 2 CPUs; h = 100 ms (the most a
# config may name) leaves each tick room. Held this way on the host: max |e1| < 0.01 rad.
PORT_H = 0.1
NOT_PERMITTED = -32002


@pytest.fixture(scope="module")
def guest(tmp_path_factory):
    if not (ROOT / "root" / ".complete").exists():
        pytest.fail(f"no systemd guest root in {ROOT}: run as root `bash scripts/systemd-guest/setup.sh`",
                    pytrace=False)
    out = tmp_path_factory.mktemp("systemd-guest")
    out.chmod(0o777)
    cfg = daemon_config(out, h=GUEST_H, interface="socketcan", channels=("vcan0", "vcan1"), name="config.yaml",
                        **GUEST_CONFIG)
    assert cfg == out / "config.yaml"
    for name, links in (("a.yaml", ("vcan0", "vcan1")), ("b.yaml", ("vcan2", "vcan3"))):   # run D's two arms
        daemon_config(out, h=PORT_H, interface="socketcan", channels=links, name=name, **GUEST_CONFIG,
                      **{"control.operators": ["uid:0", "group:armops"],
                         # SDO answers from a simulated drive beside another arm's pair: 0.5 s timed out (seen)
                         "bus.sdo_timeout": 2.0})
    venv = Path(os.environ.get("VIRTUAL_ENV") or REPO / ".venv")
    (out / "guest.sh").write_text(
        f"export VENV={venv} REPO={REPO} OUT=/guest-out PYTHONDONTWRITEBYTECODE=1\n"
        f"exec bash {REPO}/tests/systemd/scenario.sh\n")
    proc = subprocess.run(["bash", str(RUNNER), str(out)], stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=float(os.environ.get("STOFTSMC_SYSTEMD_TIMEOUT", "2700")) + 60)
    log = (out / "guest.log").read_text(errors="replace") if (out / "guest.log").exists() else ""
    print(log)
    facts = {}
    if (out / "facts").exists():
        for line in (out / "facts").read_text().splitlines():
            key, _, value = line.partition("=")
            facts[key] = value
    if proc.returncode != 0 or "total_s" not in facts:
        pytest.fail(f"the guest run did not finish (run.sh exit {proc.returncode}): {proc.stderr.strip()}\n"
                    f"{log[-3000:]}", pytrace=False)
    print(f"systemd guest: boot {facts['boot_s']} s, set-up {facts.get('setup_s')} s, "
          f"whole guest run {facts['total_s']} s")
    return facts, out


def _emcy(out: Path, since: float) -> set[tuple[str, int]]:
    """Nodes that sent a heartbeat-consumer-timeout EMCY after ``since`` (wall clock)."""
    nodes = set()
    for line in (out / "emcy.txt").read_text().splitlines():
        t, link, cob, code = line.split()
        if link != "-" and float(t) >= since and int(code, 16) == HEARTBEAT_EMCY:
            nodes.add((link, int(cob, 16) - 0x80))
    return nodes


def test_install_and_links(guest):
    facts, out = guest
    assert facts["install_rc"] == "0", (out / "install.txt").read_text()
    assert facts["verify_rc"] == "0", (out / "verify.txt").read_text()
    assert (out / "verify.txt").read_text().strip() == ""
    assert facts["links"] == "2"     # systemd-networkd created vcan0 and vcan1 from the .netdev files
    links = (out / "networkd-links.txt").read_text().splitlines()
    assert links == ["vcan0 ADMIN_STATE=configured", "vcan1 ADMIN_STATE=configured"]


def test_ready_then_controlled_stop_exit_0(guest):
    facts, out = guest
    assert facts["a_start_rc"] == "0"
    assert facts["a_active"] == "active"           # READY=1 reached (Type=notify)
    assert facts["a_active_after_3s"] == "active"
    # ExecMainCode reads 0 once the unit is inactive again (seen on systemd 252); the status stays.
    assert (facts["a_result"], facts["a_exit_status"]) == ("success", "0")
    journal = (out / "journal-a.txt").read_text()
    assert "state: STOPPED" in journal, journal[-2000:]


def test_hung_loop_is_killed_by_watchdog_and_drives_stop_by_heartbeat(guest):
    facts, out = guest
    assert facts["b_active"] == "active"
    assert facts["b_result"] == "watchdog"
    # SIGABRT (6), the default WatchdogSignal; "dumped" (3) or "killed" (2).
    assert facts["b_exit_code"] in ("2", "3") and facts["b_exit_status"] == "6"
    assert float(facts["b_killed_after_s"]) < 5 + 10   # WatchdogSec=5s plus the 1 s polling, loaded host
    assert facts["b_state_after_10s"] == "failed" and facts["b_restarts"] == "0"
    # Every drive's heartbeat consumer timed out on the silent master (EMCY 0x8130).
    assert _emcy(out, float(facts["b_stop_time"])) == NODES
    assert "Watchdog timeout" in (out / "journal-b-unit.txt").read_text()


def test_fault_exit_1_is_not_restarted(guest):
    facts, _out = guest
    assert (facts["c_result"], facts["c_exit_code"], facts["c_exit_status"]) == ("exit-code", "1", "1")
    assert facts["c_state_after_10s"] == "failed"
    assert facts["c_restarts"] == "0" and facts["c_mainpid"] == "0"


def test_journal_holds_the_daemon_lines(guest):
    _facts, out = guest
    journal = (out / "journal.txt").read_text()
    assert "state: STOPPED" in journal                 # run A's report
    assert "EMCY" in journal and "state: FAULT" in journal, journal[-2000:]   # run C's one-line cause


def _replies(out: Path, name: str) -> list[dict]:
    """port_client.py's lines: {socket, method, uid, reply | failed}, one per request in order."""
    rows = [json.loads(line) for line in (out / f"port-{name}.jsonl").read_text().splitlines()]
    for r in rows:
        assert "reply" in r, (r, (out / "journal-port.txt").read_text()[-3000:])
        assert r["reply"]["jsonrpc"] == "2.0"
    return rows


def _result(row: dict) -> dict:
    assert "result" in row["reply"], row
    return row["reply"]["result"]


def test_a_connection_starts_each_instance_by_socket_activation(guest):
    facts, out = guest
    assert (facts["d_install_a_rc"], facts["d_install_b_rc"], facts["d_socket_rc"]) == ("0", "0", "0")
    assert facts["d_links"] == "4"        # b's .netdev files made vcan2/vcan3
    for i in "ab":
        assert facts[f"d_sock_{i}"] == "660:root:stoftsmc:socket"     # SocketMode=0660, SocketGroup=stoftsmc
        assert facts[f"d_{i}_before"] == "inactive"                    # only the socket was started
        assert facts[f"d_{i}_after"] == "active"                       # the client's connection started it
        assert facts[f"d_{i}_triggered_by"] == f"stoftsmc@{i}.socket"
    assert facts["d_b_while_a"] == "inactive"                           # a's connection started a only
    (hello_a,), (hello_b,) = _replies(out, "a"), _replies(out, "b")
    for row, sock in ((hello_a, "/run/stoftsmc/a.sock"), (hello_b, "/run/stoftsmc/b.sock")):
        res = _result(row)
        assert row["socket"] == sock and row["uid"] == 0
        assert res["protocol"] == 1 and res["server"] == "stoftsmc" and len(res["joints"]) == 6
        assert res["h"] == PORT_H and res["operator"] is True and res["uid"] == 0


def test_two_instances_answer_state_at_once(guest):
    facts, out = guest
    first = {r["socket"]: _result(r) for r in _replies(out, "both")}
    later = {r["socket"]: _result(r) for r in _replies(out, "root")[:2]}
    assert set(first) == set(later) == {"/run/stoftsmc/a.sock", "/run/stoftsmc/b.sock"}
    for sock, st in later.items():
        assert first[sock]["state"] == "RUN"
        assert st["state"] == "RUN" and st["mode"] == "HOLDING" and st["fault"] is None, st
        assert st["law"] == "pd-gravity" and st["gains"] == "guest-hold"
        assert len(st["q"]) == len(st["tau"]) == 6 and st["max_abs_e1"] < 0.1
        # both loops ticked between the two rounds, at the same time (both services active throughout)
        assert st["tick"] > first[sock]["tick"] and st["timing"]["ticks"] > 0
    assert facts["d_a_still"] == "active"


def test_a_non_operator_reads_state_but_may_not_move_or_shut_down(guest):
    _facts, out = guest
    state, move, shutdown = _replies(out, "viewer")
    assert state["uid"] != 0 and _result(state)["state"] == "RUN"
    for row, method in ((move, "move_to"), (shutdown, "shutdown")):
        err = row["reply"]["error"]
        assert err["code"] == NOT_PERMITTED, row
        assert err["message"].startswith(f"{method}: uid {state['uid']} ") and "is not an operator" in err["message"]
    # an operator by its supplementary group (group:armops), known from the socket's SO_PEERGROUPS
    # (ProtectProc=invisible hides the client's /proc entry from the daemon)
    (hold,) = _replies(out, "op")
    assert hold["uid"] not in (0, state["uid"])
    res = _result(hold)
    assert res["motion_id"] >= 1 and res["k_start"] > 0


def test_shutdown_over_the_socket_stops_the_instance_with_exit_0(guest):
    facts, out = guest
    *_, shutdown = _replies(out, "root")
    assert shutdown["socket"] == "/run/stoftsmc/b.sock" and _result(shutdown) == {"stopping": True}
    # on a failure, what b's cgroup held after its main process exited, and the stop's timeline
    stop = (out / "b-stop.txt").read_text()[-3000:]
    assert (facts["d_b_result"], facts["d_b_exit_status"]) == ("success", "0"), (facts["d_b_after_main"], stop)
    assert (facts["d_a_result"], facts["d_a_exit_status"]) == ("success", "0")
    journal = (out / "journal-port.txt").read_text()
    # both controlled stops' reports (b's by the port, a's by systemctl stop); the port's shutdown
    # reason itself goes into the run's log, not its last line
    assert journal.count("state: STOPPED (controlled stop complete") == 2, journal[-3000:]
