"""The controlled stops of :class:`~woodctl.bus.loop.phases.LoopLogic`: path-synchronous, quick, then disable.

A fault found while streaming through the path clock, when every fault so
far is master-side (:data:`PATH_STOP_KINDS`: a signal, the operator's stop,
missed cycles beyond the ride-through, a stale TPDO, a send error) and every
drive is still OPERATION_ENABLED, starts the *path stop* (IEC 60204-1 stop
category 1): the clock decelerates r to 0 along the plan, the drives follow
with their following error still watched, and once every axis stood still
for ``STANDSTILL_CYCLES`` cycles they are disabled.  Any other fault, a
drive fault during the path stop, an axis blind for two stale-TPDO limits or
a path stop not at standstill within the clock's bound falls back to the
*quick stop*: QUICK_STOP to every axis, disable once all stand still.
docs/executor.md ("Controlled stops") has the rule and the report fields.
"""

from __future__ import annotations

from typing import Any

from ...cia402 import profile as cia402
from ...cia402.profile import Command, State
from ..drive import brake
from .faultlog import FaultKind
from .phase import Phase
from .receiver import sdo_read_request, sdo_write_u16_request

__all__ = ["PATH_STOP_KINDS", "STANDSTILL_CYCLES", "SDO_POLL_CYCLES", "on_faults", "quick_stop", "path_stop"]

#: fault kinds after which the stop keeps to the path (every drive healthy)
PATH_STOP_KINDS = frozenset(
    {
        FaultKind.SIGINT,
        FaultKind.SIGTERM,
        FaultKind.SIGHUP,
        FaultKind.OPERATOR_STOP,
        FaultKind.MISSED_CYCLES,
        FaultKind.TPDO_STALE,
        FaultKind.SEND_ERROR,
    }
)
#: the controlled stop disables the drives once every axis has stood still for this many cycles
STANDSTILL_CYCLES = 10
#: ... or for this many cycles when every axis is in QUICK_STOP_ACTIVE with bit 10 (target reached) set
BIT10_STANDSTILL_CYCLES = 2
#: an axis whose position changed by at most this many counts in a cycle stands still (encoder jitter)
STANDSTILL_TOL_COUNTS = 1
#: Read the statusword of a drive without TPDOs by SDO every this many cycles (stop phases).
SDO_POLL_CYCLES = 10
_STOPPED = frozenset({State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED, State.FAULT})
_CW = cia402.CONTROLWORD


def on_faults(logic: Any, k: int) -> None:
    """A fault is in the log and no stop is running yet, or a path stop is: choose (or keep) the stop."""
    rows = logic.faults.rows
    if logic.phase is Phase.PATH_STOP:
        new = rows[logic.path_stop_rows :]
        logic.path_stop_rows = len(rows)
        if any(f.kind not in PATH_STOP_KINDS for f in new):
            _escalate(logic, k)
        return
    healthy = all(s is State.OPERATION_ENABLED for s in logic.track.states)
    if (
        logic.path is not None
        and logic.phase is Phase.STREAM
        and healthy
        and all(f.kind in PATH_STOP_KINDS for f in rows)
        and not logic.path.stopped
    ):
        logic.path.stop()
        logic.path_stop_rows = len(rows)
        logic.res.stop_kind = "path"
        logic.stop_k = k
        logic.event(k, "stop")
        logic.enter(Phase.PATH_STOP, k)
        return
    logic.res.stop_kind = "quick"
    logic.stop_k = k
    logic.enter(Phase.STOP, k)


def _escalate(logic: Any, k: int) -> None:
    logic.res.stop_kind = "quick"
    logic.res.path_stop_escalated = True
    logic.enter(Phase.STOP, k)


def path_stop(logic: Any, k: int, now_ns: int) -> None:
    """The clock brakes along the plan; the drives stay enabled; disable once every axis stood still."""
    logic.path.advance(logic.target)
    for i in range(logic.n):
        logic.cw[i] = _CW[Command.ENABLE_OPERATION]
    track = logic.track
    stale2 = 2 * logic.stale
    blind = [i for i in range(logic.n) if track.age[i] >= stale2 and track.sync[i] >= 0]
    if blind:
        logic.fault(
            FaultKind.PATH_STOP_OVERRUN,
            blind[0],
            f"path stop: no TPDO for {track.age[blind[0]]} cycles: quick stop of every axis",
            now_ns,
            k,
        )
        _escalate(logic, k)
        quick_stop(logic, k, now_ns)
        return
    moving = [not _standing(logic, i) for i in range(logic.n)]
    still = logic.path.stopped and not any(moving) and all(track.fresh)
    logic.still_cycles = logic.still_cycles + 1 if still else 0
    t = logic.elapsed(k)
    if logic.still_cycles >= STANDSTILL_CYCLES:
        logic.stopped_ns = now_ns
        logic.res.standstill_s = (now_ns - (logic.faults.first_ns or now_ns)) / 1e9
        logic.res.stop_duration_s = t
        _states_at_stop(logic)
        logic.enter(Phase.STOP_DISABLE, k)
    elif t > logic.path.stop_bound_s:
        logic.fault(
            FaultKind.PATH_STOP_OVERRUN,
            None,
            f"path stop not at standstill within its bound {logic.path.stop_bound_s:.3f} s: quick stop of every axis",
            now_ns,
            k,
        )
        _escalate(logic, k)
        quick_stop(logic, k, now_ns)


