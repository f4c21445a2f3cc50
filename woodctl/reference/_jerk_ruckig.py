"""Ruckig segments through the path points, converted exactly into piecewise cubics, travel range repaired.

Each segment is Ruckig's time-synchronized profile between the chosen path-point states; its
pieces are the union of all joints' phase switching times, each joint's cubic is propagated from
the exact start state with its phase's constant jerk, and the residual at the segment's end
(Ruckig's own precision, about 1e-8) is removed by the minimum-norm jerk correction onto the next
path point's state (linear in the jerks for fixed piece lengths).  Ruckig ignores travel ranges:
a segment that leaves one is repaired by moving that joint's states at the segment's ends toward
rest, and so is one that exceeds a limit inside a phase (Ruckig checks its phase boundaries).
Derivation: ``docs/reference.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..base.tolerance import RANGE_TOL
from ..errors import InfeasibleError, UsageError
from ..spline import PiecewisePolynomial, poly_min_max
from ._jerk_states import Otg, finite_times, in_domain, initial_states, refine_states, spline_states

__all__ = ["propagate", "correct_onto", "ruckig_pieces", "ruckig_plan", "ruckig_solve", "REPAIR_FACTORS", "MIN_PIECE"]

#: Factors applied to a joint's states at both ends of a segment that leaves the range, in turn (0 = rest).
REPAIR_FACTORS = (0.999, 0.99, 0.9, 0.5, 0.0)
#: A segment whose exact peak exceeds a limit by more than this share is repaired like a range excess
#: (less is left to the final time scaling).
LIMIT_REPAIR = 1e-7
#: Phases shorter than this are merged into their neighbour (the end correction absorbs them), s.
MIN_PIECE = 1e-10


def propagate(start: tuple, jerk: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact node states.  start = (q0, v0, a0) each (J,), jerk (J, N), h (N,) -> q, v, a each (J, N+1).

    ``x[n+1] = x[n] + h_n (...)`` in Horner form, summed in that order (``cumsum`` from the start value),
    so each node is the previous piece's polynomial evaluated at its end.
    """
    q0, v0, a0 = (np.asarray(x, float).reshape(-1, 1) for x in start)
    a = np.cumsum(np.hstack([a0 + 0.0 * jerk[:, :1], h * jerk]), axis=1)
    v = np.cumsum(np.hstack([v0 + 0.0 * jerk[:, :1], h * (a[:, :-1] + h * jerk / 2.0)]), axis=1)
    q = np.cumsum(np.hstack([q0 + 0.0 * jerk[:, :1], h * (v[:, :-1] + h * (a[:, :-1] / 2.0 + h * jerk / 6.0))]), axis=1)
    return q, v, a


