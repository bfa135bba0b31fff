"""The repository and its shipped UR5 config, as the tests read them."""

from __future__ import annotations

from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
UR5 = REPO / "config" / "ur5.yaml"
BASE = yaml.safe_load(UR5.read_text())
