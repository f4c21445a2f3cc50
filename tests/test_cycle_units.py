"""Every whole-µs cycle from 100 µs to 20 ms, as a task or a flag gives it (ms, a decimal float): the loop's
grid, 0x1006 and 0x60C2, the executor's cycle check and the setpoint count all see the same integer.

The reference is the integer itself (``us``), not the code's conversion: ``int(0.000123 * 1e9)`` is
122999, which the SYNC-gap bookkeeping of the loop once used.
"""

from __future__ import annotations

import dataclasses
from decimal import Decimal

import pytest

from woodctl.bus.drive.bringup import interpolation_period
from woodctl.bus.executor import check_cycle, options_from_task
from woodctl.bus.host.hostwatch import deadline_phase, grid_time
from woodctl.bus.motion.setpoints import check_table_size
from woodctl.cia402 import profile
from woodctl.errors import UsageError
from woodctl.task import load_task

US = range(100, 20_001)


def _ms(us: int) -> float:
    return float(str(Decimal(us) / 1000))     # what TOML or argparse makes of "0.123"


def _cycles(us: int) -> tuple[float, float]:
    ms = _ms(us)
    return ms * 1e-3, ms / 1000.0             # the executor's and the drives' process's conversions


def test_the_one_conversion_gives_the_integer_for_every_whole_us_cycle():
    bad = [(us, c) for us in US for c in _cycles(us) if profile.cycle_ns(c) != us * 1000 or profile.cycle_us(c) != us]
    assert not bad, bad[:5]
    # what the loop did before: int() truncates thousands of these cycles to 1 ns short
    trunc = sum(1 for us in US if int(_cycles(us)[0] * 1e9) != us * 1000)
    assert trunc > 1000, trunc


def test_the_deadline_grid_is_on_whole_cycles():
    now = 123_456_789_012
    for us in US:
        cyc = profile.cycle_ns(_cycles(us)[0])
        ph = deadline_phase(cyc)
        t = grid_time(now, cyc, ph)
        assert (t - ph) % (us * 1000) == 0 and 0 < t - now <= us * 1000 and 0 <= ph < us * 1000, us


def test_0x60c2_holds_the_cycle_exactly_where_it_can():
    """value * 10^index s == the cycle, for every cycle 0x60C2 can hold (u8 value; ms, 100 µs or µs)."""
    held = 0
    for us in US:
        try:
            value, index = interpolation_period(profile.cycle_us(_cycles(us)[0]))
        except ValueError:
            assert us > 255 and (us % 100 or us // 100 > 255) and (us % 1000 or us // 1000 > 255), us
            continue
        held += 1
        assert 0 < value <= 255 and value * 10 ** (index + 6) == us, (us, value, index)
    assert held == sum(1 for us in US if us <= 255 or (us % 100 == 0 and us <= 25_500))


@pytest.fixture(scope="module")
def options():
    return options_from_task(load_task(None), interface="virtual", channel="units", bitrate=0)


def test_the_executors_cycle_check_returns_the_integer(options):
    for us in US:
        o = dataclasses.replace(options, cycle_s=_cycles(us)[0])
        try:
            assert check_cycle(o) == us, us
        except UsageError as exc:       # only a cycle 0x60C2 cannot hold, or a heartbeat that cannot fit
            assert "0x60C2" in str(exc) or "heartbeat" in str(exc), (us, exc)


def test_the_setpoint_count_of_a_whole_number_of_cycles():
    for us in US:
        for c in _cycles(us):
            for k in (1, 7, 1000):
                assert check_table_size(k * us * 1e-6, c) == k + 1, (us, k)
