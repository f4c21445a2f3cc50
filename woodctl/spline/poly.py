"""Real roots and exact extrema of batched polynomials on intervals (numpy only).

Polynomials are ascending power coefficients ``c[..., k]``.  The extremum of a
polynomial on a closed interval is at an end point or at a real root of its
derivative; the roots come from companion-matrix eigenvalues polished by
Newton steps (or, for cubics, from the closed form), never from samples.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["polyval", "polyder", "real_roots_cubic", "companion_roots", "poly_abs_max", "poly_min_max"]


def polyval(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Evaluate ascending-coefficient polynomials ``c[..., k]`` at ``x[...]`` (Horner)."""
    out = np.zeros(np.broadcast_shapes(c.shape[:-1], x.shape))
    for k in range(c.shape[-1] - 1, -1, -1):
        out = out * x + c[..., k]
    return out


def polyder(c: np.ndarray, nu: int = 1) -> np.ndarray:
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


def companion_roots(c: np.ndarray) -> np.ndarray:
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
        dc = polyder(cc[:, None, :])
        for _ in range(3):
            f = polyval(cc[:, None, :], ev)
            fp = polyval(dc, ev)
            with np.errstate(all="ignore"):
                new = ev - np.where(fp != 0, f / np.where(fp == 0, 1.0, fp), 0.0)
            fn = polyval(cc[:, None, :], new)
            ev = np.where(np.isfinite(new) & (np.abs(fn) <= np.abs(f)), new, ev)
        out[rows, :n] = ev
    return out.reshape(*shape, out.shape[-1])


def poly_abs_max(c: np.ndarray, T: ArrayLike) -> np.ndarray:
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
        r = companion_roots(polyder(c))
        cand.append(np.clip(r, 0.0, T[..., None]))
    pts = np.concatenate([x[..., None] if x.ndim == c.ndim - 1 else x for x in cand], axis=-1)
    vals = np.abs(polyval(c[..., None, :], pts))
    return vals.max(axis=-1)


def poly_min_max(c: np.ndarray, T: ArrayLike, where: bool = False) -> tuple[np.ndarray, ...]:
    """Exact ``min p`` and ``max p`` over ``tau in [0, T]`` for ascending polynomials ``c``.

    Parameters
    ----------
    c : ndarray, shape (..., K)
        Ascending power coefficients.
    T : ndarray, shape (...) or broadcastable
        Interval lengths (> 0).
    where : bool
        Also return where the extremes are.

    Returns
    -------
    lo, hi : ndarray, shape (...)
        Over the end points and the real roots of ``p'`` inside the interval
        (companion eigenvalues, Newton-polished).
    tau_lo, tau_hi : ndarray, shape (...)
        Only with ``where=True``: the points of ``[0, T]`` where ``lo`` and ``hi`` are reached.
    """
    c = np.asarray(c, dtype=float)
    T = np.broadcast_to(np.asarray(T, dtype=float), c.shape[:-1])
    pts = [np.zeros(c.shape[:-1] + (1,)), T[..., None]]
    if c.shape[-1] >= 3:
        pts.append(np.clip(companion_roots(polyder(c)), 0.0, T[..., None]))
    x = np.concatenate(pts, axis=-1)
    vals = polyval(c[..., None, :], x)
    if not where:
        return vals.min(axis=-1), vals.max(axis=-1)
    i, k = vals.argmin(axis=-1)[..., None], vals.argmax(axis=-1)[..., None]
    return (
        np.take_along_axis(vals, i, -1)[..., 0],
        np.take_along_axis(vals, k, -1)[..., 0],
        np.take_along_axis(x, i, -1)[..., 0],
        np.take_along_axis(x, k, -1)[..., 0],
    )
