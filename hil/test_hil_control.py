"""The one timing rule of ``_hil.py`` against real stalls of a CPU, and its self-test on a loop that stalls itself.

A process spinning at SCHED_FIFO 99 on one CPU stalls that CPU for everything of its priority or lower, as a
host freeze does, for a known interval: a deadline inside it is excused by the control probe there; a deadline
at a time the probe ran is not, although the hog's stall lies in the same window (the window-wide rules this
replaces excused it).  The host stalls CPUs too, at times of its choosing: the negative cases use times where
the probes recorded nothing.

Self-test: the short plan at 1 ms and 2 ms beside a hog that takes the loop's CPU in bursts (1.3 ms every
20 ms: host stalls all through the window; the loop runs on the last CPU of the affinity).  With the real
loop the rule passes (or excuses with per-deadline evidence); with the test-only hook ``WOODCTL_TEST_LOOP_STALL=3:97`` (the loop sleeps 3 ms every 97 cycles)
it must fail.  ``test_timing_beside_a_hog`` is the rule on the real loop: it passes when every late cycle has
its record; run with that variable set, it fails.
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys

import pytest

from _hil import SHORT_TASK, VM, ControlLoop, cycle_deadlines, drives_silence, events, judge
from woodctl.bus.loop.cyclic import TEST_STALL_ENV
from woodctl.bus.host.hostwatch import FreezeProbe, Stall
from woodctl.bus.loop.phases import LoopResult

#: the stall: one spin of 6 ms; the bursts: 1.3 ms every 20 ms
HOG_MS = 6.0
BURST_MS, BURST_PERIOD_MS = 1.3, 20.0
_HOG = """
import os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(os.SCHED_FIFO)))
except OSError:
    print("refused"); sys.exit(0)
time.sleep(0.2)
burst, period, n = int(float(sys.argv[2]) * 1e6), int(float(sys.argv[3]) * 1e6), int(sys.argv[4])
t0 = time.perf_counter_ns() + int(float(sys.argv[5]) * 1e6)
for k in range(n):
    t = t0 + k * period
    time.sleep(max(0.0, (t - time.perf_counter_ns()) * 1e-9))
    while time.perf_counter_ns() < t + burst:
        pass
