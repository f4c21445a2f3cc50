"""The brake-safe end of every run: standstill, disable operation (transition 5), brake delay, disable voltage.

A drive with a holding brake engages it on transition 5 (OPERATION ENABLED -> SWITCHED ON, controlword
0x07) while the motor still holds the load with torque; only after the brake's closing time may the power
stage go off.  Transition 9 (OPERATION ENABLED -> SWITCH ON DISABLED, controlword 0x00) or 12 (QUICK STOP
ACTIVE -> SWITCH ON DISABLED) drops torque at once and a vertical axis falls onto its brake.
:func:`end_step` is what the FINISH and STOP_DISABLE phases send per axis, per cycle:

- OPERATION_ENABLED: 0x07 (transition 5), the target unchanged;
- QUICK_STOP_ACTIVE at standstill with fresh feedback: 0x0F with the target = the actual position
  (transition 16, option codes 5..8: holds where it stands), then 0x07 from OPERATION_ENABLED; a drive
  still in QUICK_STOP_ACTIVE after :data:`HOLD_ASK_S` gets 0x00 (transition 12) as before;
- SWITCHED_ON: 0x07 for ``brake_delay_s`` after the axis was first seen there, then 0x00 (transition 10);
- any other state (FAULT, READY_TO_SWITCH_ON, an axis without feedback): the path to SWITCH_ON_DISABLED as
  before (a drive in FAULT has run its own fault reaction; a blind axis cannot be held).

docs/executor.md ("End sequence") has the sequence and the frame-log check.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ...cia402 import profile as cia402
from ...cia402.profile import Command, State

__all__ = ["end_step", "end_sequence_problems", "DEFAULT_BRAKE_DELAY_MS"]

#: default ``[can] brake_delay_ms``: a holding brake's closing time (typically 20-200 ms)
DEFAULT_BRAKE_DELAY_MS = 100
#: how long the end asks a quick-stopped axis for transition 16 before it falls back to disable voltage, s
HOLD_ASK_S = 0.1
_CW = cia402.CONTROLWORD


def end_step(logic: Any, k: int) -> None:
    """Controlwords (and, for a re-enabled quick-stopped axis, targets) of cycle ``k`` of the end sequence.

    ``logic`` is the :class:`~woodctl.bus.loop.phases.LoopLogic`; ``logic.timeouts.brake_delay_s`` the brake
    delay, s.  The cycle each axis was first seen in SWITCHED_ON is kept in ``logic.brake_k`` (per axis, None
    before).
    """
    bk = logic.brake_k
    delay = logic.timeouts.brake_delay_s
    track = logic.track
    for i in range(logic.n):
        s = track.states[i]
        if s is State.OPERATION_ENABLED:
            logic.cw[i] = _CW[Command.DISABLE_OPERATION]
        elif (
            s is State.QUICK_STOP_ACTIVE
            and track.fresh[i]
            and track.sw[i] & cia402.SW_TARGET_REACHED
            and _may_hold(logic, i, k)
        ):
            logic.target[i] = track.pos[i]
            logic.cw[i] = _CW[Command.ENABLE_OPERATION]
        elif s is State.SWITCHED_ON:
            if bk[i] is None:
                bk[i] = k
            waited = (k - bk[i]) * logic.cycle_s
            logic.cw[i] = _CW[Command.DISABLE_OPERATION] if waited < delay - 1e-9 else _CW[Command.DISABLE_VOLTAGE]
        else:
            logic.cw[i] = _toward_disabled(s, logic.last_cw[i])


def _may_hold(logic: Any, i: int, k: int) -> bool:
    """Transition 16 is asked for at most :data:`HOLD_ASK_S` per axis (a drive with option code 1..4, or one
    that refuses it, gets the old disable voltage from QUICK_STOP_ACTIVE after that)."""
    qk = logic.brake_qs_k
    if qk[i] is None:
        qk[i] = k
    return (k - qk[i]) * logic.cycle_s < HOLD_ASK_S


def _toward_disabled(state: State | None, last_cw: int) -> int:
    """Controlword toward SWITCH_ON_DISABLED (fault reset on a bit-7 edge), as ``phases.cw_toward``."""
    cmd = None if state is None else cia402.next_command(state, State.SWITCH_ON_DISABLED)
    if cmd is None or (cmd is Command.FAULT_RESET and last_cw & cia402.CW_FAULT_RESET):
        return _CW[Command.DISABLE_VOLTAGE]
    return _CW[cmd]


def end_sequence_problems(frames: Iterable[Any], nodes: Iterable[int], brake_delay_s: float = 0.0) -> list[str]:
    """The frame-log check of the brake-safe end: one line per node that ends otherwise (empty: all fine).

    For every node that was sent ENABLE_OPERATION (controlword 0x0F) the controlwords after the last one must
    be 0x07 (transition 5) until the node's statusword showed SWITCHED_ON for at least ``brake_delay_s``
    (log time), then 0x06 or 0x00; a node whose statusword shows FAULT after its last 0x0F ran its own fault
    reaction and is not judged.  A node never enabled passes.

    Parameters
    ----------
    frames : iterable of can.Message
        A frame log in order (``arbitration_id``, ``data``, ``timestamp`` s).
    nodes : iterable of int
    brake_delay_s : float
        The least time between the first SWITCHED_ON statusword and the first 0x06 / 0x00, s.
    """
    frames = list(frames)
    out = []
    for n in nodes:
        rpdo, tpdo = cia402.rpdo1_cob_id(n), cia402.tpdo1_cob_id(n)
        seq = [(f.timestamp, f.arbitration_id, bytes(f.data)) for f in frames if f.arbitration_id in (rpdo, tpdo)]
        cws = [(i, t, cia402.unpack_rpdo(d)[0]) for i, (t, c, d) in enumerate(seq) if c == rpdo and len(d) >= 6]
        enabled = [i for i, _t, cw in cws if cw == _CW[Command.ENABLE_OPERATION]]
        if not enabled:
            continue
        last = enabled[-1]
        after = [(i, t, cw) for i, t, cw in cws if i > last]
        sws = [(i, t, cia402.unpack_tpdo(d)[0]) for i, (t, c, d) in enumerate(seq) if c == tpdo and i > last]
        if any(sw & cia402.SW_FAULT for _i, _t, sw in sws):
            continue
        off = next(((i, t, cw) for i, t, cw in after if cw != _CW[Command.DISABLE_OPERATION]), None)
        if off is None:
            out.append(f"node {n}: no disable voltage / shutdown after the last enable operation")
            continue
        i_off, t_off, cw_off = off
        if i_off == after[0][0] or cw_off not in (_CW[Command.DISABLE_VOLTAGE], _CW[Command.SHUTDOWN]):
            out.append(f"node {n}: controlword 0x{cw_off:02X} after the last 0x0F without 0x07 (transition 5) first")
            continue
        on = [t for i, t, sw in sws if i < i_off and sw & 0x6F == 0x23]
        if not on:
            out.append(f"node {n}: switched off without a SWITCHED_ON statusword (transition 5) before")
        elif t_off - on[0] < brake_delay_s - 1e-3:
            out.append(
                f"node {n}: switched off {1e3 * (t_off - on[0]):.1f} ms after SWITCHED_ON, brake delay "
                f"{1e3 * brake_delay_s:g} ms"
            )
    return out
