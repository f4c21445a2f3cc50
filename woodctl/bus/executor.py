"""Executor: checks, bus session, bring-up, cyclic loop, controlled stop, report.

``prepare`` runs every check that needs no bus (axes against the plan, the
cycle and the heartbeats, exact verification, the setpoint table -- sized
before it is allocated -- and the bus load) and derives the loop's time
limits; ``--dry-run`` stops there.  ``execute`` opens a
:class:`~woodctl.bus.session.BusSession`, brings the drives up, runs the
cyclic loop (:mod:`woodctl.bus.loop.cyclic`) and returns the metrics report and
the exit code.  ``woodctl stream`` and ``woodctl demo`` are thin layers over
these two.

Exit codes: 1 the plan or its table violates a limit (nothing is sent), 2 bad
input, an overloaded bus, or a plan whose first point is too far from where an
axis stands (refused before enabling), 4 a fault (after the controlled stop),
130 SIGINT/SIGTERM (after the controlled stop).

Imports: numpy, python-can, canopen and the standard library; never scipy,
filterpy, CasADi or matplotlib.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import can
import numpy as np

from ..cia402 import busload
from ..cia402 import profile as cia402
from ..errors import BusError, Interrupted, TaskError, UsageError, VerificationError
from .config import (
    AxisConfig,
    LoopTimeouts,
    heartbeat_period_ms,
    ride_through_timeouts,
    strict_timeouts,
)
from .drive import drivelimits
from .drive.bringup import DriveSettings, configure_drive, describe, drive_settings, executor_od, interpolation_period
from .drive.drivecheck import restore_consumers
from .host.hostwatch import HostWatch
from .host.realtime import RealtimeSetup
from .host.signals import SignalCatcher
from .listen import listen_window_s, refuse_other_master
from .loop.cyclic import CyclicLoop
from .loop.faultlog import Fault, FaultKind
from .loop.phases import LoopLogic, LoopResult
from .motion.pathclock import MAX_OVERRIDE, PathClock, PathSampler
from .motion.pathsource import PathSetpoints
from .motion.setpoints import SetpointTable, TableSetpoints, build_table, check_table_size
from .operator.controls import OperatorControls, check_override
from .report import build_report, write_report
from .session import BusSession

__all__ = [
    "StreamOptions",
    "Prepared",
    "options_from_task",
    "prepare",
    "execute",
    "RunOutcome",
    "write_report",
    "bring_up",
    "release_drives",
    "listen_first",
    "open_session",
]


@dataclass(frozen=True)
class StreamOptions:
    """Everything the executor needs besides the plan (SI units unless named).

    ``bitrate = 0`` means a bus without a bit rate (python-can ``virtual``):
    the bus-load check is skipped.  ``ride_through_s`` None keeps the strict
    time limits of real drives (:func:`~woodctl.bus.config.strict_timeouts`);
    a value rides through host freezes that long
    (:func:`~woodctl.bus.config.ride_through_timeouts`); ``timeouts`` set
    explicitly wins over both.  ``cycle_flag`` names where the cycle came from
    (``can.cycle_ms`` or ``--cycle-ms``) for messages.
    """

    interface: str
    channel: str
    bitrate: int
    axes: tuple[AxisConfig, ...]
    cycle_s: float
    heartbeat_ms: int
    heartbeat_timeout_ms: int
    eds: str | None = None
    log_path: str | None = None
    report_path: str | None = None
    realtime: bool = True
    ride_through_s: float | None = None
    timeouts: LoopTimeouts | None = None
    sigint_at: float | None = None
    master_stalls: tuple[tuple[float, float], ...] = ()
    #: feed override at the start, 0..MAX_OVERRIDE (the path clock ramps to it)
    override: float = 1.0
    #: scripted operator commands ``(at_s, "hold" | "resume" | "override", r)``, s after streaming starts
    operator_events: tuple[tuple[float, str, float], ...] = ()
    #: stream through the path clock (hold, resume, override, path stop); False: the plain table
    path_clock: bool = True
    settle_hold_s: float = 0.0
    #: SCHED_FIFO this far below the loop for the threads named ``others_fifo_named`` (prefixes): simulated
    #: drives running in the executor's process; None: none (the receive thread is always set up)
    others_fifo_below: int | None = None
    others_fifo_named: tuple[str, ...] = ()
    cycle_flag: str = "can.cycle_ms"
    log_flag: str = "--log"
    bus_kwargs: dict[str, Any] = field(default_factory=dict)
    #: the end sequence's brake delay (SWITCHED_ON held before disable voltage), s
    brake_delay_s: float = 0.1
    #: the ``[can]`` keys for real drives (woodctl.task.drive); ``enable_timeout_s`` None keeps the timeouts'
    enable_timeout_s: float | None = None
    mode_timeout_s: float = 0.5
    quick_stop_options: tuple[int, ...] = (6, 5, 2, 1)
    emcy_warnings: tuple[tuple[int, int], ...] = ()
    identity: tuple[int | None, int | None, int | None] | None = None
    heartbeat_node: int = cia402.EXECUTOR_NODE_ID
    fault_reset: bool = False

    @property
    def nodes(self) -> tuple[int, ...]:
        """Node id per axis."""
        return tuple(a.node for a in self.axes)


def options_from_task(task: Any, nodes: tuple[int, ...] | None = None, **overrides: Any) -> StreamOptions:
    """StreamOptions from a task's ``[can]`` table and joints, with keyword overrides (None values ignored)."""
    c = task.can
    J = task.n_joints
    nodes = tuple(nodes) if nodes else (tuple(c.nodes) if c.nodes else tuple(range(1, J + 1)))
    if len(nodes) != J:
        raise UsageError(f"--nodes: the task has {J} joints, got {len(nodes)} node ids ({','.join(map(str, nodes))})")
    axes = tuple(
        AxisConfig(
            node=nodes[i],
            name=j.name,
            counts_per_unit=float(c.counts_per_unit[i]),
            v_max=float(j.v_max),
            a_max=float(j.a_max),
            following_error=float(c.following_error[i]),
            start_tolerance=float(c.start_tolerance[i]),
            range=(float(j.range[0]), float(j.range[1])),
        )
        for i, j in enumerate(task.joints)
    )
    o = StreamOptions(
        interface=c.interface,
        channel=c.channel,
        bitrate=c.bitrate,
        axes=axes,
        cycle_s=c.cycle_ms * 1e-3,
        heartbeat_ms=c.heartbeat_ms,
        heartbeat_timeout_ms=c.heartbeat_timeout_ms,
        eds=c.eds,
        brake_delay_s=getattr(c, "brake_delay_ms", 100) * 1e-3,
        enable_timeout_s=c.enable_timeout_s,
        mode_timeout_s=c.mode_timeout_s,
        quick_stop_options=tuple(c.quick_stop_options),
        emcy_warnings=tuple(c.emcy_warnings),
        identity=c.identity,
        heartbeat_node=c.heartbeat_node,
        fault_reset=c.fault_reset,
    )
    return replace(o, **{k: v for k, v in overrides.items() if v is not None})


