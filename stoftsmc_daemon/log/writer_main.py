"""``python -m stoftsmc_daemon.log.writer_main``: the log writer process (see :mod:`.writer_proc`).

A module of its own so that running it does not re-execute a module the package already imported.
"""

from __future__ import annotations

import os

from .writer_proc import main


def writer_of(parent_pid: int) -> int | None:
    """[non-RT] The pid of the log writer that process ``parent_pid`` started (from /proc), or None.

    For tools outside the daemon (the soak bench, the fault tests) that watch or kill the writer.
    """
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read()
        except OSError:
            continue
        if ppid == parent_pid and __name__.encode() in cmd:
            return int(entry)
    return None


if __name__ == "__main__":
    main()
