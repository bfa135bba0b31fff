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
    # The band around theory: measured (deterministic offline sim, this command) continuous 2.45 / 2.25,
    # discrete 2.03 / 1.94 for sto-ftsmc / sto-lsmc. LSMC's O(h²) shows already at 0.1 s: theory ± 0.35.
    # FTSMC's O(h³) is the ultimate bound's order, which a 0.1 s run at 1-2 ms does not reach (the
    # transient's O(h²) part still dominates): measured between LSMC's 2 and its 3, band [2 - 0.35, 3 + 0.35].
    bands = {"sto-ftsmc": (1.65, 3.35), "sto-lsmc": (1.65, 2.35)}
    for integrator in ("continuous", "discrete"):
        for law, theory in (("sto-ftsmc", 3.0), ("sto-lsmc", 2.0)):
            r = data["results"][integrator][law]
            assert r["theory"] == theory
            assert len(r["bound_rad"]) == len(r["h_s"]) == 2
            lo, hi = bands[law]
            assert lo <= r["slope"] <= hi, (integrator, law, r["slope"], theory)
            # the slope is the fit of the two bounds: log(E2/E1) / log(2)
            assert r["slope"] == pytest.approx(math.log(r["bound_rad"][1] / r["bound_rad"][0]) / math.log(2.0))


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
