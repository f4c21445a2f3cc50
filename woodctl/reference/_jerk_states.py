"""Path-point states (velocity and acceleration of every joint) for Ruckig segments, linear in the points.

The motion time is ``sum_s T_s(x_s, x_{s+1})``: ``T_s`` is Ruckig's time-synchronized, time-optimal
jerk-limited duration between the states at path points ``s`` and ``s+1``.  The states start from a
fixed point of "cubic-spline states at the current segment times, then Ruckig's times", then are
refined in sweeps of two exact-objective moves on a shrinking grid: per path point, the best
states of all joints at once (each joint's trade-off between its incoming and outgoing segment,
combined exactly over the joints), and per joint, its states at all path points at once (dynamic
programming along the chain).  A move is kept only when Ruckig's synchronized times improve.
Method and measurements: ``docs/reference.md``, ``docs/results.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import ruckig

__all__ = [
    "Otg",
    "spline_states",
    "finite_times",
    "initial_states",
    "refine_states",
    "in_domain",
    "LEVELS",
    "R0",
    "MARGIN",
]

#: Grid levels of the refinement (the step halves from level to level) and the first step (of v_max, a_max).
LEVELS = 4
R0 = 0.05
#: Point moves on a 5x5 grid per joint before this level, 3x3 from it on.
FINE_GRID_FROM = 2
#: Joint moves from this level on (0: every level; the coarse levels only need point moves).
JOINT_MOVES_FROM = 3
#: A joint move gives a joint candidates next to the segments where its own duration is at least this share of T_s.
NEAR = 0.9
#: Scalings toward rest tried for a start segment that leaves the range (0 = rest).
FIX_FACTORS = (0.9, 0.75, 0.5, 0.25, 0.0)
#: The fix's grid of one joint's states (offsets in v_max, a_max) and how many of its best it keeps.
_FIX_GRID = np.array([(dv, da) for dv in (-0.4, -0.2, -0.1, 0, 0.1, 0.2, 0.4) for da in (-0.5, -0.25, 0, 0.25, 0.5)])
FIX_KEEP = 4
#: States are kept this fraction inside ``|a| <= a_max``, ``|v| + a^2 / (2 j_max) <= v_max``.
MARGIN = 1e-9
#: Segments are kept this fraction of the range's width inside it (more than Ruckig's position precision, 1e-8).
RANGE_MARGIN = 1e-7
_GRID5 = np.array([(dv, da) for dv in (-2, -1, 0, 1, 2) for da in (-2, -1, 0, 1, 2)], float)
_GRID3 = np.array([(dv, da) for dv in (-1, 0, 1) for da in (-1, 0, 1)], float)


class Otg:
    """Ruckig for one task: one synchronized instance over all joints and one per joint.

    A motion that leaves the travel range ``[lo, hi]`` (shrunk by :data:`RANGE_MARGIN` of its width)
    or ``|v| <= v_max`` inside a phase (see :func:`_inside`) counts as infinitely long.  ``calls`` counts the Ruckig
    calculations (both kinds).
    """

    def __init__(self, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        self.J = J = len(vmax)
        self.vmax, self.amax, self.jmax = (np.asarray(x, float) for x in (vmax, amax, jmax))
        w = np.asarray(hi, float) - np.asarray(lo, float)
        self.lo, self.hi = np.asarray(lo, float) + RANGE_MARGIN * w, np.asarray(hi, float) - RANGE_MARGIN * w
        self.calls = 0
        self.out_of_range: list[int] = []  # joints that left the range or v_max in the last sync()
        self._one = []
        for j in range(J):
            inp = ruckig.InputParameter(1)
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = [vmax[j]], [amax[j]], [jmax[j]]
            self._one.append((ruckig.Ruckig(1), inp, ruckig.Trajectory(1)))
        self._otg, self._inp, self.trajectory = ruckig.Ruckig(J), ruckig.InputParameter(J), ruckig.Trajectory(J)
        self._inp.max_velocity, self._inp.max_acceleration, self._inp.max_jerk = self.vmax, self.amax, self.jmax

    def one(self, j: int, p0: float, v0: float, a0: float, p1: float, v1: float, a1: float) -> float:
        """Time-optimal duration of joint ``j`` alone between two states, s (inf where Ruckig fails or its
        position extrema leave the range; a guide for the moves, whose results :meth:`sync` checks)."""
        otg, inp, tr = self._one[j]
        self.calls += 1
        inp.current_position, inp.current_velocity, inp.current_acceleration = [p0], [v0], [a0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [p1], [v1], [a1]
        try:
            otg.calculate(inp, tr)
        except ruckig.RuckigError:
            return np.inf
        b = tr.position_extrema[0]  # guidance only: sync() decides exactly
        return tr.duration if self.lo[j] <= b.min and b.max <= self.hi[j] else np.inf

    def sync(
        self,
        p0: np.ndarray,
        v0: np.ndarray,
        a0: np.ndarray,
        p1: np.ndarray,
        v1: np.ndarray,
        a1: np.ndarray,
        in_range: bool = True,
    ) -> float:
        """Time-synchronized duration over all joints, s (inf where Ruckig fails, or with ``in_range`` where
        the motion leaves the range); ``trajectory`` holds it."""
        inp = self._inp
        self.calls += 1
        inp.current_position, inp.current_velocity, inp.current_acceleration = p0, v0, a0
        inp.target_position, inp.target_velocity, inp.target_acceleration = p1, v1, a1
        try:
            self._otg.calculate(inp, self.trajectory)
        except ruckig.RuckigError:
            return np.inf
        if not in_range:
            return self.trajectory.duration
        self.out_of_range = [
            j
            for j, (b, p, lo, hi, vm) in enumerate(
                zip(
                    self.trajectory.position_extrema,
                    self.trajectory.profiles[0],
                    self.lo,
                    self.hi,
                    self.vmax,
                    strict=True,
                )
            )
            if b.min < lo or b.max > hi or not _inside(p, lo, hi, vm)
        ]
        return np.inf if self.out_of_range else self.trajectory.duration

    def times(self, wp: np.ndarray, V: np.ndarray, A: np.ndarray, segs: Any = None) -> np.ndarray:
        """Synchronized durations of the segments ``segs`` (default all), shape (len(segs),)."""
        segs = range(wp.shape[0] - 1) if segs is None else segs
        return np.array([self.sync(wp[s], V[s], A[s], wp[s + 1], V[s + 1], A[s + 1]) for s in segs])


def _inside(p: Any, lo: float, hi: float, vmax: float) -> bool:
    """Whether one joint's Ruckig profile stays in ``[lo, hi]`` and ``|v| <= v_max`` inside its phases.

    Ruckig checks the velocity only at phase boundaries and its ``position_extrema`` looks for turns
    only in phases with nonzero jerk (ruckig 0.19; misses of 1 % of v_max and 0.13 m seen): a
    velocity peak lies where the acceleration changes sign inside a jerk phase (0, 2, 4, 6), at
    ``v - a^2 / (2 j)``; a turn where the velocity changes sign inside a zero-jerk phase (1, 3, 5),
    at ``p - v^2 / (2 a)``.
    """
    v, a = p.v, p.a
    for k in (0, 2, 4, 6):
        if a[k] * a[k + 1] < 0.0 and abs(v[k] - a[k] * a[k] / (2.0 * p.j[k])) > vmax:
            return False
    for k in (1, 3, 5):
        if v[k] * v[k + 1] < 0.0:
            x = p.p[k] - v[k] * v[k] / (2.0 * a[k])
            if x < lo or x > hi:
                return False
    return True


def in_domain(c: np.ndarray, vmax: float, amax: float, jmax: float) -> np.ndarray:
    """Candidate states ``c`` (n, 2) = (v, a) projected into the joint's state domain (a copy).

    The domain ``|a| <= a_max``, ``|v| + a^2 / (2 j_max) <= v_max`` (shrunk by :data:`MARGIN`) holds the
    states from which a jerk-limited motion can go on, and into which one can arrive, without
    leaving ``|v| <= v_max``.
    """
    c = c.copy()
    c[:, 1] = np.clip(c[:, 1], -amax * (1 - MARGIN), amax * (1 - MARGIN))
    lim = np.maximum(vmax * (1 - MARGIN) - c[:, 1] ** 2 / (2.0 * jmax), 0.0)
    c[:, 0] = np.clip(c[:, 0], -lim, lim)
    return c


def spline_states(wp: np.ndarray, T: np.ndarray, otg: Otg) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations at the path points of the clamped cubic spline with durations ``T``."""
    from scipy.interpolate import CubicSpline

    t = np.concatenate([[0.0], np.cumsum(T)])
    cs = CubicSpline(t, wp, bc_type="clamped")
    V, A = cs(t, 1), cs(t, 2)
    V[[0, -1]] = A[[0, -1]] = 0.0
    for j in range(otg.J):
        V[:, j], A[:, j] = in_domain(np.c_[V[:, j], A[:, j]], otg.vmax[j], otg.amax[j], otg.jmax[j]).T
    return V, A


