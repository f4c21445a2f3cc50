"""The golden-section coefficients x1, x2 of Gold-SA and GoldS-PSO (the paper's eq. 26-28; numpy only).

One interval per run, narrowed after every evaluated point as in Tanyildizi
& Demir's reference code, batched over runs (docs/swarm.md).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TAU", "ONE_MINUS_TAU", "GoldenSection"]

TAU = (math.sqrt(5.0) - 1.0) / 2.0  # eq. (28)
ONE_MINUS_TAU = 1.0 - TAU
_EPS = float(np.finfo(float).eps)


class GoldenSection:
    """Golden-section coefficients x1, x2 of Gold-SA (eq. 26–28), one interval per run.

    The interval ``[a, b]`` (stored as ``a`` and its length ``L``) starts at
    ``[a0, b0] = [-pi, pi]``; ``x1 = a(1 - tau) + b tau`` and
    ``x2 = a tau + b(1 - tau)`` (eq. 26, 27).  After **each** evaluated point,
    as in Tanyildizi & Demir's reference code, the interval narrows by the
    factor tau: when the point improved the best so far, ``a <- x2`` (then
    ``x2 <- x1`` and x1 is recomputed), otherwise ``b <- x1`` (``x1 <- x2``,
    x2 recomputed).  When x1 and x2 have run together the interval is reset
    to ``a = -pi U``, ``b = pi U'`` (U, U' uniform).

    This is the reference code's rule written for eq. 26–27's labels (which
    swap x1 and x2 relative to that code): its mirror image x -> -x, and since
    only ``|x1 G - x2 X|`` is used, the search is the same.

    The reference code resets when ``x1 == x2`` in floating point.  Here the
    reset comes after the narrowing step at which ``x1 - x2 = (2 tau - 1) L``
    first drops to one ulp of the interval's magnitude, ``eps * max(|a|, |b|)``
    at its start: the same event up to a few steps, and, because both branches
    shrink L by tau, known in advance.  So an iteration's N sequential
    narrowings are a masked sum of ``tau**j`` per run (array operations), split
    only where a reset falls (about every 70 points).
    """

    def __init__(self, R: int, N: int, rng: np.random.Generator, a0: float = -math.pi, b0: float = math.pi):
        self.rng = rng
        self.a = np.full(R, float(a0))
        self.L = np.full(R, float(b0) - float(a0))
        self.left = self.steps_to_reset(self.a, self.L)
        self.tau_pow = np.cumprod(np.concatenate(([1.0], np.full(N, TAU))))  # tau**j, j = 0..N
        self._j = np.arange(N)
        self._zeros = np.zeros(N)  # scratch of narrow_one, kept all zero between calls
        self._tpl = self.tau_pow.tolist()

    @staticmethod
    def steps_to_reset(a: np.ndarray, L: np.ndarray) -> np.ndarray:
        """Narrowing steps an interval ``[a, a + L]`` lasts before its reset (>= 1)."""
        M = np.maximum(np.abs(a), np.abs(a + L))
        ok = (L > 0) & (M > 0)  # a degenerate interval resets at once
        ratio = np.where(ok, (2.0 * TAU - 1.0) * L / (_EPS * np.where(ok, M, 1.0)), 1.0)
        n = np.ceil(np.log(np.maximum(ratio, 1.0)) / -math.log(TAU))
        return np.maximum(n, 1.0).astype(np.int64)

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Current ``(x1, x2)``, each of shape (R,)."""
        return self.a + TAU * self.L, self.a + ONE_MINUS_TAU * self.L

    def coefficients_one(self) -> tuple[float, float]:
        """:meth:`coefficients` of run 0 as Python floats (same arithmetic)."""
        a, L = float(self.a[0]), float(self.L[0])
        return a + TAU * L, a + ONE_MINUS_TAU * L

    def narrow(self, improved: np.ndarray) -> None:
        """Apply the sequential narrowing for flags ``improved`` of shape (R, N) (True = new best)."""
        R, N = improved.shape
        if R == 1:
            self.narrow_one(improved[0])
            return
        tp = self.tau_pow
        if (self.left > N).all():  # no reset inside these N points
            S = (improved * tp[:N]).sum(axis=1)
            self.a += (ONE_MINUS_TAU * self.L) * S
            self.L *= tp[N]
            self.left -= N
            return
        a, L, left = self.a, self.L, self.left
        start = np.zeros(R, dtype=np.int64)  # first flag of the current interval
        while True:
            e = self._j[None, :] - start[:, None]  # exponent of tau inside the current interval
            seg = (e >= 0) & (e < left[:, None]) & improved
            np.maximum(e, 0, out=e)
            S = np.where(seg, tp[e], 0.0).sum(axis=1)
            used = np.minimum(left, N - start)
            a += (ONE_MINUS_TAU * L) * S
            L *= tp[used]
            left -= used
            reset = left == 0
            if not reset.any():
                return
            k = np.nonzero(reset)[0]
            u = self.rng.random((k.size, 2))
            a[k] = -math.pi * u[:, 0]
            L[k] = math.pi * (u[:, 0] + u[:, 1])
            left[k] = self.steps_to_reset(a[k], L[k])
            start = np.where(reset, start + used, N)  # rows without a reset are done
            if (start >= N).all():
                return

    def narrow_one(self, improved: np.ndarray | None, N: int | None = None) -> None:
        """:meth:`narrow` for one run, in Python scalars; bit-identical to the batched path.

        ``improved`` of shape (N,), or None for N points none of which
        improved.  A masked sum with at most two nonzero terms is exact in
        any order, so it is done in Python; with more, it runs over a
        length-N array with the same element positions as the batched path
        (numpy's pairwise summation depends on them).  A reset draws the same
        two uniforms and counts its steps with the same ``np.log``.
        """
        if improved is None:
            pos: list[int] = []
        else:
            N = improved.size
            pos = np.flatnonzero(improved).tolist()
        assert N is not None
        tp = self._tpl
        a, L, left = float(self.a[0]), float(self.L[0]), int(self.left[0])
        start = 0
        while True:
            used = min(left, N - start)
            end = start + used
            seg = [p - start for p in pos if start <= p < end]
            if not seg:
                S = 0.0
            elif len(seg) == 1:
                S = tp[seg[0]]
            elif len(seg) == 2:
                S = tp[seg[0]] + tp[seg[1]]
            else:
                buf = self._zeros if self._zeros.size == N else np.zeros(N)
                np.multiply(improved[start:end], self.tau_pow[:used], out=buf[start:end])  # type: ignore[index]
                S = float(buf.sum())
                buf[start:end] = 0.0
            a += (ONE_MINUS_TAU * L) * S
            L *= tp[used]
            left -= used
            if left:
                break
            u = self.rng.random((1, 2))
            a = -math.pi * float(u[0, 0])
            L = math.pi * (float(u[0, 0]) + float(u[0, 1]))
            left = self._steps_to_reset_one(a, L)
            start = end
            if start >= N:
                break
        self.a[0], self.L[0], self.left[0] = a, L, left

    @staticmethod
    def _steps_to_reset_one(a: float, L: float) -> int:
        """:meth:`steps_to_reset` for one interval (same arithmetic, same ``np.log``)."""
        M = max(abs(a), abs(a + L))
        ratio = (2.0 * TAU - 1.0) * L / (_EPS * M) if (L > 0 and M > 0) else 1.0
        n = math.ceil(float(np.log(max(ratio, 1.0))) / -math.log(TAU))
        return max(int(n), 1)
