"""The point-to-point planner (woodctl.bus.motion.ptp) against closed forms and Ruckig's own figures.

References: the time-optimal rest-to-rest jerk-limited motion of one axis in closed form (the three
cases: v and a reached, a not reached, neither), Ruckig's reported duration, the limits S x (v, a, j)
against the exact peaks (polynomial roots), and the end states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from woodctl.errors import UsageError
from woodctl.bus.motion.ptp import JERK_PER_ACCEL, plan_ptp, ptp_limits
from woodctl.trajectory import JointLimits


def _j(name="X", v=0.6, a=0.8, j=4.0, rng=(-2.0, 2.0)):
    return JointLimits(name, v, a, j, rng, "m")


def _t_closed(d, v, a, j):
    """Time-optimal rest-to-rest duration of one axis over distance d >= 0 with limits v, a, j."""
    if v * j >= a * a:                       # a is reached on the way to v
        if d >= v * (v / a + a / j):         # cruise at v
            return d / v + v / a + a / j
        ta = a / j                           # a reached, v not: solve d = a tv (tv + ta) ... in closed form
        tv = (-3 * ta + math.sqrt(ta * ta + 4 * d / a)) / 2          # constant-a time
        if tv >= 0:
            return 4 * ta + 2 * tv
    if d >= 2 * math.sqrt(v ** 3 / j):       # v reached without reaching a
        return d / v + 2 * math.sqrt(v / j)
    return 4 * (d / (2 * j)) ** (1 / 3)      # neither


@pytest.mark.parametrize("d", [1.5, 0.3, 0.01])
@pytest.mark.parametrize("speed", [0.25, 1.0])
def test_one_axis_duration_is_the_closed_form(d, speed):
    jt = _j()
    p = plan_ptp([-0.5], [-0.5 + d], [jt], speed=speed)
    v, a, j = ptp_limits([jt], speed)[0] * (1 - 1e-6)
    T = _t_closed(d, v, a, j)
    assert p.total_time == pytest.approx(T, rel=1e-9)
    assert p.total_time == pytest.approx(p.info["ptp"]["ruckig_duration_s"], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("speed", [0.1, 0.25, 0.7])
def test_synchronized_move_exact_peaks_within_speed_times_limits(speed):
    joints = (_j("X"), _j("Y", 0.5, 1.0, 8.0), _j("A", 1.2, 2.0, None, (-3.2, 3.2)), _j("B", 2.0, 3.0, 20.0, (-1.0, 1.0)))
    q0, q1 = [0.1, -1.2, 3.0, -0.9], [1.7, 0.4, -2.5, 0.95]
    p = plan_ptp(q0, q1, joints, speed=speed)
    lim = ptp_limits(joints, speed)
    assert lim[2, 2] == pytest.approx(speed * JERK_PER_ACCEL * 2.0)  # the joint without j_max
    rep = p.verify()
    assert rep.feasible, rep.violations
    assert np.all(rep.peaks <= lim * (1 + 1e-12)), (rep.peaks, lim)
    # the slowest joint in time-optimal terms meets one of its limits (nothing wasted)
    assert np.max(rep.peaks / lim) > 1 - 1e-5
    np.testing.assert_allclose(p.pp(0.0), q0, atol=1e-14)
    np.testing.assert_allclose(p.pp(p.total_time), q1, atol=1e-12)
    for nu in (1, 2):
        np.testing.assert_allclose(p.pp(0.0, nu), 0.0, atol=1e-12)
        np.testing.assert_allclose(p.pp(p.total_time, nu), 0.0, atol=1e-9)
    # exact position range from roots: a rest-to-rest synchronized move is monotone per joint
    lo, hi = np.minimum(q0, q1), np.maximum(q0, q1)
    assert np.all(rep.position[:, 0] >= lo - 1e-9) and np.all(rep.position[:, 1] <= hi + 1e-9)
    assert p.pp.coeffs.shape[2] == 4                                     # piecewise cubic


def test_zero_move_and_bad_input():
    p = plan_ptp([0.2], [0.2], [_j()])
    assert p.verify().feasible and np.all(p.pp.coeffs[:, :, 1:] == 0)
    with pytest.raises(UsageError, match="outside its range"):
        plan_ptp([0.0], [2.5], [_j()])
    with pytest.raises(UsageError, match="--speed"):
        plan_ptp([0.0], [1.0], [_j()], speed=1.5)
    with pytest.raises(UsageError, match="2 finite joint positions"):
        plan_ptp([0.0, 0.0], [1.0], [_j(), _j("Y")])
