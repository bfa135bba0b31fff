"""``python -m stoftsmc_daemon.log.writer_main``: the log writer process (see :mod:`.writer_proc`).

A module of its own so that running it does not re-execute a module the package already imported.
"""

from .writer_proc import main

if __name__ == "__main__":
    main()
