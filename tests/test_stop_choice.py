"""Which controlled stop each fault kind gets, cycle by cycle, on the path-clock rig.

The rig is ``test_operator.PathRig``: the STREAM phase takes its setpoints from the path clock (so the
path-stop branch of :func:`woodctl.bus.loop.stops.on_faults` is reachable), the simulated drives run in lock step
and stay OPERATION_ENABLED until the executor commands otherwise.  Each fault is produced on the wire
(an EMCY frame, a heartbeat that stops or reports another NMT state, a TPDO whose statusword or position
says so, a send error, a signal, a freeze of the loop) while every drive is enabled.

The expected stop is NOT read from ``stops.PATH_STOP_KINDS``: :data:`RESTATED` below is written out from
the reasoning of IEC 60204-1 (stop categories) and CiA 402 (quick stop function), and the tests are
generated from it.  ``test_the_code_table_agrees_with_the_restatement`` then compares the two, kind by kind.
"""

from __future__ import annotations

import can
import pytest
from test_loop import EN, QS
from test_operator import NODES, PathRig, _check_path_stop, _stream_cycles, clock, plan  # noqa: F401 (fixtures)

from woodctl.cia402 import profile as cia402
from woodctl.cia402.profile import State
from woodctl.bus.operator.controls import OperatorControls
from woodctl.bus.loop.faultlog import FaultKind
from woodctl.bus.loop.phases import Phase
from woodctl.bus.loop.stops import PATH_STOP_KINDS

# ---------------------------------------------------------------------------------------------------------
# The restatement.  A path stop (IEC 60204-1 category 1, braked along the plan by the master) is only sound
# when the master can still trust every drive to follow its setpoints: the fault must be the master's own
# (it was told to stop, it froze, it could not send, it missed a reply for a while) and say nothing against
# any drive.  A fault that a drive reports (EMCY, the fault bit, a limit it hit), or that means a drive is
# no longer doing what it is told (it does not follow, it left OPERATION_ENABLED, its NMT state is not
# OPERATIONAL so its PDOs may not be processed, its heartbeat is gone so it may be dead or cut off), gets
# the drive's own quick stop (CiA 402 controlword QUICK_STOP, the drive's ramp 0x605A/0x6085), to every
# axis at once, in the cycle after detection.  Faults that make the master itself blind (its receive
# thread died) or that are a failed path stop, and faults outside streaming, are quick stops too.
# A drive-side limit (statusword bit 11, internal limit active) is drive-side: quick stop.
# ---------------------------------------------------------------------------------------------------------
PATH, QUICK = "path", "quick"
RESTATED = {
    "sigint": PATH,  # the operator's signal: the master is fine, every drive is fine
    "sigterm": PATH,
    "operator-stop": PATH,
    "missed-cycles": PATH,  # the master froze beyond the ride-through; the drives rode it out
    "tpdo-stale": PATH,  # a reply missing for a while; bounded: blind for twice as long escalates
    "send-error": PATH,  # the master could not send one frame
    "emcy": QUICK,  # a drive reports an error
    "heartbeat-loss": QUICK,  # a drive may be dead or cut off
    "nmt-state": QUICK,  # a drive not OPERATIONAL: its RPDOs may be ignored
    "drive-fault": QUICK,  # the statusword's fault bit
    "drive-state": QUICK,  # a drive left OPERATION_ENABLED on its own
    "following-error": QUICK,  # a drive does not follow: following the path would not help
    "rx-thread": QUICK,  # the master is blind to every drive
    "log-write": QUICK,  # the evidence cannot be written: stop at once
    "enable-timeout": QUICK,  # not streaming yet
    "path-stop-overrun": QUICK,  # the path stop itself failed
    "internal-limit": QUICK,  # statusword bit 11: the drive clamped its target at its own limit
    "not-following": QUICK,  # CSP bit 12 clear: the drive ignores the setpoints, a path cannot be followed
    "sighup": PATH,  # the terminal closed: the operator's signal, as SIGTERM
    "other-master": QUICK,  # another master's SYNC/NMT: the drives may obey it, not our path
}


def test_every_fault_kind_is_restated():
    """A new fault kind must be classified here (from the standard's reasoning) before it can pass."""
    missing = sorted({k.value for k in FaultKind} - set(RESTATED))
    assert not missing, f"classify the new fault kind(s) {missing} in RESTATED"


@pytest.mark.parametrize("kind", sorted(k.value for k in FaultKind))
def test_the_code_table_agrees_with_the_restatement(kind):
    want = RESTATED.get(kind, QUICK)  # a limit kind not yet in RESTATED: drive-side, quick
    got = PATH if kind in PATH_STOP_KINDS else QUICK
    assert got == want, f"{kind}: stops.PATH_STOP_KINDS gives the {got} stop, the restatement the {want} stop"


