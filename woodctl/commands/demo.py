"""``woodctl demo``: plan the paper's task and stream it to four simulated drives.

Steps: check the output paths, load the embedded task (``examples/paper.toml``),
plan it with synchronized GoldS-PSO (seed from the task), verify the plan
exactly, start four simulated CiA 402 drives (:mod:`woodctl.sim`), stream at
the task's cycle (2 ms) and print a summary: planned vs. tracked per joint,
timing, faults.  ``--json FILE`` writes the metrics report; ``--out DIR``
also writes the frame log (``frames.blf``), the figure (``tracking.png``),
the plan and the report.  Exit codes as for ``woodctl stream``.

The simulated drives run on the executor's host, so a host freeze stops them
together with the executor: the demo's time limits, on both sides, ride
through freezes up to ``DEMO_FREEZE_S`` (100 ms;
:func:`woodctl.bus.config.ride_through_timeouts`): the drives' SYNC
watchdog, the heartbeat consumer timeouts in both directions, the
executor's missed-cycle and stale-TPDO limits.  ``woodctl stream`` keeps the
strict limits of real drives.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ._common import bitrate_flag, cycle_ms_flag
from .stream import add_operator_arguments, ignore_usr1_until_streaming

#: the simulated drives run in the executor's process: their threads get SCHED_FIFO this far below the loop
#: (below the receive thread), so a busy machine cannot preempt one that holds the GIL
IN_PROCESS_DRIVES_FIFO_BELOW = 20
#: names of the simulated drives' threads (python-can's notifier and cyclic senders, the sim's watchdog)
IN_PROCESS_DRIVE_THREADS = ("Notifier for bus", "Cyclic send task", "woodctl-sim")
#: files ``--out`` writes
OUT_FILES = ("frames.blf", "tracking.png", "plan.json", "report.json")


def drive_sync_factor(timeouts: Any, cycle_s: float) -> float:
    """The simulated drives' SYNC timeout in cycles: the ride-through rule's (LoopTimeouts.drive_sync_timeout_s)."""
    from ..sim.rig import sim_sync_timeout_factor

    return max(sim_sync_timeout_factor(cycle_s), timeouts.drive_sync_timeout_s / cycle_s)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``woodctl demo``."""
    p.add_argument("--cycle-ms", type=cycle_ms_flag, default=None, help="cycle period, ms (default: the task's, 2)")
    p.add_argument("--json", default=None, metavar="FILE", help="write the metrics report (JSON)")
    p.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="FAULT",
        help="fault injection or operator command, e.g. heartbeat-loss:node=3:at=2.0, hold:at=2.0, "
        "override:at=1.0:r=0.5 (repeatable; kinds: " + ", ".join(_kinds()) + "; docs/sim.md)",
    )
    p.add_argument(
        "--out", default=None, metavar="DIR", help="also write frames.blf, tracking.png, plan.json, report.json here"
    )
    p.add_argument(
        "--bitrate",
        type=bitrate_flag,
        default=None,
        help="bit rate for the bus-load check (default 0: the virtual bus has no bit rate, so no check; "
        "the load at the task's bit rate is still printed)",
    )
    p.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO / CPU affinity")
    p.add_argument(
        "--in-process-drives",
        action="store_true",
        help="run the simulated drives in the executor's process on python-can's virtual bus (the "
        "layout before localcan; for comparison)",
    )
    add_operator_arguments(p)


def _kinds() -> tuple[str, ...]:
    from ..sim.faults import KINDS

    return KINDS


def operator_events(injections: Sequence) -> tuple[tuple[float, str, float], ...]:
    """The ``hold`` / ``resume`` / ``override`` injections as the executor's scripted commands."""
    return tuple(
        (i.at, i.kind, float("nan") if i.r is None else float(i.r))
        for i in injections
        if i.kind in ("hold", "resume", "override")
    )


def check_demo_ends(override: float, injections: Sequence) -> None:
    """A demo is a script and must end: refuse a feed that stays at 0 or a hold never resumed (exit 2).

    Replays ``--override`` and the ``hold`` / ``resume`` / ``override`` injections in time order.
    """
    from ..errors import UsageError

    held: float | None = None
    rate, rate_from = float(override), "--override"
    for i in sorted((i for i in injections if i.kind in ("hold", "resume", "override")), key=lambda i: i.at):
        if i.kind == "hold":
            held = i.at if held is None else held
        elif i.kind == "resume":
            held = None
        else:
            rate, rate_from = float(i.r), f"--inject {i.spec()}"
    if held is not None:
        raise UsageError(f"--inject hold:at={held:g}: no resume after it; a demo must end (add resume:at=...)")
    if not rate > 0:
        raise UsageError(f"{rate_from}: the feed stays at 0 to the end; a demo must end (give a rate > 0)")


