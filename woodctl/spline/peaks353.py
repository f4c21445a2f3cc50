"""``Peaks353``: the swarm objectives' hot path, exact |v| and |a| peaks of the 3-5-3 spline (numpy only).

For fixed path points the middle quintic's coefficients are linear in a
basis of the segment-time ratios, so one matrix product per batch gives every
coefficient the peak search needs; the roots come from closed forms.  The
derivation and the layout of the coefficient matrix are in ``docs/spline.md``.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np

from .construct353 import check_four_points, quintic_basis
from .poly import poly_abs_max

__all__ = ["Peaks353"]

# Rows of the coefficient matrix ``W`` (each a slab of J rows, one per joint): ``W @ phi`` gives, per
# candidate time, every number of the peak search that is linear in phi = (1, rho1, rho3, rho1^2, rho3^2).
#: Horner coefficients of ``n'`` (velocity candidates) and ``n''`` (acceleration candidates), replicated once
#: per root candidate (3 velocity, 2 acceleration): the ``u^3``, ``u^2``, ``u^1`` and ``u^0`` blocks.
ROWS_C3, ROWS_C2, ROWS_C1, ROWS_C0 = slice(0, 5), slice(5, 10), slice(10, 15), slice(15, 20)
#: ``lower * (1, rho1, rho3)``: the lower time bound, reduced together with the peaks by :meth:`Peaks353.scale`.
ROWS_FLOOR = slice(20, 23)
#: ``n'(0), n'(1)``: velocity at the quintic's ends (the junctions).
ROWS_VEL_ENDS = slice(23, 25)
#: the ``u^4`` Horner coefficient per candidate; Horner's result replaces it in place (the value block).
ROWS_VALUES = slice(25, 30)
#: ``n''(0), n''(1)``: acceleration at the quintic's ends.
ROWS_ACC_ENDS = slice(30, 32)
#: ``A3``, the top coefficient of the acceleration cubic ``n''`` (the monic divisor).
ROW_DIVISOR = 32
#: ``A3 (b/3, c/3, c/6, -d/2)`` of the monic acceleration cubic ``u^3 + b u^2 + c u + d``.
ROWS_NUMERATORS = slice(33, 37)
#: Number of slabs.
N_SLABS = 37
#: What the kernel returns: ``|n'|`` at 5 candidates (ends, 3 roots), then ``|n''|`` at 4 (2 roots, ends).
ROWS_OUT = slice(23, 32)
OUT_VEL, OUT_ACC = slice(0, 5), slice(5, 9)
#: ``|n''|`` candidates inside the matrix (square-rooted in place by :meth:`Peaks353.scale_T`).
ROWS_ACC_OUT = slice(28, 32)
#: Floor and every candidate value: their maximum over rows is the scale factor times t2.
ROWS_SCALE = slice(20, 32)


class _Views(NamedTuple):
    """Named views into the scratch arrays of one batch size (see :class:`_Work353`)."""

    rho: np.ndarray  # (2, n) rho1 = t2/t1, rho3 = t2/t3 (phi rows 1, 2)
    rho2: np.ndarray  # (2, n) their squares (phi rows 3, 4)
    num: np.ndarray  # (4, J, n) ROWS_NUMERATORS
    div: np.ndarray  # (J, n) ROW_DIVISOR
    D: np.ndarray  # (4, J, n) b/3, c/3, c/6, -d/2 of the monic acceleration cubic
    Dflat: np.ndarray  # b/3 and c/3 flattened (the degeneracy test)
    b3: np.ndarray
    c3: np.ndarray
    c6: np.ndarray
    hd: np.ndarray
    X: tuple  # X0..X4: roots of the depressed cubic (3) and of its derivative (+-m)
    C: tuple  # ROWS_C3, ROWS_C2, ROWS_C1, ROWS_C0 views
    val: np.ndarray  # ROWS_VALUES
    out: np.ndarray  # ROWS_OUT
    tmp: tuple  # 7 scratch (J, n) arrays


class _Work353:
    """Scratch arrays (and named views into them) of :class:`Peaks353` for one batch size ``n``."""

    def __init__(self, J: int, n: int):
        self.phi = phi = np.empty((5, n))
        phi[0] = 1.0
        self.M = M = np.empty((N_SLABS, J, n))
        self.M2 = M.reshape(N_SLABS * J, n)
        self.D = D = np.empty((4, J, n))
        self.X = X = np.empty((5, J, n))
        self.U = np.empty((5, J, n))
        self.views = _Views(
            rho=phi[1:3],
            rho2=phi[3:5],
            num=M[ROWS_NUMERATORS],
            div=M[ROW_DIVISOR],
            D=D,
            Dflat=D.reshape(-1)[: 2 * J * n],
            b3=D[0],
            c3=D[1],
            c6=D[2],
            hd=D[3],
            X=tuple(X),
            C=(M[ROWS_C3], M[ROWS_C2], M[ROWS_C1], M[ROWS_C0]),
            val=M[ROWS_VALUES],
            out=M[ROWS_OUT],
            tmp=tuple(np.empty((J, n)) for _ in range(7)),
        )
        self.acc = M[ROWS_ACC_OUT]  # |n''| at the two acceleration candidates and u = 0, 1
        self.floor_and_values = self.M2[ROWS_SCALE.start * J : ROWS_SCALE.stop * J]


class Peaks353:
    """Fast exact ``|v|``/``|a|`` peaks of the rest-to-rest 3-5-3 spline for fixed path points.

    The hot path of the swarm objectives.  The cubic segments' ``|v|`` and
    ``|a|`` peak at the junctions, which are the quintic's ends, so the peaks
    are the quintic's over ``u in [0, 1]``: at the ends and at the roots of its
    second derivative (velocity) and third derivative (acceleration).  One
    matrix product per batch gives every coefficient the root search needs
    (they are linear in the time-ratio basis); the acceleration cubic is solved
    in closed form (Cardano without cancellation, or the trigonometric form,
    whose derivative's roots come with it), and near-degenerate candidates go
    to the general companion-root solver (:func:`poly_abs_max`).  About 45
    numpy calls per batch, no Python loop over candidates or joints.  The
    derivation and the layout of the coefficient matrix: ``docs/spline.md``.

    Not re-entrant across threads for the same instance and batch size
    (scratch arrays are reused); every returned array is fresh.

    Parameters
    ----------
    waypoints : ndarray, shape (4, J)
    v_max, a_max : ndarray, shape (J,), optional
        When given, the call returns peak/limit ratios instead of peaks (the
        limits are folded into the coefficient matrix: no extra work).
    lower : float, optional
        The lower bound of the segment times, folded into :meth:`scale`.

    """

    #: monic-cubic coefficient size above which a candidate goes to the general solver
    DEGENERATE = 1e3

    def __init__(
        self,
        waypoints: np.ndarray,
        v_max: np.ndarray | None = None,
        a_max: np.ndarray | None = None,
        lower: float | None = None,
    ):
        q = check_four_points(waypoints)
        J = q.shape[1]
        b1, b2, c3, c4, c5 = quintic_basis(q)  # rows: basis (1, rho1, rho1^2, rho3, rho3^2); columns: joints
        vs = np.ones(J) if v_max is None else 1.0 / np.asarray(v_max, dtype=float)
        as_ = np.ones(J) if a_max is None else 1.0 / np.asarray(a_max, dtype=float)
        # n'(u) / v_max = V0 + V1 u + V2 u^2 + V3 u^3 + V4 u^4, each V_k of shape (5 basis, J)
        V = [c * vs for c in (b1, 2 * b2, 3 * c3, 4 * c4, 5 * c5)]
        V = [v[[0, 1, 3, 2, 4]] for v in V]  # basis order used by __call__: (1, rho1, rho3, rho1^2, rho3^2)
        k = as_ / vs
        # n''(u) / a_max = A0 + A1 u + A2 u^2 + A3 u^3
        A = [k * V[1], 2 * k * V[2], 3 * k * V[3], 4 * k * V[4]]
        zero = np.zeros_like(A[0])
        horner = [V[p] for p in range(5)]
        acc = A + [zero]
        # candidate order in every block: 3 velocity roots, 2 acceleration roots
        blocks = {p: [horner[p]] * 3 + [acc[p]] * 2 for p in range(5)}
        # lower / min(t) = (lower / t2) max(1, rho1, rho3): three more rows, reduced together with the peaks
        lo = 0.0 if lower is None else float(lower)
        floor = [lo * (np.arange(5) == i)[:, None] * np.ones(J) for i in range(3)]
        slabs = (
            blocks[3]
            + blocks[2]
            + blocks[1]
            + blocks[0]  # ROWS_C3 .. ROWS_C0
            + floor  # ROWS_FLOOR
            + [V[0], sum(V)]  # ROWS_VEL_ENDS
            + blocks[4]  # ROWS_VALUES (top coefficient)
            + [A[0], sum(A)]  # ROWS_ACC_ENDS
            + [A[3]]  # ROW_DIVISOR
            + [A[2] / 3.0, A[1] / 3.0, A[1] / 6.0, -0.5 * A[0]]
        )  # ROWS_NUMERATORS
        Wt = np.stack(slabs)  # (N_SLABS, 5, J)
        assert Wt.shape[0] == N_SLABS
        self.J = J
        self._q = q
        self._limits = (v_max, a_max)
        self._Wt = np.ascontiguousarray(Wt.transpose(0, 2, 1).reshape(-1, 5))  # (S*J, 5)
        # joints that do not move have zero peaks; they are left out of the kernel
        self._lower = None if lower is None else lo
        self._active = np.nonzero(np.any(np.stack(V) != 0, axis=(0, 1)))[0]
        if self._active.size < J:
            self._Wt = np.ascontiguousarray(Wt[:, :, self._active].transpose(0, 2, 1).reshape(-1, 5))
        self._Ja = self._active.size
        self._poly = (np.stack(V, axis=-1), np.stack(A, axis=-1))  # (5 basis, J, K) for the fallback
        self._work: dict = {}

    # -- the kernel -------------------------------------------------------------------------
    def _workspace(self, n: int) -> _Work353:
        key = (n, threading.get_ident())
        w = self._work.get(key)
        if w is None:
            if len(self._work) > 8:
                self._work.clear()
            w = self._work[key] = _Work353(self._Ja, n)
        return w

    def _kernel(self, tT: np.ndarray, ws: _Work353) -> np.ndarray:
        """``|n'|`` and ``|n''|`` at every candidate, in ``ws.M[ROWS_OUT]`` (``OUT_VEL``, ``OUT_ACC``)."""
        v = ws.views
        rho, rho2, num, div, D, Dflat = v.rho, v.rho2, v.num, v.div, v.D, v.Dflat
        b3, c3, c6, hd, val, out = v.b3, v.c3, v.c6, v.hd, v.val, v.out
        X0, X1, X2, X3, X4 = v.X
        C3, C2, C1, C0 = v.C
        b3sq, mp3, hq, sq, m3, c, mc = v.tmp
        X, U = ws.X, ws.U
        np.divide(tT[1], tT[0::2], out=rho)  # rho1 = t2/t1, rho3 = t2/t3
        np.multiply(rho, rho, out=rho2)
        np.matmul(self._Wt, ws.phi, out=ws.M2)
        np.divide(num, div, out=D)  # b/3, c/3, c/6, -d/2 of the monic cubic
        deg = not (np.dot(Dflat, Dflat) <= self.DEGENERATE**2)  # some |b/3| or |c/3| may be large
        # depressed cubic x^3 - 3 mp3 x - 2 hq = 0, x = u + b/3
        np.multiply(b3, b3, out=b3sq)
        np.subtract(b3sq, c3, out=mp3)  # m^2 = -p/3
        np.subtract(c6, mp3, out=hq)
        hq *= b3
        hq += hd  # h = -q/2
        np.multiply(mp3, mp3, out=sq)
        sq *= mp3
        np.subtract(np.multiply(hq, hq, out=m3), sq, out=sq)  # disc = h^2 - m^6
        np.sqrt(sq, out=sq)  # NaN: three real roots
        # three real roots, trigonometric: 2 m cos(t), -m cos(t) +- sqrt(3) m sin(t); the jerk's roots are +-m
        np.sqrt(mp3, out=X3)  # m (NaN: one real root)
        np.negative(X3, out=X4)
        np.multiply(X3, mp3, out=m3)
        np.divide(hq, m3, out=c)  # cos(3t)
        np.fmin(c, 1.0, out=c)  # > 1: one real root, found by Cardano below
        np.arccos(c, out=c)  # (NaN, i.e. 0/0, is the triple root: 1, t = 0)
        c *= 1.0 / 3.0
        np.cos(c, out=c)
        np.multiply(X4, c, out=mc)  # -m cos
        np.multiply(mc, -2.0, out=X0)
        np.multiply(mc, mc, out=m3)
        np.subtract(mp3, m3, out=m3)
        m3 *= 3.0
        np.sqrt(m3, out=m3)  # sqrt(3) m sin
        np.add(m3, mc, out=X1)
        np.subtract(mc, m3, out=X2)
        # one real root, Cardano without cancellation: w = cbrt(h + sign(h) sqrt(disc)), x = w + m^2/w
        np.copysign(sq, hq, out=sq)
        sq += hq
        np.cbrt(sq, out=sq)
        np.divide(mp3, sq, out=mc)
        mc += sq
        np.fmax(X0, mc, out=X0)  # NaN where the other form applies
        np.subtract(X, b3, out=U)  # u = x - b/3
        np.fmin(U, 1.0, out=U)  # NaN -> 1: every candidate is in [0, 1]
        np.fmax(U, 0.0, out=U)
        # Horner on the replicated coefficients, in place in the value block
        val *= U
        val += C3
        val *= U
        val += C2
        val *= U
        val += C1
        val *= U
        val += C0
        np.abs(out, out=out)
        if deg:
            self._fix_degenerate(tT, D, out)
        return out

    def _fix_degenerate(self, tT: np.ndarray, D: np.ndarray, out: np.ndarray) -> None:
        """Recompute, with the general companion-root solver, the candidate times whose cubic is near-degenerate."""
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(D[:2]).max(axis=(0, 1)) <= self.DEGENERATE)  # (n,)
        cols = np.nonzero(bad & np.isfinite(tT).all(axis=0) & (tT > 0).all(axis=0))[0]
        if cols.size == 0:
            return
        phi = np.ones((cols.size, 5))
        r = tT[1, cols][:, None] / tT[0::2, cols].T
        phi[:, 1:3] = r
        phi[:, 3:5] = r * r
        V = np.einsum("nb,bjk->njk", phi, self._poly[0][:, self._active])  # (c, Ja, 5)
        A = np.einsum("nb,bjk->njk", phi, self._poly[1][:, self._active])  # (c, Ja, 4)
        vp = poly_abs_max(V, 1.0)
        ap = poly_abs_max(A, 1.0)
        out[:, :, cols] = 0.0
        out[OUT_VEL.start, :, cols] = vp
        out[OUT_ACC.start, :, cols] = ap

    # -- public -----------------------------------------------------------------------------
    def _prep(self, times: np.ndarray):
        t = np.asarray(times, dtype=float)
        lead = t.shape[:-1]
        t = t.reshape(-1, 3)
        return t, lead

    def __call__(self, times: np.ndarray) -> np.ndarray:
        """Peaks (or peak/limit ratios) for a batch of segment times.

        Parameters
        ----------
        times : ndarray, shape (..., 3)

        Returns
        -------
        ndarray, shape (..., J, 2)
            ``[..., 0]`` max ``|v|``, ``[..., 1]`` max ``|a|``.
        """
        t, lead = self._prep(times)
        n = t.shape[0]
        out = np.zeros((n, self.J, 2))
        if n == 0 or self._Ja == 0:
            return out.reshape(lead + (self.J, 2))
        tT = t.T
        ws = self._workspace(n)
        with np.errstate(all="ignore"):
            blk = self._kernel(tT, ws)
            inv = 1.0 / tT[1]
            vp = np.maximum.reduce(blk[OUT_VEL], axis=0) * inv  # (Ja, n)
            ap = np.maximum.reduce(blk[OUT_ACC], axis=0) * (inv * inv)
        if self._Ja == self.J:
            out[:, :, 0] = vp.T
            out[:, :, 1] = ap.T
        else:
            out[:, self._active, 0] = vp.T
            out[:, self._active, 1] = ap.T
        return out.reshape(lead + (self.J, 2))

    def basis(self, n: int) -> np.ndarray | None:
        """The ratio basis ``(1, rho1, rho3, rho1^2, rho3^2)`` of the last call with ``n`` candidates, (5, n).

        A view into scratch memory, valid until the next call with ``n``
        candidates in this thread; None when no such call ran the kernel.
        """
        w = self._work.get((n, threading.get_ident()))
        return None if w is None else w.phi

    def scale(self, times: np.ndarray) -> np.ndarray:
        """``s* = max_j max(v_j / v_max_j, sqrt(a_j / a_max_j))`` per candidate, shape (...).

        The factor of the scaling law (times ``s* t`` are exactly at the
        limits); needs ``v_max`` and ``a_max`` at construction.  With
        ``lower`` given at construction it is ``max(s*, lower / min(t))``,
        the smallest factor that also keeps every time ``>= lower``.
        """
        t, lead = self._prep(times)
        return self.scale_T(t.T).reshape(lead)

    def scale_T(self, tT: np.ndarray) -> np.ndarray:
        """:meth:`scale` for transposed times ``tT`` of shape (3, n) (a view of (n, 3) times is fine)."""
        n = tT.shape[1]
        if n == 0 or self._Ja == 0:
            if self._lower is None or n == 0:
                return np.zeros(n)
            return self._lower / tT.min(axis=0)
        ws = self._workspace(n)
        with np.errstate(all="ignore"):
            self._kernel(tT, ws)
            np.sqrt(ws.acc, out=ws.acc)
            s = np.maximum.reduce(ws.floor_and_values, axis=0)
            s /= tT[1]
        return s
