"""Load and validate a stoftsmc YAML configuration.

This module is only the loader: it reads the YAML, resolves ``base:``, finds
shipped configs by name, assembles the top-level schema from the sections that
sit next to the code owning them, and formats errors:

==============  ===================================================
``robot``       :mod:`stoftsmc_daemon.robot_config`
``controller``  :mod:`stoftsmc_daemon.control.laws.gains` (with ``gains``;
                each law's keys from :data:`~.control.laws.LAWS`)
``plant``       :mod:`stoftsmc_daemon.plant`
``cases``       :mod:`stoftsmc_daemon.reference.kinds`
``bus``         :mod:`stoftsmc_drivers.bus_config` (``bus.<protocol>``:
                the protocol's own module, e.g. ``cia402.options``)
``safety``      :mod:`stoftsmc_daemon.safety`
``sim``         :mod:`stoftsmc_drivers.sim.lossy` (the simulated drive's bus)
``control``     :mod:`stoftsmc_daemon.port.port_config` (the command port)
``telemetry``   :mod:`stoftsmc_daemon.telemetry` (live Foxglove view)
``realtime``    :mod:`stoftsmc_daemon.realtime_config` (the helper threads' priority)
==============  ===================================================

Every problem of a file is reported at once, one line per problem starting with
its key path (``gains.tuned.ftsmc.C1[2]: expected ...``); the
:class:`~stoftsmc_base.errors.ConfigError` message is those lines joined by
newlines. Unknown keys are errors: a typo must not silently fall back to a
default on a machine that moves a real arm. Checks that compare two sections
(a gain set named by ``controller.gains``) run once every section is valid.

``base: other.yaml`` (relative to the file, or a shipped config's name) merges
deeply: mappings merge key by key, recursively, the derived file winning;
anything else (numbers, strings, lists such as ``bus.drives`` or a waypoint
list) is replaced as a whole; ``key: null`` in the derived file removes the
inherited key (its default applies, or it is missing if required).

Units are SI throughout: rad, rad/s, N·m, A, s.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError, create_model, model_validator

from stoftsmc_base.config_schema import N_JOINTS, Number, Section, error_lines, fail, to_number  # noqa: F401
from stoftsmc_base.errors import ConfigError
from stoftsmc_drivers.bus_config import BusConfig, ChannelConfig, DriveConfig, bus_model  # noqa: F401 - re-exported
from stoftsmc_drivers.sim.lossy import SimConfig

from .control.laws import LAWS
from .control.laws.gains import (  # noqa: F401
    VELOCITY_SOURCES,
    ControllerConfig,
    GainSet,
    declared_feedback,
    declares_elastic,
    gain_set_model,
    required_keys,
)
from .control.laws.sliding import StoGains  # noqa: F401 - re-exported
from .log.log_config import LogSection
from .plant.plant_config import PlantConfig
from .port.port_config import ControlSection
from .realtime_config import RealtimeSection
from .reference.kinds import CASES, REFERENCE_KINDS, CaseConfig, Cases, ReferenceConfig  # noqa: F401
from .robot_config import RobotConfig
from .safety import SafetyConfig
from .telemetry import TelemetrySection

INTEGRATORS = ("continuous", "discrete")


def law_names() -> tuple[str, ...]:
    return tuple(LAWS)


@dataclass(frozen=True)
class Config:
    """A validated config: the sections above plus where it came from and its raw document."""

    source: str
    h: float
    seed: int
    robot: RobotConfig
    controller: ControllerConfig
    gain_sets: dict[str, GainSet]
    plant: PlantConfig
    cases: dict[str, CaseConfig]
    bus: BusConfig | None
    safety: SafetyConfig
    raw: dict
    log: LogSection = dataclasses.field(default_factory=LogSection)   # the ``log:`` section
    sim: SimConfig = dataclasses.field(default_factory=SimConfig)     # the ``sim:`` section (simulated drive)
    control: ControlSection = dataclasses.field(default_factory=ControlSection)   # the command port
    telemetry: TelemetrySection = dataclasses.field(default_factory=TelemetrySection)   # live view
    realtime: RealtimeSection = dataclasses.field(default_factory=RealtimeSection)   # helper threads' priority

    def gains(self, name: str | None = None) -> GainSet:
        name = name or self.controller.gains
        if name not in self.gain_sets:
            raise ConfigError(f"gains: no gain set named {name!r} (have {', '.join(self.gain_sets)})")
        return self.gain_sets[name]

    def own_gain_set(self, law: str) -> str | None:
        """``<controller.gains>-<law>``, a law's own set beside the controller's (demo.yaml's
        ``tuned-sto-lsmc``), if the config has one; run with ``--gains`` (compare: ``--per-law-gains``)."""
        name = f"{self.controller.gains}-{law}"
        return name if name in self.gain_sets else None

    def with_controller(self, **changes: Any) -> Config:
        return dataclasses.replace(self, controller=self.controller.model_copy(update=changes))

    def with_h(self, h: float) -> Config:
        return dataclasses.replace(self, h=h)

    def with_gain_set(self, gs: GainSet) -> Config:
        return dataclasses.replace(self, gain_sets={**self.gain_sets, gs.name: gs})


class _TopBase(Section):
    @model_validator(mode="after")
    def _controller_gains_exist(self):
        ctl, sets = self.controller, self.gains
        if ctl.gains not in sets:
            raise fail(f"no gain set named {ctl.gains!r} (have {', '.join(sets) or 'none'})", key="controller.gains")
        gs = sets[ctl.gains]
        for key in required_keys(LAWS[ctl.law]):
            if getattr(gs, key) is None:
                raise fail(f"required key is missing (controller.law {ctl.law} reads it)",
                           key=f"gains.{ctl.gains}.{key}")
        opts = getattr(self.bus, "cia402", None) if self.bus is not None else None
        feedback, needs = getattr(opts, "feedback", "dual"), LAWS[ctl.law].feedback
        if feedback not in needs:
            raise fail(f"controller.law {ctl.law} needs drive feedback {' or '.join(needs)}, got {feedback!r}",
                       key="bus.cia402.feedback")
        return self


_models: dict[tuple, type[BaseModel]] = {}


def config_model() -> type[BaseModel]:
    """The whole file's schema for the current law and protocol tables."""
    key = (gain_set_model(), bus_model())
    if key not in _models:
        _models[key] = _build_model()
    return _models[key]


