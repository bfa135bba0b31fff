"""The drive contract suite (tests/helpers/contract_suite.py) on SocketCAN vcan0/vcan1.

Same tests, one more transport: ``socketcan`` on the ``vcan_channels`` fixture, the far
side as its own process, deadlines and timeouts scaled by ``vcan_timeout`` (the QEMU
guest runs Python 10-20x slower).
"""

from __future__ import annotations

import pytest

from tests.helpers.contract_suite import (  # noqa: F401 - collected here with this module's transport
    far,
    rig_factory,
    test_a_start_up_pause_longer_than_the_consumer_time_does_not_fault,
    test_configure_enable_exchange_disable,
    test_drive_fault_mid_run_is_an_event_in_its_tick_and_a_fault_flag,
    test_far_side_crash_mid_run_shows_as_missing,
    test_master_silence_faults_every_drive,
    test_silent_drive_makes_enable_fail_naming_a_drive_without_feedback,
    test_silent_drive_mid_run_shows_as_missing,
)
from tests.helpers.drive_rig import Transport

pytestmark = pytest.mark.vcan


@pytest.fixture
def transport(vcan_channels, vcan_timeout):
    return Transport("socketcan", lambda tag: tuple(vcan_channels[:2]), slow=max(1.0, vcan_timeout / 2.0))
