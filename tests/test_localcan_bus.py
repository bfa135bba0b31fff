"""The built-in bus ``localcan``: CAN semantics between processes, python-can integration.

Every test uses channels of its own (pid and a counter in the name). No timing assertions:
waits are bounded only so that a broken bus fails instead of hanging.
"""

from __future__ import annotations

import importlib.metadata
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from stoftsmc_drivers.localcan.bus import LocalCanBus
from stoftsmc_drivers.localcan.registry import Registry, registry_path

REPO = Path(__file__).resolve().parent.parent
_names = itertools.count()
WAIT_S = 30.0        # bound for a frame that must come (a loaded host can stall a process for a while)


@pytest.fixture
def channel():
    return f"t{os.getpid()}-{next(_names)}"


@pytest.fixture
def buses():
    made = []

    def make(channel, **kw):
        b = can.Bus(interface="localcan", channel=channel, **kw)
        made.append(b)
        return b

    yield make
    for b in made:
        b.shutdown()


def _node(channel: str, ident: int, rounds: int, *peers: int) -> tuple[subprocess.Popen, int]:
    p = subprocess.Popen([sys.executable, "-m", "tests.localcan_node", channel, hex(ident), str(rounds),
                          *map(hex, peers)],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert line.startswith("ready "), f"node did not start: {line!r} {p.stderr.read() if not line else ''}"
    return p, int(line.split()[1])


def _frames(bus, n: int) -> list[can.Message]:
    out, t_end = [], time.monotonic() + WAIT_S
    while len(out) < n and time.monotonic() < t_end:
        m = bus.recv(0.5)
        if m is not None:
            out.append(m)
    return out


def _members(channel: str) -> int:
    """The channel's slot bitmap; 0 when no registry file exists (the last node removed it)."""
    if not os.path.exists(registry_path(channel)):
        return 0
    r = Registry(channel)
    try:
        return r.members()[1]
    finally:
        r.close()


def test_entry_point_registers_the_interface(channel, buses):
    eps = {e.name: e.value for e in importlib.metadata.entry_points(group="can.interface")}
    assert eps["localcan"] == "stoftsmc_drivers.localcan.bus:LocalCanBus"
    b = buses(channel)
    assert isinstance(b, LocalCanBus) and b.state == can.BusState.ACTIVE
    assert {"interface": "localcan", "channel": channel} in can.detect_available_configs("localcan")


def test_fan_out_between_processes_in_order_per_sender(channel, buses):
    """Two node processes, this process's node and a sniffer: every frame reaches every other node."""
    rounds = 20
    ids = (0x181, 0x182)
    master, sniffer = buses(channel), buses(channel)
    nodes = [_node(channel, ids[0], rounds, ids[1]), _node(channel, ids[1], rounds, ids[0])]
    try:
        got_master, got_sniffer = [], []
        for k in range(rounds):
            master.send(can.Message(arbitration_id=0x7E0, data=bytes((k,)), is_extended_id=False))
            got_master += _frames(master, 8)          # lockstep: 4 frames from each node per round
            got_sniffer += _frames(sniffer, 9)        # and the go frame
        reports = [json.loads(p.communicate(timeout=WAIT_S)[0].splitlines()[-1]) for p, _ in nodes]
    finally:
        for p, _ in nodes:
            p.kill() if p.poll() is None else None
    want = {i: [(k, j) for k in range(rounds) for j in range(4)] for i in ids}
    for got in (got_master, got_sniffer):
        for i in ids:
            assert [(m.data[0], m.data[1]) for m in got if m.arbitration_id == i] == want[i]
    assert [m.data[0] for m in got_sniffer if m.arbitration_id == 0x7E0] == list(range(rounds))
    for (i, other), rep in zip(((ids[0], ids[1]), (ids[1], ids[0])), reports):
        assert rep["own"] == 0                        # no own echo by default
        assert [(k, j) for fid, k, j in rep["seen"] if fid == other] == want[other]
    assert all(m.is_rx and m.channel == channel for m in got_master + got_sniffer)
    t = [m.timestamp for m in got_sniffer]
    assert t == sorted(t)


def test_frame_fields_survive(channel, buses):
    a, b = buses(channel), buses(channel)
    sent = [
        can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE12, data=bytes(range(8)), is_extended_id=True),
        can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=6, is_extended_id=False),
        can.Message(arbitration_id=0x10, is_fd=True, bitrate_switch=True, error_state_indicator=True,
                    data=bytes(range(64)), is_extended_id=False),
        can.Message(arbitration_id=0x20000004, is_error_frame=True, data=bytes(8)),
        can.Message(arbitration_id=0x0, data=b"", is_extended_id=False),
    ]
    a.send(sent[0])
    a.send_batch(sent[1:])
    got = _frames(b, len(sent))
    for s, g in zip(sent, got, strict=True):
        assert (g.arbitration_id, g.is_extended_id, g.is_remote_frame, g.is_error_frame, g.is_fd,
                g.bitrate_switch, g.error_state_indicator, g.dlc, bytes(g.data)) == \
               (s.arbitration_id, s.is_extended_id, s.is_remote_frame, s.is_error_frame, s.is_fd,
                s.bitrate_switch, s.error_state_indicator, s.dlc, bytes(s.data))
    assert b.recv(0.0) is None


