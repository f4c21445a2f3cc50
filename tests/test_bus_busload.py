"""Bus-load arithmetic against hand-computed frame lengths (woodctl.cia402.busload)."""

from __future__ import annotations

import math

import pytest

from woodctl.cia402 import busload
from woodctl.errors import UsageError


@pytest.mark.parametrize(
    "n,bits",
    [
        # 47 + 8n, plus floor((34 + 8n - 1) / 4) worst-case stuff bits, worked by hand
        (0, 47 + 8),  # SYNC: 33 // 4 = 8
        (1, 55 + 10),  # heartbeat: 41 // 4 = 10
        (6, 95 + 20),  # PDO: 81 // 4 = 20
        (8, 111 + 24),  # full frame: 97 // 4 = 24
    ],
)
def test_frame_bits_by_hand(n, bits):
    assert busload.frame_bits(n) == bits
    assert busload.frame_bits(n, stuffing=False) == 47 + 8 * n


def test_frame_bits_range():
    with pytest.raises(ValueError):
        busload.frame_bits(9)


def test_four_axes_at_1_mbit():
    # SYNC 55 + 4 RPDO x 115 + 4 TPDO x 115 = 975 bit, plus 5 heartbeats of 65 bit per 50 ms
    est1 = busload.estimate(4, 1e-3, 1_000_000, 0.05)
    assert est1.bits_per_cycle == pytest.approx(975 + 5 * 65 * 1e-3 / 0.05)  # 981.5
    assert est1.busy_s == pytest.approx(0.9815e-3)
    assert 0.81e-3 <= est1.busy_s <= 0.98e-3 + 2e-6
    assert not est1.ok
    est2 = busload.estimate(4, 2e-3, 1_000_000, 0.05)
    assert est2.bits_per_cycle == pytest.approx(975 + 13)
    assert est2.load == pytest.approx(0.494)
    assert est2.ok
    # without stuffing the same traffic is 47 + 8 x 95 = 807 bit (0.81 ms)
    assert busload.frame_bits(0, False) + 8 * busload.frame_bits(6, False) == 807
    # shortest cycle: 975 / (0.7e6 - 5 * 65 / 0.05) s
    assert est1.min_cycle_s == pytest.approx(975 / (0.7e6 - 6500))
    assert math.isclose(est1.min_cycle_s, 1.4059e-3, rel_tol=1e-4)


def test_check_refuses_1ms_and_accepts_2ms():
    with pytest.raises(UsageError) as ei:
        busload.check(4, 1e-3, 1_000_000, 0.05)
    msg = str(ei.value)
    assert ei.value.exit_code == 2
    assert "98.1 %" in msg and "1.41 ms" in msg and "--cycle-ms" in msg
    assert busload.check(4, 2e-3, 1_000_000, 0.05).ok
    assert busload.check(4, 1e-3, 0, 0.05) is None  # no bit rate: no check


def test_without_feedback_and_slow_bus():
    est = busload.estimate(4, 2e-3, 1_000_000, 0.05, feedback=False)
    assert est.bits_per_cycle == pytest.approx(55 + 4 * 115 + 13)
    # 125 kbit/s: 988 bit take 7.9 ms, more than a 2 ms cycle
    slow = busload.estimate(4, 2e-3, 125_000, 0.05)
    assert slow.load == pytest.approx(988 / 125_000 / 2e-3)
    assert slow.min_cycle_s == pytest.approx(975 / (0.7 * 125_000 - 6500))
