"""Jerk-limited time-optimal trajectory through any number of path points (CasADi/IPOPT, exact verification).

Piecewise-constant jerk on ``K`` equal intervals per segment, multiple
shooting with the exact cubic state update, segment durations free;
``|v|`` is certified on whole intervals by the Lukacs certificate of a
nonnegative quadratic.  The result is re-propagated, corrected and time-scaled
so that it is exact-feasible in floating point.  Derivation in ``docs/reference.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InfeasibleError, TaskError, UsageError
from ..spline import PiecewisePolynomial, coeffs_353
from ._casadi import CACHE as _CACHE, IPOPT_BASE as _IPOPT_BASE, OK_STATUS as _OK, ca, interruptible, ipopt_call, nlpsol
from .ipopt353 import solve_353

__all__ = ["JerkSolution", "solve_jerk", "T_MIN", "JERK_MAX_SCALE"]

#: Smallest segment duration of the jerk planner, s.
T_MIN = 1e-3
#: Largest final exact time scaling ``s - 1`` of the jerk planner (IPOPT's residual); more is reported as a failure.
JERK_MAX_SCALE = 1e-6

# ---------------------------------------------------------------------------
# jerk-limited time-optimal planner
# ---------------------------------------------------------------------------

def _jerk_solver(J: int, S: int, K: int) -> tuple[Any, float]:
    """Cached multiple-shooting NLP for ``J`` joints, ``S`` segments, ``K`` intervals per segment.

    Variables ``x = [T_1..T_S, then per joint: q (N+1), v/v_max (N+1),
    a/a_max (N+1), j/j_max (N), mu+ (N), mu- (N)]`` with ``N = S K``;
    parameters ``[v_max (J), a_max (J), j_max (J)]``.

    Rows, per joint, in blocks of ``N`` (one row per interval): the exact
    cubic update of q, v/v_max and a/a_max (``= 0``), then the exact interior
    velocity condition.  On an interval of length ``h`` the velocity is the
    quadratic ``v(tau) = v_n + a_n tau + j_n tau^2/2``, and by the Lukacs
    theorem a quadratic is >= 0 on ``[0, h]`` iff it equals
    ``[1 tau] G [1 tau]^T + lambda tau (h - tau)`` with ``G`` positive
    semidefinite and ``lambda >= 0``.  Applied to ``v_max - v`` and
    ``v_max + v`` with ``lambda = c mu`` (``c = j_max/(2 v_max)``, ``mu >= 0``,
    ``alpha = a_n/v_max``) this is ``G11 = c (mu+ - j/j_max) >= 0`` and
    ``det G / c = (1 - v/v_max)(mu+ - j/j_max) - (alpha + c mu+ h)^2/(4c) >= 0``,
    mirrored for the lower side (``G00 = 1 -+ v/v_max >= 0`` are the node
    bounds).  So ``|v| <= v_max`` holds on the whole interval, not at samples;
    ``|a|`` (linear per interval) and ``|j|`` (constant) are exact at the nodes.
    """
    key = ("jerk", J, S, K)
    if key in _CACHE:
        return _CACHE[key], 0.0
    t0 = time.perf_counter()
    N = S * K
    nb = 3 * (N + 1) + 3 * N
    x = ca.SX.sym("x", S + J * nb)
    p = ca.SX.sym("p", 3 * J)
    T = x[:S]
    h = ca.vertcat(*[ca.repmat(T[s] / K, K, 1) for s in range(S)])        # (N, 1)
    g = []
    for j in range(J):
        o = S + j * nb
        q = x[o:o + N + 1]
        v = x[o + N + 1:o + 2 * (N + 1)]
        a = x[o + 2 * (N + 1):o + 3 * (N + 1)]
        u = x[o + 3 * (N + 1):o + 3 * (N + 1) + N]
        mp = x[o + 3 * (N + 1) + N:o + 3 * (N + 1) + 2 * N]
        mm = x[o + 3 * (N + 1) + 2 * N:o + nb]
        vm, am, jm = p[j], p[J + j], p[2 * J + j]
        c = jm / (2.0 * vm)
        V, A, Jk = vm * v[:N], am * a[:N], jm * u
        g.append((q[1:] - (q[:N] + h * (V + h * (A / 2 + h * Jk / 6)))) / vm)
        g.append(v[1:] - (V + h * (A + h * Jk / 2)) / vm)
        g.append(a[1:] - (A + h * Jk) / am)
        alpha = A / vm
        g.append((1.0 - v[:N]) * (mp - u) - (alpha + c * mp * h) ** 2 / (4.0 * c))
        g.append(mp - u)
        g.append((1.0 + v[:N]) * (mm + u) - (alpha - c * mm * h) ** 2 / (4.0 * c))
        g.append(mm + u)
    nlp = {"x": x, "p": p, "f": ca.sum1(T), "g": ca.vertcat(*g)}
    opts = dict(_IPOPT_BASE)
    opts.update({"ipopt.tol": 1e-10, "ipopt.max_iter": 3000, "ipopt.mu_strategy": "adaptive"})
    solver = nlpsol("woodctl_jerk", nlp, opts)
    _CACHE[key] = solver
    return solver, time.perf_counter() - t0


def _propagate(q0: np.ndarray, jerk: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact node states from rest.  q0 (J,), jerk (J, N), h (N,) -> q, v, a, each (J, N+1)."""
    J, N = jerk.shape
    q = np.empty((J, N + 1))
    v = np.zeros((J, N + 1))
    a = np.zeros((J, N + 1))
    q[:, 0] = q0
    for n in range(N):
        hn, jn = h[n], jerk[:, n]
        q[:, n + 1] = q[:, n] + hn * (v[:, n] + hn * (a[:, n] / 2.0 + hn * jn / 6.0))
        v[:, n + 1] = v[:, n] + hn * (a[:, n] + hn * jn / 2.0)
        a[:, n + 1] = a[:, n] + hn * jn
    return q, v, a


