"""End to end, one daemon per test: a drive fault with a command port, and ``stoftsmc demo --via-port``.

Against ``stoftsmc simdrive`` on the built-in bus at ``STOFTSMC_E2E_H`` (2 ms unless set; 0.001 runs
1 ms), as tests/test_port_e2e.py.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.port.client import Client, RemoteError
from tests.helpers.daemon_run import E2E_H, REPO, Sim, _cli, _env, daemon_config, wait_for_state

DEG = np.pi / 180.0   # rad per degree

pytestmark = pytest.mark.slow


def test_reset_faults_after_an_injected_drive_fault_holds_again(tmp_path):
    """With a port a drive fault leaves the daemon up in FAULT (log going on); reset_faults re-enables it."""
    cfg = daemon_config(tmp_path, **{"controller.law": "pd-gravity"})
    sock = str(tmp_path / "arm.sock")
    at = round(3.0 / E2E_H)                        # SYNC count: a few seconds into the loop
    sim = Sim(cfg, "--inject-emcy", f"can0:3@{at}=0x4310")
    proc = subprocess.Popen(_cli("run", "--config", cfg, "--log-dir", tmp_path / "logs", "--control", sock),
                            cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        st = wait_for_state(sock, proc, lambda st: st["state"] == "FAULT")
        assert st is not None and st["state"] == "FAULT", (st, proc.poll())
        assert "EMCY from joint 3" in st["fault"]["reason"]
        with Client(sock) as c:
            t0 = c.call("state")["tick"]
            time.sleep(0.5)
            s1 = c.call("state")
            assert s1["tick"] > t0 and s1["mode"] == "FAULT"        # up, ticking, logging
            with pytest.raises(RemoteError) as refused:
                c.call("move_to", q=s1["q"])
            assert refused.value.code == -32000
            r = c.call("reset_faults")
            assert r["state"] == "RUN"
            time.sleep(0.5)
            s2 = c.call("state")
            assert s2["mode"] == "HOLDING" and s2["fault"] is None and s2["tick"] > s1["tick"]
            assert np.abs(np.array(s2["q"]) - np.array(s2["q_ref"])).max() < 0.5 * DEG
            m = c.call("move_to", q=(np.array(s2["q_ref"]) + 0.05).tolist())     # it moves again
            assert c.call("wait", motion_id=m["motion_id"], timeout_s=30)["status"] == "done"
            c.call("shutdown")
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert "Traceback" not in err
        files = [line.split("log: ", 1)[1] for line in out.splitlines() if line.startswith("log: ")]
        run = read_log(files)
        states = [e["data"]["state"] for e in run.events if e["kind"] == "state"]
        assert states == ["RUN", "FAULT", "RUN", "STOPPING", "STOPPED"], states
        ticks = run.cycles["tick"]
        assert np.all(np.diff(ticks) > 0)                          # one time base across the reset
        chk = subprocess.run([sys.executable, "-m", "stoftsmc_daemon.cli", "replay", "--check", *files],
                             capture_output=True, text=True, cwd=REPO, env=_env())
        assert chk.returncode == 0 and "stopped at tick" in chk.stdout, chk.stdout + chk.stderr
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        sim.stop()


def test_demo_via_port(tmp_path):
    cfg = daemon_config(tmp_path, **{"controller.law": "pd-gravity"})
    res = subprocess.run(_cli("demo", "--config", cfg, "--via-port", "--duration", 3, "--log-dir", tmp_path / "out"),
                         cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    lines = res.stdout.splitlines()
    for method in ("follow", "move_to"):
        assert any(x.startswith(f"demo: {method}: ") and "takes effect at tick" in x for x in lines), res.stdout
    assert any(x.startswith("demo: shutdown: ") for x in lines)
    assert "state: STOPPED" in res.stdout and "Traceback" not in res.stderr
    assert (tmp_path / "out" / "caseI-tracking-error.png").is_file()
