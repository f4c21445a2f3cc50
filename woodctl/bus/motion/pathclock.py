"""Path clock: the executor's path time tau(t), its rate r = dtau/dt, and the ramp rule.

Feed hold, resume, feed override (0 <= r <= 1.2) and the path-synchronous stop all change
only r; the setpoint of a cycle is the plan at tau (:class:`PathSampler`), so the path is
the plan's own polynomial path at every rate.  r is C1 in time (r'' piecewise constant per
cycle).  Each cycle :meth:`PathClock.step` takes the most aggressive candidate rate change
whose cycle *and* whose braking fallback are certified, for every joint, against v_max,
a_max and a jerk limit by exact per-cell bounds of the plan's derivatives (polynomial
roots, computed once at construction); when none is, it continues the fallback certified
in an earlier cycle.  The continuous-time bounds imply the same bounds for the first,
second and third differences of the sampled setpoints.  Derivation, guarantees and limits
of the rule: docs/pathclock.md.

numpy is used at construction only; the per-cycle step is plain-float Python.
"""

from __future__ import annotations

import bisect
import copy
import math
from array import array
from collections.abc import Sequence

import numpy as np

from ...base.tolerance import REL_TOL
from ...errors import LimitExcess, TaskError, UsageError, VerificationError
from ...spline import poly_min_max

__all__ = ["DEFAULT_JERK_PER_ACC", "MAX_OVERRIDE", "RAMP_JERK_FLOOR", "STATES", "PathClock", "PathSampler"]

#: Largest feed override.
MAX_OVERRIDE = 1.2
#: Jerk limit of a joint whose task gives none: this many times a_max per second (a_max reached from 0 in 0.1 s).
DEFAULT_JERK_PER_ACC = 10.0
#: Jerk kept free for ramps above the plan's own exact jerk peak, times a_max per second; the jerk limit used
#: is raised to ``plan peak + RAMP_JERK_FLOOR * a_max`` where the task's j_max leaves less (reported).
RAMP_JERK_FLOOR = 2.0
#: Largest |dr/dt| of a ramp, times the largest a_max / (plan's velocity peak) over the joints.
RATE_ACC_CAP = 4.0
#: Rate of the descent to r = 1 in the fallback from r > 1, times the smallest a_max / velocity peak.
DESCENT_RATE = 0.5
#: At most this many cells of exact bounds over the plan.
MAX_CELLS = 4096
#: Stop bound: simulated from this many starts, worst case times (1 + STOP_MARGIN) plus STOP_MARGIN_CYCLES cycles.
STOP_GRID = 32
STOP_MARGIN = 0.25
STOP_MARGIN_CYCLES = 10
#: States reported by :attr:`PathClock.state`.
STATES = ("running", "ramping", "held", "stopping", "stopped", "done")

_EPS = 1e-12
_INT32_MAX = 2**31 - 1
_RUN, _HOLD, _STOP = 0, 1, 2


def _shift(c: np.ndarray, s0: np.ndarray) -> np.ndarray:
    """Ascending coefficients ``c[..., S, K]`` of ``p(s0 + x)`` (Taylor shift by ``s0[S]``)."""
    K = c.shape[-1]
    i = np.arange(K)
    binom = np.array([[math.comb(a, b) for b in range(K)] for a in range(K)], dtype=float)
    expo = np.clip(i[:, None] - i[None, :], 0, None)
    mat = np.where(i[:, None] >= i[None, :], binom * s0[:, None, None] ** expo, 0.0)  # (S, K_from, K_to)
    return np.einsum("...si,sik->...sk", c, mat)


