"""Layering, from the source: every import of every module (ast, function-level imports too, and
imports under ``if TYPE_CHECKING:``: they never run, but a cycle through an annotation is still
two modules that each need the other to be read).

Rules:
* no import cycle among the project's modules;
* ``stoftsmc_daemon.control`` (the pure control core) imports neither the YAML loader
  (``stoftsmc_daemon.config``), nor the log (``stoftsmc_daemon.log``), nor the drive layer
  (``stoftsmc_drivers``);
* the log package imports nothing of the daemon outside it (it stores an opaque run description);
* the core (daemon, tick, safety, loop, log) does not import the CLI layer
  (``stoftsmc_daemon.cli``, ``stoftsmc_daemon.cli``);
* the drive layer (``stoftsmc_drivers``) imports nothing of ``stoftsmc_daemon``, and the shared base
  (``stoftsmc_base``) imports neither of them.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = {name: REPO / name for name in ("stoftsmc_base", "stoftsmc_daemon", "stoftsmc_drivers")}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg, root in PACKAGES.items():
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([pkg, *parts])] = path
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _resolve(module: str, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The project modules an import statement in ``module`` loads (submodules named in a from-import too)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".") if _is_package(module) else module.split(".")[:-1]
            base = base[:len(base) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        # ``from P import x``: the submodule P.x if there is one, else the attribute x of P
        names = [f"{target}.{a.name}" if f"{target}.{a.name}" in MODULES else target for a in node.names]
    out = []
    for name in names:
        # the longest project module that the dotted name starts with
        parts = name.split(".")
        while parts and ".".join(parts) not in MODULES:
            parts.pop()
        if parts:
            out.append(".".join(parts))
    return out


def _graph() -> dict[str, set[str]]:
    g: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        deps = set()
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps.update(_resolve(name, node))
        deps.discard(name)
        g[name] = deps
    return g


GRAPH = _graph()


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def _violations(sources: str, forbidden: tuple[str, ...]) -> list[str]:
    return sorted(f"{m} -> {d}" for m, deps in GRAPH.items() if m == sources or m.startswith(sources + ".")
                  for d in deps if any(d == f or d.startswith(f + ".") for f in forbidden))


def test_the_graph_sees_known_imports():
    """The parser itself: relative, absolute, function-level and TYPE_CHECKING imports are all edges."""
    assert "stoftsmc_drivers.master_base" in GRAPH["stoftsmc_drivers.cia402.master_state"]  # from ..master_base import
    assert "stoftsmc_drivers.cia402.frames" in GRAPH["stoftsmc_drivers.cia402.drive_master"]  # from . import frames
    assert "stoftsmc_base.errors" in GRAPH["stoftsmc_drivers.master_base"]                  # absolute
    assert "stoftsmc_drivers.master" in GRAPH["stoftsmc_drivers.busload"]               # inside a function
    assert "stoftsmc_daemon.tick" in GRAPH["stoftsmc_daemon.run_loop"]
    assert "stoftsmc_daemon.config" in GRAPH["stoftsmc_daemon.plant.core"]              # under TYPE_CHECKING
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle():
    assert _cycles(GRAPH) == []


def test_control_core_imports_no_config_loader_log_or_drives():
    bad = _violations("stoftsmc_daemon.control", ("stoftsmc_daemon.config", "stoftsmc_daemon.log", "stoftsmc_drivers"))
    assert bad == [], "\n".join(bad)


def test_the_log_package_knows_only_logs():
    """It stores an opaque run description and a controller-state block of a given shape; the
    application (run_description, controller_state, log_rerun) builds and reads them."""
    def in_log(name: str) -> bool:
        return name == "stoftsmc_daemon.log" or name.startswith("stoftsmc_daemon.log.")

    bad = sorted(f"{m} -> {d}" for m, deps in GRAPH.items() if in_log(m)
                 for d in deps if d.startswith("stoftsmc_daemon") and not in_log(d))
    assert bad == [], "\n".join(bad)


def test_drive_layer_imports_only_the_shared_base():
    bad = _violations("stoftsmc_drivers", ("stoftsmc_daemon",))
    assert bad == [], "\n".join(bad)


def test_shared_base_imports_neither_daemon_nor_drives():
    bad = _violations("stoftsmc_base", ("stoftsmc_daemon", "stoftsmc_drivers"))
    assert bad == [], "\n".join(bad)


@pytest.mark.parametrize("core", ["stoftsmc_daemon.daemon", "stoftsmc_daemon.run_loop", "stoftsmc_daemon.tick",
                                  "stoftsmc_daemon.safety", "stoftsmc_daemon.loop", "stoftsmc_daemon.log"])
def test_core_does_not_import_the_cli(core):
    bad = _violations(core, ("stoftsmc_daemon.cli",))
    assert bad == [], "\n".join(bad)


def test_the_log_package_names_no_law_and_no_state_row():
    """The state block's rows and the laws are the application's: no law name anywhere in the log
    package's source, and no persistent row name as a string or an identifier there (``z2``/``z3``
    are also cycle fields, which the log does own)."""
    from stoftsmc_daemon.control.controller import Controller
    from stoftsmc_daemon.control.laws import LAWS
    from stoftsmc_daemon.log.schema import FIELD_NAMES

    rows = {r.name for law in LAWS for r in Controller.state_block(law)} - set(FIELD_NAMES)
    assert {"q_prev", "tau_prev", "e2_prev", "link_velocity", "tau_acting"} <= rows
    found = []
    for name, path in MODULES.items():
        if not name.startswith("stoftsmc_daemon.log"):
            continue
        text = path.read_text()
        found += [f"{name}: law {law}" for law in LAWS if law in text]
        for node in ast.walk(ast.parse(text)):
            word = (node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else
                    node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else
                    node.arg if isinstance(node, ast.arg) else None)
            if word in rows:
                found.append(f"{name}:{node.lineno}: state row {word}")
    assert found == [], "\n".join(found)
