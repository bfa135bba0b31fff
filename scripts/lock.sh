#!/usr/bin/env bash
# Regenerate requirements/lock.txt from pyproject.toml's ranges (the runtime, the test and vm
# extras, and the build backend of requirements/build.in): the newest versions the ranges admit,
# each with its hashes. Pass uv's options through, e.g. `--upgrade-package numba`. Commit the
# result after `bash .ci/run` passes with it.
set -euo pipefail
cd "$(dirname "$0")/.."
UV_VERSION=0.13.15
if ! [ -x .venv-lock/bin/uv ]; then
    python3 -m venv .venv-lock
    .venv-lock/bin/python -m pip install --quiet "uv==$UV_VERSION"
fi
.venv-lock/bin/uv pip compile pyproject.toml requirements/build.in --extra test --extra vm \
    --generate-hashes --python-version 3.11 --upgrade -o requirements/lock.txt "$@"
