"""Jerk-limited time-optimal trajectory through any number of path points (Ruckig or CasADi/IPOPT, exact).

Default strategy ``"ruckig"``: time-synchronized Ruckig segments between path-point states chosen
by a linear-cost search (:mod:`._jerk_states`), converted exactly into piecewise cubics with the
travel range repaired (:mod:`._jerk_ruckig`).  The NLP strategies (:mod:`._jerk_nlp`): piecewise-
constant jerk on ``K`` equal intervals per segment, ``|v|`` and the range certified on whole
intervals; ``"window"``: windows of :data:`WINDOW` segments in sequence, :data:`COMMIT` committed
per window, each ending at rest; ``"global"``: one NLP over the whole task (the reference).  Every
result is time-scaled onto the limits and checked exactly.  Derivation and measurements:
``docs/reference.md``, ``docs/results.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.tolerance import RANGE_TOL
from ..errors import InfeasibleError, TaskError, UsageError
from ..spline import PiecewisePolynomial, coeffs_353, poly_min_max
from ._casadi import interruptible
from ._jerk_nlp import jerk_solver, solve_segments
from ._jerk_ruckig import correct_onto, ruckig_solve
from ._jerk_ruckig import propagate as _propagate
from ._jerk_states import in_domain
from .ipopt353 import solve_353

__all__ = [
    "JerkSolution",
    "solve_jerk",
    "T_MIN",
    "JERK_MAX_SCALE",
    "WINDOW",
    "COMMIT",
    "STRATEGIES",
    "DEFAULT_STRATEGY",
    "MEMORY_BUDGET",
    "nlp_memory_estimate",
]

#: Smallest segment duration of the jerk planner, s.
T_MIN = 1e-3
#: Largest final exact time scaling ``s - 1`` of the jerk planner (IPOPT's residual); more is reported as a failure.
JERK_MAX_SCALE = 1e-6
#: Segments per window of the ``"window"`` strategy, and segments committed per window.
WINDOW = 8
COMMIT = 4
STRATEGIES = ("ruckig", "window", "global")
DEFAULT_STRATEGY = "ruckig"
#: Memory the planner may use for its NLP and result, bytes; checked before anything is built.
MEMORY_BUDGET = 1.5 * 2**30
#: Measured NLP memory (CasADi SX graph, derivatives, IPOPT/MUMPS) per joint and interval, bytes.
NLP_BYTES_PER_JOINT_INTERVAL = 100_000
#: Result and post-processing memory per joint and interval, bytes.
RESULT_BYTES_PER_JOINT_INTERVAL = 400
#: The Ruckig strategy starts from the states of a lean windowed NLP: K, window and committed segments.
LEAN_K = 5
#: K of the lean NLP for small tasks: (at most this many segments, K), first match (cheap there, better starts).
LEAN_K_SMALL = ((4, 6), (12, 4))
LEAN_WINDOW = 20
LEAN_COMMIT = 16
#: Tasks of at most this many segments are one window (one NLP instead of two overlapping ones).
LEAN_ONE_WINDOW = 32
#: Tasks of at most this many segments are also refined from the spline/Ruckig fixed point.
FIXED_POINT_SEGMENTS = 0
#: Memory of the Ruckig strategy per joint and path point (states, up to 30 pieces per segment), bytes.
RUCKIG_BYTES_PER_JOINT_POINT = 4000


def nlp_memory_estimate(J: int, S: int, K: int, strategy: str = DEFAULT_STRATEGY) -> float:
    """Estimated peak memory of a jerk solve, bytes (the NLP of one window, or of the whole task).

    For ``"ruckig"`` the larger of its own need and the window strategy's at this ``K``: ``K`` is
    checked the same way for every strategy.
    """
    if strategy == "ruckig":
        return max(float(J) * (S + 1) * RUCKIG_BYTES_PER_JOINT_POINT, nlp_memory_estimate(J, S, K, "window"))
    S_nlp = S if strategy == "global" else min(S, WINDOW)
    return float(J) * K * (S_nlp * NLP_BYTES_PER_JOINT_INTERVAL + S * RESULT_BYTES_PER_JOINT_INTERVAL)


def _exact_jerk_plan(
    wp: np.ndarray, T: np.ndarray, jerk: np.ndarray, K: int, v_end: np.ndarray, a_end: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact trajectory from durations (S,), jerks (J, S K) and the NLP's end states (J, S) of every segment.

    Segment by segment from the exact state where the previous one ended: the states are
    re-propagated in floating point and the segment's jerks get the minimum-norm correction (linear
    in the jerks for fixed durations) that puts it on its path point and on the NLP's velocity and
    acceleration there (rest at the last point), so rounding never accumulates from segment to
    segment.  With ``K < 3`` only the position is matched per segment and the last ``ceil(3 / K)``
    segments are corrected together onto the final rest.  Cost linear in S K.
    """
    S = T.size
    J = wp.shape[1]
    v_end, a_end = v_end.copy(), a_end.copy()
    v_end[:, -1] = a_end[:, -1] = 0.0
    L = 1 if K >= 3 else min(S, -(-3 // K))
    h = np.repeat(T / K, K)
    jerk = jerk.copy()
    C = np.empty((J, S * K, 4))
    state = (wp[0].copy(), np.zeros(J), np.zeros(J))
    blocks = [(s, s + 1) for s in range(S - L)] + [(S - L, S)]
    for s0, s1 in blocks:
        sl = slice(s0 * K, s1 * K)
        hb = h[sl]
        ends = K * np.arange(1, s1 - s0 + 1)
        full = K >= 3 or s1 == S
        target = np.hstack([wp[s0 + 1 : s1 + 1].T] + ([v_end[:, s1 - 1 : s1], a_end[:, s1 - 1 : s1]] if full else []))
        jerk[:, sl], q, v, a = correct_onto(state, jerk[:, sl], hb, ends, target, full)
        q[:, ends] = wp[s0 + 1 : s1 + 1].T  # the last rounding (<= 1e-15) at the path points
        C[:, sl] = np.stack([q[:, :-1], v[:, :-1], a[:, :-1] / 2.0, jerk[:, sl] / 6.0], axis=-1)
        state = (q[:, -1], v[:, -1], a[:, -1])
    return np.concatenate([[0.0], np.cumsum(h)]), C


def _quintic_rest_guess(wp, vmax, amax, jmax, K, T=None):
    """Rest at every path point, quintic smoothstep per segment: durations (S,) and node states (J, N+1).

    Default durations meet every limit: the smoothstep's peaks are
    ``1.875 d/T``, ``5.7735 d/T^2`` and ``60 d/T^3``.
    """
    d = np.abs(np.diff(wp, axis=0))  # (S, J)
    if T is None:
        T = np.max(np.maximum.reduce([1.875 * d / vmax, np.sqrt(5.7735 * d / amax), np.cbrt(60.0 * d / jmax)]), axis=1)
        T = np.maximum(T, 10 * T_MIN)
    T = np.asarray(T, float)
    S = T.size
    s = np.linspace(0.0, 1.0, K + 1)
    sm = 10 * s**3 - 15 * s**4 + 6 * s**5
    sd = 30 * s**2 - 60 * s**3 + 30 * s**4
    sdd = 60 * s - 180 * s**2 + 120 * s**3
    J = wp.shape[1]
    q = np.empty((J, S * K + 1))
    v = np.zeros((J, S * K + 1))
    a = np.zeros((J, S * K + 1))
    for k in range(S):
        D = (wp[k + 1] - wp[k])[:, None]
        sl = slice(k * K, (k + 1) * K + 1)
        q[:, sl] = wp[k][:, None] + D * sm
        v[:, sl] = D * sd / T[k]
        a[:, sl] = D * sdd / T[k] ** 2
    return T, q, v, a


def _guess_from_trajectory(pp: PiecewisePolynomial, waypoint_times: np.ndarray, K: int):
    """Durations and node states sampled from a trajectory through the same path points."""
    wpt = np.asarray(waypoint_times, float)
    T = np.diff(wpt)
    tn = np.concatenate([wpt[k] + T[k] * np.arange(K) / K for k in range(T.size)] + [wpt[-1:]])
    return T, pp(tn, 0).T, pp(tn, 1).T, pp(tn, 2).T


@dataclass
class JerkSolution:
    """A jerk-limited trajectory, exact-feasible against the task it was solved for.

    Attributes
    ----------
    breaks : ndarray, shape (S K + 1,)
        Interval boundaries, s.
    coeffs : ndarray, shape (J, S K, 4)
        Ascending power coefficients in local time of every interval.
    waypoint_times : ndarray, shape (S + 1,)
        Times at which the path points are passed (``breaks[::K]``), s.
    info : dict
        Solver statistics (see :func:`solve_jerk`).
    """

    breaks: np.ndarray
    coeffs: np.ndarray
    waypoint_times: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


def _check_inputs(task: Any, K: Any, strategy: str | None) -> tuple[int, str, np.ndarray, np.ndarray]:
    """Validate K, the strategy, j_max and the path points, and the memory estimate; returns (K, strategy, wp, lim)."""
    if isinstance(K, bool) or not isinstance(K, (int, np.integer)) or K < 1:
        raise UsageError(f"--jerk-intervals: K (intervals per segment) must be an integer >= 1, got {K!r}")
    K = int(K)
    strategy = DEFAULT_STRATEGY if strategy is None else strategy
    if strategy not in STRATEGIES:
        raise UsageError(f"strategy: must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    for i, jt in enumerate(task.joints):
        if jt.j_max is None:
            raise TaskError(
                f"{task.source}: robot.joints[{i}].j_max: missing; needed by --method jerk, or pass --jerk-scale"
            )
    wp = np.asarray(task.waypoints, float)
    P, J = wp.shape
    if P < 2:
        raise TaskError(f"{task.source}: task.waypoints: needs at least 2 path points, got {P}")
    need = nlp_memory_estimate(J, P - 1, K, strategy)
    if need > MEMORY_BUDGET:
        raise UsageError(
            f"--jerk-intervals: {K} intervals per segment ({P - 1} segments, {J} joints) would need "
            f"about {need / 2**30:.3g} GiB, more than the planner's {MEMORY_BUDGET / 2**30:.3g} GiB; "
            f"use at most {_max_k(J, P - 1, strategy)}"
        )
    rng = np.array([jt.range for jt in task.joints], float).T
    lim = np.vstack([np.asarray(x, float) for x in (task.v_max, task.a_max, task.j_max)] + [rng[0], rng[1]])
    return K, strategy, wp, lim


def _max_k(J: int, S: int, strategy: str) -> int:
    return max(1, int(MEMORY_BUDGET // nlp_memory_estimate(J, S, 1, strategy)))


def _guesses(task: Any, wp: np.ndarray, lim: np.ndarray, K: int, warm_start: Any, strategy: str) -> list:
    """Initial guesses in order of trial: the primary one, then the rest-at-points profiles."""
    S = wp.shape[0] - 1
    vmax, amax, jmax = lim[:3]
    guesses: list[tuple[str, Any]] = []
    if hasattr(warm_start, "pp"):
        if warm_start.waypoints.shape != wp.shape or np.abs(warm_start.waypoints - wp).max() > 1e-9:
            raise UsageError("warm_start: the plan passes other path points than the task")
        guesses.append(
            (f"plan ({warm_start.method})", _guess_from_trajectory(warm_start.pp, warm_start.waypoint_times, K))
        )
    elif warm_start is not None:
        Tw = np.asarray(warm_start, float).ravel()
        if Tw.size != S or not np.all(np.isfinite(Tw)) or np.any(Tw <= 0):
            raise UsageError(f"warm_start: must be a Plan or {S} positive segment durations, got {warm_start!r}")
        guesses.append(("segment times", _quintic_rest_guess(wp, vmax, amax, jmax, K, Tw)))
    elif S == 3 and strategy == "global":
        try:
            res = solve_353(task, "sync")
            wpt = np.concatenate([[0.0], np.cumsum(res.times)])
            pp = PiecewisePolynomial(wpt, coeffs_353(res.times, wp))
            guesses.append(("3-5-3 sync optimum", _guess_from_trajectory(pp, wpt, K)))
        except InfeasibleError:
            pass
    rest = _quintic_rest_guess(wp, vmax, amax, jmax, K)
    guesses.append(("quintic rest-at-points", rest))
    guesses.append(("quintic rest-at-points, 1.5x slower", _quintic_rest_guess(wp, vmax, amax, jmax, K, 1.5 * rest[0])))
    return guesses


def _sub_guess(g: tuple, s0: int, s1: int, K: int) -> tuple:
    """Segments s0..s1-1 of a guess (T, q, v, a)."""
    T, q, v, a = g
    sl = slice(s0 * K, s1 * K + 1)
    return T[s0:s1], q[:, sl], v[:, sl], a[:, sl]


def _in_range(out: dict, start: tuple, lim: np.ndarray, K: int) -> bool:
    """Exact check of a solve's travel range (the NLP without the range certificate bounds only the nodes)."""
    h = np.repeat(out["T"] / K, K)
    q, v, a = _propagate(start, out["jerk"], h)
    C = np.stack([q[:, :-1], v[:, :-1], a[:, :-1] / 2.0, out["jerk"] / 6.0], axis=-1)
    lo, hi = poly_min_max(C, np.broadcast_to(h, C.shape[:2]))
    tol = RANGE_TOL * np.maximum(1.0, lim[4] - lim[3])
    return bool(np.all(lo.min(axis=1) >= lim[3] - tol) and np.all(hi.max(axis=1) <= lim[4] + tol))


def _solve_one(
    J: int, K: int, guesses: list, wp: np.ndarray, start: tuple, lim: np.ndarray, log: list, lean: bool = False
) -> dict[str, Any]:
    """Solve the NLP through ``wp`` from ``start = (q0, v0, a0)``: the guesses in turn, first without the
    range certificate; when the exact check finds the range left, again with it (from that point first).
    Every attempt is logged; ``setup`` is the NLP construction time.  ``lean``: the NLP without
    certificates (the range bounded at sample points instead), solved once (states for the Ruckig strategy)."""
    W = wp.shape[0] - 1
    setup = 0.0
    for with_range in (False, True):
        solver, build = jerk_solver(J, W, K, with_range, lean)
        setup += build
        for name, g in guesses:
            out = solve_segments(solver, g, wp, start[1:], lim, K, T_MIN, with_range, lean)
            log.append(
                {
                    "warm_start": name,
                    "status": out["status"],
                    "iterations": out["iters"],
                    "range_certificate": with_range,
                }
            )
            if out["ok"]:
                break
        out["setup"] = setup
        if not out["ok"]:
            return out
        out["warm_start"] = name
        if lean or with_range or _in_range(out, start, lim, K):
            return out
        h = np.repeat(out["T"] / K, K)
        guesses = [("without the range certificate", (out["T"],) + _propagate(start, out["jerk"], h))] + guesses
    return out


def _windows(
    task: Any,
    wp: np.ndarray,
    lim: np.ndarray,
    K: int,
    guesses: list,
    mon: Any,
    window: int = WINDOW,
    commit: int = COMMIT,
    lean: bool = False,
) -> dict[str, Any]:
    """Solve window after window; returns T (S,), jerk (J, S K), the attempts and per-window iterations."""
    WINDOW, COMMIT = window, commit
    S, J = wp.shape[0] - 1, wp.shape[1]
    i, prev = 0, None
    start = (wp[0], np.zeros(J), np.zeros(J))
    Ts: list[np.ndarray] = []
    jerks: list[np.ndarray] = []
    vs: list[np.ndarray] = []
    acs: list[np.ndarray] = []
    log: list[dict[str, Any]] = []
    per_window: list[int] = []
    setup = 0.0
    n_win = 1 if S <= WINDOW else 1 + -(-(S - WINDOW) // COMMIT)
    while True:
        W = min(WINDOW, S - i)
        last = i + W == S
        mon.stage = f"window {len(per_window) + 1}/{n_win}"
        mon.check()
        cands = [(n, _sub_guess(g, i, i + W, K)) for n, g in guesses]
        if prev is not None:
            cands.insert(0, ("previous window", prev))
        n_log = len(log)
        out = _solve_one(J, K, cands, wp[i : i + W + 1], start, lim, log, lean)
        setup += out["setup"]
        per_window.append(sum(a["iterations"] for a in log[n_log:]))
        if not out["ok"]:
            return {"ok": False, "out": out, "log": log, "window": (i, i + W), "setup": setup}
        # commit less before the last window when that lets it have the full length (one NLP structure)
        c = W if last else (min(COMMIT, S - i - WINDOW) if lean and S - i > WINDOW else COMMIT)
        h = np.repeat(out["T"] / K, K)
        q, v, a = _propagate(start, out["jerk"], h)
        Ts.append(out["T"][:c])
        jerks.append(out["jerk"][:, : c * K])
        vs.append(out["v_end"][:, :c])
        acs.append(out["a_end"][:, :c])
        if last:
            break
        start = (wp[i + c], out["v_end"][:, c - 1], out["a_end"][:, c - 1])
        if lean:  # IPOPT meets the state domain to its tolerance; the next window starts strictly inside
            va = [in_domain(np.c_[start[1][j], start[2][j]], *lim[:3, j]) for j in range(J)]
            start = (start[0], np.array([x[0, 0] for x in va]), np.array([x[0, 1] for x in va]))
        # next window's first guess: this window's tail, then rest-to-rest through the new points
        tail = (out["T"][c:], q[:, c * K :], v[:, c * K :], a[:, c * K :])
        new = _sub_guess(guesses[-2][1], i + W, min(i + c + WINDOW, S), K)
        pairs = zip(tail[1:], new[1:], strict=True)
        prev = (np.concatenate([tail[0], new[0]]),) + tuple(np.hstack([t, n[:, 1:]]) for t, n in pairs)
        i += c
    return {
        "ok": True,
        "T": np.concatenate(Ts),
        "jerk": np.hstack(jerks),
        "v_end": np.hstack(vs),
        "a_end": np.hstack(acs),
        "log": log,
        "per_window": per_window,
        "setup": setup,
        "warm_start": out["warm_start"],
    }


def _global(task: Any, wp: np.ndarray, lim: np.ndarray, K: int, guesses: list, mon: Any) -> dict[str, Any]:
    """One NLP over the whole task (the reference strategy)."""
    S, J = wp.shape[0] - 1, wp.shape[1]
    mon.check()
    log: list = []
    out = _solve_one(J, K, guesses, wp, (wp[0], np.zeros(J), np.zeros(J)), lim, log)
    if not out["ok"]:
        return {"ok": False, "out": out, "log": log, "window": (0, S), "setup": out["setup"]}
    return {
        "ok": True,
        "T": out["T"],
        "jerk": out["jerk"],
        "v_end": out["v_end"],
        "a_end": out["a_end"],
        "log": log,
        "per_window": [sum(a["iterations"] for a in log)],
        "setup": out["setup"],
        "warm_start": out["warm_start"],
    }


def solve_jerk(task: Any, K: int = 20, warm_start: Any = None, strategy: str | None = None) -> JerkSolution:
    """Jerk-limited time-optimal trajectory through the path points (Ruckig or IPOPT, exact verification).

    Parameters
    ----------
    task : woodctl.task.Task
        Any number (>= 2) of path points and of joints; ``v_max``, ``a_max``, ``j_max`` and ``range``
        per joint.  ``segment_time_bounds`` is not used: the durations are free (``>= T_MIN``).
    K : int
        NLP strategies: intervals of constant jerk per segment (equal within a segment).  The default
        ``"ruckig"`` strategy does not use it (its segments have as many pieces as Ruckig's phases
        need; its internal lean NLP has its own ``K``, see ``docs/reference.md``), but checks it the
        same way (an integer >= 1 within the memory budget), so the flag means one thing.
    warm_start : Plan or sequence of float, optional
        Initial guess: a plan (anything with ``pp``, ``waypoints``, ``waypoint_times`` and
        ``method``) through the same path points, or segment durations.  NLP strategies: the plan's
        states sampled at the new nodes, or a rest-at-every-point quintic profile with those
        durations (default: that profile with durations that meet every limit; for ``"global"``
        with 4 path points, the 3-5-3 synchronized optimum first).  ``"ruckig"``: one more start for
        the path-point states (the plan's states at its path-point times, or the clamped cubic
        spline's with those durations); the best refined start is kept.
    strategy : {"ruckig", "window", "global"}, optional
        ``"ruckig"`` (default, :data:`DEFAULT_STRATEGY`): Ruckig segments between path-point states
        from a lean windowed NLP refined with Ruckig's times (linear in the points);
        ``"window"``: NLP windows of :data:`WINDOW` segments in sequence, :data:`COMMIT` committed
        per window; ``"global"``: one NLP over the whole task (the reference; superlinear cost).

    Returns
    -------
    JerkSolution
        Exact-feasible (jerk and travel range included) and C2; coefficients (J, M, 4) of M pieces.
        NLP strategies: ``breaks`` are all interval boundaries (M = S K), ``waypoint_times =
        breaks[::K]``; ``info``: ``K``, ``strategy``, ``iterations`` (all attempts),
        ``window_iterations`` (per window), ``windows``, ``status``, ``scale`` (final exact time
        scaling, ``<= 1 + JERK_MAX_SCALE``), ``solve_seconds`` (IPOPT + exact post-processing),
        ``warm_start``, ``attempts``, ``warm_start_seconds``, ``setup_seconds`` (NLP construction, 0
        when cached), ``j_max``.  ``"ruckig"``: the pieces of every segment are the union of its
        joints' phase switching times; ``info``: ``solver``, ``strategy``, ``K``, ``scale``,
        ``solve_seconds`` (everything), ``setup_seconds`` (lean NLP construction),
        ``window_iterations`` (lean NLP), ``warm_start`` (the start kept), ``initial_totals``,
        ``refined_total``, ``history``, ``point_moves``, ``joint_moves``, ``ruckig_calls``,
        ``calls_per_point``, ``T`` (segment durations before scaling), ``repairs`` ((segment, joint)
        pairs moved toward rest after the exact check), ``j_max``.

    Raises
    ------
    TaskError
        A joint has no ``j_max``, or fewer than 2 path points.
    UsageError
        Bad ``K`` or ``strategy``, ``K`` beyond the memory budget (named ``--jerk-intervals``), or a
        warm start through other path points.
    InfeasibleError
        IPOPT fails (infeasible, iteration limit), or its point needs more than the tolerated final
        scaling, or a segment leaves a joint's range (for ``"ruckig"``: even with that joint at rest
        at both ends; the message names joint, bound and overshoot), under the exact check.
    Interrupted
        SIGINT or SIGTERM during the solve (nothing is returned).
    """
    K, strategy, wp, lim = _check_inputs(task, K, strategy)
    if strategy == "ruckig":
        return _solve_ruckig(task, K, wp, lim, warm_start)
    tw = time.perf_counter()
    guesses = _guesses(task, wp, lim, K, warm_start, strategy)
    warm_seconds = time.perf_counter() - tw
    with interruptible("jerk planner") as mon:
        t_start = time.perf_counter()
        res = (_global if strategy == "global" else _windows)(task, wp, lim, K, guesses, mon)
        if not res["ok"]:
            raise InfeasibleError(_failure(task, res))
        breaks, C, s = _exact_result(task, wp, lim, res, K)
        solve_seconds = time.perf_counter() - t_start - res["setup"]
    info = {
        "solver": "ipopt",
        "strategy": strategy,
        "K": K,
        "iterations": int(sum(a["iterations"] for a in res["log"])),
        "window_iterations": res["per_window"],
        "windows": len(res["per_window"]),
        "status": res["log"][-1]["status"],
        "scale": s,
        "solve_seconds": solve_seconds,
        "setup_seconds": res["setup"],
        "warm_start": res["warm_start"],
        "warm_start_seconds": warm_seconds,
        "attempts": res["log"],
        "j_max": lim[2].tolist(),
    }
    return JerkSolution(breaks, C, breaks[::K].copy(), info)


def _solve_ruckig(task: Any, K: int, wp: np.ndarray, lim: np.ndarray, warm_start: Any) -> JerkSolution:
    """The default strategy: path-point states, Ruckig segments, exact conversion and checks."""
    with interruptible("jerk planner") as mon:
        t0 = time.perf_counter()
        name, V, A, nlp = _nlp_states(task, wp, lim, mon)
        fixed_point = wp.shape[0] - 1 <= FIXED_POINT_SEGMENTS or V is None
        res = ruckig_solve(task, wp, lim, warm_start, mon, [(name, V, A)], fixed_point)
        res.update(nlp)
        breaks, C, s = _scaled_and_checked(task, lim, res.pop("breaks"), res.pop("coeffs"), "the Ruckig plan")
        wpt = res.pop("waypoint_times") * s
        solve_seconds = time.perf_counter() - t0
    info = {
        "solver": "ruckig",
        "strategy": "ruckig",
        "K": K,
        "scale": s,
        "solve_seconds": solve_seconds,
        "j_max": lim[2].tolist(),
        **res,
    }
    return JerkSolution(breaks, C, wpt, info)


def _nlp_states(task: Any, wp: np.ndarray, lim: np.ndarray, mon: Any) -> tuple:
    """Path-point states of the lean windowed NLP (:data:`LEAN_K` or, for small tasks, :data:`LEAN_K_SMALL`
    intervals per segment, :data:`LEAN_WINDOW` segments per window, :data:`LEAN_COMMIT` committed):
    (name, V, A, iterations per window); V and A are None when a window failed."""
    S = wp.shape[0] - 1
    K = next((k for n, k in LEAN_K_SMALL if n >= S), LEAN_K)
    W = S if S <= LEAN_ONE_WINDOW else LEAN_WINDOW
    guesses = _guesses(task, wp, lim, K, None, "window")[-2:]
    res = _windows(task, wp, lim, K, guesses, mon, W, LEAN_COMMIT, lean=True)
    name = f"lean NLP (K = {K}, windows {W}/{LEAN_COMMIT})"
    if not res["ok"]:
        return (
            name,
            None,
            None,
            {"window_iterations": [a["iterations"] for a in res["log"]], "setup_seconds": res["setup"]},
        )
    J = wp.shape[1]
    return (
        name,
        np.vstack([np.zeros(J), res["v_end"].T]),
        np.vstack([np.zeros(J), res["a_end"].T]),
        {"window_iterations": res["per_window"], "setup_seconds": res["setup"]},
    )


def _exact_result(task: Any, wp: np.ndarray, lim: np.ndarray, res: dict, K: int) -> tuple:
    """Exact plan from the solver's durations and jerks, time-scaled onto the limits; range checked."""
    breaks, C = _exact_jerk_plan(wp, res["T"], res["jerk"], K, res["v_end"], res["a_end"])
    status = res["log"][-1]["status"] if res.get("log") else res.get("status", "?")
    return _scaled_and_checked(task, lim, breaks, C, f"IPOPT's point ({status})")


def _scaled_and_checked(task: Any, lim: np.ndarray, breaks: np.ndarray, C: np.ndarray, what: str) -> tuple:
    """Time scaling ``s <= 1 + JERK_MAX_SCALE`` onto the limits, then the exact range check: (breaks, C, s)."""
    pp = PiecewisePolynomial(breaks, C)
    ratios = pp.peaks(3) / lim[:3].T
    s = max(1.0, float(ratios[:, 0].max()), math.sqrt(float(ratios[:, 1].max())), float(np.cbrt(ratios[:, 2].max())))
    if s - 1.0 > JERK_MAX_SCALE:
        j, k = np.unravel_index(int(np.argmax(ratios)), ratios.shape)
        raise InfeasibleError(
            f"{task.source}: jerk planner: {what} exceeds "
            f"joint {j + 1} ({task.joints[j].name}) {('v_max', 'a_max', 'j_max')[k]} by a "
            f"factor {ratios[j, k]:.6g} under the exact check"
        )
    pos = pp.position_range()
    tol = RANGE_TOL * np.maximum(1.0, lim[4] - lim[3])
    bad = np.flatnonzero((pos[:, 0] < lim[3] - tol) | (pos[:, 1] > lim[4] + tol))
    if bad.size:
        b = int(bad[0])
        raise InfeasibleError(
            f"{task.source}: jerk planner: joint {b + 1} ({task.joints[b].name}) leaves its range "
            f"[{lim[3, b]:g}, {lim[4, b]:g}] under the exact check (from {pos[b, 0]:.9g} to "
            f"{pos[b, 1]:.9g})"
        )
    return breaks * s, C / s ** np.arange(4), s


def _failure(task: Any, res: dict) -> str:
    """One-line reason for a failed solve, naming the window, the joint and the limit nearest to binding."""
    out, (s0, s1) = res["out"], res["window"]
    j, name, m = out["peak"]
    where = "" if (s0, s1) == (0, task.waypoints.shape[0] - 1) else f" in the window of path points {s0 + 1}-{s1 + 1}"
    return (
        f"{task.source}: jerk planner: IPOPT {out['status']}{where}; at its last iterate joint {j + 1} "
        f"({task.joints[j].name}) is at {m:.3g} x {name}"
    )