def _endpoint_map(h: np.ndarray, K: int) -> np.ndarray:
    """Linear map, shape (S+2, N), from the jerks to [q at each segment end (S), v_N, a_N] from rest at 0."""
    N = h.size
    S = N // K
    q, v, a = _propagate(np.zeros(N), np.eye(N), h)         # column m: unit jerk on interval m
    return np.vstack([q[:, K * np.arange(1, S + 1)].T, v[:, -1], a[:, -1]])


def _exact_jerk_plan(wp: np.ndarray, T: np.ndarray, jerk: np.ndarray, K: int):
    """Exact trajectory from durations and jerks.

    The states are re-propagated in floating point from the jerks; the small
    residuals at the path points and the final rest (IPOPT's tolerance) are
    removed by the minimum-norm jerk correction (the map is linear in the
    jerks for fixed durations).  Returns breaks (N+1,), coefficients (J, N, 4).
    """
    S = T.size
    h = np.repeat(T / K, K)
    target = np.hstack([wp[1:].T, np.zeros((wp.shape[1], 2))])        # (J, S+2)
    M = _endpoint_map(h, K)
    for _ in range(2):
        q, v, a = _propagate(wp[0], jerk, h)
        now = np.hstack([q[:, K * np.arange(1, S + 1)], v[:, -1:], a[:, -1:]])
        dj = np.linalg.lstsq(M, (target - now).T, rcond=None)[0]
        jerk = jerk + dj.T
    q, v, a = _propagate(wp[0], jerk, h)
    q[:, K * np.arange(1, S + 1)] = wp[1:].T        # the last rounding (<= 1e-15) at the path points
    C = np.stack([q[:, :-1], v[:, :-1], a[:, :-1] / 2.0, jerk / 6.0], axis=-1)
    return np.concatenate([[0.0], np.cumsum(h)]), C


