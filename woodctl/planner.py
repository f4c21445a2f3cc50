"""``woodctl.plan(task, ...)``: one entry point for every planning method; it builds every Plan.

Methods: the five swarms (``goldspso``, ``pso``, ``spso``, ``cfpso``,
``goldsa``) on the 3-5-3 timing problem, ``fixed`` (given segment times),
``ipopt`` (exact CasADi/IPOPT reference) and ``jerk`` (jerk-limited
time-optimal planner).  The last two import CasADi, lazily, through
:mod:`woodctl.reference`, which returns solution data; the plans are made here.
"""

from __future__ import annotations

import math
import time
from typing import Any, Sequence

import numpy as np

from .errors import TaskError, UsageError
from .tolerance import REL_TOL
from .trajectory import Plan, limits_of
from .spline import PiecewisePolynomial, coeffs_353
from .task import Task
from .timing import CONSTRAINTS, TimingProblem, combine_max, polish as _polish

__all__ = ["plan", "plan_from_times", "plan_ipopt", "plan_jerk", "timing_problem", "SWARM_METHODS", "ALL_METHODS",
           "MODES"]

SWARM_METHODS = ("goldspso", "pso", "spso", "cfpso", "goldsa")
ALL_METHODS = SWARM_METHODS + ("ipopt", "jerk", "fixed")
MODES = ("sync", "per-joint")


def timing_problem(task: Task, constraints: str = "scale") -> TimingProblem:
    """The 3-5-3 timing problem of a task (all joints)."""
    return TimingProblem(task.waypoints, task.v_max, task.a_max, task.segment_time_bounds, constraints,
                         [j.name for j in task.joints])


def plan_from_times(task: Task, times: Sequence[float], method: str = "fixed", mode: str = "fixed",
                    per_joint: list[dict[str, Any]] | None = None, info: dict[str, Any] | None = None) -> Plan:
    """The 3-5-3 plan of a task for given segment times.

    Parameters
    ----------
    task : Task
        Needs exactly 4 path points.
    times : sequence of 3 floats
        Segment durations, s.
    """
    t = np.asarray(times, dtype=float)
    if task.waypoints.shape[0] != 4:
        raise TaskError(f"{task.source}: task.waypoints: the 3-5-3 spline needs exactly 4 path points, "
                        f"got {task.waypoints.shape[0]} (use --method jerk for other counts)")
    if t.shape != (3,) or not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise UsageError(f"--times: need three positive segment times, got {list(np.atleast_1d(t))}")
    C = coeffs_353(t, task.waypoints)  # (J, 3, 6)
    breaks = np.concatenate([[0.0], np.cumsum(t)])
    return Plan(PiecewisePolynomial(breaks, C), limits_of(task.joints), task.waypoints.copy(), breaks,
                method=method, mode=mode, per_joint=per_joint, info=info or {})


def _swarm(problem_f, D: int, lo: float, hi: float, method: str, particles: int, iterations: int,
           seed: int, runs: int | None, coords: str):
    from .swarm import minimize  # numpy-only package

    return minimize(problem_f, np.full(D, lo), np.full(D, hi), method=method, particles=particles,
                    iterations=iterations, seed=seed, runs=runs, coords=coords)


