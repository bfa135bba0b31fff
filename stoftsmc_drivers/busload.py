"""Bus-load model: bits on the wire per frame, per tick, per channel.

Frame lengths follow Linux ``include/linux/can/length.h`` (``can_frame_bits``,
2023 version) field by field, with the intermission counted (it separates two
back-to-back frames):

* classic: stuffable part = header (19 bits standard / 39 extended) + 8·len +
  CRC field (15 + delimiter = 16); then ACK slot, ACK delimiter, EOF (9) and
  intermission (3). An 8-byte standard frame is 111 bits, 135 with worst-case
  stuffing.
* CAN FD: stuffable part = header (22 / 41) + 8·len; CRC field with stuff
  count and fixed stuff bits (28 bits up to 16 data bytes, 33 above), footer 9,
  intermission 3.

Worst-case stuffing is ``n + (n − 1) // 4`` over the stuffable part (one stuff
bit every four bits after the first, ``can_bitstuffing_len``). The frames per
tick come from the drive protocol itself (``tick_frames``), so the model counts
what the master actually sends and receives every tick. Heartbeats (one
1-byte frame per node per ``heartbeat_producer_ms``) and EMCYs are not per-tick
traffic and are left out; at 100 ms they add about 0.2 % on a 1 Mbit/s bus.
Event-driven frames (``event_frames``: with CiA 402 ``bus.cia402.statusword:
on_change`` the statusword TPDO2, sent when a drive changes state, at most
once per inhibit time) are not per-tick traffic either: they are listed apart
(``event_frames``) with ``load_worst_with_events``, the worst-case load of a
tick in which every one of them is sent too (all drives change state at once).
"""

from __future__ import annotations

from typing import Any

from stoftsmc_base.errors import ConfigError

from .bus_config import BusConfig, ChannelConfig
from .framespec import FrameSpec  # the model's unit, re-exported

CAN_HEADER_SFF_BITS = 19
CAN_HEADER_EFF_BITS = 39
CANFD_HEADER_SFF_BITS = 22
CANFD_HEADER_EFF_BITS = 41
CAN_CRC_FIELD_BITS = 16
CANFD_CRC17_FIELD_BITS = 28
CANFD_CRC21_FIELD_BITS = 33
CAN_FOOTER_BITS = 9
CAN_INTERMISSION_BITS = 3
# CAN FD bits sent at the data bit rate (BRS set): ESI + DLC of the header, data, CRC field
# except its delimiter. An approximation of ISO 11898-1 (the switch sits inside the BRS and
# CRC-delimiter bits), good to a bit or two.
_FD_FAST_HEADER_BITS = 5


def bitstuffing_len(destuffed: int) -> int:
    """Worst-case length after bit stuffing (length.h ``can_bitstuffing_len``)."""
    return destuffed + (destuffed - 1) // 4


def frame_bits(dlc: int, *, extended: bool = False, fd: bool = False, stuffing: bool = False,
               intermission: bool = True) -> int:
    """Bits on the wire of one data frame, as length.h ``can_frame_bits`` counts them."""
    if fd:
        stuffable = (CANFD_HEADER_EFF_BITS if extended else CANFD_HEADER_SFF_BITS) + 8 * dlc
        crc = CANFD_CRC17_FIELD_BITS if dlc <= 16 else CANFD_CRC21_FIELD_BITS
    else:
        stuffable = (CAN_HEADER_EFF_BITS if extended else CAN_HEADER_SFF_BITS) + 8 * dlc + CAN_CRC_FIELD_BITS
        crc = 0
    body = bitstuffing_len(stuffable) if stuffing else stuffable
    return body + crc + CAN_FOOTER_BITS + (CAN_INTERMISSION_BITS if intermission else 0)


def frame_time(spec: FrameSpec, ch: ChannelConfig, *, stuffing: bool = False) -> float:
    """Seconds the frame occupies the channel; CAN FD data phase at ``data_bitrate``."""
    total = frame_bits(spec.dlc, extended=spec.extended, fd=spec.fd, stuffing=stuffing)
    if not (spec.fd and ch.fd and ch.data_bitrate > ch.bitrate):
        t: float = total / ch.bitrate
        return t
    crc = CANFD_CRC17_FIELD_BITS if spec.dlc <= 16 else CANFD_CRC21_FIELD_BITS
    header = CANFD_HEADER_EFF_BITS if spec.extended else CANFD_HEADER_SFF_BITS
    fast: float = _FD_FAST_HEADER_BITS + 8 * spec.dlc + crc - 1
    if stuffing:  # dynamic stuff bits fall in proportion over the stuffable part
        stuffable = header + 8 * spec.dlc
        fast += (bitstuffing_len(stuffable) - stuffable) * (_FD_FAST_HEADER_BITS + 8 * spec.dlc) / stuffable
    return float((total - fast) / ch.bitrate + fast / ch.data_bitrate)