def _quintic_rest_guess(wp, vmax, amax, jmax, K, T=None):
    """Rest at every path point, quintic smoothstep per segment: durations (S,) and node states (J, N+1).

    Default durations meet every limit: the smoothstep's peaks are
    ``1.875 d/T``, ``5.7735 d/T^2`` and ``60 d/T^3``.
    """
    d = np.abs(np.diff(wp, axis=0))                                      # (S, J)
    if T is None:
        T = np.max(np.maximum.reduce([1.875 * d / vmax, np.sqrt(5.7735 * d / amax), np.cbrt(60.0 * d / jmax)]),
                   axis=1)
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


def solve_jerk(task: Any, K: int = 20, warm_start: Any = None) -> JerkSolution:
    """Jerk-limited time-optimal trajectory through the path points (IPOPT, exact verification).

    Parameters
    ----------
    task : woodctl.task.Task
        Any number (>= 2) of path points and of joints; ``v_max``, ``a_max``
        and ``j_max`` per joint.  ``segment_time_bounds`` is not used: the
        segment durations are free (``>= T_MIN``).
    K : int
        Intervals of constant jerk per segment (equal within a segment).
    warm_start : Plan or sequence of float, optional
        Initial guess: a plan (anything with ``pp``, ``waypoints``,
        ``waypoint_times`` and ``method``) through the same path points (its states are
        sampled at the new nodes), or segment durations (then a rest-at-every-
        point quintic profile with those durations).  Default: the 3-5-3
        synchronized optimum (:func:`solve_353`) when there are 4 path points
        and it exists, otherwise the rest-at-every-point quintic profile with
        per-segment durations that meet every limit.

    Returns
    -------
    JerkSolution
        ``breaks`` are all interval boundaries (S K + 1), ``waypoint_times =
        breaks[::K]``, coefficients (J, S K, 4) in local time; exact-feasible
        (jerk included) and C2.  ``info``: ``K``, ``iterations`` (all attempts), ``status``, ``scale``
        (final exact time scaling, ``1 <= scale <= 1 + JERK_MAX_SCALE``),
        ``solve_seconds`` (IPOPT + exact post-processing), ``warm_start`` (the
        guess that succeeded), ``attempts``, ``warm_start_seconds`` (building
        the guesses, the 3-5-3 solve included), ``setup_seconds`` (NLP
        construction, 0 when cached), ``j_max``.

    Raises
    ------
    TaskError
        A joint has no ``j_max``.
    UsageError
        Bad ``K``, or a warm-start plan through other path points.
    InfeasibleError
        IPOPT fails (infeasible, iteration limit), or its point needs more than
        the tolerated final scaling to meet the limits exactly.
    """
    if isinstance(K, bool) or not isinstance(K, (int, np.integer)) or K < 1:
        raise UsageError(f"K: must be an integer >= 1, got {K!r}")
    K = int(K)
    for i, jt in enumerate(task.joints):
        if jt.j_max is None:
            raise TaskError(f"{task.source}: robot.joints[{i}].j_max: missing; needed by --method jerk, "
                            f"or pass --jerk-scale")
    wp = np.asarray(task.waypoints, float)
    P, J = wp.shape
    if P < 2:
        raise TaskError(f"{task.source}: task.waypoints: needs at least 2 path points, got {P}")
    S = P - 1
    vmax, amax, jmax = (np.asarray(x, float) for x in (task.v_max, task.a_max, task.j_max))

    # ---- initial guesses: the primary one, then (deterministic fallback) the rest-at-points profile
    tw = time.perf_counter()
    guesses: list[tuple[str, Any]] = []
    if hasattr(warm_start, "pp"):
        if warm_start.waypoints.shape != wp.shape or np.abs(warm_start.waypoints - wp).max() > 1e-9:
            raise UsageError("warm_start: the plan passes other path points than the task")
        guesses.append((f"plan ({warm_start.method})",
                        _guess_from_trajectory(warm_start.pp, warm_start.waypoint_times, K)))
    elif warm_start is not None:
        Tw = np.asarray(warm_start, float).ravel()
        if Tw.size != S or not np.all(np.isfinite(Tw)) or np.any(Tw <= 0):
            raise UsageError(f"warm_start: must be a Plan or {S} positive segment durations, got {warm_start!r}")
        guesses.append(("segment times", _quintic_rest_guess(wp, vmax, amax, jmax, K, Tw)))
    elif P == 4:
        try:
            res = solve_353(task, "sync")
            wpt = np.concatenate([[0.0], np.cumsum(res.times)])
            pp = PiecewisePolynomial(wpt, coeffs_353(res.times, wp))
            guesses.append(("3-5-3 sync optimum", _guess_from_trajectory(pp, wpt, K)))
        except InfeasibleError:
            pass
    rest = _quintic_rest_guess(wp, vmax, amax, jmax, K)
    guesses.append(("quintic rest-at-points", rest))
    guesses.append(("quintic rest-at-points, 1.5x slower",
                    _quintic_rest_guess(wp, vmax, amax, jmax, K, 1.5 * rest[0])))
    warm_seconds = time.perf_counter() - tw

    with interruptible("jerk planner") as mon:
        solver, setup = _jerk_solver(J, S, K)
        mon.check()
        t_start = time.perf_counter()
        attempts = []
        iters = 0
        for ws_name, guess in guesses:
            mon.stage = f"start {len(attempts) + 1} ({ws_name})"
            out = _solve_jerk(solver, guess, wp, vmax, amax, jmax, K)
            iters += out["iters"]
            attempts.append({"warm_start": ws_name, "status": out["status"], "iterations": out["iters"]})
            if out["ok"]:
                break
        else:
            raise InfeasibleError(out["message"](task))
    breaks, C, s, status = out["breaks"], out["C"], out["scale"], out["status"]
    solve_seconds = time.perf_counter() - t_start
    info = {
        "solver": "ipopt",
        "K": K,
        "iterations": iters,
        "status": status,
        "scale": s,
        "solve_seconds": solve_seconds,
        "setup_seconds": setup,
        "warm_start": ws_name,
        "warm_start_seconds": warm_seconds,
        "attempts": attempts,
        "j_max": jmax.tolist(),
    }
    return JerkSolution(breaks, C, breaks[::K].copy(), info)