def finite_times(wp: np.ndarray, otg: Otg, V: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Ruckig's durations (S,) after fixing every segment without a finite in-range one (in place).

    The interior path points at the ends of such segments get candidate states: the current ones,
    and the offending joints' (all joints' where Ruckig found no profile) or all joints' states
    scaled toward rest by each of :data:`FIX_FACTORS`; dynamic programming along the chain picks the
    combination with the shortest total (every other point keeps its states).  While some segment
    stays infinite the neighbouring points get candidates too: in the end every segment can be at
    rest at both ends (factor 0), which is finite (rest to rest between two in-range points stays in
    range), so this ends with finite times unless Ruckig fails (the callers then drop this start).
    """
    P = wp.shape[0]
    T = otg.times(wp, V, A)
    free = np.zeros(P, bool)
    joints: list[set[int]] = [set() for _ in range(P)]
    for _ in range(P):  # at most P rounds (every point free); infinite durations left mean Ruckig failed
        if np.all(np.isfinite(T)):
            break
        for s in np.flatnonzero(~np.isfinite(T)):
            otg.sync(wp[s], V[s], A[s], wp[s + 1], V[s + 1], A[s + 1])
            bad = otg.out_of_range or list(range(otg.J))
            for p in (s, s + 1):
                joints[p].update(bad)
                if free[p]:  # already free and still infinite: free the neighbours too
                    for n in (p - 1, p + 1):
                        if 0 <= n < P:
                            free[n] = True
                            joints[n].update(range(otg.J))
                free[p] = True
        free[[0, -1]] = False  # rest at both ends, fixed
        cands = [_fix_candidates(otg, wp, V, A, p, sorted(joints[p])) if free[p] else [(V[p], A[p])] for p in range(P)]
        T = _chain_dp(wp, otg, V, A, T, cands)
    return T


def _fix_candidates(
    otg: Otg, wp: np.ndarray, V: np.ndarray, A: np.ndarray, p: int, joints: list[int]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """States of point ``p`` for the fix: the current ones; ``joints`` and all joints scaled toward rest by
    each of :data:`FIX_FACTORS`; and per joint of ``joints``, the :data:`FIX_KEEP` states of the grid
    :data:`_FIX_GRID` (offsets of v_max, a_max) with the shortest own incoming plus outgoing duration
    (1-DOF Ruckig, neighbours as they are; scaling v and a together can leave a state that no short
    motion joins to the next point)."""
    v, a = V[p].copy(), A[p].copy()
    out = [(v, a)]
    for f in FIX_FACTORS:
        for js in (joints, slice(None)):
            v2, a2 = v.copy(), a.copy()
            v2[js] *= f
            a2[js] *= f
            out.append((v2, a2))
    for j in joints:
        vm, am, jm = otg.vmax[j], otg.amax[j], otg.jmax[j]
        c = in_domain(np.c_[v[j] + _FIX_GRID[:, 0] * vm, a[j] + _FIX_GRID[:, 1] * am], vm, am, jm)
        cost = np.array(
            [
                otg.one(j, wp[p - 1, j], V[p - 1, j], A[p - 1, j], wp[p, j], cv, ca)
                + otg.one(j, wp[p, j], cv, ca, wp[p + 1, j], V[p + 1, j], A[p + 1, j])
                for cv, ca in c
            ]
        )
        for k in np.argsort(cost)[:FIX_KEEP]:
            if np.isfinite(cost[k]):
                v2, a2 = v.copy(), a.copy()
                v2[j], a2[j] = c[k]
                out.append((v2, a2))
    return out


def _chain_dp(wp: np.ndarray, otg: Otg, V: np.ndarray, A: np.ndarray, T: np.ndarray, cands: list) -> np.ndarray:
    """The states from ``cands`` (per point a list of (v, a)) with the shortest synchronized total, set in
    ``V``, ``A`` (in place); returns the durations (S,) (a segment between two single candidates keeps ``T``)."""
    P = wp.shape[0]
    cost = np.zeros(1)
    back, seg = [], []
    for s in range(P - 1):
        c0, c1 = cands[s], cands[s + 1]
        if len(c0) == len(c1) == 1:
            M = np.array([[T[s]]])
        else:
            M = np.array([[otg.sync(wp[s], x0[0], x0[1], wp[s + 1], x1[0], x1[1]) for x1 in c1] for x0 in c0])
        tot = cost[:, None] + M
        back.append(np.argmin(tot, axis=0))
        cost = tot.min(axis=0)
        seg.append(M)
    idx = [0]
    for s in range(P - 2, -1, -1):
        idx.append(int(back[s][idx[-1]]))
    idx.reverse()
    for p in range(P):
        V[p], A[p] = cands[p][idx[p]]
    return np.array([seg[s][idx[s], idx[s + 1]] for s in range(P - 1)])


def initial_states(wp: np.ndarray, otg: Otg, iterations: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States from the spline/Ruckig fixed point: returns V, A (P, J) and Ruckig's durations T (S,).

    From rest at every point, repeatedly: the clamped cubic spline through the points with the
    current durations gives the states, Ruckig gives new durations, the durations move half way.
    The best iterate is returned (rest at every point if none is better).
    """
    V = np.zeros_like(wp)
    A = np.zeros_like(wp)
    T = otg.times(wp, V, A)
    best = (float(T.sum()), V, A, T)
    for _ in range(iterations):
        Vn, An = spline_states(wp, T, otg)
        Tn = finite_times(wp, otg, Vn, An)
        if not np.all(np.isfinite(Tn)):
            break
        if Tn.sum() < best[0]:
            best = (float(Tn.sum()), Vn, An, Tn)
        T = 0.5 * (T + Tn)
    return best[1].copy(), best[2].copy(), best[3].copy()


