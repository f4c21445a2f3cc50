"""Executor: checks, bus, bring-up, cyclic loop, controlled stop, report (issue items 1-9).

``prepare`` runs every check that needs no bus (exact verification, setpoint
table, bus load); ``execute`` opens the bus, brings the drives up, runs the
cyclic loop (:mod:`woodctl.bus.cyclic`) and returns the metrics report
(DESIGN 3.7) and the exit code.  ``woodctl stream`` and ``woodctl demo`` are
thin layers over these two.

Exit codes: 1 the plan or its table violates a limit (nothing is sent), 2 bad
input, an overloaded bus, or a plan whose first point is too far from where an
axis stands (refused before enabling), 4 a fault (after the controlled stop),
130 SIGINT/SIGTERM (after the controlled stop).

Imports: numpy, python-can, canopen and the standard library; never scipy,
filterpy, CasADi or matplotlib.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import can
import numpy as np

from . import busload, cia402
from .bringup import DriveSettings, configure_drive, describe, executor_od, interpolation_period
from .cyclic import CyclicLoop, Feedback, LoopResult
from .log import CountingBus, FrameLog
from .monitor import Fault
from .setpoints import SetpointTable, build_table
from ..errors import BusError, Interrupted, TaskError, UsageError, VerificationError

__all__ = ["StreamOptions", "Prepared", "options_from_task", "prepare", "execute", "RunOutcome", "write_report"]


@dataclass(frozen=True)
class StreamOptions:
    """Everything the executor needs besides the plan (SI units unless named).

    ``bitrate = 0`` means a bus without a bit rate (python-can ``virtual``):
    the bus-load check is skipped (the estimate at 1 Mbit/s is still printed
    by ``--dry-run``).
    """

    interface: str
    channel: str
    bitrate: int
    nodes: tuple[int, ...]
    cycle_s: float
    counts_per_unit: tuple[float, ...]
    heartbeat_ms: int
    heartbeat_timeout_ms: int
    following_error: tuple[float, ...]
    start_tolerance: tuple[float, ...]
    eds: str | None = None
    log_path: str | None = None
    report_path: str | None = None
    sigint_at: float | None = None
    realtime: bool = True
    bootup_timeout_s: float = cia402.BOOTUP_TIMEOUT_S
    settle_hold_s: float = 0.0
    bus_kwargs: dict[str, Any] = field(default_factory=dict)


def options_from_task(task, **overrides: Any) -> StreamOptions:
    """StreamOptions from a task's ``[can]`` table, with keyword overrides (None values ignored)."""
    c = task.can
    J = task.n_joints
    o = StreamOptions(
        interface=c.interface, channel=c.channel, bitrate=c.bitrate,
        nodes=tuple(c.nodes) if c.nodes else tuple(range(1, J + 1)),
        cycle_s=c.cycle_ms * 1e-3, counts_per_unit=tuple(c.counts_per_unit),
        heartbeat_ms=c.heartbeat_ms, heartbeat_timeout_ms=c.heartbeat_timeout_ms,
        following_error=tuple(c.following_error), start_tolerance=tuple(c.start_tolerance), eds=c.eds)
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
    names: list[str]

    def bringup_lines(self) -> list[str]:
        """The bring-up sequence as text."""
        return describe(self.options.nodes, self.settings)


