"""Exact optimum of the paper's 3-5-3 segment-time problem (CasADi/IPOPT, exact refinement, multi-start).

Minimise ``t1 + t2 + t3`` inside ``segment_time_bounds`` subject to every
joint's ``|v| <= v_max``, ``|a| <= a_max`` and travel range, per joint (the
paper's equation (31)) or synchronized.  The cubic segments give exact lower
bounds (and stay inside the range); the quintic is constrained on a grid plus
exact refinement points and trackers of its peaks and position extremes; every
accepted optimum passes the exact root-based check.  Derivations in
``docs/reference.md`` (the method) and ``docs/timing.md`` (the range).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.methods import MODES
from ..base.tolerance import REL_TOL
from ..errors import InfeasibleError, LimitExcess, UsageError
from ..spline import check_four_points
from ..spline.range353 import Range353
from ._casadi import CACHE as _CACHE
from ._casadi import IPOPT_BASE as _IPOPT_BASE
from ._casadi import OK_STATUS as _OK
from ._casadi import ca, interruptible, ipopt_call, nlpsol
from .ipopt353_exact import (
    SCREEN_LOG,
    SCREEN_N,
    Problem353,
    argmax_quintic,
    cubic_bounds,
    nprime,
    nsecond,
    nthird,
    nvalue,
    quintic_sym,
    range_over,
    ratios_353,
    screen_353,
    worst_excess,
)

__all__ = [
    "ReferenceResult",
    "RefinementPoints",
    "solve_353",
    "local_optima",
    "ratios_353",
    "U_GRID",
    "SCREEN_N",
    "SCREEN_LOG",
    "MAX_STARTS",
]

#: Number of fixed interior constraint points ``u_k = k/(U_GRID+1)`` on the quintic.
U_GRID = 15
#: Refinement slots per joint and per quantity (velocity, acceleration, position).
N_EXTRA = 6
#: Trackers per joint: velocity peaks (up to 3 interior), acceleration peaks (2), position extremes (4).
N_TRACK = (3, 2, 4)
#: Quantities constrained on the quintic, in row and tracker order.
KINDS = ("velocity", "acceleration", "position")
#: Half-width in u of a tracker's trust region (it may not jump to another stationary point).
TRACK_BOX = 0.1
#: Most IPOPT solves of one 3-5-3 start in the exact refinement loop.
MAX_ROUNDS = 24
#: Most IPOPT starts per problem (grid-local minima of the screen, best first).
MAX_STARTS = 6
#: Two local optima are the same when their times differ by less than this (s).
DISTINCT_TOL = 1e-4
#: Bound of the ratio rows |v/v_max|, |a/a_max| and |q - mid|/half in the NLP: a 1e-10 margin for IPOPT's tolerance.
_BOUND = 1.0 - 1e-10
#: Parameters per joint: q0..q3, v_max, a_max, range middle and half-width, then N_EXTRA u's per kind.
_NPJ = 8 + 3 * N_EXTRA
_NTR = sum(N_TRACK)


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------


@dataclass
class ReferenceResult:
    """Exact optimum of the 3-5-3 timing problem.

    Attributes
    ----------
    mode : str
        ``"sync"`` or ``"per-joint"``.
    times : ndarray, shape (3,) for sync, (J, 3) for per-joint
        Optimal segment times, s (exact-feasible, travel ranges included).
    totals : float for sync, ndarray (J,) for per-joint
        ``times.sum(-1)``, s.
    local_optima : list
        Sync: list of ``(times (3,), total)`` of every distinct accepted local
        optimum, best first.  Per-joint: one such list per joint.
    iterations : int
        IPOPT iterations summed over all starts and refinement re-solves.
    solve_seconds : float
        Wall time of the whole solve (screen, every IPOPT call, exact
        checks), excluding the one-time NLP construction (``info["setup_seconds"]``).
    info : dict
        ``starts`` (IPOPT starts run, per problem), ``skipped_starts`` (screen
        minima not run because their exact value was not below the best found),
        ``solves`` (IPOPT calls), ``rounds`` (refinement rounds of the returned
        optimum, per problem), ``scale`` (final exact time scaling, per
        problem), ``refinement_points`` (per problem: the fixed ``u`` points
        added per kind and the number of trackers switched on),
        ``setup_seconds``, ``u_grid``, ``screen_divisions``, ``screen_log_points``.
    """

    mode: str
    times: np.ndarray
    totals: Any
    local_optima: list
    iterations: int
    solve_seconds: float
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RefinementPoints:
    """Fixed constraint points added by the refinement (per joint, in u) and trackers switched on."""

    velocity: list[list[float]]
    acceleration: list[list[float]]
    position: list[list[float]]
    trackers: int

    def as_dict(self) -> dict[str, Any]:
        """Plain data for ``ReferenceResult.info``."""
        return {
            "velocity": self.velocity,
            "acceleration": self.acceleration,
            "position": self.position,
            "trackers": self.trackers,
        }


@dataclass
class StartResult:
    """One IPOPT start with its exact refinement."""

    ok: bool
    status: str
    iterations: int
    solves: int
    times: np.ndarray
    rounds: int
    scale: float = 1.0
    points: RefinementPoints | None = None


@dataclass
class ProblemResult:
    """The global solve of one problem (a set of joints)."""

    optima: list[tuple[np.ndarray, float]]
    best: StartResult
    iterations: int
    solves: int
    starts: int
    skipped: int
    setup: float

    @property
    def times(self) -> np.ndarray:
        return self.optima[0][0]

    @property
    def total(self) -> float:
        return self.optima[0][1]


# the NLP
# ---------------------------------------------------------------------------


def _rows_per_joint() -> int:
    """Rows per joint: the grid (velocity, acceleration, position at each u), the extra points, two per tracker."""
    return 3 * U_GRID + 3 * N_EXTRA + 2 * _NTR


def _joint_rows(t: Any, pj: Any, xs: Any) -> list[Any]:
    """The constraint rows of one joint (see :func:`_solver_353`); ``pj`` its parameters, ``xs`` its trackers."""
    c = quintic_sym(t, [pj[0], pj[1], pj[2], pj[3]])
    vs, as_ = pj[4] * t[1], pj[5] * t[1] * t[1]
    val = [
        lambda u: nprime(c, u) / vs,
        lambda u: nsecond(c, u) / as_,
        lambda u: (nvalue(c, pj[1], u) - pj[6]) / pj[7],
    ]
    stationary = [lambda u: nsecond(c, u) / as_, lambda u: nthird(c, u) / as_, lambda u: nprime(c, u) / vs]
    g = [f(float(u)) for u in np.arange(1, U_GRID + 1) / (U_GRID + 1) for f in val]
    for kind in range(3):
        g += [val[kind](pj[8 + kind * N_EXTRA + k]) for k in range(N_EXTRA)]
    i = 0
    for kind in range(3):
        for _ in range(N_TRACK[kind]):
            g += [stationary[kind](xs[i]), val[kind](xs[i])]
            i += 1
    return g


def _solver_353(J: int) -> tuple[Any, float]:
    """Cached IPOPT solver for ``J`` joints; returns (solver, setup seconds of this call).

    Decision variables ``x = [t1, t2, t3, then per joint the trackers' u]``.
    A tracker, when active (free in its trust region, its stationarity row
    fixed to 0 and its value row bounded), sits at a stationary point of the
    joint's quintic velocity (second derivative of ``n`` zero), acceleration
    (third derivative zero) or position (first derivative zero), so the
    constraint there is on the exact local peak or extreme as the times move.
    Inactive trackers are fixed (``lbx = ubx``) and their rows are free.
    Rows per joint (:data:`_ROWS`): velocity, acceleration and position at
    each grid point; ``N_EXTRA`` parametric points per kind; two rows
    (stationarity, value) per tracker.  Values are ratios (``v/v_max``,
    ``a/a_max``, ``(q - mid)/half``) bounded by ``[-1, 1]``.
    """
    key = ("353", J, U_GRID, N_EXTRA, N_TRACK)
    if key in _CACHE:
        return _CACHE[key], 0.0
    t0 = time.perf_counter()
    x = ca.SX.sym("x", 3 + _NTR * J)
    p = ca.SX.sym("p", _NPJ * J)
    g = []
    for j in range(J):
        g += _joint_rows(x[:3], p[j * _NPJ : (j + 1) * _NPJ], x[3 + j * _NTR : 3 + (j + 1) * _NTR])
    nlp = {"x": x, "p": p, "f": x[0] + x[1] + x[2], "g": ca.vertcat(*g)}
    opts = dict(_IPOPT_BASE)
    opts.update({"ipopt.tol": 1e-11, "ipopt.max_iter": 200})
    solver = nlpsol("woodctl_353", nlp, opts)
    _CACHE[key] = solver
    return solver, time.perf_counter() - t0


# ---------------------------------------------------------------------------
# exact refinement of one start
# ---------------------------------------------------------------------------


class _Refinement:
    """The refinement state of one start: extra fixed points, trackers, banned trackers, trust regions.

    Round 1 uses the fixed grid only.  Where the exact peak (or position
    extreme) of a joint's quintic exceeds its limit (or range), the
    maximiser ``u*`` becomes a fixed constraint point (valid wherever the
    optimum moves) and, unless an active tracker of that joint and kind
    already sits there, a free tracker is switched on at ``u*``.  At a
    converged tracker the trajectory's derivative in ``u`` vanishes, so the
    point is a KKT point of the problem with a fixed point there: tracking
    changes how fast the refinement converges, not what it converges to.
    """

    def __init__(self, J: int):
        self.J = J
        self.extra: list[list[list[float]]] = [[[] for _ in KINDS] for _ in range(J)]
        self.track = np.zeros((J, _NTR), dtype=bool)  # active trackers (kinds in KINDS order)
        self.banned = np.zeros((J, _NTR), dtype=bool)  # switched off for restricting the problem
        self.box = np.tile(np.array([0.0, 1.0]), (J, _NTR, 1))
        first = np.cumsum((0,) + N_TRACK)
        self.kind_ids = [list(range(first[k], first[k + 1])) for k in range(len(KINDS))]
        self.kind_of = np.repeat(np.arange(len(KINDS)), N_TRACK)

    def bounds(self, pbase: np.ndarray, x: np.ndarray, lbt: np.ndarray, ubt: np.ndarray) -> dict[str, np.ndarray]:
        """Parameters and bounds of the next solve from the current state and point ``x``."""
        rows = _rows_per_joint()
        p = pbase.copy()
        lbg = np.tile(np.r_[-np.full(3 * U_GRID, _BOUND), np.full(3 * N_EXTRA + 2 * _NTR, -np.inf)], self.J)
        ubg = -lbg
        for j in range(self.J):
            for kind in range(len(KINDS)):
                pts = self.extra[j][kind]
                off = j * _NPJ + 8 + kind * N_EXTRA
                p[off : off + N_EXTRA] = pts + [0.5] * (N_EXTRA - len(pts))
                r0 = j * rows + 3 * U_GRID + kind * N_EXTRA
                lbg[r0 : r0 + len(pts)], ubg[r0 : r0 + len(pts)] = -_BOUND, _BOUND
            for i in np.nonzero(self.track[j])[0]:
                r1 = j * rows + 3 * U_GRID + 3 * N_EXTRA + 2 * i
                lbg[r1], ubg[r1] = 0.0, 0.0
                lbg[r1 + 1], ubg[r1 + 1] = -_BOUND, _BOUND
        act, u = self.track.ravel(), x[3:]
        lbx = np.r_[lbt, np.where(act, self.box[..., 0].ravel(), u)]
        ubx = np.r_[ubt, np.where(act, self.box[..., 1].ravel(), u)]
        return {"x0": x, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}

    def drop_restrictive(self, x: np.ndarray, lam_g: np.ndarray) -> bool:
        """Switch off, for good, trackers that restrict the problem; True when any was.

        A tracker is only a speed-up: at its trust region's edge, or with a
        non-zero multiplier on its stationarity row (at a genuine interior
        extreme that multiplier vanishes), it is switched off and its point
        kept as a fixed point.
        """
        lam_scale = max(1.0, float(np.abs(lam_g).max()))
        rows = _rows_per_joint()
        restrictive = False
        for j, i in zip(*np.nonzero(self.track), strict=True):
            u_i = x[3 + j * _NTR + i]
            mu = lam_g[j * rows + 3 * U_GRID + 3 * N_EXTRA + 2 * i]
            if u_i <= self.box[j, i, 0] + 1e-9 or u_i >= self.box[j, i, 1] - 1e-9 or abs(mu) > 1e-6 * lam_scale:
                self.track[j, i] = False
                self.banned[j, i] = True
                lst = self.extra[j][self.kind_of[i]]
                if 0.0 < u_i < 1.0 and len(lst) < N_EXTRA and all(abs(u_i - e) >= 1e-13 for e in lst):
                    lst.append(float(u_i))
                restrictive = True
        return restrictive

    def add(self, j: int, kind: int, us: float, x: np.ndarray) -> bool:
        """Add ``u*`` of joint ``j`` and ``kind`` as a fixed point and a tracker; True when anything changed."""
        lst = self.extra[j][kind]
        added = False
        if not lst or min(abs(us - e) for e in lst) >= 1e-13:
            if len(lst) < N_EXTRA:
                lst.append(float(us))
            else:  # replace the nearest slot
                lst[int(np.argmin([abs(us - e) for e in lst]))] = float(us)
            added = True
        ids = self.kind_ids[kind]
        pos = x[3 + j * _NTR : 3 + (j + 1) * _NTR]
        near = [i for i in ids if self.track[j, i] and abs(pos[i] - us) < 1e-6]
        free = [i for i in ids if not self.track[j, i] and not self.banned[j, i]]
        if not near and free:
            self.track[j, free[0]] = True
            x[3 + j * _NTR + free[0]] = us
            self.box[j, free[0]] = (max(0.0, us - TRACK_BOX), min(1.0, us + TRACK_BOX))
            added = True
        return added

    def points(self) -> RefinementPoints:
        per_kind = [[e[k] for e in self.extra] for k in range(len(KINDS))]
        return RefinementPoints(per_kind[0], per_kind[1], per_kind[2], trackers=int(self.track.sum()))


def _solve_start(
    solver: Any, pbase: np.ndarray, pr: Problem353, rc: Range353, lbt: np.ndarray, ubt: np.ndarray, t_start: np.ndarray
) -> StartResult:
    """IPOPT + exact refinement from one start (see :class:`_Refinement`)."""
    ref = _Refinement(pr.J)
    x = np.concatenate([np.clip(np.asarray(t_start, float), lbt, ubt), np.full(_NTR * pr.J, 0.5)])
    iters = solves = 0
    status = "not run"
    for rnd in range(1, MAX_ROUNDS + 1):
        args = ref.bounds(pbase, x, lbt, ubt)
        r, st = ipopt_call(solver, **args)
        iters += int(st.get("iter_count", 0))
        solves += 1
        status = st.get("return_status", "unknown")
        if status not in _OK:
            return StartResult(False, status, iters, solves, x[:3], rnd)
        x = np.clip(r["x"], args["lbx"], args["ubx"])
        if ref.drop_restrictive(x, r["lam_g"]):
            continue
        t = x[:3]
        R = ratios_353(t, pr.wp, pr.vmax, pr.amax)  # (J, 2)
        over, where = range_over(rc, pr, t)  # (J, 2) each
        s = max(1.0, float(R[:, 0].max()), math.sqrt(float(R[:, 1].max())))
        if s - 1.0 <= REL_TOL and over.max() <= 0.0:
            # remove the residual exactly by the scaling law, as far as the upper bounds allow
            # (a residual <= REL_TOL passes the exact check even unscaled; scaling does not move the path)
            ts = t * min(s, float((ubt / t).min()))
            if np.all(ratios_353(ts, pr.wp, pr.vmax, pr.amax) <= 1.0 + REL_TOL):
                return StartResult(True, status, iters, solves, ts, rnd, s, ref.points())
        uv, ua = argmax_quintic(t, pr.wp)
        added = False
        for j in range(pr.J):
            wanted = [(0, uv[j], R[j, 0] > 1.0 + REL_TOL), (1, ua[j], R[j, 1] > 1.0 + REL_TOL)]
            wanted += [(2, where[j, k], over[j, k] > 0.0) for k in (0, 1)]
            for kind, us, violated in wanted:
                if violated and 0.0 < us < 1.0:
                    added |= ref.add(j, kind, float(us), x)
        if not added:
            break
    return StartResult(False, f"exact check rejects IPOPT's point ({status})", iters, solves, x[:3], rnd)


# ---------------------------------------------------------------------------
# global solve
# ---------------------------------------------------------------------------


def _problem(task: Any, joints: list[int], wp: np.ndarray, lo: float, hi: float) -> Problem353:
    return Problem353(
        joints,
        [task.joints[j].name for j in joints],
        [task.joints[j].unit for j in joints],
        wp[:, joints],
        np.asarray(task.v_max, float)[joints],
        np.asarray(task.a_max, float)[joints],
        np.array([task.joints[j].range for j in joints], dtype=float),
        lo,
        hi,
        task.source,
    )


def _pbase(pr: Problem353) -> np.ndarray:
    """The solver's parameter vector: per joint the path points, v_max, a_max, range middle and half-width."""
    pbase = np.zeros(_NPJ * pr.J)
    for j in range(pr.J):
        mid, half = 0.5 * (pr.ranges[j, 0] + pr.ranges[j, 1]), 0.5 * (pr.ranges[j, 1] - pr.ranges[j, 0])
        pbase[j * _NPJ : j * _NPJ + 8] = np.r_[pr.wp[:, j], pr.vmax[j], pr.amax[j], mid, half]
    return pbase


def _distinct(optima: list[np.ndarray], x: np.ndarray) -> bool:
    return all(np.abs(x - o).max() > DISTINCT_TOL for o in optima)


def local_optima(task: Any, joints: list[int], starts: np.ndarray) -> tuple[list[np.ndarray], int, int]:
    """IPOPT + exact refinement from each given start, without the screen (a landscape check).

    Parameters
    ----------
    task : woodctl.task.Task
        Exactly 4 path points; ``segment_time_bounds``, ``v_max``, ``a_max`` and ``range`` per joint.
    joints : list of int
        The joints of the (synchronized) problem, 0-based.
    starts : numpy.ndarray, shape (n, 3)
        Start segment times, s (clipped into the cubic lower bounds and the upper bound).

    Returns
    -------
    optima : list of numpy.ndarray, each shape (3,)
        The distinct exact-feasible optima found (segment times, s), in the order found.
    accepted, failed : int
        Starts that ended in an exact-feasible optimum, and starts that did not.
    """
    wp = check_four_points(task.waypoints, task.source)
    lo, hi = (float(x) for x in task.segment_time_bounds)
    pr = _problem(task, joints, wp, lo, hi)
    lb, _ = cubic_bounds(pr)
    solver, _ = _solver_353(pr.J)
    rc, pbase, ubx = Range353(pr.wp, pr.ranges), _pbase(pr), np.full(3, hi)
    optima: list[np.ndarray] = []
    accepted = failed = 0
    with interruptible("3-5-3 landscape (IPOPT)"):
        for t0 in np.asarray(starts, float).reshape(-1, 3):
            r = _solve_start(solver, pbase, pr, rc, lb, ubx, t0)
            if not r.ok:
                failed += 1
                continue
            accepted += 1
            if _distinct(optima, r.times):
                optima.append(r.times.copy())
    return optima, accepted, failed


def _solve_problem(pr: Problem353) -> ProblemResult:
    """Global solve (screen + multi-start + refinement) of one problem."""
    lb, why = cubic_bounds(pr)
    for seg in (0, 2):
        if lb[seg] > pr.hi:
            jl, lim = why[seg]
            d = abs(pr.wp[seg + 1, jl] - pr.wp[seg, jl])
            peak = 3.0 * d / pr.hi if lim == "v_max" else 6.0 * d / pr.hi**2
            e = LimitExcess(
                pr.joints[jl],
                pr.names[jl],
                lim,
                peak,
                float((pr.vmax if lim == "v_max" else pr.amax)[jl]),
                pr.units[jl],
            )
            raise InfeasibleError(
                f"{pr.source}: task.segment_time_bounds: upper bound {pr.hi:g} s too small: with t{seg + 1} = "
                f"{pr.hi:g} s the cubic segment's {e.describe()}; "
                + (f"it needs t{seg + 1} >= {lb[seg]:.4g} s" if math.isfinite(lb[seg]) else "no finite time meets it")
            )
    solver, setup = _solver_353(pr.J)
    rc = Range353(pr.wp, pr.ranges)
    pbase = _pbase(pr)
    ubx = np.array([pr.hi, pr.hi, pr.hi])
    starts, t_least = screen_353(pr, rc, lb, MAX_STARTS)
    if not starts:
        starts = [(t_least, np.inf)]
    # Starts run best first; a later start is skipped when its screen value (the exact total of a
    # feasible point) is not below the best optimum found: its basin would have to fall below a
    # point that is already worse than the best.
    runs: list[StartResult] = []
    best_total = np.inf
    skipped = 0
    for x0, v0 in starts:
        if runs and v0 >= best_total * (1.0 - 1e-9):
            skipped += 1
            continue
        r = _solve_start(solver, pbase, pr, rc, lb, ubx, x0)
        runs.append(r)
        if r.ok:
            best_total = min(best_total, float(r.times.sum()))
    good = sorted((r for r in runs if r.ok), key=lambda r: float(r.times.sum()))
    optima: list[tuple[np.ndarray, float]] = []
    for r in good:
        if _distinct([o[0] for o in optima], r.times):
            optima.append((r.times.copy(), float(r.times.sum())))
    if not optima:
        e = worst_excess(pr, rc, t_least)
        statuses = "; ".join(sorted({r.status for r in runs}))
        raise InfeasibleError(
            f"{pr.source}: no segment times in segment_time_bounds [{pr.lo:g}, {pr.hi:g}] s meet the limits and "
            f"ranges of joint{'s' if pr.J > 1 else ''} {', '.join(pr.names)}: at the least-violating times "
            f"{np.round(t_least, 4).tolist()} s {e.describe()} (IPOPT: {statuses})"
        )
    best = next(r for r in good if np.abs(r.times - optima[0][0]).max() <= DISTINCT_TOL)
    return ProblemResult(
        optima, best, sum(r.iterations for r in runs), sum(r.solves for r in runs), len(runs), skipped, setup
    )


def solve_353(task: Any, mode: str = "sync") -> ReferenceResult:
    """Exact optimum of the 3-5-3 segment-time problem (IPOPT + exact refinement, multi-start).

    Parameters
    ----------
    task : woodctl.task.Task
        Exactly 4 path points; ``segment_time_bounds``, ``v_max``, ``a_max`` and ``range`` per joint.
    mode : {"sync", "per-joint"}
        One time vector against every joint's limits, or one problem per
        joint (the paper's equation (31)).

    Returns
    -------
    ReferenceResult

    Raises
    ------
    TaskError
        Not exactly 4 path points.
    UsageError
        Unknown mode.
    InfeasibleError
        No start gives an exact-feasible optimum (names the joint and the limit or range end).
    Interrupted
        (exit 130) SIGINT or SIGTERM during the solve; IPOPT stops at its next iteration.
    """
    if mode not in MODES:
        raise UsageError(f"--mode: must be one of {', '.join(MODES)}, got {mode!r}")
    wp = check_four_points(task.waypoints, task.source)
    lo, hi = (float(x) for x in task.segment_time_bounds)
    t0 = time.perf_counter()
    J = wp.shape[1]
    groups = [list(range(J))] if mode == "sync" else [[j] for j in range(J)]
    probs = []
    with interruptible("3-5-3 reference (IPOPT)") as mon:  # SIGINT/SIGTERM: exit 130, nothing returned
        for k, g in enumerate(groups):
            mon.stage = "synchronized" if mode == "sync" else f"joint {k + 1}/{J}"
            probs.append(_solve_problem(_problem(task, g, wp, lo, hi)))
    setup = sum(p.setup for p in probs)
    info = {
        "starts": [p.starts for p in probs],
        "skipped_starts": [p.skipped for p in probs],
        "solves": sum(p.solves for p in probs),
        "rounds": [p.best.rounds for p in probs],
        "scale": [p.best.scale for p in probs],
        "refinement_points": [p.best.points.as_dict() for p in probs if p.best.points is not None],
        "setup_seconds": setup,
        "u_grid": U_GRID,
        "screen_divisions": SCREEN_N,
        "screen_log_points": SCREEN_LOG,
    }
    elapsed = time.perf_counter() - t0 - setup
    if mode == "sync":
        p = probs[0]
        return ReferenceResult(mode, p.times, p.total, p.optima, p.iterations, elapsed, info)
    return ReferenceResult(
        mode,
        np.stack([p.times for p in probs]),
        np.array([p.total for p in probs]),
        [p.optima for p in probs],
        sum(p.iterations for p in probs),
        elapsed,
        info,
    )
