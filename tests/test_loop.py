"""The cyclic loop's logic, deterministically: lock-step simulated drives and an injected clock, no real time.

The rig drives :class:`woodctl.bus.loop.cyclic.CyclicLoop` one cycle at a time at
a time the test chooses; every frame the loop sends is delivered to
simulated CiA 402 drives (``woodctl.sim``, ``threaded=False``) at once, and
their answers are decoded before the next cycle.  The references are the
setpoint table (which rows must reach the drive, in which order), the CiA
402 controlwords, and the time limits' rules.
"""

from __future__ import annotations

import math
import sys

import can
import pytest

from woodctl.cia402 import profile as cia402
from woodctl.cia402.profile import Command, State
from woodctl.bus.config import AxisConfig, LoopTimeouts, ride_through_timeouts, strict_timeouts
from woodctl.bus.loop.cyclic import CyclicLoop
from woodctl.bus.loop.faultlog import FaultKind
from woodctl.bus.log import FrameLog
from woodctl.bus.loop.phases import LoopLogic, Phase
from woodctl.bus.loop.receiver import Feedback
from woodctl.bus.motion.setpoints import TableSetpoints, build_table
from woodctl.bus.loop.tracking import REBASE_AFTER, TpdoTracker

CPU = 1e6                      # counts per m
QS = cia402.CONTROLWORD[Command.QUICK_STOP]
EN = cia402.CONTROLWORD[Command.ENABLE_OPERATION]


class _Joint:
    def __init__(self, name, v_max, a_max):
        self.name, self.v_max, self.a_max, self.j_max = name, v_max, a_max, None


class QuinticPlan:
    """Rest-to-rest quintic per axis (closed form): q = q0 + d (10 s^3 - 15 s^4 + 6 s^5), s = t / T."""

    def __init__(self, q0, d, T, v_max=0.6, a_max=0.8):
        self.q0, self.d, self.total_time = list(q0), list(d), float(T)
        self.joints = [_Joint(f"J{i + 1}", v_max, a_max) for i in range(len(q0))]
        self.n_joints = len(q0)

    def sample(self, t):
        import numpy as np
        s = np.clip(np.asarray(t, dtype=float) / self.total_time, 0.0, 1.0)[:, None]
        b = s ** 3 * (10 - 15 * s + 6 * s * s)
        q = np.asarray(self.q0) + np.asarray(self.d) * b
        return q, np.zeros_like(q), np.zeros_like(q)


def axes_for(plan, nodes, fe=0.01, tol=0.001):
    return [AxisConfig(node=n, name=j.name, counts_per_unit=CPU, v_max=j.v_max, a_max=j.a_max, following_error=fe,
                       start_tolerance=tol) for n, j in zip(nodes, plan.joints)]


class DriveBus:
    """The loop's bus: records what is sent, at which (fake) time, and hands every frame to the drives."""

    def __init__(self, rig):
        self.rig = rig
        self.sent: list[tuple[int, int, int, bytes]] = []      # (cycle, t_ns, id, data)
        self.fail = False

    def send(self, msg, timeout=None):
        if self.fail:
            raise can.CanOperationError("No buffer space available", 105)
        self.sent.append((self.rig.loop.k, self.rig.t_ns, msg.arbitration_id, bytes(msg.data)))
        if self.rig.drives is not None:
            self.rig.drives.feed(msg)


