"""Record a localcan channel's traffic from another process while a test runs (see :mod:`.sniff`)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


class Capture:
    """``with Capture({"can0": "chan-a"}, tmp) as cap: ...``; then ``cap.frames["can0"]``: [(cob, data)].

    ``cap.lost[name]``: error frames the sniffer received (the bus's RX-overflow report: frames lost).
    """

    def __init__(self, channels: dict[str, str], folder: Path):
        self.channels, self.folder = channels, Path(folder)
        self.frames: dict[str, list[tuple[int, bytes]]] = {}
        self.lost: dict[str, int] = {}
        self._procs: dict[str, subprocess.Popen] = {}

    def __enter__(self) -> Capture:
        for name, ch in self.channels.items():
            p = subprocess.Popen([sys.executable, "-m", "tests.wire.sniff", ch, str(self.folder / f"{name}.jsonl")],
                                 cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            self._procs[name] = p
            line = p.stdout.readline()
            assert line.strip() == "ready", f"sniffer on {ch} did not start: {line!r} {p.stderr.read()}"
        return self

    def __exit__(self, *exc) -> None:
        for p in self._procs.values():
            p.send_signal(signal.SIGTERM)
        for name, p in self._procs.items():
            _out, err = p.communicate(timeout=60)
            assert p.returncode == 0, f"sniffer {name}: exit {p.returncode}: {err}"
            rows = [json.loads(line) for line in (self.folder / f"{name}.jsonl").read_text().splitlines()]
            self.frames[name] = [(cob, bytes.fromhex(d)) for cob, d, e in rows if not e]
            self.lost[name] = sum(1 for *_x, e in rows if e)
