"""The loop's logic for one cycle, off the deadline: feedback, monitor, watchdogs, the phase, the commands.

:class:`LoopLogic` is everything the cyclic loop decides; it never waits and
never touches the bus (frames besides SYNC, RPDOs and the heartbeat go to
:attr:`LoopLogic.outbox`).  The real-time driver (:mod:`woodctl.bus.loop.cyclic`)
calls :meth:`LoopLogic.step` once per cycle, after the cycle's frames went
out; a unit test calls it with lock-step simulated drives and its own clock.
One handler per phase (:class:`~woodctl.bus.loop.phase.Phase`): START, WAIT_FEEDBACK
(start-tolerance check), ENABLE, PREROLL (quintic blend to the plan's first
point), STREAM (one setpoint per SYNC from a table or the path clock,
:mod:`woodctl.bus.motion.pathsource`, which also takes the operator's commands),
SETTLE, FINISH, DONE; after a fault PATH_STOP (along the path) or STOP
(QUICK_STOP to every axis), then STOP_DISABLE (:mod:`woodctl.bus.loop.stops`).  A
fault that needs the quick stop, found in cycle k, gives quick-stop
controlwords in the RPDOs of cycle k+1.  docs/executor.md has the phases and
their exits.
"""

from __future__ import annotations

import math
import os
import signal
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from ...cia402 import profile as cia402
from ...cia402.profile import Command, State
from ..config import AxisConfig, LoopTimeouts
from ..drive import brake, drivelimits
from ..host.hostwatch import HostWatch, Stall
from ..motion.pathsource import STATE_CODES, PathSetpoints
from ..motion.setpoints import TableSetpoints
from ..operator.controls import OperatorControls
from . import stops, watchdogs
from .faultlog import FaultKind, FaultLog
from .history import History
from .monitor import AxisStats, Monitor
from .phase import MOTION_PHASES, STOP_PHASES, WATCHED_PHASES, Phase
from .receiver import Feedback
from .tracking import TpdoTracker

__all__ = ["Phase", "LoopLogic", "LoopResult", "MOTION_PHASES", "STOP_PHASES", "WATCHED_PHASES", "cw_toward", "blend"]

#: Settling: every axis within this many counts for SETTLE_CONSECUTIVE cycles in a row.
SETTLE_TOL_COUNTS = 2
SETTLE_CONSECUTIVE = 10
_CW = cia402.CONTROLWORD
_NO_STOP_DEV = (Phase.PATH_STOP, Phase.STOP)


@dataclass
class LoopResult:
    """What one cyclic run produced (turned into the metrics report by the executor)."""

    cycle_s: float
    cycles: int = 0
    missed_cycles: int = 0
    tpdo_late: int = 0
    faults: list = field(default_factory=list)
    stop_latency_s: float | None = None
    exit_reason: str = "completed"
    refusal: str | None = None
    final_states: list[State | None] = field(default_factory=list)
    final_error: list[float] = field(default_factory=list)
    stats: list[AxisStats] = field(default_factory=list)
    stream_start_s: float | None = None
    realtime: dict[str, Any] = field(default_factory=dict)
    send_errors: int = 0
    unconfirmed_nodes: list[int] = field(default_factory=list)
    stop_states: dict[int, str] = field(default_factory=dict)
    t0_ns: int = 0
    stalls: list[Stall] = field(default_factory=list)
    first_fault_cycle: int | None = None
    standstill_s: float | None = None  # first fault to every axis standing still
    probe_cpus: list[int] = field(default_factory=list)
    lateness_ns: Any = None  # array('q') per cycle: wake-up minus deadline
    cpu_ns: Any = None  # array('q') per cycle: the loop thread's CPU time
    history: dict[str, Any] | None = None
    stop_kind: str | None = None  # "path" or "quick" after a fault, else None
    stop_duration_s: float | None = None  # the stop's start to every axis standing still
    path_stop_escalated: bool = False  # a path stop fell back to the quick stop
    stop_deviation: list[float] = field(default_factory=list)  # per axis, m or rad (docs/executor.md)
    events: list[tuple[float, str, float]] = field(default_factory=list)  # (stream time, command, value)
    path: dict[str, Any] | None = None  # the path clock's figures (PathSetpoints.describe)
    skipped: list[tuple[int, int]] = field(default_factory=list)  # (deadline, lateness) ns of each missed deadline
    emcy: list = field(default_factory=list)  # every EMCY received, as report rows (woodctl.bus.loop.emcy)


