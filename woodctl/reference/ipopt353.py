"""Exact optimum of the paper's 3-5-3 segment-time problem (CasADi/IPOPT, exact refinement, multi-start).

Minimise ``t1 + t2 + t3`` inside ``segment_time_bounds`` subject to every
joint's ``|v| <= v_max`` and ``|a| <= a_max``, per joint (the paper's
equation (31)) or synchronized.  The cubic segments give exact lower bounds;
the quintic is constrained on a grid plus exact refinement points and peak
trackers; every accepted optimum passes the exact root-based check.  The
derivation is in ``docs/reference.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import InfeasibleError, TaskError, UsageError
from ..spline import junction_states, peaks_353, quintic_normalized, real_roots_cubic
from ..methods import MODES
from ..tolerance import REL_TOL
from ._casadi import CACHE as _CACHE, IPOPT_BASE as _IPOPT_BASE, OK_STATUS as _OK, ca

__all__ = ["ReferenceResult", "solve_353", "ratios_353", "U_GRID", "SCREEN_N", "SCREEN_LOG", "MAX_STARTS"]

#: Number of fixed interior constraint points ``u_k = k/(U_GRID+1)`` on the quintic.
U_GRID = 15
#: Refinement slots per joint and per quantity (velocity, acceleration).
N_EXTRA = 6
#: Peak trackers per joint: velocity (up to 3 interior stationary points), acceleration (up to 2).
N_TRACK = (3, 2)
#: Half-width in u of a tracker's trust region (it may not jump to another stationary point).
TRACK_BOX = 0.1
#: Most IPOPT solves of one 3-5-3 start in the exact refinement loop.
MAX_ROUNDS = 24
#: Divisions of the triangular screening grid on the simplex of directions.
SCREEN_N = 40
#: Points per axis of the second screening grid, uniform in log(t1/t2), log(t3/t2).
SCREEN_LOG = 30
#: Most IPOPT starts per problem (grid-local minima of the screen, best first).
MAX_STARTS = 6
#: Two local optima are the same when their times differ by less than this (s).
DISTINCT_TOL = 1e-4
#: Bound of the ratio rows |v/v_max|, |a/a_max| in the 3-5-3 NLP: a 1e-10 margin for IPOPT's tolerance.
_BOUND = 1.0 - 1e-10


# ---------------------------------------------------------------------------
# result object
# ---------------------------------------------------------------------------

@dataclass
class ReferenceResult:
    """Exact optimum of the 3-5-3 timing problem.

    Attributes
    ----------
    mode : str
        ``"sync"`` or ``"per-joint"``.
    times : ndarray, shape (3,) for sync, (J, 3) for per-joint
        Optimal segment times, s (exact-feasible).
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
        problem), ``refinement_points`` (fixed ``u`` points added and number
        of trackers switched on, per problem), ``setup_seconds``, ``u_grid``,
        ``screen_divisions``.
    """

    mode: str
    times: np.ndarray
    totals: Any
    local_optima: list
    iterations: int
    solve_seconds: float
    info: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------
# 3-5-3: the NLP
# ---------------------------------------------------------------------------



def _quintic_sym(t: Any, q: Sequence[Any]) -> tuple[Any, ...]:
    """Normalized quintic coefficients (b1, b2, c3, c4, c5) for symbolic times and path values."""
    _, _, v0, a0, v1, a1 = junction_states(t[0], t[2], q)
    return quintic_normalized(t[1], q[1], q[2], v0, a0, v1, a1)


def _nprime(c: Sequence[Any], u: Any) -> Any:
    b1, b2, c3, c4, c5 = c
    return b1 + u * (2.0 * b2 + u * (3.0 * c3 + u * (4.0 * c4 + u * 5.0 * c5)))


def _nsecond(c: Sequence[Any], u: Any) -> Any:
    _, b2, c3, c4, c5 = c
    return 2.0 * b2 + u * (6.0 * c3 + u * (12.0 * c4 + u * 20.0 * c5))


def _solver_353(J: int) -> tuple[Any, float]:
    """Cached IPOPT solver for ``J`` joints; returns (solver, setup seconds of this call).

    Decision variables ``x = [t1, t2, t3, then per joint N_TRACK[0] velocity
    and N_TRACK[1] acceleration peak trackers u]``.  A tracker, when active
    (free in [0, 1], its stationarity row fixed to 0 and its ratio row bounded),
    sits at a stationary point of the joint's quintic velocity (second
    derivative of ``n`` zero) or acceleration (third derivative zero), so the
    constraint there is on the exact local peak as the times move; there are
    as many trackers as such stationary points can exist (3 and 2).  Inactive
    trackers are fixed (``lbx = ubx``) and their rows are free.  Constraint
    rows, per joint: ``2*U_GRID`` grid ratios (v, a alternating), ``N_EXTRA``
    velocity and ``N_EXTRA`` acceleration ratios at parametric points, then
    two rows (stationarity, ratio) per tracker, velocity trackers first.
    """
    key = ("353", J, U_GRID, N_EXTRA, N_TRACK)
    if key in _CACHE:
        return _CACHE[key], 0.0
    t0 = time.perf_counter()
    ntr = sum(N_TRACK)
    x = ca.SX.sym("x", 3 + ntr * J)
    t = x[:3]
    # parameters: per joint q0..q3, v_max, a_max, N_EXTRA velocity u's, N_EXTRA acceleration u's
    npj = 6 + 2 * N_EXTRA
    p = ca.SX.sym("p", npj * J)
    ugrid = np.arange(1, U_GRID + 1) / (U_GRID + 1)
    g = []
    for j in range(J):
        pj = p[j * npj:(j + 1) * npj]
        c = _quintic_sym(t, [pj[0], pj[1], pj[2], pj[3]])
        vs = pj[4] * t[1]
        as_ = pj[5] * t[1] * t[1]
        for u in ugrid:
            g.append(_nprime(c, float(u)) / vs)
            g.append(_nsecond(c, float(u)) / as_)
        for k in range(N_EXTRA):
            g.append(_nprime(c, pj[6 + k]) / vs)
        for k in range(N_EXTRA):
            g.append(_nsecond(c, pj[6 + N_EXTRA + k]) / as_)
        _, _, c3, c4, c5 = c
        xs = x[3 + j * ntr:3 + (j + 1) * ntr]
        for i in range(N_TRACK[0]):
            g.append(_nsecond(c, xs[i]) / as_)
            g.append(_nprime(c, xs[i]) / vs)
        for i in range(N_TRACK[0], ntr):
            g.append((6.0 * c3 + xs[i] * (24.0 * c4 + xs[i] * 60.0 * c5)) / as_)
            g.append(_nsecond(c, xs[i]) / as_)
    nlp = {"x": x, "p": p, "f": t[0] + t[1] + t[2], "g": ca.vertcat(*g)}
    opts = dict(_IPOPT_BASE)
    opts.update({"ipopt.tol": 1e-11, "ipopt.max_iter": 200})
    solver = ca.nlpsol("woodctl_353", "ipopt", nlp, opts)
    _CACHE[key] = solver
    return solver, time.perf_counter() - t0


def _check_353_inputs(task: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    wp = np.asarray(task.waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[0] != 4:
        raise TaskError(f"{task.source}: task.waypoints: the 3-5-3 spline needs exactly 4 path points, "
                        f"got {wp.shape[0]}")
    lo, hi = (float(x) for x in task.segment_time_bounds)
    return wp, np.asarray(task.v_max, float), np.asarray(task.a_max, float), lo, hi


def _cubic_bounds(wp: np.ndarray, vmax: np.ndarray, amax: np.ndarray, lo: float) -> tuple[np.ndarray, list]:
    """Exact lower bounds on (t1, t2, t3) from the cubic segments, and the (joint, limit) that sets each."""
    lb = np.array([lo, lo, lo])
    why: list = [None, None, None]
    for seg, (a, b) in ((0, (0, 1)), (2, (2, 3))):
        d = np.abs(wp[b] - wp[a])
        for j in range(wp.shape[1]):
            for name, val in (("v_max", 3.0 * d[j] / vmax[j]), ("a_max", math.sqrt(6.0 * d[j] / amax[j]))):
                if val > lb[seg]:
                    lb[seg] = val
                    why[seg] = (j, name)
    return lb, why


def ratios_353(times: np.ndarray, wp: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> np.ndarray:
    """Exact peak ratios ``(v/v_max, a/a_max)``, shape (..., J, 2)."""
    pk = peaks_353(times, wp)
    return pk / np.stack([vmax, amax], axis=-1)


def _argmax_quintic(times: np.ndarray, wp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalized locations ``u`` in [0, 1] of the quintic's |v| and |a| maxima, each shape (J,)."""
    t = np.asarray(times, dtype=float)
    c = _quintic_sym(t, [wp[0], wp[1], wp[2], wp[3]])
    b1, b2, c3, c4, c5 = (np.asarray(x, dtype=float) for x in c)
    r = np.clip(real_roots_cubic(20.0 * c5, 12.0 * c4, 6.0 * c3, 2.0 * b2), 0.0, 1.0)
    r = np.concatenate([r, np.zeros(r.shape[:-1] + (1,)), np.ones(r.shape[:-1] + (1,))], axis=-1)
    vals = np.abs(_nprime([x[..., None] for x in (b1, b2, c3, c4, c5)], r))
    uv = np.take_along_axis(r, vals.argmax(-1)[..., None], -1)[..., 0]
    # acceleration: roots of n''' = 6 c3 + 24 c4 u + 60 c5 u^2
    cand = []
    for j in range(b1.size):
        rr = np.roots([60.0 * c5[j], 24.0 * c4[j], 6.0 * c3[j]]) if (c5[j] or c4[j]) else np.array([])
        rr = rr[np.abs(rr.imag) < 1e-12].real if rr.size else rr
        cand.append(np.concatenate([np.clip(rr, 0.0, 1.0), [0.0, 1.0]]))
    ua = np.array([c_[np.argmax(np.abs(_nsecond([b1[j], b2[j], c3[j], c4[j], c5[j]], c_)))]
                   for j, c_ in enumerate(cand)])
    return uv, ua