class StopRig(PathRig):
    """PathRig with a heartbeat producer for the drives (every 10 ms) and a tap on the received frames.

    ``tamper(k, msg)`` returns the frame the executor receives instead (or None: the frame is lost);
    ``hb_state(k, node)`` the NMT state a heartbeat reports (None: no heartbeat).
    """

    def __init__(self, *a, hb_timeout_ms=40, **kw):
        super().__init__(*a, **kw)
        self.logic.hb_timeout_ns = int(hb_timeout_ms * 1e6)
        self.tamper = lambda k, msg: msg
        self.hb_state = lambda k, node: cia402.NMT_OPERATIONAL

    def drain(self):
        while True:
            m = self.rx.recv(0)
            if m is None:
                return
            m = self.tamper(self.loop.k, m)
            if m is not None:
                self.fb.on_message_received(m)

    def cycle(self, late_ns=0):
        k = self.loop.k
        if k % 5 == 0:
            for n in NODES:
                st = self.hb_state(k, n)
                if st is not None:
                    self.fb.on_message_received(
                        can.Message(arbitration_id=cia402.HEARTBEAT_BASE + n, data=[st], is_extended_id=False)
                    )
        return super().cycle(late_ns)

    def stream_until(self, n):
        while len(_stream_cycles(self)) < n:
            self.cycle()
        assert [d.state for d in self.drives] == [State.OPERATION_ENABLED] * len(NODES)
        return self.loop.k


@pytest.fixture
def srig(request, plan, clock):  # noqa: F811
    made = []

    def make(**kw):
        r = StopRig(f"stop-{request.node.name}-{len(made)}", plan, clock, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _tpdo_node(msg):
    for n in NODES:
        if msg.arbitration_id == cia402.tpdo1_cob_id(n):
            return n
    return None


def _rewrite_tpdo(msg, sw=None, dpos=0):
    sw0 = msg.data[0] | (msg.data[1] << 8)
    pos = int.from_bytes(bytes(msg.data[2:6]), "little", signed=True) + dpos
    data = bytearray(msg.data)
    data[0:2] = (sw0 if sw is None else sw).to_bytes(2, "little")
    data[2:6] = pos.to_bytes(4, "little", signed=True)
    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, timestamp=msg.timestamp)


# --------------------------------------------------------------------------- drive-side scenarios
# Each makes node 2 (axis 1) show the fault from cycle k0 on, while every simulated drive stays enabled.


def _emcy(r, k0):
    """An EMCY (CiA 301 0x1000 generic error) from a drive that stays OPERATION_ENABLED (a warning-like EMCY)."""
    sent = []

    def tamper(k, m):
        if k >= k0 and not sent:
            sent.append(k)
            r.fb.on_message_received(
                can.Message(arbitration_id=cia402.EMCY_BASE + 2, data=[0x00, 0x10, 0x01, 0, 0, 0, 0, 0])
            )
        return m

    r.tamper = tamper


def _heartbeat_loss(r, k0):
    r.hb_state = lambda k, n: None if (n == 2 and k >= k0) else cia402.NMT_OPERATIONAL


def _nmt_state(r, k0):
    r.hb_state = lambda k, n: cia402.NMT_PRE_OPERATIONAL if (n == 2 and k >= k0) else cia402.NMT_OPERATIONAL


def _following_error(r, k0):
    """Node 2's encoder reports the axis 5 following-error windows off its setpoint."""
    cpu = r.logic.axes[1].counts_per_unit
    off = int(5 * r.logic.axes[1].following_error * cpu)
    r.tamper = lambda k, m: _rewrite_tpdo(m, dpos=off) if k >= k0 and _tpdo_node(m) == 2 else m


def _fault_bit(r, k0):
    """Node 2's TPDO statusword says FAULT (0x0008 | voltage enabled), its model still enabled."""
    sw = cia402.encode_statusword(State.FAULT)
    r.tamper = lambda k, m: _rewrite_tpdo(m, sw=sw) if k >= k0 and _tpdo_node(m) == 2 else m


def _limit_bit(r, k0):
    """Statusword bit 11 (internal limit active) on node 2, the drive still OPERATION_ENABLED."""
    sw = cia402.encode_statusword(State.OPERATION_ENABLED, cia402.SW_INTERNAL_LIMIT)
    r.tamper = lambda k, m: _rewrite_tpdo(m, sw=sw) if k >= k0 and _tpdo_node(m) == 2 else m


def _not_following(r, k0):
    """CSP statusword bit 12 (drive follows the command value) clear on node 2, the drive still enabled."""
    r.tamper = lambda k, m: (
        _rewrite_tpdo(m, sw=(m.data[0] | m.data[1] << 8) & ~0x1000) if k >= k0 and _tpdo_node(m) == 2 else m
    )


DRIVE_SIDE = [
    ("emcy", _emcy),
    ("heartbeat-loss", _heartbeat_loss),
    ("nmt-state", _nmt_state),
    ("following-error", _following_error),
    ("drive-fault", _fault_bit),
    ("internal-limit", _limit_bit),
    ("not-following", _not_following),
]


