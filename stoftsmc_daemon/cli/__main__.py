"""``python -m stoftsmc_daemon.cli``: the ``stoftsmc`` command (the tests and benches run it so)."""

import sys

from . import main

sys.exit(main())
