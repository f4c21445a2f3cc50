"""The executor's homing phase (woodctl.bus.drive.homing.HomingPhase) in LoopLogic, lock-step, without a bus.

A scripted drive answers every SYNC: OPERATION_ENABLED, and in mode 6 statusword bits 12 + 10 (homing
attained) a set number of cycles after its controlword first had bit 4, or bit 13 (homing error).
References: CiA 402's bits and the order of the groups, the faults and the quick stop of docs/executor.md.
"""

from __future__ import annotations

from woodctl.cia402 import profile as cia402
from woodctl.cia402.profile import Command, State
from woodctl.bus.config import AxisConfig, ride_through_timeouts
from woodctl.bus.loop.cyclic import CyclicLoop
from woodctl.bus.drive.homing import HOMING_ERROR, HOMING_TIMEOUT, HomingObjects, HomingPhase
from woodctl.bus.drive.homing_run import hold_table
from woodctl.bus.log import FrameLog
from woodctl.bus.loop.phases import LoopLogic, Phase
from woodctl.bus.loop.receiver import Feedback
from woodctl.bus.motion.setpoints import TableSetpoints

OE = cia402.encode_statusword(State.OPERATION_ENABLED)
QS = cia402.CONTROLWORD[Command.QUICK_STOP]
AXES = [AxisConfig(n, name, 1e6, 0.5, 1.0, 0.01, 0.001) for n, name in ((1, "X"), (2, "Z"), (3, "A"))]


class Sink:
    def send(self, msg, timeout=None):
        pass


def _run(attain_after, error_after=None, timeout_s=5.0, groups=((1,), (0, 2)), cycles=3000):
    """Run the loop; ``attain_after[i]`` cycles after bit 4 axis i reports homing attained (None: never)."""
    objects = [HomingObjects(19, 1000, 100, 10000, 5, timeout_s) for _ in AXES]
    phase = HomingPhase(AXES, objects, groups)
    log = FrameLog(None)
    now = [10**12]
    fb = Feedback([a.node for a in AXES], log, clock=lambda: now[0])
    logic = LoopLogic(AXES, 2e-3, ride_through_timeouts(2e-3, 50), TableSetpoints(hold_table(AXES, 2e-3)), fb,
                      10**9, record_history=False, handler=phase)
    loop = CyclicLoop(Sink(), log, fb, logic, 50, clock=lambda: now[0], cpu_clock=lambda: 0)
    loop.start(now[0])
    started = [None] * len(AXES)
    first_bit4 = []
    cws = []
    for k in range(cycles):
        now[0] = loop.t_next
        sws = []
        for i in range(len(AXES)):
            cw = logic.cw[i] if logic.rpdo_on else 0
            if cw & 0x10 and started[i] is None:
                started[i] = k
                first_bit4.append(i)
            sw = OE if cw != QS else cia402.encode_statusword(State.QUICK_STOP_ACTIVE)
            if logic.phase in (Phase.FINISH, Phase.DONE):
                sw = cia402.encode_statusword(State.SWITCH_ON_DISABLED)
            if started[i] is not None:
                if error_after and error_after[i] is not None and k - started[i] >= error_after[i]:
                    sw |= 1 << 13
                elif attain_after[i] is not None and k - started[i] >= attain_after[i]:
                    sw |= (1 << 12) | (1 << 10)
            sws.append(sw)
        fb.latest = [(sws[i], 1000 * i, k - 1, k) for i in range(len(AXES))]
        fb.hb_ns = [now[0]] * len(AXES)
        fb.hb_state = [cia402.NMT_OPERATIONAL] * len(AXES)
        log.pump(None)
        loop.cycle(now[0])
        cws.append(list(logic.cw))
        if logic.done:
            break
    log.close()
    return logic, phase, started, first_bit4, cws


def test_groups_home_in_order_and_the_run_ends_disabled():
    logic, phase, started, first, _cws = _run([30, 20, 50])
    assert logic.phase is Phase.DONE and not logic.faults.any
    assert first[0] == 1 and set(first[1:]) == {0, 2}  # Z first, then X and A together
    assert started[0] == started[2] >= started[1] + 20  # the second group after the first attained
    assert phase.attained == [True, True, True]


def test_homing_error_bit_13_stops_every_axis_naming_the_joint():
    logic, phase, _started, _first, cws = _run([None, 20, None], error_after=[40, None, None])
    rows = [f for f in logic.faults.rows if f.kind == HOMING_ERROR]
    assert rows and rows[0].node == 1 and "bit 13" in rows[0].detail
    assert logic.res.stop_kind == "quick"
    k_stop = next(k for k, row in enumerate(cws) if all(cw == QS for cw in row))
    assert k_stop > 0  # a cycle where every axis got QUICK_STOP
    assert not phase.attained[0]


def test_a_joint_not_homed_within_its_timeout_is_a_fault():
    logic, _phase, _started, _first, _cws = _run([None, None, None], timeout_s=0.2, groups=((0, 1, 2),))
    rows = [f for f in logic.faults.rows if f.kind == HOMING_TIMEOUT]
    assert rows and {f.node for f in rows} <= {1, 2, 3} and "0.2 s" in rows[0].detail
    assert 0.2 <= rows[0].time_s <= 0.5


def test_stale_bits_right_after_the_start_edge_do_not_count():
    # a drive that shows "homing attained" at once (left from an earlier run): the group counts as homed only
    # START_CYCLES after its start edge, when the drive has seen bit 4 and answered
    from woodctl.bus.drive.homing import START_CYCLES

    logic, phase, started, _first, _cws = _run([0, 0, 0])
    assert logic.phase is Phase.DONE and phase.attained == [True, True, True]
    assert started[0] - started[1] == START_CYCLES + 1  # counted at START_CYCLES; the next bit 4 one cycle on
