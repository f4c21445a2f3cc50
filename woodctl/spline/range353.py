"""``Range353``: exact travel-range check of the 3-5-3 spline, batched over candidate times (numpy only).

Time scaling does not move the path (times ``s t`` give ``q(tau / s)``), so
whether a 3-5-3 stays inside the joints' ranges depends on the direction of
``t`` alone.  The two cubics run monotonically between their rest point and
their junction, so only the quintic can leave the range.  Its Bernstein
coefficients, linear in the time-ratio basis, bound it: a rigorous filter that
costs one matrix product per batch.  Candidates it does not clear get the
exact extremes at the real roots of the quintic's velocity.  Derivation:
``docs/timing.md``.
"""

from __future__ import annotations

from math import comb
from typing import Any

import numpy as np

from .construct353 import check_four_points, quintic_basis
from .poly import poly_min_max

__all__ = ["Range353", "ratio_basis"]

#: Pieces of [0, 1] the quintic's Bernstein bound is taken over (subdivision tightens the bound).
PIECES = 4


def _bernstein_rows(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Linear maps from the monomial coefficients ``a_0..a_5`` of a quintic on [0, 1] to its Bernstein
    coefficients on the ``m`` pieces ``[k/m, (k+1)/m]``, without the repeats and the two path points.

    Returns
    -------
    rows : ndarray, shape (5 m - 1, 6)
        Interior coefficients of every piece, then the values ``n(k/m)``, k = 1..m-1.
    values : ndarray of int
        Indices of the rows that are values of the quintic (a point outside the range there proves it leaves).
    """
    interior: list[np.ndarray] = []
    points: list[np.ndarray] = []
    for k in range(m):
        a, h = k / m, 1.0 / m
        shift = np.zeros((6, 6))  # coefficients in s of p(a + h s)
        for i in range(6):
            for j in range(i + 1):
                shift[j, i] = comb(i, j) * a ** (i - j) * h**j
        to_bern = np.array([[comb(j, i) / comb(5, i) if i <= j else 0.0 for i in range(6)] for j in range(6)])
        B = to_bern @ shift
        interior.extend(B[1:5])
        if k < m - 1:
            points.append(B[5])
    rows = np.array(interior + points)
    return rows, np.arange(len(interior), len(rows))


BERNSTEIN_ROWS, VALUE_ROWS = _bernstein_rows(PIECES)


def ratio_basis(times: np.ndarray) -> np.ndarray:
    """The basis ``(1, rho1, rho3, rho1^2, rho3^2)``, ``rho1 = t2/t1``, ``rho3 = t2/t3``; (..., 3) -> (..., 5).

    The order of :class:`~woodctl.spline.peaks353.Peaks353`'s basis, so that its rows can be reused.
    """
    t = np.asarray(times, dtype=float)
    with np.errstate(all="ignore"):
        r1, r3 = t[..., 1] / t[..., 0], t[..., 1] / t[..., 2]
    return np.stack([np.ones_like(r1), r1, r3, r1 * r1, r3 * r3], axis=-1)


def _extreme_quadratic(a: np.ndarray, b: np.ndarray, r0: float, r1: float, sign: float) -> np.ndarray:
    """``max`` (sign = 1) or ``min`` (sign = -1) of ``a r + b r^2`` over ``r in [r0, r1]`` (elementwise)."""
    with np.errstate(all="ignore"):
        v = np.where(b != 0, -a / (2.0 * np.where(b != 0, b, 1.0)), r0)
    v = np.clip(v, r0, r1)
    cand = np.stack([a * x + b * x * x for x in (r0, r1, v)]) * sign
    return cand.max(axis=0) * sign


_SUBDIAGONAL = (np.array([1, 2, 3]), np.array([0, 1, 2]))
_POWERS = np.arange(1.0, 6.0)


def quintic_min_max01(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact min and max over u in [0, 1] of quintics ``c`` (k, 6) (ascending): ends and velocity roots.

    The velocity's real roots are the eigenvalues of its 4x4 companion matrix (at a root the value is
    stationary, so its error is quadratic in the root's).  Rows whose velocity is (nearly) of lower
    degree go to the general, Newton-polished :func:`~woodctl.spline.poly.poly_min_max`.
    """
    c = np.asarray(c, dtype=float)
    d = c[:, 1:] * _POWERS  # velocity, ascending, (k, 5)
    ok = np.abs(d[:, 4]) > 1e-6 * np.abs(d).max(axis=1)
    if not ok.all():
        lo, hi = np.empty(c.shape[0]), np.empty(c.shape[0])
        lo[~ok], hi[~ok] = poly_min_max(c[~ok], 1.0)
        if ok.any():
            lo[ok], hi[ok] = quintic_min_max01(c[ok])
        return lo, hi
    k = c.shape[0]
    comp = np.zeros((k, 4, 4))
    comp[:, 0, :] = d[:, 3::-1] / -d[:, 4:5]
    comp[:, _SUBDIAGONAL[0], _SUBDIAGONAL[1]] = 1.0
    x = np.empty((k, 6))
    x[:, 0], x[:, 1] = 0.0, 1.0
    x[:, 2:] = np.linalg.eigvals(comp).real
    np.clip(x, 0.0, 1.0, out=x)
    v = c[:, 5:6] * x  # Horner at the ends and the roots
    for i in range(4, 0, -1):
        v += c[:, i : i + 1]
        v *= x
    v += c[:, 0:1]
    return v.min(axis=1), v.max(axis=1)


class Range353:
    """How far the 3-5-3 splines of candidate segment times leave the joints' travel ranges.

    Parameters
    ----------
    waypoints : ndarray, shape (4, J)
        Path points (m or rad).
    ranges : array-like, shape (J, 2)
        ``[lower, upper]`` per joint.
    bounds : (float, float), optional
        The segment-time box.  Joints whose quintic provably stays inside
        their range for every time in the box (the Bernstein bound over the
        whole box of time ratios) are left out of the per-candidate check.

    Notes
    -----
    The check is strict (no tolerance): a planner keeps to the range
    exactly; the verification of a plan then allows ``RANGE_TOL`` for
    rounding.  Per batch: one matrix product gives the Bernstein
    coefficients of every active joint's quintic on :data:`PIECES` pieces,
    normalized so that inside means ``|r| <= 1``.  A candidate whose
    coefficients all pass is inside; one whose quintic is outside at a piece
    end is outside; only the rest (rare) get the exact extremes.
    """

    def __init__(self, waypoints: np.ndarray, ranges: Any, bounds: tuple[float, float] | None = None):
        q = check_four_points(waypoints)
        J = q.shape[1]
        rng = np.asarray(ranges, dtype=float).reshape(J, 2)
        self.J = J
        self._q = q
        self.lower, self.upper = rng[:, 0].copy(), rng[:, 1].copy()
        self.width = self.upper - self.lower
        mid, half = 0.5 * (self.lower + self.upper), 0.5 * self.width
        a0 = np.zeros((5, J))
        a0[0] = q[1]
        A = np.stack((a0,) + quintic_basis(q))[:, [0, 1, 3, 2, 4]]  # (6 powers of u, 5 basis, J)
        self._A = A
        rows = np.einsum("ri,ibj->rbj", BERNSTEIN_ROWS, A)  # (R, 5 basis, J)
        rows[:, 0] -= mid
        rows /= half  # inside: |row @ phi| <= 1
        over = np.maximum(self.lower - q, q - self.upper).max(axis=0)  # path points outside the range
        self._static = float(np.where(over > 0, over / self.width, 0.0).sum())
        active = np.ones(J, dtype=bool)
        if bounds is not None:
            r0, r1 = float(bounds[0]) / float(bounds[1]), float(bounds[1]) / float(bounds[0])
            ext = [
                rows[:, 0]
                + _extreme_quadratic(rows[:, 1], rows[:, 3], r0, r1, sg)
                + _extreme_quadratic(rows[:, 2], rows[:, 4], r0, r1, sg)
                for sg in (1.0, -1.0)
            ]
            active = ((ext[0] > 1.0) | (ext[1] < -1.0)).any(axis=0)  # (J,): may leave somewhere in the box
        self.active = np.nonzero(active)[0]
        self._W = np.ascontiguousarray(rows[:, :, self.active].transpose(0, 2, 1).reshape(-1, 5))
        self._values = int(VALUE_ROWS[0]) * self.active.size  # first row of the piece-end values
        self._work: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def checks_anything(self) -> bool:
        """False when no time in the box can take any joint out of its range."""
        return self.active.size > 0 or self._static > 0.0

    def _buffers(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        w = self._work.get(n)
        if w is None:
            if len(self._work) > 8:
                self._work.clear()
            w = self._work[n] = (np.ones((5, n)), np.empty((self._W.shape[0], n)))
        return w

    def excess_T(self, tT: np.ndarray, phi: np.ndarray | None = None) -> np.ndarray | None:
        """Range excess per candidate for transposed times ``tT`` (3, n), or None when every one is inside.

        Parameters
        ----------
        tT : ndarray, shape (3, n)
        phi : ndarray, shape (5, n), optional
            :func:`ratio_basis` of the same times, when already at hand
            (:meth:`Peaks353.basis <woodctl.spline.peaks353.Peaks353.basis>`).

        Returns
        -------
        ndarray, shape (n,) or None
            0 exactly for a candidate inside every range; otherwise a positive
            lower bound of its overshoot relative to the range's width (at the
            piece ends, or exact).  None when every candidate is inside.
        """
        n = tT.shape[1]
        if self.active.size == 0:
            return None if self._static == 0.0 else np.full(n, self._static)
        buf, M = self._buffers(n)
        with np.errstate(all="ignore"):
            if phi is None:
                phi = buf
                np.divide(tT[1], tT[0], out=phi[1])
                np.divide(tT[1], tT[2], out=phi[2])
                np.multiply(phi[1:3], phi[1:3], out=phi[3:5])
            np.matmul(self._W, phi, out=M)  # (R Ja, n): inside iff every |M| <= 1
            np.abs(M, out=M)
            if M.max() <= 1.0:
                return None if self._static == 0.0 else np.full(n, self._static)
            cols = np.flatnonzero(M.max(axis=0) > 1.0)
            sub = M[:, cols]
            at_points = sub[self._values :].max(axis=0)  # largest |value| at a piece end
        out = np.full(n, self._static)
        proven = at_points > 1.0  # outside at a point: excess there
        out[cols] += np.where(proven, 0.5 * (at_points - 1.0), 0.0)  # (|r| - 1) half / width
        if not proven.all():  # rare: exact extremes of the joints
            Ja = self.active.size  # not cleared by the bound
            jj, kk = np.nonzero(sub[:, ~proven].reshape(-1, Ja, int((~proven).sum())).max(axis=0) > 1.0)
            cc = cols[~proven][kk]
            j = self.active[jj]
            coef = phi[:, cc].T[:, :, None] * self._A[:, :, j].transpose(2, 1, 0)  # (k, 5 basis, 6)
            lo, hi = quintic_min_max01(coef.sum(axis=1))
            over = np.maximum(self.lower[j] - lo, hi - self.upper[j])
            np.add.at(out, cc, np.where(over > 0.0, over / self.width[j], 0.0))
        return out

    def excess(self, times: np.ndarray) -> np.ndarray:
        """:meth:`excess_T` for times of shape (..., 3), always an array of shape (...)."""
        t = np.asarray(times, dtype=float)
        flat = t.reshape(-1, 3)
        e = self.excess_T(flat.T)
        return (np.zeros(flat.shape[0]) if e is None else e).reshape(t.shape[:-1])

    def _coefficients(self, times: np.ndarray) -> np.ndarray:
        """Quintic coefficients in ascending powers of u for times (k, 3), shape (k, J, 6)."""
        phi = ratio_basis(times)
        with np.errstate(all="ignore"):
            return np.einsum("cb,ibj->cji", phi, self._A)

    def extremes(self, times: np.ndarray) -> np.ndarray:
        """Exact smallest and largest position of every joint over the whole 3-5-3, shape (..., J, 2).

        The quintic's extremes at the real roots of its velocity and at its
        ends, and the cubics', which are their end points (the path points).
        """
        t = np.asarray(times, dtype=float)
        c = self._coefficients(t.reshape(-1, 3))
        lo, hi = quintic_min_max01(c.reshape(-1, 6))
        lo = np.minimum(lo.reshape(c.shape[:2]), self._q.min(axis=0))
        hi = np.maximum(hi.reshape(c.shape[:2]), self._q.max(axis=0))
        return np.stack([lo, hi], axis=-1).reshape(t.shape[:-1] + (self.J, 2))

    def quintic_extremes(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Exact min and max of each joint's quintic and where they are, for one time vector (3,).

        Returns
        -------
        lo, hi, u_lo, u_hi : ndarray, shape (J,)
            Position extremes (joint units) and their normalized times ``u = tau/t2`` in [0, 1].
        """
        c = self._coefficients(np.asarray(times, dtype=float).reshape(1, 3))[0]
        lo, hi, ulo, uhi = poly_min_max(c, 1.0, where=True)
        return lo, hi, ulo, uhi
