"""TOPP-RA reference: time-optimal parametrization of a fixed cubic-spline path.

This is a benchmark helper, not part of the woodctl package (toppra is only a
``bench`` extra).  The path is toppra's :class:`toppra.SplineInterpolator`
(scipy ``CubicSpline``, ``bc_type="not-a-knot"`` by default) through the
task's path points at path parameter ``s = 0, 1, ..., P-1`` (or at the
cumulative chord length with ``param="chord"``); the constraints are the
joint velocity and acceleration limits (no jerk limit: the result is
bang-bang in the path acceleration); the solver is TOPP-RA with the
``seidel`` solver wrapper and the ``ParametrizeConstAccel`` output;
rest-to-rest (``sd_start = sd_end = 0``).

Note that TOPP-RA keeps the *geometric path* fixed (the cubic spline), while
woodctl's planners choose the path between the points: the numbers are
comparable as "time to pass the same points", not as the same problem.

Usage::

    from bench.toppra_ref import toppra_plan
    duration, solve_s, extra = toppra_plan(task, gridpoints=1001)
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

__all__ = ["toppra_plan"]


def toppra_plan(
    task: Any, gridpoints: int = 1001, param: str = "index", bc_type: str = "not-a-knot"
) -> tuple[float, float, dict[str, Any]]:
    """Time-optimal rest-to-rest parametrization of a cubic spline through the path points.

    Parameters
    ----------
    task : woodctl.task.Task
        Uses ``task.waypoints`` (P, J), ``task.v_max`` (J,), ``task.a_max`` (J,).
    gridpoints : int
        Number of TOPP-RA grid points, uniform over the path interval.
    param : {"index", "chord"}
        Path parameter at the points: ``0..P-1`` or cumulative chord length
        (Euclidean in joint space, mixed units).
    bc_type : str
        ``scipy.interpolate.CubicSpline`` boundary condition of the path.

    Returns
    -------
    duration_s : float
        Duration of the parametrized trajectory, s.
    solve_seconds : float
        Wall time of ``compute_trajectory`` only (parametrization + output), s.
    extra : dict
        ``setup_seconds`` (path, constraints, algorithm object),
        ``total_seconds`` (setup + solve), ``gridpoints``, ``param``,
        ``waypoint_times`` (time at which each path point is passed, s),
        ``peak_velocity`` / ``peak_acceleration`` per joint (sampled at
        10 001 points of the output: sampling is acceptable for a reference we
        do not certify), ``trajectory`` (the toppra output object).

    Raises
    ------
    RuntimeError
        When TOPP-RA reports a failure.
    """
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    logging.getLogger("toppra").setLevel(logging.ERROR)
    wp = np.asarray(task.waypoints, dtype=float)
    vmax = np.asarray(task.v_max, dtype=float)
    amax = np.asarray(task.a_max, dtype=float)

    t0 = time.perf_counter()
    if param == "index":
        ss = np.arange(wp.shape[0], dtype=float)
    elif param == "chord":
        ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))])
    else:
        raise ValueError(f"param must be 'index' or 'chord', got {param!r}")
    path = ta.SplineInterpolator(ss, wp, bc_type=bc_type)
    pc_vel = constraint.JointVelocityConstraint(vmax)
    pc_acc = constraint.JointAccelerationConstraint(amax)
    grid = np.linspace(ss[0], ss[-1], gridpoints)
    instance = algo.TOPPRA(
        [pc_vel, pc_acc], path, gridpoints=grid, solver_wrapper="seidel", parametrizer="ParametrizeConstAccel"
    )
    t1 = time.perf_counter()
    traj = instance.compute_trajectory(0.0, 0.0)
    t2 = time.perf_counter()
    if traj is None:
        raise RuntimeError(f"TOPP-RA failed: {instance.problem_data.return_code}")
    duration = float(traj.duration)

    # time at which each path point is passed: invert s(t) on the grid
    sd = np.asarray(instance.problem_data.sd_vec, dtype=float)
    ds = np.diff(grid)
    dt = 2.0 * ds / np.maximum(sd[:-1] + sd[1:], 1e-300)
    tgrid = np.concatenate([[0.0], np.cumsum(dt)])
    wpt = np.interp(ss, grid, tgrid)

    ts = np.linspace(0.0, duration, 10001)
    qd = traj(ts, 1)
    qdd = traj(ts, 2)
    extra = {
        "setup_seconds": t1 - t0,
        "total_seconds": t2 - t0,
        "gridpoints": gridpoints,
        "param": param,
        "waypoint_times": wpt,
        "peak_velocity": np.abs(qd).max(axis=0),
        "peak_acceleration": np.abs(qdd).max(axis=0),
        "trajectory": traj,
    }
    return duration, t2 - t1, extra


if __name__ == "__main__":  # pragma: no cover
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from woodctl.task import load_task

    task = load_task(sys.argv[1] if len(sys.argv) > 1 else None)
    for _ in range(3):
        d, s, e = toppra_plan(task)
        print(
            f"TOPP-RA duration {d:.4f} s, solve {1e3 * s:.1f} ms, total {1e3 * e['total_seconds']:.1f} ms, "
            f"waypoint times {np.round(e['waypoint_times'], 4)}"
        )
    print("peak v / v_max", np.round(e["peak_velocity"] / task.v_max, 4))
    print("peak a / a_max", np.round(e["peak_acceleration"] / task.a_max, 4))
