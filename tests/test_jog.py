"""Jog (woodctl.bus.operator.jog): the online generator's limits, the range end, the deadman; then in the loop.

References: an independent brute-force braking distance (braking at the jog acceleration from each state,
summed cycle by cycle), the limits v_jog and a_jog (|v' - v| <= a dt), the range ends in counts, the
deadman time in cycles plus the ramp v_jog / a_jog, and (in the lock-step loop) the positions the
simulated drives reported and the CiA 402 end sequence.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_brake_end import LogRig
from test_loop import CPU, QuinticPlan

from woodctl.bus.drive.brake import end_sequence_problems
from woodctl.bus.config import ride_through_timeouts
from woodctl.bus.operator.jog import Jog, JogAxis, jog_velocity
from woodctl.bus.loop.phases import Phase

DT = 2e-3
AX = JogAxis("X", CPU, 0.0, 1.0, v_jog=0.15, a_jog=0.2)


def _brake_distance(v, a, dt):
    """Distance covered braking from v at a, cycle by cycle (v' = max(v - a dt, 0), p' = p + v' dt)."""
    s = 0.0
    while v > 0:
        v = max(v - a * dt, 0.0)
        s += v * dt
    return s


def test_generator_never_passes_the_bound_and_keeps_its_limits():
    """Random wanted velocities from random safe states: the position never passes U, |v| <= v_jog,
    |dv| <= a dt, and the state stays brake-safe (brute-force braking distance within U)."""
    rng = np.random.default_rng(18)
    a, vj, U, L = 0.2, 0.15, 0.3, 0.0
    for _ in range(200):
        p, v = rng.uniform(0.25, 0.3), 0.0
        for _k in range(400):
            want = rng.choice([vj, -vj, 0.0, vj], p=[0.55, 0.1, 0.1, 0.25])
            v2 = jog_velocity(p, v, want, U, L, vj, a, DT)
            assert abs(v2 - v) <= a * DT * (1 + 1e-12) and abs(v2) <= vj * (1 + 1e-12)
            p, v = p + v2 * DT, v2
            assert L - 1e-12 <= p <= U + 1e-12, (p, v)
            assert p + _brake_distance(v, a, DT) <= U + 1e-12


def test_continuous_jog_to_the_range_end_stops_one_count_inside():
    j = Jog([round(0.8 * CPU)], [AX], DT)
    counts, vs = [], []
    out = [0]
    for k in range(2000):
        if k % 10 == 0:
            j.press(+1)                                  # key repeat every 20 ms: well inside the deadman
        j.advance(out)
        counts.append(out[0])
        vs.append(j.v[0])
    end = round((AX.hi - j.margin[0]) * CPU)
    assert max(counts) <= end and j.margin[0] * CPU >= 1    # never beyond the range (the margin inside)
    assert counts[-1] == end and vs[-1] == 0.0
    assert max(vs) == pytest.approx(AX.v_jog)             # it did reach the jog speed first
    assert np.all(np.abs(np.diff([0.0] + vs)) <= AX.a_jog * DT * (1 + 1e-12))
    # the ramp down began before the end: the first braking cycle is at least the stop distance away
    k_brake = next(k for k in range(1, len(vs)) if vs[k] < vs[k - 1])
    assert (AX.hi * CPU - counts[k_brake]) / CPU >= AX.v_jog ** 2 / (2 * AX.a_jog) - AX.v_jog * DT


@pytest.mark.parametrize("deadman_s", [0.15, 0.05])
def test_deadman_ramps_to_standstill_within_deadman_plus_ramp(deadman_s):
    j = Jog([round(0.2 * CPU)], [AX], DT, deadman_s=deadman_s)
    out = [0]
    last_key = 500
    v = []
    for k in range(1000):
        if k <= last_key and k % 10 == 0:
            j.press(+1)
        j.advance(out)
        v.append(j.v[0])
    dead = math.ceil(deadman_s / DT)
    ramp = math.ceil(AX.v_jog / (AX.a_jog * DT))
    k_still = next(k for k in range(last_key, len(v)) if v[k] == 0.0)
    assert k_still - last_key <= dead + ramp + 1, (k_still - last_key, dead, ramp)
    assert all(x == AX.v_jog for x in v[last_key:last_key + dead - 1])   # full speed until the deadman fires
    assert all(x == 0.0 for x in v[k_still:])


def test_step_jog_reaches_the_goal_and_clamps_at_the_range():
    start = round(0.5 * CPU)
    j = Jog([start], [AX], DT)
    out = [0]
    j.step(1e-3)
    for _ in range(500):
        j.advance(out)
    assert out[0] == start + 1000 and j.v[0] == 0.0 and j.goal[0] is None
    j.step(10.0)                                          # far beyond the range end
    for _ in range(5000):
        j.advance(out)
    assert out[0] == round((AX.hi - j.margin[0]) * CPU) and j.v[0] == 0.0
    j.quit()
    assert j.advance(out) is False


def test_jog_in_the_loop_never_leaves_the_range_and_ends_brake_safe(request):
    """The jog as the STREAM phase's source with lock-step drives: continuous jog toward the end of the range
    of joint 2 (0.02 m away), then quit: the drive's reported positions stay in the range, the run completes
    and ends with 0x07 before 0x00."""
    plan = QuinticPlan([0.2, 0.48], [0.0, 0.0], 0.1)
    r = LogRig(f"jog-{request.node.name}", plan, timeouts=ride_through_timeouts(2e-3, 50))
    try:
        axes = [JogAxis("J1", CPU, 0.0, 1.0, 0.15, 0.2), JogAxis("J2", CPU, 0.0, 0.5, 0.15, 0.2)]
        jog = Jog([round(0.2 * CPU), round(0.48 * CPU)], axes, DT)
        r.logic.setpoints = jog
        jog.select(1)
        for k in range(1500):
            if r.logic.phase is Phase.STREAM and k % 15 == 0 and k < 1200:
                jog.press(+1)
            if k == 1200:
                jog.quit()
            r.cycle()
            if r.logic.done:
                break
        res = r.run()
        assert res.exit_reason == "completed", res.faults
        pos2 = [int.from_bytes(m.data[2:6], "little", signed=True) for m in r.framelog() if m.arbitration_id == 0x182]
        end = round((0.5 - jog.margin[1]) * CPU)
        assert max(pos2) <= 0.5 * CPU and max(pos2) >= end - 3       # reached the end, never beyond
        overshoot = max(pos2) - end                                   # the drive's servo past the last setpoint
        assert overshoot < jog.margin[1] * CPU
        assert end_sequence_problems(r.framelog(), (1, 2), 0.1) == []
    finally:
        r.close()
