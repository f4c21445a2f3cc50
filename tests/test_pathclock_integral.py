"""The path clock's tau is the integral of its rate (woodctl.bus.motion.pathclock.PathClock.step), through ramps.

Reference: the trapezoid rule over the rates the clock reports, cycle by cycle.  Within a cycle the clock's
rate is a quadratic in t whose integral differs from the trapezoid by ``dt^2 (u_k - u_k+1) / 12`` (u the rate's
derivative): the test sums that bound over the ramps of an override to 0.5, a hold and a resume (under 1e-5 s).  Integrating the
rate without its change in the cycle (``tau += dt r``) is off by about ``dt / 2`` per unit of rate change.
"""

from __future__ import annotations

import pathlib

import pytest

from woodctl.bus.motion.pathclock import PathClock

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def plan():
    from woodctl.planner import plan_from_times
    from woodctl.task import load_task

    return plan_from_times(load_task(ROOT / "hil" / "data" / "short.toml"), (0.69, 0.9, 0.78))


def test_tau_is_the_integral_of_the_rate_through_ramps(plan):
    dt = 2e-3
    c = PathClock(plan, dt, stop_bound=False)
    commands = {100: ("set_override", 0.5), 400: ("hold",), 700: ("resume",)}
    tau, rate, udot = [c.tau], [c.rate], [c.rate_dot]
    trap = c.tau
    worst = 0.0
    for k in range(1500):
        if k in commands:
            name, *args = commands[k]
            getattr(c, name)(*args)
        r0 = c.rate
        t = c.step()
        trap += 0.5 * dt * (r0 + c.rate)
        worst = max(worst, abs(t - trap))
        tau.append(t)
        rate.append(c.rate)
        udot.append(c.rate_dot)
        if t >= plan.total_time:
            break
    ramps = sum(1 for a, b in zip(rate, rate[1:], strict=False) if a != b)
    assert ramps > 50  # the ramps were exercised
    assert min(rate) == 0.0 and 0.5 in rate  # held, and at 0.5
    bound = sum(dt * dt * abs(a - b) / 12 for a, b in zip(udot, udot[1:], strict=False)) + 1e-9
    assert worst <= bound, (worst, bound)
    assert bound < 1e-5  # against a drift of about dt / 2 x 2 (the rate changes: 1 -> 0.5 -> 0 -> 1) = 2e-3 s
