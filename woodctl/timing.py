"""Segment-time problems of the 3-5-3 spline as batch objective functions (numpy only).

Choose segment times ``t = (t1, t2, t3)`` in the bounds box minimising
``t1 + t2 + t3`` subject to the exact ``|v| <= v_max``, ``|a| <= a_max`` and
the travel ranges (the paper's equation (31), per joint or synchronized).
Constraint handling ``scale`` (exact time scaling: every candidate stands for
the shortest feasible plan on its ray) or ``penalty`` (the paper's way).
The range depends on the direction of ``t`` only, so it is a penalty under
both.  The objectives offer a lower bound plus an exact refinement, so a
swarm pays for the range only where a candidate could become a best.
Formulations, derivations and the polish: ``docs/timing.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .base.methods import CONSTRAINTS
from .base.tolerance import REL_TOL, TIME_TOL
from .errors import InfeasibleError, LimitExcess, TaskError
from .spline import Peaks353, check_four_points
from .spline.range353 import Range353

__all__ = ["TimingProblem", "polish", "combine_max"]

LIMITS = ("v_max", "a_max")


@dataclass
class TimingProblem:
    """A 3-5-3 segment-time problem for one set of joints.

    Parameters
    ----------
    waypoints : ndarray, shape (4, J)
        Path points.
    v_max, a_max : ndarray, shape (J,)
        Limits per joint (unit/s, unit/s²).
    bounds : (float, float)
        Box ``[lo, hi]`` for every segment time, s.
    constraints : {"scale", "penalty"}
    names : list of str, optional
        Joint names for messages.
    units : list of str, optional
        ``"m"`` or ``"rad"`` per joint, for messages.
    ranges : ndarray, shape (J, 2), optional
        Travel range per joint; None: not constrained.

    Notes
    -----
    ``evaluate`` accepts any batch shape ``(..., 3)`` and returns ``(...)``.
    ``bound`` is the objective without the range (a lower bound of it) and
    ``refine`` adds the range where asked: the swarm and the polish use the
    pair (see :meth:`objective`).
    """

    waypoints: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    bounds: tuple[float, float]
    constraints: str = "scale"
    names: list[str] = field(default_factory=list)
    units: list[str] = field(default_factory=list)
    ranges: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.waypoints = check_four_points(self.waypoints)
        J = self.waypoints.shape[1]
        self.v_max = np.asarray(self.v_max, dtype=float)
        self.a_max = np.asarray(self.a_max, dtype=float)
        if self.constraints not in CONSTRAINTS:
            raise TaskError(f"--constraints: must be one of {', '.join(CONSTRAINTS)}, got {self.constraints!r}")
        self.names = list(self.names) or [f"J{i + 1}" for i in range(J)]
        self.units = list(self.units) or [""] * J
        self.lo, self.hi = float(self.bounds[0]), float(self.bounds[1])
        self._hi_tol = self.hi * (1.0 + TIME_TOL)
        self._ratios = Peaks353(self.waypoints, self.v_max, self.a_max, lower=self.lo)
        self._range: Range353 | None = None
        if self.ranges is not None:
            self.ranges = np.asarray(self.ranges, dtype=float).reshape(J, 2)
            rc = Range353(self.waypoints, self.ranges, (self.lo, self.hi))
            self._range = rc if rc.checks_anything else None

    @property
    def dim(self) -> int:
        """Number of segment times (3)."""
        return 3

    # -- exact quantities ---------------------------------------------------
    def ratios(self, t: np.ndarray) -> np.ndarray:
        """Peak over limit, shape (..., J, 2): ``[v/v_max, a/a_max]``."""
        return self._ratios(t)

    def scale_needed(self, t: np.ndarray) -> np.ndarray:
        """``s*`` of the scaling law, shape (...): the factor making ``s*·t`` exactly feasible."""
        r = self.ratios(t)
        return np.maximum(r[..., 0], np.sqrt(r[..., 1])).max(axis=-1)

    def repair(self, t: np.ndarray) -> np.ndarray:
        """Scaled times ``s·t`` (shortest feasible on the ray, inside the lower bound), shape (..., 3)."""
        t = np.asarray(t, dtype=float)
        s = np.maximum(self.scale_needed(t), self.lo / t.min(axis=-1))
        return t * s[..., None]

    def range_excess(self, t: np.ndarray) -> np.ndarray:
        """How far the spline leaves the ranges, shape (...): 0 exactly when inside (see ``Range353``)."""
        t = np.asarray(t, dtype=float)
        return np.zeros(t.shape[:-1]) if self._range is None else self._range.excess(t)

    def feasible(self, t: np.ndarray) -> np.ndarray:
        """Exact feasibility of times ``t`` (bounds, limits, ranges), shape (...)."""
        t = np.asarray(t, dtype=float)
        r = self.ratios(t)
        inside = np.all((t >= self.lo * (1 - TIME_TOL)) & (t <= self._hi_tol), axis=-1)
        return inside & np.all(r <= 1.0 + REL_TOL, axis=(-1, -2)) & (self.range_excess(t) == 0.0)

    # -- objective ------------------------------------------------------------
    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Objective for a batch of candidates, shape (..., 3) → (...), range included."""
        t = np.asarray(t, dtype=float)
        flat = t.reshape(-1, 3)
        f = self.bound(flat)
        self.refine(flat, f, None)
        return f.reshape(t.shape[:-1])

    __call__ = evaluate

    def bound(self, t: np.ndarray) -> np.ndarray:
        """The objective without the range term, shape (n, 3) → (n,): a lower bound of :meth:`evaluate`."""
        if self.constraints == "scale":
            return self._evaluate_scale(t)
        r = self.ratios(t)
        viol = np.maximum(r - 1.0, 0.0).sum(axis=(-1, -2))
        return np.where(viol > 0.0, 3.0 * self.hi * (1.0 + viol), t.sum(axis=-1))

    def refine(self, t: np.ndarray, f: np.ndarray, need: np.ndarray | None) -> None:
        """Add the range term in place to ``f`` (n,) where ``need`` (n,) is True (None: everywhere).

        A candidate whose path leaves a range scores ``max(f, 3 hi) + 3 hi V`` with ``V`` its range excess:
        worse than every feasible candidate (which score at most ``3 hi``), less excess better.
        """
        if self._range is None:
            return
        if need is None:
            sub = t
        else:
            idx = np.flatnonzero(need)
            if idx.size == 0:
                return
            sub = t[idx]
        e = self._range.excess_T(sub.T)
        if e is None:
            return
        bad = np.flatnonzero(e > 0.0)
        if bad.size == 0:
            return
        rows = bad if need is None else idx[bad]
        f[rows] = np.maximum(f[rows], 3.0 * self.hi) + 3.0 * self.hi * e[bad]

    def _evaluate_scale(self, t: np.ndarray) -> np.ndarray:
        """The ``scale`` bound for t of shape (n, 3): nine numpy calls besides the peaks."""
        tT = t.T
        s = self._ratios.scale_T(tT)  # max(s*, lo / min t): feasible and inside the lower bound
        total = np.add(tT[0], tT[1])
        total += tT[2]
        w = np.maximum(tT[0], tT[1])
        np.maximum(w, tT[2], out=w)
        w *= s  # largest scaled time
        total *= s
        out = w > self._hi_tol
        if out.any():  # the ray leaves the box before it becomes feasible
            w *= 3.0
            np.copyto(total, w, where=out)
        return total

    def objective(self) -> LazyObjective:
        """The objective as a bound plus refinement, for :func:`woodctl.swarm.minimize` and :func:`polish`."""
        return LazyObjective([self])

    def final_times(self, t: np.ndarray) -> np.ndarray:
        """Times of the plan a candidate stands for: scaled under ``scale``, as-is under ``penalty``."""
        t = np.asarray(t, dtype=float)
        return self.repair(t) if self.constraints == "scale" else t

    # -- messages -------------------------------------------------------------
    def worst_excess(self, t: np.ndarray) -> LimitExcess | None:
        """The largest exceeded limit or range end at times ``t`` (3,), or None when feasible."""
        t = np.asarray(t, dtype=float)
        if self._range is not None and self.ranges is not None and self._range.excess(t) > 0:
            pos = self._range.extremes(t)
            over = np.stack([self.ranges[:, 0] - pos[:, 0], pos[:, 1] - self.ranges[:, 1]], axis=-1)
            j, k = np.unravel_index(int(np.argmax(over / (self.ranges[:, 1:] - self.ranges[:, :1]))), over.shape)
            return LimitExcess(
                int(j),
                self.names[j],
                ("range_min", "range_max")[k],
                float(pos[j, k]),
                float(self.ranges[j, k]),
                self.units[j],
            )
        r = self.ratios(t)
        if np.all(r <= 1.0 + REL_TOL):
            return None
        j, k = np.unravel_index(int(np.argmax(r)), r.shape)
        lim = (self.v_max, self.a_max)[k][j]
        return LimitExcess(int(j), self.names[j], LIMITS[k], float(r[j, k] * lim), float(lim), self.units[j])

    def infeasible_error(self, t: np.ndarray) -> InfeasibleError:
        """The exit-3 error for a best candidate ``t`` that is still infeasible.

        For a range, the path at ``t`` itself (scaling does not move it); for
        a limit, the one that binds at the largest admissible scaling of ``t``
        (as far as the upper bound allows).
        """
        t = np.asarray(t, dtype=float)
        if self._range is not None and self._range.excess(t) > 0:
            e = self.worst_excess(t)
            assert e is not None
            return InfeasibleError(
                f"no segment times in [{self.lo:g}, {self.hi:g}] s keep the 3-5-3 inside the travel ranges: at the "
                f"best times found ({', '.join(f'{x:.4g}' for x in t)} s) {e.describe()} (widen "
                f"robot.joints[{e.joint}].range, change the path points, or use --method jerk)"
            )
        with np.errstate(all="ignore"):
            t = t * (self.hi / t.max())
        if not np.all(np.isfinite(t)) or not np.all(t > 0):
            t = np.full(3, self.hi)  # degenerate bounds or limits: say what fails at the upper bound itself
        e = self.worst_excess(t)
        if e is not None and not (np.isfinite(e.value) and np.isfinite(e.ratio)):
            e = self._raw_excess(t)
        what = (
            f"{e.describe()} (raise task.segment_time_bounds or robot.joints[{e.joint}].{e.limit})"
            if e
            else "the limits are met only outside the box"
        )
        return InfeasibleError(
            f"no segment times in [{self.lo:g}, {self.hi:g}] s meet the limits: at the best times found, "
            f"stretched to the upper bound ({', '.join(f'{x:.4g}' for x in t)} s), {what}"
        )

    def _raw_excess(self, t: np.ndarray) -> LimitExcess | None:
        """The limit most exceeded at ``t``, from the unscaled peaks (limits too small for ``1/limit``: issue 20)."""
        with np.errstate(all="ignore"):
            pk = np.asarray(Peaks353(self.waypoints, None, None, lower=self.lo)(t), dtype=float).reshape(-1, 2)
            lim = np.stack([self.v_max, self.a_max], axis=-1)
            over = np.isfinite(pk) & (pk > lim * (1.0 + REL_TOL))
            r = np.where(over, np.nan_to_num(pk / lim, posinf=np.finfo(float).max), -1.0)
        if not over.any():
            return None
        j, k = np.unravel_index(int(np.argmax(r)), r.shape)
        return LimitExcess(int(j), self.names[j], LIMITS[k], float(pk[j, k]), float(lim[j, k]), self.units[j])

    def per_joint(self) -> list[TimingProblem]:
        """One single-joint problem per joint."""
        return [
            TimingProblem(
                self.waypoints[:, [j]],
                self.v_max[[j]],
                self.a_max[[j]],
                self.bounds,
                self.constraints,
                [self.names[j]],
                [self.units[j]],
                None if self.ranges is None else self.ranges[[j]],
            )
            for j in range(self.waypoints.shape[1])
        ]

    def per_joint_batch(self) -> LazyObjective:
        """Objective for ``runs = J`` swarm runs, run ``r`` optimising joint ``r`` alone: (J, N, 3) → (J, N)."""
        return LazyObjective(self.per_joint())


