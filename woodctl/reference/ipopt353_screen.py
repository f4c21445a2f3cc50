"""The exact screen of the 3-5-3 timing problem over directions, which seeds the IPOPT starts (numpy only).

Every time vector is a scale times a direction; the smallest feasible scale
of a direction follows from the scaling law, and its range from the direction
alone, so the 2-D landscape is screened exactly on two deterministic grids
(``docs/reference.md``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..spline import peaks_353
from ..spline.range353 import Range353
from ..tolerance import TIME_TOL

__all__ = ["screen_353", "SCREEN_N", "SCREEN_LOG"]

#: Divisions of the triangular screening grid on the simplex of directions.
SCREEN_N = 40
#: Points per axis of the second screening grid, uniform in log(t1/t2), log(t3/t2).
SCREEN_LOG = 30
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
    nv = padded[nb]                                                        # nb = -1 -> inf
    me = np.arange(val.size)[:, None]
    is_min = np.isfinite(val) & np.all((val[:, None] < nv) | ((val[:, None] == nv) & (nb > me)), axis=1)
    order = np.nonzero(is_min)[0]
    return order[np.argsort(val[order], kind="stable")]


def screen_353(pr: Any, rc: Range353, lb: np.ndarray, max_starts: int) -> tuple[list[tuple[np.ndarray, float]], np.ndarray]:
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
    R = _ratios(D, pr)                            # (N, J, 2)
    sigma = np.maximum(R[..., 0], np.sqrt(R[..., 1])).max(-1)              # scale making d feasible
    total = np.maximum(sigma, (lb / D).max(-1))                            # then the lower bounds
    out_of_range = rc.excess(D)
    ok = (total * D.max(-1) <= pr.hi * (1.0 + TIME_TOL)) & (out_of_range == 0.0)
    if ok.any():
        val = np.where(ok, total, np.inf)
        pts = D * val[:, None]
        vals = val
    else:
        pts = np.clip(D * (pr.hi / D.max(-1))[:, None], lb, pr.hi)
        Rb = _ratios(pts, pr)
        val = np.maximum(Rb[..., 0], np.sqrt(Rb[..., 1])).max(-1) + 10.0 * out_of_range   # least violation
        vals = np.full(val.size, np.inf)
    starts: list[tuple[np.ndarray, float]] = []
    for q in _local_minima(val, nb):
        if all(np.abs(pts[q] - s_[0]).max() > 1e-3 * pts[q].sum() for s_ in starts):
            starts.append((pts[q], float(vals[q])))
        if len(starts) == max_starts:
            break
    return starts, pts[int(np.argmin(val))]
