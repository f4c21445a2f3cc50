"""``woodctl verify PLAN``: recompute the exact peaks and check them against the limits."""

from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the flags of ``woodctl verify``."""
    p.add_argument("plan", metavar="PLAN", help="plan file (woodctl.plan/1 JSON)")
    p.add_argument("--task", metavar="TASK", help="check against this task's limits and path points instead")


def run(ns: argparse.Namespace) -> int:
    """Exit 0 when every exact peak is within its limit, 1 otherwise."""
    import dataclasses

    from ..errors import TaskError
    from ..planchecks import path_problems
    from ..task import load_task
    from ..trajectory import Plan
    from .plan import peaks_table

    p = Plan.from_json(ns.plan)
    if ns.task:
        task = load_task(ns.task)
        joints = p.limits_for(task)  # exit 2 when the task's joints are not the plan's
        if task.waypoints.shape != p.waypoints.shape:
            raise TaskError(
                f"{ns.task}: task.waypoints: {task.waypoints.shape[0]} path points, "
                f"plan {ns.plan} has {p.waypoints.shape[0]}"
            )
        p = dataclasses.replace(p, joints=joints, waypoints=task.waypoints)
    rep = p.verify()
    print(
        f"plan {ns.plan}: method {p.method}, mode {p.mode}, total {p.total_time:.4f} s, "
        f"{p.coefficients.shape[1]} pieces"
    )
    print(peaks_table(rep))
    print(f"waypoint error {rep.waypoint_error:.3g}, continuity defect (q, v, a) {rep.continuity_defect:.3g}")
    problems = path_problems(rep)
    ok = not problems
    for v in problems:
        print(f"violation: {v}")
    if problems:
        sys.stderr.write(f"woodctl verify: {ns.plan}: {len(problems)} problem(s): {'; '.join(problems)}\n")
    print("verified: within limits" if ok else "FAILED")
    return 0 if ok else 1