def _solve_jerk(solver: Any, guess: tuple, wp: np.ndarray, vmax: np.ndarray, amax: np.ndarray,
                jmax: np.ndarray, K: int) -> dict[str, Any]:
    """One IPOPT solve of the jerk NLP from ``guess`` (T, q, v, a), then the exact post-processing."""
    P, J = wp.shape
    S = P - 1
    N = S * K
    T0, q0, v0, a0 = guess
    h0 = np.repeat(T0 / K, K)
    nb = 3 * (N + 1) + 3 * N
    x = np.empty(S + J * nb)
    lbx = np.empty_like(x)
    ubx = np.empty_like(x)
    x[:S], lbx[:S], ubx[:S] = T0, T_MIN, np.inf
    c = jmax / (2.0 * vmax)
    for j in range(J):
        o = S + j * nb
        vh = np.clip(v0[j] / vmax[j], -1, 1)
        ah = np.clip(a0[j] / amax[j], -1, 1)
        uh = np.clip(np.diff(a0[j]) / h0 / jmax[j], -1, 1)
        alpha = ah[:-1] * amax[j] / vmax[j]
        # Lukacs multipliers: the maximiser of each determinant, clipped to G11 >= 0
        mp = np.maximum((2.0 * (1.0 - vh[:-1]) / h0 - alpha) / (c[j] * h0), np.maximum(uh, 0.0))
        mm = np.maximum((2.0 * (1.0 + vh[:-1]) / h0 + alpha) / (c[j] * h0), np.maximum(-uh, 0.0))
        x[o:o + N + 1] = q0[j]
        x[o + N + 1:o + 2 * (N + 1)] = vh
        x[o + 2 * (N + 1):o + 3 * (N + 1)] = ah
        x[o + 3 * (N + 1):o + 3 * (N + 1) + N] = uh
        x[o + 3 * (N + 1) + N:o + 3 * (N + 1) + 2 * N] = mp
        x[o + 3 * (N + 1) + 2 * N:o + nb] = mm
        lbx[o:o + N + 1], ubx[o:o + N + 1] = -np.inf, np.inf
        lbx[o + N + 1:o + 3 * (N + 1) + N], ubx[o + N + 1:o + 3 * (N + 1) + N] = -1.0, 1.0
        lbx[o + 3 * (N + 1) + N:o + nb], ubx[o + 3 * (N + 1) + N:o + nb] = 0.0, np.inf
        for s in range(P):                                   # path points: fixed
            lbx[o + s * K] = ubx[o + s * K] = x[o + s * K] = wp[s, j]
        for blk in (1, 2):                                   # rest at both ends: fixed
            for n in (0, N):
                k_ = o + blk * (N + 1) + n
                lbx[k_] = ubx[k_] = x[k_] = 0.0
    p = np.concatenate([vmax, amax, jmax])
    lbg = np.zeros(J * 7 * N)
    ubg = np.tile(np.r_[np.zeros(3 * N), np.full(4 * N, np.inf)], J)
    r, st = ipopt_call(solver, x0=x, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    status = st.get("return_status", "unknown")
    iters = int(st.get("iter_count", 0))
    xs = r["x"]
    if status not in _OK:
        return {"ok": False, "status": status, "iters": iters,
                "message": lambda task: _jerk_failure(task, status, xs, S, N, nb)}
    xs = np.clip(xs, lbx, ubx)
    T = xs[:S]
    jerk = np.stack([xs[S + j * nb + 3 * (N + 1):S + j * nb + 3 * (N + 1) + N] for j in range(J)]) * jmax[:, None]
    breaks, C = _exact_jerk_plan(wp, T, jerk, K)
    pk = PiecewisePolynomial(breaks, C).peaks(3)
    ratios = pk / np.stack([vmax, amax, jmax], -1)
    s = max(1.0, float(ratios[:, 0].max()), math.sqrt(float(ratios[:, 1].max())),
            float(np.cbrt(ratios[:, 2].max())))
    if s - 1.0 > JERK_MAX_SCALE:
        j, k = np.unravel_index(int(np.argmax(ratios)), ratios.shape)
        return {"ok": False, "status": f"exact check rejects IPOPT's point ({status})", "iters": iters,
                "message": lambda task: (
                    f"{task.source}: jerk planner: IPOPT's point ({status}) exceeds joint {j + 1} "
                    f"({task.joints[j].name}) {('v_max', 'a_max', 'j_max')[k]} by a factor "
                    f"{ratios[j, k]:.6g} under the exact check")}
    return {"ok": True, "status": status, "iters": iters, "breaks": breaks * s,
            "C": C / s ** np.arange(4), "scale": s}


def _jerk_failure(task: Any, status: str, x: np.ndarray, S: int, N: int, nb: int) -> str:
    """One-line reason for a failed jerk solve, naming the joint and limit nearest to binding."""
    best = (-1.0, 0, "v_max")
    for j in range(len(task.joints)):
        o = S + j * nb
        for k, name in ((1, "v_max"), (2, "a_max"), (3, "j_max")):
            seg = x[o + k * (N + 1):o + k * (N + 1) + (N + 1 if k < 3 else N)]
            m = float(np.abs(seg).max()) if seg.size else 0.0
            if m > best[0]:
                best = (m, j, name)
    m, j, name = best
    return (f"{task.source}: jerk planner: IPOPT {status}; at its last iterate joint {j + 1} "
            f"({task.joints[j].name}) is at {m:.3g} x {name}")
