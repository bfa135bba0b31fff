"""Bus-load model against Linux include/linux/can/length.h, and the budget of the default bus."""

from __future__ import annotations

import pytest

from drivers.busload import bus_budget, check_bus_budget, frame_bits
from stoftsmc_daemon.config import parse_config
from stoftsmc_daemon.errors import ConfigError

from tests.test_drivers_support import config_dict, make_config


@pytest.mark.parametrize("dlc,ext,fd,plain,stuffed", [
    (8, False, False, 111, 135),      # length.h / DESIGN.md §5: classic 8-byte standard frame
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


def test_default_bus_budget_exact_shape_and_figures():
    cfg = make_config("udp_multicast", ("239.74.163.2", "239.74.163.3"))
    b = bus_budget(cfg)
    assert b["h"] == 0.001 and set(b["channels"]) == {"can0", "can1"}
    ch = b["channels"]["can0"]
    assert set(ch) == {"bitrate", "frames_per_tick", "bits_per_tick", "bits_per_tick_worst", "load", "load_worst"}
    assert ch["frames_per_tick"][0] == {"id": 128, "dlc": 0, "extended": False}
    ids = sorted(f["id"] for f in ch["frames_per_tick"])
    assert ids == [0x080, 0x181, 0x182, 0x183, 0x201, 0x202, 0x203, 0x281, 0x282, 0x283]
    # SYNC 47 + 3 x (TPDO1 6 B 95 + TPDO2 4 B 79 + RPDO1 4 B 79) = 806; worst 55 + 3 x (115 + 95 + 95) = 970
    assert ch["bits_per_tick"] == 806 and ch["bits_per_tick_worst"] == 970
    assert ch["load"] == pytest.approx(0.806) and ch["load_worst"] == pytest.approx(0.970)
    warnings = check_bus_budget(cfg)            # feasible, but above the 70 % advice
    assert len(warnings) == 2 and "can0" in warnings[0] and "97%" in warnings[0]


def test_six_drives_on_one_classic_channel_is_refused_naming_the_channel():
    d = config_dict("virtual", ("a", "b"))
    for i, drive in enumerate(d["bus"]["drives"]):
        drive["channel"], drive["node_id"] = "can0", i + 1
    cfg = parse_config(d)
    with pytest.raises(ConfigError, match=r"bus\.channels\.can0: worst-case load 189% is 89% over capacity \(19 frames"):
        check_bus_budget(cfg)


def test_lower_rate_fits_without_warning():
    d = config_dict("virtual", ("a", "b"), load_warn=0.8)
    d["h"] = 0.002
    d["gains"]["tuned"]["ftsmc"]["C1"] = 100.0
    cfg = parse_config(d)
    assert check_bus_budget(cfg) == []


def test_fd_channel_data_phase_is_faster():
    d = config_dict("virtual", ("a", "b"))
    d["bus"]["channels"]["can0"].update(fd=True, data_bitrate=5_000_000)
    b = bus_budget(parse_config(d))["channels"]
    # our PDOs stay classic frames, so FD capability alone changes nothing
    assert b["can0"]["load"] == pytest.approx(b["can1"]["load"])