def _screen_grids(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """The screening directions (N, 3) and their grid neighbours (N, 8), -1 where none.

    Two deterministic grids: the triangular grid of :data:`SCREEN_N` divisions
    on the simplex (6 neighbours), and a ``SCREEN_LOG x SCREEN_LOG`` grid that
    is uniform in ``log(t1/t2)`` and ``log(t3/t2)`` over the ratios the box
    allows (``[lo/hi, hi/lo]``, capped at 1/50..50; 8 neighbours).  The second
    grid covers thin valleys with one short segment, which the first misses.
    """
    key = ("screen", SCREEN_N, SCREEN_LOG, lo, hi)
    if key in _CACHE:
        return _CACHE[key]
    n = SCREEN_N
    i, k = np.meshgrid(np.arange(1, n), np.arange(1, n), indexing="ij")
    m = i + k < n
    ii, kk = i[m], k[m]
    D1 = np.stack([ii, kk, n - ii - kk], axis=-1) / n
    idx = -np.ones((n + 2, n + 2), dtype=int)
    idx[ii, kk] = np.arange(ii.size)
    nb1 = np.full((ii.size, 8), -1)
    for c, (di, dk) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1), (1, -1), (-1, 1))):
        nb1[:, c] = idx[np.clip(ii + di, 0, n + 1), np.clip(kk + dk, 0, n + 1)]
    L = SCREEN_LOG
    rmax = min(hi / lo, 50.0)
    r = np.geomspace(1.0 / rmax, rmax, L)
    a, b = np.meshgrid(np.arange(L), np.arange(L), indexing="ij")
    a, b = a.ravel(), b.ravel()
    D2 = np.stack([r[a], np.ones(a.size), r[b]], axis=-1)
    D2 /= D2.sum(-1, keepdims=True)
    nb2 = np.full((a.size, 8), -1)
    c = 0
    for da in (-1, 0, 1):
        for db in (-1, 0, 1):
            if da == 0 and db == 0:
                continue
            na, nb_ = a + da, b + db
            ok = (na >= 0) & (na < L) & (nb_ >= 0) & (nb_ < L)
            nb2[:, c] = np.where(ok, ii.size + na * L + nb_, -1)
            c += 1
    out = (np.vstack([D1, D2]), np.vstack([nb1, nb2]))
    _CACHE[key] = out
    return out