class Rig:
    """Lock-step executor + simulated drives on one fake clock (ns)."""

    def __init__(self, channel, plan, nodes=(1, 2), drive_nodes=None, cycle_s=2e-3, timeouts=None, injections=(),
                 initial=None, sync_factor=None, hb_timeout_ms=10**6, master_stalls=()):
        from woodctl.sim.rig import start_drives
        self.t_ns = 1_000_000_000_000
        self.cycle_s = cycle_s
        self.table = build_table(plan, cycle_s, [CPU] * len(nodes))
        to = timeouts or ride_through_timeouts(cycle_s, 50)
        factor = sync_factor or (to.drive_sync_timeout_s / cycle_s)
        drive_nodes = list(drive_nodes or nodes)
        init = initial if initial is not None else [plan.q0[i] for i, n in enumerate(nodes) if n in drive_nodes]
        self.drives = None
        self.rx = can.Bus(interface="virtual", channel=channel)
        self.drives = start_drives({"interface": "virtual", "channel": channel}, drive_nodes, cycle_s, CPU,
                                   initial_positions=init, faults=list(injections), threaded=False,
                                   clock=lambda: self.t_ns / 1e9, heartbeat_ms=0, sync_timeout_factor=factor)
        for n in drive_nodes:
            self.drives[n].od_write(0x6060, 0, cia402.MODE_CSP)
        self.log = FrameLog(None)
        self.fb = Feedback(list(nodes), self.log, clock=lambda: self.t_ns)
        self.logic = LoopLogic(axes_for(plan, nodes), cycle_s, to, TableSetpoints(self.table), self.fb,
                               hb_timeout_ms, master_stalls=master_stalls)
        self.bus = DriveBus(self)
        self.loop = CyclicLoop(self.bus, self.log, self.fb, self.logic, heartbeat_ms=50,
                               clock=lambda: self.t_ns, cpu_clock=lambda: 0)
        self.loop.start(self.t_ns)
        self.phases: list[Phase] = []

    def close(self):
        self.drives.stop()
        self.rx.shutdown()
        self.log.close()

    def drain(self):
        while True:
            m = self.rx.recv(0)
            if m is None:
                return
            self.fb.on_message_received(m)

    def cycle(self, late_ns=0):
        """One cycle woken ``late_ns`` after its deadline."""
        self.t_ns = self.loop.t_next + late_ns
        self.drives.poll(self.t_ns / 1e9)
        self.drain()
        self.loop.cycle(self.t_ns)
        self.drain()
        self.phases.append(self.logic.phase)
        stall = self.logic.stall_request_ms
        if stall:
            self.logic.stall_request_ms = 0.0
            return int(stall * 1e6)
        return 0

    def run(self, max_cycles=5000, stall_at_cycle=None, stall_ns=0):
        """Until DONE; a master-stall request (or ``stall_at_cycle``) makes the next wake-up late."""
        late = 0
        for _ in range(max_cycles):
            if self.logic.done:
                break
            if stall_at_cycle is not None and self.loop.k == stall_at_cycle:
                late = stall_ns
            late = self.cycle(late)
        assert self.logic.done, self.logic.phase
        return self.loop.finish()

    # -- what the drives saw ---------------------------------------------
    def rpdos(self, node):
        """(cycle, t_ns, controlword, target) of every RPDO sent to ``node``."""
        cob = cia402.rpdo1_cob_id(node)
        return [(k, t, *cia402.unpack_rpdo(d)) for k, t, i, d in self.bus.sent if i == cob]

    def syncs(self):
        return [(k, t) for k, t, i, _d in self.bus.sent if i == cia402.SYNC_COB_ID]


