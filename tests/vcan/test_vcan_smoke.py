"""Smoke tests: the vcan bus really carries frames, and the two channels are separate."""

import can
import pytest

pytestmark = pytest.mark.vcan


def _assert_frame(got, want: can.Message) -> None:
    assert got is not None, "no frame received within the timeout"
    assert got.arbitration_id == want.arbitration_id
    assert got.is_extended_id == want.is_extended_id
    assert bytes(got.data) == bytes(want.data)


def test_frame_round_trip_on_vcan0(vcan_channels, vcan_bus, vcan_timeout):
    tx = vcan_bus(vcan_channels[0])
    rx = vcan_bus(vcan_channels[0])
    frames = [
        can.Message(arbitration_id=0x123, data=bytes.fromhex("deadbeef00010203"), is_extended_id=False),
        # 29-bit id, short payload: both id widths and DLC < 8 survive the trip.
        can.Message(arbitration_id=0x18FF50E5, data=b"\x7f\x00", is_extended_id=True),
    ]
    for frame in frames:
        tx.send(frame)
    for frame in frames:
        _assert_frame(rx.recv(timeout=vcan_timeout), frame)


def test_vcan1_frame_is_not_seen_on_vcan0(vcan_channels, vcan_bus, vcan_timeout):
    ch0, ch1 = vcan_channels[:2]
    rx0 = vcan_bus(ch0)
    rx1 = vcan_bus(ch1)
    on_vcan1 = can.Message(arbitration_id=0x321, data=b"\x01\x02\x03", is_extended_id=False)
    vcan_bus(ch1).send(on_vcan1)
    # Seen on its own channel: proves it was really sent before we look for a leak.
    _assert_frame(rx1.recv(timeout=vcan_timeout), on_vcan1)

    # vcan delivers to every socket of an interface inside send(), so a leaked
    # frame would already be queued on rx0, ahead of this marker.
    marker = can.Message(arbitration_id=0x7FF, data=b"\xaa", is_extended_id=False)
    vcan_bus(ch0).send(marker)
    _assert_frame(rx0.recv(timeout=vcan_timeout), marker)


def test_the_masters_read_of_a_socketcan_bus_takes_its_raw_frames(vcan_channels, vcan_bus, vcan_timeout):
    """buses.frame_drain on socketcan reads the raw socket (no can.Message per data frame): data frames
    come as (id, payload), an extended and a remote frame as python-can Messages, in order."""
    import select
    import time

    from stoftsmc_drivers.buses import frame_drain

    tx, rx = vcan_bus(vcan_channels[0]), vcan_bus(vcan_channels[0])
    got: list = []
    drain = frame_drain(rx, lambda cob, data: got.append((cob, bytes(data))), got.append)
    assert drain.__module__ == "stoftsmc_drivers.socketcan_drain"
    for m in (can.Message(arbitration_id=0x181, data=bytes(range(8)), is_extended_id=False),
              can.Message(arbitration_id=0x18FF50E5, data=b"\x7f", is_extended_id=True),
              can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1, is_extended_id=False),
              can.Message(arbitration_id=0x281, data=b"\x01\x02", is_extended_id=False)):
        tx.send(m)
    t_end = time.monotonic() + vcan_timeout
    while len(got) < 4 and time.monotonic() < t_end:
        select.select([rx.fileno()], [], [], 0.5)
        drain()
    assert got[0] == (0x181, bytes(range(8))) and got[3] == (0x281, b"\x01\x02")
    assert (got[1].arbitration_id, got[1].is_extended_id, bytes(got[1].data)) == (0x18FF50E5, True, b"\x7f")
    assert (got[2].arbitration_id, got[2].is_remote_frame) == (0x701, True)