def test_a_classic_node_refuses_a_can_fd_frame_and_sends_nothing_of_its_batch(channel, buses):
    """fd=False is a classic controller: a CAN FD frame is refused with the bus named, by send() and by
    send_batch(), and a refused batch puts none of its frames on the bus (70 frames: two packets)."""
    classic, b = buses(channel, fd=False), buses(channel)
    fd = can.Message(arbitration_id=0x10, is_fd=True, data=bytes(12), is_extended_id=False)
    with pytest.raises(can.CanOperationError, match=r"opened with fd=False, cannot send a CAN FD frame$"):
        classic.send(fd)
    batch = [can.Message(arbitration_id=0x100 + i, is_extended_id=False) for i in range(69)] + [fd]
    with pytest.raises(can.CanOperationError, match="opened with fd=False"):
        classic.send_batch(batch)
    assert b.recv(WAIT_S / 10) is None
    classic.send_batch(batch[:69])
    assert [m.arbitration_id for m in _frames(b, 69)] == [0x100 + i for i in range(69)]


def test_own_echo_only_when_asked(channel, buses):
    quiet, echo = buses(channel), buses(channel, receive_own_messages=True)
    quiet.send(can.Message(arbitration_id=0x101, is_extended_id=False))
    echo.send(can.Message(arbitration_id=0x102, is_extended_id=False))
    first = quiet.recv(WAIT_S)
    assert first is not None and first.arbitration_id == 0x102 and first.is_rx
    # An own echo would have been queued in the kernel during quiet.send, so recv(0) would find it.
    assert quiet.recv(0.0) is None
    got = _frames(echo, 2)
    assert sorted((m.arbitration_id, m.is_rx) for m in got) == [(0x101, True), (0x102, False)]


def test_batch_keeps_the_socket_readable_until_its_last_frame(channel, buses):
    """select() on fileno() must not miss frames of a batch already taken from the kernel."""
    import select

    a, b = buses(channel), buses(channel)
    a.send_batch([can.Message(arbitration_id=i, is_extended_id=False) for i in (1, 2, 3)])
    ids = []
    for _ in range(3):
        assert select.select([b.fileno()], [], [], WAIT_S)[0], f"not readable after {ids}"
        ids.append(b.recv(0.0).arbitration_id)
    assert ids == [1, 2, 3]
    assert select.select([b.fileno()], [], [], 0.0)[0] == []


def test_filters_apply(channel, buses):
    a = buses(channel)
    b = buses(channel, can_filters=[{"can_id": 0x180, "can_mask": 0x780, "extended": False}])
    a.send_batch([can.Message(arbitration_id=i, is_extended_id=False) for i in (0x181, 0x201, 0x182)])
    assert [m.arbitration_id for m in _frames(b, 2)] == [0x181, 0x182]


def test_late_joiner_sees_frames_from_then_on(channel, buses):
    a, b = buses(channel), buses(channel)
    a.send(can.Message(arbitration_id=0x1, is_extended_id=False))
    late = buses(channel)
    a.send(can.Message(arbitration_id=0x2, is_extended_id=False))
    assert [m.arbitration_id for m in _frames(b, 2)] == [0x1, 0x2]
    assert [m.arbitration_id for m in _frames(late, 1)] == [0x2]
    assert late.recv(0.0) is None


def test_sigkilled_node_blocks_nobody_and_its_slot_is_reclaimed(channel, buses):
    sender, receiver = buses(channel), buses(channel)
    victim, slot = _node(channel, 0x181, 0)
    assert _members(channel) >> slot & 1
    victim.send_signal(signal.SIGKILL)
    victim.wait(WAIT_S)
    for k in range(50):
        sender.send(can.Message(arbitration_id=0x200, data=bytes((k,)), is_extended_id=False))
        assert receiver.recv(WAIT_S).data[0] == k
    assert not _members(channel) >> slot & 1          # the first refused send cleared its slot
    assert buses(channel)._slot == slot               # and the next node takes it


