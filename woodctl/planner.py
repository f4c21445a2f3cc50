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
from collections.abc import Sequence
from typing import Any

import numpy as np

from .base.methods import CONSTRAINTS, COORDS, METHODS, MODES
from .base.tolerance import TIME_TOL
from .errors import InfeasibleError, UsageError
from .spline import PiecewisePolynomial, check_four_points, coeffs_353
from .task import MAX_ITERATIONS, MAX_PARTICLES, Task
from .timing import TimingProblem, combine_max
from .timing import polish as _polish
from .trajectory import Plan, limits_of

__all__ = ["plan", "plan_from_times", "plan_ipopt", "plan_jerk", "timing_problem", "swarm_memory_bytes", "MEMORY_LIMIT"]

#: Largest estimated memory a swarm plan may allocate (``--particles`` x ``--iterations``), bytes.
MEMORY_LIMIT = 2 << 30
#: Smallest improvement of the swarm's best (total time, s) that resets the stopping rule's count.
STALL_TOL = 1e-9


def timing_problem(task: Task, constraints: str = "scale") -> TimingProblem:
    """The 3-5-3 timing problem of a task (all joints, their limits and travel ranges)."""
    return TimingProblem(
        check_four_points(task.waypoints, task.source),
        task.v_max,
        task.a_max,
        task.segment_time_bounds,
        constraints,
        [j.name for j in task.joints],
        [j.unit for j in task.joints],
        np.array([j.range for j in task.joints], dtype=float),
    )


def plan_from_times(
    task: Task,
    times: Sequence[float] | np.ndarray,
    method: str = "fixed",
    mode: str = "fixed",
    per_joint: list[dict[str, Any]] | None = None,
    info: dict[str, Any] | None = None,
) -> Plan:
    """The 3-5-3 plan of a task for given segment times.

    Parameters
    ----------
    task : Task
        Needs exactly 4 path points.
    times : sequence of 3 floats
        Segment durations, s.
    """
    t = np.asarray(times, dtype=float)
    wp = check_four_points(task.waypoints, task.source)
    if t.shape != (3,) or not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise UsageError(f"--times: need three positive segment times, got {list(np.atleast_1d(t))}")
    C = coeffs_353(t, wp)  # (J, 3, 6)
    breaks = np.concatenate([[0.0], np.cumsum(t)])
    return Plan(
        PiecewisePolynomial(breaks, C),
        limits_of(task.joints),
        wp.copy(),
        breaks,
        method=method,
        mode=mode,
        per_joint=per_joint,
        info=info or {},
    )


def _check_times(task: Task, times: Sequence[float]) -> list[float]:
    """``--times`` inside ``task.segment_time_bounds`` (exit 2 otherwise)."""
    t = [float(x) for x in times]
    lo, hi = task.segment_time_bounds
    if len(t) != 3 or not all(math.isfinite(x) and x > 0 for x in t):
        raise UsageError(f"--times: need three positive segment times, got {t}")
    bad = [x for x in t if not lo * (1 - TIME_TOL) <= x <= hi * (1 + TIME_TOL)]
    if bad:
        raise UsageError(
            f"--times: {bad[0]:g} s is outside task.segment_time_bounds [{lo:g}, {hi:g}] s of {task.source}"
        )
    return t


def _swarm_settings(task: Task, seed: Any, particles: Any, iterations: Any) -> tuple[int, int, int]:
    """Seed, particles and iterations (flags over the task's ``[optimizer]``), checked and capped."""
    vals = []
    for flag, v, default, lo, hi in (
        ("--seed", seed, task.optimizer.seed, 0, None),
        ("--particles", particles, task.optimizer.particles, 2, MAX_PARTICLES),
        ("--iterations", iterations, task.optimizer.iterations, 1, MAX_ITERATIONS),
    ):
        v = default if v is None else v
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise UsageError(f"{flag}: must be an integer, got {v!r}")
        if v < lo or (hi is not None and v > hi):
            raise UsageError(f"{flag}: must be in [{lo}, {hi if hi is not None else 'inf'}], got {v}")
        vals.append(int(v))
    seed_, n, T = vals
    need = swarm_memory_bytes(n, T, task.n_joints)
    if need > MEMORY_LIMIT:
        raise UsageError(
            f"--particles: {n} particles x {T} iterations need about {need / 2**30:.1f} GiB "
            f"(limit {MEMORY_LIMIT / 2**30:.0f} GiB)"
        )
    return seed_, n, T


def swarm_memory_bytes(particles: int, iterations: int, joints: int) -> int:
    """Estimate of the memory one swarm plan allocates (per-joint mode: ``joints`` runs), bytes.

    The swarm's state (about 12 arrays of particles x 3 numbers per run), the
    peak kernel's scratch (about 64 numbers per particle and joint) and the
    convergence history (one number per iteration and run).
    """
    runs = joints
    return 8 * (runs * particles * 3 * 12 + particles * joints * 64 * 2 + runs * (iterations + 1)) + (4 << 20)