@pytest.mark.parametrize(("kind", "make"), DRIVE_SIDE)
def test_a_drive_side_fault_gets_the_quick_stop_in_the_next_cycle(srig, kind, make):
    assert RESTATED.get(kind, QUICK) == QUICK  # these scenarios are the restatement's drive-side kinds
    r = srig()
    k0 = r.stream_until(600)
    make(r, k0)
    res = r.run(max_cycles=20000)
    f = res.faults[0]
    assert f.kind == kind and f.node == 2, [x.line() for x in res.faults]
    k = res.first_fault_cycle
    assert res.stop_kind == QUICK and not res.path_stop_escalated
    assert Phase.PATH_STOP not in r.phases and Phase.STOP in r.phases
    assert r.phases[k - 1] is Phase.STREAM  # detected while streaming
    for node in NODES:
        assert [cw for kk, _t, cw, _ in r.rpdos(node) if kk == k] == [EN], node  # enabled up to detection
        assert [cw for kk, _t, cw, _ in r.rpdos(node) if kk == k + 1] == [QS], node  # QUICK_STOP, every node
    assert res.exit_reason == "fault"


def test_another_masters_sync_gets_the_quick_stop_in_the_next_cycle(srig):
    """A foreign SYNC while streaming: no drive is at fault, yet none can be trusted to follow our path."""
    r = srig()
    k0 = r.stream_until(600)
    r.fb.watch.arm()  # as execute does after listening (woodctl.bus.listen)
    sent = []

    def tamper(k, m):
        if k >= k0 and not sent:
            sent.append(k)
            r.fb.on_message_received(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
        return m

    r.tamper = tamper
    res = r.run(max_cycles=20000)
    f = res.faults[0]
    assert f.kind == "other-master" and f.node is None and "SYNC" in f.detail, [x.line() for x in res.faults]
    k = res.first_fault_cycle
    assert res.stop_kind == QUICK and Phase.PATH_STOP not in r.phases
    for node in NODES:
        assert [cw for kk, _t, cw, _ in r.rpdos(node) if kk == k + 1] == [QS], node


# --------------------------------------------------------------------------- master-side scenarios


def test_master_side_kinds_have_scenarios():
    covered = {"sigint", "operator-stop", "missed-cycles", "tpdo-stale", "send-error"}
    assert covered == {k for k, v in RESTATED.items() if v == PATH} - {"sigterm", "sighup"}  # as SIGINT


def test_signal_gets_the_path_stop(srig):
    r = srig(signal_at_cycle=700)
    res = r.run(max_cycles=20000)
    assert RESTATED["sigint"] == PATH and res.exit_reason == "interrupted"
    _check_path_stop(r, res, FaultKind.SIGINT)


def test_operator_stop_gets_the_path_stop(srig):
    ctl = OperatorControls()
    r = srig(controls=ctl)
    r.stream_until(500)
    ctl.stop()
    res = r.run(max_cycles=20000)
    assert RESTATED["operator-stop"] == PATH
    _check_path_stop(r, res, FaultKind.OPERATOR_STOP)


def test_missed_cycles_get_the_path_stop(srig):
    r = srig(hb_timeout_ms=10**6)  # the freeze also silences the test's heartbeat producer
    res = r.run(stall_at_cycle=600, stall_ns=110_000_000, max_cycles=20000)
    assert RESTATED["missed-cycles"] == PATH
    _check_path_stop(r, res, FaultKind.MISSED_CYCLES)


def test_a_stale_tpdo_gets_the_path_stop(srig):
    """Node 2's TPDOs lost for the stale limit + 2 cycles (under twice the limit: no escalation)."""
    r = srig()
    k0 = r.stream_until(600)
    n_lost = r.logic.stale + 2
    r.tamper = lambda k, m: None if k0 <= k < k0 + n_lost and _tpdo_node(m) == 2 else m
    res = r.run(max_cycles=20000)
    assert RESTATED["tpdo-stale"] == PATH
    _check_path_stop(r, res, FaultKind.TPDO_STALE)
    assert res.faults[0].node == 2


def test_a_send_error_gets_the_path_stop(srig):
    r = srig()
    r.stream_until(600)
    r.bus.fail = True
    r.cycle()
    r.bus.fail = False
    res = r.run(max_cycles=20000)
    assert RESTATED["send-error"] == PATH
    _check_path_stop(r, res, FaultKind.SEND_ERROR)


def test_an_emcy_error_reset_is_no_fault(srig):
    """CiA 301: an EMCY with error code 0x0000 reports 'error reset / no error': no fault, no stop."""
    r = srig()
    k0 = r.stream_until(600)
    sent = []

    def tamper(k, m):
        if k >= k0 and not sent:
            sent.append(k)
            r.fb.on_message_received(can.Message(arbitration_id=cia402.EMCY_BASE + 2, data=[0, 0, 0, 0, 0, 0, 0, 0]))
        return m

    r.tamper = tamper
    res = r.run(max_cycles=20000)
    assert sent and res.exit_reason == "completed" and res.faults == [] and res.stop_kind is None
