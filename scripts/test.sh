#!/usr/bin/env bash
# The whole test suite on a fresh machine: install into .venv, prepare the vcan
# bus (native, or a QEMU guest's kernel cache), run the host suite, then the
# vcan suite (`-m vcan`, which boots the guest when the kernel has no vcan).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export PATH="$PWD/.venv/bin:$PATH"
bash scripts/vcan/setup-host.sh
status=0
.venv/bin/python -m pytest -q -p no:cacheprovider "$@" || status=$?
.venv/bin/python -m pytest -q -p no:cacheprovider -m vcan "$@" || status=$?
exit $status
