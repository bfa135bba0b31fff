"""The ``bus`` section's schema: interface, channels, drives, heartbeat, protocol.

The protocol choice and its own section (``bus.<protocol>: {...}``, e.g.
``bus.cia402``) come from :data:`stoftsmc_drivers.protocols.PROTOCOLS`; the drive
code reads the parsed protocol section as ``bus_cfg.options``. Only the chosen
protocol's schema module is imported, never its implementation.
"""

from __future__ import annotations

import importlib
import ipaddress
import math
from functools import cached_property
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, PrivateAttr, create_model, model_validator

from stoftsmc_base.config_schema import N_JOINTS, Choice, NonEmptyStr, Number, Problems, Section, Vector, fail

from .protocols import PROTOCOLS, Protocol


class ChannelConfig(Section):
    channel: NonEmptyStr                                      # python-can channel (vcan0, can0, a multicast group)
    bitrate: Number(10_000, 1_000_000, integer=True) = 1_000_000   # bit/s, arbitration phase
    fd: bool = False
    data_bitrate: Number(0, 8_000_000, integer=True) = 0      # bit/s, CAN FD data phase (0 = classic)
    _name: str = PrivateAttr("")

    @property
    def name(self) -> str:
        """Its key under ``bus.channels``."""
        return self._name

    @model_validator(mode="after")
    def _fd_rates(self) -> ChannelConfig:
        if self.fd and self.data_bitrate < self.bitrate:
            raise fail("a CAN FD channel needs data_bitrate >= bitrate", key="data_bitrate")
        return self


class DriveConfig(Section):
    channel: NonEmptyStr
    node_id: Number(1, 127, integer=True)
    counts_per_rev: Number(1, integer=True) = 2**19
    # 0x60E4:01 (bus.cia402.feedback dual): the motor encoder's counts per joint turn (its increments
    # per motor turn times the gear ratio; 8192 x 101 for ur5.yaml's), same direction, zero at the joint's
    motor_counts_per_rev: Number(1, integer=True) = 827392
    direction: Number(-1, 1, integer=True) = 1                # +1 or -1
    offset_counts: Number(integer=True) = 0
    gear_ratio: Number(0, lo_open=True)
    torque_constant: Number(0, lo_open=True)                  # N·m/A at the motor
    efficiency: Number(0, 1, lo_open=True) = 1.0
    rated_torque: Number(0, lo_open=True)                     # N·m at the motor (0x6076)
    current_limit: Number(0, lo_open=True)                    # A
    _joint: int = PrivateAttr(0)

    @property
    def joint(self) -> int:
        """Its index in ``bus.drives`` (joint order)."""
        return self._joint

    @model_validator(mode="after")
    def _direction_sign(self) -> DriveConfig:
        if self.direction == 0:
            raise fail("expected 1 or -1, got 0", key="direction")
        return self


class BrakeConfig(Section):
    """``bus.brake``: the joints' holding brakes (per joint: a number for all or six numbers)."""

    # s, brake commanded closed -> holding (spring-applied brakes of ~100 W servo motors: 20-40 ms)
    engage_s: Vector(0) = 0.03
    # s, brake commanded open -> free (the coil pulls the armature: 40-80 ms)
    release_s: Vector(0) = 0.06

    def ticks(self, h: float) -> tuple[list[int], list[int]]:
        """(engage, release) per joint in ticks of ``h`` s, rounded up."""
        def up(t: float) -> int:
            return math.ceil(float(t) / h - 1e-9)

        return [up(t) for t in self.engage_s], [up(t) for t in self.release_s]


def _six_drives(v: Any) -> Any:
    if not isinstance(v, list) or len(v) != N_JOINTS:
        raise fail(f"expected a list of {N_JOINTS} drives, one per joint")
    return v