def _cell_bounds(pp, b0: float, width: float, n: int) -> np.ndarray:
    """Exact min/max of q', q'', q''' per cell and joint, shape (n, J, 6), the minima negated.

    Column order ``(-min q', max q', -min q'', max q'', -min q''', max q''')``; a cell is the
    closed interval ``[b0 + c w, b0 + (c+1) w]`` (the last one ends at the plan's end).
    """
    br = pp.breaks
    edges = b0 + width * np.arange(n + 1)
    edges[-1] = br[-1]
    pts = np.union1d(edges, br)
    lo, hi = pts[:-1], pts[1:]
    keep = hi > lo
    lo, hi = lo[keep], hi[keep]
    mid = 0.5 * (lo + hi)
    m = np.clip(np.searchsorted(br, mid, side="right") - 1, 0, br.size - 2)
    cell = np.clip(((mid - b0) / width).astype(int), 0, n - 1)
    shifted = _shift(pp.coeffs[:, m, :], lo - br[m])  # (J, S, K)
    J, S = shifted.shape[:2]
    out = np.zeros((J, S, 6))
    c = shifted
    for nu in range(3):
        c = c[..., 1:] * np.arange(1, c.shape[-1]) if c.shape[-1] > 1 else np.zeros((J, S, 1))
        mn, mx = poly_min_max(c, np.broadcast_to(hi - lo, (J, S)))
        out[:, :, 2 * nu] = -mn
        out[:, :, 2 * nu + 1] = mx
    red = np.full((n, J, 6), -np.inf)
    np.maximum.at(red, cell, out.transpose(1, 0, 2))  # every cell holds a sub-interval
    return red


def _sparse(table: np.ndarray) -> list[array]:
    """Range-maximum sparse table over the cells of ``table`` (n, J, 6): level l covers 2**l cells."""
    levels = [table.reshape(table.shape[0], -1)]
    while 2 ** len(levels) <= table.shape[0]:
        prev, h = levels[-1], 2 ** (len(levels) - 1)
        levels.append(np.maximum(prev[:-h], prev[h:]))
    return [array("d", lv.ravel().tobytes()) for lv in levels]


