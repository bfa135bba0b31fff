"""Bus-load model against Linux include/linux/can/length.h, and the budget of the default bus."""

from __future__ import annotations

import pytest

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.config import parse_config
from stoftsmc_drivers.busload import bus_budget, check_bus_budget, frame_bits
from tests.helpers.drive_rig import config_dict, make_config


@pytest.mark.parametrize("dlc,ext,fd,plain,stuffed", [
    (8, False, False, 111, 135),      # Linux include/linux/can/length.h: classic 8-byte standard frame
    (0, False, False, 47, 55),        # SYNC
    (8, True, False, 131, 160),       # CAN_FRAME_LEN_MAX is (131 bits -> 17 bytes)
    (64, True, True, 41 + 512 + 33 + 12, None),
    (8, False, True, 22 + 64 + 28 + 12, None),
])
def test_frame_bits_as_length_h(dlc, ext, fd, plain, stuffed):
    assert frame_bits(dlc, extended=ext, fd=fd) == plain
    if stuffed is not None:
        assert frame_bits(dlc, extended=ext, fd=fd, stuffing=True) == stuffed


def test_can_frame_len_max_bytes():
    # CAN_FRAME_LEN_MAX = can_frame_bytes(false, true, false, 8) = 17; CANFD_FRAME_LEN_MAX = 75 (598 bits)
    assert -(-frame_bits(8, extended=True) // 8) == 17
    assert -(-frame_bits(64, extended=True, fd=True) // 8) == 75


KEYS = {"bitrate", "frames_per_tick", "bits_per_tick", "bits_per_tick_worst", "load", "load_worst"}


def test_dual_encoder_drives_add_tpdo3_and_three_of_them_overload_a_channel():
    # the default: feedback dual, the motor encoder 0x60E4:01 in TPDO3 (4 B) every SYNC
    cfg = make_config("udp_multicast", ("239.74.163.2", "239.74.163.3"))
    ch = bus_budget(cfg.bus, cfg.h)["channels"]["can0"]
    assert sorted((f["id"], f["dlc"]) for f in ch["frames_per_tick"]) == [
        (0x080, 1), (0x181, 8), (0x182, 8), (0x183, 8), (0x201, 4), (0x202, 4), (0x203, 4),
        (0x381, 4), (0x382, 4), (0x383, 4)]
    # 625 + 3 x TPDO3 4 B 79 = 862; worst 755 + 3 x 95 = 1040: over one 1 ms tick at 1 Mbit/s
    assert ch["bits_per_tick"] == 862 and ch["bits_per_tick_worst"] == 1040
    with pytest.raises(ConfigError, match=r"bus\.channels\.can0: worst-case load 104% is 4% over capacity \(10 frames"):
        check_bus_budget(cfg.bus, cfg.h)
    for other in ({"feedback": "link"}, {"feedback": "motor"}, {"motor_position_pdo": False}):
        d = config_dict("udp_multicast", ("239.74.163.2", "239.74.163.3"), cia402=other)
        d["controller"]["law"] = "sto-ftsmc-dc"        # the elastic law refuses one-encoder feedback
        cfg = parse_config(d)
        assert bus_budget(cfg.bus, cfg.h)["channels"]["can0"]["bits_per_tick"] == 625, other


def test_default_bus_budget_exact_shape_and_figures():
    # one encoder's feedback in TPDO1 (the 0x60E4 TPDO3 of dual-encoder drives unmapped: demo.yaml's choice)
    cfg = make_config("udp_multicast", ("239.74.163.2", "239.74.163.3"), cia402={"motor_position_pdo": False})
    b = bus_budget(cfg.bus, cfg.h)
    assert b["h"] == 0.001 and set(b["channels"]) == {"can0", "can1"}
    assert set(b) == {"h", "channels", "note"}
    ch = b["channels"]["can0"]
    # the keys check-config's JSON promises, plus the event-driven frames kept apart
    assert set(ch) == KEYS | {"event_frames", "load_worst_with_events"}
    assert ch["frames_per_tick"][0] == {"id": 128, "dlc": 1, "extended": False}   # SYNC: the counter
    # per tick: SYNC + 3 x (TPDO1 position+velocity 8 B, RPDO1 4 B) = 7 frames
    assert sorted((f["id"], f["dlc"]) for f in ch["frames_per_tick"]) == [
        (0x080, 1), (0x181, 8), (0x182, 8), (0x183, 8), (0x201, 4), (0x202, 4), (0x203, 4)]
    # SYNC 1 B 55 + 3 x (TPDO1 8 B 111 + RPDO1 4 B 79) = 625; worst 65 + 3 x (135 + 95) = 755
    assert ch["bits_per_tick"] == 625 and ch["bits_per_tick_worst"] == 755
    assert ch["load"] == pytest.approx(0.625) and ch["load_worst"] == pytest.approx(0.755)
    # statusword TPDO2 (2 B, 63 bits / 75 worst) only on a state change: listed apart, not counted
    assert [(f["id"], f["dlc"]) for f in ch["event_frames"]] == [(0x281, 2), (0x282, 2), (0x283, 2)]
    assert all("statusword on change" in f["trigger"] and "inhibit 1 ms" in f["trigger"] for f in ch["event_frames"])
    assert ch["load_worst_with_events"] == pytest.approx(0.755 + 3 * 0.075)
    assert "per-tick frames only" in b["note"] and "event-driven frames excluded" in b["note"]
    warnings = check_bus_budget(cfg.bus, cfg.h)            # feasible, but worst case above the 70 % advice
    assert len(warnings) == 2 and "can0" in warnings[0] and "76% (nominal 62%)" in warnings[0]
    assert "3 event-driven statusword frame(s) excluded (all in one tick: 98% worst case)" in warnings[0]


def test_statusword_every_sync_is_the_old_ten_frame_budget():
    cfg = make_config("udp_multicast", ("239.74.163.2", "239.74.163.3"),
                      cia402={"statusword": "every_sync", "motor_position_pdo": False})
    b = bus_budget(cfg.bus, cfg.h)
    ch = b["channels"]["can1"]
    ids = sorted(f["id"] for f in ch["frames_per_tick"])
    assert ids == [0x080, 0x181, 0x182, 0x183, 0x201, 0x202, 0x203, 0x281, 0x282, 0x283]
    # SYNC 55 + 3 x (TPDO1 8 B 111 + TPDO2 2 B 63 + RPDO1 4 B 79) = 814; worst 65 + 3 x (135 + 75 + 95) = 980
    assert ch["bits_per_tick"] == 814 and ch["bits_per_tick_worst"] == 980
    assert ch["event_frames"] == [] and ch["load_worst_with_events"] == pytest.approx(ch["load_worst"])
    assert "no event-driven frames" in b["note"]
    warnings = check_bus_budget(cfg.bus, cfg.h)
    assert len(warnings) == 2 and "98% (nominal 81%)" in warnings[1] and "event-driven" not in warnings[1]


def test_six_drives_on_one_classic_channel_is_refused_naming_the_channel():
    d = config_dict("virtual", ("a", "b"), cia402={"motor_position_pdo": False})
    for i, drive in enumerate(d["bus"]["drives"]):
        drive["channel"], drive["node_id"] = "can0", i + 1
    cfg = parse_config(d)
    with pytest.raises(ConfigError, match=r"bus\.channels\.can0: worst-case load 144% is 45% over capacity \(13 frames"):
        check_bus_budget(cfg.bus, cfg.h)


def test_four_drives_fit_but_a_tick_with_every_statusword_event_does_not():
    d = config_dict("virtual", ("a", "b"), cia402={"motor_position_pdo": False})
    for i, drive in enumerate(d["bus"]["drives"]):
        drive["channel"], drive["node_id"] = ("can0", i + 1) if i < 4 else ("can1", i - 3)
    cfg = parse_config(d)
    ch = bus_budget(cfg.bus, cfg.h)["channels"]["can0"]
    # 65 + 4 x (135 + 95) = 985 worst per tick; + 4 x 75 for all four statuswords = 1285
    assert ch["load_worst"] == pytest.approx(0.985) and ch["load_worst_with_events"] == pytest.approx(1.285)
    warnings = [w for w in check_bus_budget(cfg.bus, cfg.h) if w.startswith("bus.channels.can0")]
    assert len(warnings) == 2
    assert "all 4 drives change state needs 128%" in warnings[1] and "arrive a tick late" in warnings[1]


def test_lower_rate_fits_without_warning():
    d = config_dict("virtual", ("a", "b"), load_warn=0.8)
    d["h"] = 0.002
    d["gains"]["tuned"]["ftsmc"]["C1"] = 100.0
    cfg = parse_config(d)
    assert check_bus_budget(cfg.bus, cfg.h) == []


def test_fd_channel_data_phase_is_faster():
    d = config_dict("virtual", ("a", "b"))
    d["bus"]["channels"]["can0"].update(fd=True, data_bitrate=5_000_000)
    cfg = parse_config(d)
    b = bus_budget(cfg.bus, cfg.h)["channels"]
    # our PDOs stay classic frames, so FD capability alone changes nothing
    assert b["can0"]["load"] == pytest.approx(b["can1"]["load"])