def prepare(plan, options: StreamOptions, task_bitrate: int | None = None) -> Prepared:
    """Exact verification, setpoint table and bus load, with their exit codes; opens no bus.

    Raises
    ------
    VerificationError
        (exit 1) the plan's exact peaks exceed a limit, or the table's steps do.
    UsageError / TaskError
        (exit 2) overloaded bus, node/joint count mismatch, cycle not representable.
    """
    J = len(plan.joints)
    names = [j.name for j in plan.joints]
    o = options
    for fld, val in (("--nodes", o.nodes), ("can.counts_per_unit", o.counts_per_unit),
                     ("can.following_error", o.following_error), ("can.start_tolerance", o.start_tolerance)):
        if len(val) != J:
            raise UsageError(f"{fld}: the plan has {J} joints, got {len(val)} values ({', '.join(map(str, val))})")
    if len(set(o.nodes)) != J or not all(1 <= n <= 127 for n in o.nodes):
        raise UsageError(f"--nodes: need {J} distinct node ids in 1..127, got {','.join(map(str, o.nodes))}")
    if not (o.cycle_s > 0 and math.isfinite(o.cycle_s)):
        raise UsageError(f"--cycle-ms: must be > 0, got {o.cycle_s * 1e3:g}")
    cycle_us = o.cycle_s * 1e6
    if abs(cycle_us - round(cycle_us)) > 1e-6:
        raise UsageError(f"--cycle-ms: must be a whole number of microseconds, got {o.cycle_s * 1e3:g}")
    try:
        interpolation_period(int(round(cycle_us)))
    except ValueError as exc:
        raise UsageError(f"--cycle-ms: {exc}") from None
    rep = plan.verify()
    if not rep.feasible:
        raise VerificationError("plan fails exact verification: " + "; ".join(rep.violations))
    hold = int(math.ceil(o.settle_hold_s / o.cycle_s)) if o.settle_hold_s > 0 else 0
    table = build_table(plan, o.cycle_s, o.counts_per_unit, hold=hold, names=names)
    load = busload.check(J, o.cycle_s, o.bitrate, o.heartbeat_ms * 1e-3)
    ref_rate = o.bitrate or task_bitrate or 1_000_000
    load_ref = busload.estimate(J, o.cycle_s, ref_rate, o.heartbeat_ms * 1e-3)
    fe_ms = max(1, int(math.ceil(10 * o.cycle_s * 1e3)))
    settings = [DriveSettings(cycle_us=int(round(cycle_us)), heartbeat_ms=o.heartbeat_ms,
                              heartbeat_timeout_ms=o.heartbeat_timeout_ms,
                              following_error_counts=int(round(o.following_error[i] * o.counts_per_unit[i])),
                              following_error_timeout_ms=fe_ms) for i in range(J)]
    return Prepared(plan, o, table, load, load_ref, settings, names)


@dataclass
class RunOutcome:
    """What ``execute`` returns."""

    report: dict[str, Any]
    exit_code: int
    loop: LoopResult | None
    table: SetpointTable
    history: dict[str, np.ndarray] | None = None


def _pct(values: Sequence[int], scale: float) -> dict[str, float]:
    if not values:
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(values, dtype=float) * scale
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def _history_arrays(res: LoopResult, J: int) -> dict[str, np.ndarray] | None:
    if not res.history:
        return None
    t = np.array([h[0] for h in res.history])
    return {"t": t,
            "target_counts": np.array([h[1] for h in res.history], dtype=float).reshape(-1, J),
            "actual_counts": np.array([h[2] for h in res.history], dtype=float).reshape(-1, J),
            "v_est": np.array([h[3] for h in res.history]).reshape(-1, J),
            "a_est": np.array([h[4] for h in res.history]).reshape(-1, J),
            "fresh": np.array([h[5] for h in res.history], dtype=bool).reshape(-1, J)}


def build_report(prep: Prepared, res: LoopResult | None, log: FrameLog | None, faults: list[Fault],
                 exit_reason: str, info: dict[str, Any]) -> dict[str, Any]:
    """The metrics report (DESIGN 3.7) plus an ``info`` object with context."""
    o = prep.options
    J = len(o.nodes)
    joints = []
    for i in range(J):
        st = res.stats[i] if res is not None and res.stats else None
        fs = res.final_states[i] if res is not None and res.final_states else None
        joints.append({
            "name": prep.names[i], "node": o.nodes[i],
            "final_error": float(res.final_error[i]) if res is not None and res.final_error else None,
            "max_following_error": st.max_following_error if st else None,
            "max_est_velocity": st.max_est_velocity if st else None,
            "max_est_acceleration": st.max_est_acceleration if st else None,
            "v_max": float(prep.plan.joints[i].v_max), "a_max": float(prep.plan.joints[i].a_max),
            "final_state": fs.name if fs is not None else None,
        })
    log_path = str(o.log_path) if o.log_path else None
    return {
        "cycle_s": o.cycle_s,
        "cycles": res.cycles if res else 0,
        "missed_cycles": res.missed_cycles if res else 0,
        "tpdo_late": res.tpdo_late if res else 0,
        "lateness_us": _pct(res.lateness_ns if res else [], 1e-3),
        "cpu_us_per_cycle": {k: v for k, v in _pct(res.cpu_ns if res else [], 1e-3).items() if k != "max"},
        "frames_sent": log.n_sent if log else 0,
        "frames_received": log.n_received if log else 0,
        "log_path": log_path,
        "log_frames": (log.n_written if (log and log_path) else 0),
        "faults": [f.as_dict() for f in faults],
        "stop_latency_s": res.stop_latency_s if res else None,
        "exit_reason": exit_reason,
        "joints": joints,
        "info": info,
    }