class PathClock:
    """Path time and rate of a plan streamed at a fixed cycle, with the ramp rule.

    Parameters
    ----------
    plan : Plan
        Its polynomial ``pp`` (breaks in s, J joints) must meet ``limits`` exactly (v, a).
    cycle_s : float
        Cycle period dt, s.
    limits : sequence of JointLimits, optional
        The machine's limits (``Plan.limits_for(task)``); default the plan's own.
    override : float
        Requested rate at the start, 0 <= override <= max_override; the clock starts at
        ``min(override, 1)`` (the plan is at rest at tau = 0) and ramps up from there.
    max_override : float
        Largest rate :meth:`set_override` accepts (1 <= max_override <= 2).
    stop_bound : bool
        Compute :attr:`stop_bound_s` now (a few hundred ms: simulated stops); without it the first
        use of :attr:`stop_bound_s` computes it, never :meth:`stop` (which must stay cheap).

    Attributes
    ----------
    tau : float
        Path time of the latest step, s (0 before the first).
    rate, rate_dot : float
        r (1) and dr/dt (1/s) at ``tau``.
    limits : tuple of JointLimits, length J
        The limits the clock holds (v_max, a_max; j_max when given).
    jerk_limits : tuple of float, length J
        Jerk limit each joint is held to (the task's j_max, or the default, raised where the
        plan's own jerk leaves no room for a ramp; see ``jerk_raised``).
    limited : bool
        The latest step was below the preferred ramp (the rate is capped by the limits).
    """

    def __init__(
        self,
        plan,
        cycle_s: float,
        limits: Sequence | None = None,
        override: float = 1.0,
        max_override: float = MAX_OVERRIDE,
        stop_bound: bool = True,
    ):
        if not (isinstance(cycle_s, (int, float)) and math.isfinite(cycle_s) and cycle_s > 0):
            raise UsageError(f"cycle: must be a finite number > 0 s, got {cycle_s!r}")
        if not (isinstance(max_override, (int, float)) and 1.0 <= max_override <= 2.0):
            raise UsageError(f"max_override: must be in [1, 2], got {max_override!r}")
        self.max_override = float(max_override)
        self._check_override(override, "--override")
        pp = plan.pp
        joints = tuple(plan.joints if limits is None else limits)
        if len(joints) != pp.n_joints:
            raise TaskError(f"limits: {len(joints)} joints, plan has {pp.n_joints}")
        pk = pp.peaks(3)
        excess = [
            LimitExcess(i, jt.name, nm, float(pk[i, k]), float(lim), jt.unit)
            for i, jt in enumerate(joints)
            for k, (nm, lim) in enumerate((("v_max", jt.v_max), ("a_max", jt.a_max)))
            if not pk[i, k] <= lim * (1.0 + REL_TOL)
        ]
        if excess:
            raise VerificationError(
                "path clock: the plan exceeds its limits at rate 1: " + "; ".join(e.describe() for e in excess),
                tuple(excess),
            )
        v = np.array([j.v_max for j in joints], float)
        a = np.array([j.a_max for j in joints], float)
        jb = np.array([DEFAULT_JERK_PER_ACC * j.a_max if j.j_max is None else j.j_max for j in joints], float)
        jl = np.maximum(jb, pk[:, 2] + RAMP_JERK_FLOOR * a)
        self.limits = joints
        self.jerk_limits = tuple(float(x) for x in jl)
        self.jerk_raised = tuple(bool(x) for x in jl > jb)
        self.peaks = pk
        moving = pk[:, 0] > 0
        with np.errstate(divide="ignore"):
            wb = np.where(moving, (jl - pk[:, 2]) / (2.0 * np.where(moving, pk[:, 0], 1.0)), np.inf)
            ratio = np.where(moving, a / np.where(moving, pk[:, 0], 1.0), np.inf)
        finite = ratio[np.isfinite(ratio)]
        ref = float(finite.min()) if finite.size else 1.0
        #: braking jerk of the rate in the fallback, 1/s^3; the candidates may use up to 4 times that
        self.brake_jerk = float(min(wb.min(), 1e4 * max(ref, 1.0)))
        self.rate_acc_cap = float(RATE_ACC_CAP * (finite.max() if finite.size else 1.0))
        self.descent_rate = float(DESCENT_RATE * ref)
        self._v = [float(x) * (1.0 + REL_TOL) for x in v]
        self._a = [float(x) * (1.0 + REL_TOL) for x in a]
        self._j = [float(x) * (1.0 + REL_TOL) for x in jl]
        self.dt = float(cycle_s)
        #: how many candidate rates were certified (bench/bench_pathclock.py reads it)
        self.certifications = 0
        self.t0 = float(pp.breaks[0])
        self.t_end = float(pp.breaks[-1])
        n = max(1, min(MAX_CELLS, math.ceil((self.t_end - self.t0) / (self.max_override * self.dt))))
        self.cell_width = (self.t_end - self.t0) / n
        self._n = n
        self._inv_w = 1.0 / self.cell_width
        self._J = pp.n_joints
        self._M = 6 * self._J
        self._levels = _sparse(_cell_bounds(pp, self.t0, self.cell_width, n))
        self.tau = self.t0
        self.rate = min(float(override), 1.0)
        self.rate_dot = 0.0
        self.limited = False
        self._frac = 1.0
        self._tight = False
        self.cycles = 0
        self._override = float(override)
        self._mode = _RUN
        self._goal = float(override)
        self._stop_cycle: int | None = None
        self._stopped_cycle: int | None = None
        self._stop_bound: float | None = None
        if stop_bound:
            self._stop_bound = self.stop_bound_s

    # ------------------------------------------------------------------ commands
    def _check_override(self, r: float, what: str) -> None:
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 <= r <= self.max_override:
            raise UsageError(f"{what}: must be a number in [0, {self.max_override:g}], got {r!r}")

    def hold(self) -> bool:
        """Decelerate along the path to standstill (r -> 0); False after a stop or at the end."""
        if self._mode == _STOP or self.done:
            return False
        self._mode, self._goal = _HOLD, 0.0
        return True

    def resume(self) -> bool:
        """After :meth:`hold`: ramp back to the override from the held tau; False when not held."""
        if self._mode != _HOLD or self.done:
            return False
        self._mode, self._goal = _RUN, self._override
        return True

    def set_override(self, r: float) -> None:
        """Requested rate (feed override) ``0 <= r <= max_override``; applies now unless held or stopping.

        Raises
        ------
        UsageError
            (exit 2) ``r`` outside the range.
        """
        self._check_override(r, "override")
        self._override = float(r)
        if self._mode == _RUN:
            self._goal = float(r)

    def stop(self) -> float | None:
        """Path-synchronous stop (r -> 0 as fast as the limits allow, then stay).

        Returns the stop bound (s) when it was computed (see ``stop_bound``), else None; never computes it.
        """
        if self._mode != _STOP:
            self._mode, self._goal = _STOP, 0.0
            self._stop_cycle = self.cycles
            if self.done:
                self._stopped_cycle = self.cycles
        return self._stop_bound

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        """tau reached the plan's end."""
        return self.tau >= self.t_end

    @property
    def override(self) -> float:
        """The requested override (what :meth:`resume` returns to)."""
        return self._override

    @property
    def state(self) -> str:
        """One of :data:`STATES`."""
        if self.done:
            return "done"
        still = self.rate == 0.0 and self.rate_dot == 0.0
        if self._mode == _STOP:
            return "stopped" if still else "stopping"
        if self._mode == _HOLD and still:
            return "held"
        return "running" if self.rate == self._goal and self.rate_dot == 0.0 else "ramping"

    @property
    def stop_duration_s(self) -> float | None:
        """Time from :meth:`stop` to standstill (or the plan's end) once reached, s; else None."""
        if self._stop_cycle is None or self._stopped_cycle is None:
            return None
        return (self._stopped_cycle - self._stop_cycle) * self.dt

    # ------------------------------------------------------------------ the cycle
    def step(self) -> float:
        """Advance one cycle; returns the new tau (s), the path time of the next setpoint."""
        if self.tau >= self.t_end:
            return self.tau
        r, u, goal, dt = self.rate, self.rate_dot, self._goal, self.dt
        if u == 0.0 and r == goal and r <= 1.0:
            u0 = 0.0  # steady at r <= 1: the plan scaled by r is within its limits
            self.limited = False
        else:
            u0 = self._choose(r, u, goal)
        tau = self.tau + dt * r + dt * dt * (2.0 * u + u0) / 6.0
        r1 = r + 0.5 * dt * (u + u0)
        if abs(r1 - goal) <= _EPS and abs(u0) <= _EPS:
            r1, u0 = goal, 0.0  # landed (rounding only)
        self.rate = r1 if r1 > 0.0 else 0.0
        self.rate_dot = u0
        self.cycles += 1
        tau = min(tau, self.t_end)
        self.tau = tau
        if (
            self._mode == _STOP
            and self._stopped_cycle is None
            and (tau >= self.t_end or (self.rate == 0.0 and u0 == 0.0))
        ):
            self._stopped_cycle = self.cycles
        return tau

    def _preferred(self, r: float, u: float, goal: float, wmax: float) -> float:
        """dr/dt at the end of this cycle on the S-curve to ``goal`` (slew ``wmax``, braking jerk ``brake_jerk``)."""
        dt, wb = self.dt, self.brake_jerk
        d = goal - r - 0.5 * dt * u
        land = d / dt  # two-step deadbeat landing: this cycle to land, the next to u = 0
        if abs(land) <= wb * dt and abs(land - u) <= wmax * dt:
            return land
        s = wb * (math.sqrt(0.25 * dt * dt + 2.0 * abs(d) / wb) - 0.5 * dt)
        u0 = s if d > 0.0 else -s
        lo, hi = u - wmax * dt, u + wmax * dt
        u0 = lo if u0 < lo else (hi if u0 > hi else u0)
        cap = self.rate_acc_cap
        return -cap if u0 < -cap else (cap if u0 > cap else u0)

    def _fallback(self, r: float, u: float) -> float:
        """The fallback's dr/dt after this cycle: brake dr/dt to 0 at ``brake_jerk``, then descend to r = 1 if above."""
        dt, wb = self.dt, self.brake_jerk
        if u > 0.0:
            return u - wb * dt if u > wb * dt else 0.0
        if r > 1.0 + _EPS:
            u0 = min(self._preferred(r, u, 1.0, wb), 0.0)
            ud = self.descent_rate
            return u0 if u0 >= -ud else min(-ud, u + wb * dt)
        if u < 0.0:
            return u + wb * dt if u < -wb * dt else 0.0
        return 0.0

    def _choose(self, r: float, u: float, goal: float) -> float:
        """The candidate between the fallback and the preferred dr/dt, as far toward the preferred as certified.

        The preferred value; else fractions of the way to it from the current dr/dt (from the
        fallback's when both lie on the same side of it), ``f`` twice the one accepted last cycle (at
        most 1/2): ``f``, then ``f/8`` and, when that passes, ``f/2``; after a cycle where ``f/8``
        failed, ``f/8`` first (where it fails the larger ones nearly always do); else the current
        dr/dt itself; else the fallback.  At most four certifications.
        """
        fallback = self._fallback(r, u)
        pref = self._preferred(r, u, goal, 4.0 * self.brake_jerk)
        self.limited = abs(pref - fallback) > 1e-12
        if not self.limited:
            self._frac = 1.0
            return fallback
        if self._certified(r, u, pref):
            self._frac = 1.0
            self.limited = False
            return pref
        base = u if (pref - u) * (fallback - u) < 0.0 else fallback
        f = 2.0 * self._frac if self._frac < 0.25 else 0.5
        tight = self._tight
        big = base + f * (pref - base)
        if not tight and self._certified(r, u, big):
            self._frac = f
            return big
        low = base + 0.125 * f * (pref - base)
        if self._certified(r, u, low):
            self._tight = False
            for g in (f, 0.5 * f) if tight else (0.5 * f,):
                cand = base + g * (pref - base)
                if self._certified(r, u, cand):
                    self._frac = g
                    return cand
            self._frac = 0.125 * f
            return low
        self._tight = True
        self._frac = max(0.0625 * f, 1.0 / 1024.0)
        if base == u and self._certified(r, u, u):
            return u  # keep dr/dt: on a limit
        return fallback  # certified when it was committed (an earlier cycle's check)

    def _certified(self, r: float, u: float, u0: float) -> bool:
        """Whether the cycle ending at dr/dt = ``u0`` and the fallback after it keep every joint within its limits.

        One box covers both: path times from tau to the farthest the two can reach, and every r,
        dr/dt and d2r/dt2 on the way; interval products of it with the exact bounds of q', q'', q'''
        over those cells bound v = q' r, a = q'' r^2 + q' r' and j = q''' r^3 + 3 q'' r r' + q' r''.
        """
        self.certifications += 1
        dt, wb, ud = self.dt, self.brake_jerk, self.descent_rate
        w = (u0 - u) / dt
        r1 = r + 0.5 * dt * (u + u0)
        rl, rh = (r, r1) if r <= r1 else (r1, r)
        if (u < 0.0 < u0) or (u0 < 0.0 < u):
            rx = r - u * u / (2.0 * w)  # extremum of r inside the cycle
            rl, rh = min(rl, rx), max(rh, rx)
        au = abs(u0)
        nb = math.ceil(au / (wb * dt)) if au > 0.0 else 0  # braking cycles of the fallback (db is max at nb)
        span = dt * (2 + nb)
        db = dt * (0.5 * au + (nb - 1) * au - 0.5 * wb * dt * nb * (nb - 1)) if nb else 0.0  # r change
        ul, uh = min(u, u0, 0.0), max(u, u0, 0.0)
        top = r1
        if u0 > 0.0:
            top = r1 + db
            rh = max(rh, top)
            wl, wh = min(w, -wb), max(w, 0.0)
        elif u0 < 0.0:
            rl = min(rl, r1 - db)
            wl, wh = min(w, 0.0), max(w, wb)
        else:
            wl, wh = min(w, 0.0), max(w, 0.0)
        if top > 1.0 + _EPS:  # the fallback descends to r = 1
            span += (top - 1.0) / ud + ud / wb + 3.0 * dt
            ul, wl, wh = min(ul, -ud), min(wl, -wb), max(wh, wb)
            rl = min(rl, 1.0 - wb * dt * dt)
        if rl < -_EPS:  # r would go negative (below 0 by rounding only: the step clamps it)
            return False
        b = self._bounds(self.tau, self.tau + rh * span)
        # every u, w and r*u interval contains 0 (and r >= 0): an interval product is two corners.
        # Conditional expressions, not min()/max() calls: this is the per-cycle hot path.
        rl2, rh2 = rl * rl, rh * rh
        rl3, rh3 = rl2 * rl, rh2 * rh
        rul, ruh = rh * ul, rh * uh
        V, A, Jl = self._v, self._a, self._j
        for j in range(self._J):
            k = 6 * j
            n1, g1h, n2, g2h, n3, g3h = b[k], b[k + 1], b[k + 2], b[k + 3], b[k + 4], b[k + 5]
            if (n1 if n1 > g1h else g1h) * rh > V[j]:
                return False
            x = g1h * uh
            y = -n1 * ul
            if (g2h * (rh2 if g2h > 0.0 else rl2)) + (x if x > y else y) > A[j]:
                return False
            x = -n1 * uh
            y = g1h * ul
            if (-n2 * (rh2 if n2 > 0.0 else rl2)) + (x if x < y else y) < -A[j]:
                return False
            x, y = g2h * ruh, -n2 * rul
            z1, z2 = g1h * wh, -n1 * wl
            if (g3h * (rh3 if g3h > 0.0 else rl3) + 3.0 * (x if x > y else y) + (z1 if z1 > z2 else z2)) > Jl[j]:
                return False
            x, y = -n2 * ruh, g2h * rul
            z1, z2 = -n1 * wh, g1h * wl
            if (-n3 * (rh3 if n3 > 0.0 else rl3) + 3.0 * (x if x < y else y) + (z1 if z1 < z2 else z2)) < -Jl[j]:
                return False
        return True

    def _bounds(self, t_lo: float, t_hi: float) -> list[float]:
        """Union of the cell bounds over [t_lo, t_hi] (clipped to the plan), 6 J floats (minima negated)."""
        n = self._n
        i = int((t_lo - self.t0) * self._inv_w - 1e-9)
        k = int((t_hi - self.t0) * self._inv_w + 1e-9)
        i = 0 if i < 0 else (n - 1 if i >= n else i)
        k = i if k < i else (n - 1 if k >= n else k)
        lvl = (k - i + 1).bit_length() - 1
        tab, M = self._levels[lvl], self._M
        a0, b0 = i * M, (k - (1 << lvl) + 1) * M
        return list(map(max, tab[a0 : a0 + M], tab[b0 : b0 + M]))

    # ------------------------------------------------------------------ stop bound
    @property
    def stop_bound_s(self) -> float:
        """Bound on the duration of a path stop from any point of the plan, s (computed once, on first use).

        The clock's own stop simulated from STOP_GRID starts evenly spread over the path at rate 1,
        refined around the three longest, and, when the override may exceed 1, from STOP_GRID states
        of a run at the largest override; the worst case times (1 + STOP_MARGIN) plus
        STOP_MARGIN_CYCLES cycles.  A simulated worst case, not a proof (docs/pathclock.md).
        """
        if self._stop_bound is None:
            self._stop_bound = (1.0 + STOP_MARGIN) * self._worst_stop() + STOP_MARGIN_CYCLES * self.dt
        return self._stop_bound

    def _fresh(self, tau: float, r: float, u: float, goal: float) -> PathClock:
        c = copy.copy(self)
        c.tau, c.rate, c.rate_dot, c._goal, c._override, c._mode, c._frac = tau, r, u, goal, goal, _RUN, 1.0
        c.cycles, c._stop_cycle, c._stopped_cycle, c._stop_bound = 0, None, None, -1.0
        return c

    def _stop_from(self, tau: float, r: float, u: float) -> float:
        c = self._fresh(tau, r, u, r)
        c.stop()
        while c._stopped_cycle is None:
            c.step()
        return c.stop_duration_s or 0.0

    def _worst_stop(self) -> float:
        h = (self.t_end - self.t0) / STOP_GRID
        grid = [self.t0 + (i + 0.5) * h for i in range(STOP_GRID)]
        times = sorted(((self._stop_from(t, 1.0, 0.0), t) for t in grid), reverse=True)
        worst = times[0][0]
        for _, t in times[:3]:
            for f in (-0.375, -0.125, 0.125, 0.375):
                worst = max(worst, self._stop_from(min(max(t + f * h, self.t0), self.t_end), 1.0, 0.0))
        if self.max_override > 1.0:
            c = self._fresh(self.t0, min(1.0, self.max_override), 0.0, self.max_override)
            every = max(1, int((self.t_end - self.t0) / (STOP_GRID * self.max_override * self.dt)))
            while not c.done:
                if c.cycles % every == every // 2:
                    worst = max(worst, self._stop_from(c.tau, c.rate, c.rate_dot))
                c.step()
        return worst


