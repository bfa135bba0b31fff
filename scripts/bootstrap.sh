#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv: every package at the exact
# version and hash of requirements/lock.txt (no resolver runs, nothing floats), then stoftsmc
# itself, editable, with no dependency of its own pulled in. Re-installs only when the lock or
# pyproject.toml changed. `bash scripts/lock.sh` regenerates the lock.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
stamp=.venv/.stoftsmc-installed
want=$(cat requirements/lock.txt pyproject.toml | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    .venv/bin/python -m pip install --quiet --disable-pip-version-check \
        --require-hashes --no-deps -r requirements/lock.txt
    .venv/bin/python -m pip install --quiet --disable-pip-version-check \
        --no-deps --no-build-isolation -e .
    echo "$want" > "$stamp"
fi
