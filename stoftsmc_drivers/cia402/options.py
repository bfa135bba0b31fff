"""The ``bus.cia402`` section: CiA 402 wire rules and each drive's device description and vendor SDOs.

The drive set-up follows ros2_canopen's ``bus.yml``: every drive has an EDS or DCF (``eds:``, for
all drives, overridden per joint under ``drives:``) and a list of SDO writes ``sdo: [{index, sub,
value}]`` for vendor objects, typed by that file (a string goes as a segmented transfer). A DCF's
``ParameterValue`` entries are written too. Order on the bus: the DCF values, the common ``sdo:``,
the joint's own ``sdo:``, then the project's set-up (:mod:`stoftsmc_drivers.cia402.sdo_setup`).
Whether an object exists, is writable and takes the value is checked against the file when the
drives are set up (:func:`stoftsmc_drivers.cia402.sdo_setup.vendor_writes`), before any write.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BeforeValidator, Field, StrictInt, StrictStr, field_validator, model_validator

from stoftsmc_base.config_schema import N_JOINTS, Choice, NonEmptyStr, Number, Section, fail

from .eds import SIMDRIVE_EDS, resolve_eds


def _scalar(v: Any) -> Any:
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise fail(f"expected a number or a string, got {v!r}")
    return v


class SdoEntry(Section):
    """One SDO write: object ``index:sub`` := ``value`` (a number, or a string for a string object)."""

    index: Number(0x1000, 0xFFFF, integer=True)
    sub: Number(0, 255, integer=True) = Field(0, alias="sub_index")   # ros2_canopen spells it sub_index
    value: Annotated[StrictInt | float | StrictStr, BeforeValidator(_scalar)]


def _existing_eds(name: str | None) -> str | None:
    if name is not None:
        try:
            resolve_eds(name)
        except ValueError as exc:
            raise fail(str(exc)) from None
    return name


class Cia402Drive(Section):
    eds: NonEmptyStr | None = None          # this joint's EDS/DCF instead of bus.cia402.eds
    sdo: tuple[SdoEntry, ...] = ()          # written after bus.cia402.sdo

    _eds_exists = field_validator("eds")(classmethod(lambda cls, v: _existing_eds(v)))


class Cia402Options(Section):
    # Statusword 0x6041 transport: "on_change" = event-driven TPDO2 (sent on change, with inhibit
    # time), not part of the per-tick frames; "every_sync" = TPDO2 every SYNC (one more frame per drive).
    statusword: Choice("on_change", "every_sync") = "on_change"
    statusword_inhibit_ms: Number(0, 6553.5) = 1.0   # ms, 0x1801:03 of the event-driven TPDO2 (0.1 ms units)
    # What the drives measure: "dual" = position actual 0x6064 from the output (link) encoder, velocity
    # actual 0x606C from the motor encoder through the gear, the motor angle as 0x60E4 (additional position
    # actual value); "link" / "motor" = one encoder, on that side, for both. The simulated drive (and the
    # offline plant) report exactly this; a law declares the feedback it needs (Law.feedback).
    feedback: Choice("dual", "link", "motor") = "dual"
    # With feedback dual: 0x60E4:01 in TPDO3 every SYNC (one more 4-byte frame per drive per tick). No
    # shipped law reads it (sto-ftsmc-ej uses 0x6064 and 0x606C), so a bus short of room can leave it
    # unmapped: three drives per 1 Mbit/s channel at 1 kHz need 104 % worst case with it, 76 % without.
    motor_position_pdo: bool = True
    eds: NonEmptyStr = SIMDRIVE_EDS                  # every drive's EDS/DCF: a path, or a name in stoftsmc_drivers/eds/
    sdo: tuple[SdoEntry, ...] = ()                   # vendor SDO writes for every drive
    drives: dict[int, Cia402Drive] = {}              # per joint (0-5, bus.drives order): eds, sdo

    _eds_exists = field_validator("eds")(classmethod(lambda cls, v: _existing_eds(v)))
    # ms, 0x1007 synchronous window: a drive takes a SYNC later than h + this after the previous one
    # as lost (sync error EMCY 0x8100, fault). Below 239 periods of h (the SYNC counter's range).
    sync_window_ms: Number(0, 4_000_000) = 5.0

    @model_validator(mode="after")
    def _inhibit_in_wire_units(self) -> Cia402Options:
        ms = self.statusword_inhibit_ms
        if abs(ms * 10 - round(ms * 10)) > 1e-9:
            raise fail(f"expected a multiple of 0.1 ms (0x1801:03 counts 100 us), got {ms:g}",
                       key="statusword_inhibit_ms")
        for j in self.drives:
            if not 0 <= j < N_JOINTS:
                raise fail(f"expected a joint index 0-{N_JOINTS - 1}, got {j}", key="drives")
        return self

    def drive_eds(self, joint: int) -> str:
        own = self.drives.get(joint)
        return own.eds if own is not None and own.eds is not None else self.eds

    def drive_sdo(self, joint: int) -> list[tuple[str, SdoEntry]]:
        """``(config key, entry)`` of every vendor write of a joint, in bus order."""
        out = [(f"bus.cia402.sdo[{k}]", e) for k, e in enumerate(self.sdo)]
        own = self.drives.get(joint)
        if own is not None:
            out += [(f"bus.cia402.drives.{joint}.sdo[{k}]", e) for k, e in enumerate(own.sdo)]
        return out
