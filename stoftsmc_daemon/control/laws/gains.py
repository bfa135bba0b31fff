"""Config schemas owned by the control core: the ``controller`` section and the gain sets.

A gain set (``gains.<set>``) holds one section per key that some law reads
(``sto``, ``ftsmc``, ``lsmc``, ``pd``, ``ctc`` for the shipped laws); its schema is
the union of the laws' :attr:`~.law.Law.Gains`, so laws reading the same key
share it (the paper's Table 1: the STO gains for STO-FTSMC and STO-LSMC; C1, C2,
α for STO-FTSMC and DEM-FTSMC). Every key is optional in a set; a law run with a
set that lacks one of its keys is an error naming the key.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, Field, ValidationInfo, create_model, model_validator

from stoftsmc_base.config_schema import Choice, NonEmptyStr, Number, Section, fail
from stoftsmc_base.errors import ConfigError

from . import LAWS, Law, observer_laws

VELOCITY_SOURCES = ("drive", "difference", "observer")


def gain_keys() -> dict[str, Any]:
    """Every gain-set key of the law table and its schema."""
    out: dict[str, Any] = {}
    for law in LAWS.values():
        for key, f in law.Gains.model_fields.items():
            if key in out and out[key] is not f.annotation:
                raise ValueError(f"law {law.name}: gains key {key!r} has another schema than an earlier law's")
            out[key] = f.annotation
    return out


def required_keys(law: type[Law]) -> list[str]:
    """The gain-set keys ``law`` cannot run without (its optional ones, e.g. DEM-FTSMC's ``dem``, left out)."""
    return [k for k, f in law.Gains.model_fields.items() if f.is_required()]


_models: dict[tuple[tuple[str, int], ...], type[Section]] = {}


def gain_set_model() -> type[Section]:
    """The schema of one gain set for the current law table."""
    keys = gain_keys()
    sig = tuple((k, id(t)) for k, t in keys.items())
    if sig not in _models:
        fields: dict[str, Any] = {k: (t | None, None) for k, t in keys.items()}
        _models[sig] = create_model("GainSet", __base__=Section, **fields)
    return _models[sig]


class GainSet:
    """One named gain set: its sections by key (``gs.sto.L1``, ``gs.ftsmc.C1``)."""

    def __init__(self, name: str, sections: dict[str, Section]):
        self.name = name
        self.sections = {k: v for k, v in sections.items() if v is not None}

    @classmethod
    def from_model(cls, name: str, model: Section) -> GainSet:
        return cls(name, {k: getattr(model, k) for k in type(model).model_fields})

    def __getattr__(self, key: str) -> Any:
        if key.startswith("__") or key in ("name", "sections"):
            raise AttributeError(key)
        if key in self.sections:
            return self.sections[key]
        if key in gain_keys():
            raise ConfigError(f"gains.{self.name}.{key}: required key is missing")
        raise AttributeError(f"gain set has no key {key!r}")

    def missing_for(self, law: type[Law]) -> list[str]:
        """The keys ``law`` needs that this set lacks (an optional key, e.g. ``dem``, is never missing)."""
        return [k for k in required_keys(law) if k not in self.sections]

    def replace(self, name: str | None = None, **sections: Section) -> GainSet:
        return GainSet(name or self.name, {**self.sections, **sections})

    def values(self) -> dict[str, dict[str, Any]]:
        """Plain JSON values per key (for the run-config message)."""
        return {k: v.model_dump(mode="json") for k, v in self.sections.items()}


AUTO = "auto"


ELASTIC_LAW = "sto-ftsmc-ej"
ELASTIC_MOTOR_LAW = "sto-ftsmc-ej-motor"     # elastic joints, the motor encoder only


def auto_law(delay_ticks: int, elastic: bool = False, feedback: str = "dual") -> str:
    """``law: auto``: the elastic-joint law when the config declares elastic joints (:func:`declares_elastic`)
    and the delay is at most its one tick (its motor-encoder variant with ``bus.cia402.feedback: motor``);
    else the delay-compensated STO-FTSMC when the drive delays the torque, else the paper's."""
    if elastic and delay_ticks <= 1:
        return ELASTIC_MOTOR_LAW if feedback == "motor" else ELASTIC_LAW
    return "sto-ftsmc-dc" if delay_ticks >= 1 else "sto-ftsmc"


def declared_feedback(data: dict[str, Any]) -> str:
    """A raw config's ``bus.cia402.feedback`` (``dual`` where it has none)."""
    bus = data.get("bus")
    opts = bus.get("cia402") if isinstance(bus, dict) else None
    value = opts.get("feedback", "dual") if isinstance(opts, dict) else "dual"
    return value if isinstance(value, str) else "dual"


def declares_elastic(data: dict[str, Any]) -> bool:
    """A raw config declares elastic joints: the controller's model has ``robot.joint_stiffness`` and
    the arm is not a simulated rigid one (no ``plant`` section, as on a real arm, or a plant whose
    joints are elastic: ``plant.elastic_joints``, by default on in ``profile: realistic``)."""
    robot = data.get("robot")
    if not isinstance(robot, dict) or robot.get("joint_stiffness") is None:
        return False
    plant = data.get("plant")
    if not isinstance(plant, dict):
        return True
    elastic = plant.get("elastic_joints")
    return plant.get("profile", "ideal") == "realistic" if elastic is None else bool(elastic)


def _known_law(name: str) -> str:
    if name not in LAWS:
        raise fail(f"expected {AUTO} or one of {', '.join(LAWS)}, got {name!r}")
    return name


class ControllerConfig(Section):
    # ``auto`` is resolved before validation (below), so every reader sees a law of the table
    law: Annotated[str, AfterValidator(_known_law),
                   Field(json_schema_extra=lambda s: s.update(enum=[AUTO, *LAWS]))] = "sto-ftsmc-dc"
    gains: NonEmptyStr                                   # a gain set under gains:
    velocity_source: Choice(*VELOCITY_SOURCES) = "drive"
    relaxation: Number(0, 1, hi_open=True) = 0.0         # λ in s(k+1) = λ s(k); 0 = eq. 22
    # Ticks between computing a torque and the drive applying it: CiA 402 cyclic synchronous
    # modes apply the setpoint received after SYNC k at SYNC k+1, so 1. The delay-compensated
    # laws predict over it; check-config's delay analysis reads it. The controller's own key
    # (not plant.actuation_delay_ticks): the daemon on a real arm has no plant section.
    actuation_delay_ticks: Number(lo=0, hi=10, integer=True) = 1

    @model_validator(mode="before")
    @classmethod
    def _resolve_auto(cls, data: Any, info: ValidationInfo) -> Any:
        if isinstance(data, dict) and data.get("law", AUTO) == AUTO:
            delay = data.get("actuation_delay_ticks", 1)
            ctx = info.context or {}
            elastic, feedback = bool(ctx.get("elastic_joints")), str(ctx.get("feedback", "dual"))
            data = {**data, "law": auto_law(delay if isinstance(delay, int) else 1, elastic, feedback)}
        return data

    @model_validator(mode="after")
    def _observer_needs_sto(self) -> ControllerConfig:
        if self.velocity_source == "observer" and not LAWS[self.law].has_observer:
            raise fail(f"'observer' needs an STO law ({', '.join(observer_laws())}), not {self.law}",
                       key="velocity_source")
        return self
