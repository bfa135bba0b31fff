"""The ``bus.cia402`` section: CiA 402 wire rules (the drive code reads it as ``bus_cfg.options``)."""

from __future__ import annotations

from pydantic import model_validator

from stoftsmc_daemon.schema import Choice, Number, Section, fail


class Cia402Options(Section):
    # Statusword 0x6041 transport: "on_change" = event-driven TPDO2 (sent on change, with inhibit
    # time), not part of the per-tick frames; "every_sync" = TPDO2 every SYNC (one more frame per drive).
    statusword: Choice("on_change", "every_sync") = "on_change"
    statusword_inhibit_ms: Number(0, 6553.5) = 1.0   # ms, 0x1801:03 of the event-driven TPDO2 (0.1 ms units)
    # ms, 0x1007 synchronous window: a drive takes a SYNC later than h + this after the previous one
    # as lost (sync error EMCY 0x8100, fault). Below 239 periods of h (the SYNC counter's range).
    sync_window_ms: Number(0, 4_000_000) = 5.0

    @model_validator(mode="after")
    def _inhibit_in_wire_units(self) -> "Cia402Options":
        ms = self.statusword_inhibit_ms
        if abs(ms * 10 - round(ms * 10)) > 1e-9:
            raise fail(f"expected a multiple of 0.1 ms (0x1801:03 counts 100 us), got {ms:g}",
                       key="statusword_inhibit_ms")
        return self