@dataclass
class Prepared:
    """Result of the bus-free checks."""

    plan: Any
    options: StreamOptions
    table: SetpointTable
    load: busload.BusLoad | None
    load_at_task_bitrate: busload.BusLoad | None
    settings: list[DriveSettings]
    timeouts: LoopTimeouts
    clock: PathClock | None = None
    sampler: PathSampler | None = None
    #: a setpoint source of its own for the STREAM phase (the jog: woodctl.bus.operator.jog.Jog), else None
    source: Any = None
    #: after bring-up, called with every drive's actual position (counts, by SDO); the Prepared it returns
    #: is streamed instead (``woodctl move``, ``--move-to-start``, ``woodctl jog``); None: this one
    replan: Callable[[list[int]], Prepared] | None = None
    #: ``(session, prep, signals, rpdo_format)`` after bring-up, before the job's loop, on the same session:
    #: homing (``woodctl.bus.drive.homing_run.homing_hook``; its BusError: exit 4) or the refusal of unhomed joints
    #: (``refusal_hook``; TaskError: exit 2)
    before_stream: Callable[[BusSession, Prepared, SignalCatcher, str], None] | None = None

    @property
    def names(self) -> list[str]:
        """Joint names."""
        return [a.name for a in self.options.axes]

    def bringup_lines(self) -> list[str]:
        """The bring-up sequence as text, for the object dictionaries the real run uses (the EDS's)."""
        o = self.options
        return describe(o.nodes, self.settings, [drive_od(o.eds, n) for n in o.nodes] if o.eds else None)


