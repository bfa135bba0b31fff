"""Load and validate a stoftsmc YAML configuration.

The YAML is turned into frozen dataclasses once, at start-up. Every problem is
raised as :class:`~stoftsmc_daemon.errors.ConfigError` whose message starts with
the key path (``gains.tuned.ftsmc.C1[2]``) and says what was expected, so the
CLI can print it as one line. Unknown keys are errors: a typo must not silently
fall back to a default on a machine that moves a real arm.

Units are SI throughout: rad, rad/s, N·m, A, s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import ConfigError

N_JOINTS = 6
LAWS = ("sto-ftsmc", "sto-lsmc", "dem-ftsmc", "pd-gravity", "computed-torque")
VELOCITY_SOURCES = ("drive", "difference", "observer")
INTEGRATORS = ("continuous", "discrete")
CASES = ("I", "II", "III")
REFERENCE_KINDS = ("sinusoid", "quintic", "csv", "hold", "cartesian-circle")


# --------------------------------------------------------------------------- readers


class _Section:
    """A mapping being read, with its key path, that refuses unknown keys at the end."""

    def __init__(self, data: Any, path: str):
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path or '<top>'}: expected a mapping, got {type(data).__name__}")
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data and self.data[name] is not None

    def raw(self, name: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is ...:
                raise ConfigError(f"{self.key(name)}: required key is missing")
            return default
        return self.data[name]

    def section(self, name: str, required: bool = True) -> "_Section":
        value = self.raw(name, ... if required else None)
        return _Section(value, self.key(name))

    def number(self, name: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
               integer: bool = False) -> Any:
        value = self.raw(name, default)
        if value is None and default is None:
            return None
        return _check_number(value, self.key(name), lo, hi, lo_open, hi_open, integer)

    def vector(self, name: str, default: Any = ..., *, n: int = N_JOINTS, lo: float | None = None,
               lo_open: bool = False, hi: float | None = None, hi_open: bool = False) -> Any:
        """A per-joint vector; a scalar is broadcast to all joints (diagonal gains)."""
        value = self.raw(name, default)
        if value is None:
            return None
        return read_vector(value, self.key(name), n=n, lo=lo, lo_open=lo_open, hi=hi, hi_open=hi_open)

    def choice(self, name: str, options: tuple[str, ...], default: Any = ...) -> str:
        value = self.raw(name, default)
        if value not in options:
            raise ConfigError(f"{self.key(name)}: expected one of {', '.join(options)}, got {value!r}")
        return value

    def string(self, name: str, default: Any = ...) -> Any:
        value = self.raw(name, default)
        if value is None and default is None:
            return None
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{self.key(name)}: expected a non-empty string, got {value!r}")
        return value

    def boolean(self, name: str, default: Any = ...) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise ConfigError(f"{self.key(name)}: expected true or false, got {value!r}")
        return value

    def done(self) -> None:
        unknown = sorted(set(map(str, self.data)) - self.used)
        if unknown:
            raise ConfigError(f"{self.key(unknown[0])}: unknown key (allowed here: {', '.join(sorted(self.used))})")


def _check_number(value: Any, path: str, lo, hi, lo_open, hi_open, integer) -> float | int:
    if isinstance(value, str):
        # PyYAML (YAML 1.1) reads `4.4e4` (no sign in the exponent) as a string.
        try:
            value = float(value)
        except ValueError:
            raise ConfigError(f"{path}: expected a number, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{path}: expected a number, got {value!r}")
    if integer and not float(value).is_integer():
        raise ConfigError(f"{path}: expected an integer, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{path}: expected a finite number, got {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise ConfigError(f"{path}: expected {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        raise ConfigError(f"{path}: expected {'<' if hi_open else '<='} {hi:g}, got {value!r}")
    return int(value) if integer else float(value)


def read_vector(value: Any, path: str, *, n: int = N_JOINTS, lo=None, lo_open=False,
                hi=None, hi_open=False) -> np.ndarray:
    """Read a scalar (broadcast) or a list of ``n`` numbers into a read-only float64 array."""
    if isinstance(value, (int, float, str)) and not isinstance(value, bool):
        value = [value] * n
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{path}: expected a number or a list of {n} numbers, got {value!r}")
    if len(value) != n:
        raise ConfigError(f"{path}: expected {n} numbers (one per joint), got {len(value)}")
    out = np.array([_check_number(x, f"{path}[{i}]", lo, hi, lo_open, hi_open, False)
                    for i, x in enumerate(value)], dtype=np.float64)
    out.flags.writeable = False
    return out


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class StoGains:
    """Discrete-time super-twisting observer gains (eq. 12), per-joint diagonals."""

    L1: np.ndarray
    L2: np.ndarray
    L3: np.ndarray
    L4: np.ndarray


@dataclass(frozen=True)
class GainSet:
    """One named gain set: observer, FTSMC (eq. 21), LSMC (eq. 33) and the two baselines."""

    name: str
    sto: StoGains
    ftsmc_C1: np.ndarray
    ftsmc_C2: np.ndarray
    alpha: float
    lsmc_C1: np.ndarray
    pd_Kp: np.ndarray   # N·m/rad
    pd_Kd: np.ndarray   # N·m·s/rad
    ctc_Kp: np.ndarray  # 1/s²
    ctc_Kd: np.ndarray  # 1/s


@dataclass(frozen=True)
class ControllerConfig:
    law: str
    gains: str
    velocity_source: str
    relaxation: float


@dataclass(frozen=True)
class RobotConfig:
    urdf: str                          # "ur5" or a file path
    torque_limit: np.ndarray | None    # N·m; None = URDF effort limits
    velocity_limit: np.ndarray | None  # rad/s; None = URDF velocity limits
    soft_lower: np.ndarray | None      # rad; None = URDF position limits
    soft_upper: np.ndarray | None
    initial_position: np.ndarray       # rad


@dataclass(frozen=True)
class PlantConfig:
    integrator: str
    substeps: int
    mass_scale: np.ndarray       # per link, true / model
    inertia_scale: np.ndarray    # per link, rotational inertia true / model
    viscous: np.ndarray          # N·m·s/rad
    coulomb: np.ndarray          # N·m
    coulomb_velocity: float      # rad/s, tanh smoothing width
    encoder_counts_per_rev: int
    position_noise: float        # rad, std
    velocity_noise: float        # rad/s, std of the drive's velocity-actual


@dataclass(frozen=True)
class ReferenceConfig:
    kind: str
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PayloadConfig:
    mass: float                 # kg
    com: np.ndarray             # m, in the tool frame
    t0: float                   # s


@dataclass(frozen=True)
class ExternalForceConfig:
    force: np.ndarray           # N, world frame, at the tool
    torque: np.ndarray          # N·m, world frame
    start: float                # s
    end: float                  # s


@dataclass(frozen=True)
class CaseConfig:
    name: str
    duration: float
    reference: ReferenceConfig
    payload: PayloadConfig | None
    external_force: ExternalForceConfig | None


@dataclass(frozen=True)
class ChannelConfig:
    name: str
    channel: str            # python-can channel (vcan0, can0, a multicast group)
    bitrate: int            # bit/s, arbitration phase
    fd: bool
    data_bitrate: int       # bit/s, CAN FD data phase (0 = classic)


@dataclass(frozen=True)
class DriveConfig:
    joint: int
    channel: str
    node_id: int
    counts_per_rev: int
    direction: int          # +1 or -1
    offset_counts: int
    gear_ratio: float
    torque_constant: float  # N·m/A at the motor
    efficiency: float
    rated_torque: float     # N·m at the motor (0x6076)
    current_limit: float    # A


@dataclass(frozen=True)
class BusConfig:
    interface: str          # python-can interface name
    channels: tuple[ChannelConfig, ...]
    load_warn: float
    drives: tuple[DriveConfig, ...]
    heartbeat_producer_ms: int   # ms, drives' 0x1017 and the master's own heartbeat period
    heartbeat_consumer_ms: int   # ms, drives' 0x1016 timeout on the master's heartbeat
    sdo_timeout: float           # s, per SDO request during configure()
    protocol: str = "cia402"     # drive protocol module in drivers/ (PROTOCOLS in drivers/master.py)
    master_node_id: int = 127    # node id of the master's heartbeat (0x700 + id), watched by 0x1016
    # Statusword 0x6041 transport (cia402): "on_change" = event-driven TPDO2 (sent on change, with
    # inhibit time), not part of the per-tick frames; "every_sync" = TPDO2 every SYNC (3 more frames/tick).
    statusword: str = "on_change"
    statusword_inhibit_ms: float = 1.0   # ms, 0x1801:03 of the event-driven TPDO2 (units of 0.1 ms on the wire)


@dataclass(frozen=True)
class SafetyConfig:
    feedback_missing_ticks: int
    overrun_ticks: int
    stop_ramp_s: float


@dataclass(frozen=True)
class Config:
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

    def gains(self, name: str | None = None) -> GainSet:
        name = name or self.controller.gains
        if name not in self.gain_sets:
            raise ConfigError(f"gains: no gain set named {name!r} (have {', '.join(self.gain_sets)})")
        return self.gain_sets[name]

    def with_controller(self, **changes) -> "Config":
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller, **changes))

    def with_h(self, h: float) -> "Config":
        return dataclasses.replace(self, h=h)


# --------------------------------------------------------------------------- sections


def _gain_set(sec: _Section, name: str, h: float) -> GainSet:
    sto = sec.section("sto")
    gains_sto = StoGains(
        L1=sto.vector("L1", lo=0, lo_open=True),
        L2=sto.vector("L2", lo=0, lo_open=True),
        L3=sto.vector("L3", lo=0, lo_open=True),
        L4=sto.vector("L4", lo=0, lo_open=True),
    )
    sto.done()
    ft = sec.section("ftsmc")
    c1 = _c1(ft, h)
    c2 = ft.vector("C2", lo=0, lo_open=True)
    alpha = ft.number("alpha", lo=0, hi=1, lo_open=True, hi_open=True)
    ft.done()
    ls = sec.section("lsmc")
    lc1 = _c1(ls, h)
    ls.done()
    pd = sec.section("pd")
    kp, kd = pd.vector("Kp", lo=0, lo_open=True), pd.vector("Kd", lo=0)
    pd.done()
    ctc = sec.section("ctc")
    ckp, ckd = ctc.vector("Kp", lo=0, lo_open=True), ctc.vector("Kd", lo=0)
    ctc.done()
    sec.done()
    return GainSet(name, gains_sto, c1, c2, alpha, lc1, kp, kd, ckp, ckd)


def _c1(sec: _Section, h: float) -> np.ndarray:
    """Sliding-surface gain C1 with the paper's condition 0 < h·c1i < 1 (below eq. 21 and 33)."""
    c1 = sec.vector("C1", lo=0, lo_open=True)
    bad = np.nonzero(h * c1 >= 1.0)[0]
    if bad.size:
        i = bad[0]
        raise ConfigError(f"{sec.key('C1')}[{i}]: expected 0 < h*C1 < 1, got h*C1 = {h * c1[i]:g} "
                          f"(h = {h:g} s, so C1 < {1 / h:g})")
    return c1


