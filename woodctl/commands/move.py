"""``woodctl move TASK --to q1,...,qn | --pose P | --park [--speed S] --interface I --channel C``.

Brings the drives up, reads every axis' actual position (0x6064 by SDO), plans a synchronized
jerk-limited point-to-point move there -> goal at ``S`` x each joint's limits
(:func:`woodctl.bus.motion.ptp.plan_ptp`), verifies it exactly against the task (range included) and streams
it through the executor like any plan: hold, override, the path stop and every watchdog work during it,
and it ends with the brake-safe end sequence.  ``--pose`` is a 4x4 homogeneous pose (16 numbers,
row-major) through the task's IK; ``--park`` the task's ``[can] park``.  :func:`._ptp.move_replan` is also
what ``woodctl stream --move-to-start`` uses (the move, then the job, without disabling in between).  Exit
codes as ``woodctl stream``; a goal or an actual position outside the range is bad input (2, nothing
enabled).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from . import stream as _stream
from ._common import bitrate_flag, cycle_ms_flag, nodes_flag, ride_ms_flag
from ._ptp import move_replan

#: the default share of each joint's v/a/j limits (woodctl.bus.motion.ptp.DEFAULT_SPEED)
DEFAULT_SPEED = 0.25


def speed_flag(text: str) -> float:
    """``--speed``: a share of the limits in (0, 1] (woodctl.base.numbers)."""
    from ..base.numbers import number_type

    return number_type("--speed", 0.0, 1.0, lo_open=True)(text)


def _numbers(text: str, flag: str) -> list[float]:
    """Comma-separated finite numbers (woodctl.base.numbers: an empty item is bad input)."""
    from ..base.numbers import parse_numbers
    from ..errors import UsageError

    try:
        return parse_numbers(text, flag)
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``woodctl move``."""
    p.add_argument("task", metavar="TASK", help="task file (limits, ranges, [can] settings, park)")
    goal = p.add_mutually_exclusive_group(required=True)
    goal.add_argument("--to", type=lambda t: _numbers(t, "--to"), metavar="Q", help="joint goal q1,...,qn (m, rad)")
    goal.add_argument(
        "--pose", type=lambda t: _numbers(t, "--pose"), metavar="P", help="4x4 pose, 16 numbers row-major (IK)"
    )
    goal.add_argument("--park", action="store_true", help="move to the task's [can] park position")
    p.add_argument(
        "--speed", type=speed_flag, default=DEFAULT_SPEED, metavar="S", help="share of each joint's v/a/j limits (0.25)"
    )
    p.add_argument("--interface", required=True, help="python-can interface: socketcan, localcan, ...")
    p.add_argument("--channel", required=True, help="python-can channel, e.g. vcan0")
    p.add_argument("--bitrate", type=bitrate_flag, default=None, help="bus bit rate for the load check (0: none)")
    p.add_argument("--nodes", type=nodes_flag, default=None, help="node id per joint (default: the task's)")
    p.add_argument("--cycle-ms", type=cycle_ms_flag, default=None, help="cycle period, ms (default: the task's)")
    p.add_argument("--log", default=None, metavar="FILE", help="frame log, .blf or .asc")
    p.add_argument("--report", default=None, metavar="FILE", help="metrics report, JSON")
    p.add_argument("--dry-run", action="store_true", help="check the goal and the bus settings; open no bus")
    p.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO / CPU affinity")
    p.add_argument("--ride-through-ms", type=ride_ms_flag, default=None, metavar="MS", help="as woodctl stream")
    _stream.add_operator_arguments(p)


def goal_of(ns: argparse.Namespace, task: Any) -> np.ndarray:
    """The joint goal from ``--to``, ``--pose`` (IK) or ``--park``; TaskError / UsageError (exit 2) otherwise."""
    from ..errors import UsageError
    from ..robot import ik_woodworking

    J = task.n_joints
    if ns.park:
        if task.can.park is None:
            raise UsageError(f"--park: {task.source} has no [can] park position")
        q = np.asarray(task.can.park, float)
    elif ns.pose is not None:
        if len(ns.pose) != 16:
            raise UsageError(f"--pose: needs 16 numbers (a 4x4 matrix, row-major), got {len(ns.pose)}")
        q = ik_woodworking(
            np.asarray(ns.pose, float).reshape(4, 4),
            list(task.chain),
            task.base_offset,
            task.tool_offset,
            [j.range for j in task.joints],
            label="--pose",
        )
    else:
        if len(ns.to) != J:
            raise UsageError(f"--to: the task has {J} joints, got {len(ns.to)} values")
        q = np.asarray(ns.to, float)
    for i, j in enumerate(task.joints):
        if not j.range[0] <= q[i] <= j.range[1]:
            flag = "--park" if ns.park else ("--pose" if ns.pose is not None else "--to")
            raise UsageError(
                f"{flag}: joint {j.name} = {q[i]:.6g} is outside its range [{j.range[0]:g}, {j.range[1]:g}]"
            )
    return q


def options(ns: argparse.Namespace, task: Any) -> Any:
    """StreamOptions from the flags (as ``woodctl stream``: :func:`.stream.options_from_flags`)."""
    return _stream.options_from_flags(task, ns)


def run(ns: argparse.Namespace) -> int:
    """Entry point of ``woodctl move``."""
    _stream.ignore_usr1_until_streaming()
    _stream.check_outputs(ns)
    from ..bus.executor import prepare
    from ..bus.motion.ptp import plan_ptp
    from ..task import load_task
    from ..trajectory import limits_of

    task = load_task(ns.task)
    goal = goal_of(ns, task)
    opts = options(ns, task)
    _stream.check_eds(opts)
    # every bus-free check on a standstill at the goal (the move itself is planned from the actual positions)
    prep = prepare(
        plan_ptp(list(goal), list(goal), limits_of(task.joints), ns.speed), opts, task_bitrate=task.can.bitrate
    )
    out = sys.stdout
    goal_text = ", ".join(f"{x:.6g}" for x in goal)
    if ns.dry_run:
        print(
            f"dry run: move to {goal_text} at {ns.speed:g} x the limits on {ns.interface} {ns.channel} "
            "(no bus opened; the move is planned from the actual positions once read)",
            file=out,
        )
        for line in prep.bringup_lines():
            print("  " + line, file=out)
        return 0
    print(f"move: to {goal_text} at {ns.speed:g} x the limits, planned from the actual positions", file=out)
    out.flush()
    replan = move_replan(task, opts, goal, ns.speed, task_bitrate=task.can.bitrate)
    result = _stream.run_with_controls(prep, replan=replan)
    print_move(result.report, out)
    return _stream.finish(result, "woodctl move", out)


def print_move(report: dict, out: Any = sys.stdout) -> None:
    """One line: where the move started, its duration and its exact peaks against speed x limits."""
    m = report.get("info", {}).get("move")
    if not m:
        return
    ratio = np.asarray(m["peaks"]) / np.asarray(m["limits"])
    print(
        f"move: from {', '.join(f'{x:.6g}' for x in m['from'])} in {m['duration_s']:.4g} s; exact peak / "
        f"(speed x limit) v {ratio[:, 0].max():.4f}, a {ratio[:, 1].max():.4f}, j {ratio[:, 2].max():.4f}",
        file=out,
    )
