"""Per-axis monitor: Kalman estimate of velocity and acceleration, and the following error.

A constant-acceleration model driven by white jerk; the steady-state gain is
computed once at start-up with plain numpy (:func:`steady_state_gain`,
checked against filterpy in the tests) and cached, so that per cycle the
filter is a fixed-gain predictor-corrector in plain floats
(:class:`AxisEstimator`, ≈ 0.3 µs) and the executor never imports filterpy or
scipy.  After skipped samples the gain is the one scheduled for that many
(:func:`gain_schedule`).  :class:`Monitor` runs every axis once per cycle.
The model, the noise choices and the bandwidth cap are in docs/executor.md
("Monitor").  Only numpy (start-up) and the standard library are imported.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..config import AxisConfig
    from .tracking import TpdoTracker

__all__ = [
    "cv_model",
    "steady_state",
    "steady_state_gain",
    "gain_schedule",
    "jerk_psd_for_bandwidth",
    "AxisEstimator",
    "AxisStats",
    "Monitor",
    "DEFAULT_BANDWIDTH_HZ",
]

#: Default bandwidth of the velocity/acceleration estimator, Hz (capped at MAX_BANDWIDTH_DT / (2 pi dt)).
DEFAULT_BANDWIDTH_HZ = 20.0
#: Largest omega * dt of the estimator (0.25: 20 Hz at 2 ms, 2 Hz at 20 ms).  Above it the scheduled gains
#: after skipped samples are no longer contracting (spectral radius 1.3 at 0.5, 1.7 at 1.0); the price at
#: long cycles is lag: at 20 ms the estimated velocity peak of the paper plan overshoots by 4 %.
MAX_BANDWIDTH_DT = 0.25
#: Gains are scheduled for up to this many skipped samples in a row; after more the filter restarts.
MAX_SKIPPED = 20


def cv_model(dt: float, q: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F, Q, H of the white-jerk constant-acceleration model (see module docstring)."""
    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = q * np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    H = np.array([[1.0, 0.0, 0.0]])
    return F, Q, H


def steady_state(
    dt: float, q: float, r: float, tol: float = 1e-12, max_iter: int = 200_000
) -> tuple[np.ndarray, np.ndarray]:
    """Converged Kalman gain and posterior covariance, by iterating the discrete Riccati recursion.

    Returns
    -------
    K : ndarray, shape (3,)
        Gain applied after the prediction: ``x = x⁻ + K (z - x⁻[0])``.
    P : ndarray, shape (3, 3)
        Posterior covariance after an update (steady state).
    """
    F, Q, _H = cv_model(dt, q)
    P = np.diag([r, r / dt**2, r / dt**4]) * 10.0
    K = np.zeros(3)
    for _ in range(max_iter):
        Pm = F @ P @ F.T + Q
        S = Pm[0, 0] + r
        Kn = Pm[:, 0] / S
        P = Pm - np.outer(Kn, Pm[0, :])
        P = 0.5 * (P + P.T)
        if np.all(np.abs(Kn - K) <= tol * np.maximum(np.abs(Kn), 1e-300)):
            return Kn, P
        K = Kn
    return K, P


def steady_state_gain(dt: float, q: float, r: float, tol: float = 1e-12, max_iter: int = 200_000) -> np.ndarray:
    """Converged Kalman gain of the model, shape (3,) (see :func:`steady_state`)."""
    return steady_state(dt, q, r, tol, max_iter)[0]


def gain_schedule(dt: float, q: float, r: float, n: int = MAX_SKIPPED) -> list[tuple[float, float, float]]:
    """Gains for an update after ``m = 0..n`` skipped samples.

    ``K_m`` is the Kalman gain for the steady-state posterior covariance
    propagated ``m + 1`` steps without a measurement.  Applying the one-step
    gain ``K_0`` after a gap is unstable for aggressive filters (the
    spectral radius of ``(I - K_0 H) F^(m+1)`` exceeds 1, e.g. 3.7 for a
    20 Hz filter at 20 ms and one skipped sample); ``K_m`` is not.
    """
    F, Q, _ = cv_model(dt, q)
    _, P = steady_state(dt, q, r)
    out = []
    for _m in range(n + 1):
        P = F @ P @ F.T + Q
        K = P[:, 0] / (P[0, 0] + r)
        out.append((float(K[0]), float(K[1]), float(K[2])))
    return out


def jerk_psd_for_bandwidth(bandwidth_hz: float, r: float, dt: float) -> float:
    """Jerk PSD ``q = ω⁶ r dt`` giving an estimator bandwidth of about ``bandwidth_hz``."""
    w = 2 * math.pi * bandwidth_hz
    return w**6 * r * dt