def _robot(sec: _Section) -> RobotConfig:
    out = RobotConfig(
        urdf=sec.string("urdf", "ur5"),
        torque_limit=sec.vector("torque_limit", None, lo=0, lo_open=True),
        velocity_limit=sec.vector("velocity_limit", None, lo=0, lo_open=True),
        soft_lower=sec.vector("soft_lower", None),
        soft_upper=sec.vector("soft_upper", None),
        initial_position=sec.vector("initial_position", [0.0, -1.2, 1.4, -1.6, -1.57, 0.0]),
    )
    sec.done()
    if out.soft_lower is not None and out.soft_upper is not None:
        bad = np.nonzero(out.soft_lower >= out.soft_upper)[0]
        if bad.size:
            raise ConfigError(f"{sec.key('soft_lower')}[{bad[0]}]: expected below soft_upper[{bad[0]}]")
    return out


def _plant(sec: _Section) -> PlantConfig:
    out = PlantConfig(
        integrator=sec.choice("integrator", INTEGRATORS, "continuous"),
        substeps=sec.number("substeps", 10, lo=1, integer=True),
        mass_scale=sec.vector("mass_scale", 1.0, lo=0, lo_open=True),
        inertia_scale=sec.vector("inertia_scale", 1.0, lo=0, lo_open=True),
        viscous=sec.vector("viscous", 0.0, lo=0),
        coulomb=sec.vector("coulomb", 0.0, lo=0),
        coulomb_velocity=sec.number("coulomb_velocity", 0.01, lo=0, lo_open=True),
        encoder_counts_per_rev=sec.number("encoder_counts_per_rev", 2**19, lo=0, integer=True),
        position_noise=sec.number("position_noise", 0.0, lo=0),
        velocity_noise=sec.number("velocity_noise", 0.0, lo=0),
    )
    sec.done()
    return out


