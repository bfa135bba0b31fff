#!/usr/bin/env bash
# Debian's PostgreSQL server binaries, for tests/test_tune_postgres.py: the test starts its own
# server (initdb into its tmp folder, on a Unix socket there) and stops it; nothing here starts one.
# Idempotent: a fast no-op once /usr/lib/postgresql/*/bin/postgres exists.
set -euo pipefail
compgen -G "/usr/lib/postgresql/*/bin/postgres" >/dev/null && exit 0
(( EUID == 0 )) || { echo "setup-postgres.sh: PostgreSQL is not installed; as root: apt-get install postgresql" >&2; exit 1; }
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends postgresql >/dev/null
