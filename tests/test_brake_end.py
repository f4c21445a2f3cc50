"""The brake-safe end (woodctl.bus.drive.brake): transition 5, the brake delay, then disable voltage, for every end.

Lock-step simulated drives and an injected clock (the rig of ``test_loop.py``).  References: the CiA 402
controlwords (0x0F enable operation, 0x07 disable operation = transition 5, 0x00 disable voltage), the
statuswords the drives answered (0x23 masked 0x6F = SWITCHED_ON), the brake delay in cycles, and the
simulated drive's brake model (a torque-off exit with the brake released is recorded as a drop).
"""

from __future__ import annotations

from types import SimpleNamespace

import can
import pytest
from test_loop import EN, PLAN, QS, Rig

from woodctl.cia402 import profile as cia402
from woodctl.bus.drive.brake import end_sequence_problems
from woodctl.cia402.profile import Command, State
from woodctl.bus.config import ride_through_timeouts
from woodctl.bus.loop.phases import Phase

DIS_OP = cia402.CONTROLWORD[Command.DISABLE_OPERATION]
OFF = cia402.CONTROLWORD[Command.DISABLE_VOLTAGE]


class LogRig(Rig):
    """The lock-step rig that keeps every frame both ways as a frame log (can.Message, fake time in s)."""

    def __init__(self, *a, **kw):
        self.frames: list[can.Message] = []
        super().__init__(*a, **kw)

    def drain(self):
        while True:
            m = self.rx.recv(0)
            if m is None:
                return
            if m.arbitration_id != cia402.SYNC_COB_ID and not (0x200 <= m.arbitration_id < 0x280):
                self.frames.append(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data),
                                               timestamp=self.t_ns / 1e9, is_rx=True))
            self.fb.on_message_received(m)

    def framelog(self):
        """Sent and received frames in time order (sent frames at their cycle's time)."""
        sent = [can.Message(arbitration_id=i, data=d, timestamp=t / 1e9, is_rx=False) for _k, t, i, d in self.bus.sent]
        return sorted(sent + self.frames, key=lambda m: m.timestamp)


