"""Operator controls in the loop's logic: the path clock as setpoint source, hold, resume, override, path stop.

Lock-step simulated drives and an injected clock (the rig of ``test_loop.py``), no real time.  The plan is
the HIL suite's short 3-5-3 plan (2.37 s, 4 joints, up to 0.98 a_max).  References: the setpoint table (the
stream at r = 1), a standalone replay of the path clock with the same commands (which tau reaches the drive,
cycle by cycle), the plan evaluated at tau, and the CiA 402 controlwords.
"""

from __future__ import annotations

import copy
import math
import threading

import numpy as np
import pytest
from test_loop import CPU, EN, QS, Rig

from woodctl.cia402 import profile as cia402
from woodctl.cia402.profile import State
from woodctl.bus.operator.controls import OperatorControls
from woodctl.bus.loop.cyclic import CyclicLoop
from woodctl.bus.loop.faultlog import FaultKind
from woodctl.bus.motion.pathclock import PathClock, PathSampler
from woodctl.bus.motion.pathsource import PathSetpoints
from woodctl.bus.loop.phases import LoopLogic, Phase
from woodctl.bus.motion.setpoints import build_table
from woodctl.errors import UsageError

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
SHORT_TIMES = (0.69, 0.9, 0.78)
NODES = (1, 2, 3, 4)
DIS = cia402.CONTROLWORD[cia402.Command.DISABLE_VOLTAGE]


@pytest.fixture(scope="module")
def plan():
    from woodctl.planner import plan_from_times
    from woodctl.task import load_task

    p = plan_from_times(load_task(ROOT / "hil" / "data" / "short.toml"), SHORT_TIMES)
    assert p.feasible
    return p


@pytest.fixture(scope="module")
def clock(plan):
    return PathClock(plan, 2e-3)


class PathRig(Rig):
    """The lock-step rig with the STREAM phase's setpoints from the path clock."""

    def __init__(self, channel, plan, clock, controls=None, events=(), signal_at_cycle=None, **kw):
        q0 = [float(x) for x in plan.sample(np.array([0.0]))[0][0]]
        plan.q0 = q0
        super().__init__(channel, plan, nodes=NODES, **kw)
        self.source = PathSetpoints(self.table, clock, PathSampler(plan, [CPU] * 4))
        self.sig = None
        self.signal_at_cycle = signal_at_cycle
        self.logic = LoopLogic(
            self.logic.axes,
            self.cycle_s,
            self.logic.timeouts,
            self.source,
            self.fb,
            10**6,
            signal_flag=lambda: self.sig,
            controls=controls,
            operator_events=events,
        )
        self.loop = CyclicLoop(
            self.bus, self.log, self.fb, self.logic, heartbeat_ms=50, clock=lambda: self.t_ns, cpu_clock=lambda: 0
        )
        self.loop.start(self.t_ns)

    def cycle(self, late_ns=0):
        if self.signal_at_cycle is not None and self.loop.k == self.signal_at_cycle:
            self.sig = ("sigint", self.loop.t_next)
        return super().cycle(late_ns)


