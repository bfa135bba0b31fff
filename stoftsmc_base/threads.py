"""Helper threads leave the watchdog's SIGABRT to the main thread, which runs the loop.

systemd's watchdog kills a hung daemon with SIGABRT, and ``PYTHONFAULTHANDLER=1`` (the unit) then
dumps every thread's traceback into the journal. The kernel gives a process-directed signal to any
thread that does not block it. Taken by a helper thread, the dump read the loop's frames while the
loop ran again after SIGCONT, and crashed (SIGSEGV inside the dump, seen under systemd). Taken by the
main thread, the loop is the thread dumping and the helpers sit in their waits.
"""

from __future__ import annotations

import signal

_LEFT_TO_MAIN = {signal.SIGABRT}


def leave_signals_to_main() -> None:
    """Call first in a helper thread's run function: block SIGABRT in this thread."""
    signal.pthread_sigmask(signal.SIG_BLOCK, _LEFT_TO_MAIN)