def correct_onto(
    start: tuple, jerk: np.ndarray, h: np.ndarray, ends: np.ndarray, target: np.ndarray, full: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-norm jerk correction so that the propagated positions at nodes ``ends`` and (``full``) the
    final velocity and acceleration equal ``target`` (J, len(ends) [+ 2]); returns jerk, q, v, a.

    The node states are linear in the jerks for fixed piece lengths ``h``, so two least-squares
    steps leave only rounding.
    """
    zq, zv, za = propagate((np.zeros(h.size),) * 3, np.eye(h.size), h)
    M = np.vstack([zq[:, ends].T] + ([zv[:, -1], za[:, -1]] if full else []))
    jerk = jerk.copy()
    for _ in range(2):
        q, v, a = propagate(start, jerk, h)
        now = np.hstack([q[:, ends]] + ([v[:, -1:], a[:, -1:]] if full else []))
        jerk += np.linalg.lstsq(M, (target - now).T, rcond=None)[0].T
    q, v, a = propagate(start, jerk, h)
    return jerk, q, v, a


def ruckig_pieces(trajectory: Any, J: int) -> tuple[np.ndarray, np.ndarray]:
    """Piece lengths (n,) and jerks (J, n) of a synchronized Ruckig trajectory of one section.

    Per joint the phases are the brake phases (if any) and the 7 profile phases, then constant
    acceleration up to the common duration (as Ruckig continues a shorter profile).  The pieces are
    the union of all joints' switching times, phases shorter than :data:`MIN_PIECE` merged.
    """
    T = trajectory.duration
    cums, jerks = [], []
    for p in trajectory.profiles[0]:
        t, j = list(p.t), list(p.j)
        if p.brake.duration > 0:
            t, j = list(p.brake.t) + t, list(p.brake.j) + j
        t.append(max(T - sum(t), 0.0))
        j.append(0.0)
        cums.append(np.cumsum(t))
        jerks.append(np.asarray(j, float))
    b = np.unique(np.concatenate([[0.0, T]] + [c[c < T] for c in cums]))
    keep = np.concatenate([[True], np.diff(b) > MIN_PIECE])
    b = b[keep]
    b[-1] = T
    if b.size < 2 or b[-1] - b[-2] <= MIN_PIECE / 2:
        b = np.delete(b, -2) if b.size > 2 else np.array([0.0, T])
    while b.size < 4:  # at least 3 pieces: the end correction has 3 rows
        k = int(np.argmax(np.diff(b)))
        b = np.insert(b, k + 1, 0.5 * (b[k] + b[k + 1]))
    mid = 0.5 * (b[:-1] + b[1:])
    jerk = np.stack([jerks[d][np.minimum(np.searchsorted(cums[d], mid), len(jerks[d]) - 1)] for d in range(J)])
    return np.diff(b), jerk


def _build(wp: np.ndarray, V: np.ndarray, A: np.ndarray, otg: Otg) -> tuple[list, list, np.ndarray]:
    """All segments from the states: per segment piece lengths and coefficients (J, n, 4); durations (S,)."""
    S, J = wp.shape[0] - 1, wp.shape[1]
    state = (wp[0].copy(), np.zeros(J), np.zeros(J))
    hs, Cs, T = [], [], np.empty(S)
    for s in range(S):
        T[s] = otg.sync(wp[s], V[s], A[s], wp[s + 1], V[s + 1], A[s + 1], in_range=False)
        if not np.isfinite(T[s]):
            raise InfeasibleError(f"jerk planner: Ruckig found no segment between path points {s + 1} and {s + 2}")
        h, jerk = ruckig_pieces(otg.trajectory, J)
        target = np.c_[wp[s + 1], V[s + 1], A[s + 1]]
        jerk, q, v, a = correct_onto(state, jerk, h, np.array([h.size]), target)
        q[:, -1] = wp[s + 1]  # the last rounding (<= 1e-15) at the path point
        hs.append(h)
        Cs.append(np.stack([q[:, :-1], v[:, :-1], a[:, :-1] / 2.0, jerk / 6.0], axis=-1))
        state = (q[:, -1], v[:, -1], a[:, -1])
    return hs, Cs, T


def _excess(hs: list, Cs: list, lim: np.ndarray) -> list[tuple[int, int, str]]:
    """Segments that leave a range or exceed ``v_max``, ``a_max``, ``j_max`` by more than the final
    time scaling may remove (:data:`LIMIT_REPAIR`), exactly: (segment, joint, description)."""
    sizes = [h.size for h in hs]
    C = np.concatenate(Cs, axis=1)
    h = np.concatenate(hs)
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    lo, hi = poly_min_max(C, np.broadcast_to(h, C.shape[:2]))
    lo, hi = np.minimum.reduceat(lo, first, axis=1), np.maximum.reduceat(hi, first, axis=1)  # (J, S)
    peaks = (
        np.maximum.reduceat(PiecewisePolynomial(np.concatenate([[0.0], np.cumsum(h)]), C).piece_peaks(3), first, axis=1)
        / lim[:3].T[:, None, :]
    )  # (J, S, 3)
    tol = RANGE_TOL * np.maximum(1.0, lim[4] - lim[3])
    out = []
    for j, s in zip(*np.nonzero(lo < (lim[3] - tol)[:, None]), strict=True):
        out.append((int(s), int(j), f"leaves its range bound {lim[3, j]:g} by {lim[3, j] - lo[j, s]:.3g}"))
    for j, s in zip(*np.nonzero(hi > (lim[4] + tol)[:, None]), strict=True):
        out.append((int(s), int(j), f"leaves its range bound {lim[4, j]:g} by {hi[j, s] - lim[4, j]:.3g}"))
    for j, s, k in zip(*np.nonzero(peaks > 1.0 + LIMIT_REPAIR), strict=True):
        out.append((int(s), int(j), f"exceeds {('v_max', 'a_max', 'j_max')[k]} by a factor {peaks[j, s, k]:.6g}"))
    return out


def ruckig_plan(
    wp: np.ndarray, V: np.ndarray, A: np.ndarray, otg: Otg, lim: np.ndarray, names: list[str], source: str
) -> dict[str, Any]:
    """Exact piecewise cubics through the path points from the states ``V``, ``A`` (P, J), range repaired.

    Returns ``breaks`` (M+1,), ``coeffs`` (J, M, 4), ``waypoint_times`` (P,), ``T`` (S,) and
    ``repairs`` (the (segment, joint) pairs whose states were moved toward rest).  The states are
    changed in place by a repair.

    Raises
    ------
    InfeasibleError
        A segment leaves a joint's range (or exceeds a limit) even with that joint at rest at both ends.
    """
    P = wp.shape[0]
    V0, A0 = V.copy(), A.copy()
    level: dict[tuple[int, int], int] = {}
    repairs = []
    while True:
        hs, Cs, T = _build(wp, V, A, otg)
        bad = _excess(hs, Cs, lim)
        if not bad:
            break
        for s, j, what in {(s, j): (s, j, w) for s, j, w in bad}.values():
            k = level.get((s, j), 0)
            if k >= len(REPAIR_FACTORS):
                raise InfeasibleError(
                    f"{source}: jerk planner: joint {j + 1} ({names[j]}) {what} between path "
                    f"points {s + 1} and {s + 2}, even at rest at both"
                )
            level[(s, j)] = k + 1
            repairs.append((s, j))
            for p in (s, s + 1):
                if 0 < p < P - 1:
                    V[p, j] = V0[p, j] * REPAIR_FACTORS[k]
                    A[p, j] = A0[p, j] * REPAIR_FACTORS[k]
    breaks = np.concatenate([[0.0], np.cumsum(np.concatenate(hs))])
    wpt = breaks[np.concatenate([[0], np.cumsum([h.size for h in hs])])]
    return {"breaks": breaks, "coeffs": np.concatenate(Cs, axis=1), "waypoint_times": wpt, "T": T, "repairs": repairs}


def _domain(otg: Otg, V: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States (P, J) projected into every joint's state domain, rest at both ends (copies)."""
    V, A = np.array(V, float), np.array(A, float)
    V[[0, -1]] = A[[0, -1]] = 0.0
    for j in range(otg.J):
        V[:, j], A[:, j] = in_domain(np.c_[V[:, j], A[:, j]], otg.vmax[j], otg.amax[j], otg.jmax[j]).T
    return V, A


def _warm_states(wp: np.ndarray, otg: Otg, warm_start: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """Path-point states from a warm start: a plan's (sampled at its path-point times) or, for segment
    durations, the clamped cubic spline's; projected into the state domain."""
    if warm_start is None:
        return None
    if hasattr(warm_start, "pp"):
        if warm_start.waypoints.shape != wp.shape or np.abs(warm_start.waypoints - wp).max() > 1e-9:
            raise UsageError("warm_start: the plan passes other path points than the task")
        t = np.asarray(warm_start.waypoint_times, float)
        V, A = warm_start.pp(t, 1), warm_start.pp(t, 2)
    else:
        Tw = np.asarray(warm_start, float).ravel()
        if Tw.size != wp.shape[0] - 1 or not np.all(np.isfinite(Tw)) or np.any(Tw <= 0):
            raise UsageError(
                f"warm_start: must be a Plan or {wp.shape[0] - 1} positive segment durations, got {warm_start!r}"
            )
        V, A = spline_states(wp, Tw, otg)
    return _domain(otg, V, A)


def ruckig_solve(
    task: Any,
    wp: np.ndarray,
    lim: np.ndarray,
    warm_start: Any,
    mon: Any,
    extra: list | tuple = (),
    fixed_point: bool = True,
) -> dict[str, Any]:
    """States (initial fixed point or warm start, then refined), Ruckig segments, range repair.

    ``extra`` holds more starts ``(name, V, A)`` (states (P, J) or None), ``fixed_point`` whether the
    spline/Ruckig fixed point is one; every start is refined and the best is kept.

    Returns the :func:`ruckig_plan` result (unscaled) and statistics: ``initial_total``,
    ``initial_totals``, ``refined_total`` (Ruckig's synchronized totals, s, per start and of the best),
    ``history`` (per start, the total after each level),
    ``point_moves``, ``joint_moves``, ``ruckig_calls``, ``calls_per_point``, ``warm_start``.
    """
    otg = Otg(lim[0], lim[1], lim[2], lim[3], lim[4])
    starts = [("spline/Ruckig fixed point",) + initial_states(wp, otg)[:2]] if fixed_point else []
    starts += [(n,) + _domain(otg, v, a) for n, v, a in extra if v is not None]
    warm = _warm_states(wp, otg, warm_start)
    if warm is not None:
        starts.insert(0, ("warm start",) + warm)
    best: tuple | None = None
    initial, history = [], []
    k = 0
    while k < len(starts):
        name, V, A = starts[k]
        k += 1
        V, A = V.copy(), A.copy()
        T = finite_times(wp, otg, V, A)
        if np.all(np.isfinite(T)):
            initial.append(float(T.sum()))
            stats = refine_states(wp, otg, V, A, T, mon)
            history.append(stats["history"])
            if best is None or T.sum() < best[0]:
                best = (float(T.sum()), name, V, A, stats)
        if best is None and k == len(starts) and not fixed_point:
            # no start with finite times (each leaves a range somewhere): the fixed point, which begins
            # at rest at every point (finite: rest to rest between two in-range points stays in range)
            starts.append(("spline/Ruckig fixed point",) + initial_states(wp, otg)[:2])
            fixed_point = True
    assert best is not None  # the fixed point's times are finite
    _, name, V, A, stats = best
    stats["history"] = history
    mon.check()
    out = ruckig_plan(wp, V, A, otg, lim, [j.name for j in task.joints], task.source)
    out.update(
        initial_totals=initial,
        refined_total=best[0],
        warm_start=name,
        ruckig_calls=otg.calls,
        calls_per_point=otg.calls / wp.shape[0],
        **stats,
    )
    out["T"] = out["T"].tolist()
    out["repairs"] = [list(r) for r in out["repairs"]]
    return out