def _swarm(objective: Any, prob: TimingProblem, method: str, info: dict[str, Any], runs: int | None) -> Any:
    """The swarm run of a planning call (its settings in ``info``); records the iterations run."""
    from .swarm import minimize  # numpy-only package

    res = minimize(
        objective,
        np.full(3, prob.lo),
        np.full(3, prob.hi),
        method=method,
        particles=info["particles"],
        iterations=info["iterations"],
        seed=info["seed"],
        runs=runs,
        coords=info["coords"],
        patience=info["patience"] or None,
        stall_tol=STALL_TOL,
    )
    info["iterations_run"] = int(np.shape(res.history)[-1] - 1)
    return res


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
    patience: int | None = None,
) -> Plan:
    """Plan a trajectory for ``task``.

    Parameters
    ----------
    task : Task
    method : str
        One of :data:`woodctl.base.methods.METHODS`.
    mode : {"sync", "per-joint"}
        Synchronized timing (one set of segment times against every joint) or
        the paper's per-joint optimisation with max-of-segments combination.
        Ignored by ``fixed`` and ``jerk``.
    seed : int, optional
        Swarm seed (default: the task's ``[optimizer] seed``).
    times : sequence of 3 floats, optional
        Segment times for ``method="fixed"``, inside ``task.segment_time_bounds``.
    constraints : {"scale", "penalty"}
        Constraint handling of the swarm objective (``docs/timing.md``).
    polish : bool
        Refine the swarm's best with :func:`woodctl.timing.polish`.
    coords : {"centered", "native"}
        Coordinates the swarm update runs in (``docs/swarm.md``).
    particles, iterations : int, optional
        Override the task's ``[optimizer]`` settings.
    patience : int, optional
        Stop the swarm once its best has not improved by more than 1e-9 s for
        this many iterations (then the polish); 0 runs every iteration (the
        paper's fixed count).  Default: the task's ``[optimizer] patience``.
    jerk_scale : float, optional
        For ``jerk``: ``j_max = jerk_scale * a_max`` for every joint (overrides the task's j_max; for studies).
    jerk_intervals : int, optional
        For ``jerk``: constant-jerk intervals per segment.

    Returns
    -------
    Plan
        Every 3-5-3 method but ``fixed`` returns an exactly feasible plan
        (limits and travel ranges); swarm statistics are in ``info``.

    Raises
    ------
    UsageError
        Unknown method, mode or option value (exit 2).
    TaskError
        The task does not suit the method (exit 2).
    InfeasibleError
        No times inside the bounds meet the limits and ranges (exit 3).
    """
    if method not in METHODS:
        raise UsageError(f"--method: must be one of {', '.join(METHODS)}, got {method!r}")
    if times is not None and method != "fixed":
        raise UsageError(f"--times: only with --method fixed, got --method {method}")
    if method == "jerk":
        kw: dict[str, Any] = {"jerk_scale": jerk_scale}
        if jerk_intervals is not None:
            kw["K"] = jerk_intervals
        return plan_jerk(task, **kw)
    check_four_points(task.waypoints, task.source)
    if method == "fixed":
        if times is None:
            raise UsageError("--times: required with --method fixed (e.g. --times 5,5,5)")
        return plan_from_times(task, _check_times(task, times), "fixed", "fixed")
    if mode not in MODES:
        raise UsageError(f"--mode: must be one of {', '.join(MODES)}, got {mode!r}")
    if method == "ipopt":
        return plan_ipopt(task, mode=mode)
    if constraints not in CONSTRAINTS:
        raise UsageError(f"--constraints: must be one of {', '.join(CONSTRAINTS)}, got {constraints!r}")
    if coords not in COORDS:
        raise UsageError(f"--coords: must be one of {', '.join(COORDS)}, got {coords!r}")
    seed, particles, iterations = _swarm_settings(task, seed, particles, iterations)
    patience = task.optimizer.patience if patience is None else patience
    if isinstance(patience, bool) or not isinstance(patience, (int, np.integer)) or patience < 0:
        raise UsageError(f"--patience: must be an integer >= 0, got {patience!r}")
    info: dict[str, Any] = {
        "constraints": constraints,
        "polish": polish,
        "coords": coords,
        "seed": seed,
        "particles": particles,
        "iterations": iterations,
        "patience": int(patience),
    }
    run = _plan_sync if mode == "sync" else _plan_per_joint
    return run(task, timing_problem(task, constraints), method, info)


def _plan_sync(task: Task, prob: TimingProblem, method: str, info: dict[str, Any]) -> Plan:
    """One swarm over the synchronized problem, then the polish and the exact check."""
    t0 = time.perf_counter()
    seed = info["seed"]
    res = _swarm(prob.objective(), prob, method, info, None)
    x, fx, evals = np.asarray(res.x, dtype=float), float(res.f), int(res.evaluations)
    info["swarm_best"] = fx
    info["history"] = np.asarray(res.history, dtype=float).tolist()
    if info["polish"]:
        x, fx, pe = _polish(prob.objective(), x, prob.lo, prob.hi, seed=seed)
        evals += pe
    t = prob.final_times(x)
    if not bool(prob.feasible(t)):
        raise prob.infeasible_error(t)
    info.update(evaluations=evals, seconds=time.perf_counter() - t0)
    return plan_from_times(task, t, method, "sync", info=info)