class LazyObjective:
    """Batch objective over ``R`` runs: a cheap lower bound, made exact by :meth:`refine` where needed.

    ``obj(X)`` with X of shape (R, N, 3) returns (R, N) bounds (limits only);
    ``obj.refine(X, F, need)`` adds the range term in place where ``need``
    (R, N) is True.  A swarm refines only candidates whose bound beats their
    personal best (every other decision is the same for bound and exact
    value, since the range term only adds): results are those of the exact
    objective.  Problem ``r`` scores run ``r``; R = 1 for one problem.
    """

    def __init__(self, problems: list[TimingProblem]):
        self.problems = problems

    def __call__(self, X: np.ndarray) -> np.ndarray:
        if len(self.problems) == 1:
            return self.problems[0].bound(X[0])[None]
        # one call per run: R is the (small, fixed) joint count; no loop over particles
        return np.stack([p.bound(X[i]) for i, p in enumerate(self.problems)])

    def refine(self, X: np.ndarray, F: np.ndarray, need: np.ndarray | None) -> None:
        """Make ``F`` exact in place where ``need`` is True (None: everywhere)."""
        for i, p in enumerate(self.problems):
            if need is None or need[i].any():
                p.refine(X[i], F[i], None if need is None else need[i])


def combine_max(times: np.ndarray) -> np.ndarray:
    """The paper's combination: for each segment, the maximum over joints.

    Parameters
    ----------
    times : ndarray, shape (J, 3)

    Returns
    -------
    ndarray, shape (3,)
    """
    return np.asarray(times, dtype=float).max(axis=0)