def plan(
    task: Task,
    method: str = "goldspso",
    mode: str = "sync",
    seed: int | None = None,
    times: Sequence[float] | None = None,
    constraints: str = "scale",
    polish: bool = True,
    coords: str = "centered",
    particles: int | None = None,
    iterations: int | None = None,
    jerk_scale: float | None = None,
    jerk_intervals: int | None = None,
) -> Plan:
    """Plan a trajectory for ``task``.

    Parameters
    ----------
    task : Task
    method : str
        One of ``goldspso, pso, spso, cfpso, goldsa, ipopt, jerk, fixed``.
    mode : {"sync", "per-joint"}
        Synchronized timing (one set of segment times against every joint) or
        the paper's per-joint optimisation with max-of-segments combination.
        Ignored by ``fixed`` and ``jerk``.
    seed : int, optional
        Swarm seed (default: the task's ``[optimizer] seed``).
    times : sequence of 3 floats, optional
        Segment times for ``method="fixed"``.
    constraints : {"scale", "penalty"}
        Constraint handling of the swarm objective (see :mod:`woodctl.timing`).
    polish : bool
        Refine the swarm's best with :func:`woodctl.timing.polish`.
    coords : {"centered", "native"}
        Coordinates the swarm update runs in (see :mod:`woodctl.swarm`).
    particles, iterations : int, optional
        Override the task's ``[optimizer]`` settings.
    jerk_scale : float, optional
        For ``jerk``: ``j_max = jerk_scale * a_max`` for every joint (overrides the task's j_max; for studies).
    jerk_intervals : int, optional
        For ``jerk``: constant-jerk intervals per segment.

    Returns
    -------
    Plan
        Its ``feasible`` is the exact check; swarm statistics are in ``info``.

    Raises
    ------
    UsageError
        Unknown method, mode or option value (exit 2).
    TaskError
        The task does not suit the method (exit 2).
    InfeasibleError
        No times inside the bounds meet the limits (exit 3).
    """
    if method not in ALL_METHODS:
        raise UsageError(f"--method: must be one of {', '.join(ALL_METHODS)}, got {method!r}")
    if method == "fixed":
        if times is None:
            raise UsageError("--times: required with --method fixed (e.g. --times 5,5,5)")
        return plan_from_times(task, times, "fixed", "fixed")
    if times is not None:
        raise UsageError(f"--times: only with --method fixed, got --method {method}")
    if method == "jerk":
        kw: dict[str, Any] = {"jerk_scale": jerk_scale}
        if jerk_intervals is not None:
            kw["K"] = jerk_intervals
        return plan_jerk(task, **kw)
    if mode not in MODES:
        raise UsageError(f"--mode: must be one of {', '.join(MODES)}, got {mode!r}")
    if method == "ipopt":
        return plan_ipopt(task, mode=mode)
    if constraints not in CONSTRAINTS:
        raise UsageError(f"--constraints: must be one of {', '.join(CONSTRAINTS)}, got {constraints!r}")
    if coords not in ("centered", "native"):
        raise UsageError(f"--coords: must be centered or native, got {coords!r}")
    seed = task.optimizer.seed if seed is None else int(seed)
    particles = task.optimizer.particles if particles is None else int(particles)
    iterations = task.optimizer.iterations if iterations is None else int(iterations)
    if particles < 2:
        raise UsageError(f"--particles: must be >= 2, got {particles}")
    if iterations < 1:
        raise UsageError(f"--iterations: must be >= 1, got {iterations}")
    if task.waypoints.shape[0] != 4:
        raise TaskError(f"{task.source}: task.waypoints: the 3-5-3 spline needs exactly 4 path points, "
                        f"got {task.waypoints.shape[0]} (use --method jerk for other counts)")
    prob = timing_problem(task, constraints)
    lo, hi = prob.lo, prob.hi
    t0 = time.perf_counter()
    info: dict[str, Any] = {"constraints": constraints, "polish": polish, "coords": coords, "seed": seed,
                            "particles": particles, "iterations": iterations}
    if mode == "sync":
        res = _swarm(lambda X: prob.evaluate(X[0])[None], 3, lo, hi, method, particles, iterations, seed, None, coords)
        x, fx, evals = np.asarray(res.x, dtype=float), float(res.f), int(res.evaluations)
        info["swarm_best"] = fx
        info["history"] = np.asarray(res.history, dtype=float).tolist()
        if polish:
            x, fx, pe = _polish(prob.evaluate, x, lo, hi, seed=seed)
            evals += pe
        t = prob.final_times(x)
        if not bool(prob.feasible(t)):
            raise prob.infeasible_error(t)
        info.update(evaluations=evals, seconds=time.perf_counter() - t0)
        return plan_from_times(task, t, method, "sync", info=info)
    # per-joint: J independent swarms advancing together as J runs
    subs = prob.per_joint()
    res = _swarm(prob.per_joint_batch(), 3, lo, hi, method, particles, iterations, seed, len(subs), coords)
    xs = np.atleast_2d(np.asarray(res.x, dtype=float))
    hist = np.atleast_2d(np.asarray(res.history, dtype=float))
    evals = int(res.evaluations)
    per_joint = []
    all_t = []
    for j, sp in enumerate(subs):
        x = xs[j]
        if polish:
            x, _, pe = _polish(sp.evaluate, x, lo, hi, seed=seed + j)
            evals += pe
        t = sp.final_times(x)
        if not bool(sp.feasible(t)):
            raise sp.infeasible_error(t)
        all_t.append(t)
        per_joint.append({"name": sp.names[0], "segment_times": t.tolist(), "total_time": float(t.sum()),
                          "history": hist[j].tolist()})
    combined = combine_max(np.array(all_t))
    info.update(evaluations=evals, seconds=time.perf_counter() - t0, combination="max over joints per segment")
    return plan_from_times(task, combined, method, "per-joint", per_joint=per_joint, info=info)