def _tick_frames(bus: BusConfig, channel: str) -> list[FrameSpec]:
    from .master import protocol_class

    return protocol_class(bus).tick_frames(bus, channel)


def _event_frames(bus: BusConfig, channel: str) -> list[tuple[FrameSpec, str]]:
    from .master import protocol_class

    return protocol_class(bus).event_frames(bus, channel)


def bus_budget(bus_cfg: BusConfig | None, h: float) -> dict[str, Any]:
    """Per-channel frames, bits and load of one control tick of ``h`` seconds on ``bus_cfg``'s channels.

    Returns ``{"h": h, "channels": {name: {"bitrate", "frames_per_tick": [{"id", "dlc",
    "extended"}, ...], "bits_per_tick", "bits_per_tick_worst", "load", "load_worst",
    "event_frames": [{"id", "dlc", "extended", "trigger"}, ...], "load_worst_with_events"}},
    "note": str}``; load is the fraction of the tick the frames occupy the channel
    (1.0 = saturated). ``frames_per_tick`` and the bits and loads count the per-tick
    frames only; ``event_frames`` (not every tick, e.g. the statusword on a state
    change) are excluded from them, and ``load_worst_with_events`` is the worst
    case of a tick that also carries every one of them. ``note`` says so in words.
    """
    out: dict[str, Any] = {"h": h, "channels": {}}
    if bus_cfg is None:
        return out
    notes = []
    for ch in bus_cfg.channels:
        frames = _tick_frames(bus_cfg, ch.name)
        events = _event_frames(bus_cfg, ch.name)
        worst = sum(frame_time(f, ch, stuffing=True) for f in frames) / h
        out["channels"][ch.name] = {
            "bitrate": ch.bitrate,
            "frames_per_tick": [f.as_dict() for f in frames],
            "bits_per_tick": sum(frame_bits(f.dlc, extended=f.extended, fd=f.fd) for f in frames),
            "bits_per_tick_worst": sum(frame_bits(f.dlc, extended=f.extended, fd=f.fd, stuffing=True)
                                       for f in frames),
            "load": sum(frame_time(f, ch) for f in frames) / h,
            "load_worst": worst,
            "event_frames": [dict(f.as_dict(), trigger=why) for f, why in events],
            "load_worst_with_events": worst + sum(frame_time(f, ch, stuffing=True) for f, _ in events) / h,
        }
        if events:
            notes.append(f"{ch.name}: {_event_text(events, out['channels'][ch.name])}")
    out["note"] = ("frames, bits and load count the per-tick frames only" +
                   (f"; event-driven frames excluded: {'; '.join(notes)}" if notes else
                    "; no event-driven frames configured"))
    return out


def _event_text(events: list[tuple[FrameSpec, str]], ch: dict[str, Any]) -> str:
    whys = sorted({why for _, why in events})
    return (f"{len(events)} ({', '.join(whys)}), a tick with all of them "
            f"{ch['load_worst_with_events']:.0%} worst case")


def check_bus_budget(bus_cfg: BusConfig | None, h: float) -> list[str]:
    """Raise ConfigError if a channel cannot carry one tick in h; return one warning per channel above load_warn.

    Both judge the worst case (every frame maximally stuffed): the data decides the
    stuffing, and a bus that only fits on lucky data does not fit.
    """
    budget = bus_budget(bus_cfg, h)
    warnings = []
    for name, ch in budget["channels"].items():
        assert bus_cfg is not None  # the channels are its channels
        what = (f"{len(ch['frames_per_tick'])} frames, {ch['bits_per_tick_worst']} bits per "
                f"{h * 1e3:g} ms tick at {ch['bitrate'] / 1e6:g} Mbit/s")
        if ch["load_worst"] > 1.0:
            raise ConfigError(f"bus.channels.{name}: worst-case load {ch['load_worst']:.0%} is "
                              f"{ch['load_worst'] - 1.0:.0%} over capacity ({what}); move drives to "
                              f"another channel or raise h")
        events = ch.get("event_frames", [])
        if ch["load_worst"] > bus_cfg.load_warn:
            extra = ""
            if events:
                extra = (f"; per-tick frames only, {len(events)} event-driven statusword frame(s) excluded "
                         f"(all in one tick: {ch['load_worst_with_events']:.0%} worst case)")
            warnings.append(f"bus.channels.{name}: worst-case load {ch['load_worst']:.0%} "
                            f"(nominal {ch['load']:.0%}) is above load_warn {bus_cfg.load_warn:.0%} ({what}{extra})")
        if events and ch["load_worst_with_events"] > 1.0:
            # the event frames have the highest COB-IDs: they lose arbitration and slip to the next
            # tick; the per-tick frames are delayed by at most one event frame already on the wire
            warnings.append(f"bus.channels.{name}: a tick in which all {len(events)} drives change state needs "
                            f"{ch['load_worst_with_events']:.0%} worst case with the event-driven statusword "
                            f"frames; those then arrive a tick late (the per-tick frames win arbitration)")
    return warnings
