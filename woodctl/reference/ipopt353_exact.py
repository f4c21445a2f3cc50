"""The numpy side of the exact 3-5-3 reference: the quintic in closed form, exact checks, and the screen.

The quintic's derivatives as plain arithmetic (for numpy arrays and CasADi
symbols alike), the exact peak ratios, range overshoots and the limit a point
breaks, and the exact screen over directions that seeds the IPOPT starts:
every time vector is a scale times a direction; the smallest feasible scale
of a direction follows from the scaling law, its range from the direction
alone, so the 2-D landscape is screened exactly on two deterministic grids
(``docs/reference.md``, ``docs/timing.md``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.tolerance import TIME_TOL
from ..errors import LimitExcess
from ..spline import junction_states, peaks_353, quintic_normalized, real_roots_cubic
from ..spline.range353 import Range353

__all__ = [
    "Problem353",
    "quintic_sym",
    "nprime",
    "nsecond",
    "nthird",
    "nvalue",
    "ratios_353",
    "cubic_bounds",
    "argmax_quintic",
    "range_over",
    "worst_excess",
    "screen_353",
    "SCREEN_N",
    "SCREEN_LOG",
]

#: Divisions of the triangular screening grid on the simplex of directions.
SCREEN_N = 40
#: Points per axis of the second screening grid, uniform in log(t1/t2), log(t3/t2).
SCREEN_LOG = 30


@dataclass(frozen=True)
class Problem353:
    """The data of one problem: path points, limits, ranges and bounds of the joints it covers."""

    joints: list[int]
    names: list[str]
    units: list[str]
    wp: np.ndarray  # (4, J)
    vmax: np.ndarray  # (J,)
    amax: np.ndarray  # (J,)
    ranges: np.ndarray  # (J, 2)
    lo: float
    hi: float
    source: str

    @property
    def J(self) -> int:
        return len(self.joints)


# ---------------------------------------------------------------------------


def quintic_sym(t: Any, q: Sequence[Any]) -> tuple[Any, ...]:
    """Normalized quintic coefficients (b1, b2, c3, c4, c5) for symbolic times and path values."""
    _, _, v0, a0, v1, a1 = junction_states(t[0], t[2], q)
    return quintic_normalized(t[1], q[1], q[2], v0, a0, v1, a1)


def nprime(c: Sequence[Any], u: Any) -> Any:
    b1, b2, c3, c4, c5 = c
    return b1 + u * (2.0 * b2 + u * (3.0 * c3 + u * (4.0 * c4 + u * 5.0 * c5)))


def nsecond(c: Sequence[Any], u: Any) -> Any:
    _, b2, c3, c4, c5 = c
    return 2.0 * b2 + u * (6.0 * c3 + u * (12.0 * c4 + u * 20.0 * c5))


def nthird(c: Sequence[Any], u: Any) -> Any:
    _, _, c3, c4, c5 = c
    return 6.0 * c3 + u * (24.0 * c4 + u * 60.0 * c5)


def nvalue(c: Sequence[Any], q1: Any, u: Any) -> Any:
    b1, b2, c3, c4, c5 = c
    return q1 + u * (b1 + u * (b2 + u * (c3 + u * (c4 + u * c5))))


def ratios_353(times: np.ndarray, wp: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> np.ndarray:
    """Exact peak ratios ``(v/v_max, a/a_max)``, shape (..., J, 2)."""
    pk = peaks_353(times, wp)
    return pk / np.stack([vmax, amax], axis=-1)


def cubic_bounds(pr: Problem353) -> tuple[np.ndarray, list]:
    """Exact lower bounds on (t1, t2, t3) from the cubic segments, and the (joint, limit) that sets each."""
    lb = np.array([pr.lo, pr.lo, pr.lo])
    why: list = [None, None, None]
    for seg, (a, b) in ((0, (0, 1)), (2, (2, 3))):
        d = np.abs(pr.wp[b] - pr.wp[a])
        for j in range(pr.J):
            for name, val in (("v_max", 3.0 * d[j] / pr.vmax[j]), ("a_max", math.sqrt(6.0 * d[j] / pr.amax[j]))):
                if val > lb[seg]:
                    lb[seg] = val
                    why[seg] = (j, name)
    return lb, why


def argmax_quintic(times: np.ndarray, wp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalized locations ``u`` in [0, 1] of the quintic's |v| and |a| maxima, each shape (J,)."""
    t = np.asarray(times, dtype=float)
    c = quintic_sym(t, [wp[0], wp[1], wp[2], wp[3]])
    b1, b2, c3, c4, c5 = (np.asarray(x, dtype=float) for x in c)
    r = np.clip(real_roots_cubic(20.0 * c5, 12.0 * c4, 6.0 * c3, 2.0 * b2), 0.0, 1.0)
    r = np.concatenate([r, np.zeros(r.shape[:-1] + (1,)), np.ones(r.shape[:-1] + (1,))], axis=-1)
    vals = np.abs(nprime([x[..., None] for x in (b1, b2, c3, c4, c5)], r))
    uv = np.take_along_axis(r, vals.argmax(-1)[..., None], -1)[..., 0]
    # acceleration: roots of n''' = 6 c3 + 24 c4 u + 60 c5 u^2
    cand = []
    for j in range(b1.size):
        rr = np.roots([60.0 * c5[j], 24.0 * c4[j], 6.0 * c3[j]]) if (c5[j] or c4[j]) else np.array([])
        rr = rr[np.abs(rr.imag) < 1e-12].real if rr.size else rr
        cand.append(np.concatenate([np.clip(rr, 0.0, 1.0), [0.0, 1.0]]))
    ua = np.array(
        [c_[np.argmax(np.abs(nsecond([b1[j], b2[j], c3[j], c4[j], c5[j]], c_)))] for j, c_ in enumerate(cand)]
    )
    return uv, ua


