"""The project's exception tree.

Every user mistake is raised as a subclass of :class:`StoftsmcError` whose
message is one line naming the field, frame or file and what was expected;
the CLI prints that line and exits 2 (bad input) or 1 (runtime failure).
"""


class StoftsmcError(Exception):
    """Base of every error the CLI turns into a one-line message."""

    exit_code = 1


class InputError(StoftsmcError):
    """Bad user input: a config value, a CLI argument, a file that is not what it claims.

    Examples: ``gains.tuned.ftsmc.alpha: expected 0 < alpha < 1, got 1.5``;
    ``run.mcap: not an MCAP file``.
    """

    exit_code = 2


class ConfigError(InputError):
    """A configuration value is missing, unknown, of the wrong shape or out of range."""


class LogFormatError(InputError):
    """A log file cannot be read: not MCAP, truncated, wrong schema version."""


class RuntimeFault(StoftsmcError):
    """A fault at run time (bus, drive, plant, NaN) that ended in a safe stop."""

    exit_code = 1


class DriveError(RuntimeFault):
    """A drive did not answer, refused a set-up value, or reported a fault (EMCY)."""


class FaultLatched(DriveError):
    """A drive is in its fault state at start-up; faults are cleared only when asked (``--reset-faults``)."""
