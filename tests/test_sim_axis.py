"""The axis behaviour on its own (woodctl.sim.axis): no canopen, no bus, an injected clock.

And the adapter over private canopen / python-can attributes (woodctl.cia402.compat).
References: CiA 402 state coding and transitions, CiA 301 EMCY error register,
closed-form constant-deceleration ramps.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from woodctl.cia402 import profile as c4
from woodctl.cia402.profile import State as S
from woodctl.sim.axis import Axis, error_register_bits
from woodctl.sim.faults import parse_inject
from woodctl.sim.servo import ServoParams

T = 0.002


class Clock:
    def __init__(self) -> None:
        self.t = 50.0

    def __call__(self) -> float:
        return self.t


def make_axis(injections=(), decel=4e6):
    clock = Clock()
    sent: list[tuple[int, int]] = []
    hb_off: list[bool] = []
    axis = Axis(
        ServoParams(),
        T,
        1000.0,
        clock=clock,
        injections=injections,
        on_emcy=lambda code, reg: sent.append((code, reg)) or True,
        on_heartbeat_lost=lambda: hb_off.append(True),
    )
    axis.settings.mode = c4.MODE_CSP
    axis.settings.cycle_us = 2000
    axis.settings.decel = decel
    axis.boot()
    return axis, clock, sent, hb_off


def cycle(axis, clock, cw, target=None):
    clock.t += T
    axis.sync(clock.t)
    axis.rpdo(cw, axis.position_counts if target is None else target)


def enable(axis, clock):
    for cw in (0x06, 0x07, 0x0F, 0x0F):
        cycle(axis, clock, cw)
    clock.t += T
    axis.sync(clock.t)
    assert axis.state is S.OPERATION_ENABLED


def test_axis_module_needs_neither_canopen_nor_python_can():
    code = "import sys, woodctl.sim.axis; print(sorted(m for m in ('canopen', 'can') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_enable_sequence_and_statusword():
    axis, clock, sent, _ = make_axis()
    assert axis.state is S.SWITCH_ON_DISABLED and axis.statusword() & 0x4F == 0x40
    seen = []
    for cw in (0x06, 0x07, 0x0F):
        cycle(axis, clock, cw)
        seen.append(axis.state)
    clock.t += T
    axis.sync(clock.t)
    seen.append(axis.state)
    # each controlword takes effect at the SYNC after it arrived
    assert seen == [S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED]
    sw = axis.statusword()
    assert sw & 0x6F == 0x27 and sw & c4.SW_CSP_FOLLOWING and sw & c4.SW_VOLTAGE_ENABLED
    assert sent == []


def test_sync_watchdog_on_the_injected_clock():
    axis, clock, sent, _ = make_axis()
    enable(axis, clock)
    last = clock.t
    axis.poll(last + 1.5 * T - 1e-6)
    assert axis.state is S.OPERATION_ENABLED
    clock.t = last + 1.5 * T + 1e-6
    axis.poll(clock.t)
    assert axis.state in (S.FAULT_REACTION_ACTIVE, S.FAULT)
    assert sent == [(0x8700, 0x11)]


@pytest.mark.parametrize(
    "code, register",
    [
        (0x2310, 0x03),
        (0x3210, 0x05),
        (0x4310, 0x09),
        (0x8611, 0x21),
        (0x8130, 0x11),
        (0x1000, 0x01),
        (0x5530, 0x01),
        (0xFF00, 0x81),
    ],
)
def test_emcy_injection_sends_its_code_and_register(code, register):
    assert error_register_bits(code) | 0x01 == register
    v = 2e5  # counts/s
    axis, clock, sent, _ = make_axis([parse_inject(f"emcy:node=1:at=0.1:code=0x{code:04X}")])
    enable(axis, clock)
    p = axis.model.position
    while not axis.injected:
        p += v * T
        cycle(axis, clock, 0x0F, round(p))
    assert sent == [(code, register)]
    assert axis.error_code == code and axis.state is S.FAULT_REACTION_ACTIVE
    _t0, p0, v0, _d, duration = axis.ramp
    assert duration == pytest.approx(abs(v0) / 4e6)
    while axis.state is S.FAULT_REACTION_ACTIVE:
        clock.t += T
        axis.poll(clock.t)
    assert axis.state is S.FAULT and axis.model.velocity == 0.0
    assert axis.model.position == pytest.approx(p0 + v0 * abs(v0) / (2 * 4e6))  # v0^2 / (2 d)


def test_heartbeat_loss_injection_stops_the_producer_only():
    axis, clock, sent, hb_off = make_axis([parse_inject("heartbeat-loss:node=1:at=0.01")])
    enable(axis, clock)
    for _ in range(10):
        cycle(axis, clock, 0x0F)
    assert hb_off == [True] and sent == [] and axis.state is S.OPERATION_ENABLED


def test_tpdo_drop_consumes_k_syncs():
    axis, clock, _, _ = make_axis([parse_inject("tpdo-drop:node=1:at=0.004:k=3")])
    enable(axis, clock)
    sent = []
    for _ in range(8):
        cycle(axis, clock, 0x0F)
        sent.append(axis.take_tpdo())
    assert sent.count(False) == 3 and sent[sent.index(False) : sent.index(False) + 3] == [False] * 3


# --------------------------------------------------------------------------- compat


def test_compat_notifier_threads_and_objects():
    import can
    import canopen

    from woodctl.cia402.compat import nmt_state_code, notifier_threads, od_object
    from woodctl.sim.node import EDS_PATH

    bus = can.Bus(interface="virtual", channel="compat-test")
    try:
        notifier = can.Notifier(bus, [], timeout=0.05)
        threads = notifier_threads(notifier)
        assert len(threads) == 1 and threads[0].is_alive()
        notifier.stop()
        assert not threads[0].is_alive()
    finally:
        bus.shutdown()
    od = canopen.import_od(EDS_PATH, 3)
    assert od_object(od, 0x1018, 2).default == 0x402  # record member
    assert od_object(od, 0x6041).name == "Statusword"  # variable
    assert od_object(od, 0x6041, 1) is None and od_object(od, 0x2000) is None and od_object(od, 0x1018, 9) is None
    node = canopen.LocalNode(3, od)
    node.nmt.send_command(0x80)
    assert nmt_state_code(node.nmt) == c4.NMT_PRE_OPERATIONAL
    node.nmt.send_command(0x01)
    assert nmt_state_code(node.nmt) == c4.NMT_OPERATIONAL