def _local_minima(val: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """Indices of grid-local minima of finite ``val`` (ties broken by index), best first."""
    padded = np.r_[val, np.inf]
    nv = padded[nb]                                                        # nb = -1 -> inf
    me = np.arange(val.size)[:, None]
    is_min = np.isfinite(val) & np.all((val[:, None] < nv) | ((val[:, None] == nv) & (nb > me)), axis=1)
    order = np.nonzero(is_min)[0]
    return order[np.argsort(val[order], kind="stable")]


def _screen_353(wp, vmax, amax, lo, hi, lb):
    """Exact screen over directions.

    Returns
    -------
    starts : list of (times (3,), value)
        Up to :data:`MAX_STARTS` grid-local minima, best first; ``value`` is
        the exact total of that feasible point (``inf`` when no grid point is
        feasible: then the starts are the least-violating grid-local minima,
        every direction as slow as the box allows).
    fallback : ndarray (3,)
        The best feasible grid point, or the least-violating one.
    """
    D, nb = _screen_grids(lo, hi)
    R = ratios_353(D, wp, vmax, amax)                                     # (N, J, 2)
    sigma = np.maximum(R[..., 0], np.sqrt(R[..., 1])).max(-1)              # scale making d feasible
    total = np.maximum(sigma, (lb / D).max(-1))                            # then the lower bounds
    ok = total * D.max(-1) <= hi * (1.0 + 1e-12)
    if ok.any():
        val = np.where(ok, total, np.inf)
        pts = D * val[:, None]
        vals = val
    else:
        pts = np.clip(D * (hi / D.max(-1))[:, None], lb, hi)
        Rb = ratios_353(pts, wp, vmax, amax)
        val = np.maximum(Rb[..., 0], np.sqrt(Rb[..., 1])).max(-1)          # least violation
        vals = np.full(val.size, np.inf)
    starts: list[tuple[np.ndarray, float]] = []
    for q in _local_minima(val, nb):
        if all(np.abs(pts[q] - s_[0]).max() > 1e-3 * pts[q].sum() for s_ in starts):
            starts.append((pts[q], float(vals[q])))
        if len(starts) == MAX_STARTS:
            break
    return starts, pts[int(np.argmin(val))]


def _solve_start(solver, pvec_base, J, wp, vmax, amax, lbt, ubt, t_start):
    """IPOPT + exact refinement from one start.  Returns a dict (``ok`` says whether accepted).

    Round 1 uses the fixed grid only.  Where the exact peak of a joint's
    quintic exceeds its limit, the maximiser ``u*`` is added as a fixed
    constraint point (valid wherever the optimum moves) and, unless an
    active tracker of that joint and quantity already sits there, a free
    tracker is switched on at ``u*``.  At a converged tracker the trajectory's
    derivative in ``u`` vanishes, so the point is a KKT point of the problem
    with a fixed point there: tracking changes how fast the refinement
    converges, not what it converges to.
    """
    npj = 6 + 2 * N_EXTRA
    ntr = sum(N_TRACK)
    rows = 2 * U_GRID + 2 * N_EXTRA + 2 * ntr
    extra = [[[], []] for _ in range(J)]          # fixed points per joint: [velocity u's, acceleration u's]
    track = np.zeros((J, ntr), dtype=bool)        # active trackers per joint (velocity ones first)
    banned = np.zeros((J, ntr), dtype=bool)       # trackers switched off for restricting the problem
    box = np.tile(np.array([0.0, 1.0]), (J, ntr, 1))  # trust region of each tracker in u
    kinds = [range(0, N_TRACK[0]), range(N_TRACK[0], ntr)]
    x = np.concatenate([np.clip(np.asarray(t_start, float), lbt, ubt), np.full(ntr * J, 0.5)])
    iters = solves = 0
    status = "not run"
    for rnd in range(1, MAX_ROUNDS + 1):
        p = pvec_base.copy()
        lbg = np.tile(np.r_[-np.full(2 * U_GRID, _BOUND), np.full(2 * N_EXTRA + 2 * ntr, -np.inf)], J)
        ubg = -lbg
        for j in range(J):
            for kind in (0, 1):
                pts = extra[j][kind]
                off = j * npj + 6 + kind * N_EXTRA
                p[off:off + N_EXTRA] = pts + [0.5] * (N_EXTRA - len(pts))
                r0 = j * rows + 2 * U_GRID + kind * N_EXTRA
                lbg[r0:r0 + len(pts)], ubg[r0:r0 + len(pts)] = -_BOUND, _BOUND
            for i in np.nonzero(track[j])[0]:
                r1 = j * rows + 2 * U_GRID + 2 * N_EXTRA + 2 * i
                lbg[r1], ubg[r1] = 0.0, 0.0
                lbg[r1 + 1], ubg[r1 + 1] = -_BOUND, _BOUND
        u = x[3:]
        act = track.ravel()
        lbx = np.r_[lbt, np.where(act, box[..., 0].ravel(), u)]
        ubx = np.r_[ubt, np.where(act, box[..., 1].ravel(), u)]
        r = solver(x0=x, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        st = solver.stats()
        iters += int(st.get("iter_count", 0))
        solves += 1
        status = st.get("return_status", "unknown")
        if status not in _OK:
            return {"ok": False, "status": status, "iters": iters, "solves": solves, "x": x[:3], "rounds": rnd}
        x = np.clip(np.asarray(r["x"], float).ravel(), lbx, ubx)
        t = x[:3]
        # A tracker is only a speed-up: if it restricts the problem (its u at the edge of its trust
        # region, or a non-zero multiplier on its stationarity row: at a genuine interior peak that
        # multiplier vanishes), switch it off for good, keep its point as a fixed point, re-solve.
        lam_g = np.asarray(r["lam_g"], float).ravel()
        lam_scale = max(1.0, float(np.abs(lam_g).max()))
        restrictive = False
        for j, i in zip(*np.nonzero(track)):
            u_i = x[3 + j * ntr + i]
            mu = lam_g[j * rows + 2 * U_GRID + 2 * N_EXTRA + 2 * i]
            if u_i <= box[j, i, 0] + 1e-9 or u_i >= box[j, i, 1] - 1e-9 or abs(mu) > 1e-6 * lam_scale:
                track[j, i] = False
                banned[j, i] = True
                kind = 0 if i < N_TRACK[0] else 1
                lst = extra[j][kind]
                if 0.0 < u_i < 1.0 and len(lst) < N_EXTRA and all(abs(u_i - e) >= 1e-13 for e in lst):
                    lst.append(float(u_i))
                restrictive = True
        if restrictive:
            continue
        R = ratios_353(t, wp, vmax, amax)                                  # (J, 2)
        s = max(1.0, float(R[:, 0].max()), math.sqrt(float(R[:, 1].max())))
        if s - 1.0 <= REL_TOL:
            # remove the residual exactly by the scaling law, as far as the upper bounds allow
            # (a residual <= REL_TOL passes the exact check even unscaled)
            ts = t * min(s, float((ubt / t).min()))
            R2 = ratios_353(ts, wp, vmax, amax)
            if np.all(R2 <= 1.0 + REL_TOL):
                return {"ok": True, "status": status, "iters": iters, "solves": solves, "x": ts,
                        "rounds": rnd, "scale": s, "ratios": R2,
                        "points": {"velocity": [e[0] for e in extra], "acceleration": [e[1] for e in extra],
                                   "trackers": int(track.sum())}}
        uv, ua = _argmax_quintic(t, wp)
        added = False
        for j in range(J):
            for kind, us in ((0, uv[j]), (1, ua[j])):
                if R[j, kind] <= 1.0 + REL_TOL or not 0.0 < us < 1.0:
                    continue
                lst = extra[j][kind]
                new_point = not lst or min(abs(us - e) for e in lst) >= 1e-13
                if new_point:
                    if len(lst) < N_EXTRA:
                        lst.append(float(us))
                    else:             # replace the nearest slot
                        lst[int(np.argmin([abs(us - e) for e in lst]))] = float(us)
                    added = True
                ids = list(kinds[kind])
                pos = x[3 + j * ntr:3 + (j + 1) * ntr]
                near = [i for i in ids if track[j, i] and abs(pos[i] - us) < 1e-6]
                free = [i for i in ids if not track[j, i] and not banned[j, i]]
                if not near and free:
                    track[j, free[0]] = True
                    x[3 + j * ntr + free[0]] = us
                    box[j, free[0]] = (max(0.0, us - TRACK_BOX), min(1.0, us + TRACK_BOX))
                    added = True
        if not added:
            break
    return {"ok": False, "status": f"exact check rejects IPOPT's point ({status})", "iters": iters,
            "solves": solves, "x": x[:3], "rounds": rnd}


def _solve_problem(joint_idx: list[int], task: Any, wp, vmax, amax, lo, hi) -> dict[str, Any]:
    """Global solve (screen + multi-start + refinement) for the joints in ``joint_idx``."""
    names = [task.joints[j].name for j in joint_idx]
    W, V, A = wp[:, joint_idx], vmax[joint_idx], amax[joint_idx]
    J = len(joint_idx)
    lb, why = _cubic_bounds(W, V, A, lo)
    for seg in (0, 2):
        if lb[seg] > hi:
            jl, lim = why[seg]
            j = joint_idx[jl]
            raise InfeasibleError(
                f"{task.source}: task.segment_time_bounds: upper bound {hi:g} s too small: joint {j + 1} "
                f"({task.joints[j].name}) {lim}={vmax[j] if lim == 'v_max' else amax[j]:g} needs "
                f"t{seg + 1} >= {lb[seg]:.4g} s in its cubic segment")
    solver, setup = _solver_353(J)
    npj = 6 + 2 * N_EXTRA
    pbase = np.zeros(npj * J)
    for j in range(J):
        pbase[j * npj:j * npj + 4] = W[:, j]
        pbase[j * npj + 4] = V[j]
        pbase[j * npj + 5] = A[j]
    ubx = np.array([hi, hi, hi])
    starts, t_least = _screen_353(W, V, A, lo, hi, lb)
    if not starts:
        starts = [(t_least, np.inf)]
    # Starts run best first; a later start is skipped when its screen value (the exact total of a
    # feasible point) is not below the best optimum found: its basin would have to fall below a
    # point that is already worse than the best.
    runs = []
    best_total = np.inf
    skipped = 0
    for x0, v0 in starts:
        if runs and v0 >= best_total * (1.0 - 1e-9):
            skipped += 1
            continue
        r = _solve_start(solver, pbase, J, W, V, A, lb, ubx, x0)
        runs.append(r)
        if r["ok"]:
            best_total = min(best_total, float(r["x"].sum()))
    iters = sum(r["iters"] for r in runs)
    solves = sum(r["solves"] for r in runs)
    good = sorted((r for r in runs if r["ok"]), key=lambda r: float(r["x"].sum()))
    optima: list[tuple[np.ndarray, float]] = []
    for r in good:
        if all(np.abs(r["x"] - o[0]).max() > DISTINCT_TOL for o in optima):
            optima.append((r["x"].copy(), float(r["x"].sum())))
    if not optima:
        R = ratios_353(t_least, W, V, A)
        eff = np.stack([R[:, 0], np.sqrt(R[:, 1])], -1)
        jl, k = np.unravel_index(int(np.argmax(eff)), eff.shape)
        j = joint_idx[jl]
        lim = ("v_max", "a_max")[k]
        statuses = sorted({r["status"] for r in runs})
        raise InfeasibleError(
            f"{task.source}: no segment times in segment_time_bounds [{lo:g}, {hi:g}] s meet the limits "
            f"of joint{'s' if J > 1 else ''} {', '.join(names)}: at the least-violating times "
            f"{np.round(t_least, 4).tolist()} s joint {j + 1} ({task.joints[j].name}) reaches "
            f"{R[jl, k]:.4g} x {lim}={(vmax if k == 0 else amax)[j]:g} (IPOPT: {'; '.join(statuses)})")
    best = next(r for r in good if np.abs(r["x"] - optima[0][0]).max() <= DISTINCT_TOL)
    return {"times": optima[0][0], "total": optima[0][1], "optima": optima, "iters": iters, "solves": solves,
            "starts": len(runs), "skipped": skipped, "rounds": best["rounds"], "scale": best["scale"],
            "points": best["points"], "setup": setup}


def solve_353(task: Any, mode: str = "sync") -> ReferenceResult:
    """Exact optimum of the 3-5-3 segment-time problem (IPOPT + exact refinement, multi-start).

    Parameters
    ----------
    task : woodctl.task.Task
        Exactly 4 path points; ``segment_time_bounds``, ``v_max``, ``a_max`` per joint.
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
        No start gives an exact-feasible optimum (names the binding joint and limit).
    """
    if mode not in MODES:
        raise UsageError(f"--mode: must be one of {', '.join(MODES)}, got {mode!r}")
    wp, vmax, amax, lo, hi = _check_353_inputs(task)
    t0 = time.perf_counter()
    J = wp.shape[1]
    if mode == "sync":
        probs = [_solve_problem(list(range(J)), task, wp, vmax, amax, lo, hi)]
    else:
        probs = [_solve_problem([j], task, wp, vmax, amax, lo, hi) for j in range(J)]
    setup = sum(p["setup"] for p in probs)
    elapsed = time.perf_counter() - t0 - setup
    info = {
        "starts": [p["starts"] for p in probs],
        "skipped_starts": [p["skipped"] for p in probs],
        "solves": sum(p["solves"] for p in probs),
        "rounds": [p["rounds"] for p in probs],
        "scale": [p["scale"] for p in probs],
        "refinement_points": [p["points"] for p in probs],
        "setup_seconds": setup,
        "u_grid": U_GRID,
        "screen_divisions": SCREEN_N,
        "screen_log_points": SCREEN_LOG,
    }
    if mode == "sync":
        p = probs[0]
        return ReferenceResult(mode, p["times"], p["total"], p["optima"], p["iters"], elapsed, info)
    return ReferenceResult(mode, np.stack([p["times"] for p in probs]), np.array([p["total"] for p in probs]),
                           [p["optima"] for p in probs], sum(p["iters"] for p in probs), elapsed, info)
