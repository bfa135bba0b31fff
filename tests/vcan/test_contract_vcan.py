"""The drive contract suite (tests/helpers/contract_suite.py) on SocketCAN vcan0/vcan1.

Same tests, one more transport: ``socketcan`` on the ``vcan_channels`` fixture, the far
side as its own process, deadlines and timeouts scaled by ``vcan_timeout`` (the QEMU
guest runs Python 10-20x slower).
"""

from __future__ import annotations

import pytest

from tests.helpers.contract_suite import *  # noqa: F403 - the suite's fixtures and tests, collected here
from tests.helpers.drive_rig import Transport

pytestmark = pytest.mark.vcan


@pytest.fixture
def transport(vcan_channels, vcan_timeout):
    return Transport("socketcan", lambda tag: tuple(vcan_channels[:2]), slow=max(1.0, vcan_timeout / 2.0))
