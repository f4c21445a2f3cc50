"""The rest-to-rest 3-5-3 spline of the paper, batched over candidate segment times (numpy only).

:func:`coeffs_353` is the closed-form solution of the paper's 14x14 linear
system (its equations (4)-(18)); :func:`peaks_353` gives the exact peaks of
``|v|``, ``|a|`` and ``|j|`` from closed-form roots.  The derivation is in
``docs/spline.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import TaskError

__all__ = ["check_four_points", "junction_states", "quintic_normalized", "quintic_basis", "coeffs_353", "peaks_353"]


def check_four_points(waypoints: Any, source: str = "") -> np.ndarray:
    """The path points as a (4, J) float array, or the one error every 3-5-3 entry point raises.

    Parameters
    ----------
    waypoints : array-like, shape (4, J)
    source : str
        File the points come from, for the message.

    Raises
    ------
    TaskError
        (exit 2) not exactly 4 path points; the message names ``task.waypoints`` and the way out.
    """
    q = np.asarray(waypoints, dtype=float)
    if q.ndim != 2 or q.shape[0] != 4:
        got = q.shape[0] if q.ndim == 2 else f"an array of shape {q.shape}"
        where = f"{source}: " if source else ""
        raise TaskError(
            f"{where}task.waypoints: the 3-5-3 spline needs exactly 4 path points, got {got} "
            f"(use --method jerk for other counts)"
        )
    return q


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


def quintic_normalized(t2, p0, p1, v0, a0, v1, a1):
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


def quintic_basis(waypoints: np.ndarray) -> tuple[np.ndarray, ...]:
    """Coefficients ``b1, b2, c3, c4, c5`` of the normalized quintic as linear forms in the time ratios.

    With ``rho1 = t2/t1`` and ``rho3 = t2/t3`` every coefficient of ``n(u) = q1 + b1 u + b2 u^2 + c3 u^3
    + c4 u^4 + c5 u^5`` (``u = tau/t2``) is ``w @ (1, rho1, rho1^2, rho3, rho3^2)`` (``docs/spline.md``).

    Parameters
    ----------
    waypoints : ndarray, shape (4, J)

    Returns
    -------
    b1, b2, c3, c4, c5 : ndarray, each shape (5, J)
        Rows: the basis ``(1, rho1, rho1^2, rho3, rho3^2)``; columns: joints (units of q).
    """
    q = check_four_points(waypoints)
    D1, D2, D3 = q[1] - q[0], q[2] - q[1], q[3] - q[2]
    z = np.zeros(q.shape[1])
    b1 = np.stack([z, 3 * D1, z, z, z])
    b2 = np.stack([z, z, 3 * D1, z, z])
    d = np.stack([D2, -3 * D1, -3 * D1, z, z])
    e = np.stack([z, -3 * D1, -6 * D1, 3 * D3, z])
    f = np.stack([z, z, -6 * D1, z, -6 * D3])
    c3 = 10 * d - 4 * e + 0.5 * f
    c4 = -15 * d + 7 * e - f
    c5 = 6 * d - 3 * e + 0.5 * f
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
    q = check_four_points(waypoints)
    t1, t2, t3, d1, d3, v0, a0, v1, a1 = _states_353(times, q)
    b1, b2, c3, c4, c5 = quintic_normalized(t2, q[1], q[2], v0, a0, v1, a1)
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
    sq = np.sqrt(hq * hq + p3 * p3 * p3)  # NaN when three real roots
    one = np.cbrt(hq + sq) + np.cbrt(hq - sq) - Bn3
    m = np.sqrt(-p3)  # NaN when p > 0 (then one real root)
    phi = np.arccos(np.minimum(np.maximum(hq / (m * m * m), -1.0), 1.0)) * (1.0 / 3.0)
    c, s = np.cos(phi), np.sin(phi)
    mc, ms = m * c, (m * 1.7320508075688772) * s  # 2m cos(phi -+ 2pi/3) = -m c +- sqrt3 m s
    out = [one, 2.0 * mc - Bn3, ms - mc - Bn3, -ms - mc - Bn3]
    if not (np.abs(Bn).max() <= 1e7 and np.abs(Cn).max() <= 1e7 and np.abs(Dn).max() <= 1e7):
        dq = np.sqrt(C * C - 4.0 * B * D)  # nearly quadratic somewhere: add its roots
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
    b1, b2, c3, c4, c5 = quintic_normalized(t2, q[1], q[2], v0, a0, v1, a1)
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