def check_outputs(ns: argparse.Namespace) -> Path | None:
    """``--json`` and ``--out`` (a folder, created if missing, and the files in it), before any work (exit 2)."""
    from ..base.outputs import check_distinct, check_writable
    from ..errors import UsageError

    if ns.json:
        check_writable(ns.json, "--json")
    if not ns.out:
        return None
    out_dir = Path(ns.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out: {str(out_dir)!r} is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out: {str(out_dir)!r}: cannot create ({exc.strerror or exc})") from None
    for name in OUT_FILES:
        check_writable(out_dir / name, "--out")
    check_distinct({"--json": ns.json, **{f"--out ({n})": out_dir / n for n in OUT_FILES}}, {})
    return out_dir


def demo_options(
    task: Any, ns: argparse.Namespace, injections: Sequence, stalls: Sequence[tuple[float, float]], out_dir: Path | None
) -> Any:
    """Stream options of the demo: the drives' bus, ride-through limits, heartbeat timeouts that survive a freeze."""
    from ..bus.config import DEMO_FREEZE_S, ride_through_heartbeat_ms
    from ..bus.executor import options_from_task

    cycle_s = task.can.cycle_ms * 1e-3 if ns.cycle_ms is None else ns.cycle_ms * 1e-3
    sigint = [f.at for f in injections if f.kind == "sigint"]
    hbt = max(task.can.heartbeat_timeout_ms, ride_through_heartbeat_ms(task.can.heartbeat_ms, cycle_s, DEMO_FREEZE_S))
    return options_from_task(
        task,
        interface="virtual" if ns.in_process_drives else "localcan",
        channel=f"woodctl-demo-{os.getpid()}-{time.time_ns()}",
        bitrate=0 if ns.bitrate is None else ns.bitrate,
        cycle_s=cycle_s,
        cycle_flag="--cycle-ms" if ns.cycle_ms is not None else None,
        heartbeat_timeout_ms=hbt,
        ride_through_s=DEMO_FREEZE_S,
        log_path=str(out_dir / "frames.blf") if out_dir else None,
        log_flag="--out",
        sigint_at=min(sigint) if sigint else None,
        master_stalls=tuple(stalls),
        override=getattr(ns, "override", 1.0),
        operator_events=operator_events(injections),
        realtime=not ns.no_realtime,
        others_fifo_below=IN_PROCESS_DRIVES_FIFO_BELOW if ns.in_process_drives else None,
        others_fifo_named=IN_PROCESS_DRIVE_THREADS if ns.in_process_drives else (),
    )


def run(ns: argparse.Namespace) -> int:
    """Entry point of ``woodctl demo``."""
    ignore_usr1_until_streaming()
    from ..sim.faults import split_injections

    injections, stalls = split_injections(ns.inject)  # bad --inject: exit 2 before any work
    check_demo_ends(getattr(ns, "override", 1.0), injections)
    out_dir = check_outputs(ns)
    from ..bus.executor import prepare
    from ..planner import plan as make_plan
    from ..task import load_task
    from .stream import finish, run_with_controls, summary_lines

    task = load_task()
    t0 = time.perf_counter()
    plan = make_plan(task, "goldspso", "sync", seed=task.optimizer.seed)
    t_plan = time.perf_counter() - t0
    from ..sim.faults import check_times

    check_times(injections, plan.total_time)
    opts = demo_options(task, ns, injections, stalls, out_dir)
    prep = prepare(plan, opts, task_bitrate=task.can.bitrate)
    print(
        f"plan: GoldS-PSO, synchronized, seed {task.optimizer.seed}: segment times "
        + ", ".join(f"{t:.4f}" for t in plan.segment_times)
        + f" s, total {plan.total_time:.4f} s "
        f"({t_plan:.2f} s to plan)"
    )
    for line in summary_lines(prep):
        print(line)
    if injections:
        print("inject: " + ", ".join(f.spec() for f in injections))
    if out_dir is not None:
        plan.to_json(out_dir / "plan.json")
    sys.stdout.flush()
    factor = drive_sync_factor(prep.timeouts, opts.cycle_s)
    drives = start_sim(opts, task.waypoints[0], injections, task.can.heartbeat_ms, factor)
    try:
        result = run_with_controls(prep)
    finally:
        drives.stop()
    report = result.report
    report["info"]["planner"] = {
        "method": "goldspso",
        "mode": "sync",
        "seed": task.optimizer.seed,
        "segment_times": [float(t) for t in plan.segment_times],
        "total_time": float(plan.total_time),
        "planning_s": t_plan,
    }
    report["info"]["sim_sync_timeout_factor"] = factor
    _write_outputs(result, report, plan, task, opts, out_dir, ns.json)
    print()
    print_planned_vs_tracked(prep, report)
    return finish(result, "woodctl demo")


def _write_outputs(
    result: Any, report: dict[str, Any], plan: Any, task: Any, opts: Any, out_dir: Path | None, json_path: str | None
) -> None:
    """The report (``--json``, and with ``--out`` its copy) and the figure."""
    from ..bus.report import write_report
    from ..errors import UsageError

    try:
        if json_path:
            write_report(report, json_path, "--json")
        if out_dir is not None:
            write_report(report, out_dir / "report.json", "--out")
    except UsageError as exc:
        result.report_error = str(exc)
        return
    if out_dir is not None and result.history is not None:
        from ..plot import plot_tracking

        hist = dict(result.history)
        hist["stream_start_s"] = report["info"].get("stream_start_s")
        try:
            fig = plot_tracking(
                plan,
                hist,
                [a.counts_per_unit for a in opts.axes],
                out_dir / "tracking.png",
                units=[j.unit for j in task.joints],
                faults=report["faults"],
                intervals=[tuple(iv) for iv in report["operator"]["intervals"]],
                stop_latency_s=report["stop_latency_s"],
                title=f"woodctl demo: planned vs. actual ({report['exit_reason']}, {opts.cycle_s * 1e3:g} ms cycle)",
            )
            print(f"figure: {fig}")
        except UsageError as exc:
            result.report_error = str(exc)
        except OSError as exc:
            result.report_error = f"--out: {out_dir / 'tracking.png'}: cannot write ({exc.strerror or exc})"


def start_sim(
    opts: Any, initial_positions: Sequence[float], injections: Sequence, heartbeat_ms: int, sync_timeout_factor: float
) -> Any:
    """The simulated drives: their own process on ``localcan`` (as real drives are separate devices), pinned
    away from the loop's CPU at SCHED_FIFO below the executor's threads; or, for ``virtual``, in this process."""
    cpu = [a.counts_per_unit for a in opts.axes]
    init = [float(x) for x in initial_positions]
    if opts.interface == "virtual":
        from ..sim.rig import start_drives

        return start_drives(
            {"interface": "virtual", "channel": opts.channel},
            opts.nodes,
            opts.cycle_s,
            cpu,
            initial_positions=init,
            faults=[f for f in injections if f.on_drive],
            heartbeat_ms=heartbeat_ms,
            sync_timeout_factor=sync_timeout_factor,
        )
    from ..bus.host.realtime import RealtimeSetup, pin_process
    from ..sim import rtthreads
    from ..sim.rig import DrivesProcess

    drives = DrivesProcess(
        opts.interface,
        opts.channel,
        opts.nodes,
        opts.cycle_s,
        cpu,
        init,
        injections,
        heartbeat_ms=heartbeat_ms,
        sync_timeout_factor=sync_timeout_factor,
        rt_priority=rtthreads.DRIVES_RT_PRIORITY if opts.realtime else 0,
    )
    if opts.realtime:
        pin_process(drives.pid, RealtimeSetup.other_cpus())
    return drives


def print_planned_vs_tracked(prep: Any, report: dict[str, Any]) -> None:
    """Per joint: exact planned peaks against the Kalman estimates of the tracked motion."""
    from ._common import table

    peaks = prep.plan.verify().peaks
    rows = []
    for i, j in enumerate(report["joints"]):
        ev, ea = j["max_est_velocity"], j["max_est_acceleration"]
        rows.append(
            [
                j["name"],
                f"{peaks[i, 0]:.4f}",
                "-" if ev is None else f"{ev:.4f}",
                f"{j['v_max']:g}",
                f"{peaks[i, 1]:.4f}",
                "-" if ea is None else f"{ea:.4f}",
                f"{j['a_max']:g}",
            ]
        )
    print(
        table(rows, ["joint", "planned |v|max", "tracked |v|max", "v_max", "planned |a|max", "tracked |a|max", "a_max"])
    )
