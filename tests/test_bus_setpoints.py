"""Setpoint table: sampling into int32 counts, the final hold, and the step checks (woodctl.bus.motion.setpoints)."""

from __future__ import annotations

import numpy as np
import pytest

from woodctl.bus.motion.setpoints import build_table
from woodctl.errors import TaskError, VerificationError
from woodctl.trajectory import JointLimits, Plan
from woodctl.spline import PiecewisePolynomial


def _plan(coeffs, breaks, v_max=1.0, a_max=1.0):
    """A plan from explicit ascending coefficients, shape (J, M, K)."""
    c = np.asarray(coeffs, dtype=float)
    J = c.shape[0]
    b = np.asarray(breaks, dtype=float)
    pp = PiecewisePolynomial(b, c)
    joints = tuple(JointLimits(f"J{i + 1}", v_max, a_max) for i in range(J))
    wp = pp(b)
    return Plan(pp, joints, wp, b)


def _quintic(d, T):
    """Rest-to-rest quintic over T: q = d (10 s^3 - 15 s^4 + 6 s^5), s = t / T (ascending, in t)."""
    return [0.0, 0.0, 0.0, 10 * d / T**3, -15 * d / T**4, 6 * d / T**5]


def test_sampling_counts_and_hold():
    d, T = 0.5, 2.0
    plan = _plan([[_quintic(d, T)]], [0.0, T], v_max=1.875 * d / T, a_max=5.7735 * d / T**2)
    cpu = 1e6
    dt = 2e-3
    tab = build_table(plan, dt, [cpu], hold=25)
    n = int(round(T / dt)) + 1
    assert tab.n_plan == n and len(tab) == n + 25
    assert tab.counts.dtype == np.int32 and tab.counts.shape == (n + 25, 1)
    t = np.arange(n) * dt
    s = t / T
    expect = np.rint(d * (10 * s**3 - 15 * s**4 + 6 * s**5) * cpu)
    np.testing.assert_array_equal(tab.counts[:n, 0], expect)
    assert tab.counts[-1, 0] == 500_000 and np.all(tab.counts[n - 1:, 0] == 500_000)   # hold
    np.testing.assert_allclose(tab.positions()[:n, 0], expect / cpu)
    assert tab.rows()[0] == [0] and isinstance(tab.rows()[0][0], int)


def test_last_sample_is_the_end_when_the_cycle_does_not_divide():
    d, T = 0.1, 1.001
    plan = _plan([[_quintic(d, T)]], [0.0, T], v_max=1.0, a_max=1.0)
    tab = build_table(plan, 2e-3, [1e6])
    assert tab.n_plan == 502                     # ceil(1.001 / 0.002) + 1
    assert tab.counts[-1, 0] == 100_000


def test_exact_limit_plan_passes_and_a_tighter_limit_fails():
    d, T = 0.5, 2.0
    v_pk, a_pk = 1.875 * d / T, 5.7735026918962584 * d / T**2     # quintic peaks
    plan = _plan([[_quintic(d, T)]], [0.0, T], v_max=v_pk, a_max=a_pk)
    build_table(plan, 1e-3, [1e6])              # at the limit exactly: accepted (rounding only)
    tight_v = _plan([[_quintic(d, T)]], [0.0, T], v_max=0.99 * v_pk, a_max=a_pk)
    with pytest.raises(VerificationError, match=r"joint 1 \(J1\) step .* over v_max"):
        build_table(tight_v, 1e-3, [1e6])
    # the acceleration check allows 2 counts / (cpu dt^2): 2 m/s^2 at 1 um and 1 ms, so use 1 nm counts
    build_table(_plan([[_quintic(d, T)]], [0.0, T], v_max=v_pk, a_max=0.95 * a_pk), 1e-3, [1e6])
    tight_a = _plan([[_quintic(d, T)]], [0.0, T], v_max=v_pk, a_max=0.95 * a_pk)
    with pytest.raises(VerificationError, match="over a_max"):
        build_table(tight_a, 1e-3, [1e9])
    build_table(_plan([[_quintic(d, T)]], [0.0, T], v_max=v_pk, a_max=a_pk), 1e-3, [1e9])


def test_rounding_tolerance_is_one_and_two_counts():
    # a ramp of exactly v_max with a coarse encoder: steps of 1.5 counts round to 1 or 2 -> accepted
    dt = 1e-3
    v = 1.5 / 1e3 / dt           # 1.5 counts per cycle at 1000 counts per unit
    plan = _plan([[[0.0, v]]], [0.0, 0.1], v_max=v, a_max=1e9)
    # (a ramp does not end at rest: the hold is a velocity step, so give it a huge a_max)
    build_table(plan, dt, [1e3])


def test_plan_not_ending_at_rest_fails_at_the_hold():
    plan = _plan([[[0.0, 0.5]]], [0.0, 1.0], v_max=1.0, a_max=1.0)
    with pytest.raises(VerificationError, match="second difference"):
        build_table(plan, 1e-3, [1e6])


def test_int32_overflow_is_refused():
    plan = _plan([[_quintic(0.5, 2.0)]], [0.0, 2.0], v_max=10.0, a_max=10.0)
    with pytest.raises(TaskError, match="int32"):
        build_table(plan, 2e-3, [1e10])


def test_paper_plan_table(paper_task):
    from woodctl.planner import plan_from_times
    p = plan_from_times(paper_task, [2.3, 3.0, 2.6])
    tab = build_table(p, 2e-3, paper_task.can.counts_per_unit)
    assert tab.n_plan == 3951 and tab.n_axes == 4
    # the first row is the first path point in counts
    np.testing.assert_array_equal(tab.counts[0], np.rint(paper_task.waypoints[0] * np.array(paper_task.can.counts_per_unit)))
    # largest step per axis never exceeds v_max * cpu * dt + 1 count
    lim = np.array([j.v_max for j in paper_task.joints]) * np.array(paper_task.can.counts_per_unit) * 2e-3 + 1
    assert np.all(tab.max_step <= lim)
