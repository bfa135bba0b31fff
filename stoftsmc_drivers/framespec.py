"""One frame of a protocol's per-tick exchange, as the bus-load model counts it.

Apart from :mod:`.busload` so that the protocol contract (:mod:`.master_base`) can name it
without importing the model (which looks protocols up: no import cycle).
"""

from __future__ import annotations

from typing import NamedTuple


class FrameSpec(NamedTuple):
    """One frame of the per-tick exchange: its identifier and payload length in bytes."""

    id: int
    dlc: int
    extended: bool = False
    fd: bool = False

    def as_dict(self) -> dict[str, int | bool]:
        return {"id": self.id, "dlc": self.dlc, "extended": self.extended}