def _reference(sec: _Section) -> ReferenceConfig:
    kind = sec.choice("kind", REFERENCE_KINDS)
    params: dict[str, Any] = {}
    if kind == "sinusoid":
        params["amplitude"] = sec.vector("amplitude")
        params["frequency"] = sec.vector("frequency", lo=0)
    elif kind == "quintic":
        pts = sec.raw("waypoints")
        if not isinstance(pts, list) or len(pts) < 1:
            raise ConfigError(f"{sec.key('waypoints')}: expected a list of joint positions")
        params["waypoints"] = [read_vector(p, f"{sec.key('waypoints')}[{i}]") for i, p in enumerate(pts)]
        params["segment_time"] = sec.number("segment_time", lo=0, lo_open=True)
    elif kind == "csv":
        params["path"] = sec.string("path")
    elif kind == "cartesian-circle":
        params["radius"] = sec.number("radius", lo=0, lo_open=True)
        params["frequency"] = sec.number("frequency", lo=0, lo_open=True)
        params["axis"] = sec.choice("axis", ("x", "y", "z"), "x")
    sec.done()
    return ReferenceConfig(kind, params)


def _case(sec: _Section, name: str) -> CaseConfig:
    duration = sec.number("duration", lo=0, lo_open=True)
    ref = sec.section("reference")
    reference = _reference(ref)
    payload = None
    if sec.has("payload"):
        p = sec.section("payload")
        payload = PayloadConfig(p.number("mass", lo=0, lo_open=True),
                                p.vector("com", [0.0, 0.0, 0.0], n=3), p.number("t0", lo=0))
        p.done()
    else:
        sec.raw("payload", None)
    force = None
    if sec.has("external_force"):
        f = sec.section("external_force")
        force = ExternalForceConfig(f.vector("force", n=3), f.vector("torque", [0.0, 0.0, 0.0], n=3),
                                    f.number("start", lo=0), f.number("end", lo=0))
        if force.end <= force.start:
            raise ConfigError(f"{f.key('end')}: expected after start ({force.start:g} s), got {force.end:g}")
        f.done()
    else:
        sec.raw("external_force", None)
    sec.done()
    return CaseConfig(name, duration, reference, payload, force)


