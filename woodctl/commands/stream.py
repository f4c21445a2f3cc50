"""``woodctl stream PLAN --task TASK --interface I --channel C ...``: stream a plan to CiA 402 drives.

Order of checks: every output path, none an input or another output (2),
the plan file and the task (2), the drives' EDS (2), the cycle against the
heartbeats (2), the table's size (2), the exact verification against the
task's limits and ranges, at rest on breaks [0, total_time] (1, nothing is
sent), the setpoint table's steps (1), the bus load (2 when over 70 %;
``--bitrate 0``: no check), the path points as ``verify --task`` judges them
(1), room for ``--log`` / ``--report`` (2).  ``--dry-run`` stops
there and prints the time limits, the bring-up sequence, the bus load and the
setpoint count.  Otherwise the plan is streamed: a plan whose first point is
too far from an axis exits 2 before anything is enabled, a fault exits 4 and
SIGINT/SIGTERM 130, both after a controlled stop; ``--report`` is written in
every case where the bus was opened.  The time limits follow what bring-up
configures in the drives (docs/executor.md, "Time limits").  Only the
standard library is imported at module level (``--help`` stays fast).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from ._common import bitrate_flag, cycle_ms_flag, nodes_flag, ride_ms_flag


def _override(text: str) -> float:
    """``--override``: the feed override at the start, a number in [0, 1.2] (pathclock.MAX_OVERRIDE)."""
    hi = 1.2
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--override must be a number in [0, {hi:g}], got {text!r}") from None
    if not math.isfinite(v) or not 0.0 <= v <= hi:
        raise argparse.ArgumentTypeError(f"--override must be a number in [0, {hi:g}], got {text!r}")
    return v


def add_operator_arguments(p: argparse.ArgumentParser) -> None:
    """``--override`` (stream and demo)."""
    p.add_argument(
        "--override",
        type=_override,
        default=1.0,
        metavar="R",
        help="feed override at the start, 0..1.2 (default 1: the plan as planned). While streaming: SIGUSR1 "
        "toggles hold/resume; on a terminal, space hold/resume, + / - override by 10 %%, q stop along the path",
    )


def ignore_usr1_until_streaming() -> None:
    """Ignore SIGUSR1 until ``execute`` installs the hold/resume toggle (the default action ends the process).

    A script's SIGUSR1 that comes while the plan is made or the bus is brought up is then dropped, not fatal.
    """
    import signal

    if hasattr(signal, "SIGUSR1"):
        signal.signal(signal.SIGUSR1, signal.SIG_IGN)


def run_with_controls(prep: Any, replan: Any = None) -> Any:
    """``execute`` with the operator controls: SIGUSR1, and the terminal keys and live status on a TTY;
    ``replan`` (see :class:`~woodctl.bus.executor.Prepared`) plans from the actual positions."""
    import dataclasses

    from ..bus.executor import execute
    from ..bus.operator.controls import OperatorControls
    from ..bus.operator.terminal import KeyControls

    controls = OperatorControls()
    with KeyControls(controls, prep.options.override):
        return execute(dataclasses.replace(prep, replan=replan), controls=controls)


def _move_speed(text: str) -> float:
    """``--move-speed``: a share of the limits in (0, 1] (woodctl.base.numbers)."""
    from ..base.numbers import number_type

    return number_type("--move-speed", 0.0, 1.0, lo_open=True)(text)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``woodctl stream``."""
    p.add_argument("plan", metavar="PLAN", help="plan file (woodctl.plan/1 JSON)")
    p.add_argument("--task", required=True, metavar="TASK", help="task file (limits, [can] settings)")
    p.add_argument("--interface", required=True, help="python-can interface: socketcan, virtual, ...")
    p.add_argument("--channel", required=True, help="python-can channel, e.g. vcan0")
    p.add_argument(
        "--bitrate",
        type=bitrate_flag,
        default=None,
        help="bus bit rate for the load check, bit/s (default: the task's; 0 = no bit rate, e.g. "
        "the virtual bus: no load check)",
    )
    p.add_argument(
        "--nodes", type=nodes_flag, default=None, help="node id per joint, e.g. 1,2,3,4 (default: the task's)"
    )
    p.add_argument("--cycle-ms", type=cycle_ms_flag, default=None, help="cycle period, ms (default: the task's, 2)")
    p.add_argument("--log", default=None, metavar="FILE", help="frame log, .blf or .asc (python-can)")
    p.add_argument("--report", default=None, metavar="FILE", help="metrics report, JSON")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="run every check, print the bring-up sequence, bus load and setpoint count; open no bus",
    )
    p.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO / CPU affinity")
    p.add_argument(
        "--ride-through-ms",
        type=ride_ms_flag,
        default=None,
        metavar="MS",
        help="ride through stalls of the executor's host up to MS (only for drives whose SYNC watchdog "
        "tolerates it, e.g. simulated ones; the heartbeat consumer timeout written to the drives "
        "grows to allow it). Default: the strict limits of 0x1006 x 1.5 and 0x1016",
    )
    add_operator_arguments(p)
    p.add_argument(
        "--move-to-start",
        action="store_true",
        help="first move from where the axes stand to the plan's first point (a jerk-limited point-to-point "
        "move at --move-speed x the limits, verified exactly), then the job, without disabling in between",
    )
    p.add_argument(
        "--move-speed",
        type=_move_speed,
        default=0.25,
        metavar="S",
        help="share of each joint's v/a/j limits for --move-to-start (default 0.25)",
    )
    p.add_argument("--home", action="store_true", help="home the joints of [can.homing] before the job")


