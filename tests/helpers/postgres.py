"""A throw-away PostgreSQL server for one test: Debian's ``postgresql`` binaries, a fresh cluster in a
temporary folder, listening only on a Unix socket there (started and stopped by the fixture)."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
from pathlib import Path

BIN_GLOB = "/usr/lib/postgresql/*/bin"   # Debian's layout (package postgresql)


def pg_bin() -> Path | None:
    """The server binaries' folder (initdb, pg_ctl), or None when PostgreSQL is not installed."""
    for d in sorted(glob.glob(BIN_GLOB), reverse=True):
        if os.path.exists(os.path.join(d, "pg_ctl")):
            return Path(d)
    found = shutil.which("pg_ctl")
    return Path(found).parent if found else None


class Server:
    """``url``: an SQLAlchemy URL (psycopg 3) of the database ``postgres`` as superuser ``stoftsmc``."""

    def __init__(self, root: Path, port: int = 5432):
        bindir = pg_bin()
        assert bindir is not None
        self.bin, self.data, self.sock, self.port = bindir, root / "data", root / "sock", port
        self.sock.mkdir(parents=True)
        # the server refuses to run as root: as root, run it as the package's postgres user
        self.prefix = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
        if self.prefix:
            shutil.chown(root, "postgres")
            shutil.chown(self.sock, "postgres")
        self.url = f"postgresql+psycopg://stoftsmc@/postgres?host={self.sock}&port={port}"

    def _run(self, *args: str) -> None:
        subprocess.run([*self.prefix, *args], check=True, capture_output=True, timeout=120)

    def start(self) -> Server:
        self._run(str(self.bin / "initdb"), "-D", str(self.data), "-A", "trust", "-U", "stoftsmc", "-E", "UTF8")
        opts = f"-k {self.sock} -c listen_addresses='' -p {self.port} -c fsync=off"
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-o", opts, "-w", "-t", "60",
                  "-l", str(self.data / "log"), "start")
        return self

    def stop(self) -> None:
        subprocess.run([*self.prefix, str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop"],
                       capture_output=True, timeout=60)