def _build_model() -> type[BaseModel]:
    return create_model(
        "StoftsmcConfig", __base__=_TopBase,
        h=(Number(0, 0.1, lo_open=True), ...),                 # s, control period
        seed=(Number(0, integer=True), 0),                     # plant noise seed
        robot=(RobotConfig, ...),
        controller=(ControllerConfig, ...),
        gains=(dict[str, gain_set_model()], ...),
        plant=(PlantConfig, PlantConfig()),
        cases=(Cases, ...),
        bus=(bus_model() | None, None),
        safety=(SafetyConfig, SafetyConfig()),
        log=(LogSection, LogSection()),
        sim=(SimConfig, SimConfig()),
        control=(ControlSection, ControlSection()),
        telemetry=(TelemetrySection, TelemetrySection()),
        realtime=(RealtimeSection, RealtimeSection()),
    )


def json_schema() -> dict:
    """JSON Schema of a config file (``stoftsmc check-config --schema``), for editors."""
    schema = config_model().model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "stoftsmc configuration"
    schema.setdefault("properties", {})["base"] = {
        "type": "string", "description": "a config to start from (path relative to this file, or a shipped name)"}
    return schema


def parse_config(data: Any, source: str = "<memory>", base_dir: str | Path | None = None) -> Config:
    """Validate a parsed YAML document and return the frozen :class:`Config`.

    ``base_dir``: the folder relative CSV reference paths are read from.
    """
    if data is None:
        data = {}
    context: dict[str, Any] = {"base_dir": base_dir}
    if isinstance(data, dict):
        context["elastic_joints"] = declares_elastic(data)   # for controller.law: auto
        context["feedback"] = declared_feedback(data)         # ... its motor-encoder variant
        try:
            h = to_number(data.get("h"))
            if 0 < h <= 0.1:
                context["h"] = h   # for the 0 < h*C1 < 1 conditions
        except Exception:
            pass
    model = config_model()
    try:
        top = model.model_validate(data, context=context)
    except ValidationError as exc:
        raise ConfigError("\n".join(error_lines(exc, model))) from None
    gain_sets = {name: GainSet.from_model(name, m) for name, m in top.gains.items()}
    return Config(source, top.h, top.seed, top.robot, top.controller, gain_sets, top.plant, dict(top.cases),
                  top.bus, top.safety, data, top.log, top.sim, control=top.control, telemetry=top.telemetry,
                  realtime=top.realtime)


def _read_yaml(path: Path) -> Any:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1} column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}:{where}: {problem}") from None


def merge(base: Any, over: Any) -> Any:
    """``over`` on top of ``base``: mappings merge recursively (a null value removes the key),
    anything else is replaced."""
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            if v is None:
                out.pop(k, None)
            else:
                out[k] = merge(base[k], v) if k in base else v
        return out
    return over


def _resolve_base(data: Any, path: Path, seen: tuple[Path, ...] = ()) -> Any:
    """``base: other.yaml`` (relative to this file, or a shipped config's name): that config,
    with this file merged on top (see :func:`merge`)."""
    if not isinstance(data, dict) or "base" not in data:
        return data
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: base: expected the file name of another config, got {base!r}")
    base_path = (path.parent / base).resolve()
    if not base_path.exists() and "/" not in base:
        shipped = packaged_config(base if base.endswith((".yaml", ".yml")) else base + ".yaml")
        base_path = shipped.resolve() if shipped.exists() else base_path
    if base_path in seen or base_path == path:
        raise ConfigError(f"{path}: base: {base} includes itself")
    parent = _resolve_base(_read_yaml(base_path), base_path, seen + (path,)) or {}
    if not isinstance(parent, dict):
        raise ConfigError(f"{base_path}: <top>: expected a mapping, got {type(parent).__name__}")
    return merge(parent, {k: v for k, v in data.items() if k != "base"})


def config_path(name: str | Path) -> Path:
    """A config file path, or the name of a shipped config (``ur5`` -> config/ur5.yaml)."""
    path = Path(name)
    if path.exists() or "/" in str(name) or path.suffix not in ("", ".yaml", ".yml"):
        return path
    shipped = packaged_config(path.name if path.suffix else path.name + ".yaml")
    return shipped if shipped.exists() else path


def load_config_data(path: str | Path) -> Any:
    """The YAML document of ``path`` with its ``base`` resolved, not yet validated."""
    path = config_path(path)
    return _resolve_base(_read_yaml(path), path.resolve())


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML file; every problem is one line ``<file>: key.path: ...``."""
    path = config_path(path)
    data = load_config_data(path)
    try:
        return parse_config(data, str(path), base_dir=path.resolve().parent)
    except ConfigError as exc:
        raise ConfigError("\n".join(f"{path}: {line}" for line in str(exc).splitlines())) from None


def packaged_config(name: str) -> Path:
    """Path of a config shipped with the package (``ur5.yaml``, ``demo.yaml``)."""
    from importlib.resources import files

    return Path(str(files("stoftsmc_config") / name))


def schema_text() -> str:
    return json.dumps(json_schema(), indent=2)
