"""Packaging: the daemon needs only its declared dependencies; extras fail in one line when missing;
the packaged UR5 is the example-robot-data model without meshes; logs carry the exact versions."""

from __future__ import annotations

import importlib.metadata as md
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stoftsmc_daemon import run_description as runconfig
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.extras import EXTRAS, MissingExtra, need
from stoftsmc_daemon.log import read_log
from tests.helpers.configs import UR5
from tests.helpers.daemon_run import REPO, START_TIMEOUT, _readline, daemon_config

# The installed metadata, i.e. what pip resolved from pyproject.toml (bootstrap re-installs on a change).
REQUIRES = md.requires("stoftsmc") or []
OPTIONAL = set(EXTRAS)       # matplotlib, scipy, example_robot_data

# Runs the CLI with the optional modules unimportable, and at exit writes the top-level
# modules that were imported: a controller PC without the extras, as far as imports go.
BLOCKED_CLI = """
import atexit, importlib.abc, json, sys
BLOCK = set(sys.argv[1].split(","))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCK:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Block())
out = sys.argv[2]
atexit.register(lambda: open(out, "w").write(json.dumps(sorted({m.split(".")[0] for m in sys.modules}))))
sys.argv = ["stoftsmc", *sys.argv[3:]]
from stoftsmc_daemon.cli import main
sys.exit(main())
"""


