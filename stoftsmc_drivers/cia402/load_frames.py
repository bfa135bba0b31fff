"""The CiA 402 master's frames for the bus-load model: per tick, and on an event only."""

from __future__ import annotations

from ..bus_config import BusConfig
from ..framespec import FrameSpec
from . import frames as c
from .sdo_setup import cia402_options, dual_encoder


def tick_frames(bus_cfg: BusConfig, channel: str) -> list[FrameSpec]:
    """SYNC (1 B: the counter), then per drive on ``channel``: TPDO1 (8 B), RPDO1 (4 B)
    [, TPDO2 (2 B) if every_sync] [, TPDO3 (4 B, the motor encoder) if feedback dual]."""
    out = [FrameSpec(c.SYNC_ID, 1)]
    dual = dual_encoder(bus_cfg)
    for d in bus_cfg.drives:
        if d.channel == channel:
            out.append(FrameSpec(c.TPDO1_BASE + d.node_id, c.TPDO1.size))
            if cia402_options(bus_cfg).statusword == "every_sync":
                out.append(FrameSpec(c.TPDO2_BASE + d.node_id, c.TPDO2.size))
            if dual:
                out.append(FrameSpec(c.TPDO3_BASE + d.node_id, c.TPDO3.size))
            out.append(FrameSpec(c.RPDO1_BASE + d.node_id, c.RPDO1.size))
    return out


def event_frames(bus_cfg: BusConfig, channel: str) -> list[tuple[FrameSpec, str]]:
    """With ``statusword: on_change``: TPDO2 (2 B) per drive, on a statusword change, inhibit time apart."""
    if cia402_options(bus_cfg).statusword == "every_sync":
        return []
    why = f"statusword on change, inhibit {cia402_options(bus_cfg).statusword_inhibit_ms:g} ms"
    return [(FrameSpec(c.TPDO2_BASE + d.node_id, c.TPDO2.size), why)
            for d in bus_cfg.drives if d.channel == channel]
