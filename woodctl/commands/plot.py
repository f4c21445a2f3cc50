"""``woodctl plot PLAN``: joint curves with limits, or the Cartesian path (matplotlib, lazily)."""

from __future__ import annotations

import argparse

#: Figure formats ``--out`` may name.
FORMATS = (".png", ".pdf", ".svg")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the flags of ``woodctl plot``."""
    p.add_argument("plan", metavar="PLAN", help="plan file (woodctl.plan/1 JSON)")
    p.add_argument("--out", default="fig.png", help="image file to write (default fig.png)")
    p.add_argument(
        "--cartesian",
        action="store_true",
        help="plot the end-effector path through the path points via forward kinematics",
    )
    p.add_argument("--task", metavar="TASK", help="task file with the robot for --cartesian (default: the paper's)")


def run(ns: argparse.Namespace) -> int:
    """Write the figure (atomically); exit 0."""
    import pathlib

    from ..base.outputs import check_distinct, check_writable
    from ..errors import TaskError, UsageError
    from ..task import load_task
    from ..trajectory import Plan

    out = pathlib.Path(ns.out)
    if out.suffix.lower() not in FORMATS:
        raise UsageError(f"--out: use a {', '.join(FORMATS)} file name, got {ns.out!r}")
    check_writable(out, "--out")
    check_distinct({"--out": out}, {"PLAN": ns.plan, "--task": ns.task})
    p = Plan.from_json(ns.plan)
    task = load_task(ns.task) if (ns.cartesian or ns.task) else None
    if task is not None and task.n_joints != p.n_joints:
        raise TaskError(f"{task.source}: robot.joints: {task.n_joints} joints, plan {ns.plan} has {p.n_joints}")
    if not p.verify().finite:
        raise TaskError(f"{ns.plan}: coefficients: the trajectory overflows (non-finite values); nothing to plot")
    from .. import plot

    fig = plot.plot_cartesian(p, task) if ns.cartesian else plot.plot_plan(p)
    plot.save_figure(fig, out, dpi=120, flag="--out")
    print(f"wrote {out}")
    return 0
