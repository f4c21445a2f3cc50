"""``woodctl plot PLAN``: joint curves with limits, or the Cartesian path (matplotlib, lazily)."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the flags of ``woodctl plot``."""
    p.add_argument("plan", metavar="PLAN", help="plan file (woodctl.plan/1 JSON)")
    p.add_argument("--out", default="fig.png", help="image file to write (default fig.png)")
    p.add_argument("--cartesian", action="store_true",
                   help="plot the end-effector path through the path points via forward kinematics")
    p.add_argument("--task", metavar="TASK", help="task file with the robot for --cartesian (default: the paper's)")


def run(ns: argparse.Namespace) -> int:
    """Write the figure; exit 0."""
    import pathlib

    from ..errors import TaskError, UsageError
    from ..trajectory import Plan
    from ..task import load_task

    p = Plan.from_json(ns.plan)
    out = pathlib.Path(ns.out)
    if out.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise UsageError(f"--out: use a .png, .pdf or .svg file name, got {ns.out!r}")
    if not out.parent.exists():
        raise UsageError(f"--out: folder {str(out.parent)!r} does not exist")
    from .. import plot

    if ns.cartesian:
        task = load_task(ns.task)
        if task.n_joints != p.n_joints:
            raise TaskError(f"{task.source}: robot.joints: {task.n_joints} joints, plan {ns.plan} has {p.n_joints}")
        fig = plot.plot_cartesian(p, task)
    else:
        fig = plot.plot_plan(p)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0
