"""The simulated drives' steady cyclic SYNC in compiled kernels: the same bits as the per-drive path.

A SYNC while every drive is in its steady cyclic state changes nothing in any drive
but its setpoint and its sampled feedback; :class:`CyclicPath` does that SYNC for all
drives at once (:mod:`.cyclic_kernels`) instead of one drive's Python methods at a time
(``SimNode.apply_sync``, ``joint_torque``, ``tpdo_frames``, ``event_frames``). Steady
means, for every drive: NMT Operational, not silenced; Operation Enabled with its brake
open and settled (or still opening, its joint held, at a SYNC that does not end its
release time: the brakes-release rounds), or Switch on disabled with its brake closed
(power off before enable, torque 0: the start-up exchange check's rounds); no EMCY reset
pending, no statusword change held back by its inhibit time and none to send, the
heartbeat consumer not timing out now, the drive-layer PDO layout (RPDO1 controlword +
target torque, TPDO1 position + velocity, the statusword in TPDO2, every SYNC or on
change, the motor encoder 0x60E4:01 in TPDO3 or not at all), and a latched controlword
that keeps it in its state (enable operation; before enable anything but shutdown).
Anything else (the first SYNC, a fault, an injection, a remapped PDO, a SYNC gap past a
window) takes the per-drive path in :mod:`.simdrive`, which stays the reference:
``tests/test_sim_cyclic.py`` runs both on the same frames and compares every frame
and object. The objects a steady SYNC changes (0x6040, 0x6071, 0x6077, 0x6064, 0x606C,
0x60E4:01) are written when something first reads or writes one of them (:meth:`CyclicPath.settle`
from :class:`HotObj`): an SDO, the per-drive path, a wall-clock duty. While nothing does, as
between two steady SYNCs, the drives keep them in the kernels' arrays and the SYNC pays nothing
for the bookkeeping. Its statusword and 0x6061 need none: only a 402 transition changes them,
and the state setter and a written 0x6060 keep them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np

from ..cia402 import frames as c
from ..cia402.frames import NmtState, State
from . import cyclic_kernels as K
from . import power
from .node import SimNode
from .od_server import Obj

if TYPE_CHECKING:
    from .brake import DriveBrake

_SW_OE = power.statusword(State.OPERATION_ENABLED)
SW_OE_BYTES = c.TPDO2.pack(_SW_OE)
_SW_OFF = power.statusword(State.SWITCH_ON_DISABLED)
SW_OFF_BYTES = c.TPDO2.pack(_SW_OFF)
_APPLIED, _SAMPLED = 1, 2                # what settle() has still to write
_RPDO1_KEYS = [(c.OD_CONTROLWORD, 0), (c.OD_TARGET_TORQUE, 0)]
_TPDO1_KEYS = [(c.OD_POSITION_ACTUAL, 0), (c.OD_VELOCITY_ACTUAL, 0)]
_SW_KEYS = [(c.OD_STATUSWORD, 0)]
_TPDO3_KEYS = [(c.OD_ADDITIONAL_POSITION, 1)]
TX_TPDO1, TX_SW, TX_TPDO3 = range(3)     # what a synchronous TPDO of the layout carries
# the objects a steady SYNC reads or writes, _objs[j][0..9] in this order; [10] is 0x1016:1, [11] 0x60E4:1
_HOT = (c.OD_CONTROLWORD, c.OD_TARGET_TORQUE, c.OD_MODES_OF_OPERATION, c.OD_MODES_DISPLAY, c.OD_STATUSWORD,
        c.OD_POSITION_ACTUAL, c.OD_VELOCITY_ACTUAL, c.OD_TORQUE_ACTUAL, c.OD_MAX_TORQUE, c.OD_RATED_TORQUE)
_SETTLED = (0, 1, 5, 6, 7, 11)           # ... of those, the ones settle() writes: HotObj in the dictionary
H_CW, H_TARGET, H_POS, H_VEL, H_TORQUE, H_POS_M = range(6)     # their order in _hot[j]


class HotObj(Obj):
    """A dictionary object a steady SYNC writes lazily: any access first settles the path's last SYNC.

    The same fields and value as the :class:`~.od_server.Obj` it replaces; the cyclic path
    writes ``_v`` directly.
    """

    def __init__(self, obj: Obj, path: CyclicPath) -> None:
        self.__dict__.update(vars(obj))
        self._v: int = int(self.__dict__.pop("value"))
        self._path = path

    @property
    def value(self) -> int:
        if self._path._unsettled:
            self._path.settle()
        return self._v

    @value.setter
    def value(self, v: int) -> None:
        if self._path._unsettled:          # a write after the SYNC's values, not overwritten by them
            self._path.settle()
        self._v = v


def _layout(n: SimNode) -> tuple[int, list[tuple[int, int]], int | None] | None:
    """(RPDO1 COB-ID, [(TPDO COB-ID, TX_*)], event statusword COB-ID) when ``n`` has the
    drive layer's PDO layout, else None."""
    if len(n.rpdos) != 1:
        return None
    (rcob, (rst, rkeys)), = n.rpdos.items()
    if rkeys != _RPDO1_KEYS or rst.format != c.RPDO1.format:
        return None
    tx: list[tuple[int, int]] = []
    for cob, st, keys in n.tpdos:
        if keys == _TPDO1_KEYS and st.format == c.TPDO1.format:
            tx.append((cob, TX_TPDO1))
        elif keys == _SW_KEYS and st.format == c.TPDO2.format:
            tx.append((cob, TX_SW))
        elif keys == _TPDO3_KEYS and st.format == c.TPDO3.format:
            tx.append((cob, TX_TPDO3))
        else:
            return None
    kinds = [t for _, t in tx]
    if kinds.count(TX_TPDO1) != 1 or kinds.count(TX_TPDO3) > 1 or len(n.event_tpdos) > 1:
        return None
    ev = None
    for cob, st, keys, _inhibit in n.event_tpdos:
        if keys != _SW_KEYS or st.format != c.TPDO2.format:
            return None
        ev = cob
    return rcob, tx, ev


