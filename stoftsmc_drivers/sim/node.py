"""One simulated CiA 402 drive: object dictionary, SDO server, NMT, PDOs, power state machine, heartbeat.

Pure logic, no bus: every handler takes a frame's payload and returns the frames to send as
``(cob_id, bytes)``; :mod:`stoftsmc_drivers.sim.drive` owns the buses, the clock and the plant.
What a real drive would refuse is refused the way a drive does (SDO abort, EMCY, silently
ignored) and counted in ``rejected``.

The dictionary comes from ``drivers/eds/stoftsmc-simdrive.eds``, the SDO server is canopen's
(:mod:`.od_server`), so the master's SDO client and this server share no code of this project;
what a write may be is :mod:`.od_rules`. SDO and PDOs address the same objects: 0x6041 follows
the 402 state at once (right in every NMT state), 0x6061 follows a written 0x6060 at once,
0x6064/0x606C (and 0x60E4:01, the motor encoder) hold the last sample (every SYNC, and power-on). Modelled: synchronous PDOs
(types 0-240, applied/sent on every SYNC); event-driven RPDOs (254/255, in effect on
reception; a setpoint still acts from the next SYNC); event-driven TPDOs (254/255) sent when
the packed value of their mapped objects changes, never twice within the inhibit time
(0x1800+k:03, 100 µs units; a change inside it goes out when it expires), and once on entering
NMT Operational; types 241-253 (RTR-only) refused (abort 0x06090030), as is an inhibit-time
write while the PDO is valid; re-mapping only in NMT pre-operational with the PDO disabled, an
RPDO mapping writable objects only; the 402 state machine (:mod:`.power`), one transition per
SYNC and per controlword written between SYNCs, quick stop and fault reaction ending at a SYNC;
heartbeat producer (0x1017) and one consumer (0x1016:1).
"""

from __future__ import annotations

from collections import Counter
from typing import TYPE_CHECKING

from ..bus_config import DriveConfig
from ..cia402 import emcy
from ..cia402 import frames as c
from ..cia402.frames import NmtCommand, NmtState, State
from ..units import JointScaling
from . import od_rules, od_server, power
from .od_server import Obj
from .services import EMCY_HEARTBEAT, EMCY_NMT, ERR_REG_COMM, ERR_REG_CURRENT, ERR_REG_GENERIC, Services

if TYPE_CHECKING:
    from .brake import DriveBrake

EMCY_PDO_LENGTH = 0x8210
_SAMPLED = ((c.OD_POSITION_ACTUAL, 0), (c.OD_VELOCITY_ACTUAL, 0), (c.OD_ADDITIONAL_POSITION, 1))
_NO_FRAMES: list[tuple[int, bytes]] = []     # shared, never appended to


__all__ = ["EMCY_HEARTBEAT", "ERR_REG_COMM", "ERR_REG_CURRENT", "ERR_REG_GENERIC", "SimNode"]