print(t0, time.perf_counter_ns())
"""
pytestmark = pytest.mark.skipif(VM, reason="no control probe in the emulated VM")


def _hog_cmd(cpu: int, burst_ms: float, period_ms: float, n: int, offset_ms: float = 0.0) -> list[str]:
    return [sys.executable, "-c", _HOG, str(cpu), str(burst_ms), str(period_ms), str(n), str(offset_ms)]


def _hog(cpu: int) -> tuple[int, int]:
    """One spin of ``HOG_MS`` at SCHED_FIFO 99 on ``cpu``: (start, end) ns."""
    out = subprocess.run(_hog_cmd(cpu, HOG_MS, HOG_MS, 1), capture_output=True, text=True, check=True,
                         timeout=30).stdout.split()
    if out == ["refused"]:
        pytest.skip("SCHED_FIFO refused: no probe can run")
    return int(out[0]), int(out[1])


def _run(t0: int, cyc: int, late: list[int], skipped: list[tuple[int, int]], stalls=()) -> LoopResult:
    return LoopResult(cyc / 1e9, t0_ns=t0, lateness_ns=late, skipped=list(skipped), stalls=list(stalls))


def _quiet(ctl: ControlLoop, cpu: int, before_ns: int, length_ns: int) -> int:
    """The start of a window of ``length_ns`` before ``before_ns`` in which the probe on ``cpu`` recorded nothing."""
    end = before_ns - 2_000_000
    while end - length_ns > ctl.t0:
        if ctl.overlap_ms(cpu, end - length_ns, end) == 0.0:
            return end - length_ns
        end -= 1_000_000
    pytest.fail(f"the probe on CPU {cpu} recorded stalls all through the 0.2 s before the hog: {ctl.describe(cpu)}")


def test_a_deadline_is_excused_only_by_a_probe_stall_overlapping_it():
    cpu = sorted(os.sched_getaffinity(0))[-1]
    with ControlLoop() as ctl:
        a, b = _hog(cpu)
    assert ctl.on(cpu), "no control probe started although SCHED_FIFO was granted"
    cyc = 1_000_000
    q = _quiet(ctl, cpu, a, 3 * cyc)
    t0 = q - 10 * cyc
    # a loop that missed deadline 10 (a quiet time) by 2.5 ms, and later the deadline 0.5 ms into the hog
    k_hog = (a + 500_000 - t0) // cyc
    hog_dl = t0 + k_hog * cyc
    quiet_run = _run(t0, cyc, [0] * 200, [(q, 2_500_000), (q + cyc, 1_500_000)])
    hog_run = _run(t0, cyc, [0] * 200, [(hog_dl, b - hog_dl)])
    assert judge(hog_run, ctl, cpu, 5.0, 100.0)[0] == []                 # inside the hog: excused
    assert judge(hog_run, ctl, cpu, 5.0, 100.0)[1]
    unexcused = judge(quiet_run, ctl, cpu, 5.0, 100.0)[0]                # same window, a stall elsewhere: not
    assert unexcused and "2 do not" in unexcused[0], unexcused
    both = _run(t0, cyc, [0] * 200, [(q, 2_500_000), (hog_dl, b - hog_dl)])
    assert "1 do not" in judge(both, ctl, cpu, 5.0, 100.0)[0][0]        # every deadline needs its own stall
    other = next((p.cpu for p in ctl.probes if p.cpu != cpu), None)
    if other is not None and ctl.overlap_ms(other, hog_dl, b) == 0.0:   # a loop on a CPU that ran meanwhile
        assert judge(hog_run, ctl, other, 5.0, 100.0)[0]


def test_a_cycle_later_than_half_a_cycle_is_an_event():
    t0, cyc = 10_000_000_000, 1_000_000
    late = [10_000, 20_000, 300_000, 0, 600_000]   # cycle 2 woke after 2 skipped deadlines; cycle 4 0.6 ms late
    res = _run(t0, cyc, late, [(t0 + 2 * cyc, 2_300_000), (t0 + 3 * cyc, 1_300_000)])
    deadline, wake = cycle_deadlines(res)
    assert list(deadline - t0) == [0, cyc, 4 * cyc, 5 * cyc, 6 * cyc]
    assert list(wake - deadline) == late
    assert events(res, 0.5 * cyc) == [(t0 + 2 * cyc, t0 + 4 * cyc + 300_000), (t0 + 3 * cyc, t0 + 4 * cyc + 300_000),
                                      (t0 + 6 * cyc, t0 + 6 * cyc + 600_000)]


def _pipe_control(t0: int, cyc: int, at: list[int], cpu: int = 1, slowed: tuple[int, ...] = ()) -> ControlLoop:
    """Late wake-ups (0.3 ms) 50 us after the deadlines ``at``; slowed work samples (0.4 ms against a fastest
    of 20 us) 0.5 cycle after the deadlines ``slowed``, woken on time."""
    r, w = os.pipe()
    recs = [struct.pack("<qqqq", t0 + k * cyc + 50_000, 300_000, 20_000, 20_000) for k in at]
    recs += [struct.pack("<qqqq", t0 + k * cyc + cyc // 2, 10_000, 400_000, 20_000) for k in slowed]
    os.write(w, b"".join(recs))
    os.close(w)
    probe = FreezeProbe(cpu, None, r, record_ns=250_000)     # records read from a pipe, as from a probe's process
    probe.poll()
    os.close(r)
    ctl = ControlLoop()
    ctl.probes = [probe]
    return ctl


def test_p99_counts_the_late_cycles_no_probe_record_overlaps():
    """200 cycles of 1 ms, three 0.2 ms late (1.5 %: the p99 over 100 us).  Probe records inside two of them
    leave one (0.5 %): excused; inside one, two are left (1 %, at the limit): excused; none: not."""
    t0, cyc = 5_000_000_000, 1_000_000
    late = [0] * 200
    for k in (50, 100, 150):
        late[k] = 200_000
    res = _run(t0, cyc, late, [])
    unexcused, excused, _ = judge(res, _pipe_control(t0, cyc, [50, 100]), 1, 200.0, 100.0)
    assert not unexcused and "1 of the 3 cycles" in excused[0] and "0.50 % of 200" in excused[0]
    assert not judge(res, _pipe_control(t0, cyc, [50]), 1, 200.0, 100.0)[0]
    assert judge(res, _pipe_control(t0, cyc, []), 1, 200.0, 100.0)[0]
    assert judge(res, _pipe_control(t0, cyc, [50, 100]), 0, 200.0, 100.0)[0]      # no probe on the loop's CPU


def test_a_slowed_cpu_excuses_the_deadline_after_the_cycle_it_slowed():
    """A deadline missed by 2.3 ms after a cycle whose CPU the host slowed (the probe's work 20 x its fastest,
    woken on time, half a cycle before the deadline): excused.  The same sample two cycles earlier: not, nor a
    sample on another CPU, nor a miss of 25 cycles (a CPU slowed 20 x stretches one cycle's work 20 x)."""
    t0, cyc = 5_000_000_000, 1_000_000
    res = _run(t0, cyc, [0] * 200, [(t0 + 50 * cyc, 2_300_000)])
    ctl = _pipe_control(t0, cyc, [], slowed=(49,))
    unexcused, excused, figures = judge(res, ctl, 1, 5.0, 100.0)
    assert not unexcused and "1 with a control-probe record" in excused[0], (unexcused, excused)
    assert "1 work samples slowed, largest 20 x" in figures, figures
    assert judge(res, _pipe_control(t0, cyc, [], slowed=(47,)), 1, 5.0, 100.0)[0]
    long = _run(t0, cyc, [0] * 200, [(t0 + 50 * cyc, 25_000_000)])        # 25 cycles: more than 20 x explains
    assert judge(long, ctl, 1, 5.0, 100.0)[0]
    assert judge(res, _pipe_control(t0, cyc, [], cpu=0, slowed=(49,)), 1, 5.0, 100.0)[0]


def test_the_executors_attribution_is_set_beside_the_evidence():
    t0, cyc = 5_000_000_000, 1_000_000
    dl = t0 + 50 * cyc
    host = Stall((dl + 2_300_000 - t0) / 1e9, 2.3, cause="host")
    res = _run(t0, cyc, [0] * 200, [(dl, 2_300_000), (dl + cyc, 1_300_000)], [host])
    assert "agrees" in judge(res, _pipe_control(t0, cyc, [50]), 1, 5.0, 100.0)[2]
    fig = judge(res, _pipe_control(t0, cyc, []), 1, 5.0, 100.0)[2]
    assert "DISAGREES" in fig and "2 host, 0 own/cpu of 2" in fig and "agrees on 0" in fig, fig
    res.stalls = [Stall(host.time_s, 2.3, cause="own")]
    assert "DISAGREES" in judge(res, _pipe_control(t0, cyc, [50]), 1, 5.0, 100.0)[2]


def test_drives_silence_in_a_log():
    """SYNCs every 20 ms from 0 to 3 s, a drive's TPDO 1 ms after each but none from 1.0 to 2.2 s: the silence
    (1.001 to 2.201 s) is found with the 60 SYNCs sent in it; a window ending in a silence counts to its end."""
    import can
    sync = [can.Message(timestamp=k * 0.02, arbitration_id=0x80, data=b"", is_rx=False) for k in range(151)]
    tpdo = [can.Message(timestamp=k * 0.02 + 0.001, arbitration_id=0x181, data=b"\0" * 8)
            for k in range(151) if not 1.0 < k * 0.02 < 2.2]
    frames = sorted(sync + tpdo, key=lambda f: f.timestamp)
    start, length, syncs = drives_silence(frames)
    assert start == pytest.approx(1.001) and length == pytest.approx(1.2) and syncs == 60
    start, length, syncs = drives_silence(frames, before_s=1.9)
    assert start == pytest.approx(1.001) and length == pytest.approx(0.89, abs=0.011)
    assert drives_silence(frames, before_s=0.5)[1] == pytest.approx(0.02)


def _beside_a_hog(short_plan, short_task, tmp_path, cyc: float):
    """The short plan on localcan while the loop's CPU is taken 1.3 ms every 20 ms."""
    from _hil import Rig
    n = int(12_000 / BURST_PERIOD_MS)       # 12 s: bring-up and the whole run
    hog_cpu = sorted(os.sched_getaffinity(0))[-1]
    hogs = [subprocess.Popen(_hog_cmd(hog_cpu, BURST_MS, BURST_PERIOD_MS, n), stdout=subprocess.PIPE, text=True)]
    try:
        with ControlLoop() as ctl:
            out = Rig("localcan", tmp_path).run(short_plan, short_task, SHORT_TASK, cyc)
    finally:
        for h in hogs:
            h.kill()
            h.communicate()
    assert not isinstance(out, Exception), out
    assert out.exit_code == 0, out.report["faults"]
    r = out.report
    cpu = (r["info"].get("realtime", {}).get("affinity") or [None])[0]
    if not ctl.on(cpu):
        pytest.skip("SCHED_FIFO refused: no control probe on the loop's CPU")
    assert cpu == hog_cpu, f"the loop ran on CPU {cpu}, the hog on CPU {hog_cpu}"
    lat = r["lateness_us"]
    line = (f"{cyc * 1e3:g} ms: {r['cycles']} cycles, missed {r['missed_cycles']}, lateness p99/max "
            f"{lat['p99']:.1f}/{lat['max']:.1f} us")
    return out, ctl, cpu, line


_MS = [pytest.param(1.0, marks=pytest.mark.rt1ms), 2.0]  # 1 ms: `make timing` (docs/results.md, issue 22)


@pytest.mark.parametrize("ms", _MS)
def test_timing_beside_a_hog(short_plan, short_task, tmp_path, ms):
    """The rule on the real loop: every late cycle the hog made is excused deadline by deadline, and nothing
    else is late.  What this tests is the rule, so a run whose every event has its record passes (an expected
    failure here would only say that the hog did its job)."""
    out, ctl, cpu, line = _beside_a_hog(short_plan, short_task, tmp_path, ms * 1e-3)
    unexcused, excused, figures = judge(out.loop, ctl, cpu, out.report["lateness_us"]["p99"], 100.0)
    print(f"\n  {line} | {'; '.join(excused) or 'nothing to excuse'} | {figures}")
    assert not unexcused, f"not met, no host stall at those deadlines: {'; '.join(unexcused)} | {figures} | {line}"


@pytest.mark.parametrize("ms", _MS)
def test_the_rule_fails_a_loop_that_stalls_itself(short_plan, short_task, tmp_path, monkeypatch, ms):
    """The loop sleeping 3 ms every 97 cycles (test-only hook) beside the hog: the rule must fail the run,
    naming deadlines that overlap no probe record, although the host stalled the CPUs all through the window.

    97 cycles, not 100: 100 cycles are 5 or 10 hog periods, so every self-stall met the hog at one phase, and
    where that phase overlapped a burst the rule excused them all (seen in CI: 226 of 226 events excused)."""
    every = 97
    monkeypatch.setenv(TEST_STALL_ENV, f"3:{every}")
    out, ctl, cpu, line = _beside_a_hog(short_plan, short_task, tmp_path, ms * 1e-3)
    cyc_ns = round(ms * 1e6)
    deadline, wake = cycle_deadlines(out.loop)
    starts = [int(wake[k - 1]) for k in range(every, deadline.size, every)]
    ev = [d for d, _ in events(out.loop, 0.5 * cyc_ns)]
    hit = sum(any(s < d <= s + 3_500_000 for d in ev) for s in starts)
    assert starts and hit >= 0.9 * len(starts), f"the hook stalled {hit} of {len(starts)} times | {line}"
    unexcused, _, figures = judge(out.loop, ctl, cpu, out.report["lateness_us"]["p99"], 100.0)
    assert unexcused, f"the rule excused a loop that stalls itself {len(starts)} times: {figures} | {line}"
    assert "overlap no control-probe record" in unexcused[0] or "do not" in unexcused[0], unexcused
    print(f"\n  {line} | the rule: {'; '.join(unexcused)[:300]}")