"""compare --seeds: the statistics against hand-derived values, and the JSON/markdown it writes."""

from __future__ import annotations

import json
import math

import pytest
from scipy import stats

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.control import seed_stats as S
from tests.helpers.configs import UR5


def test_mean_and_95_ci_by_hand():
    # [1, 2, 3]: mean 2, s = 1, t(0.975, 2) = 4.302653 -> half width 4.302653 / sqrt(3) = 2.48414
    m, c = S.mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and c == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)
    assert S.mean_ci([5.0]) == (5.0, 0.0)


def test_paired_comparison_by_hand():
    # d = a - b = [-1, -1, -1, -1.5]: mean -1.125, s = 0.25, t = -1.125 / (0.25 / 2) = -9 (3 dof);
    # a lower on 4/4 seeds: sign test p = 2 * 0.5^4 = 0.125
    r = S.paired([1.0, 2.0, 3.0, 4.0], [2.0, 3.0, 4.0, 5.5])
    assert r["mean_diff"] == pytest.approx(-1.125) and r["lower"] == "a" and r["lower_wins"] == 4
    assert r["p_sign"] == pytest.approx(0.125)
    assert r["p_t"] == pytest.approx(2 * stats.t.sf(9.0, 3), rel=1e-9)
    assert not r["sure"]                     # the sign test cannot be sure with 4 seeds


def test_compare_seeds_writes_per_seed_samples_and_paired_rows(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["compare", "--config", str(UR5), "--case", "I", "--duration", "0.1", "--seeds", "2",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Case I, 2 seeds (1..2): mean ± 95 % CI (t) over seeds" in text
    assert "| sto-ftsmc-dc vs sto-ftsmc |" in text
    doc = json.loads(out.read_text())
    assert doc["seeds"] == [1, 2]
    case = doc["cases"]["I"]
    assert len(case["samples"]["sto-ftsmc"]["mae_deg"]) == 2 and len(case["samples"]["sto-ftsmc"]["mae_deg"][0]) == 6
    assert len(case["paired_mae"]) == 6 * 6      # six pairs (the law table's compared_pairs), six joints
    # different seeds, different noise: the two samples differ
    a, b = case["samples"]["sto-ftsmc"]["mae_deg"]
    assert a != b


def test_compare_seeds_refuses_logs_and_nonpositive_counts(capsys):
    assert main(["compare", "--config", str(UR5), "--seeds", "0"]) == 2
    assert "--seeds: expected a positive number of seeds, got 0" in capsys.readouterr().err


def test_figures_with_flags_stop_ramp_and_baselines(tmp_path):
    from types import SimpleNamespace

    import numpy as np

    from stoftsmc_daemon.plots import write_figures

    t = np.arange(200) * 1e-3
    e1 = np.outer(np.sin(t), np.ones(6)) * 1e-4
    flags = np.zeros(200, dtype=np.int64)
    flags[150:] = 1 << 11          # stop ramp
    flags[20] = 1 << 9             # stale feedback
    run = lambda scale: SimpleNamespace(t=t, e1=e1 * scale, tau=e1 * 1e4, tau_d_hat=e1 * 10,  # noqa: E731
                                        tau_d_true=e1 * 11, saturated=np.zeros(200, dtype=np.int64), flags=flags)
    paths = write_figures({"sto-ftsmc": run(1.0), "pd-gravity": run(100.0)}, tmp_path, "I")
    assert [p.name for p in paths] == ["caseI-tracking-error.png", "caseI-tracking-error-sliding.png",
                                       "caseI-disturbance-estimate.png", "caseI-control-input.png"]
    assert all(p.stat().st_size > 0 for p in paths)


def test_per_law_gains_picks_each_laws_own_set(tmp_path, capsys):
    import yaml

    data = yaml.safe_load(UR5.read_text())
    own = dict(data["gains"]["tuned"], sto={"L1": 30.0, "L2": 440.0, "L3": 0.5, "L4": 100.0})
    data["gains"]["mine-sto-ftsmc"] = own
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(data))
    out = tmp_path / "p.json"
    assert main(["compare", "--config", str(cfg), "--duration", "0.05", "--seeds", "1", "--per-law-gains", "mine-",
                 "--json", str(out)]) == 0
    assert "gain sets: sto-ftsmc mine-sto-ftsmc, sto-lsmc tuned" in capsys.readouterr().out
    per = json.loads(out.read_text())["gains_per_law"]
    assert per["sto-ftsmc"] == "mine-sto-ftsmc" and per["sto-ftsmc-dc"] == "tuned"