def _bus(sec: _Section) -> BusConfig:
    import ipaddress

    interface = sec.choice("interface", ("localcan", "udp_multicast", "socketcan", "virtual"), "localcan")
    chans = sec.section("channels")
    channels = []
    for cname in list(chans.data):
        c = chans.section(cname)
        fd = c.boolean("fd", False)
        ch = ChannelConfig(
            name=str(cname),
            channel=c.string("channel"),
            bitrate=c.number("bitrate", 1_000_000, lo=10_000, hi=1_000_000, integer=True),
            fd=fd,
            data_bitrate=c.number("data_bitrate", 0, lo=0, hi=8_000_000, integer=True),
        )
        if fd and ch.data_bitrate < ch.bitrate:
            raise ConfigError(f"{c.key('data_bitrate')}: a CAN FD channel needs data_bitrate >= bitrate")
        if interface == "udp_multicast":
            try:
                ok = ipaddress.ip_address(ch.channel).is_multicast
            except ValueError:
                ok = False
            if not ok:
                raise ConfigError(f"{c.key('channel')}: udp_multicast needs a multicast group address "
                                  f"(e.g. 239.74.163.2), got {ch.channel!r}")
        c.done()
        channels.append(ch)
    chans.done()
    if not channels:
        raise ConfigError(f"{chans.path}: expected at least one channel")
    names = {c.name for c in channels}
    raw_drives = sec.raw("drives")
    if not isinstance(raw_drives, list) or len(raw_drives) != N_JOINTS:
        raise ConfigError(f"{sec.key('drives')}: expected a list of {N_JOINTS} drives, one per joint")
    drives = []
    seen: set[tuple[str, int]] = set()
    for i, raw in enumerate(raw_drives):
        d = _Section(raw, f"{sec.key('drives')}[{i}]")
        drive = DriveConfig(
            joint=i,
            channel=d.string("channel"),
            node_id=d.number("node_id", lo=1, hi=127, integer=True),
            counts_per_rev=d.number("counts_per_rev", 2**19, lo=1, integer=True),
            direction=d.number("direction", 1, lo=-1, hi=1, integer=True),
            offset_counts=d.number("offset_counts", 0, integer=True),
            gear_ratio=d.number("gear_ratio", lo=0, lo_open=True),
            torque_constant=d.number("torque_constant", lo=0, lo_open=True),
            efficiency=d.number("efficiency", 1.0, lo=0, hi=1, lo_open=True),
            rated_torque=d.number("rated_torque", lo=0, lo_open=True),
            current_limit=d.number("current_limit", lo=0, lo_open=True),
        )
        d.done()
        if drive.direction == 0:
            raise ConfigError(f"{d.key('direction')}: expected 1 or -1, got 0")
        if drive.channel not in names:
            raise ConfigError(f"{d.key('channel')}: no channel named {drive.channel!r} (have {', '.join(sorted(names))})")
        if (drive.channel, drive.node_id) in seen:
            raise ConfigError(f"{d.key('node_id')}: node {drive.node_id} used twice on {drive.channel}")
        seen.add((drive.channel, drive.node_id))
        drives.append(drive)
    out = BusConfig(
        interface=interface,
        channels=tuple(channels),
        load_warn=sec.number("load_warn", 0.7, lo=0, hi=1, lo_open=True),
        drives=tuple(drives),
        heartbeat_producer_ms=sec.number("heartbeat_producer_ms", 100, lo=1, hi=65535, integer=True),
        heartbeat_consumer_ms=sec.number("heartbeat_consumer_ms", 300, lo=1, hi=65535, integer=True),
        sdo_timeout=sec.number("sdo_timeout", 0.5, lo=0, lo_open=True),
        protocol=sec.choice("protocol", ("cia402",), "cia402"),
        master_node_id=sec.number("master_node_id", 127, lo=1, hi=127, integer=True),
        statusword=sec.choice("statusword", ("on_change", "every_sync"), "on_change"),
        statusword_inhibit_ms=float(sec.number("statusword_inhibit_ms", 1.0, lo=0, hi=6553.5)),
    )
    sec.done()
    for i, d in enumerate(out.drives):
        if d.node_id == out.master_node_id:
            raise ConfigError(f"{sec.key('drives')}[{i}].node_id: {d.node_id} is the master's node id "
                              f"(bus.master_node_id)")
    if abs(out.statusword_inhibit_ms * 10 - round(out.statusword_inhibit_ms * 10)) > 1e-9:
        raise ConfigError(f"{sec.key('statusword_inhibit_ms')}: expected a multiple of 0.1 ms (0x1801:03 "
                          f"counts 100 us), got {out.statusword_inhibit_ms:g}")
    if out.heartbeat_consumer_ms <= out.heartbeat_producer_ms:
        raise ConfigError(f"{sec.key('heartbeat_consumer_ms')}: expected above heartbeat_producer_ms "
                          f"({out.heartbeat_producer_ms} ms), got {out.heartbeat_consumer_ms}")
    return out