@pytest.fixture
def lrig(request):
    made = []

    def make(plan, delay_s=0.1, **kw):
        kw.setdefault("timeouts", ride_through_timeouts(2e-3, 50))
        kw["timeouts"] = __import__("dataclasses").replace(kw["timeouts"], brake_delay_s=delay_s)
        r = LogRig(f"brake-{request.node.name}-{len(made)}", plan, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _end_cws(r, node):
    """Controlwords after the last ENABLE_OPERATION (0x0F) sent to ``node``, with their cycles."""
    rp = r.rpdos(node)
    last = max(i for i, (_k, _t, cw, _tg) in enumerate(rp) if cw == EN)
    return [(k, cw) for k, _t, cw, _tg in rp[last + 1:]]


@pytest.mark.parametrize("delay_s", [0.1, 0.02])
def test_normal_end_is_transition_5_then_the_brake_delay_then_disable_voltage(lrig, delay_s):
    r = lrig(PLAN, delay_s=delay_s)
    res = r.run()
    assert res.exit_reason == "completed"
    assert [s.name for s in res.final_states] == ["SWITCH_ON_DISABLED"] * 2
    for node in (1, 2):
        cws = _end_cws(r, node)
        first_off = next(i for i, (_k, cw) in enumerate(cws) if cw != DIS_OP)
        assert first_off > 0 and cws[first_off][1] == OFF, cws[:first_off + 2]
        assert {cw for _k, cw in cws[first_off:]} == {OFF}
        # 0x07 held from the first cycle the drive answered SWITCHED_ON for the brake delay (whole cycles)
        held = cws[first_off][0] - cws[0][0]
        assert held * r.cycle_s >= delay_s, (held, delay_s)
        assert held * r.cycle_s <= delay_s + 6 * r.cycle_s, (held, delay_s)   # 0x07 -> SWITCHED_ON seen: <= 3 cycles
        d = r.drives[node]
        assert d.axis.drops == [] and d.axis.brake_engaged
    assert end_sequence_problems(r.framelog(), (1, 2), delay_s) == []


def test_quick_stop_end_holds_then_transition_5_for_the_healthy_axis(lrig):
    """A drive fault (EMCY on node 2) during the move: node 1 quick-stops, at standstill it is re-enabled where
    it stands (transition 16, target = actual), then transition 5 and the brake delay; node 2 is in FAULT."""
    from woodctl.sim.faults import parse_inject
    r = lrig(PLAN, injections=[parse_inject("emcy:node=2:at=0.25")])
    res = r.run()
    assert res.exit_reason == "fault" and res.faults[0].node == 2
    assert Phase.STOP_DISABLE in r.phases
    rp = r.rpdos(1)
    cws = [cw for _k, _t, cw, _tg in rp]
    i_qs = cws.index(QS)
    tail = cws[i_qs:]
    i16 = tail.index(EN)                                    # transition 16 after the quick stop
    assert set(tail[:i16]) == {QS}
    _k, _t, _cw, tgt = rp[i_qs + i16]
    d = r.drives[1]
    assert abs(tgt - d.axis.position_counts) <= 1           # held where it stood, no jump
    rest = tail[i16:]
    assert DIS_OP in rest and rest[-1] == OFF
    assert rest.index(DIS_OP) < rest.index(OFF)
    assert d.axis.drops == [] and d.axis.brake_engaged
    assert end_sequence_problems(r.framelog(), (1, 2), 0.1) == []
    assert [s.name for s in res.final_states] == ["SWITCH_ON_DISABLED"] * 2


def test_the_check_and_the_drive_model_catch_the_old_end(lrig):
    """The old end (0x00 straight from OPERATION_ENABLED, transition 9) fails the frame-log check and the
    simulated drive records the drop."""
    r = lrig(PLAN)
    for _ in range(400):
        r.cycle()
        if r.logic.phase is Phase.SETTLE:
            break
    assert r.logic.phase is Phase.SETTLE
    r.logic.timeouts = __import__("dataclasses").replace(r.logic.timeouts, brake_delay_s=0.1)
    import woodctl.bus.drive.brake as brake
    saved = brake.end_step
    brake.end_step = lambda L, k: [L.cw.__setitem__(i, OFF) for i in range(L.n)] and None
    try:
        r.run()
    finally:
        brake.end_step = saved
    problems = end_sequence_problems(r.framelog(), (1, 2), 0.1)
    assert len(problems) == 2 and all("without 0x07" in p for p in problems), problems
    for node in (1, 2):
        drops = r.drives[node].axis.drops
        assert len(drops) == 1 and drops[0][1:3] == ("OPERATION_ENABLED", "SWITCH_ON_DISABLED"), drops


def test_check_on_constructed_logs():
    """end_sequence_problems on hand-made frame sequences (its own reference: the rule in its docstring)."""
    def rx(t, sw):
        return SimpleNamespace(timestamp=t, arbitration_id=0x181, data=cia402.pack_tpdo(sw, 0))

    def tx(t, cw):
        return SimpleNamespace(timestamp=t, arbitration_id=0x201, data=cia402.pack_rpdo(cw, 0))

    oe, son, sod = 0x27, 0x23, 0x40
    good = [tx(0.0, EN), rx(0.001, oe), tx(0.002, DIS_OP), rx(0.003, son), tx(0.104, DIS_OP), tx(0.106, OFF),
            rx(0.107, sod)]
    assert end_sequence_problems(good, [1], 0.1) == []
    assert "after SWITCHED_ON" in end_sequence_problems(good, [1], 0.2)[0]
    assert "without 0x07" in end_sequence_problems([tx(0.0, EN), tx(0.002, OFF)], [1])[0]
    assert "no disable voltage" in end_sequence_problems([tx(0.0, EN), tx(0.002, DIS_OP)], [1])[0]
    assert "without a SWITCHED_ON" in end_sequence_problems([tx(0.0, EN), tx(0.002, DIS_OP), tx(0.004, OFF)], [1])[0]
    assert end_sequence_problems([tx(0.0, OFF)], [1]) == []                             # never enabled
    assert end_sequence_problems([tx(0.0, EN), rx(0.001, 0x08), tx(0.002, OFF)], [1]) == []   # drive in FAULT


def test_sim_brake_model_transition_by_transition():
    """The simulated axis: engaged at power-on, released on enable, engaged by 5, a drop on 9 and on 12."""
    from woodctl.sim.axis import Axis as SimAxis
    from woodctl.sim.servo import ServoParams
    t = [0.0]
    for path, dropped in (([0x06, 0x0F, 0x07, 0x00], False), ([0x06, 0x0F, 0x00], True),
                          ([0x06, 0x0F, 0x02, 0x00], True), ([0x06, 0x0F, 0x07, 0x06, 0x00], False)):
        a = SimAxis(ServoParams(), 2e-3, 0.0, clock=lambda: t[0])
        a.boot()
        assert a.brake_engaged
        for cw in path:
            a.controlword(cw)
            if cw == 0x0F:
                assert a.state is State.OPERATION_ENABLED and not a.brake_engaged
        assert a.state is State.SWITCH_ON_DISABLED and a.brake_engaged, path
        assert bool(a.drops) is dropped, (path, a.drops)


def test_a_drive_refusing_transition_16_gets_disable_voltage_after_the_hold_ask(lrig):
    """A drive that stays in QUICK_STOP_ACTIVE under 0x0F (it refuses transition 16) is asked for
    HOLD_ASK_S, then gets 0x00 (transition 12, the old end) so that the run still ends switched off."""
    from woodctl.bus.drive.brake import HOLD_ASK_S
    from woodctl.sim.faults import parse_inject
    r = lrig(PLAN, injections=[parse_inject("emcy:node=2:at=0.25")])
    ax = r.drives[1].axis
    real = ax.controlword

    def refusing(cw):
        if ax.state is State.QUICK_STOP_ACTIVE and cw == EN:
            ax.cw = cw
            return
        real(cw)
    ax.controlword = refusing
    res = r.run()
    cws = [(k, cw) for k, _t, cw, _tg in r.rpdos(1)]
    i_qs = next(i for i, (_k, cw) in enumerate(cws) if cw == QS)
    asks = [k for k, cw in cws[i_qs:] if cw == EN]
    assert asks and (asks[-1] - asks[0] + 1) * r.cycle_s == pytest.approx(HOLD_ASK_S, abs=r.cycle_s)
    assert cws[-1][1] == OFF and res.final_states[0] is State.SWITCH_ON_DISABLED
    assert ax.drops and ax.drops[0][1:3] == ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED")   # recorded as a drop