def load_inputs(ns: argparse.Namespace) -> tuple[Any, Any]:
    """(plan, task) from the flags; TaskError (exit 2) names the file and field.

    The plan returned carries the task's limits and ranges (the machine it
    runs on): every later check (exact verification, setpoint table, monitor)
    uses them, never the copy inside the plan file.
    """
    import dataclasses

    from ..errors import TaskError
    from ..task import load_task
    from ..trajectory import Plan

    task = load_task(ns.task)
    plan = Plan.from_json(ns.plan)
    joints = plan.limits_for(task)
    if task.waypoints.shape != plan.waypoints.shape:  # as verify --task
        raise TaskError(
            f"{ns.task}: task.waypoints: {task.waypoints.shape[0]} path points, "
            f"plan {ns.plan} has {plan.waypoints.shape[0]}"
        )
    return dataclasses.replace(plan, joints=joints, waypoints=task.waypoints), task


def summary_lines(prep, heading: str = "") -> list[str]:
    """Checks passed, bus load and setpoints (printed by --dry-run and before streaming)."""
    o = prep.options
    lines = []
    if heading:
        lines.append(heading)
    rep = prep.plan.verify()
    lines.append(
        f"plan: {prep.plan.total_time:.6g} s, {prep.plan.n_joints} joints, exact verification passed "
        f"(peak/limit v {max(rep.ratios[:, 0]):.4f}, a {max(rep.ratios[:, 1]):.4f})"
    )
    to = prep.timeouts
    lines.append(
        f"time limits: ride through SYNC gaps up to {to.ride_through_s * 1e3:.4g} ms, stale TPDO after "
        f"{to.stale_tpdo_s * 1e3:.4g} ms, heartbeat timeout {o.heartbeat_timeout_ms} ms"
    )
    lines.append(
        f"setpoints: {len(prep.table)} at {o.cycle_s * 1e3:g} ms ({prep.table.n_plan} sampling the plan, "
        f"{len(prep.table) - prep.table.n_plan} hold), int32 counts, steps within limits"
    )
    if prep.clock is not None:
        lines.append(
            f"path clock: override {o.override:g} at the start (0..{prep.clock.max_override:g}), path stop within "
            f"{prep.clock.stop_bound_s:.3f} s from anywhere on the plan"
        )
    if prep.load is not None:
        lines.append(f"bus load: {prep.load.describe()} (limit 70 %)")
    else:
        ref = prep.load_at_task_bitrate
        lines.append(
            "bus load: not checked (--bitrate 0: bus without a bit rate); at "
            f"{ref.bitrate / 1e3:g} kbit/s it would be {100 * ref.load:.1f} %"
        )
    return lines


def check_outputs(ns: argparse.Namespace) -> None:
    """Every output path checked before any reading, planning or bus traffic (exit 2)."""
    from ..base.outputs import check_distinct, check_writable
    from ..bus.log import check_log_path

    if getattr(ns, "log", None):
        check_log_path(ns.log, "--log")
    if getattr(ns, "report", None):
        check_writable(ns.report, "--report")
    check_distinct(
        {"--log": getattr(ns, "log", None), "--report": getattr(ns, "report", None)},
        {"PLAN": getattr(ns, "plan", None), "--task": getattr(ns, "task", None)},
    )