def check_cycle(o: StreamOptions) -> int:
    """The cycle in whole µs; exit 2 naming ``can.cycle_ms`` or ``--cycle-ms`` otherwise."""
    fld = o.cycle_flag
    ms = o.cycle_s * 1e3
    if not (o.cycle_s > 0 and math.isfinite(o.cycle_s)):
        raise UsageError(f"{fld}: must be > 0 ms, got {ms:.4g}")
    cycle_us = o.cycle_s * 1e6
    if abs(cycle_us - cia402.cycle_us(o.cycle_s)) > 1e-6:
        raise UsageError(f"{fld}: must be a whole number of microseconds, got {ms:.6g} ms")
    try:
        interpolation_period(cia402.cycle_us(o.cycle_s))
    except ValueError as exc:
        raise UsageError(f"{fld}: {ms:.4g} ms: {exc}") from None
    hb_period = heartbeat_period_ms(o.heartbeat_ms, o.cycle_s)
    if hb_period >= o.heartbeat_timeout_ms:
        raise UsageError(
            f"{fld}: {ms:.4g} ms cycle: the executor's heartbeat goes out every {hb_period:.4g} ms, "
            f"not within can.heartbeat_timeout_ms = {o.heartbeat_timeout_ms}: every drive would "
            f"time out"
        )
    return cia402.cycle_us(o.cycle_s)


def loop_timeouts(o: StreamOptions) -> LoopTimeouts:
    """The loop's time limits for these options (see :mod:`woodctl.bus.config`); ``enable_timeout_s``
    (``can.enable_timeout_s``) raises the enable limit, never lowers it; explicit ``o.timeouts`` keep
    their own brake delay."""
    if o.timeouts is not None:
        to = o.timeouts
    else:
        if o.ride_through_s is not None:
            to = ride_through_timeouts(o.cycle_s, o.heartbeat_ms, o.ride_through_s)
        else:
            to = strict_timeouts(o.cycle_s, o.heartbeat_ms, o.heartbeat_timeout_ms)
        to = replace(to, brake_delay_s=o.brake_delay_s)
    if o.enable_timeout_s is not None and o.enable_timeout_s > to.enable_s:
        to = to.scaled(enable_s=o.enable_timeout_s)
    return to


def drive_od(eds: str | None, node: int) -> Any:
    """The object dictionary bring-up uses for ``node``: the EDS's, else :func:`executor_od`."""
    if eds:
        from ..cia402.eds import load_eds

        return load_eds(eds, node)
    return executor_od(node)


def prepare(plan: Any, options: StreamOptions, task_bitrate: int | None = None) -> Prepared:
    """Every check that needs no bus, with its exit code; opens no bus.

    Raises
    ------
    VerificationError
        (exit 1) the plan's exact peaks exceed a limit, or the table's steps do.
    UsageError / TaskError
        (exit 2) overloaded bus, axis/joint count mismatch, a cycle not representable or too long for the
        heartbeats, a table too large.
    """
    o = options
    J = len(plan.joints)
    if len(o.axes) != J:
        raise UsageError(f"--nodes: the plan has {J} joints, got {len(o.axes)} axes ({','.join(map(str, o.nodes))})")
    if len(set(o.nodes)) != J or not all(1 <= n <= 127 for n in o.nodes):
        raise UsageError(f"--nodes: need {J} distinct node ids in 1..127, got {','.join(map(str, o.nodes))}")
    cycle_us = check_cycle(o)
    check_override(o.override, "--override", MAX_OVERRIDE)
    hold = math.ceil(o.settle_hold_s / o.cycle_s) if o.settle_hold_s > 0 else 0
    check_table_size(float(plan.total_time), o.cycle_s, hold)
    rep = plan.verify()
    violations = drivelimits.blocking_violations(rep)
    if violations:
        raise VerificationError("plan fails exact verification: " + "; ".join(violations))
    table = build_table(plan, o.cycle_s, [a.counts_per_unit for a in o.axes], hold=hold, names=[a.name for a in o.axes])
    load = busload.check(J, o.cycle_s, o.bitrate, o.heartbeat_ms * 1e-3)
    ref_rate = o.bitrate or task_bitrate or 1_000_000
    load_ref = busload.estimate(J, o.cycle_s, ref_rate, o.heartbeat_ms * 1e-3)
    settings = drive_settings(o, cycle_us)
    clock = sampler = None
    if o.path_clock:
        # the stop bound (simulated stops, ~0.6 s at 2 ms) is computed here, off the bus
        clock = PathClock(plan, o.cycle_s, override=o.override)
        sampler = PathSampler(plan, [a.counts_per_unit for a in o.axes], names=[a.name for a in o.axes])
    return Prepared(plan, o, table, load, load_ref, settings, loop_timeouts(o), clock, sampler)