class AxisEstimator:
    """Fixed-gain Kalman estimator of one axis (plain floats; per-cycle cost ≈ 0.3-0.6 µs).

    Parameters
    ----------
    dt : float
        Cycle period, s.
    unit_per_count : float
        Metres or radians per encoder count (sets the default ``r``).
    bandwidth_hz : float
        Capped at ``MAX_BANDWIDTH_DT / (2 pi dt)``.
    r : float, optional
        Measurement variance; default one count's quantisation ``u² / 12``.

    Notes
    -----
    A cycle without a usable sample calls :meth:`predict`; the next
    :meth:`update` uses the gain scheduled for that many skipped samples
    (:func:`gain_schedule`); after more than ``MAX_SKIPPED`` the filter
    restarts at the measurement at rest (an extrapolation over a long gap
    would only add a transient; restarting at rest under-estimates instead).
    """

    __slots__ = ("a", "bandwidth_hz", "dt", "gains", "h", "k0", "k1", "k2", "n", "p", "skipped", "v")

    def __init__(
        self, dt: float, unit_per_count: float, bandwidth_hz: float = DEFAULT_BANDWIDTH_HZ, r: float | None = None
    ):
        r = unit_per_count**2 / 12.0 if r is None else r
        bw = min(bandwidth_hz, MAX_BANDWIDTH_DT / (2 * math.pi * dt))
        self.gains, K = _gains(float(dt), float(r), float(bw))
        self.bandwidth_hz = bw
        self.dt = float(dt)
        self.h = 0.5 * dt * dt
        self.k0, self.k1, self.k2 = K
        self.p = self.v = self.a = 0.0
        self.n = 0
        self.skipped = 0

    def reset(self, p: float, v: float = 0.0, a: float = 0.0) -> None:
        """Start from a known state."""
        self.p, self.v, self.a = float(p), float(v), float(a)
        self.n = 0
        self.skipped = 0

    def predict(self) -> None:
        """Advance one cycle without a measurement."""
        dt = self.dt
        self.p += dt * self.v + self.h * self.a
        self.v += dt * self.a
        self.skipped += 1

    def update(self, z: float) -> None:
        """Advance one cycle and correct with the position measurement ``z``."""
        dt = self.dt
        a = self.a
        p = self.p + dt * self.v + self.h * a
        v = self.v + dt * a
        e = z - p
        m = self.skipped
        if m == 0:
            k0, k1, k2 = self.k0, self.k1, self.k2
        elif m <= MAX_SKIPPED:
            k0, k1, k2 = self.gains[m]
        else:  # restart at the measurement, at rest (no extrapolated motion)
            self.p, self.v, self.a = float(z), 0.0, 0.0
            self.skipped = 0
            self.n += 1
            return
        self.p = p + k0 * e
        self.v = v + k1 * e
        self.a = a + k2 * e
        self.skipped = 0
        self.n += 1


@functools.lru_cache(maxsize=16)
def _gains(dt: float, r: float, bw: float) -> tuple[list[tuple[float, float, float]], tuple[float, float, float]]:
    """Scheduled and steady-state gains of one filter (cached: axes with the same units share them)."""
    q = jerk_psd_for_bandwidth(bw, r, dt)
    K = steady_state_gain(dt, q, r)
    return gain_schedule(dt, q, r, MAX_SKIPPED), (float(K[0]), float(K[1]), float(K[2]))


@dataclass
class AxisStats:
    """Running per-axis figures for the report (units: m or rad, /s, /s²)."""

    max_following_error: float = 0.0
    max_est_velocity: float = 0.0
    max_est_acceleration: float = 0.0


class Monitor:
    """Estimator, report figures and the following-error check of every axis, once per cycle.

    The TPDO read in cycle k answers SYNC k-1, at which the drive had applied
    the target sent in cycle k-2 for one cycle: the following error is the
    distance from the actual position to the targets of cycles k-4..k-2 (one
    cycle of uncertainty either way in when a TPDO was sampled must not read
    as a cycle's worth of motion); the reported figure is the nominal one
    (against the target of cycle k-3).
    """

    def __init__(self, axes: Sequence[AxisConfig], cycle_s: float):
        self.cpu = [float(a.counts_per_unit) for a in axes]
        self.window = [a.fe_counts for a in axes]
        self.est = [AxisEstimator(cycle_s, 1.0 / c) for c in self.cpu]
        self.stats = [AxisStats() for _ in axes]

    def reset(self, i: int, counts: int) -> None:
        """Axis ``i`` at rest at ``counts``."""
        self.est[i].reset(counts / self.cpu[i])

    def step(
        self,
        track: TpdoTracker,
        lo: Sequence[int],
        mid: Sequence[int],
        hi: Sequence[int],
        check: bool = True,
        dev: list[float] | None = None,
    ) -> int:
        """Update every axis from the tracker's snapshot; returns the first axis over its window or -1.

        ``lo``, ``mid``, ``hi``: the targets sent in cycles k-4, k-3, k-2 (counts).  With ``dev`` (a stop
        is running) the nominal |target - actual| goes to ``dev[i]`` (largest, counts) instead of the
        streaming figure ``max_following_error``.
        """
        over = -1
        for i, e in enumerate(self.est):
            sample = track.sample[i]
            if sample:
                e.update(track.pos[i] / self.cpu[i])
            else:
                e.predict()
            st = self.stats[i]
            av, aa = abs(e.v), abs(e.a)
            if av > st.max_est_velocity:
                st.max_est_velocity = av
            if aa > st.max_est_acceleration:
                st.max_est_acceleration = aa
            if sample and dev is not None:
                d = abs(mid[i] - track.pos[i])
                if d > dev[i]:
                    dev[i] = d
            if sample and check:
                p = track.pos[i]
                fe_u = abs(mid[i] - p) / self.cpu[i]
                if fe_u > st.max_following_error and dev is None:
                    st.max_following_error = fe_u
                a, b, c = lo[i], mid[i], hi[i]
                low = a if a < b else b
                low = low if low < c else c
                high = a if a > b else b
                high = high if high > c else c
                fe = low - p if p < low else (p - high if p > high else 0)
                if fe > self.window[i] and over < 0:
                    over = i
        return over

    def following_error(self, i: int, mid: Sequence[int], pos: Sequence[int]) -> float:
        """The nominal following error of axis ``i`` (units), for the fault message."""
        return abs(mid[i] - pos[i]) / self.cpu[i]
