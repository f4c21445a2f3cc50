"""The executor's watchdogs, checked once per cycle off the deadline (see :class:`~woodctl.bus.loop.phases.LoopLogic`).

Send errors, the SYNC gap (missed cycles beyond the ride-through), the
receive thread, the frame log, EMCYs, signals, the drives' heartbeats and
NMT states, and -- while the drives must follow -- stale TPDOs and drive
states.  After the run, faults that a host freeze explains get the figures
(:func:`attribute_missed_faults`).
"""

from __future__ import annotations

from typing import Any

from ...cia402 import profile as cia402
from ...cia402.profile import State
from . import emcy
from .faultlog import FaultKind
from .phase import MOTION_PHASES, WATCHED_PHASES

__all__ = ["check", "attribute_missed_faults"]


def check(logic: Any, k: int, now: int) -> None:
    """Every watchdog for cycle ``k`` at ``now`` (ns); ``logic`` is the LoopLogic, faults go to ``logic.fault``."""
    if logic.send_error is not None:
        logic.fault(FaultKind.SEND_ERROR, None, logic.send_error, now, k)
    if logic.missed_run > logic.max_missed:
        gap = logic.missed_run + 1
        # the gap passed the limit at (last SYNC + ride-through), before the loop could notice it
        at = min(now, logic.last_sync_ns + int(logic.timeouts.ride_through_s * 1e9)) if logic.last_sync_ns else now
        logic.fault(
            FaultKind.MISSED_CYCLES,
            None,
            f"{logic.missed_run} cycles missed in a row (no SYNC for "
            f"{gap * logic.cycle_s * 1e3:.0f} ms, over the "
            f"{logic.timeouts.ride_through_s * 1e3:.0f} ms ridden through)",
            at,
            k,
        )
    if k % 8 == 0 and not logic.rx_alive():
        logic.fault(FaultKind.RX_THREAD, None, "receive thread is not running", now, k)
    err = logic.log_error()
    if err is not None:
        logic.fault(FaultKind.LOG_WRITE, None, err, now, k)
    feedback = logic.feedback
    while feedback.emcy:
        emcy.take(logic, k, *feedback.emcy.popleft())
    watch = getattr(logic.feedback, "watch", None)
    other = watch.new_fault() if watch is not None else None
    if other is not None:
        logic.fault(FaultKind.OTHER_MASTER, None, other, now, k)
    flag = logic.signal_flag()
    if flag is not None:
        kind, ns = flag
        logic.fault(kind, None, f"{kind.upper()} received", ns, k)
    _heartbeats(logic, k, now, logic.phase in WATCHED_PHASES)
    if logic.phase in WATCHED_PHASES:
        track = logic.track
        for i in range(logic.n):
            if track.age[i] >= logic.stale and track.sync[i] >= 0:
                logic.fault(
                    FaultKind.TPDO_STALE,
                    i,
                    f"no TPDO for {track.age[i]} cycles ({track.age[i] * logic.cycle_s * 1e3:.0f} ms)",
                    now,
                    k,
                )
            s = track.states[i]
            if s is State.FAULT or s is State.FAULT_REACTION_ACTIVE:
                logic.fault(FaultKind.DRIVE_FAULT, i, f"statusword 0x{track.sw[i]:04X} ({s.name})", now, k)
            elif logic.phase in MOTION_PHASES and s is not State.OPERATION_ENABLED and track.fresh[i]:
                logic.fault(
                    FaultKind.DRIVE_STATE,
                    i,
                    f"drive left OPERATION_ENABLED: {s.name if s else hex(track.sw[i])}",
                    now,
                    k,
                )
            elif logic.phase in MOTION_PHASES and track.fresh[i]:
                _following(logic, i, k, now)


def _following(logic: Any, i: int, k: int, now: int) -> None:
    """CSP bit 12 (drive follows the command value) set once, then clear for as long as a TPDO may be
    stale: the drive stopped following, a fault.  Armed by the first bit 12 seen (-1: not yet)."""
    nf = logic.__dict__.setdefault("not_following", [-1] * logic.n)
    sw = logic.track.sw[i]
    if sw & cia402.SW_CSP_FOLLOWING:
        nf[i] = 0
    elif nf[i] >= 0:
        nf[i] += 1
    if nf[i] == logic.stale:
        logic.fault(
            FaultKind.NOT_FOLLOWING,
            i,
            f"statusword 0x{sw:04X}: bit 12 (follows the command value) clear for {nf[i]} cycles in CSP",
            now,
            k,
        )


def _heartbeats(logic: Any, k: int, now: int, watched: bool) -> None:
    """A heartbeat counts from the loop's start: every drive must produce one within the timeout."""
    feedback = logic.feedback
    t0 = logic.t0_ns
    for i in range(logic.n):
        hb = feedback.hb_ns[i]
        ref = hb if hb > t0 else t0
        if now - ref > logic.hb_timeout_ns:
            logic.fault(
                FaultKind.HEARTBEAT_LOSS,
                i,
                f"no heartbeat for {(now - ref) / 1e6:.0f} ms (timeout {logic.hb_timeout_ns / 1e6:g} ms)",
                now,
                k,
            )
        hs = feedback.hb_state[i]
        if (
            watched
            and hs is not None
            and hs != cia402.NMT_OPERATIONAL
            and hb > t0
            and now - t0 > logic.timeouts.nmt_grace_s * 1e9
        ):
            logic.fault(FaultKind.NMT_STATE, i, f"heartbeat reports NMT state 0x{hs:02X}", now, k)


def attribute_missed_faults(logic: Any) -> None:
    """Append what the host did to faults a freeze can explain (after the stalls are attributed).

    ``missed-cycles``: the loop's own stall that tripped it (host freeze or this process).
    ``tpdo-stale`` / ``heartbeat-loss``: a host freeze on any CPU during the drive's silence.
    """
    for f in logic.faults.rows:
        t_ns = logic.t0_ns + int(f.time_s * 1e9)
        if f.kind == FaultKind.MISSED_CYCLES:
            st = max(
                (s for s in logic.host.stalls if 0 <= s.time_s - f.time_s <= s.ms / 1e3 + 2 * logic.cycle_s),
                key=lambda s: s.ms,
                default=None,
            )
            if st is not None:
                f.detail += f"; {st.describe()}"
        elif f.kind in (FaultKind.TPDO_STALE, FaultKind.HEARTBEAT_LOSS):
            window = logic.timeouts.stale_tpdo_s if f.kind == FaultKind.TPDO_STALE else logic.hb_timeout_ns / 1e9
            a = t_ns - int(window * 1e9)
            late = [(p.late_ms(a, t_ns), p.cpu) for p in logic.host.probes]
            worst = max(late, default=(0.0, None))
            if worst[0] >= 0.5 * window * 1e3:
                f.detail += f"; host freeze of {worst[0]:.0f} ms on CPU {worst[1]} meanwhile"