@dataclass
class RunOutcome:
    """What ``execute`` returns."""

    report: dict[str, Any]
    exit_code: int
    loop: LoopResult | None
    table: SetpointTable
    history: dict[str, np.ndarray] | None = None
    report_error: str | None = None


def _info(prep: Prepared) -> dict[str, Any]:
    o = prep.options
    return {
        "interface": o.interface,
        "channel": o.channel,
        "bitrate": o.bitrate,
        "nodes": list(o.nodes),
        "setpoints": len(prep.table),
        "plan_total_time_s": float(prep.plan.total_time),
        "bus_load": prep.load.load if prep.load else None,
        "bus_load_at_bitrate": prep.load_at_task_bitrate.load if prep.load_at_task_bitrate else None,
        "sent_frames_logged_from": "send path (no receive_own_messages)",
        "heartbeat_ms": o.heartbeat_ms,
        "heartbeat_timeout_ms": o.heartbeat_timeout_ms,
        "timeouts": {k: round(v, 6) for k, v in prep.timeouts.__dict__.items()},
    }


def open_session(o: StreamOptions) -> BusSession:
    """The bus session of these options (not yet entered: ``with open_session(o) as s``)."""
    return BusSession(
        o.interface,
        o.channel,
        o.bitrate,
        o.nodes,
        o.log_path,
        probes=o.realtime,
        bus_kwargs=o.bus_kwargs,
        log_flag=o.log_flag,
        cycle_ns=cia402.cycle_ns(o.cycle_s),
    )


def bring_up(s: BusSession, prep: Prepared, sig: SignalCatcher) -> str:
    """NMT reset, boot-up of every drive, SDO configuration; returns the RPDO struct format."""
    import canopen

    o = prep.options
    feedback = s.feedback
    t_reset = time.perf_counter_ns()
    for n in o.nodes:
        s.network.bus.send(can.Message(arbitration_id=cia402.NMT_COB_ID, data=[0x82, n], is_extended_id=False))
    deadline = time.monotonic() + prep.timeouts.bootup_s
    while not all(ns > t_reset for ns in feedback.bootup_ns):
        sig.check()
        if time.monotonic() > deadline:
            missing = [str(n) for i, n in enumerate(o.nodes) if feedback.bootup_ns[i] <= t_reset]
            raise BusError(
                f"node(s) {', '.join(missing)}: no boot-up message within {prep.timeouts.bootup_s:g} s "
                f"after NMT reset communication on {o.interface} {o.channel}"
            )
        time.sleep(0.002)
    rpdo_fmt = "<Hi"
    s.drive_notes = {}
    for i, n in enumerate(o.nodes):
        od = canopen.import_od(o.eds, n) if o.eds else executor_od(n)
        node = canopen.RemoteNode(n, od)
        s.network.add_node(node)
        s.sdo_nodes[i] = node
        notes: dict[str, Any] = {}
        s.drive_notes[n] = notes
        rl, tl = configure_drive(node, prep.settings[i], sig.check, notes)
        node.sdo.RESPONSE_TIMEOUT = prep.timeouts.sdo_s
        feedback.set_tpdo_format(tl.struct_format)
        rpdo_fmt = rl.struct_format
        sig.check()
    # bring-up read 0x6041 by SDO: those answers are not the loop's polls of drives without TPDOs
    feedback.sdo_status.clear()
    return rpdo_fmt


def release_drives(s: BusSession) -> dict[int, str]:
    """0x1016:1 back to the value bring-up read (0 where it could not): the drives stop watching the
    executor's heartbeat (best effort; drives without 0x1016 are left alone)."""
    notes = getattr(s, "drive_notes", {})
    nodes = [nd for nd in getattr(s, "sdo_nodes", {}).values() if "consumer_1016" in notes.get(nd.id, {})]
    return restore_consumers(nodes, {n: v.get("consumer_1016") for n, v in notes.items()})


