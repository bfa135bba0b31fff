"""The drive contract suite (tests/helpers/contract_suite.py) on the host's transports.

Runs once per protocol (``FAR_SIDES``) × transport (``TRANSPORTS``); the vcan twin is
tests/vcan/test_contract_vcan.py.
"""

from __future__ import annotations

from tests.helpers.contract_suite import (  # noqa: F401 - the suite's fixtures and tests, collected here
    far,
    rig_factory,
    test_a_start_up_pause_longer_than_the_consumer_time_does_not_fault,
    test_configure_enable_exchange_disable,
    test_drive_fault_mid_run_is_an_event_in_its_tick_and_a_fault_flag,
    test_far_side_crash_mid_run_shows_as_missing,
    test_master_silence_faults_every_drive,
    test_silent_drive_makes_enable_fail_naming_a_drive_without_feedback,
    test_silent_drive_mid_run_shows_as_missing,
    transport,
)