def plan_ipopt(task: Task, mode: str = "sync") -> Plan:
    """The exact 3-5-3 optimum (:func:`woodctl.reference.solve_353`) as a Plan (``method="ipopt"``).

    Parameters
    ----------
    task : Task
    mode : {"sync", "per-joint"}
        ``"per-joint"`` returns the paper's combination: each segment time is
        the maximum over the joints of their exact per-joint optima, and
        ``per_joint`` lists those optima.  ``info["combination_feasible"]``
        says whether the combination meets every joint's limits (it is not
        guaranteed by construction).

    Returns
    -------
    Plan
        ``breaks = waypoint_times = [0, t1, t1+t2, t1+t2+t3]``, coefficients (J, 3, 6).
    """
    from .reference import ratios_353, solve_353

    res = solve_353(task, mode)
    info: dict[str, Any] = {
        "solver": "ipopt",
        "iterations": res.iterations,
        "solve_seconds": res.solve_seconds,
        "starts": res.info["starts"],
        "solves": res.info["solves"],
    }
    if mode == "sync":
        info["local_optima"] = [{"segment_times": t.tolist(), "total_time": tot} for t, tot in res.local_optima]
        return plan_from_times(task, res.times, "ipopt", "sync", info=info)
    comb = res.times.max(axis=0)
    R = ratios_353(comb, task.waypoints, task.v_max, task.a_max)
    info["combination_feasible"] = bool(np.all(R <= 1.0 + REL_TOL))
    info["combination_max_ratio"] = float(R.max())
    info["local_optima"] = [[{"segment_times": t.tolist(), "total_time": tot} for t, tot in opt]
                            for opt in res.local_optima]
    per_joint = [{"segment_times": res.times[j].tolist(), "total_time": float(res.totals[j])}
                 for j in range(res.times.shape[0])]
    return plan_from_times(task, comb, "ipopt", "per-joint", per_joint=per_joint, info=info)


def plan_jerk(task: Task, K: int = 20, jerk_scale: float | None = None, warm_start: Any = None) -> Plan:
    """Jerk-limited time-optimal plan (:func:`woodctl.reference.solve_jerk`), ``method="jerk"``.

    Parameters
    ----------
    task : Task
        Any number (>= 2) of path points; ``j_max`` per joint unless ``jerk_scale`` is given.
    K : int
        Intervals of constant jerk per segment.
    jerk_scale : float, optional
        Use ``j_max = jerk_scale * a_max`` for every joint (overrides the task's ``j_max``; for studies).
        The plan's joint limits carry these ``j_max``.
    warm_start : Plan or sequence of float, optional
        See :func:`woodctl.reference.solve_jerk`.

    Returns
    -------
    Plan
        ``mode="sync"``; all interval boundaries as breaks, ``waypoint_times = breaks[::K]``.
    """
    from .reference import solve_jerk

    if jerk_scale is not None:
        if isinstance(jerk_scale, bool) or not isinstance(jerk_scale, (int, float)) or not math.isfinite(
                jerk_scale) or jerk_scale <= 0:
            raise UsageError(f"--jerk-scale: must be a finite number > 0, got {jerk_scale!r}")
        task = task.with_jerk_scale(float(jerk_scale))
    sol = solve_jerk(task, K=K, warm_start=warm_start)
    return Plan(PiecewisePolynomial(sol.breaks, sol.coeffs), limits_of(task.joints),
                np.asarray(task.waypoints, float).copy(), sol.waypoint_times, method="jerk", mode="sync",
                info=sol.info)