def listen_first(s: BusSession, o: StreamOptions, sig: SignalCatcher) -> float:
    """Listen for another master before sending anything (woodctl.bus.listen), then watch for one."""
    window = listen_window_s(o.heartbeat_ms, o.cycle_s)
    t = refuse_other_master(s.feedback.watch, window, f"--interface {o.interface} --channel {o.channel}", sig.check)
    s.feedback.watch.arm()
    return t


def setpoint_source(prep: Prepared) -> TableSetpoints:
    """The STREAM phase's setpoints: the Prepared's own source, through the path clock, or the plain table."""
    if prep.source is not None:
        return prep.source
    if prep.clock is not None and prep.sampler is not None:
        return PathSetpoints(prep.table, prep.clock, prep.sampler)
    return TableSetpoints(prep.table)


def build_loop(
    s: BusSession, prep: Prepared, sig: SignalCatcher, rpdo_fmt: str, controls: OperatorControls | None = None
) -> CyclicLoop:
    """The cyclic loop over an open session."""
    o = prep.options
    logic = LoopLogic(
        o.axes,
        o.cycle_s,
        prep.timeouts,
        setpoint_source(prep),
        s.feedback,
        o.heartbeat_timeout_ms,
        rx_alive=s.receiver.alive,
        log_error=lambda: s.log.describe_error() if s.log.error is not None else None,
        signal_flag=sig.flag,
        sigint_at=o.sigint_at,
        master_stalls=o.master_stalls,
        hostwatch=HostWatch(None, s.probes),
        controls=controls,
        operator_events=o.operator_events,
    )
    logic.emcy_warnings = o.emcy_warnings
    loop = CyclicLoop(s.bus, s.log, s.feedback, logic, o.heartbeat_ms, rpdo_format=rpdo_fmt)
    loop.hb_msg.arbitration_id = cia402.heartbeat_cob_id(o.heartbeat_node)
    s.log.gate = loop.gate
    return loop


def read_positions(s: BusSession, prep: Prepared) -> list[int]:
    """Position actual value 0x6064 of every drive by SDO (after bring-up, before NMT start), counts."""
    out = []
    for i, a in enumerate(prep.options.axes):
        try:
            raw = s.sdo_nodes[i].sdo.upload(0x6064, 0)
        except Exception as exc:  # canopen's SDO errors: one line, exit 4
            raise BusError(f"node {a.node}: reading the actual position 0x6064 by SDO failed: {exc}") from None
        out.append(int.from_bytes(raw[:4], "little", signed=True))
    return out


def _before_loop(s: BusSession, prep: Prepared, sig: SignalCatcher, rpdo_fmt: str, info: dict[str, Any]) -> Prepared:
    """After bring-up: ``prep.before_stream`` (homing, or the refusal of unhomed joints) first, then
    ``prep.replan`` from where the axes then stand; returns the Prepared to stream."""
    info["rpdo_format"] = rpdo_fmt
    if prep.before_stream is not None:
        prep.before_stream(s, prep, sig, rpdo_fmt)
    return _replanned(s, prep, info)


def _replanned(s: BusSession, prep: Prepared, info: dict[str, Any]) -> Prepared:
    """``prep.replan`` applied to the actual positions (the same Prepared without one)."""
    if prep.replan is None:
        return prep
    prep = prep.replan(read_positions(s, prep))
    info.update(_info(prep), move=prep.plan.info.get("move"))
    return prep