class PhaseHandler(Protocol):
    """A phase run by an outside handler, entered from ENABLE (homing: ``bus.drive.homing.HomingPhase``)."""

    def begin(self, logic: LoopLogic, k: int) -> None:
        """Every drive is OPERATION_ENABLED in cycle ``k``: the phase starts."""

    def step(self, logic: LoopLogic, k: int, now_ns: int) -> None:
        """One cycle of the phase (sets ``logic.cw`` / ``logic.target``; ends with ``logic.enter``)."""


class LoopLogic:
    """The per-cycle logic of one run (see the module docstring).

    Parameters
    ----------
    axes : sequence of AxisConfig
    cycle_s : float
    timeouts : LoopTimeouts
    setpoints : TableSetpoints
    feedback : Feedback
        Filled by the receive thread.
    heartbeat_timeout_ms : int
        Consumer timeout for the drives' heartbeats.
    rx_alive : callable
        Whether the receive thread still runs.
    log_error : callable
        The frame log's write error, or None.
    signal_flag : callable
        The first SIGINT/SIGTERM as ``(kind, ns)``, or None.
    sigint_at, master_stalls :
        Executor-side injections: SIGINT and loop stalls ``(at_s, ms)``, seconds after streaming starts.
    controls : OperatorControls, optional
        Commands from other threads, taken every cycle (needs a :class:`PathSetpoints` source).
    operator_events : sequence of (at_s, command, value)
        Scripted commands (the ``hold``/``resume``/``override`` injections), seconds after streaming starts.
    handler : PhaseHandler, optional
        Runs Phase.HOMING after ENABLE instead of the plan (no start check, no preroll, no stream).
    """

    def __init__(
        self,
        axes: Sequence[AxisConfig],
        cycle_s: float,
        timeouts: LoopTimeouts,
        setpoints: TableSetpoints,
        feedback: Feedback,
        heartbeat_timeout_ms: int,
        rx_alive: Callable[[], bool] = lambda: True,
        log_error: Callable[[], str | None] = lambda: None,
        signal_flag: Callable[[], tuple[str, int] | None] = lambda: None,
        sigint_at: float | None = None,
        master_stalls: Sequence[tuple[float, float]] = (),
        record_history: bool = True,
        hostwatch: HostWatch | None = None,
        controls: OperatorControls | None = None,
        operator_events: Sequence[tuple[float, str, float]] = (),
        handler: PhaseHandler | None = None,
    ):
        n = len(axes)
        self.handler = handler
        self.n = n
        self.axes = list(axes)
        self.nodes = [a.node for a in axes]
        self.cycle_s = float(cycle_s)
        self.cycle_ns = cia402.cycle_ns(self.cycle_s)
        self.timeouts = timeouts
        self.setpoints = setpoints
        self.path = setpoints if isinstance(setpoints, PathSetpoints) else None
        self.controls = controls
        self.operator_events = sorted(operator_events)
        self.feedback = feedback
        self.hb_timeout_ns = int(heartbeat_timeout_ms * 1e6)
        self.rx_alive, self.log_error, self.signal_flag = rx_alive, log_error, signal_flag
        self.sigint_at = sigint_at
        self.master_stalls = sorted(master_stalls)
        self.track = TpdoTracker(n)
        self.mon = Monitor(axes, cycle_s)
        self.faults = FaultLog(self.nodes)
        self.host = hostwatch if hostwatch is not None else HostWatch(None)
        self.history = History(n, setpoints.n_rows + int(5.0 / cycle_s)) if record_history else None
        self.res = LoopResult(cycle_s=self.cycle_s, stats=self.mon.stats)
        self.phase = Phase.START
        self.phase_k = 0
        self.k_stream0: int | None = None
        self.k_ref: int | None = None  # SYNC index of stream time 0 (history time axis)
        self.preroll: list[list[int]] = []
        self.settle_ok = 0
        self.stopped_ns: int | None = None
        self.still_cycles = 0
        self.last_pos = [0] * n
        self.sigint_sent = False
        self.rpdo_on = False
        self.stall_request_ms = 0.0  # a master-stall injection due: the driver sleeps this long
        self.cw = [_CW[Command.DISABLE_VOLTAGE]] * n
        self.last_cw = list(self.cw)
        self.target = [0] * n
        self.ring = [[0] * n for _ in range(5)]  # targets sent at SYNC k (index k % 5)
        nan = math.nan if self.path is None else 0.0
        self.tau_ring = array("d", [nan] * 5)  # path time and rate of those targets
        self.rate_ring = array("d", [nan] * 5)
        self.stop_dev = [0.0] * n  # largest |target - actual| during the stop, counts
        self.brake_k: list[int | None] = [None] * n  # first cycle in SWITCHED_ON of the end (woodctl.bus.drive.brake)
        self.brake_qs_k: list[int | None] = [None] * n  # first cycle of transition 16 asked at the end
        self.stop_k: int | None = None
        self.path_stop_rows = 0
        self.plan_start = [0] * n
        setpoints.first(self.plan_start)
        self.outbox: list = []  # extra frames to send this cycle (NMT, SDO)
        self.emcy_warnings: tuple[tuple[int, int], ...] = ()  # [can] emcy_warnings (woodctl.bus.loop.emcy)
        self.send_error: str | None = None
        self.missed_run = 0
        self.last_sync_ns = 0  # the SYNC before a run of missed cycles
        self.t0_ns = 0
        self.max_missed = timeouts.max_missed(cycle_s)
        self.stale = timeouts.stale_cycles(cycle_s)
        self._handlers = {
            Phase.START: self._start,
            Phase.WAIT_FEEDBACK: self._wait_feedback,
            Phase.ENABLE: self._enable,
            Phase.PREROLL: self._preroll,
            Phase.STREAM: self._stream,
            Phase.SETTLE: self._settle,
            Phase.FINISH: self._finish,
            Phase.PATH_STOP: lambda k, now: stops.path_stop(self, k, now),
            Phase.STOP: lambda k, now: stops.quick_stop(self, k, now),
            Phase.STOP_DISABLE: lambda k, now: stops.stop_disable(self, k, now),
        }
        if handler is not None:
            self._handlers[Phase.HOMING] = lambda k, now: handler.step(self, k, now)

    # ------------------------------------------------------------------ driver interface
    @property
    def done(self) -> bool:
        """True once the run is over."""
        return self.phase is Phase.DONE

    def begin(self, t0_ns: int) -> None:
        """The first deadline is at ``t0_ns`` (the time origin of faults and stalls)."""
        self.t0_ns = t0_ns
        self.faults.t0_ns = t0_ns
        self.host.t0_ns = t0_ns
        self.res.t0_ns = t0_ns

    def step(self, k: int, now_ns: int, skipped: int = 0, deadline_ns: int = 0) -> None:
        """Cycle ``k``, after SYNC k and its RPDOs went out: decide the next cycle's commands.

        ``skipped``: deadlines the driver found missed before this cycle (the SYNC gap was ``skipped + 1``
        cycles); ``deadline_ns`` the first of them.
        """
        if skipped:
            self.res.missed_cycles += skipped
            if not self.missed_run:
                self.last_sync_ns = deadline_ns - self.cycle_ns
            self.missed_run += skipped
            self.host.event(deadline_ns, now_ns)
        else:
            self.missed_run = 0
        if self.outbox:
            self.outbox.clear()
        ring = self.ring[k % 5]
        if self.rpdo_on:
            for i in range(self.n):
                ring[i] = self.target[i]
            path = self.path
            if path is not None:
                self.tau_ring[k % 5] = path.tau
                self.rate_ring[k % 5] = path.rate if self.k_stream0 is not None else 0.0
        track = self.track
        track.update(k, self.phase in WATCHED_PHASES)
        for i, (sw, _ns) in self.feedback.sdo_status.items():
            track.set_state(i, sw)
        if self.phase in MOTION_PHASES or self.phase in STOP_PHASES:
            self._monitor(k, now_ns)
        if self.phase is not Phase.START:
            watchdogs.check(self, k, now_ns)
        if self.phase in MOTION_PHASES:
            drivelimits.check(self, k, now_ns)
        self._injections(k, now_ns)
        if self.faults.any and self.phase not in STOP_PHASES:
            stops.on_faults(self, k)
        self._handlers[self.phase](k, now_ns)
        for i in range(self.n):
            self.last_cw[i] = self.cw[i]
        self.host.tick(now_ns)
        if self.controls is not None and self.path is not None:
            p = self.path
            self.controls.publish(p.tau, p.rate, STATE_CODES.get(p.state, -1), self.phase.value)

    # ------------------------------------------------------------------ pieces of a cycle
    def fault(self, kind: str, axis: int | None, detail: str, now_ns: int, k: int) -> None:
        """Record a fault (the controlled stop starts in this cycle)."""
        row = self.faults.report(kind, axis, detail, now_ns, k)
        first = self.res.first_fault_cycle
        if row is not None and (first is None or k < first):
            self.res.first_fault_cycle = k

    def _monitor(self, k: int, now_ns: int) -> None:
        r = self.ring
        lo, mid, hi = r[(k - 4) % 5], r[(k - 3) % 5], r[(k - 2) % 5]
        stopping = self.phase in _NO_STOP_DEV
        over = self.mon.step(
            self.track, lo, mid, hi, check=self.phase in MOTION_PHASES, dev=self.stop_dev if stopping else None
        )
        if over >= 0:
            fe = self.mon.following_error(over, mid, self.track.pos)
            self.fault(
                FaultKind.FOLLOWING_ERROR,
                over,
                f"|target - actual| = {fe:.6g} over window {self.axes[over].following_error:g}",
                now_ns,
                k,
            )
        if self.history is not None and self.k_ref is not None:
            j = (k - 1) % 5
            self.history.add(
                (k - 2 - self.k_ref) * self.cycle_s,
                r[j],
                self.track.pos,
                self.mon.est,
                self.track.fresh,
                self.tau_ring[(k - 2) % 5],  # the path time of stream time t (sent at SYNC k - 2)
                self.rate_ring[(k - 2) % 5],
            )

    def _injections(self, k: int, now_ns: int) -> None:
        if self.k_stream0 is None or self.phase in STOP_PHASES or self.phase is Phase.PATH_STOP:
            return
        t = (k - self.k_stream0) * self.cycle_s
        if self.sigint_at is not None and not self.sigint_sent and t >= self.sigint_at:
            self.sigint_sent = True
            os.kill(os.getpid(), signal.SIGINT)
        if self.master_stalls and t >= self.master_stalls[0][0]:
            self.stall_request_ms = self.master_stalls.pop(0)[1]
        ev = self.operator_events
        while ev and t >= ev[0][0]:
            _at, cmd, value = ev.pop(0)
            self._command(k, now_ns, cmd, value)
        q = self.controls.queue if self.controls is not None else None
        while q:
            cmd, value = q.popleft()
            self._command(k, now_ns, cmd, value)

    def _command(self, k: int, now_ns: int, cmd: str, value: float) -> None:
        """An operator command at cycle ``k`` (ignored without a path clock or after the plan's end)."""
        path = self.path
        if path is None or self.phase is not Phase.STREAM:
            return
        if cmd == "stop":
            self.fault(FaultKind.OPERATOR_STOP, None, "operator stop", now_ns, k)
            return
        if cmd == "hold":
            path.hold()
        elif cmd == "resume":
            path.resume()
        elif cmd == "toggle":
            cmd = "resume" if path.holding else "hold"
            path.toggle()
        elif cmd == "override":
            path.set_override(value)
        self.event(k, cmd, value)

    def event(self, k: int, cmd: str, value: float = math.nan) -> None:
        """Record an operator event or the stop's start (stream time, command, value) for the report."""
        t = (k - self.k_stream0) * self.cycle_s if self.k_stream0 is not None else 0.0
        self.res.events.append((t, cmd, value))

    def enter(self, phase: Phase, k: int) -> None:
        self.phase, self.phase_k = phase, k

    def all_states(self, wanted: State) -> bool:
        return all(s is wanted for s in self.track.states)

    def cw_all(self, target: State) -> None:
        for i in range(self.n):
            self.cw[i] = cw_toward(self.track.states[i], target, self.last_cw[i])

    def send_nmt(self, command: int) -> None:
        import can

        for n in self.nodes:
            self.outbox.append(can.Message(arbitration_id=cia402.NMT_COB_ID, data=[command, n], is_extended_id=False))

    def elapsed(self, k: int) -> float:
        return (k - self.phase_k) * self.cycle_s

    # ------------------------------------------------------------------ phases
    def _start(self, k: int, now_ns: int) -> None:
        self.send_nmt(0x01)  # NMT start, right after the first executor heartbeat
        self.enter(Phase.WAIT_FEEDBACK, k)

    def _wait_feedback(self, k: int, now_ns: int) -> None:
        track = self.track
        if all(s >= 0 for s in track.sync) and track.all_fresh():
            far = self._start_check() if self.handler is None else []
            if far:
                self.res.refusal = "; ".join(far)
                self.send_nmt(0x80)  # back to pre-operational
                self.enter(Phase.DONE, k)
                return
            for i in range(self.n):
                self.target[i] = track.pos[i]
                self.mon.reset(i, track.pos[i])
                for row in self.ring:
                    row[i] = track.pos[i]
            self.rpdo_on = True
            if self.handler is not None:
                self.plan_start = list(track.pos)  # homing: no plan, no preroll (blend() of no distance is [])
            self.preroll = blend(
                list(track.pos),
                self.plan_start,
                [a.counts_per_unit for a in self.axes],
                [a.v_max for a in self.axes],
                [a.a_max for a in self.axes],
                self.cycle_s,
            )
            self.enter(Phase.ENABLE, k)
        elif k - self.phase_k > self.timeouts.cycles(self.timeouts.feedback_s, self.cycle_s, at_least=50):
            missing = [str(self.nodes[i]) for i in range(self.n) if track.sync[i] < 0]
            self.fault(
                FaultKind.TPDO_STALE,
                None,
                f"no TPDO after NMT start from node(s) {', '.join(missing) or '?'} "
                f"within {self.timeouts.feedback_s:g} s",
                now_ns,
                k,
            )
            self.enter(Phase.STOP, k)

    def _start_check(self) -> list[str]:
        far = []
        for i, a in enumerate(self.axes):
            d = abs(self.plan_start[i] - self.track.pos[i]) / a.counts_per_unit
            if d > a.start_tolerance:
                far.append(
                    f"axis {i + 1} ({a.name}, node {a.node}) is {d:.6g} from the plan's first point "
                    f"(tolerance {a.start_tolerance:g})"
                )
        return far

    def _enable(self, k: int, now_ns: int) -> None:
        if self.all_states(State.OPERATION_ENABLED) and self.track.all_fresh():
            if self.handler is not None:
                self.enter(Phase.HOMING, k)
                self.handler.begin(self, k)
                self.handler.step(self, k, now_ns)
            elif self.preroll:
                self.enter(Phase.PREROLL, k)
                self.k_ref = k + len(self.preroll) + 1
                self._preroll(k, now_ns)
            else:
                self._begin_stream(k)
        elif self.elapsed(k) > self.timeouts.enable_s:
            bad = [
                f"node {self.nodes[i]} {s.name if s else '?'}"
                for i, s in enumerate(self.track.states)
                if s is not State.OPERATION_ENABLED
            ]
            self.fault(
                FaultKind.ENABLE_TIMEOUT,
                None,
                f"not OPERATION_ENABLED after {self.timeouts.enable_s:g} s: {', '.join(bad)}",
                now_ns,
                k,
            )
            self.enter(Phase.STOP, k)
            stops.quick_stop(self, k, now_ns)
        else:
            self.cw_all(State.OPERATION_ENABLED)

    def _preroll(self, k: int, now_ns: int) -> None:
        j = k - self.phase_k
        if j < len(self.preroll):
            row = self.preroll[j]
            for i in range(self.n):
                self.target[i] = row[i]
                self.cw[i] = _CW[Command.ENABLE_OPERATION]
        else:
            self._begin_stream(k)

    def _begin_stream(self, k: int) -> None:
        """Streaming starts: row 0 (where the axes stand) goes out at SYNC k+1, stream time 0."""
        self.enter(Phase.STREAM, k)
        self.k_stream0 = k + 1
        self.k_ref = self.k_stream0
        self.res.stream_start_s = self.k_stream0 * self.cycle_s
        self.setpoints.start()
        self.setpoints.first(self.target)
        for i in range(self.n):
            self.cw[i] = _CW[Command.ENABLE_OPERATION]

    def _stream(self, k: int, now_ns: int) -> None:
        if not self.setpoints.advance(self.target):
            self.enter(Phase.SETTLE, k)
            self.settle_ok = 0
        for i in range(self.n):
            self.cw[i] = _CW[Command.ENABLE_OPERATION]

    def _settle(self, k: int, now_ns: int) -> None:
        self.setpoints.final(self.target)
        track = self.track
        if all(track.fresh[i] and abs(track.pos[i] - self.target[i]) <= SETTLE_TOL_COUNTS for i in range(self.n)):
            self.settle_ok += 1
        else:
            self.settle_ok = 0
        t = self.elapsed(k)
        if (
            t >= self.timeouts.settle_min_s and self.settle_ok >= SETTLE_CONSECUTIVE
        ) or t >= self.timeouts.settle_max_s:
            self.res.final_error = [
                abs(track.pos[i] - self.target[i]) / a.counts_per_unit for i, a in enumerate(self.axes)
            ]
            self.enter(Phase.FINISH, k)
            self._finish(k, now_ns)

    def _finish(self, k: int, now_ns: int) -> None:
        brake.end_step(self, k)  # transition 5, the brake delay, then disable voltage
        if (self.all_states(State.SWITCH_ON_DISABLED) and k > self.phase_k + 1) or self.elapsed(
            k
        ) > self.timeouts.disable_s + self.timeouts.brake_delay_s:
            self.send_nmt(0x80)
            self.enter(Phase.DONE, k)

    # ------------------------------------------------------------------ end
    def finish(self, cycles: int) -> LoopResult:
        """Close the run: attribution of stalls, final states and errors, exit reason, stop latency."""
        res = self.res
        self.host.finish()
        res.cycles = cycles
        res.tpdo_late = self.track.late
        res.stalls = list(self.host.stalls)
        res.probe_cpus = [p.cpu for p in self.host.probes]
        watchdogs.attribute_missed_faults(self)
        res.final_states = list(self.track.states)
        if not res.final_error:
            res.final_error = [
                abs(self.target[i] - self.track.pos[i]) / a.counts_per_unit for i, a in enumerate(self.axes)
            ]
        res.faults = self.faults.sorted()
        res.exit_reason = self.faults.exit_reason()
        first_ns = self.faults.first_ns
        if first_ns is not None and self.stopped_ns is not None:
            res.stop_latency_s = max(0.0, (self.stopped_ns - first_ns) / 1e9)
        if not self.faults.any and res.refusal is not None:
            res.exit_reason = "refused"
        res.history = self.history.arrays() if self.history is not None else None
        if self.faults.any and res.stop_kind is None:
            res.stop_kind = "quick"
        res.stop_deviation = [d / a.counts_per_unit for d, a in zip(self.stop_dev, self.axes, strict=True)]
        if self.path is not None:
            res.path = self.path.describe()
        return res


