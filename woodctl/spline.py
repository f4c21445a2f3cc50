"""Piecewise polynomials with exact peaks, and the batched 3-5-3 construction.

Two layers:

* :class:`PiecewisePolynomial` — ``J`` joints sharing one set of breaks, each
  piece a polynomial in local time ``tau = t - breaks[m]`` with ascending power
  coefficients ``coeffs[j, m, k]``.  Evaluation and derivatives, and the exact
  maxima of ``|q^(nu)|`` per piece: the extremum of a polynomial on a closed
  interval is at an end point or at a real root of its derivative, and those
  roots come from companion-matrix eigenvalues polished by Newton steps.
  Never from samples.
* :func:`coeffs_353` and :func:`peaks_353` — the paper's equations (4)–(18)
  for a whole population of candidate segment times at once.  With
  rest-to-rest boundary conditions (14)–(15) the two cubics are fixed by their
  own end conditions, ``q1(tau) = q0 + (q1-q0) (tau/t1)^3`` and
  ``q3(tau) = q3 - (q3-q2) ((t3-tau)/t3)^3``, and the quintic is the quintic
  Hermite interpolant between the states they leave at the junctions.  This is
  the unique solution of the paper's 14×14 linear system (16)–(18), in closed
  form.  Peaks of the cubics are closed forms too; the quintic's velocity peak
  needs the roots of a cubic, solved in closed form (Cardano / trigonometric)
  and Newton-polished, all vectorised.

Only numpy is imported here.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Peaks353",
    "PiecewisePolynomial",
    "coeffs_353",
    "peaks_353",
    "poly_abs_max",
    "poly_min_max",
    "real_roots_cubic",
]


# ---------------------------------------------------------------------------
# batched polynomial helpers
# ---------------------------------------------------------------------------

def _polyval(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Evaluate ascending-coefficient polynomials ``c[..., k]`` at ``x[...]`` (Horner)."""
    out = np.zeros(np.broadcast_shapes(c.shape[:-1], x.shape))
    for k in range(c.shape[-1] - 1, -1, -1):
        out = out * x + c[..., k]
    return out


def _polyder(c: np.ndarray, nu: int = 1) -> np.ndarray:
    """Ascending coefficients of the ``nu``-th derivative (same trailing length minus nu)."""
    for _ in range(nu):
        k = np.arange(1, c.shape[-1], dtype=float)
        c = c[..., 1:] * k
    return c