def test_node_that_stops_reading_loses_frames_and_is_told(channel, buses):
    """A full receive queue costs that node frames (reported as a SocketCAN RX overflow), nobody else."""
    sender, reader, stalled = buses(channel), buses(channel), buses(channel)
    n = 0
    while sender.tx_dropped < 5 and n < 200_000:   # until the stalled node's queue has been full a while
        sender.send(can.Message(arbitration_id=0x300, data=n.to_bytes(4, "little"), is_extended_id=False))
        assert int.from_bytes(reader.recv(WAIT_S).data, "little") == n
        n += 1
    assert sender.tx_dropped == 5 and reader.rx_lost == 0
    kept = []
    while (m := stalled.recv(0.0)) is not None:
        kept.append(int.from_bytes(m.data, "little"))
    assert kept == list(range(len(kept))) and len(kept) + sender.tx_dropped == n
    sender.send(can.Message(arbitration_id=0x300, data=n.to_bytes(4, "little"), is_extended_id=False))
    err, nxt = _frames(stalled, 2)
    assert err.is_error_frame and err.arbitration_id == 0x004 and err.data[1] == 0x01
    assert err.channel == channel and err.is_rx and abs(err.timestamp - time.time()) < 60   # epoch time
    assert int.from_bytes(nxt.data, "little") == n and stalled.rx_lost == 5


@pytest.mark.parametrize("bad", ["", "a/b", "with space", ".hidden", "x" * 33, 7])
def test_bad_channel_names_are_refused(bad):
    with pytest.raises(can.CanInitializationError, match=r"localcan channel .*expected 1-32 letters"):
        can.Bus(interface="localcan", channel=bad)


def test_daemon_open_names_the_channel(tmp_path):
    from stoftsmc_base.errors import DriveError
    from stoftsmc_drivers.buses import open_buses
    from tests.helpers.drive_rig import make_config

    cfg = make_config("localcan", (f"ok{os.getpid()}", "no/slash"))
    with pytest.raises(DriveError, match=r"bus\.channels\.can1: cannot open localcan channel 'no/slash'"):
        open_buses(cfg.bus)
    assert _members(f"ok{os.getpid()}") == 0          # the channel opened first was closed again


def test_can_logger_sees_frames(channel, buses):
    logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "localcan", "-c", channel],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(logger.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        t_end = time.monotonic() + WAIT_S
        while _members(channel) == 0 and time.monotonic() < t_end:   # wait for the logger to join
            time.sleep(0.05)
        a = buses(channel)
        a.send_batch([can.Message(arbitration_id=0x5A1, data=b"\xde\xad", is_extended_id=False),
                      can.Message(arbitration_id=0x5A2, data=b"\xbe\xef", is_extended_id=False)])
        while sum("5a1" in ln.lower() or "5a2" in ln.lower() for ln in lines) < 2 and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        logger.send_signal(signal.SIGINT)
        try:
            logger.wait(WAIT_S)
        except subprocess.TimeoutExpired:
            logger.kill()
        reader.join(5)
    text = "".join(lines)
    assert "ID:      5a1" in text and "de ad" in text and "ID:      5a2" in text and "be ef" in text, text


def test_registry_file_goes_with_the_last_node(channel, buses):
    """A clean shutdown of the last node removes the file; a killed last node's file goes at the next join."""
    a = buses(channel)
    assert os.path.exists(registry_path(channel))
    a.shutdown()
    assert not os.path.exists(registry_path(channel))
    victim, _ = _node(channel, 0x181, 0)
    victim.send_signal(signal.SIGKILL)
    victim.wait(WAIT_S)
    assert os.path.exists(registry_path(channel))
    buses(channel + "-other")
    assert not os.path.exists(registry_path(channel))


def test_sender_does_not_wait_for_a_held_registry_lock(channel, buses):
    """A process stopped while holding the registry lock (mid-join) must not stall a sender's reaping."""
    import fcntl

    sender, receiver = buses(channel), buses(channel)
    victim, slot = _node(channel, 0x181, 0)
    sender.send(can.Message(arbitration_id=0x1, is_extended_id=False))   # connects to the victim
    assert receiver.recv(WAIT_S).arbitration_id == 0x1
    victim.send_signal(signal.SIGKILL)
    victim.wait(WAIT_S)
    fd = os.open(registry_path(channel), os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)                 # the stopped holder
        sender.send(can.Message(arbitration_id=0x2, is_extended_id=False))
        assert receiver.recv(WAIT_S).arbitration_id == 0x2
        assert _members_unlocked(channel) >> slot & 1  # not reaped: the lock was taken
    finally:
        os.close(fd)
    sender.send(can.Message(arbitration_id=0x3, is_extended_id=False))
    assert receiver.recv(WAIT_S).arbitration_id == 0x3
    assert not _members(channel) >> slot & 1           # reaped once the lock was free


def _members_unlocked(channel: str) -> int:
    """The slot bitmap read straight from the file (no lock taken)."""
    import struct

    with open(registry_path(channel), "rb") as f:
        return struct.unpack("<8sQQ", f.read(24))[2]


def test_python_can_conventions_timestamp_is_rx_channel(channel, buses):
    """python-can: Message.timestamp is absolute (epoch) time; is_rx False only for the own echo."""
    a, b = buses(channel, receive_own_messages=True), buses(channel)
    t0 = time.time()
    a.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
    got, echo = b.recv(WAIT_S), a.recv(WAIT_S)
    t1 = time.time()
    assert t0 <= got.timestamp <= t1 and t0 <= echo.timestamp <= t1      # epoch seconds, not monotonic
    assert got.is_rx and not echo.is_rx and got.channel == echo.channel == channel


def test_send_periodic_sends_until_stopped(channel, buses):
    a, b = buses(channel), buses(channel)
    task = a.send_periodic(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False), 0.01)
    got = _frames(b, 5)
    task.stop()
    assert [m.arbitration_id for m in got] == [0x080] * 5
    while b.recv(0.1) is not None:        # what was on its way when stopped
        pass
    assert b.recv(0.3) is None            # stopped: nothing more