class PathSampler:
    """The plan at a path time, per joint, in units or encoder counts (plain floats, per cycle).

    Parameters
    ----------
    plan : Plan
    counts_per_unit : sequence of float, length J
        Counts per m or rad.
    names : sequence of str, optional
        Joint names for messages (default the plan's).

    Raises
    ------
    TaskError
        (exit 2) a setpoint of the plan (exact position extremes) does not fit in int32 counts.
    """

    def __init__(self, plan, counts_per_unit: Sequence[float], names: Sequence[str] | None = None):
        pp = plan.pp
        cpu = [float(c) for c in counts_per_unit]
        if len(cpu) != pp.n_joints:
            raise TaskError(f"can.counts_per_unit: need {pp.n_joints} values (one per joint), got {len(cpu)}")
        names = list(names) if names is not None else [j.name for j in plan.joints]
        rng = pp.position_range()
        for j, c in enumerate(cpu):
            for x in rng[j]:
                if abs(round(x * c)) > _INT32_MAX:
                    raise TaskError(
                        f"can.counts_per_unit[{j}]: joint {names[j]} setpoint {x:g} is "
                        f"{x * c:.0f} counts, outside int32"
                    )
        self.cpu = cpu
        self._breaks = [float(b) for b in pp.breaks]
        self._coef = [
            [tuple(float(x) for x in pp.coeffs[j, m, ::-1]) for j in range(pp.n_joints)]
            for m in range(pp.coeffs.shape[1])
        ]

    def positions(self, tau: float, out: list[float] | None = None) -> list[float]:
        """q(tau) per joint (m or rad), tau clamped to the plan; written into ``out`` when given."""
        br = self._breaks
        tau = br[0] if tau < br[0] else (br[-1] if tau > br[-1] else tau)
        m = bisect.bisect_right(br, tau) - 1
        m = min(m, len(br) - 2)
        s = tau - br[m]
        if out is None:
            out = [0.0] * len(self.cpu)
        for j, c in enumerate(self._coef[m]):
            y = 0.0
            for x in c:
                y = y * s + x
            out[j] = y
        return out

    def counts(self, tau: float, out: list[int]) -> list[int]:
        """Setpoints in counts (rounded half to even, as the setpoint table) written into ``out``."""
        q = self.positions(tau)
        for j, c in enumerate(self.cpu):
            out[j] = round(q[j] * c)
        return out