class CyclicPath:
    """Per-drive arrays and object references of the steady cyclic SYNC; see the module docstring."""

    def __init__(self, nodes: list[SimNode], channels: list[str]) -> None:
        self.nodes = nodes
        self.channels = channels
        nj = len(nodes)
        s = [n.scaling for n in nodes]
        # every per-drive quantity a row of one of two matrices (few arguments per kernel call)
        self.ints = np.zeros((K.I_ROWS, nj), dtype=np.int64)
        self.flts = np.zeros((K.F_ROWS, nj))
        self.ints[K.I_DIRECTION] = [x.direction for x in s]
        self.ints[K.I_OFFSET] = [x.offset_counts for x in s]
        self.flts[K.F_RAD_PER_COUNT] = [x.rad_per_count for x in s]
        self.flts[K.F_RAD_PER_MOTOR_COUNT] = [x.rad_per_motor_count for x in s]
        self.flts[K.F_TORQUE_CONSTANT] = [x.torque_constant for x in s]
        self.flts[K.F_CURRENT_LIMIT] = [x.current_limit for x in s]
        self.flts[K.F_JOINT_PER_MOTOR] = [x.joint_per_motor for x in s]
        self.present = self.ints[K.I_PRESENT]
        self.target = self.ints[K.I_TARGET]
        #: joint torques (N·m) written by :meth:`apply`; the simulated drive's setpoint array
        self.tau = self.flts[K.F_TAU]
        self.payload = np.zeros(8 * nj, dtype=np.uint8)
        self.payload_m = np.zeros(4 * nj, dtype=np.uint8)     # TPDO3s
        self._data = b""                     # payload as bytes, after sample()
        self._data_m = b""
        self._generation = -1
        self._ready = False
        self._unsettled = 0                  # _APPLIED | _SAMPLED: objects not yet written (settle())
        self._releasing: list[DriveBrake] = []   # brakes still opening, as of steady()
        self.all_on = False                  # [after steady()] every drive in Operation Enabled (none before enable)
        self._all_present = False            # present is all True (every RPDO1 latched at the last apply)
        self._enabled = [0] * nj             # ints[I_ENABLED] as a list, which steady() reads faster
        # the latched RPDO1 payloads, packed for apply_rpdo1: one buffer and its array view, reused
        self._raw = bytearray(4 * nj)
        self._raw_view = np.frombuffer(self._raw, dtype=np.uint8)

    def _bind(self) -> None:
        """Re-read the layouts and object references (after any drive compiled its PDOs or reset)."""
        self._objs: list[tuple[Obj, ...]] = []
        self._hot: list[tuple[HotObj, ...]] = []    # per drive, the objects settle() writes (H_*)
        self._latches: list[tuple[dict[int, bytes], int]] = []   # per drive, its RPDO latch and RPDO1 COB-ID
        self._tx: list[list[tuple[int, int]]] = []
        self._ev: list[int | None] = []
        self._ready = True
        for n in self.nodes:
            lay = _layout(n)
            if lay is None:
                self._ready = False
                return
            od = n.od
            keys = [(i, 0) for i in _HOT] + [(c.OD_HEARTBEAT_CONSUMER, 1), (c.OD_ADDITIONAL_POSITION, 1)]
            hot = []
            for i in _SETTLED:
                obj = od[keys[i]]
                if not (isinstance(obj, HotObj) and obj._path is self):
                    obj = od[keys[i]] = HotObj(obj, self)
                hot.append(obj)
            self._hot.append(tuple(hot))
            self._objs.append(tuple(od[k] for k in keys))
            self._latches.append((n._rpdo_latch, lay[0]))     # replaced only with a new generation
            self._tx.append(lay[1])
            self._ev.append(lay[2])
        # per channel, its drives' synchronous TPDOs in arbitration order (lowest COB-ID first)
        self._order: dict[str, list[tuple[int, int, int]]] = {ch: [] for ch in self.channels}
        for j, n in enumerate(self.nodes):
            for cob, kind in self._tx[j]:
                self._order[n.cfg.channel].append((cob, j, kind))
        for frames in self._order.values():
            frames.sort(key=lambda f: f[0])
        self._checks = []
        for j, n in enumerate(self.nodes):
            if n.brake is None:
                self._ready = False
                return
            ev = self._ev[j]
            hb = self._objs[j][10].value & 0xFFFF           # 0x1016:1 consumer time (ms), written by SDO only
            self._checks.append((n, n.brake, None if ev is None else n._ev_last, ev or 0, hb / 1000.0 if hb else None))
        for j, o in enumerate(self._objs):                 # written only by SDO (which bumps the generation)
            self.ints[K.I_MAX_TORQUE, j] = o[8].value
            self.ints[K.I_RATED, j] = o[9].value

    def steady(self, now: float, releasing: bool = False) -> bool:
        """Every drive in its steady cyclic state (see the module docstring) at wall time ``now``.

        ``releasing``: a drive whose brake is still opening (commanded open, closed for at least
        this SYNC and the next: its countdown does not end now) counts as steady too; its joint
        stays held, and :meth:`apply` counts its brake down as ``DriveBrake.step`` would.
        """
        if self._generation != SimNode.generation:
            self._generation = SimNode.generation
            self._bind()
        if not self._ready:
            return False
        oe, off, op = State.OPERATION_ENABLED, State.SWITCH_ON_DISABLED, NmtState.OPERATIONAL
        rel = self._releasing
        rel.clear()
        enabled, on = self.ints[K.I_ENABLED], self._enabled
        all_on = True
        for j, (n, b, ev_last, ev, hb_s) in enumerate(self._checks):
            if (n.nmt != op or n.silent or n._pending_emcy_reset or n.next_event_s is not None
                    or len(n._rpdo_latch) > 1):
                return False
            state = n._state
            if state == oe:
                if b.set_brake or (ev_last is not None and ev_last[ev][0] != SW_OE_BYTES):
                    return False
                if b.closed or b._left:
                    if not (releasing and b.closed and b._left >= 2):
                        return False
                    rel.append(b)
                if not on[j]:
                    on[j] = enabled[j] = 1
            elif state == off:              # power off, the brake holding: before enable
                if not (b.set_brake and b.closed) or b._left or \
                        (ev_last is not None and ev_last[ev][0] != SW_OFF_BYTES):
                    return False
                if on[j]:
                    on[j] = enabled[j] = 0
                all_on = False
            else:
                return False
            seen = n._master_seen_s                         # the heartbeat consumer would fire now
            if hb_s is not None and seen is not None and now - seen > hb_s:
                return False
        self.all_on = all_on
        return True

    def apply(self) -> bool:
        """[steady] Latch every drive's RPDO1 into its setpoint and compute the joint torques (``tau``);
        the objects are written at :meth:`settle`.

        False, with nothing changed, when a controlword would make a 402 transition: nothing this
        call writes is read by a later :meth:`settle` of the last SYNC.
        """
        present, objs, raw_buf, latches = self.present, self._objs, self._raw, self._latches
        if self._all_present:                # the usual SYNC: every drive's RPDO1 latched
            # taken out of the latches (each holds at most its RPDO1 in steady()), put back if refused
            raws = [latch.pop(cob, None) for latch, cob in latches]
            every = None not in raws
            if every:
                raw_buf[:] = b"".join(cast("list[bytes]", raws))
                if K.apply_rpdo1(self._raw_view, self.ints, self.flts):
                    return self._applied()
            for (latch, cob), raw in zip(latches, raws):
                if raw is not None:
                    latch[cob] = raw
            if every:                        # refused: a controlword makes a 402 transition
                return False
        # A drive without its RPDO1 (lost, or the SYNC after): it applies the objects as they stand,
        # so the last SYNC is settled first; present changes, which a later settle() reads.
        self.settle()
        target = self.target
        latched = []
        i = 0
        for j, (latch, cob) in enumerate(latches):
            raw = latch.get(cob)
            if raw is not None:
                present[j] = True
                raw_buf[i:i + 4] = raw
                i += 4
                latched.append(latch)
            else:
                present[j] = False
                if not K.keeps_state(objs[j][0].value, self.ints[K.I_ENABLED, j]):   # e.g. by SDO: a transition
                    return False
                target[j] = objs[j][1].value
        self._all_present = bool(present.all())
        if not K.apply_rpdo1(self._raw_view, self.ints, self.flts):
            return False
        for latch in latched:
            latch.clear()
        return self._applied()

    def _applied(self) -> bool:
        for b in self._releasing:                        # DriveBrake.step, Operation Enabled kept
            b._left -= 1
        self._unsettled |= _APPLIED
        return True

    def sample(self, q: np.ndarray, v: np.ndarray, qm: np.ndarray, held: np.ndarray) -> bool:
        """[steady] Sample positions and velocities into TPDO1 payloads, motor angles into TPDO3 payloads
        (the objects at :meth:`settle`); False if not finite."""
        ints = self.ints
        if not K.encode_tpdo1(q, v, qm, held, ints, self.flts, self.payload, self.payload_m):
            return False
        self._data = self.payload.tobytes()
        self._data_m = self.payload_m.tobytes()
        self._unsettled |= _SAMPLED
        return True

    def settle(self) -> None:
        """Write what :meth:`apply` and :meth:`sample` computed into the drives' objects.

        Called by a :class:`HotObj` when one of them is read or written, and by the simulated
        drive before the per-drive path, so that whatever reads a drive's dictionary (an SDO
        upload, the per-drive path, a test) sees it as the per-drive path leaves it.
        """
        done, self._unsettled = self._unsettled, 0
        if not done:
            return
        ints, hot = self.ints, self._hot
        if done & _APPLIED:
            pres, cws, targets = ints[K.I_PRESENT].tolist(), ints[K.I_CW].tolist(), self.target.tolist()
            actual = ints[K.I_TORQUE_ACTUAL].tolist()
            for j, n in enumerate(self.nodes):
                h = hot[j]
                if pres[j]:
                    h[H_CW]._v = cws[j]
                    h[H_TARGET]._v = targets[j]
                n._prev_cw = h[H_CW]._v
                h[H_TORQUE]._v = actual[j]
        if done & _SAMPLED:
            pos, vel, posm = ints[K.I_POS].tolist(), ints[K.I_VEL].tolist(), ints[K.I_POS_M].tolist()
            for j, h in enumerate(hot):
                h[H_POS]._v = pos[j]
                h[H_VEL]._v = vel[j]
                h[H_POS_M]._v = posm[j]

    def _payload(self, j: int, kind: int) -> bytes:
        if kind == TX_TPDO1:
            return self._data[8 * j:8 * j + 8]
        if kind == TX_TPDO3:
            return self._data_m[4 * j:4 * j + 4]
        return SW_OE_BYTES if self._enabled[j] else SW_OFF_BYTES

    def drive_frames(self, j: int) -> list[tuple[int, bytes]]:
        """[after sample] Drive ``j``'s synchronous TPDOs, in its PDO order."""
        return [(cob, self._payload(j, kind)) for cob, kind in self._tx[j]]

    def all_frames(self, out: dict[str, list[tuple[int, bytes]]], skip: np.ndarray | None) -> None:
        """[after sample] Every channel's synchronous TPDOs in arbitration order into ``out[channel]``;
        drives in ``skip`` left out."""
        data = self._data
        if skip is None:                 # the usual SYNC: TPDO1s inline
            for channel, order in self._order.items():
                out[channel] = [(cob, data[8 * j:8 * j + 8]) if kind == TX_TPDO1 else (cob, self._payload(j, kind))
                                for cob, j, kind in order]
        else:
            for channel, order in self._order.items():
                out[channel] = [(cob, self._payload(j, kind)) for cob, j, kind in order if not skip[j]]
