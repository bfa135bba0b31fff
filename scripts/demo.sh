#!/usr/bin/env bash
# The main job on a fresh machine: install into .venv, then run the demo
# (simulated drives + daemon on the built-in bus, leaving an MCAP log and a report).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec .venv/bin/stoftsmc demo "$@"