def _plan_per_joint(task: Task, prob: TimingProblem, method: str, info: dict[str, Any]) -> Plan:
    """J independent swarms advancing together as J runs, each polished; the max-of-segments combination."""
    t0 = time.perf_counter()
    seed = info["seed"]
    subs = prob.per_joint()
    res = _swarm(prob.per_joint_batch(), prob, method, info, len(subs))
    xs = np.atleast_2d(np.asarray(res.x, dtype=float))
    hist = np.atleast_2d(np.asarray(res.history, dtype=float))
    evals = int(res.evaluations)
    per_joint, all_t = [], []
    for j, sp in enumerate(subs):
        x = xs[j]
        if info["polish"]:
            x, _, pe = _polish(sp.objective(), x, prob.lo, prob.hi, seed=seed + j)
            evals += pe
        t = sp.final_times(x)
        if not bool(sp.feasible(t)):
            raise sp.infeasible_error(t)
        all_t.append(t)
        per_joint.append(
            {
                "name": sp.names[0],
                "segment_times": t.tolist(),
                "total_time": float(t.sum()),
                "history": hist[j].tolist(),
            }
        )
    combined = combine_max(np.array(all_t))
    _check_combination(prob, combined, "the per-joint swarm optima")
    info.update(evaluations=evals, seconds=time.perf_counter() - t0, combination="max over joints per segment")
    return plan_from_times(task, combined, method, "per-joint", per_joint=per_joint, info=info)


def _check_combination(prob: TimingProblem, combined: np.ndarray, what: str) -> None:
    """The max-of-segments combination must meet every joint's limits and range (not guaranteed): exit 3."""
    e = prob.worst_excess(combined)
    if e is not None:
        raise InfeasibleError(
            f"{what} combined the paper's way (max per segment, {', '.join(f'{x:.4g}' for x in combined)} s) "
            f"break a limit: {e.describe()} (use --mode sync)"
        )


def plan_ipopt(task: Task, mode: str = "sync") -> Plan:
    """The exact 3-5-3 optimum (:func:`woodctl.reference.solve_353`) as a Plan (``method="ipopt"``).

    Parameters
    ----------
    task : Task
    mode : {"sync", "per-joint"}
        ``"per-joint"`` returns the paper's combination: each segment time is
        the maximum over the joints of their exact per-joint optima, and
        ``per_joint`` lists those optima.  The combination is not feasible by
        construction: when it breaks a limit or range, InfeasibleError (exit 3).

    Returns
    -------
    Plan
        ``breaks = waypoint_times = [0, t1, t1+t2, t1+t2+t3]``, coefficients (J, 3, 6).
    """
    from .reference import solve_353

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
    comb = combine_max(res.times)
    prob = timing_problem(task)
    R = prob.ratios(comb)
    info["combination_max_ratio"] = float(R.max())
    _check_combination(prob, comb, "the per-joint IPOPT optima")
    info["combination_feasible"] = True
    info["local_optima"] = [
        [{"segment_times": t.tolist(), "total_time": tot} for t, tot in opt] for opt in res.local_optima
    ]
    per_joint = [
        {"segment_times": res.times[j].tolist(), "total_time": float(res.totals[j])} for j in range(res.times.shape[0])
    ]
    return plan_from_times(task, comb, "ipopt", "per-joint", per_joint=per_joint, info=info)


def plan_jerk(
    task: Task, K: int = 20, jerk_scale: float | None = None, warm_start: Any = None, strategy: str | None = None
) -> Plan:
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
    strategy : {"ruckig", "window", "global"}, optional
        See :func:`woodctl.reference.solve_jerk` (default: its default, ``"ruckig"``).

    Returns
    -------
    Plan
        ``mode="sync"``; all piece boundaries as breaks; the NLP strategies have ``K`` pieces per segment
        (``waypoint_times = breaks[::K]``), the Ruckig strategy as many as its phases need.
    """
    from .reference import solve_jerk

    if jerk_scale is not None:
        if (
            isinstance(jerk_scale, bool)
            or not isinstance(jerk_scale, (int, float))
            or not math.isfinite(jerk_scale)
            or jerk_scale <= 0
        ):
            raise UsageError(f"--jerk-scale: must be a finite number > 0, got {jerk_scale!r}")
        task = task.with_jerk_scale(float(jerk_scale))
    sol = solve_jerk(task, K=K, warm_start=warm_start, strategy=strategy)
    return Plan(
        PiecewisePolynomial(sol.breaks, sol.coeffs),
        limits_of(task.joints),
        np.asarray(task.waypoints, float).copy(),
        sol.waypoint_times,
        method="jerk",
        mode="sync",
        info=sol.info,
    )