@pytest.fixture
def rig(request):
    made = []

    def make(plan, **kw):
        r = Rig(f"loop-{request.node.name}-{len(made)}", plan, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


PLAN = QuinticPlan([0.2, 0.5], [0.02, -0.015], 0.5)


def _stream_targets(r, node):
    """Targets of the RPDOs sent while streaming (the cycles in which the STREAM phase decided them + 1)."""
    k_stream = [k for k, p in enumerate(r.phases) if p is Phase.STREAM]
    first, last = k_stream[0] + 1, k_stream[-1] + 1
    return [tgt for k, _t, _cw, tgt in r.rpdos(node) if first <= k <= last]


# --------------------------------------------------------------------------- a clean run

def test_clean_run_streams_every_row_once_in_order(rig):
    r = rig(PLAN)
    res = r.run()
    assert res.exit_reason == "completed" and res.faults == []
    assert [s.name for s in res.final_states] == ["SWITCH_ON_DISABLED"] * 2
    assert max(res.final_error) <= 2 / CPU
    order = []
    for p in r.phases:
        if not order or order[-1] is not p:
            order.append(p)
    assert order == [Phase.WAIT_FEEDBACK, Phase.ENABLE, Phase.STREAM, Phase.SETTLE, Phase.FINISH, Phase.DONE]
    for j, node in enumerate((1, 2)):
        sent = _stream_targets(r, node)
        table = [int(x) for x in r.table.counts[:, j]]
        assert sent == table[: len(sent)] and len(sent) == len(table) - 1      # row 0 .. the row before the last
    assert res.missed_cycles == 0 and res.tpdo_late == 0


def test_send_error_is_a_fault_not_an_exception(rig):
    r = rig(PLAN)
    for _ in range(5):
        r.cycle()
    r.bus.fail = True
    r.cycle()
    r.bus.fail = False
    res = r.run()
    assert res.faults[0].kind == FaultKind.SEND_ERROR and "No buffer space" in res.faults[0].detail
    assert res.send_errors >= 1 and res.exit_reason == "fault"


# --------------------------------------------------------------------------- faults

def test_fault_in_cycle_k_gives_quick_stop_controlwords_at_k_plus_1(rig):
    from woodctl.sim.faults import parse_inject
    r = rig(PLAN, injections=[parse_inject("emcy:node=2:at=0.25")])       # at the plan's top speed
    res = r.run()
    first = res.faults[0]
    assert first.kind == FaultKind.EMCY and first.node == 2
    k = res.first_fault_cycle
    for node in (1, 2):
        before = [cw for kk, _t, cw, _ in r.rpdos(node) if kk == k]
        after = [cw for kk, _t, cw, _ in r.rpdos(node) if kk == k + 1]
        assert before == [EN] and after == [QS], (node, before, after)
    assert res.exit_reason == "fault" and res.stop_latency_s is not None
    assert all(s in (State.SWITCH_ON_DISABLED,) for s in res.final_states), res.final_states
    assert Phase.STOP in r.phases and Phase.STOP_DISABLE in r.phases and r.phases[-1] is Phase.DONE
    # the drives are disabled only at standstill, and the tracking history goes on through the stop ramp
    h = res.history
    t_fault = (k - r.logic.k_stream0) * r.cycle_s
    act = h["actual_counts"][h["t"] > t_fault]
    steps = abs(act[1:] - act[:-1]).max(axis=1)
    assert (steps[:3] > 0).all() and (steps[-8:] == 0).all(), steps
    assert res.standstill_s is not None and res.standstill_s >= res.stop_latency_s


def test_drive_without_tpdos_is_read_and_reset_by_sdo(rig):
    """sync-loss: the drive stops answering SYNC -> tpdo-stale; its state comes by SDO, FAULT is reset by SDO."""
    from woodctl.sim.faults import parse_inject
    r = rig(PLAN, injections=[parse_inject("sync-loss:node=1:at=0.05")],
            timeouts=ride_through_timeouts(2e-3, 50, 0.02))
    res = r.run()
    assert res.faults[0].kind == FaultKind.TPDO_STALE and res.faults[0].node == 1
    sdo = [(k, bytes(d)) for k, _t, i, d in r.bus.sent if i == cia402.SDO_RX_BASE + 1]
    assert any(d[:4] == bytes([0x40, 0x41, 0x60, 0]) for _k, d in sdo)                     # 0x6041 read
    writes = [d[4] | d[5] << 8 for _k, d in sdo if d[:4] == bytes([0x2B, 0x40, 0x60, 0])]  # 0x6040 written
    assert writes[:2] == [0x0000, 0x0080]                                                   # bit-7 edge
    assert r.drives[1].state is State.SWITCH_ON_DISABLED and r.drives[2].state is State.SWITCH_ON_DISABLED


def test_heartbeat_loss_detected_within_the_timeout_plus_one_cycle(rig):
    r = rig(PLAN, hb_timeout_ms=30)
    last_hb = {}
    res = None
    for _ in range(3000):
        if r.logic.done:
            break
        k = r.loop.k
        for node in (1, 2):
            if k % 5 == 0 and not (node == 2 and k > 60):          # drive 2 falls silent after cycle 60
                r.fb.on_message_received(can.Message(arbitration_id=0x700 + node, data=[0x05], is_extended_id=False))
                last_hb[node] = r.t_ns
        r.cycle()
    res = r.loop.finish()
    f = res.faults[0]
    assert f.kind == FaultKind.HEARTBEAT_LOSS and f.node == 2
    t_detect = r.loop.t_next - (r.loop.k - f.cycle) * r.loop.cycle_ns        # deadline of the detecting cycle
    assert 30e6 < t_detect - last_hb[2] <= 30e6 + r.loop.cycle_ns + 1
    assert res.stop_latency_s <= 0.030 + 2 * 2e-3


# --------------------------------------------------------------------------- phase exits

def test_wait_feedback_exit_on_silent_node(rig):
    r = rig(PLAN, nodes=(1, 2), drive_nodes=(1,), timeouts=ride_through_timeouts(2e-3, 50).scaled(feedback_s=0.05))
    res = r.run()
    assert res.faults[0].kind == FaultKind.TPDO_STALE and "node(s) 2" in res.faults[0].detail
    assert Phase.ENABLE not in r.phases


def test_start_too_far_is_refused_before_anything_is_enabled(rig):
    r = rig(PLAN, initial=[0.2, 0.51])                      # axis 2 is 10 mm away; tolerance 1 mm
    res = r.run()
    assert res.exit_reason == "refused" and "axis 2 (J2, node 2) is 0.01" in res.refusal
    assert r.rpdos(1) == [] and r.rpdos(2) == []            # no controlword ever sent
    assert r.drives[1].state is State.SWITCH_ON_DISABLED


def test_enable_timeout(rig):
    r = rig(PLAN, timeouts=ride_through_timeouts(2e-3, 50).scaled(enable_s=0.003))
    res = r.run()
    assert res.faults[0].kind == FaultKind.ENABLE_TIMEOUT
    assert Phase.STREAM not in r.phases and Phase.STOP_DISABLE in r.phases and r.phases[-1] is Phase.DONE


def test_preroll_blends_to_the_plan_start_within_half_the_limits(rig):
    r = rig(PLAN, initial=[0.2 + 0.0008, 0.5 - 0.0005])    # inside the tolerance, > 1 count away
    res = r.run()
    assert res.exit_reason == "completed"
    pre = [k for k, p in enumerate(r.phases) if p is Phase.PREROLL]
    assert pre
    tg = [t for k, _t, _cw, t in r.rpdos(1) if pre[0] + 1 <= k <= pre[-1] + 1]
    steps = [abs(b - a) / CPU / 2e-3 for a, b in zip(tg, tg[1:])]
    assert max(steps) <= 0.5 * 0.6 + 1e-3 and tg[-1] == int(r.table.counts[0, 0])


# --------------------------------------------------------------------------- stalls

def test_stall_below_the_ride_through_completes_without_a_doubled_step(rig):
    """An 80 ms stall of the executor mid-stream (limit 104 ms): the drive sees one long SYNC gap, then the
    next row; every row reaches it once, in order; SYNCs stay on the time grid."""
    r = rig(PLAN)
    res = r.run(stall_at_cycle=60, stall_ns=80_000_000)
    assert res.exit_reason == "completed", [f.line() for f in res.faults]
    assert res.missed_cycles == 40 and len(res.stalls) == 1 and abs(res.stalls[0].ms - 80.0) < 1e-6
    for j, node in enumerate((1, 2)):
        sent = _stream_targets(r, node)
        table = [int(x) for x in r.table.counts[:, j]]
        assert sent == table[: len(sent)]                                   # no row skipped, none repeated
    syncs = r.syncs()
    t0 = syncs[0][1]
    assert all((t - t0) % r.loop.cycle_ns == 0 for _k, t in syncs)          # on the grid
    gaps = sorted({t1 - t0_ for (_a, t0_), (_b, t1) in zip(syncs, syncs[1:])})
    assert gaps == [r.loop.cycle_ns, 41 * r.loop.cycle_ns]
    assert all(d.state is State.SWITCH_ON_DISABLED and not d.emcy for d in r.drives)   # no drive fault


def test_stall_above_the_ride_through_stops(rig):
    r = rig(PLAN)
    res = r.run(stall_at_cycle=60, stall_ns=150_000_000)
    first = res.faults[0]
    assert first.kind == FaultKind.MISSED_CYCLES and "75 cycles missed" in first.detail
    k = res.first_fault_cycle
    assert k == 60 and [cw for kk, _t, cw, _ in r.rpdos(1) if kk == k + 1] == [QS]
    assert res.exit_reason == "fault"


def test_master_stall_injection_requests_the_freeze(rig):
    r = rig(PLAN, master_stalls=((0.05, 30.0),))
    res = r.run()
    assert res.exit_reason == "completed" and res.missed_cycles == 15


def test_strict_limits_stop_at_the_first_missed_cycle(rig):
    """Real drives trip after 1.5 x 0x1006 without SYNC: one missed cycle is already over the limit."""
    to = strict_timeouts(2e-3, 50, 150)
    assert to.max_missed(2e-3) == 0 and math.isclose(to.ride_through_s, 3e-3)
    r = rig(PLAN, timeouts=to, sync_factor=1.5)
    res = r.run(stall_at_cycle=60, stall_ns=2_500_000)
    assert res.faults[0].kind == FaultKind.MISSED_CYCLES and res.first_fault_cycle == 60


@pytest.mark.parametrize("cycle_s,hb,hbt,ride_ms,stale_ms", [
    (2e-3, 50, 150, 3.0, 20.0),          # SYNC watchdog 1.5 cycles; 0x6066 = 10 cycles
    (1e-3, 50, 150, 1.5, 10.0),
    (20e-3, 50, 150, 30.0, 200.0),
    (50e-3, 100, 120, 20.0, 500.0),      # heartbeat: 120 - 100 ms of slack is less than 1.5 cycles
])
def test_strict_rule(cycle_s, hb, hbt, ride_ms, stale_ms):
    to = strict_timeouts(cycle_s, hb, hbt)
    assert to.ride_through_s * 1e3 == pytest.approx(max(ride_ms, cycle_s * 1e3))
    assert to.stale_tpdo_s * 1e3 == pytest.approx(stale_ms)


def test_ride_through_rule_covers_a_100_ms_freeze():
    for cyc in (1e-3, 2e-3, 5e-3):
        to = ride_through_timeouts(cyc, 50)
        gap = (int(0.100 / cyc) + 1) * cyc                   # a 100 ms freeze: at most this SYNC gap
        assert gap <= (to.max_missed(cyc) + 1) * cyc <= to.drive_sync_timeout_s
        assert to.stale_cycles(cyc) * cyc >= 0.100


# --------------------------------------------------------------------------- TPDO accounting

def test_tpdo_tracker_owed_and_late_accounting():
    tr = TpdoTracker(1)
    count = 0
    latest = [(0x0237, 0, -1, 0)]
    # SYNC k: the drive's answer to SYNC k arrives before deadline k+1 (tagged with sync index k)
    for k in range(10):
        tr.snapshot(latest)
        tr.update(k, counting=True)
        assert tr.sample[0] == (k >= 1) and tr.fresh[0] == (k >= 1)
        count += 1
        latest = [(0x0237, k, k, count)]
    assert tr.late == 1                                 # cycle 0: nothing yet
    # the answer to SYNC 10 is late: it arrives after deadline 11 (still tagged 11)
    tr.snapshot(latest)
    tr.update(10, True)
    assert tr.sample[0]
    tr.snapshot(latest)
    tr.update(11, True)                                 # nothing new: not fresh, counted late
    assert not tr.fresh[0] and not tr.sample[0] and tr.late == 2
    count += 1
    latest = [(0x0237, 10, 11, count)]                  # the late one (answers 10, arrived during 11)
    tr.snapshot(latest)
    tr.update(12, True)
    assert tr.fresh[0] and not tr.sample[0]             # fresh by its tag, but one answer is still owed
    count += 1
    latest = [(0x0237, 11, 12, count)]                  # the answer to 11 comes during 12, not yet the one to 12
    tr.snapshot(latest)
    tr.update(13, True)
    assert tr.fresh[0] and not tr.sample[0]             # still one behind
    count += 2
    latest = [(0x0237, 13, 13, count)]                  # it catches up: the answers to 12 and 13 during 13
    tr.snapshot(latest)
    tr.update(14, True)
    assert tr.sample[0] and tr.late == 2                # nothing owed any more


def test_tpdo_tracker_rebaselines_after_a_lost_tpdo():
    tr = TpdoTracker(1)
    count, k = 0, 0
    latest = [(0x0237, 0, -1, 0)]
    for k in range(5):
        tr.snapshot(latest)
        tr.update(k, False)
        count += 1
        latest = [(0x0237, k, k, count)]
    k = 5
    tr.snapshot(latest)
    tr.update(k, False)
    latest = [(0x0237, k, k, count)]                    # the answer to SYNC 5 is lost: the count stays
    samples = []
    for k in range(6, 6 + REBASE_AFTER + 3):
        tr.snapshot(latest)
        tr.update(k, False)
        samples.append(tr.sample[0])
        count += 1
        latest = [(0x0237, k, k, count)]
    assert not any(samples[1:REBASE_AFTER]) and all(samples[REBASE_AFTER + 1:])


# --------------------------------------------------------------------------- allocation

def test_a_streaming_cycle_allocates_nothing_that_stays():
    """Memory traced to woodctl.bus over 2000 streaming cycles: nothing accumulates (echo drives feed back)."""
    import tracemalloc
    plan = QuinticPlan([0.2, 0.5], [0.5, -0.5], 10.0)
    table = build_table(plan, 2e-3, [CPU, CPU])
    log = FrameLog(None)
    now = [10**12]
    fb = Feedback([1, 2], log, clock=lambda: now[0])

    class Sink:
        def send(self, msg, timeout=None):
            pass

    logic = LoopLogic(axes_for(plan, (1, 2)), 2e-3, ride_through_timeouts(2e-3, 50), TableSetpoints(table), fb,
                      10**9, record_history=True)
    loop = CyclicLoop(Sink(), log, fb, logic, 50, clock=lambda: now[0], cpu_clock=lambda: 0)
    loop.start(now[0])
    sw = cia402.encode_statusword(State.OPERATION_ENABLED)
    start = [int(table.counts[0, i]) for i in range(2)]
    snap0 = None
    tracemalloc.start(1)
    try:
        for k in range(2600):
            now[0] = loop.t_next
            fb.latest = [(sw, logic.target[i] if logic.rpdo_on else start[i], k - 1, k) for i in range(2)]
            fb.hb_ns = [now[0]] * 2
            fb.hb_state = [cia402.NMT_OPERATIONAL] * 2
            log.pump(None)                            # the receive thread's job
            if k == 600:
                snap0 = tracemalloc.take_snapshot()
            loop.cycle(now[0])
            assert logic.phase in (Phase.WAIT_FEEDBACK, Phase.ENABLE, Phase.STREAM), \
                [f.line() for f in logic.faults.rows]
        log.pump(None)
        snap1 = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
        log.close()
    flt = [tracemalloc.Filter(True, "*woodctl/bus/*")]
    grown = sum(st.size_diff for st in snap1.filter_traces(flt).compare_to(snap0.filter_traces(flt), "filename"))
    assert logic.phase is Phase.STREAM
    assert grown <= 512, grown                          # bytes: the live targets, no per-cycle growth