def _blocked(tmp_path: Path, *args, block=OPTIONAL, **kw) -> subprocess.Popen:
    script = tmp_path / "blocked_cli.py"
    script.write_text(BLOCKED_CLI)
    mods = tmp_path / f"modules-{args[0]}.json"
    return subprocess.Popen([sys.executable, str(script), ",".join(sorted(block)), str(mods), *map(str, args)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _distributions(top_level: list[str]) -> set[str]:
    """Distributions (normalised names) that provide the imported top-level modules, stdlib and ours aside."""
    provides = md.packages_distributions()
    out = set()
    for mod in top_level:
        if mod in sys.stdlib_module_names or mod.startswith("_") or mod.startswith("stoftsmc"):
            continue
        for dist in provides.get(mod, []):
            out.add(re.sub(r"[-_.]+", "-", dist).lower())
    return out


def _name(req: str) -> str:
    return re.sub(r"[-_.]+", "-", re.split(r"[<>=!~\[ ;(]", req, maxsplit=1)[0]).lower()


def _declared(extra: str | None = None) -> set[str]:
    """Runtime dependencies, or those of one extra."""
    if extra is None:
        return {_name(r) for r in REQUIRES if "extra ==" not in r}
    return {_name(r) for r in REQUIRES if re.search(rf"extra == ['\"]{extra}['\"]", r)}


def _requirements_closure(names: set[str]) -> set[str]:
    """The declared dependencies and everything they require (their own dependencies may be imported)."""
    seen, todo = set(), list(names)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            reqs = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        todo += [_name(r) for r in reqs if "extra ==" not in r]
    return seen


def test_the_daemon_runs_without_the_extras_and_imports_only_declared_dependencies(tmp_path):
    # PD + gravity and the fault matrix's thresholds (tests/test_fault_matrix.py): a loaded shared host
    # keeps feedback stale, which this test (about imports) must not turn into a fault exit
    config = daemon_config(tmp_path, **{"controller.law": "pd-gravity", "safety.feedback_missing_ticks": 150,
                                        "safety.overrun_ticks": 1_000_000})
    sim = _blocked(tmp_path, "simdrive", "--config", config)
    try:
        line = _readline(sim.stdout, START_TIMEOUT)
        assert line.startswith("simdrive: ready"), (line, sim.stderr.read() if sim.poll() is not None else "")
        run = _blocked(tmp_path, "run", "--config", config, "--log-dir", tmp_path / "logs", "--duration", 0.2)
        out, err = run.communicate(timeout=START_TIMEOUT)
    finally:
        sim.send_signal(signal.SIGINT)      # not SIGTERM: that ends it without running atexit
        sim.communicate(timeout=30)
    assert run.returncode == 0, err
    assert "needs" not in err and "Traceback" not in err
    for verb in ("run", "simdrive"):
        mods = json.loads((tmp_path / f"modules-{verb}.json").read_text())
        assert not OPTIONAL & set(mods)
        extra = _distributions(mods) - _requirements_closure(_declared())
        assert extra == set(), f"stoftsmc {verb} imported undeclared distributions {extra}"
    assert read_log([line[5:].strip() for line in out.splitlines() if line.startswith("log: ")]).cycles["tick"].size


def test_declared_dependencies_exclude_the_extras():
    assert not {"matplotlib", "scipy", "example-robot-data"} & _declared()
    assert (_declared("plots"), _declared("theory"), _declared("meshes")) == \
        ({"matplotlib"}, {"scipy"}, {"example-robot-data"})
    assert _declared("all") == {"stoftsmc"} and "stoftsmc" in _declared("test")
    assert {"plots", "theory", "meshes", "all", "test", "vm"} <= set(md.metadata("stoftsmc").get_all("Provides-Extra"))


@pytest.mark.parametrize("module, extra", [("matplotlib", "plots"), ("scipy.linalg", "theory"),
                                           ("example_robot_data", "meshes")])
def test_a_missing_extra_is_one_line_naming_the_extra(monkeypatch, module, extra):
    monkeypatch.setitem(sys.modules, module, None)       # `import module` now raises ImportError
    with pytest.raises(MissingExtra) as exc:
        need(module, "this feature")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("this feature needs ") and f"pip install 'stoftsmc[{extra}]'" in msg


def test_figures_without_matplotlib_exit_1_with_the_extra_named(tmp_path):
    p = _blocked(tmp_path, "compare", "--config", UR5, "--case", "I", "--duration", "0.02", "--plots", tmp_path / "f")
    _out, err = p.communicate(timeout=START_TIMEOUT)
    assert p.returncode == 1 and err.strip().count("\n") == 0, err
    assert "figures needs matplotlib, which is not installed: pip install 'stoftsmc[plots]'" in err


def test_check_config_without_scipy_skips_only_the_theory(tmp_path):
    p = _blocked(tmp_path, "check-config", UR5)
    out, err = p.communicate(timeout=START_TIMEOUT)
    assert p.returncode == 0, err
    assert "gain theory: skipped: the gain theory (check-config, tune) needs scipy" in out
    assert "pip install 'stoftsmc[theory]'" in out and "valid" in out


def test_mesh_urdf_without_example_robot_data_names_the_extra(monkeypatch):
    from stoftsmc_daemon import model

    def missing(name):
        raise md.PackageNotFoundError(name)

    model.example_robot_data_urdf.cache_clear()
    monkeypatch.setattr(md, "distribution", missing)
    try:
        with pytest.raises(MissingExtra, match=r"pip install 'stoftsmc\[meshes\]'"):
            model.mesh_urdf()
    finally:
        model.example_robot_data_urdf.cache_clear()


def test_packaged_ur5_is_the_meshed_model_bit_for_bit():
    import pinocchio as pin  # a runtime dependency

    from stoftsmc_daemon.model import UR5_PACKAGED, RobotModel, mesh_urdf, resolve_urdf

    assert resolve_urdf("ur5") == UR5_PACKAGED and "<mesh" not in UR5_PACKAGED.read_text()
    a, b = RobotModel("ur5"), RobotModel(str(mesh_urdf()))
    assert a.joint_names == b.joint_names and a.model.nframes == b.model.nframes
    for name in ("effort_limit", "velocity_limit", "lower", "upper"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = rng.uniform(-3, 3, 6), rng.uniform(-2, 2, 6)
        assert np.array_equal(a.mass_matrix(q), b.mass_matrix(q))
        assert np.array_equal(a.nle(q, v), b.nle(q, v))
        assert np.array_equal(a.tool_pose(q).homogeneous, b.tool_pose(q).homogeneous)
    assert pin.buildModelFromUrdf(str(UR5_PACKAGED)).nv == 6


def test_log_holds_exact_versions_and_replay_check_warns_when_they_differ(tmp_path, monkeypatch, capsys):
    path = tmp_path / "sim.mcap"
    assert main(["sim", "--config", str(UR5), "--case", "I", "--duration", "0.02", "--out", str(path)]) == 0
    logged = read_log(path).config["versions"]
    assert logged == {"python": ".".join(map(str, sys.version_info[:3])),
                      **{d: md.version(d) for d in runconfig.VERSIONED}}
    capsys.readouterr()
    assert main(["replay", str(path), "--check"]) == 0
    assert "warning" not in capsys.readouterr().err
    here = dict(logged, numba="0.0.1", mcap="9.9")
    monkeypatch.setattr(runconfig, "package_versions", lambda: here)
    assert main(["replay", str(path), "--check"]) == 0        # a warning, not a failure
    err = capsys.readouterr().err.splitlines()
    assert err == [f"replay --check: warning: logged with other versions: numba {logged['numba']} (logged) != "
                   f"0.0.1 (here); mcap {logged['mcap']} (logged) != 9.9 (here)"]
