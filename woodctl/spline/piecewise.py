"""``PiecewisePolynomial``: joint trajectories sharing break points, with exact peaks (numpy only).

Each piece is a polynomial in local time ``tau = t - breaks[m]``.  Peaks of
``|q^(nu)|`` and the position range come from :mod:`woodctl.spline.poly`
(roots, never samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .poly import poly_abs_max, poly_min_max, polyder, polyval

__all__ = ["PiecewisePolynomial"]


@dataclass(frozen=True)
class PiecewisePolynomial:
    """``J`` joint trajectories sharing break points; each piece a polynomial.

    Parameters
    ----------
    breaks : ndarray, shape (M+1,)
        Strictly increasing piece boundaries, seconds.
    coeffs : ndarray, shape (J, M, K)
        ``q_j(t) = sum_k coeffs[j, m, k] * (t - breaks[m])**k`` on piece ``m``
        (units of the joint: m or rad).
    """

    breaks: np.ndarray
    coeffs: np.ndarray

    def __post_init__(self) -> None:
        b = np.asarray(self.breaks, dtype=float)
        c = np.asarray(self.coeffs, dtype=float)
        if b.ndim != 1 or b.size < 2 or not np.all(np.diff(b) > 0):
            raise ValueError("breaks must be a strictly increasing 1-D array of length >= 2")
        if c.ndim != 3 or c.shape[1] != b.size - 1:
            raise ValueError(f"coeffs must have shape (J, {b.size - 1}, K), got {c.shape}")
        object.__setattr__(self, "breaks", b)
        object.__setattr__(self, "coeffs", c)

    @property
    def n_joints(self) -> int:
        """Number of joints ``J``."""
        return self.coeffs.shape[0]

    @property
    def durations(self) -> np.ndarray:
        """Piece durations, shape (M,), seconds."""
        return np.diff(self.breaks)

    @property
    def duration(self) -> float:
        """Total duration ``breaks[-1] - breaks[0]``, seconds."""
        return float(self.breaks[-1] - self.breaks[0])

    def derivative(self, nu: int = 1) -> PiecewisePolynomial:
        """The ``nu``-th time derivative as a new piecewise polynomial."""
        c = self.coeffs
        if nu >= c.shape[-1]:
            return PiecewisePolynomial(self.breaks, np.zeros(c.shape[:2] + (1,)))
        return PiecewisePolynomial(self.breaks, polyder(c, nu))

    def __call__(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """Evaluate the ``nu``-th derivative.

        Parameters
        ----------
        t : float or ndarray, shape (N,)
            Times in seconds; values outside the breaks are clamped to them
            (the trajectory holds its end points, derivatives extrapolate the
            end pieces' values at the boundary).
        nu : int
            Derivative order (0 position, 1 velocity, 2 acceleration, 3 jerk).

        Returns
        -------
        ndarray, shape (J,) for scalar ``t`` or (N, J)
        """
        scalar = np.ndim(t) == 0
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), self.breaks[0], self.breaks[-1])
        m = np.clip(np.searchsorted(self.breaks, tt, side="right") - 1, 0, self.breaks.size - 2)
        tau = tt - self.breaks[m]
        c = self.coeffs if nu == 0 else self.derivative(nu).coeffs
        out = polyval(np.transpose(c[:, m, :], (1, 0, 2)), tau[:, None])
        return out[0] if scalar else out

    def piece_peaks(self, max_order: int = 3) -> np.ndarray:
        """Exact per-piece maxima of ``|q^(nu)|`` for ``nu = 1..max_order``.

        Returns
        -------
        ndarray, shape (J, M, max_order)
            ``[..., 0]`` velocity, ``[..., 1]`` acceleration, ``[..., 2]`` jerk.
        """
        T = np.broadcast_to(self.durations, self.coeffs.shape[:2])
        outs = []
        for nu in range(1, max_order + 1):
            c = polyder(self.coeffs, nu) if nu < self.coeffs.shape[-1] else np.zeros(self.coeffs.shape[:2] + (1,))
            outs.append(poly_abs_max(c, T))
        return np.stack(outs, axis=-1)

    def peaks(self, max_order: int = 3) -> np.ndarray:
        """Exact maxima of ``|v|, |a|, |j|`` per joint over the whole trajectory, shape (J, max_order)."""
        return self.piece_peaks(max_order).max(axis=1)

    def position_range(self) -> np.ndarray:
        """Exact smallest and largest position per joint over the whole trajectory, shape (J, 2).

        At the piece ends and the real roots of the velocity inside each piece (never sampled).
        """
        lo, hi = poly_min_max(self.coeffs, np.broadcast_to(self.durations, self.coeffs.shape[:2]))
        return np.stack([lo.min(axis=1), hi.max(axis=1)], axis=-1)

    def continuity_defect(self, max_order: int = 2) -> np.ndarray:
        """Largest jump of ``q^(nu)`` at interior breaks, ``nu = 0..max_order``, shape (J, max_order+1)."""
        J, M, _ = self.coeffs.shape
        out = np.zeros((J, max_order + 1))
        if M < 2:
            return out
        T = self.durations[:-1]
        for nu in range(max_order + 1):
            c = polyder(self.coeffs, nu) if nu else self.coeffs
            if c.shape[-1] == 0:
                continue
            end = polyval(c[:, :-1, :], T[None, :])
            start = c[:, 1:, 0]
            out[:, nu] = np.abs(end - start).max(axis=1)
        return out