class BusConfig(Section):
    """Protocol-neutral keys; :func:`bus_model` adds ``protocol`` and one section per protocol."""

    interface: Choice("localcan", "udp_multicast", "socketcan", "virtual") = "localcan"   # python-can interface
    channel_map: dict[str, ChannelConfig] = Field(alias="channels")
    load_warn: Number(0, 1, lo_open=True) = 0.7
    drives: Annotated[tuple[DriveConfig, ...], BeforeValidator(_six_drives)]
    heartbeat_producer_ms: Number(1, 65535, integer=True) = 100   # ms, drives' 0x1017 and the master's own
    heartbeat_consumer_ms: Number(1, 65535, integer=True) = 300   # ms, drives' 0x1016 timeout on the master
    sdo_timeout: Number(0, lo_open=True) = 0.5                    # s, per SDO request during configure()
    protocol: str = "cia402"
    master_node_id: Number(1, 127, integer=True) = 127            # the master's heartbeat node id
    brake: BrakeConfig = Field(default_factory=BrakeConfig)      # the joints' holding brakes (sim/brake.py)

    @cached_property
    def channels(self) -> tuple[ChannelConfig, ...]:
        return tuple(self.channel_map.values())

    @cached_property
    def options(self) -> Section:
        """The chosen protocol's section (``bus.<protocol>``), its defaults if not written."""
        return getattr(self, self.protocol, None) or options_schema(self.protocol)()

    @model_validator(mode="after")
    def _cross_checks(self) -> BusConfig:
        for name, ch in self.channel_map.items():
            ch._name = name
        for i, d in enumerate(self.drives):
            d._joint = i
        bad = Problems()
        if not self.channel_map:
            bad.add("channels", "expected at least one channel")
        if self.interface == "udp_multicast":
            for name, ch in self.channel_map.items():
                try:
                    ok = ipaddress.ip_address(ch.channel).is_multicast
                except ValueError:
                    ok = False
                if not ok:
                    bad.add(f"channels.{name}.channel", "udp_multicast needs a multicast group address "
                                                        f"(e.g. 239.74.163.2), got {ch.channel!r}")
        seen: set[tuple[str, int]] = set()
        for i, d in enumerate(self.drives):
            if d.channel not in self.channel_map:
                bad.add(f"drives[{i}].channel",
                        f"no channel named {d.channel!r} (have {', '.join(sorted(self.channel_map))})")
            if (d.channel, d.node_id) in seen:
                bad.add(f"drives[{i}].node_id", f"node {d.node_id} used twice on {d.channel}")
            seen.add((d.channel, d.node_id))
            if d.node_id == self.master_node_id:
                bad.add(f"drives[{i}].node_id", f"{d.node_id} is the master's node id (bus.master_node_id)")
        if self.heartbeat_consumer_ms <= self.heartbeat_producer_ms:
            bad.add("heartbeat_consumer_ms", f"expected above heartbeat_producer_ms ({self.heartbeat_producer_ms} ms), "
                                             f"got {self.heartbeat_consumer_ms}")
        for other in PROTOCOLS:
            if other != self.protocol and getattr(self, other, None) is not None:
                bad.add(other, f"settings of protocol {other}, but bus.protocol is {self.protocol}")
        bad.raise_if_any()
        return self


def options_schema(protocol: str) -> type[Section]:
    module, name = PROTOCOLS[protocol].options.split(":")
    schema: type[Section] = getattr(importlib.import_module(module), name)
    return schema


_models: dict[tuple[tuple[str, Protocol], ...], type[BusConfig]] = {}


def bus_model() -> type[BusConfig]:
    """:class:`BusConfig` with ``protocol`` one of the table and a ``bus.<name>`` section per protocol."""
    key = tuple(PROTOCOLS.items())
    if key not in _models:
        fields: dict[str, Any] = {name: (options_schema(name) | None, None) for name in PROTOCOLS}
        fields["protocol"] = (Literal[tuple(PROTOCOLS)], "cia402")
        _models[key] = create_model("BusConfig", __base__=BusConfig, **fields)
    return _models[key]
