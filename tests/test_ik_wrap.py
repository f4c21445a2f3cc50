"""The IK's choice of 2 pi-equivalent against a brute-force enumeration (docs/robot.md, "Rotary joints").

Contract: the reference configuration of a rotary joint is the principal value of its angle (``atan2``, in
(-pi, pi]); the IK returns the 2 pi-equivalent of that value that lies inside the joint's range (to the
range tolerance) and is closest to it, and refuses the pose when none lies inside.  The reference here
enumerates ``theta + 2 pi k`` for |k| <= 12 and picks the nearest one in range; the principal value comes
from ``math.atan2(sin q, cos q)`` of the joint value the pose was built from, not from the IK.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from woodctl.errors import TaskError
from woodctl.robot import PAPER_CHAIN, forward_kinematics, ik_woodworking, wrap_into_range
from woodctl.base.tolerance import RANGE_TOL

TWO_PI = 2 * math.pi


def _brute(theta: float, lo: float, hi: float) -> float | None:
    tol = RANGE_TOL * max(1.0, hi - lo)
    inside = [theta + TWO_PI * k for k in range(-12, 13) if lo - tol <= theta + TWO_PI * k <= hi + tol]
    return min(inside, key=lambda c: abs(c - theta)) if inside else None


def _ranges(rng, n):
    lo = rng.uniform(-3 * math.pi, 3 * math.pi, n)
    width = rng.choice([rng.uniform(0.05, 1.0), rng.uniform(1.0, TWO_PI), rng.uniform(TWO_PI, 5 * math.pi)], n)
    return lo, lo + width


def test_wrap_into_range_is_the_nearest_equivalent_in_range():
    rng = np.random.default_rng(22)
    n_two = 0
    for _ in range(4000):
        theta = rng.uniform(-math.pi, math.pi)
        (lo,), (hi,) = _ranges(rng, 1)
        want = _brute(theta, lo, hi)
        got = wrap_into_range(theta, lo, hi)
        if want is None:
            assert got == theta, (theta, lo, hi)
        else:
            assert got == pytest.approx(want, abs=1e-12), (theta, lo, hi, got, want)
            n_two += sum(lo <= theta + TWO_PI * k <= hi for k in range(-12, 13)) >= 2
    assert n_two > 200  # many cases where the range holds two or more equivalents: nearest vs farthest matters


@pytest.mark.parametrize(
    ("theta", "lo", "hi", "want"),
    [
        (-3.0, 0.0, TWO_PI, -3.0 + TWO_PI),  # [0, 2 pi]: the negative atan2 value wraps up
        (3.0, -TWO_PI, 0.0, 3.0 - TWO_PI),
        (0.5, -10.0, 10.0, 0.5),  # inside: unchanged, although 0.5 +- 2 pi are inside too
        (-3.0, -1.0, 4 * math.pi, -3.0 + TWO_PI),  # two equivalents inside: the nearer one (k = 1, not 2)
        (3.0, 3.5, 4.0, 3.0),  # none inside: unchanged
    ],
)
def test_wrap_into_range_hand_cases(theta, lo, hi, want):
    assert wrap_into_range(theta, lo, hi) == pytest.approx(want, abs=1e-12)


def test_ik_returns_the_nearest_in_range_equivalent_of_the_principal_angle():
    rng = np.random.default_rng(2022)
    checked = refused = 0
    for _ in range(600):
        q = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-9, 9), rng.uniform(-9, 9)])
        lo, hi = _ranges(rng, 2)
        ranges = [(-1.0, 1.0), (-1.0, 1.0), (lo[0], hi[0]), (lo[1], hi[1])]
        pose = forward_kinematics(PAPER_CHAIN, q)
        want = [_brute(math.atan2(math.sin(q[j]), math.cos(q[j])), *ranges[j]) for j in (2, 3)]
        if None in want:
            with pytest.raises(TaskError, match=f"joint {2 + want.index(None) + 1} would be"):
                ik_woodworking(pose, ranges=ranges)
            refused += 1
            continue
        got = ik_woodworking(pose, ranges=ranges)
        assert got[:2] == pytest.approx(q[:2], abs=1e-9)
        assert got[2:] == pytest.approx(want, abs=1e-9), (q, ranges, got)
        assert np.abs(forward_kinematics(PAPER_CHAIN, got) - pose).max() < 1e-9
        checked += 1
    assert checked > 150 and refused > 50
