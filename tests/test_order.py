"""``stoftsmc order``: runs, writes slopes for both laws and both integrators, rejects bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from stoftsmc_daemon.cli import main

CONFIG = str(Path(__file__).resolve().parents[1] / "config" / "ur5.yaml")


def test_order_runs_and_reports_slopes(tmp_path):
    out = tmp_path / "order.json"
    # short: two periods, 0.1 s each, is enough to exercise the whole verb
    rc = main(["order", "--config", CONFIG, "--duration", "0.1", "--steps", "1,2", "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["measurement"].startswith("ideal")
    for integrator in ("continuous", "discrete"):
        for law, theory in (("sto-ftsmc", 3.0), ("sto-lsmc", 2.0)):
            r = data["results"][integrator][law]
            assert r["theory"] == theory
            assert len(r["bound_rad"]) == len(r["h_s"]) == 2
            assert math.isfinite(r["slope"])


@pytest.mark.parametrize("argv", [
    ["--steps", "1"],            # one period: no slope
    ["--steps", "1,abc"],        # not a number
    ["--steps", "0,1"],          # non-positive period
    ["--steps", "1,20"],         # h*C1 >= 1 at 20 ms for the tuned gains
    ["--gains", "nope"],         # unknown gain set
])
def test_order_bad_input_exits_2(argv):
    assert main(["order", "--config", CONFIG, "--duration", "0.1"] + argv) == 2


def test_order_bad_flag_exits_2():
    with pytest.raises(SystemExit) as exc:
        main(["order", "--config", CONFIG, "--no-such-flag"])
    assert exc.value.code == 2