def _point_move(
    otg: Otg, wp: np.ndarray, V: np.ndarray, A: np.ndarray, T: np.ndarray, s: int, r: float, grid: np.ndarray
) -> bool:
    """Best states at interior point ``s`` on a grid per joint (offsets ``grid`` (n, 2) in steps ``r`` of
    the limits), neighbours fixed.

    Per joint and candidate, its own durations ``g`` (incoming) and ``h`` (outgoing segment); for
    every incoming duration ``A`` the outgoing one is ``B(A) = max_j min {h_j : g_j <= A}``; the
    three best ``A + B(A)`` are tried with Ruckig's synchronized times (which can be longer:
    a joint may be unable to take exactly the common duration).  Returns whether it improved.
    """
    J = otg.J
    G, H, C = [], [], []
    for j in range(J):
        c = in_domain(
            np.c_[V[s, j] + grid[:, 0] * r * otg.vmax[j], A[s, j] + grid[:, 1] * r * otg.amax[j]],
            otg.vmax[j],
            otg.amax[j],
            otg.jmax[j],
        )
        p0, v0, a0, p, p1, v1, a1 = (
            wp[s - 1, j],
            V[s - 1, j],
            A[s - 1, j],
            wp[s, j],
            wp[s + 1, j],
            V[s + 1, j],
            A[s + 1, j],
        )
        G.append(np.array([otg.one(j, p0, v0, a0, p, cv, ca) for cv, ca in c]))
        H.append(np.array([otg.one(j, p, cv, ca, p1, v1, a1) for cv, ca in c]))
        C.append(c)
    cur = T[s - 1] + T[s]
    cand = np.unique(np.concatenate(G))
    cand = cand[np.isfinite(cand) & (cand >= max(g.min() for g in G))]
    B = np.full(cand.size, -np.inf)
    for g, h in zip(G, H, strict=True):
        B = np.maximum(B, np.where(g[None, :] <= cand[:, None], h[None, :], np.inf).min(axis=1))
    total = cand + B
    for k in np.argsort(total)[:3]:
        if not total[k] < cur - 1e-12:
            break
        for rule in range(2):
            v, a = V[s].copy(), A[s].copy()
            for j in range(J):
                ok = np.flatnonzero((G[j] <= cand[k]) & (H[j] <= B[k]))
                if rule == 0:  # the nearest admissible state (the current one if it is)
                    key = np.abs(C[j][ok, 0] - V[s, j]) / otg.vmax[j] + np.abs(C[j][ok, 1] - A[s, j]) / otg.amax[j]
                else:  # the slowest admissible: its own times nearest to A, B
                    key = (cand[k] - G[j][ok]) + (B[k] - H[j][ok])
                v[j], a[j] = C[j][ok[np.argmin(key)]]
            t1 = otg.sync(wp[s - 1], V[s - 1], A[s - 1], wp[s], v, a)
            t2 = otg.sync(wp[s], v, a, wp[s + 1], V[s + 1], A[s + 1])
            if t1 + t2 < cur - 1e-12:
                V[s], A[s], T[s - 1], T[s] = v, a, t1, t2
                return True
    return False