def execute(
    prep: Prepared, on_ready: Callable[[], None] | None = None, controls: OperatorControls | None = None
) -> RunOutcome:
    """Open the bus, bring the drives up, stream, stop, report.

    ``controls``: operator commands from other threads (:class:`~woodctl.bus.operator.controls.OperatorControls`:
    ``hold()``, ``resume()``, ``set_override(r)``, ``stop()``); SIGUSR1 toggles hold/resume.  One is made
    when None (SIGUSR1 still works).  ``prep.before_stream`` runs after bring-up, before the loop.

    Returns
    -------
    RunOutcome
        ``exit_code`` 0 (completed), 4 (fault) or 130 (signal); the report is
        also written to ``options.report_path`` when set (``report_error`` says
        why it could not be).

    Raises
    ------
    TaskError
        (exit 2) the plan's first point is farther than ``start_tolerance``
        from an axis' actual position (nothing was enabled).
    UsageError
        (exit 2) the bus cannot be opened.
    BusError, Interrupted
        (exit 4 / 130) during bring-up, before anything was enabled (the report is written first).
    """
    o = prep.options
    t_wall = time.time()
    info = _info(prep)
    res: LoopResult | None = None
    faults: list[Fault] = []
    exit_reason = "fault"
    error: BaseException | None = None
    controls = controls if controls is not None else OperatorControls()
    with SignalCatcher(on_usr1=controls.toggle) as sig:
        with open_session(o) as s:
            try:
                if on_ready is not None:
                    on_ready()
                info["listened_s"] = listen_first(s, o, sig)  # exit 2 when another master is heard
                rpdo_fmt = bring_up(s, prep, sig)
                prep = _before_loop(s, prep, sig, rpdo_fmt, info)
                loop = build_loop(s, prep, sig, rpdo_fmt, controls)
                res = loop.run(
                    RealtimeSetup(
                        enabled=o.realtime,
                        helpers=[s.receiver.native_id or 0],
                        others_below=o.others_fifo_below,
                        others_named=o.others_fifo_named,
                    )
                )
                faults, exit_reason = res.faults, res.exit_reason
                info["restored"] = release_drives(s)
            except (BusError, can.CanError, OSError) as exc:
                if not isinstance(exc, BusError):
                    exc = BusError(f"{o.interface} {o.channel}: bus error during bring-up: {exc}")
                faults, exit_reason, error = [Fault(0.0, None, "bring-up", str(exc))], "fault", exc
            except Interrupted as exc:
                kind = sig.first[0] if sig.first else "sigint"
                faults, exit_reason, error = [Fault(0.0, None, kind, str(exc))], "interrupted", exc
            info["threads"] = {str(t.native_id): t.name for t in threading.enumerate()}
            info["drives"] = {str(n): v for n, v in getattr(s, "drive_notes", {}).items()}
        log = getattr(s, "log", None)
    if (
        log is not None
        and log.error is not None
        and res is not None
        and not any(f.kind == FaultKind.LOG_WRITE for f in faults)
    ):
        faults = [*faults, Fault(res.cycles * o.cycle_s, None, FaultKind.LOG_WRITE, log.describe_error())]
        exit_reason = "fault" if exit_reason == "completed" else exit_reason
    info["wall_time_s"] = time.time() - t_wall
    if res is not None:
        _loop_info(info, res)
        if res.refusal is not None and not res.faults:
            raise TaskError(
                f"start position: {res.refusal}; nothing was enabled (--move-to-start moves the axes there first)"
            )
    report = build_report(prep, res, log, faults, exit_reason, info)
    report_error = None
    if o.report_path:
        try:
            write_report(report, o.report_path)
        except UsageError as exc:
            report_error = str(exc)
    if error is not None and res is None:
        raise error
    code = {"completed": 0, "fault": BusError.exit_code, "interrupted": Interrupted.exit_code}.get(exit_reason, 4)
    return RunOutcome(report, code, res, prep.table, res.history if res else None, report_error)


def _loop_info(info: dict[str, Any], res: LoopResult) -> None:
    info["realtime"] = res.realtime
    info["stream_start_s"] = res.stream_start_s
    info["send_errors"] = res.send_errors
    info["t0_monotonic_ns"] = res.t0_ns
    info["first_fault_cycle"] = res.first_fault_cycle
    info["standstill_s"] = res.standstill_s
    if res.path is not None:
        info["path_clock"] = res.path
    if res.path_stop_escalated:
        info["path_stop_escalated"] = True
    info["freeze_probes"] = res.probe_cpus
    info["stalls"] = [
        {
            "time_s": round(s.time_s, 6),
            "ms": round(s.ms, 3),
            "cause": s.cause,
            "cpus": s.cpus,
            "steal_ms": round(s.steal_ms, 1),
        }
        for s in res.stalls
    ]
    info["late_events"] = [[None, round(s.time_s, 6), round(s.ms * 1e3, 1), s.cause] for s in res.stalls[:500]]
    if res.unconfirmed_nodes:
        info["unconfirmed_nodes"] = res.unconfirmed_nodes
    if res.stop_states:
        info["states_at_stop"] = res.stop_states