@pytest.fixture
def prig(request, plan, clock):
    made = []

    def make(**kw):
        r = PathRig(f"op-{request.node.name}-{len(made)}", plan, clock, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _stream_cycles(r):
    return [k for k, p in enumerate(r.phases) if p is Phase.STREAM]


def _sent(r, node, first, last):
    return [(k, cw, tgt) for k, _t, cw, tgt in r.rpdos(node) if first <= k <= last]


def test_nominal_rate_streams_the_table_exactly(prig, plan):
    """r = 1 and no command: the stream is the setpoint table row for row (as without the clock)."""
    r = prig()
    res = r.run()
    assert res.exit_reason == "completed" and res.stop_kind is None
    ks = _stream_cycles(r)
    for j, node in enumerate(NODES):
        sent = [t for _k, _cw, t in _sent(r, node, ks[0] + 1, ks[-1] + 1)]
        table = [int(x) for x in r.table.counts[:, j]]
        assert sent == table[: len(sent)] and len(sent) == len(table) - 1
    h = res.history
    s = h["t"] >= 0
    assert np.allclose(h["tau"][s][: len(ks) - 5], h["t"][s][: len(ks) - 5], atol=1e-9)  # tau = t at r = 1
    assert np.all(h["rate"][s][: len(ks) - 5] == 1.0)


def _replay(clock, events, n_cycles):
    """The path times the loop must send: a standalone copy of the clock stepped with the same commands."""
    c = copy.copy(clock)
    taus = []
    for k in range(n_cycles):
        for t, cmd, v in events:
            if abs(t - k * c.dt) < 1e-9:
                getattr(c, {"override": "set_override"}.get(cmd, cmd))(*([v] if cmd == "override" else []))
        taus.append(c.step())
    return taus


def test_hold_and_resume_follow_the_clock_and_finish_at_the_plan_end(prig, plan, clock):
    events = [(0.8, "hold", math.nan), (2.2, "resume", math.nan)]
    r = prig(events=events)
    res = r.run(max_cycles=20000)
    assert res.exit_reason == "completed" and res.faults == [], [f.line() for f in res.faults]
    ks = _stream_cycles(r)
    sampler = PathSampler(plan, [CPU] * 4)
    taus = _replay(clock, events, len(ks))
    held = [i for i in range(1, len(taus)) if taus[i] == taus[i - 1] and taus[i] < plan.total_time]
    assert held and 0.8 < taus[held[0]] < plan.total_time and (held[-1] - held[0]) * 2e-3 > 0.2
    for j, node in enumerate(NODES):
        sent = [t for _k, _cw, t in _sent(r, node, ks[0] + 2, ks[-1] + 1)]
        want = [sampler.counts(tau, [0] * 4)[j] for tau in taus[: len(sent)]]
        assert sent == want  # the plan at tau_k, SYNC by SYNC
    # held: every drive enabled, the setpoint constant, the axis still
    for node in NODES:
        cws = {cw for _k, cw, _t in _sent(r, node, ks[0] + 1, ks[-1] + 1)}
        assert cws == {EN}
    final = [int(x) for x in r.table.counts[-1]]
    assert [d.position_counts for d in r.drives] == pytest.approx(final, abs=2)
    assert [e[1] for e in res.events] == ["hold", "resume"]


def test_override_half_takes_the_time_the_clock_predicts(prig, plan, clock):
    events = [(0.5, "override", 0.5)]
    r = prig(events=events)
    res = r.run(max_cycles=20000)
    assert res.exit_reason == "completed"
    taus = _replay(clock, events, 10000)
    n_clock = next(i for i, t in enumerate(taus) if t >= plan.total_time) + 1
    n_stream = len(_stream_cycles(r))
    assert n_stream == n_clock  # one setpoint per SYNC until tau reaches T
    # between the plan time and the whole rest at half speed (the ramp down to 0.5 runs faster than 0.5)
    assert plan.total_time + 1.0 < n_stream * 2e-3 < 0.5 + (plan.total_time - 0.5) / 0.5


def test_commands_from_another_thread_apply_at_the_next_cycle(prig):
    ctl = OperatorControls()
    r = prig(controls=ctl)
    while r.logic.phase is not Phase.STREAM:
        r.cycle()
    for _ in range(100):
        r.cycle()
    th = threading.Thread(target=ctl.hold)
    th.start()
    th.join()
    k = r.loop.k
    r.cycle()
    assert r.logic.res.events[-1][1] == "hold" and r.source.holding
    assert abs(r.logic.res.events[-1][0] - (k - r.logic.k_stream0) * 2e-3) < 1e-12
    for _ in range(600):
        r.cycle()
    st = ctl.status()
    assert st.state == "held" and st.rate == 0.0 and st.phase == "stream" and 0 < st.tau < 2.37
    with pytest.raises(UsageError, match="override"):
        ctl.set_override(1.5)
    ctl.toggle()
    res = r.run(max_cycles=20000)
    assert res.exit_reason == "completed" and [e[1] for e in res.events] == ["hold", "resume"]


def _check_path_stop(r, res, kind):
    assert res.stop_kind == "path" and not res.path_stop_escalated, [f.line() for f in res.faults]
    assert res.faults[0].kind == kind
    assert Phase.PATH_STOP in r.phases and Phase.STOP not in r.phases
    for node in NODES:  # never a quick stop: enabled, then disabled
        assert {cw for _k, _t, cw, _ in r.rpdos(node)} <= {
            EN,
            DIS,
            cia402.CONTROLWORD[cia402.Command.SHUTDOWN],
            cia402.CONTROLWORD[cia402.Command.SWITCH_ON],
        }
        assert QS not in [cw for _k, _t, cw, _ in r.rpdos(node)]
    assert all(s is State.SWITCH_ON_DISABLED for s in res.final_states)
    assert res.stop_duration_s is not None and res.stop_duration_s <= r.source.stop_bound_s
    fe = max(s.max_following_error for s in res.stats)
    assert max(res.stop_deviation) <= 2 * fe, (res.stop_deviation, fe)


def test_signal_while_streaming_is_a_path_stop(prig, plan):
    r = prig(signal_at_cycle=700)
    res = r.run(max_cycles=20000)
    assert res.exit_reason == "interrupted"
    _check_path_stop(r, res, FaultKind.SIGINT)
    tau = res.history["tau"]
    assert np.all(np.diff(tau) >= 0) and tau[-1] < plan.total_time  # stopped on the path, before its end


def test_stall_beyond_the_ride_through_with_healthy_drives_is_a_path_stop(prig):
    """A 110 ms executor stall (ride-through 104 ms, the drives' SYNC watchdog 130 ms): missed-cycles."""
    r = prig()
    res = r.run(stall_at_cycle=600, stall_ns=110_000_000, max_cycles=20000)
    assert res.exit_reason == "fault"
    _check_path_stop(r, res, FaultKind.MISSED_CYCLES)


def test_operator_stop_is_a_path_stop_and_exit_130(prig):
    ctl = OperatorControls()
    r = prig(controls=ctl)
    while len(_stream_cycles(r)) < 500:
        r.cycle()
    ctl.stop()
    res = r.run(max_cycles=20000)
    assert res.exit_reason == "interrupted"
    _check_path_stop(r, res, FaultKind.OPERATOR_STOP)


def test_drive_fault_during_the_path_stop_falls_back_to_the_quick_stop(prig):
    from woodctl.sim.faults import parse_inject

    r = prig(signal_at_cycle=700, injections=[parse_inject("emcy:node=3:at=1.42")])
    res = r.run(max_cycles=20000)
    assert res.stop_kind == "quick" and res.path_stop_escalated
    kinds = [f.kind for f in res.faults]
    assert kinds[0] == FaultKind.SIGINT and FaultKind.EMCY in kinds
    emcy = next(f for f in res.faults if f.kind == FaultKind.EMCY)
    for node in NODES:
        assert [cw for kk, _t, cw, _ in r.rpdos(node) if kk == emcy.cycle + 1] == [QS]


def test_path_stop_over_its_bound_falls_back_to_the_quick_stop(prig):
    r = prig(signal_at_cycle=700)
    r.source.clock._stop_bound = 0.05  # a bound the stop cannot meet
    res = r.run(max_cycles=20000)
    assert res.stop_kind == "quick" and res.path_stop_escalated
    over = next(f for f in res.faults if f.kind == FaultKind.PATH_STOP_OVERRUN)
    assert "within its bound 0.050 s" in over.detail
    assert (over.cycle - res.faults[0].cycle) * 2e-3 == pytest.approx(0.05, abs=4e-3)
    for node in NODES:
        assert [cw for kk, _t, cw, _ in r.rpdos(node) if kk == over.cycle + 1] == [QS]


def test_a_drive_fault_first_is_the_quick_stop(prig):
    from woodctl.sim.faults import parse_inject

    r = prig(injections=[parse_inject("emcy:node=2:at=1.0")])
    res = r.run(max_cycles=20000)
    assert res.stop_kind == "quick" and not res.path_stop_escalated and Phase.PATH_STOP not in r.phases
    k = res.first_fault_cycle
    for node in NODES:
        assert [cw for kk, _t, cw, _ in r.rpdos(node) if kk == k + 1] == [QS]


def test_override_start_value_is_validated(plan):
    with pytest.raises(UsageError, match=r"--override: must be a number in \[0, 1.2\], got 1.3"):
        PathClock(plan, 2e-3, override=1.3, stop_bound=False)
    table = build_table(plan, 2e-3, [CPU] * 4)
    src = PathSetpoints(table, PathClock(plan, 2e-3, override=0.5, stop_bound=False), PathSampler(plan, [CPU] * 4))
    assert not src.nominal and src.rate == 0.5


def test_terminal_keys_on_a_pty_and_nothing_without_one():
    import io
    import os
    import time

    from woodctl.bus.operator.terminal import KeyControls

    ctl = OperatorControls()
    err = io.StringIO()
    with KeyControls(ctl, 1.0, stdin=io.StringIO(), stderr=err) as kc:  # not a terminal: nothing
        assert not kc.active
    assert err.getvalue() == "" and not ctl.queue
    master, slave = os.openpty()
    try:
        with os.fdopen(slave, "r", closefd=False) as tty, KeyControls(ctl, 1.0, stdin=tty, stderr=err) as kc:
            assert kc.active
            os.write(master, b" ++-q")
            t_end = time.monotonic() + 5
            while len(ctl.queue) < 5 and time.monotonic() < t_end:
                time.sleep(0.01)
        assert list(ctl.queue) == [
            ("toggle", 0.0),
            ("override", 1.1),
            ("override", 1.2),
            ("override", 1.1),
            ("stop", 0.0),
        ]
        assert "space hold/resume" in err.getvalue() and "tau " in err.getvalue()
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("cmd", ["demo", "stream"])
@pytest.mark.parametrize("value", ["1.3", "-0.1", "nan", "fast"])
def test_override_flag_outside_its_range_is_one_line_exit_2(cmd, value, tmp_path):
    import subprocess
    import sys

    extra = (
        []
        if cmd == "demo"
        else [str(tmp_path / "p.json"), "--task", "t.toml", "--interface", "virtual", "--channel", "x"]
    )
    r = subprocess.run(
        [sys.executable, "-m", "woodctl.cli", cmd, *extra, "--override", value],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stdout == "" and r.stderr.count("\n") == 1 and "--override" in r.stderr and value in r.stderr
    assert "[0, 1.2]" in r.stderr and "Traceback" not in r.stderr


def test_sigusr1_before_streaming_is_ignored_not_fatal():
    """A script's SIGUSR1 while the plan is made or the bus comes up is dropped; its default would end woodctl."""
    import os
    import signal

    from woodctl.commands.stream import ignore_usr1_until_streaming

    old = signal.getsignal(signal.SIGUSR1)
    try:
        ignore_usr1_until_streaming()
        assert signal.getsignal(signal.SIGUSR1) is signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGUSR1)  # with the default action this test process would end here
    finally:
        signal.signal(signal.SIGUSR1, old)
