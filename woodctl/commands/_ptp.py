"""The move planned from the actual positions, for the executor's ``replan`` (``woodctl move``, ``stream
--move-to-start``): :func:`move_replan`, and :func:`concat` (the move, then the job, as one plan)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["concat", "move_replan"]


def concat(move: Any, job: Any) -> Any:
    """The move followed by the job as one plan (pieces padded to the larger degree); both at rest at the seam."""
    from ..errors import TaskError
    from ..spline import PiecewisePolynomial
    from ..trajectory import Plan

    v0, a0 = job.pp(0.0, 1), job.pp(0.0, 2)
    if np.abs(v0).max() > 1e-9 or np.abs(a0).max() > 1e-9:
        raise TaskError(f"{job.source}: --move-to-start needs a plan that starts at rest (v, a = 0)")
    K = max(move.pp.coeffs.shape[2], job.pp.coeffs.shape[2])
    pad = [np.pad(c, ((0, 0), (0, 0), (0, K - c.shape[2]))) for c in (move.pp.coeffs, job.pp.coeffs)]
    Tm = move.total_time
    breaks = np.concatenate([move.pp.breaks, Tm + job.pp.breaks[1:] - job.pp.breaks[0]])
    return Plan(
        pp=PiecewisePolynomial(breaks, np.concatenate(pad, axis=1)),
        joints=job.joints,
        waypoints=np.vstack([move.waypoints[:1], job.waypoints]),
        waypoint_times=np.concatenate([[0.0], Tm + job.waypoint_times]),
        method=job.method,
        mode=job.mode,
        info={**job.info, "move": move.info["move"]},
        source=job.source,
    )


def move_replan(task: Any, opts: Any, goal: Any, speed: float, job: Any = None, task_bitrate: int | None = None) -> Any:
    """The executor's ``replan``: actual counts -> the move (then ``job``) prepared; ``info["move"]`` describes it."""
    from ..bus.executor import prepare
    from ..bus.motion.ptp import plan_ptp
    from ..trajectory import limits_of

    joints = job.joints if job is not None else limits_of(task.joints)

    def replan(counts: list[int]) -> Any:
        q0 = [c / a.counts_per_unit for c, a in zip(counts, opts.axes, strict=True)]
        move = plan_ptp(q0, list(goal), joints, speed=speed, source="move")
        rep = move.verify()
        move.info["move"] = {
            "from": q0,
            "to": [float(x) for x in goal],
            "speed": speed,
            "duration_s": move.total_time,
            "limits": move.info["ptp"]["limits"],
            "peaks": rep.peaks.tolist(),
            "ruckig_duration_s": move.info["ptp"]["ruckig_duration_s"],
        }
        plan = concat(move, job) if job is not None else move
        return prepare(plan, opts, task_bitrate=task_bitrate)

    return replan