def _joint_move(otg: Otg, wp: np.ndarray, V: np.ndarray, A: np.ndarray, T: np.ndarray, j: int, r: float) -> bool:
    """Best states of joint ``j`` at all path points at once (3x3 grid, step ``r``), the other joints fixed.

    Dynamic programming along the chain; a segment costs ``max(joint j's own duration, the other
    joints' longest)``.  Only path points next to a segment where joint ``j`` is the slowest get
    candidates (elsewhere its state stays).  Kept when Ruckig's synchronized total improves.
    """
    P, J = wp.shape
    own = np.array(
        [otg.one(j, wp[s, j], V[s, j], A[s, j], wp[s + 1, j], V[s + 1, j], A[s + 1, j]) for s in range(P - 1)]
    )
    binding = own >= T * NEAR
    if not binding.any():
        return False
    other = np.array(
        [
            max(
                (
                    otg.one(k, wp[s, k], V[s, k], A[s, k], wp[s + 1, k], V[s + 1, k], A[s + 1, k])
                    for k in range(J)
                    if k != j
                ),
                default=0.0,
            )
            if binding[s]
            else 0.0
            for s in range(P - 1)
        ]
    )
    cands = []
    for s in range(P):
        if 0 < s < P - 1 and (binding[s - 1] or binding[s]):
            c = np.c_[V[s, j] + _GRID3[:, 0] * r * otg.vmax[j], A[s, j] + _GRID3[:, 1] * r * otg.amax[j]]
            cands.append(in_domain(c, otg.vmax[j], otg.amax[j], otg.jmax[j]))
        else:
            cands.append(np.array([[V[s, j], A[s, j]]]))
    cost = np.zeros(1)
    back = []
    for s in range(P - 1):
        c0, c1 = cands[s], cands[s + 1]
        if not binding[s]:
            M = np.full((len(c0), len(c1)), T[s])  # joint j far from the slowest here: T_s stays
        else:
            M = np.array(
                [
                    [max(otg.one(j, wp[s, j], x0[0], x0[1], wp[s + 1, j], x1[0], x1[1]), other[s]) for x1 in c1]
                    for x0 in c0
                ]
            )
        tot = cost[:, None] + M
        back.append(np.argmin(tot, axis=0))
        cost = tot.min(axis=0)
    idx = [0]
    for s in range(P - 2, -1, -1):
        idx.append(int(back[s][idx[-1]]))
    idx.reverse()
    V2, A2 = V.copy(), A.copy()
    for s in range(1, P - 1):
        V2[s, j], A2[s, j] = cands[s][idx[s]]
    changed = np.flatnonzero((V2[:, j] != V[:, j]) | (A2[:, j] != A[:, j]))
    if changed.size == 0:
        return False
    segs = sorted({s for p in changed for s in (p - 1, p) if 0 <= s < P - 1})
    Tn = otg.times(wp, V2, A2, segs)
    if np.all(np.isfinite(Tn)) and Tn.sum() < T[segs].sum() - 1e-12:
        V[:, j], A[:, j] = V2[:, j], A2[:, j]
        T[segs] = Tn
        return True
    return False


