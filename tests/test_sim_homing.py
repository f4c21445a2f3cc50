"""The simulated drive's homing methods (CiA 402 mode 6), its switches, 0x60FD, and 0x607D in CSP.

The references are the standard's definitions, restated here independently of
``woodctl.sim.homing.METHODS``: where the home position of each method lies
(a switch edge, or the index mark to one side of it), from which side the edge is
approached, and that after homing the actual position there reads the home
offset 0x607C (to one count).  Power-on positions and encoder offsets are random
(seeded).
"""

from __future__ import annotations

import math
import random

import pytest

from woodctl.cia402 import profile as c4
from woodctl.cia402.profile import State
from woodctl.sim.axis import Axis
from woodctl.sim.homing import EMCY_HOMING, EMCY_LIMIT_SWITCH, SW_HOMING_ATTAINED, SW_HOMING_ERROR
from woodctl.sim.servo import ServoParams
from woodctl.sim.switches import DI_HOME, DI_INDEX, DI_NEG_LIMIT, DI_POS_LIMIT, SwitchConfig, Switches, clamp_target

DT = 0.002
H, LNEG, LPOS, P = 20_000.0, -60_000.0, 60_000.0, 2_600.0  # physical counts; index every 2600 counts


def _marks_above(x: float) -> float:
    return math.floor(x / P + 1) * P


def _marks_below(x: float) -> float:
    return math.ceil(x / P - 1) * P


#: CiA 402: method -> (home position, direction of the final approach, home switch active below its edge)
REFERENCE = {
    1: (_marks_above(LNEG), +1, False),  # negative limit switch, then the first index to its right
    2: (_marks_below(LPOS), -1, False),  # positive limit switch, then the first index to its left
    3: (_marks_below(H), -1, False),  # positive home switch, index to the left of its edge
    4: (_marks_above(H), +1, False),  # positive home switch, index to the right
    5: (_marks_above(H), +1, True),  # negative home switch, index to the right
    6: (_marks_below(H), -1, True),  # negative home switch, index to the left
    17: (LNEG, +1, False),  # the negative limit switch's edge, left moving right
    18: (LPOS, -1, False),
    19: (H, -1, False),  # positive home switch: its falling edge moving negative
    20: (H, +1, False),  # positive home switch: its rising edge moving positive
    21: (H, +1, True),  # negative home switch: falling edge moving positive
    22: (H, -1, True),  # negative home switch: rising edge moving negative
}


def _axis(cfg: SwitchConfig, encoder0: float) -> tuple[Axis, list[float]]:
    t = [0.0]
    a = Axis(ServoParams(), DT, encoder0, clock=lambda: t[0], switches=cfg)
    a.boot()
    return a, t


def _enable(a: Axis, mode: int) -> None:
    a.settings.mode = mode
    for cw in (0x06, 0x07, 0x0F):
        a.controlword(cw)
    assert a.state is State.OPERATION_ENABLED


def _home(a: Axis, t: list[float], method: int, offset: int, max_cycles: int = 60_000) -> int:
    s = a.settings
    s.home_method, s.home_offset = method, offset
    s.home_speed_switch, s.home_speed_zero, s.home_accel = 40_000.0, 4_000.0, 400_000.0
    _enable(a, c4.MODE_HOMING)
    a.controlword(0x1F)  # bit 4: start
    for _ in range(max_cycles):
        t[0] += DT
        a.sync(t[0])
        sw = a.statusword()
        if sw & (SW_HOMING_ATTAINED | SW_HOMING_ERROR):
            return sw
    return a.statusword()


@pytest.mark.parametrize("method", sorted(REFERENCE))
def test_each_method_homes_where_the_standard_puts_the_home_position(method):
    rng = random.Random(1000 + method)
    home_pos, final_dir, below = REFERENCE[method]
    for _trial in range(3):
        start = rng.uniform(LNEG + 5_000, LPOS - 5_000)  # physical, anywhere between the limit switches
        power_on = rng.uniform(-1e6, 1e6)  # the encoder's arbitrary zero
        offset = rng.randint(-500_000, 500_000)
        cfg = SwitchConfig(
            home=H,
            home_below=below,
            limit_neg=LNEG,
            limit_pos=LPOS,
            index_period=P,
            power_on_offset=power_on,
            max_travel=1e6,
        )
        a, t = _axis(cfg, start - power_on)
        sw = _home(a, t, method, offset)
        assert sw & SW_HOMING_ATTAINED and sw & c4.SW_TARGET_REACHED and not sw & SW_HOMING_ERROR, (method, start)
        h = a.homing
        assert h is not None and h.event is not None
        assert abs(h.event - home_pos) < 1e-6, (method, start, h.event, home_pos)
        assert h.event_dir == final_dir, (method, start)
        # the actual position reads the home offset at the home position, to one count, and the axis stands there
        assert abs((home_pos - a.switches.shift) - offset) <= 1
        assert abs(a.position_counts - offset) <= 1
        assert abs(a.switches.physical(a.model.position) - home_pos) <= 1
        assert a.referenced


@pytest.mark.parametrize("method", [35, 37])
def test_current_position_methods_set_the_offset_where_the_axis_stands(method):
    rng = random.Random(method)
    start, power_on, offset = rng.uniform(-1e5, 1e5), rng.uniform(-1e6, 1e6), rng.randint(-9999, 9999)
    a, t = _axis(SwitchConfig(power_on_offset=power_on), start - power_on)
    sw = _home(a, t, method, offset)
    assert sw & SW_HOMING_ATTAINED
    assert abs(a.position_counts - offset) <= 1
    assert abs(a.switches.physical(a.model.position) - start) <= 1  # nothing moved