def _safety(sec: _Section) -> SafetyConfig:
    out = SafetyConfig(
        feedback_missing_ticks=sec.number("feedback_missing_ticks", 3, lo=1, integer=True),
        overrun_ticks=sec.number("overrun_ticks", 50, lo=1, integer=True),
        stop_ramp_s=sec.number("stop_ramp_s", 0.2, lo=0),
    )
    sec.done()
    return out


# --------------------------------------------------------------------------- entry points


def parse_config(data: Any, source: str = "<memory>") -> Config:
    """Validate a parsed YAML document and return the frozen :class:`Config`."""
    top = _Section(data, "")
    h = top.number("h", lo=0, hi=0.1, lo_open=True)
    seed = top.number("seed", 0, lo=0, integer=True)
    robot = _robot(top.section("robot"))
    ctl = top.section("controller")
    controller = ControllerConfig(
        law=ctl.choice("law", LAWS, "sto-ftsmc"),
        gains=ctl.string("gains"),
        velocity_source=ctl.choice("velocity_source", VELOCITY_SOURCES, "drive"),
        relaxation=ctl.number("relaxation", 0.0, lo=0, hi=1, hi_open=True),
    )
    ctl.done()
    gsec = top.section("gains")
    gain_sets = {}
    for name in list(gsec.data):
        gain_sets[str(name)] = _gain_set(gsec.section(name), str(name), h)
    gsec.done()
    if controller.gains not in gain_sets:
        raise ConfigError(f"controller.gains: no gain set named {controller.gains!r} "
                          f"(have {', '.join(gain_sets) or 'none'})")
    plant = _plant(top.section("plant", required=False))
    csec = top.section("cases")
    cases = {}
    for name in list(csec.data):
        if name not in CASES:
            raise ConfigError(f"cases.{name}: unknown case (expected {', '.join(CASES)})")
        cases[name] = _case(csec.section(name), name)
    csec.done()
    bus = _bus(top.section("bus")) if top.has("bus") else top.raw("bus", None)
    safety = _safety(top.section("safety", required=False))
    top.done()
    return Config(source, h, seed, robot, controller, gain_sets, plant, cases, bus, safety, data)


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