def cw_toward(state: State | None, target: State, last_cw: int) -> int:
    """Controlword that moves a drive from ``state`` toward ``target`` (fault reset with its bit-7 edge)."""
    if state is None:
        return _CW[Command.DISABLE_VOLTAGE]
    cmd = cia402.next_command(state, target)
    if cmd is None:
        cmd = cia402.hold_command(target)
        if state is State.FAULT or state is State.FAULT_REACTION_ACTIVE:
            return _CW[Command.DISABLE_VOLTAGE] if target is not State.QUICK_STOP_ACTIVE else _CW[Command.QUICK_STOP]
    if cmd is Command.FAULT_RESET and last_cw & cia402.CW_FAULT_RESET:
        return _CW[Command.DISABLE_VOLTAGE]  # bit 7 low first: reset acts on the edge
    return _CW[cmd]


def blend(
    start: list[int], end: list[int], cpu: list[float], v_max: list[float], a_max: list[float], dt: float
) -> list[list[int]]:
    """Rest-to-rest quintic from ``start`` to ``end`` (counts) within half of v_max and a_max; [] when equal."""
    d = [abs(e - s) / c for s, e, c in zip(start, end, cpu, strict=True)]
    if all(abs(e - s) < 1 for s, e in zip(start, end, strict=True)):
        return []
    T = dt
    for di, v, a in zip(d, v_max, a_max, strict=True):
        T = max(T, 1.875 * di / (0.5 * v), math.sqrt(5.7735 * di / (0.5 * a)))
    n = math.ceil(T / dt)
    out = []
    for j in range(1, n + 1):
        s = j / n
        b = s * s * s * (10 - 15 * s + 6 * s * s)
        out.append([round(s0 + (e - s0) * b) for s0, e in zip(start, end, strict=True)])
    return out