def run(ns: argparse.Namespace) -> int:
    """Entry point of ``woodctl stream``."""
    ignore_usr1_until_streaming()
    check_outputs(ns)
    from ..base.outputs import check_distinct
    from ..bus.drive import homing_run as home_cmd
    from ..bus.executor import prepare

    plan, task = load_inputs(ns)
    opts = options_from_flags(task, ns)
    check_eds(opts)
    check_distinct({"--log": ns.log, "--report": ns.report}, {"can.eds": opts.eds})
    prep = prepare(plan, opts, task_bitrate=task.can.bitrate)
    check_plan_path(prep.plan, ns.plan)
    check_output_space(prep, ns.log, ns.report)
    out = sys.stdout
    if ns.dry_run:
        for line in summary_lines(
            prep,
            f"dry run: {ns.plan} on {ns.interface} {ns.channel}, nodes "
            f"{','.join(map(str, opts.nodes))} (no bus opened)",
        ):
            print(line, file=out)
        print("bring-up sequence:", file=out)
        for line in prep.bringup_lines() + (home_cmd.dry_run_lines(task, opts) if ns.home else []):
            print("  " + line, file=out)
        return 0
    for line in summary_lines(prep):
        print(line, file=out)
    out.flush()
    prep.before_stream = home_cmd.stream_hook(task, ns.home, lambda line: print(line, file=out, flush=True))
    replan = None
    if getattr(ns, "move_to_start", False):
        from ._ptp import move_replan

        replan = move_replan(task, opts, plan.pp(0.0), ns.move_speed, job=prep.plan, task_bitrate=task.can.bitrate)
    result = run_with_controls(prep, replan=replan)
    return finish(result, "woodctl stream", out)


def options_from_flags(task: Any, ns: argparse.Namespace) -> Any:
    """StreamOptions from a task and the bus flags every bus command has (``--nodes``, ``--interface``,
    ``--channel``, ``--bitrate``, ``--cycle-ms``, ``--log``, ``--report``, ``--no-realtime``,
    ``--ride-through-ms``, and ``--override`` where the command has it): ``stream``, ``move``, ``jog``,
    ``home``.  ``--ride-through-ms`` raises the heartbeat consumer timeout written to the drives."""
    from ..bus.config import ride_through_heartbeat_ms
    from ..bus.executor import options_from_task

    cycle_s = task.can.cycle_ms * 1e-3 if ns.cycle_ms is None else ns.cycle_ms * 1e-3
    ride = None if ns.ride_through_ms is None else ns.ride_through_ms * 1e-3
    hbt = (
        None
        if ride is None
        else max(task.can.heartbeat_timeout_ms, ride_through_heartbeat_ms(task.can.heartbeat_ms, cycle_s, ride))
    )
    return options_from_task(
        task,
        nodes=ns.nodes,
        interface=ns.interface,
        channel=ns.channel,
        bitrate=ns.bitrate,
        cycle_s=cycle_s,
        cycle_flag="--cycle-ms" if ns.cycle_ms is not None else None,
        log_path=ns.log,
        report_path=ns.report,
        realtime=not ns.no_realtime,
        ride_through_s=ride,
        heartbeat_timeout_ms=hbt,
        override=getattr(ns, "override", None),
    )


def check_plan_path(plan: Any, name: str) -> None:
    """The plan's path points and continuity, as ``verify --task`` judges them (exit 1, nothing sent)."""
    from ..bus.drive.drivelimits import blocking_path_problems
    from ..errors import VerificationError
    from ..planchecks import path_problems

    rep = plan.verify()
    problems = blocking_path_problems(rep, path_problems(rep))
    if problems:
        raise VerificationError(f"{name}: {len(problems)} problem(s): {'; '.join(problems)}")


#: Bytes per frame the size estimate of the frame log assumes (below what the .blf and .asc writers use).
LOG_BYTES_PER_FRAME = {".blf": 8, ".asc": 30}
#: Smallest report written (a report of a short run is about 6 KB).
REPORT_MIN_BYTES = 4096