class SimNode(Services):
    """One drive; ``joint`` is its index in the config, ``scaling`` its units."""

    # bumped when any drive's PDO tables are compiled (a reset compiles too) or an SDO writes
    # its dictionary: what .sim_cyclic and .simdrive keep of the drives is then re-read
    generation = 0

    def __init__(self, d: DriveConfig):
        self.cfg = d
        self.node_id = d.node_id
        self.joint = d.joint
        self.scaling = JointScaling.from_drive(d)
        self.rejected: Counter[str] = Counter()
        self.silent = False            # fault injection: sends nothing at all
        self._server = od_server.OdServer(self.node_id, od_rules.eds_of(self.node_id), lambda: self.od,
                                          self._sdo_write)
        self.brake: DriveBrake | None = None   # a DriveBrake (drivers/brake.py): automatic brake control, or none
        self._reset_all()

    @property
    def state(self) -> State:
        """The CiA 402 power state; 0x6041 in the dictionary follows every change at once."""
        return self._state

    @state.setter
    def state(self, s: State) -> None:
        self._state = s
        self.od[(c.OD_STATUSWORD, 0)].value = power.statusword(s)

    # ------------------------------------------------------------------ resets
    def _reset_all(self) -> None:
        old = getattr(self, "od", None)
        self.od = od_rules.default_od(self.node_id, self.cfg)
        if old is not None:                  # the encoder reads the arm through an application reset
            for key in _SAMPLED:
                self.od[key].value = old[key].value
        self._server.reset()
        self._reset_runtime()

    def _reset_communication(self) -> None:
        fresh = od_rules.default_od(self.node_id, self.cfg)
        for key, obj in fresh.items():
            if 0x1000 <= key[0] <= 0x1FFF:
                self.od[key] = obj
        self._server.reset(0x1000, 0x1FFF)
        self._reset_runtime(keep_402=True)

    def _reset_runtime(self, keep_402: bool = False) -> None:
        self.nmt = NmtState.PRE_OPERATIONAL
        if not keep_402:
            self.state = State.SWITCH_ON_DISABLED
            self._prev_cw = 0
        self._rpdo_latch: dict[int, bytes] = {}
        self._pending_emcy_reset = False
        self._master_seen_s: float | None = None
        self._hb_next_s = 0.0
        self._compile()

    # ------------------------------------------------------------------ PDO mapping
    def _compile(self) -> None:
        """Precompile the enabled PDOs (:func:`.od_rules.compile_pdos`)."""
        SimNode.generation += 1
        self.rpdos, self.event_rpdos, self.tpdos, self.event_tpdos = od_rules.compile_pdos(self.od)
        # cob -> (payload sent, when)
        self._ev_last: dict[int, tuple[bytes | None, float]] = {e[0]: (None, float("-inf")) for e in self.event_tpdos}
        self.next_event_s: float | None = None      # a change held back by the inhibit time is due then

    # ------------------------------------------------------------------ NMT (CiA 301 §7.2.8.3.1)
    def on_nmt(self, cmd: int, now_s: float = 0.0) -> list[tuple[int, bytes]]:
        if cmd == NmtCommand.START:
            was = self.nmt
            self.nmt = NmtState.OPERATIONAL
            if was != NmtState.OPERATIONAL:
                return self.event_frames(now_s, force=True)   # the master gets a current statusword
        elif cmd == NmtCommand.STOP:
            self.nmt = NmtState.STOPPED
            self.abort_connection(EMCY_NMT)      # an EMCY is not sent in Stopped
        elif cmd == NmtCommand.PRE_OPERATIONAL:
            self.nmt = NmtState.PRE_OPERATIONAL
        elif cmd == NmtCommand.RESET_NODE:
            self._reset_all()                    # the 402 state restarts in Switch on disabled
            return self._out(c.HEARTBEAT_BASE, bytes([NmtState.BOOTUP]))
        elif cmd == NmtCommand.RESET_COMMUNICATION:
            self._reset_communication()          # keeps the 402 state, so 0x6007 decides
            out = self._out(c.HEARTBEAT_BASE, bytes([NmtState.BOOTUP]))
            if self.abort_connection(EMCY_NMT):
                out += self._out(c.EMCY_BASE, emcy.encode(EMCY_NMT, ERR_REG_COMM))
            return out
        else:
            self.rejected["nmt command"] += 1
        return []

    # ------------------------------------------------------------------ SDO server (CiA 301 §7.2.4.3)
    def on_sdo(self, data: bytes) -> list[tuple[int, bytes]]:
        if self.nmt == NmtState.STOPPED:
            return []                      # no SDO in Stopped
        if len(data) != 8:
            self.rejected["sdo length"] += 1
            return []                      # not even an index to abort on
        out = self._server.request(bytes(data))
        for _, resp in out:
            if resp[0] == 0x80:
                self.rejected[f"sdo abort 0x{int.from_bytes(resp[4:8], 'little'):08X}"] += 1
        return [] if self.silent else out + self.pending_emcy_reset()    # a fault reset by SDO

    def _sdo_write(self, index: int, sub: int, obj: Obj, value: int) -> int:
        """A download canopen's server decoded (object exists, writable, right length): 0 or an abort code.

        The same objects the PDOs read and write: a controlword is evaluated at once (one transition,
        :mod:`.power`), a mode of operation shows in 0x6061 at once.
        """
        err = od_rules.check_write(self.od, self.nmt, index, sub, obj, value)
        if err:
            return err
        SimNode.generation += 1
        if 0x1400 <= index <= 0x1BFF:
            obj.value = value
            self._compile()
        else:
            self._write((index, sub), obj, value)
        return 0

    def _write(self, key: tuple[int, int], obj: Obj, value: int) -> None:
        """An object written between SYNCs (SDO, event-driven RPDO): a controlword is evaluated at once,
        a mode of operation shows in 0x6061 at once."""
        obj.value = value
        if key == (c.OD_CONTROLWORD, 0) and self.state not in power.TIMED:
            prev = self.state
            self._step_402(value)
            if self.brake is not None:                  # no time passes: the brake's delays run on SYNCs
                self.state = self.brake.step(prev, self.state, elapsed=0)
        elif key == (c.OD_MODES_OF_OPERATION, 0):
            self.od[(c.OD_MODES_DISPLAY, 0)].value = value

    # ------------------------------------------------------------------ PDOs
    def on_rpdo(self, cob_id: int, data: bytes) -> list[tuple[int, bytes]]:
        """Latch a synchronous RPDO for the next SYNC, apply an event-driven one (254/255) now; wrong
        length -> EMCY 0x8210 (CiA 301)."""
        if self.nmt != NmtState.OPERATIONAL:
            self.rejected["rpdo not operational"] += 1
            return []
        pdo = self.rpdos.get(cob_id)
        if pdo is not None and len(data) == pdo[0].size:      # the usual frame: a synchronous RPDO, latched
            self._rpdo_latch[cob_id] = bytes(data)
            return _NO_FRAMES
        pdo = pdo or self.event_rpdos.get(cob_id)
        if pdo is None:
            self.rejected["rpdo disabled"] += 1
            return []
        if len(data) != pdo[0].size:
            self.rejected["rpdo length"] += 1
            return self._out(c.EMCY_BASE, emcy.encode(EMCY_PDO_LENGTH, ERR_REG_COMM))
        if cob_id in self.rpdos:
            self._rpdo_latch[cob_id] = bytes(data)
            return []
        for key, val in zip(pdo[1], pdo[0].unpack(data)):      # event-driven: in effect on reception
            obj = self.od[key]
            if od_rules.check_write(self.od, self.nmt, key[0], key[1], obj, val):
                self.rejected["rpdo value"] += 1             # a value an SDO would be refused: ignored
            else:
                self._write(key, obj, val)
        SimNode.generation += 1
        return []

    def apply_sync(self, now_s: float) -> list[tuple[int, bytes]]:
        """SYNC: apply latched RPDOs, run one 402 transition, check the heartbeat consumer."""
        out: list[tuple[int, bytes]] = []
        if self.nmt == NmtState.OPERATIONAL:
            for cob, raw in self._rpdo_latch.items():
                st, keys = self.rpdos[cob]
                for key, val in zip(keys, st.unpack(raw)):
                    self.od[key].value = val
        self._rpdo_latch.clear()
        prev = self.state
        self._step_402(self.od[(c.OD_CONTROLWORD, 0)].value)
        if self.brake is not None:
            self.state = self.brake.step(prev, self.state)
        out += self.check_consumer(now_s)
        return out

    def _step_402(self, cw: int) -> None:
        """One evaluation of controlword ``cw`` (:func:`.power.transition`); a fault reset clears the error."""
        od = self.od
        s = power.transition(self.state, cw, self._prev_cw, od[(c.OD_MODES_OF_OPERATION, 0)].value)
        self._prev_cw = cw
        if self.state == State.FAULT and s != State.FAULT:
            od[(c.OD_ERROR_REGISTER, 0)].value = 0
            od[(c.OD_ERROR_CODE, 0)].value = 0
            self._pending_emcy_reset = True
        self.state = s
        od[(c.OD_MODES_DISPLAY, 0)].value = od[(c.OD_MODES_OF_OPERATION, 0)].value

    def joint_torque(self) -> float:
        """N·m at the joint this drive applies until the next SYNC (0 unless Operation Enabled)."""
        if self.state != State.OPERATION_ENABLED:
            self.od[(c.OD_TORQUE_ACTUAL, 0)].value = 0
            return 0.0
        lim = min(self.od[(c.OD_MAX_TORQUE, 0)].value, 32767)
        permille = max(-lim, min(lim, self.od[(c.OD_TARGET_TORQUE, 0)].value))
        rated = self.od[(c.OD_RATED_TORQUE, 0)].value / 1000.0           # N·m at the motor
        s = self.scaling
        current = permille / 1000.0 * rated / s.torque_constant
        current = max(-s.current_limit, min(s.current_limit, current))     # the power stage's own limit
        self.od[(c.OD_TORQUE_ACTUAL, 0)].value = round(current * s.torque_constant / rated * 1000.0)
        return s.current_to_joint_torque(current)

    def sample(self, q_true: float, v_meas: float, qm: float | None = None) -> None:
        """The encoder into 0x6064 (counts of the angle), the drive's velocity into 0x606C (counts/s) and
        the motor encoder's angle ``qm`` (rad, joint side; None: the same angle as 0x6064's) into
        0x60E4:01 (counts of ``motor_counts_per_rev``)."""
        s, od = self.scaling, self.od
        od[(c.OD_POSITION_ACTUAL, 0)].value = s.rad_to_counts(q_true)
        od[(c.OD_VELOCITY_ACTUAL, 0)].value = s.rad_per_s_to_counts_per_s(v_meas)
        od[(c.OD_ADDITIONAL_POSITION, 1)].value = s.rad_to_motor_counts(q_true if qm is None else qm)

    def tpdo_frames(self, q_true: float, v_meas: float, qm: float | None = None) -> list[tuple[int, bytes]]:
        """SYNC: sample (0x6041, 0x6064 from the position, 0x606C from the drive's velocity, 0x60E4:01 from the
        motor angle), pack the synchronous TPDOs."""
        od = self.od
        self.sample(q_true, v_meas, qm)
        if self.nmt != NmtState.OPERATIONAL or self.silent:
            return []
        return [(cob, st.pack(*[od[k].value for k in keys])) for cob, st, keys in self.tpdos]

    def event_frames(self, now_s: float, force: bool = False) -> list[tuple[int, bytes]]:
        """Event-driven TPDOs due at ``now_s``: mapped value changed since last sent (or ``force``), inhibit time over.

        A change inside the inhibit time is held back; ``next_event_s`` says when
        it is due (call again then). Nothing in any NMT state but Operational.
        """
        self.next_event_s = None
        if not self.event_tpdos or self.nmt != NmtState.OPERATIONAL or self.silent:
            return []
        od, out = self.od, []
        for cob, st, keys, inhibit in self.event_tpdos:
            payload = st.pack(*[od[k].value for k in keys])
            last, t_last = self._ev_last[cob]
            if payload == last and not force:
                continue
            due = t_last + inhibit
            if now_s < due:
                self.next_event_s = due if self.next_event_s is None else min(self.next_event_s, due)
                if force:
                    self._ev_last[cob] = (None, t_last)      # send even if unchanged once due
                continue
            self._ev_last[cob] = (payload, now_s)
            out.append((cob, payload))
        return out