def range_over(rc: Range353, pr: Problem353, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact overshoot of the quintic below / above each joint's range (<= 0 inside) and where, (J, 2) each."""
    lo, hi, ulo, uhi = rc.quintic_extremes(t)
    return np.stack([pr.ranges[:, 0] - lo, hi - pr.ranges[:, 1]], -1), np.stack([ulo, uhi], -1)


def worst_excess(pr: Problem353, rc: Range353, t: np.ndarray) -> LimitExcess:
    """The largest exceeded range end, else the binding limit (in the scaling law's sense), at times ``t``."""
    ext = rc.extremes(t)
    over = np.stack([pr.ranges[:, 0] - ext[:, 0], ext[:, 1] - pr.ranges[:, 1]], -1)
    if over.max() > 0:
        jl, k = np.unravel_index(int(np.argmax(over / (pr.ranges[:, 1:] - pr.ranges[:, :1]))), over.shape)
        return LimitExcess(
            pr.joints[jl],
            pr.names[jl],
            ("range_min", "range_max")[k],
            float(ext[jl, k]),
            float(pr.ranges[jl, k]),
            pr.units[jl],
        )
    R = ratios_353(t, pr.wp, pr.vmax, pr.amax)
    jl, k = np.unravel_index(int(np.argmax(np.stack([R[:, 0], np.sqrt(R[:, 1])], -1))), R.shape)
    lim = (pr.vmax, pr.amax)[k][jl]
    return LimitExcess(
        pr.joints[jl], pr.names[jl], ("v_max", "a_max")[k], float(R[jl, k] * lim), float(lim), pr.units[jl]
    )


# ---------------------------------------------------------------------------

#: Grids built once per box.
_GRIDS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _ratios(times: np.ndarray, pr: Any) -> np.ndarray:
    return peaks_353(times, pr.wp) / np.stack([pr.vmax, pr.amax], axis=-1)


def _screen_grids(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """The screening directions (N, 3) and their grid neighbours (N, 8), -1 where none.

    Two deterministic grids: the triangular grid of :data:`SCREEN_N` divisions
    on the simplex (6 neighbours), and a ``SCREEN_LOG x SCREEN_LOG`` grid that
    is uniform in ``log(t1/t2)`` and ``log(t3/t2)`` over the ratios the box
    allows (``[lo/hi, hi/lo]``, capped at 1/50..50; 8 neighbours).  The second
    grid covers thin valleys with one short segment, which the first misses.
    """
    key = (SCREEN_N, SCREEN_LOG, lo, hi)
    if key in _GRIDS:
        return _GRIDS[key]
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
    r = np.geomspace(1.0 / min(hi / lo, 50.0), min(hi / lo, 50.0), L)
    a, b = (g.ravel() for g in np.meshgrid(np.arange(L), np.arange(L), indexing="ij"))
    D2 = np.stack([r[a], np.ones(a.size), r[b]], axis=-1)
    D2 /= D2.sum(-1, keepdims=True)
    nb2 = np.full((a.size, 8), -1)
    steps = [(da, db) for da in (-1, 0, 1) for db in (-1, 0, 1) if da or db]
    for c, (da, db) in enumerate(steps):
        na, nb_ = a + da, b + db
        ok = (na >= 0) & (na < L) & (nb_ >= 0) & (nb_ < L)
        nb2[:, c] = np.where(ok, ii.size + na * L + nb_, -1)
    out = (np.vstack([D1, D2]), np.vstack([nb1, nb2]))
    _GRIDS[key] = out
    return out


def _local_minima(val: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """Indices of grid-local minima of finite ``val`` (ties broken by index), best first."""
    padded = np.r_[val, np.inf]
    nv = padded[nb]  # nb = -1 -> inf
    me = np.arange(val.size)[:, None]
    is_min = np.isfinite(val) & np.all((val[:, None] < nv) | ((val[:, None] == nv) & (nb > me)), axis=1)
    order = np.nonzero(is_min)[0]
    return order[np.argsort(val[order], kind="stable")]


def screen_353(
    pr: Any, rc: Range353, lb: np.ndarray, max_starts: int
) -> tuple[list[tuple[np.ndarray, float]], np.ndarray]:
    """Exact screen over directions (limits by the scaling law, range by the direction alone).

    Parameters
    ----------
    pr : the problem (``wp``, ``vmax``, ``amax``, ``lo``, ``hi`` of its joints)
    rc : Range353
        The range check of the problem's joints.
    lb : ndarray, shape (3,)
        Exact lower bounds on the segment times (the cubics').
    max_starts : int

    Returns
    -------
    starts : list of (times (3,), value)
        Up to ``max_starts`` grid-local minima, best first; ``value`` is
        the exact total of that feasible point (``inf`` when no grid point is
        feasible: then the starts are the least-violating grid-local minima,
        range first, every direction as slow as the box allows).
    fallback : ndarray (3,)
        The best feasible grid point, or the least-violating one.
    """
    D, nb = _screen_grids(pr.lo, pr.hi)
    R = ratios_353(D, pr.wp, pr.vmax, pr.amax)  # (N, J, 2)
    sigma = np.maximum(R[..., 0], np.sqrt(R[..., 1])).max(-1)  # scale making d feasible
    total = np.maximum(sigma, (lb / D).max(-1))  # then the lower bounds
    out_of_range = rc.excess(D)
    ok = (total * D.max(-1) <= pr.hi * (1.0 + TIME_TOL)) & (out_of_range == 0.0)
    if ok.any():
        val = np.where(ok, total, np.inf)
        pts = D * val[:, None]
        vals = val
    else:
        pts = np.clip(D * (pr.hi / D.max(-1))[:, None], lb, pr.hi)
        Rb = ratios_353(pts, pr.wp, pr.vmax, pr.amax)
        val = np.maximum(Rb[..., 0], np.sqrt(Rb[..., 1])).max(-1) + 10.0 * out_of_range  # least violation
        vals = np.full(val.size, np.inf)
    starts: list[tuple[np.ndarray, float]] = []
    for q in _local_minima(val, nb):
        if all(np.abs(pts[q] - s_[0]).max() > 1e-3 * pts[q].sum() for s_ in starts):
            starts.append((pts[q], float(vals[q])))
        if len(starts) == max_starts:
            break
    return starts, pts[int(np.argmin(val))]
