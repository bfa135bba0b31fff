"""The drive contract suite (tests/helpers/contract_suite.py) on the host's transports.

Runs once per protocol (``FAR_SIDES``) × transport (``TRANSPORTS``); the vcan twin is
tests/vcan/test_contract_vcan.py.
"""

from __future__ import annotations

from tests.helpers.contract_suite import *  # noqa: F403 - the suite's fixtures and tests, collected here
from tests.helpers.contract_suite import transport  # noqa: F401 - the host's transports


def test_the_suite_exports_every_test_it_defines():
    """A test added to the suite without its ``__all__`` line would run on no transport."""
    from tests.helpers import contract_suite as suite

    defined = {n for n, f in vars(suite).items() if n.startswith("test_") and callable(f)}
    assert defined == {n for n in suite.__all__ if n.startswith("test_")}
