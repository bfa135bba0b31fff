"""The simulated drive's CiA 402 power state machine (CiA 402 §6.3, Table 28 commands, Table 30 statuswords).

Pure functions of the state and the controlword; :class:`~stoftsmc_drivers.sim.node.SimNode` keeps
the state and its object dictionary. The drive evaluates the controlword (0x6040) once per control
cycle whichever path wrote it: at every SYNC (an RPDO latched before it, or the value already in
the dictionary) and when an SDO download writes it (the drive's own cycle sees it well within a
millisecond, long before the master's next request). Quick stop and fault reaction are stop ramps:
they run in time, so only a SYNC completes them (one SYNC, torque off at once), never an SDO write.
"""

from __future__ import annotations

from ..cia402 import frames as c
from ..cia402.frames import State

# States that end by time (a ramp), not by a command: completed at a SYNC only.
TIMED = (State.FAULT_REACTION_ACTIVE, State.QUICK_STOP_ACTIVE)


def statusword(state: State) -> int:
    """0x6041 of a drive in ``state``: Table 30 bits, remote (the controlword is processed), and in
    Operation Enabled bit 12 (CSx: the drive follows the command value)."""
    sw = c.STATUS_BITS[state] | c.SW_REMOTE
    return sw | c.SW_FOLLOWING if state == State.OPERATION_ENABLED else sw


def transition(s: State, cw: int, prev_cw: int, mode: int) -> State:
    """The state after one evaluation of controlword ``cw`` in state ``s`` (``prev_cw``: the one evaluated
    before it, for the fault-reset edge; ``mode``: 0x6060, Operation Enabled only in a mode the drive has)."""
    S = State
    if s == S.FAULT_REACTION_ACTIVE:
        return S.FAULT
    if s == S.FAULT:
        return S.SWITCH_ON_DISABLED if cw & 0x80 and not prev_cw & 0x80 else s   # fault reset: an edge
    if s == S.QUICK_STOP_ACTIVE:
        return S.SWITCH_ON_DISABLED                 # 0x605A = 2: ramp (one SYNC) then disable
    if cw & 0x82 == 0x00:                           # disable voltage
        return S.SWITCH_ON_DISABLED
    if cw & 0x86 == 0x02:                           # quick stop
        return S.QUICK_STOP_ACTIVE if s == S.OPERATION_ENABLED else S.SWITCH_ON_DISABLED
    if cw & 0x87 == 0x06:                           # shutdown
        return S.READY_TO_SWITCH_ON if s != S.NOT_READY_TO_SWITCH_ON else s
    if cw & 0x8F == 0x07:                           # switch on / disable operation
        return S.SWITCHED_ON if s in (S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED) else s
    if cw & 0x8F == 0x0F:                           # enable operation
        if s == S.READY_TO_SWITCH_ON:
            return S.SWITCHED_ON
        if s == S.SWITCHED_ON:
            return S.OPERATION_ENABLED if mode == c.MODE_CST else s
    return s