def real_roots_cubic(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Candidate real roots of ``a x^3 + b x^2 + c x + d`` (batched, closed form).

    Parameters
    ----------
    a, b, c, d : ndarray, broadcastable, shape (...)
        Coefficients, highest power first.

    Returns
    -------
    ndarray, shape (..., 5)
        A superset of the real roots: the three cubic roots (Cardano when one
        is real, trigonometric when three are), and the two roots of the
        quadratic ``b x^2 + c x + d`` for the nearly-degenerate case ``a ≈ 0``.
        Non-real or undefined entries are replaced by 0.  Every entry is
        Newton-polished on the full cubic where that improves it.  The caller
        clips to its interval: extra candidates are harmless when the goal is
        a maximum over an interval.
    """
    a, b, c, d = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, b, c, d)))
    with np.errstate(all="ignore"):
        A = np.where(a == 0.0, 1.0, a)
        B, C, D = b / A, c / A, d / A
        p = C - B * B / 3.0
        q = 2.0 * B * B * B / 27.0 - B * C / 3.0 + D
        disc = 0.25 * q * q + p * p * p / 27.0
        sq = np.sqrt(np.maximum(disc, 0.0))
        one = np.cbrt(-0.5 * q + sq) + np.cbrt(-0.5 * q - sq)
        m = np.sqrt(np.maximum(-p / 3.0, 0.0))
        arg = np.where(m > 0, -0.5 * q / np.where(m > 0, m * m * m, 1.0), 0.0)
        phi = np.arccos(np.clip(arg, -1.0, 1.0)) / 3.0
        shift = -B / 3.0
        r0 = np.where(disc > 0, one, 2.0 * m * np.cos(phi)) + shift
        r1 = np.where(disc > 0, 0.0, 2.0 * m * np.cos(phi - 2.0 * np.pi / 3.0)) + shift
        r2 = np.where(disc > 0, 0.0, 2.0 * m * np.cos(phi + 2.0 * np.pi / 3.0)) + shift
        # quadratic fallback (a tiny or zero)
        Bq = np.where(b == 0.0, 1.0, b)
        dq = c * c - 4.0 * b * d
        sqq = np.sqrt(np.maximum(dq, 0.0))
        qq = -0.5 * (c + np.copysign(sqq, c))
        qq_safe = np.where(qq == 0.0, 1.0, qq)
        s0 = np.where(b != 0.0, qq / Bq, np.where(c != 0.0, -d / np.where(c == 0.0, 1.0, c), 0.0))
        s1 = np.where(qq != 0.0, d / qq_safe, 0.0)
        roots = np.stack([r0, r1, r2, s0, s1], axis=-1)
        roots = np.where(np.isfinite(roots), roots, 0.0)
        # Newton polish on the full cubic (two steps), keep a step only if it helps
        aa, bb, cc, dd = (v[..., None] for v in (a, b, c, d))
        for _ in range(2):
            f = ((aa * roots + bb) * roots + cc) * roots + dd
            fp = (3.0 * aa * roots + 2.0 * bb) * roots + cc
            step = np.where(fp != 0.0, f / np.where(fp == 0.0, 1.0, fp), 0.0)
            new = roots - step
            fn = ((aa * new + bb) * new + cc) * new + dd
            better = np.isfinite(new) & (np.abs(fn) <= np.abs(f))
            roots = np.where(better, new, roots)
    return roots


def _companion_roots(c: np.ndarray) -> np.ndarray:
    """Real parts of all complex roots of ascending polynomials ``c[..., k]`` (batched).

    Rows with a zero leading coefficient are handled by grouping on effective
    degree.  Returns shape (..., K-1); unused slots are 0.  Real parts of
    complex roots are kept as harmless extra candidates.
    """
    c = np.asarray(c, dtype=float)
    shape = c.shape[:-1]
    K = c.shape[-1]
    flat = c.reshape(-1, K)
    out = np.zeros((flat.shape[0], max(K - 1, 1)))
    scale = np.max(np.abs(flat), axis=1, keepdims=True)
    scale = np.where(scale == 0, 1.0, scale)
    nz = np.abs(flat) > 1e-14 * scale
    deg = np.where(nz.any(axis=1), K - 1 - np.argmax(nz[:, ::-1], axis=1), 0)
    for n in np.unique(deg):
        if n < 1:
            continue
        rows = np.nonzero(deg == n)[0]
        cc = flat[rows, : n + 1]
        monic = cc[:, :n] / cc[:, n : n + 1]
        comp = np.zeros((rows.size, n, n))
        comp[:, 0, :] = -monic[:, ::-1]
        if n > 1:
            comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
        ev = np.linalg.eigvals(comp).real
        # Newton polish of every candidate on the polynomial
        dc = _polyder(cc[:, None, :])
        for _ in range(3):
            f = _polyval(cc[:, None, :], ev)
            fp = _polyval(dc, ev)
            with np.errstate(all="ignore"):
                new = ev - np.where(fp != 0, f / np.where(fp == 0, 1.0, fp), 0.0)
            fn = _polyval(cc[:, None, :], new)
            ev = np.where(np.isfinite(new) & (np.abs(fn) <= np.abs(f)), new, ev)
        out[rows, :n] = ev
    return out.reshape(*shape, out.shape[-1])


def poly_abs_max(c: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Exact ``max |p(tau)|`` over ``tau in [0, T]`` for ascending polynomials ``c``.

    Parameters
    ----------
    c : ndarray, shape (..., K)
        Ascending power coefficients.
    T : ndarray, shape (...) or broadcastable
        Interval lengths (> 0).

    Returns
    -------
    ndarray, shape (...)
        The maximum of ``|p|``: over the end points and the real roots of
        ``p'`` inside the interval (companion eigenvalues, Newton-polished).
    """
    c = np.asarray(c, dtype=float)
    T = np.broadcast_to(np.asarray(T, dtype=float), c.shape[:-1])
    cand = [np.zeros(c.shape[:-1]), T]
    if c.shape[-1] >= 3:
        r = _companion_roots(_polyder(c))
        cand.append(np.clip(r, 0.0, T[..., None]))
    pts = np.concatenate([x[..., None] if x.ndim == c.ndim - 1 else x for x in cand], axis=-1)
    vals = np.abs(_polyval(c[..., None, :], pts))
    return vals.max(axis=-1)


def poly_min_max(c: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``min p`` and ``max p`` over ``tau in [0, T]`` for ascending polynomials ``c``.

    Parameters
    ----------
    c : ndarray, shape (..., K)
        Ascending power coefficients.
    T : ndarray, shape (...) or broadcastable
        Interval lengths (> 0).

    Returns
    -------
    lo, hi : ndarray, shape (...)
        Over the end points and the real roots of ``p'`` inside the interval
        (companion eigenvalues, Newton-polished).
    """
    c = np.asarray(c, dtype=float)
    T = np.broadcast_to(np.asarray(T, dtype=float), c.shape[:-1])
    pts = [np.zeros(c.shape[:-1] + (1,)), T[..., None]]
    if c.shape[-1] >= 3:
        pts.append(np.clip(_companion_roots(_polyder(c)), 0.0, T[..., None]))
    vals = _polyval(c[..., None, :], np.concatenate(pts, axis=-1))
    return vals.min(axis=-1), vals.max(axis=-1)


# ---------------------------------------------------------------------------
# PiecewisePolynomial
# ---------------------------------------------------------------------------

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

    def derivative(self, nu: int = 1) -> "PiecewisePolynomial":
        """The ``nu``-th time derivative as a new piecewise polynomial."""
        c = self.coeffs
        if nu >= c.shape[-1]:
            return PiecewisePolynomial(self.breaks, np.zeros(c.shape[:2] + (1,)))
        return PiecewisePolynomial(self.breaks, _polyder(c, nu))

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
        out = _polyval(np.transpose(c[:, m, :], (1, 0, 2)), tau[:, None])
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
            c = _polyder(self.coeffs, nu) if nu < self.coeffs.shape[-1] else np.zeros(self.coeffs.shape[:2] + (1,))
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
            c = _polyder(self.coeffs, nu) if nu else self.coeffs
            if c.shape[-1] == 0:
                continue
            end = _polyval(c[:, :-1, :], T[None, :])
            start = c[:, 1:, 0]
            out[:, nu] = np.abs(end - start).max(axis=1)
        return out


# ---------------------------------------------------------------------------
# 3-5-3, batched over candidates
# ---------------------------------------------------------------------------

def junction_states(t1, t3, q):
    """Velocity and acceleration where the two cubics of a rest-to-rest 3-5-3 meet the quintic.

    Plain arithmetic only, so it works on numpy arrays and on CasADi symbols
    (``woodctl.reference``).  ``q`` indexes the four path points.

    Returns
    -------
    d1, d3, v0, a0, v1, a1
        Displacements of segments 1 and 3, and velocity/acceleration at the
        start (``v0, a0``) and end (``v1, a1``) of the quintic.
    """
    d1 = q[1] - q[0]
    d3 = q[3] - q[2]
    return d1, d3, 3.0 * d1 / t1, 6.0 * d1 / (t1 * t1), 3.0 * d3 / t3, -6.0 * d3 / (t3 * t3)


def _states_353(times: np.ndarray, q: np.ndarray):
    """Junction states of the rest-to-rest 3-5-3 spline for times (..., 3), q (4, J), broadcast to (..., J)."""
    t1, t2, t3 = (times[..., i, None] for i in range(3))
    return (t1, t2, t3) + junction_states(t1, t3, q)


def _quintic_normalized(t2, p0, p1, v0, a0, v1, a1):
    """Quintic Hermite in normalized time ``u = tau/t2``: coefficients n0..n5 (units of q)."""
    T = t2
    b1 = v0 * T
    b2 = 0.5 * a0 * T * T
    d = p1 - p0 - b1 - b2
    e = (v1 - v0 - a0 * T) * T
    f = (a1 - a0) * T * T
    c3 = 10.0 * d - 4.0 * e + 0.5 * f
    c4 = -15.0 * d + 7.0 * e - f
    c5 = 6.0 * d - 3.0 * e + 0.5 * f
    return b1, b2, c3, c4, c5


def coeffs_353(times: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Coefficients of the rest-to-rest 3-5-3 spline, equations (4)–(18), batched.

    Parameters
    ----------
    times : ndarray, shape (..., 3)
        Segment durations ``t1, t2, t3`` in seconds (> 0), any leading batch shape.
    waypoints : ndarray, shape (4, J)
        Joint values at the four path points (m or rad).

    Returns
    -------
    ndarray, shape (..., J, 3, 6)
        Ascending power coefficients in local time of each segment; the cubic
        segments have zeros in ``k = 4, 5``.  Velocity and acceleration are 0
        at both ends and continuous at the two junctions.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(waypoints, dtype=float)
    if q.ndim != 2 or q.shape[0] != 4:
        raise ValueError(f"3-5-3 needs exactly 4 path points, waypoints shape {q.shape}")
    t1, t2, t3, d1, d3, v0, a0, v1, a1 = _states_353(times, q)
    b1, b2, c3, c4, c5 = _quintic_normalized(t2, q[1], q[2], v0, a0, v1, a1)
    shape = np.broadcast_shapes(t1.shape, q[0].shape)
    out = np.zeros(shape + (3, 6))
    out[..., 0, 0] = q[0]
    out[..., 0, 3] = d1 / (t1 * t1 * t1)
    out[..., 1, 0] = q[1]
    out[..., 1, 1] = b1 / t2
    out[..., 1, 2] = b2 / (t2 * t2)
    t2_3 = t2 * t2 * t2
    out[..., 1, 3] = c3 / t2_3
    out[..., 1, 4] = c4 / (t2_3 * t2)
    out[..., 1, 5] = c5 / (t2_3 * t2 * t2)
    # segment 3: q3(tau) = q3 + c (t3 - tau)^3 with c = (q2 - q3)/t3^3, expanded
    c = -d3 / (t3 * t3 * t3)
    out[..., 2, 0] = q[2]
    out[..., 2, 1] = -3.0 * c * t3 * t3
    out[..., 2, 2] = 3.0 * c * t3
    out[..., 2, 3] = -c
    return out


def _cubic_candidates(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> list[np.ndarray]:
    """Candidate real roots of ``A u^3 + B u^2 + C u + D`` (hot path, no Newton steps).

    Returns a list of arrays (same shape as the inputs) that contains every
    real root; entries may be NaN or spurious real numbers (harmless: the
    caller clips to its interval and takes an NaN-ignoring maximum).  Root
    errors of order sqrt(eps) near double roots do not matter for peak
    values: at a critical point the value is stationary, so the value error
    is quadratic in the root error.  Call under ``np.errstate(all="ignore")``.
    When ``|A|`` is tiny against the other coefficients (nearly quadratic)
    the quadratic's roots are appended (list length 7 instead of 4).
    """
    Bn, Cn, Dn = B / A, C / A, D / A
    Bn3 = Bn * (1.0 / 3.0)
    p = Cn - Bn * Bn3
    q = Bn3 * (Bn3 * Bn * (2.0 / 3.0) - Cn) + Dn
    hq = -0.5 * q
    p3 = p * (1.0 / 3.0)
    sq = np.sqrt(hq * hq + p3 * p3 * p3)            # NaN when three real roots
    one = np.cbrt(hq + sq) + np.cbrt(hq - sq) - Bn3
    m = np.sqrt(-p3)                                # NaN when p > 0 (then one real root)
    phi = np.arccos(np.minimum(np.maximum(hq / (m * m * m), -1.0), 1.0)) * (1.0 / 3.0)
    c, s = np.cos(phi), np.sin(phi)
    mc, ms = m * c, (m * 1.7320508075688772) * s    # 2m cos(phi -+ 2pi/3) = -m c +- sqrt3 m s
    out = [one, 2.0 * mc - Bn3, ms - mc - Bn3, -ms - mc - Bn3]
    if not (np.abs(Bn).max() <= 1e7 and np.abs(Cn).max() <= 1e7 and np.abs(Dn).max() <= 1e7):
        dq = np.sqrt(C * C - 4.0 * B * D)           # nearly quadratic somewhere: add its roots
        out += [(-C + dq) / (2.0 * B), (-C - dq) / (2.0 * B), -D / C]
    return out


def peaks_353(times: np.ndarray, waypoints: np.ndarray, jerk: bool = False) -> np.ndarray:
    """Exact peaks of ``|v|``, ``|a|`` (and ``|j|``) of the 3-5-3 spline, batched.

    Parameters
    ----------
    times : ndarray, shape (..., 3)
        Segment durations, seconds.
    waypoints : ndarray, shape (4, J)
        Path points per joint.
    jerk : bool
        Also return the jerk peak.

    Returns
    -------
    ndarray, shape (..., J, 2) or (..., J, 3)
        Maxima over the whole trajectory of ``|v|`` (unit/s), ``|a|`` (unit/s²)
        [and ``|j|`` (unit/s³)], from closed-form roots: the cubic segments are
        monotone in ``|v|`` and ``|a|`` (peaks at the junction), the quintic's
        velocity extrema are the roots of its (cubic) acceleration, its
        acceleration extrema the roots of its (quadratic) jerk, its jerk
        extrema the root of its (linear) snap.  End points are always
        candidates, so the result is never NaN for finite input.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(waypoints, dtype=float)
    t1, t2, t3, d1, d3, v0, a0, v1, a1 = _states_353(times, q)
    b1, b2, c3, c4, c5 = _quintic_normalized(t2, q[1], q[2], v0, a0, v1, a1)
    inv_t2 = 1.0 / t2
    # velocity: n'(u) = b1 + 2 b2 u + 3 c3 u^2 + 4 c4 u^3 + 5 c5 u^4, critical where n''(u) = 0
    k1, k2, k3, k4 = 2.0 * b2, 3.0 * c3, 4.0 * c4, 5.0 * c5
    vmax = np.maximum(np.abs(v0), np.abs(v1))
    with np.errstate(all="ignore"):
        for u in _cubic_candidates(20.0 * c5, 12.0 * c4, 6.0 * c3, 2.0 * b2):
            u = np.clip(u, 0.0, 1.0)
            vmax = np.fmax(vmax, np.abs(b1 + u * (k1 + u * (k2 + u * (k3 + u * k4)))) * inv_t2)
    # acceleration: n''(u) = 2 b2 + 6 c3 u + 12 c4 u^2 + 20 c5 u^3, critical where its derivative is 0
    e1, e2, e3 = 6.0 * c3, 12.0 * c4, 20.0 * c5
    amax = np.maximum(np.abs(a0), np.abs(a1))
    inv_t2s = inv_t2 * inv_t2
    with np.errstate(all="ignore"):
        A, Bq, C = 60.0 * c5, 24.0 * c4, 6.0 * c3
        dq = np.sqrt(Bq * Bq - 4.0 * A * C)
        inv2a = 0.5 / A
        for u in ((-Bq + dq) * inv2a, (-Bq - dq) * inv2a, -C / Bq):
            u = np.clip(u, 0.0, 1.0)
            amax = np.fmax(amax, np.abs(k1 + u * (e1 + u * (e2 + u * e3))) * inv_t2s)
    if not jerk:
        return np.stack([vmax, amax], axis=-1)
    with np.errstate(all="ignore"):
        uj = np.clip(-c4 / (5.0 * c5), 0.0, 1.0)
    jq = lambda x: 6.0 * c3 + x * (24.0 * c4 + x * 60.0 * c5)  # noqa: E731
    j2 = np.fmax(np.maximum(np.abs(jq(0.0)), np.abs(jq(1.0))), np.abs(jq(uj))) * (inv_t2s * inv_t2)
    j1 = 6.0 * np.abs(d1) / (t1 * t1 * t1)
    j3 = 6.0 * np.abs(d3) / (t3 * t3 * t3)
    jmax = np.maximum(np.maximum(j1, j3), j2)
    return np.stack([vmax, amax, jmax], axis=-1)


class _Work353:
    """Scratch arrays (and views into them) of :class:`Peaks353` for one batch size ``n``."""

    def __init__(self, S: int, J: int, n: int):
        self.phi = phi = np.empty((5, n))
        phi[0] = 1.0
        self.M = M = np.empty((S, J, n))
        self.M2 = M.reshape(S * J, n)
        self.D = D = np.empty((4, J, n))
        self.X = X = np.empty((5, J, n))
        self.U = np.empty((5, J, n))
        w = [np.empty((J, n)) for _ in range(7)]
        self.views = (phi[1:3], phi[3:5], M[33:37], M[32], D, D.reshape(-1)[: 2 * J * n], D[0], D[1], D[2], D[3],
                      X[0], X[1], X[2], X[3], X[4], M[0:5], M[5:10], M[10:15], M[15:20], M[25:30], M[23:32],
                      *w)
        self.acc = M[28:32]                       # |n''| at the two acceleration candidates and u = 0, 1
        self.floor_and_values = self.M2[20 * J:32 * J]


class Peaks353:
    """Fast exact ``|v|``/``|a|`` peaks of the rest-to-rest 3-5-3 spline for fixed path points.

    The hot path of the swarm objectives.  With ``rho1 = t2/t1`` and
    ``rho3 = t2/t3``, the normalized quintic ``n(u)`` (``u = tau/t2``) of the
    middle segment has coefficients that are *linear* in the basis
    ``phi = (1, rho1, rho3, rho1^2, rho3^2)``:

    ``b1 = 3 D1 rho1``, ``b2 = 3 D1 rho1^2``, ``d = D2 - b1 - b2``,
    ``e = 3 D3 rho3 - 3 D1 rho1 - 6 D1 rho1^2``, ``f = -6 D1 rho1^2 - 6 D3 rho3^2``,
    ``c3 = 10d - 4e + f/2``, ``c4 = -15d + 7e - f``, ``c5 = 6d - 3e + f/2``

    (``D_k`` the joint's displacement over segment k).  The cubic segments'
    ``|v|`` and ``|a|`` are monotone and peak at the junctions, which are the
    quintic's end points ``u = 0, 1``; so the trajectory's peaks are the
    quintic's over ``[0, 1]`` including end points:
    ``v_peak = max |n'(u)| / t2`` over ``u`` in {0, 1, roots of n''} and
    ``a_peak = max |n''(u)| / t2^2`` over ``u`` in {0, 1, roots of n'''}.

    How a call is organised (about 45 numpy calls for the whole batch, no
    Python loop over candidates or joints):

    * **one matrix product** gives, for every joint and candidate time, every
      number the rest needs that is linear in ``phi``: the Horner
      coefficients of ``n'`` and ``n''`` already replicated once per root
      candidate (so the evaluation runs on flat contiguous arrays, no
      broadcasting), the end-point values ``n'(0), n'(1), n''(0), n''(1)``,
      and the numerators of the monic acceleration cubic;
    * the acceleration cubic ``n''`` is solved in closed form in depressed
      form ``x = u + b/3``: Cardano (the cancellation-free variant
      ``w = cbrt(h + sign(h) sqrt(disc))``, ``x = w + m^2/w``) for its one real
      root when ``disc > 0``, and the trigonometric form ``2 m cos(theta)``,
      ``-m cos(theta) +- sqrt(3) m sin(theta)`` for three real roots; the
      critical points of ``n''`` (the roots of the jerk) are exactly
      ``x = +-m`` of the same depressed cubic, so the acceleration
      candidates cost one negation;
    * candidates that do not exist are NaN; the clip to ``[0, 1]`` uses
      ``fmin``/``fmax``, which map NaN to the end point ``u = 1``, so every
      candidate is a point of ``[0, 1]``: extra ones are harmless for a
      maximum, and the evaluation is NaN-free;
    * near-degenerate candidates (the cubic's top coefficient nearly vanishes
      against the others, ``|b/3|`` or ``|c/3| > 1e3`` of the monic cubic),
      where the closed forms lose digits, are recomputed for those candidate
      times only with the general companion-root solver
      (:func:`poly_abs_max`, Newton-polished).

    Not re-entrant across threads for the same instance and batch size
    (scratch arrays are reused); every returned array is fresh.

    Parameters
    ----------
    waypoints : ndarray, shape (4, J)
    v_max, a_max : ndarray, shape (J,), optional
        When given, the call returns peak/limit ratios instead of peaks (the
        limits are folded into the coefficient matrix: no extra work).
    """

    #: monic-cubic coefficient size above which a candidate goes to the general solver
    DEGENERATE = 1e3

    def __init__(self, waypoints: np.ndarray, v_max: np.ndarray | None = None, a_max: np.ndarray | None = None,
                 lower: float | None = None):
        q = np.asarray(waypoints, dtype=float)
        if q.ndim != 2 or q.shape[0] != 4:
            raise ValueError(f"3-5-3 needs exactly 4 path points, waypoints shape {q.shape}")
        D1, D2, D3 = q[1] - q[0], q[2] - q[1], q[3] - q[2]
        J = q.shape[1]
        z = np.zeros(J)
        # rows: basis (1, rho1, rho1^2, rho3, rho3^2); columns: joints
        b1 = np.stack([z, 3 * D1, z, z, z])
        b2 = np.stack([z, z, 3 * D1, z, z])
        d = np.stack([D2, -3 * D1, -3 * D1, z, z])
        e = np.stack([z, -3 * D1, -6 * D1, 3 * D3, z])
        f = np.stack([z, z, -6 * D1, z, -6 * D3])
        c3 = 10 * d - 4 * e + 0.5 * f
        c4 = -15 * d + 7 * e - f
        c5 = 6 * d - 3 * e + 0.5 * f
        vs = np.ones(J) if v_max is None else 1.0 / np.asarray(v_max, dtype=float)
        as_ = np.ones(J) if a_max is None else 1.0 / np.asarray(a_max, dtype=float)
        # n'(u) / v_max = V0 + V1 u + V2 u^2 + V3 u^3 + V4 u^4, each V_k of shape (5 basis, J)
        V = [c * vs for c in (b1, 2 * b2, 3 * c3, 4 * c4, 5 * c5)]
        V = [v[[0, 1, 3, 2, 4]] for v in V]        # basis order used by __call__: (1, rho1, rho3, rho1^2, rho3^2)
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
        slabs = (blocks[3] + blocks[2] + blocks[1] + blocks[0]              # 0..19  Horner coefficients
                 + floor                                                    # 20..22 lower * (1, rho1, rho3)
                 + [V[0], sum(V)]                                           # 23, 24 n'(0), n'(1)
                 + blocks[4]                                                # 25..29 top coefficient (value block)
                 + [A[0], sum(A)]                                           # 30, 31 n''(0), n''(1)
                 + [A[3]]                                                   # 32     monic divisor
                 + [A[2] / 3.0, A[1] / 3.0, A[1] / 6.0, -0.5 * A[0]])       # 33..36 b/3, c/3, c/6, -d/2 (times A3)
        Wt = np.stack(slabs)                                                # (S, 5, J)
        self.J = J
        self._q = q
        self._limits = (v_max, a_max)
        self._S = Wt.shape[0]
        self._Wt = np.ascontiguousarray(Wt.transpose(0, 2, 1).reshape(-1, 5))   # (S*J, 5)
        # joints that do not move have zero peaks; they are left out of the kernel
        self._lower = None if lower is None else lo
        self._active = np.nonzero(np.any(np.stack(V) != 0, axis=(0, 1)))[0]
        if self._active.size < J:
            self._Wt = np.ascontiguousarray(Wt[:, :, self._active].transpose(0, 2, 1).reshape(-1, 5))
        self._Ja = self._active.size
        self._poly = (np.stack(V, axis=-1), np.stack(A, axis=-1))           # (5 basis, J, K) for the fallback
        self._work: dict = {}

    # -- the kernel -------------------------------------------------------------------------
    def _workspace(self, n: int) -> _Work353:
        key = (n, threading.get_ident())
        w = self._work.get(key)
        if w is None:
            if len(self._work) > 8:
                self._work.clear()
            w = self._work[key] = _Work353(self._S, self._Ja, n)
        return w

    def _kernel(self, tT: np.ndarray, ws: _Work353) -> np.ndarray:
        """``|n'|`` and ``|n''|`` at every candidate, in ``ws.M[20:29]`` (rows 0-4 velocity, 5-8 acceleration)."""
        (rho, rho2, num, div, D, Dflat, b3, c3, c6, hd, X0, X1, X2, X3, X4, C3, C2, C1, C0, val, out,
         b3sq, mp3, hq, sq, m3, c, mc) = ws.views
        X, U = ws.X, ws.U
        np.divide(tT[1], tT[0::2], out=rho)                        # rho1 = t2/t1, rho3 = t2/t3
        np.multiply(rho, rho, out=rho2)
        np.matmul(self._Wt, ws.phi, out=ws.M2)
        np.divide(num, div, out=D)                                 # b/3, c/3, c/6, -d/2 of the monic cubic
        deg = not (np.dot(Dflat, Dflat) <= self.DEGENERATE ** 2)   # some |b/3| or |c/3| may be large
        # depressed cubic x^3 - 3 mp3 x - 2 hq = 0, x = u + b/3
        np.multiply(b3, b3, out=b3sq)
        np.subtract(b3sq, c3, out=mp3)                             # m^2 = -p/3
        np.subtract(c6, mp3, out=hq)
        hq *= b3
        hq += hd                                                   # h = -q/2
        np.multiply(mp3, mp3, out=sq)
        sq *= mp3
        np.subtract(np.multiply(hq, hq, out=m3), sq, out=sq)       # disc = h^2 - m^6
        np.sqrt(sq, out=sq)                                        # NaN: three real roots
        # three real roots, trigonometric: 2 m cos(t), -m cos(t) +- sqrt(3) m sin(t); the jerk's roots are +-m
        np.sqrt(mp3, out=X3)                                       # m (NaN: one real root)
        np.negative(X3, out=X4)
        np.multiply(X3, mp3, out=m3)
        np.divide(hq, m3, out=c)                                   # cos(3t)
        np.fmin(c, 1.0, out=c)                                     # > 1: one real root, found by Cardano below
        np.arccos(c, out=c)                                        # (NaN, i.e. 0/0, is the triple root: 1, t = 0)
        c *= 1.0 / 3.0
        np.cos(c, out=c)
        np.multiply(X4, c, out=mc)                                 # -m cos
        np.multiply(mc, -2.0, out=X0)
        np.multiply(mc, mc, out=m3)
        np.subtract(mp3, m3, out=m3)
        m3 *= 3.0
        np.sqrt(m3, out=m3)                                        # sqrt(3) m sin
        np.add(m3, mc, out=X1)
        np.subtract(mc, m3, out=X2)
        # one real root, Cardano without cancellation: w = cbrt(h + sign(h) sqrt(disc)), x = w + m^2/w
        np.copysign(sq, hq, out=sq)
        sq += hq
        np.cbrt(sq, out=sq)
        np.divide(mp3, sq, out=mc)
        mc += sq
        np.fmax(X0, mc, out=X0)                                    # NaN where the other form applies
        np.subtract(X, b3, out=U)                                  # u = x - b/3
        np.fmin(U, 1.0, out=U)                                     # NaN -> 1: every candidate is in [0, 1]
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
            bad = ~(np.abs(D[:2]).max(axis=(0, 1)) <= self.DEGENERATE)   # (n,)
        cols = np.nonzero(bad & np.isfinite(tT).all(axis=0) & (tT > 0).all(axis=0))[0]
        if cols.size == 0:
            return
        phi = np.ones((cols.size, 5))
        r = tT[1, cols][:, None] / tT[0::2, cols].T
        phi[:, 1:3] = r
        phi[:, 3:5] = r * r
        V = np.einsum("nb,bjk->njk", phi, self._poly[0][:, self._active])     # (c, Ja, 5)
        A = np.einsum("nb,bjk->njk", phi, self._poly[1][:, self._active])     # (c, Ja, 4)
        vp = poly_abs_max(V, 1.0)
        ap = poly_abs_max(A, 1.0)
        out[:, :, cols] = 0.0
        out[0, :, cols] = vp
        out[5, :, cols] = ap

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
            vp = np.maximum.reduce(blk[0:5], axis=0) * inv          # (Ja, n)
            ap = np.maximum.reduce(blk[5:9], axis=0) * (inv * inv)
        if self._Ja == self.J:
            out[:, :, 0] = vp.T
            out[:, :, 1] = ap.T
        else:
            out[:, self._active, 0] = vp.T
            out[:, self._active, 1] = ap.T
        return out.reshape(lead + (self.J, 2))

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