def refine_states(
    wp: np.ndarray,
    otg: Otg,
    V: np.ndarray,
    A: np.ndarray,
    T: np.ndarray,
    mon: Any,
    levels: int | None = None,
    r0: float | None = None,
) -> dict[str, Any]:
    """Refine the states in place (``V``, ``A`` (P, J), durations ``T`` (S,)); returns statistics.

    Per level (grid step ``r0 / 2**level`` of the limits): one sweep of point moves (forward on even
    levels, backward on odd ones), then one joint move per joint.  ``mon`` (a
    :class:`._casadi.SolveMonitor`) is checked at every point, and shows progress.
    """
    P = wp.shape[0]
    levels = LEVELS if levels is None else levels
    r0 = R0 if r0 is None else r0
    history = [float(T.sum())]
    moves = [0, 0]
    for level in range(levels):
        r = r0 / 2**level
        order = range(1, P - 1) if level % 2 == 0 else range(P - 2, 0, -1)
        for s in order:
            mon.check()
            moves[0] += _point_move(otg, wp, V, A, T, s, r, _GRID5 if level < FINE_GRID_FROM else _GRID3)
            mon.step(f"states, level {level + 1}/{levels}, point {s + 1}/{P}", float(T.sum()))
        for j in range(otg.J if level >= JOINT_MOVES_FROM else 0):
            mon.check()
            moves[1] += _joint_move(otg, wp, V, A, T, j, r)
        history.append(float(T.sum()))
    return {"history": history, "point_moves": moves[0], "joint_moves": moves[1]}