def check_output_space(prep: Any, log: str | None, report: str | None) -> None:
    """Refuse a frame log or report whose folder evidently lacks the room, before the bus opens (exit 2).

    The frame log holds about (1 SYNC + 2 PDOs per axis) per cycle of the table; the estimate is a lower bound.
    """
    import os

    from ..base.outputs import check_free_space

    rows = len(prep.table)
    if log:
        per = LOG_BYTES_PER_FRAME.get(os.path.splitext(log)[1].lower(), 8)
        check_free_space(log, "--log", rows * (1 + 2 * prep.plan.n_joints) * per)
    if report:
        check_free_space(report, "--report", REPORT_MIN_BYTES)


def check_eds(opts) -> None:
    """The drives' EDS (``can.eds``) exists, parses and has what bring-up writes (exit 2 otherwise)."""
    if not opts.eds:
        return
    from ..cia402.eds import check_eds as _check

    for node in opts.nodes:
        _check(opts.eds, node)


def finish(result, prog: str, out=sys.stdout) -> int:
    """Print the run's summary (stdout, always) and, when it did not complete, one line on stderr."""
    from ..bus.report import summary_line

    print_result(result.report, out)
    code = result.exit_code
    msg = summary_line(result.report) if code else ""
    if result.report_error:
        msg = f"{msg}; {result.report_error}" if msg else result.report_error
        code = code or 2
    if msg:
        sys.stderr.write(f"{prog}: {msg}\n")
    return code


def print_result(r: dict[str, Any], out=sys.stdout) -> None:
    """The run's timing, faults and per-joint figures as plain text."""
    from ._common import table

    lat, cpu = r["lateness_us"], r["cpu_us_per_cycle"]
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    print(
        f"{r['exit_reason']}: {r['cycles']} cycles of {r['cycle_s'] * 1e3:g} ms, missed {r['missed_cycles']}, "
        f"late TPDOs {r['tpdo_late']}; lateness p50/p99/max {fmt(lat['p50'])}/{fmt(lat['p99'])}/"
        f"{fmt(lat['max'])} us; CPU per cycle p50/p99 {fmt(cpu['p50'])}/{fmt(cpu['p99'])} us",
        file=out,
    )
    print(
        f"frames: {r['frames_sent']} sent + {r['frames_received']} received; log {r['log_path'] or '-'} "
        f"({r['log_frames']} frames)",
        file=out,
    )
    rows = []
    for j in r["joints"]:

        def g(k: str, j: dict = j) -> str:
            return "-" if j[k] is None else f"{j[k]:.4g}"

        rows.append(
            [
                j["name"],
                j["node"],
                g("final_error"),
                g("max_following_error"),
                f"{g('max_est_velocity')} / {j['v_max']:g}",
                f"{g('max_est_acceleration')} / {j['a_max']:g}",
                j["final_state"] or "-",
            ]
        )
    print(
        table(
            rows,
            [
                "joint",
                "node",
                "final error",
                "max following error",
                "max est. v / v_max",
                "max est. a / a_max",
                "final state",
            ],
        ),
        file=out,
    )
    for f in r["faults"]:
        print(f"fault: t = {f['time_s']:.4f} s node {f['node']} {f['kind']}: {f['detail']}", file=out)
    freezes = r.get("host_freezes") or []
    if freezes:
        worst = max(freezes, key=lambda h: h["ms"])
        print(
            f"host freezes: {len(freezes)} missed deadlines the host caused (the longest {worst['ms']:.0f} ms at "
            f"{worst['time_s']:.3f} s, {worst['cpus']} CPU(s) stalled, steal {worst['steal_ms']:.0f} ms): this "
            f"host cannot hold a SYNC watchdog shorter than that",
            file=out,
        )
    if r.get("stop_kind") == "path":
        devs = ", ".join(
            "-" if j["stop_path_deviation"] is None else f"{j['stop_path_deviation']:.4g}" for j in r["joints"]
        )
        print(
            f"path stop: {r['stop_duration_s']:.3f} s along the path, largest deviation from it per joint {devs}",
            file=out,
        )
    if r["stop_latency_s"] is not None:
        print(
            f"stop latency: {r['stop_latency_s'] * 1e3:.1f} ms (first detection to every axis in "
            f"QUICK_STOP_ACTIVE / SWITCH_ON_DISABLED / FAULT)",
            file=out,
        )