def polish(
    f: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    lower: float,
    upper: float,
    seed: int | np.random.Generator = 0,
    step: float | None = None,
    tol: float = 1e-8,
    max_steps: int = 400,
    n_random: int = 24,
) -> tuple[np.ndarray, float, int]:
    """Batched random-direction pattern search from ``x0`` inside ``[lower, upper]^D``.

    Parameters
    ----------
    f : callable
        Batch objective, (K, D) → (K,); or a :class:`LazyObjective` of one
        problem (then only candidates whose bound beats the incumbent are
        refined: the same steps as with the exact objective).
    x0 : ndarray, shape (D,)
        Start (e.g. the swarm's best).
    lower, upper : float
        Box.
    seed : int or Generator
        For the random directions.
    step : float, optional
        Initial step (default 5 % of the box width).
    tol : float
        Stop when the step falls below this (seconds; 1e-8 by default).
    max_steps : int
        Iteration cap.
    n_random : int
        Random unit directions per step, besides the ±e_i compass.

    Returns
    -------
    x : ndarray, shape (D,)
    fx : float
    evaluations : int
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if isinstance(f, LazyObjective):
        lazy = f

        def score(c: np.ndarray, best: float) -> np.ndarray:
            F = lazy(c[None])
            lazy.refine(c[None], F, best > F)
            return F[0]
    else:

        def score(c: np.ndarray, best: float) -> np.ndarray:
            return f(c)

    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    D = x.size
    fx = float(score(x[None], np.inf)[0])
    h = 0.05 * (upper - lower) if step is None else float(step)
    evals = 1
    compass = np.concatenate([np.eye(D), -np.eye(D)])
    K = 2 * D + n_random
    chunk = 32  # random directions drawn this many steps at a time
    dirs = np.empty((0, K, D))
    cand = np.empty((K, D))
    for k in range(max_steps):
        if h < tol:
            break
        j = k % chunk
        if j == 0:  # same normal stream as one draw per step
            r = rng.standard_normal((min(chunk, max_steps - k) * n_random, D))
            r /= np.linalg.norm(r, axis=1, keepdims=True)
            dirs = np.empty((r.shape[0] // n_random, K, D))
            dirs[:, : 2 * D] = compass
            dirs[:, 2 * D :] = r.reshape(-1, n_random, D)
        np.multiply(dirs[j], h, out=cand)
        cand += x
        np.clip(cand, lower, upper, out=cand)
        fc = score(cand, fx)
        evals += K
        i = int(np.argmin(fc))
        if fc[i] < fx:
            x, fx = cand[i].copy(), float(fc[i])
            h *= 1.5
        else:
            h *= 0.5
    return x, fx, evals
