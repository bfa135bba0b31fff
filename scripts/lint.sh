#!/usr/bin/env bash
# Lint and type check, the exact commands CI runs (.ci/run, before the tests): ruff over the
# repository, then mypy on the modules pyproject.toml's [tool.mypy] names (strict on
# stoftsmc_daemon/control/ and stoftsmc_drivers/). Both read their settings from pyproject.toml.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
.venv/bin/ruff check .
.venv/bin/mypy