def quick_stop(logic: Any, k: int, now_ns: int) -> None:
    """QUICK_STOP to every axis; disable only once every axis stands still (or the time is up)."""
    logic.cw_all(State.QUICK_STOP_ACTIVE)
    poll_blind(logic, k, resets=False)
    states = logic.track.states
    all_stopped = all(s in _STOPPED for s in states)
    if all_stopped and logic.stopped_ns is None:
        logic.stopped_ns = now_ns
    moving = [not _standing(logic, i) for i in range(logic.n)]
    still = all_stopped and not any(moving)
    logic.still_cycles = logic.still_cycles + 1 if still else 0
    if logic.still_cycles == 1:
        logic.res.standstill_s = (now_ns - (logic.faults.first_ns or now_ns)) / 1e9
        if logic.stop_k is not None:
            logic.res.stop_duration_s = (k - logic.stop_k) * logic.cycle_s
    # bit 10 is optional in QUICK_STOP_ACTIVE (CiA 402): where every drive sets it, it shortens the wait
    bit10 = all(
        s is State.QUICK_STOP_ACTIVE and logic.track.sw[i] & cia402.SW_TARGET_REACHED for i, s in enumerate(states)
    )
    need = BIT10_STANDSTILL_CYCLES if bit10 else STANDSTILL_CYCLES
    if logic.still_cycles >= need or logic.elapsed(k) > logic.timeouts.quick_stop_s:
        _states_at_stop(logic)
        logic.enter(Phase.STOP_DISABLE, k)


def _states_at_stop(logic: Any) -> None:
    states = logic.track.states
    logic.res.unconfirmed_nodes = [logic.nodes[i] for i, s in enumerate(states) if s not in _STOPPED]
    logic.res.stop_states = {logic.nodes[i]: (s.name if s else "UNKNOWN") for i, s in enumerate(states)}


def _standing(logic: Any, i: int) -> bool:
    """Axis ``i`` stands still: its position moved by at most ``STANDSTILL_TOL_COUNTS`` since the last
    cycle (judged from the feedback alone: bit 10 may be absent in QUICK_STOP_ACTIVE)."""
    track = logic.track
    moved = abs(track.pos[i] - logic.last_pos[i]) > STANDSTILL_TOL_COUNTS
    logic.last_pos[i] = track.pos[i]
    return not moved


def stop_disable(logic: Any, k: int, now_ns: int) -> None:
    """The brake-safe end to SWITCH_ON_DISABLED (FAULT reset by SDO for drives without TPDOs); then NMT
    pre-operational."""
    brake.end_step(logic, k)  # transition 5 (16 then 5 after a quick stop), the brake delay, disable voltage
    poll_blind(logic, k, resets=True)
    done = logic.all_states(State.SWITCH_ON_DISABLED) and k > logic.phase_k + 1
    if (
        done
        or logic.elapsed(k) > logic.timeouts.disable_s + logic.timeouts.fault_reset_s + logic.timeouts.brake_delay_s
    ):
        logic.send_nmt(0x80)
        logic.enter(Phase.DONE, k)


def poll_blind(logic: Any, k: int, resets: bool) -> None:
    """Drives whose TPDOs stopped: read 0x6041 by SDO; in FAULT, reset by SDO (0x6040 = 0, then 0x80)."""
    j = k - logic.phase_k
    for i in range(logic.n):
        if logic.track.age[i] < logic.stale or logic.track.sync[i] < 0:
            continue
        node = logic.nodes[i]
        if resets and logic.track.states[i] is State.FAULT and j % 25 in (1, 3):
            value = _CW[Command.DISABLE_VOLTAGE] if j % 25 == 1 else _CW[Command.FAULT_RESET]
            logic.outbox.append(sdo_write_u16_request(node, 0x6040, 0, value))
        elif j % SDO_POLL_CYCLES == 0:
            logic.outbox.append(sdo_read_request(node, 0x6041, 0))