def _drain_all(bus, n: int) -> list[tuple]:
    """``bus.drain`` until ``n`` frames came: ("data", id, payload) or ("msg", the can.Message)."""
    import select

    got: list[tuple] = []
    t_end = time.monotonic() + WAIT_S
    while len(got) < n and time.monotonic() < t_end:
        select.select([bus.fileno()], [], [], 0.5)
        bus.drain(lambda cob, data: got.append(("data", cob, data)), lambda m: got.append(("msg", m)))
    return got


def test_drain_hands_data_frames_over_as_id_and_payload_and_the_rest_as_messages(channel, buses):
    a, b = buses(channel), buses(channel)
    a.send_batch([can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False),
                  can.Message(arbitration_id=0x18FF0001, data=b"\x03", is_extended_id=True),
                  can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1, is_extended_id=False),
                  can.Message(arbitration_id=0x281, data=bytes(8), is_extended_id=False)])
    got = _drain_all(b, 4)
    assert [g[0] for g in got] == ["data", "msg", "msg", "data"]
    assert got[0][1:] == (0x181, b"\x01\x02") and got[3][1:] == (0x281, bytes(8))
    ext, rtr = got[1][1], got[2][1]
    assert (ext.arbitration_id, ext.is_extended_id, bytes(ext.data)) == (0x18FF0001, True, b"\x03")
    assert (rtr.arbitration_id, rtr.is_remote_frame, rtr.dlc, rtr.channel) == (0x701, True, 1, channel)
    assert b.drain(lambda *x: None, lambda m: None) == 0          # nothing left, nothing waited for


def test_drain_first_hands_over_the_rest_of_a_packet_recv_began(channel, buses):
    a, b = buses(channel), buses(channel)
    a.send_batch([can.Message(arbitration_id=i, data=bytes([i]), is_extended_id=False) for i in (1, 2, 3)])
    a.send(can.Message(arbitration_id=4, data=b"\x04", is_extended_id=False))
    assert b.recv(WAIT_S).arbitration_id == 1
    assert [g[1] for g in _drain_all(b, 3)] == [2, 3, 4]


def test_drain_reports_lost_packets_as_an_error_frame_before_the_next(channel, buses):
    sender, reader, stalled = buses(channel), buses(channel), buses(channel)
    n = 0
    while sender.tx_dropped < 3 and n < 200_000:
        sender.send(can.Message(arbitration_id=0x300, data=n.to_bytes(4, "little"), is_extended_id=False))
        assert reader.recv(WAIT_S) is not None
        n += 1
    kept = len(_drain_all(stalled, n - 3))
    sender.send(can.Message(arbitration_id=0x300, data=n.to_bytes(4, "little"), is_extended_id=False))
    err, nxt = _drain_all(stalled, 2)
    assert kept == n - 3 and err[0] == "msg" and err[1].is_error_frame and err[1].data[1] == 0x01
    assert nxt[:2] == ("data", 0x300) and int.from_bytes(nxt[2], "little") == n and stalled.rx_lost == 3


def test_frame_drain_reads_a_filtered_bus_through_recv(channel, buses):
    """python-can applies can_filters in recv(); drain() does not, so a filtered bus is read with recv()."""
    from stoftsmc_drivers.buses import frame_drain

    a = buses(channel)
    b = buses(channel, can_filters=[{"can_id": 0x180, "can_mask": 0x780, "extended": False}])
    got: list = []
    drain = frame_drain(b, lambda cob, data: got.append(cob), got.append)
    a.send_batch([can.Message(arbitration_id=i, is_extended_id=False) for i in (0x181, 0x201, 0x182)])
    t_end = time.monotonic() + WAIT_S
    while len(got) < 2 and time.monotonic() < t_end:
        drain()
        time.sleep(0.01)
    assert got == [0x181, 0x182]
