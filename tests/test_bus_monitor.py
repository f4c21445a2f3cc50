"""Monitor: the steady-state Kalman gain against filterpy, estimates of known motions (woodctl.bus.loop.monitor)."""

from __future__ import annotations

import numpy as np
import pytest

from woodctl.bus.loop.monitor import AxisEstimator, cv_model, jerk_psd_for_bandwidth, steady_state_gain


def _converged_filterpy(F, Q, H, r):
    """filterpy's KalmanFilter on the same model, run until its gain has converged (reference)."""
    from filterpy.kalman import KalmanFilter
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.F, kf.Q, kf.H, kf.R = F, Q, H, np.array([[r]])
    kf.P = np.eye(3) * 1e-3
    for _ in range(20000):
        kf.predict()
        kf.update(np.array([0.0]))
    return kf


@pytest.mark.parametrize("dt,cpu,bw", [(2e-3, 1e6, 20.0), (1e-3, 1e6, 20.0), (2e-3, 166886.05, 20.0),
                                       (20e-3, 1e6, 5.0)])
def test_gain_matches_filterpy_converged(dt, cpu, bw):
    r = (1.0 / cpu) ** 2 / 12.0
    q = jerk_psd_for_bandwidth(bw, r, dt)
    K = steady_state_gain(dt, q, r)
    F, Q, H = cv_model(dt, q)
    kf = _converged_filterpy(F, Q, H, r)
    np.testing.assert_allclose(kf.K.ravel(), K, rtol=1e-8)


def _run(est, z):
    v, a = [], []
    for x in z:
        est.update(float(x))
        v.append(est.v)
        a.append(est.a)
    return np.array(v), np.array(a)


def test_constant_acceleration_is_estimated_exactly():
    # a quadratic is inside the model: after convergence the estimate has no lag
    dt, cpu = 2e-3, 1e6
    t = np.arange(0, 2.0, dt)
    p0, v0, a0 = 0.3, 0.1, 0.8
    z = p0 + v0 * t + 0.5 * a0 * t**2
    e = AxisEstimator(dt, 1 / cpu)
    e.reset(p0)
    v, a = _run(e, z)
    m = t > 0.5
    np.testing.assert_allclose(v[m], v0 + a0 * t[m], atol=1e-9)
    np.testing.assert_allclose(a[m], a0, atol=1e-7)


def test_quintic_with_quantisation_against_analytic_derivatives():
    # rest-to-rest quintic (d = 0.5 m, T = 2 s), quantised to 1 um counts, sampled at 2 ms
    dt, cpu, d, T = 2e-3, 1e6, 0.5, 2.0
    t = np.arange(0, T, dt)
    s = t / T
    q = d * (10 * s**3 - 15 * s**4 + 6 * s**5)
    qd = d / T * (30 * s**2 - 60 * s**3 + 30 * s**4)
    qdd = d / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
    jerk_max = 60 * d / T**3
    e = AxisEstimator(dt, 1 / cpu)
    e.reset(0.0)
    v, a = _run(e, np.rint(q * cpu) / cpu)
    m = t > 0.2
    w = 2 * np.pi * 20.0
    # a constant-acceleration model lags a cubic: acceleration error of order jerk / bandwidth
    assert np.abs(a - qdd)[m].max() <= 2.0 * jerk_max / w
    assert np.abs(v - qd)[m].max() <= 2.0 * jerk_max / w**2 + 1e-4
    # the peaks the executor reports stay within 1 % of the true ones
    assert abs(np.abs(v).max() / np.abs(qd).max() - 1) < 0.01
    assert abs(np.abs(a).max() / np.abs(qdd).max() - 1) < 0.01


def test_predict_only_extrapolates():
    e = AxisEstimator(1e-3, 1e-6)
    e.reset(1.0, 0.5, 0.2)
    e.predict()
    assert e.p == pytest.approx(1.0 + 0.5e-3 + 0.5 * 0.2e-6)
    assert e.v == pytest.approx(0.5 + 0.2e-3)
    assert e.a == 0.2


def test_per_cycle_cost_is_microseconds():
    import time
    e = AxisEstimator(2e-3, 1e-6)
    n = 20000
    t0 = time.perf_counter()
    for i in range(n):
        e.update(1e-6 * i)
    per = (time.perf_counter() - t0) / n
    assert per < 20e-6     # plain floats (~0.5 us here); filterpy's predict+update is ~37 us


@pytest.mark.parametrize("m", [1, 3])
def test_gain_after_skipped_samples_matches_filterpy(m):
    from woodctl.bus.loop.monitor import gain_schedule
    dt, r = 2e-3, (1e-6) ** 2 / 12
    q = jerk_psd_for_bandwidth(19.0, r, dt)
    F, Q, H = cv_model(dt, q)
    kf = _converged_filterpy(F, Q, H, r)
    for _ in range(m):
        kf.predict()
    kf.predict()
    kf.update(np.array([0.0]))
    np.testing.assert_allclose(kf.K.ravel(), gain_schedule(dt, q, r, 5)[m], rtol=1e-6)


@pytest.mark.parametrize("dt", [2e-3, 20e-3])
def test_intermittent_samples_stay_stable(dt):
    # every second to fifth sample missing at random: the estimate still follows a quadratic exactly
    rng = np.random.default_rng(3)
    t = np.arange(0, 3.0, dt)
    z = 0.2 + 0.3 * t + 0.4 * t**2
    e = AxisEstimator(dt, 1e-6)
    e.reset(0.2)
    skip = 0
    v = []
    for x in z:
        if skip:
            e.predict()
            skip -= 1
        else:
            e.update(float(x))
            skip = int(rng.integers(0, 5))
        v.append(e.v)
    v = np.array(v)
    assert np.all(np.isfinite(v)) and np.abs(v).max() < 3.0
    assert abs(v[-1] - (0.3 + 0.8 * t[-1])) < 1e-3