def test_a_switch_never_found_is_homing_error_bit_13_with_an_emcy():
    # method 19 needs the home switch; none fitted between the limit switches: the search runs into one
    a, t = _axis(SwitchConfig(limit_neg=LNEG, limit_pos=LPOS, max_travel=1e6), 0.0)
    sw = _home(a, t, 19, 0)
    assert sw & SW_HOMING_ERROR and not sw & SW_HOMING_ATTAINED
    assert [e.code for e in a.emcy] == [EMCY_HOMING]
    assert a.state is State.OPERATION_ENABLED and not a.referenced
    for _ in range(500):  # it decelerates and stands still inside the limit switch
        t[0] += DT
        a.sync(t[0])
    assert abs(a.model.velocity) < 1.0 and a.statusword() & c4.SW_TARGET_REACHED
    assert a.switches.physical(a.model.position) < LPOS + 40_000.0**2 / (2 * 400_000.0) + 10


def test_no_switch_and_no_limit_gives_up_after_max_travel():
    a, t = _axis(SwitchConfig(home=None, max_travel=30_000.0), 0.0)
    sw = _home(a, t, 20, 0)
    assert sw & SW_HOMING_ERROR and a.emcy[-1].code == EMCY_HOMING


def test_digital_inputs_60fd_show_limits_home_and_index():
    s = Switches(SwitchConfig(home=H, limit_neg=LNEG, limit_pos=LPOS, index_period=P))
    assert s.inputs(LNEG - 1) == DI_NEG_LIMIT
    assert s.inputs(LPOS + 1) == DI_POS_LIMIT | DI_HOME  # the home switch is active above its edge
    assert s.inputs(H + 1) == DI_HOME and s.inputs(H - 1) == 0
    assert s.index_between(P - 1, P + 1) == P and s.index_between(P + 1, P - 1) == P
    assert s.index_between(P + 1, 2 * P - 1) is None
    s.index_seen = True
    assert s.inputs(0.5 * P) & DI_INDEX


def test_csp_target_beyond_607d_is_clamped_with_bit_11():
    assert clamp_target(5.0, 0, 10) == (5.0, False)
    assert clamp_target(11.0, 0, 10) == (10.0, True)
    assert clamp_target(-3.0, 0, 10) == (0.0, True)
    assert clamp_target(-3.0, 0, 0) == (-3.0, False)  # min >= max: limits off
    a, _t = _axis(SwitchConfig(), 0.0)
    a.settings.sw_min, a.settings.sw_max = -1000, 1000
    _enable(a, c4.MODE_CSP)
    a.apply_rpdo(None, 500)
    assert not a.statusword() & c4.SW_INTERNAL_LIMIT
    a.apply_rpdo(None, 1500)
    assert a.target_counts == 1000 and a.statusword() & c4.SW_INTERNAL_LIMIT


def test_limit_switch_reached_in_csp_is_a_fault_with_emcy():
    a, t = _axis(SwitchConfig(limit_neg=-5_000.0, limit_pos=5_000.0), 0.0)
    _enable(a, c4.MODE_CSP)
    for k in range(1, 400):
        t[0] += DT
        a.rpdo(None, 100 * k)  # 50 000 counts/s toward the positive limit switch
        a.sync(t[0])
        if a.state is not State.OPERATION_ENABLED:
            break
    assert a.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    assert a.emcy[-1].code == EMCY_LIMIT_SWITCH
    assert a.switches.physical(a.model.position) >= 5_000.0 - 200


@pytest.mark.parametrize(
    "flags, named",
    [
        (["--limit-switches", "1:0"], "--limit-switches"),
        (["--limit-switches", "0.1"], "--limit-switches"),
        (["--home-switch", "0.1,0.2"], "--home-switch"),
        (["--index-period", "-1"], "--index-period"),
        (["--power-on-offset", "x"], "--power-on-offset"),
        (["--homing-max-travel", "0"], "--homing-max-travel"),
    ],
)
def test_bad_switch_flags_are_one_line_exit_2(flags, named, capsys):
    from woodctl.sim.__main__ import main

    assert main(["--interface", "virtual", "--channel", "x", "--nodes", "1-4", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert named in err and len(err.splitlines()) == 1, err


def test_switch_flags_in_counts_and_the_seeded_power_on_offset():
    import argparse

    from woodctl.sim import switches as switch_cli

    p = argparse.ArgumentParser()
    switch_cli.add_arguments(p)
    ns = p.parse_args(["--home-switch", "0.5,none", "--limit-switches=-0.01:1.01,none:2", "--index-period", "0.005",
                       "--power-on-seed", "4"])
    a, b = switch_cli.configs(ns, [1e6, 1e3])
    assert (a.home, b.home, a.limit_neg, a.limit_pos, b.limit_neg, b.limit_pos) == (5e5, None, -1e4, 1.01e6, None, 2e3)
    assert (a.index_period, b.index_period) == (5e3, 5.0)
    rng = random.Random(4)
    assert (a.power_on_offset, b.power_on_offset) == (rng.uniform(-0.1, 0.1) * 1e6, rng.uniform(-0.1, 0.1) * 1e3)
    assert switch_cli.configs(p.parse_args([]), [1e6]) is None  # no flag: no switches (the earlier drives)
