#!/usr/bin/env bash
# The whole test suite on a fresh machine: install into .venv, prepare the vcan
# bus (native, or a QEMU guest's kernel cache), run the host suite, then the
# vcan suite (`-m vcan`, which boots the guest when the kernel has no vcan), then the daemon as a
# systemd service in a guest with systemd as PID 1 (`-m systemd`; its Debian root is built once).
# PostgreSQL's server binaries are installed for the tuning test, which starts its own server.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export PATH="$PWD/.venv/bin:$PATH"
bash scripts/vcan/setup-host.sh
bash scripts/systemd-guest/setup.sh
bash scripts/setup-postgres.sh
status=0
.venv/bin/python -m pytest -q -p no:cacheprovider "$@" || status=$?
.venv/bin/python -m pytest -q -p no:cacheprovider -m vcan "$@" || status=$?
.venv/bin/python -m pytest -q -p no:cacheprovider -m systemd "$@" || status=$?
exit $status