def _resolve_base(data: Any, path: Path, seen: tuple[Path, ...] = ()) -> Any:
    """``base: other.yaml`` (relative to this file): start from that config and replace
    whole top-level sections with this file's. One level of meaning, no deep merge, so
    what a derived file changes is exactly the sections it writes."""
    if not isinstance(data, dict) or "base" not in data:
        return data
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: base: expected the file name of another config, got {base!r}")
    base_path = (path.parent / base).resolve()
    if base_path in seen:
        raise ConfigError(f"{path}: base: {base} includes itself")
    merged = dict(_resolve_base(_read_yaml(base_path), base_path, seen + (base_path,)) or {})
    merged.update({k: v for k, v in data.items() if k != "base"})
    return merged


def load_config_data(path: str | Path) -> Any:
    """The YAML document of ``path`` with its ``base`` resolved, not yet validated."""
    path = Path(path)
    return _resolve_base(_read_yaml(path), path.resolve())


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML file; every failure is a one-line :class:`ConfigError`."""
    path = Path(path)
    data = load_config_data(path)
    try:
        return parse_config(data, str(path))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def packaged_config(name: str) -> Path:
    """Path of a config shipped with the package (``ur5.yaml``, ``demo.yaml``)."""
    from importlib.resources import files

    return Path(str(files("stoftsmc_config") / name))