def write_report(report: dict[str, Any], path: str | os.PathLike) -> None:
    """Write the report as JSON (creating the folder)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(report, indent=1, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    return str(o)


def _open_bus(o: StreamOptions) -> can.BusABC:
    kwargs = dict(o.bus_kwargs)
    if o.interface not in ("virtual", "socketcan") and o.bitrate:
        kwargs.setdefault("bitrate", o.bitrate)
    try:
        if o.interface == "virtual":
            from .vbus import FastVirtualBus
            return FastVirtualBus(channel=o.channel, **kwargs)
        return can.Bus(interface=o.interface, channel=o.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise UsageError(f"--interface {o.interface} --channel {o.channel}: cannot open the bus ({exc})") from None


def execute(prep: Prepared, on_ready: Callable[[], None] | None = None) -> RunOutcome:
    """Open the bus, bring the drives up, stream, stop, report.

    Returns
    -------
    RunOutcome
        ``exit_code`` 0 (completed), 4 (fault) or 130 (signal); the report is
        also written to ``options.report_path`` when set.

    Raises
    ------
    TaskError
        (exit 2) the plan's first point is farther than ``start_tolerance``
        from an axis' actual position (nothing was enabled).
    UsageError
        (exit 2) the bus cannot be opened.
    """
    import canopen   # here, not at module level: ``--dry-run`` and ``--help`` never need it

    o = prep.options
    J = len(o.nodes)
    table = prep.table
    t_wall = time.time()
    bus = _open_bus(o)
    log: FrameLog | None = None
    notifier = None
    res: LoopResult | None = None
    faults: list[Fault] = []
    exit_reason = "fault"
    info: dict[str, Any] = {"interface": o.interface, "channel": o.channel, "bitrate": o.bitrate,
                            "nodes": list(o.nodes), "setpoints": len(table), "plan_total_time_s":
                            float(prep.plan.total_time),
                            "bus_load": (prep.load.load if prep.load else None),
                            "bus_load_at_bitrate": prep.load_at_task_bitrate.load if prep.load_at_task_bitrate
                            else None,
                            "sent_frames_logged_from": "send path (no receive_own_messages)",
                            "heartbeat_ms": o.heartbeat_ms, "heartbeat_timeout_ms": o.heartbeat_timeout_ms}
    refusal: str | None = None
    interrupted: list[tuple[str, int]] = []
    loop: CyclicLoop | None = None
    main = threading.current_thread() is threading.main_thread()
    old_handlers: dict[int, Any] = {}

    def on_signal(signum: int, frame: Any) -> None:
        if loop is not None:                     # the loop reacts in its next cycle, even before it runs
            loop.on_signal(signum, frame)
        elif not interrupted:
            interrupted.append(("sigint" if signum == signal.SIGINT else "sigterm", time.perf_counter_ns()))

    def check_abort() -> None:
        if interrupted:
            raise Interrupted(f"{interrupted[0][0].upper()} during bring-up; nothing was enabled")

    if main:
        for s in (signal.SIGINT, signal.SIGTERM):
            old_handlers[s] = signal.signal(s, on_signal)
    network = None
    try:
        log = FrameLog(o.log_path, channel=o.channel)
        fb = Feedback(o.nodes, log)
        network = canopen.Network()
        network.bus = CountingBus(bus, log)
        notifier = can.Notifier(bus, [fb, network.listeners[0]], timeout=0.05)
        network.notifier = notifier
        rx_threads = [r for r in notifier._readers if isinstance(r, threading.Thread)]

        def rx_alive() -> bool:
            return notifier.exception is None and all(t.is_alive() for t in rx_threads)

        # ---------------------------------------------------------------- NMT reset, boot-up
        if on_ready is not None:
            on_ready()
        t_reset = time.perf_counter_ns()
        for n in o.nodes:
            network.bus.send(can.Message(arbitration_id=cia402.NMT_COB_ID, data=[0x82, n], is_extended_id=False))
        deadline = time.monotonic() + o.bootup_timeout_s
        while not all(ns > t_reset for ns in fb.bootup_ns):
            check_abort()
            if time.monotonic() > deadline:
                missing = [str(o.nodes[i]) for i in range(J) if fb.bootup_ns[i] <= t_reset]
                raise BusError(f"node(s) {', '.join(missing)}: no boot-up message within {o.bootup_timeout_s:g} s "
                               f"after NMT reset communication on {o.interface} {o.channel}")
            time.sleep(0.002)
        # ---------------------------------------------------------------- SDO configuration
        rpdo_fmt = None
        sdo_nodes = {}
        for i, n in enumerate(o.nodes):
            od = canopen.import_od(o.eds, n) if o.eds else executor_od(n)
            node = canopen.RemoteNode(n, od)
            network.add_node(node)
            sdo_nodes[i] = node
            rl, tl = configure_drive(node, prep.settings[i], check_abort)
            fb.set_tpdo_format(tl.struct_format)
            rpdo_fmt = rl.struct_format
            check_abort()
        info["rpdo_format"] = rpdo_fmt
        # ---------------------------------------------------------------- cyclic phase
        rows = table.rows()
        loop = CyclicLoop(bus, log, fb, o.nodes, rows, list(rows[0]), o.counts_per_unit,
                          [j.v_max for j in prep.plan.joints], [j.a_max for j in prep.plan.joints],
                          o.start_tolerance, o.following_error, o.cycle_s, o.heartbeat_ms,
                          o.heartbeat_timeout_ms, rpdo_format=rpdo_fmt or "<Hi", rx_alive=rx_alive,
                          sdo_nodes=sdo_nodes, sigint_at=o.sigint_at, names=prep.names, realtime=o.realtime,
                          install_signals=False)
        log.gate = loop.gate
        if interrupted:                          # a signal between the last bring-up check and the loop
            loop.signal_flag = interrupted[0]
        res = loop.run()
        faults = res.faults
        info["realtime"] = res.realtime
        info["stream_start_s"] = res.stream_start_s
        info["send_errors"] = res.send_errors
        info["t0_monotonic_ns"] = res.t0_ns
        info["late_events"] = [[k, round(t / 1e9, 6), round(late / 1e3, 1), ph] for k, t, late, ph in
                               res.late_events]
        info["threads"] = {str(t.native_id): t.name for t in threading.enumerate()}
        if res.faults:
            info["first_fault_cycle"] = min(f.cycle for f in res.faults if f.cycle >= 0) if any(
                f.cycle >= 0 for f in res.faults) else None
        if res.unconfirmed_nodes:
            info["unconfirmed_nodes"] = res.unconfirmed_nodes
        if res.stop_states:
            info["states_at_stop"] = res.stop_states
        refusal = res.refusal
        exit_reason = res.exit_reason
        # ---------------------------------------------------------------- drives stop watching us
        for node in sdo_nodes.values():
            try:
                node.sdo.download(0x1016, 1, b"\x00\x00\x00\x00")
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass
    except (BusError, can.CanError, OSError) as exc:
        if not isinstance(exc, BusError):
            exc = BusError(f"{o.interface} {o.channel}: bus error during bring-up: {exc}")
        faults = [Fault(0.0, None, "bring-up", str(exc))]
        exit_reason = "fault"
        bringup_error: BaseException | None = exc
    except Interrupted as exc:
        faults = [Fault(0.0, None, interrupted[0][0] if interrupted else "sigint", str(exc))]
        exit_reason = "interrupted"
        bringup_error = exc
    else:
        bringup_error = None
    finally:
        if notifier is not None:
            notifier.stop(timeout=2.0)
        if log is not None:
            log.close()
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
        for s, h in old_handlers.items():
            signal.signal(s, h)
    info["wall_time_s"] = time.time() - t_wall
    if refusal is not None:
        raise TaskError(f"start position: {refusal}; nothing was enabled")
    if res is None and bringup_error is not None:
        report = build_report(prep, None, log, faults, exit_reason, info)
        if o.report_path:
            write_report(report, o.report_path)
        raise bringup_error
    report = build_report(prep, res, log, faults, exit_reason, info)
    if o.report_path:
        write_report(report, o.report_path)
    code = {"completed": 0, "fault": BusError.exit_code, "interrupted": Interrupted.exit_code}.get(exit_reason, 4)
    return RunOutcome(report, code, res, table, _history_arrays(res, J) if res else None)
