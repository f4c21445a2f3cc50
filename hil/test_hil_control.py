"""The control loop's evidence rules (:meth:`_hil.ControlLoop.explains`, :func:`_hil.host_withheld`) against
real stalls of a CPU.

A process spinning at SCHED_FIFO 99 on one CPU stalls that CPU for everything of its priority or lower, as a
host freeze does, for a known interval: the control loop's probe on that CPU must explain a missed deadline
inside it, and must not explain one at a time its probe ran, nor one of a loop on another CPU.  The host
stalls CPUs too, at times of its choosing: the times the negative cases use are picked where the probes
recorded nothing.  For the p99 rule the hog takes the CPU in short bursts, as a host that slices it does.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from _hil import WITHHELD_MS, ControlLoop, cycle_windows, drives_silence, host_withheld, p99_undisturbed
from woodctl.bus.hostwatch import FreezeProbe, Stall
from woodctl.bus.phases import LoopResult

#: the stall: one spin of 6 ms; the bursts: 1.3 ms every 20 ms for 1 s, each holding one 1 ms wake-up of the
#: probe at least 0.3 ms before its end
HOG_MS = 6.0
BURST_MS, BURST_PERIOD_MS, BURSTS = 1.3, 20.0, 50
_HOG = """
import os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(os.SCHED_FIFO)))
except OSError:
    print("refused"); sys.exit(0)
time.sleep(0.2)
burst, period, n = int(float(sys.argv[2]) * 1e6), int(float(sys.argv[3]) * 1e6), int(sys.argv[4])
t0 = time.perf_counter_ns()
for k in range(n):
    t = t0 + k * period
    while time.perf_counter_ns() < t + burst:
        pass
    if k + 1 < n:
        time.sleep(max(0.0, (t + period - time.perf_counter_ns()) * 1e-9))
print(t0, time.perf_counter_ns())
"""


def _hog(cpu: int, burst_ms: float = HOG_MS, period_ms: float = HOG_MS, n: int = 1) -> tuple[int, int]:
    """Spin ``n`` bursts of ``burst_ms`` every ``period_ms`` at SCHED_FIFO 99 on ``cpu``: (start, end) ns."""
    out = subprocess.run([sys.executable, "-c", _HOG, str(cpu), str(burst_ms), str(period_ms), str(n)],
                         capture_output=True, text=True, check=True, timeout=30).stdout.split()
    if out == ["refused"]:
        pytest.skip("SCHED_FIFO refused: no probe can run (the timing tests then assert without evidence)")
    return int(out[0]), int(out[1])


def _stall(t0_ns: int, dl_ns: int, wake_ns: int) -> Stall:
    return Stall((wake_ns - t0_ns) / 1e9, (wake_ns - dl_ns) / 1e6)


def _quiet_window(ctl: ControlLoop, cpu: int, before_ns: int, length_ns: int) -> tuple[int, int]:
    """A window of ``length_ns`` ending before ``before_ns`` in which the probe on ``cpu`` recorded nothing."""
    probe = next(p for p in ctl.probes if p.cpu == cpu)
    end = before_ns - 2_000_000
    while end - length_ns > ctl.t0:
        if probe.late_ms(end - length_ns, end) == 0.0:
            return end - length_ns, end
        end -= 1_000_000
    pytest.fail(f"the probe on CPU {cpu} recorded stalls all through the 0.2 s before the hog: {probe.stalls}")


def test_explains_a_stall_of_the_cpu_and_nothing_else():
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[-1]
    with ControlLoop() as ctl:
        a, b = _hog(cpu)
    assert any(p.cpu == cpu for p in ctl.probes), "no control probe started although SCHED_FIFO was granted"
    t0 = ctl.t0
    hogged = _stall(t0, a + 500_000, b)     # a loop that missed its deadline 0.5 ms into the hog, woke at its end
    assert ctl.explains([hogged], t0, cpu), ctl.describe(cpu)
    q0, q1 = _quiet_window(ctl, cpu, a, b - a)
    quiet = _stall(t0, q0, q1)              # as long, at a time the probe ran
    assert not ctl.explains([quiet], t0, cpu)
    assert not ctl.explains([hogged, quiet], t0, cpu)       # every missed deadline needs its stall
    assert not ctl.explains([], t0, cpu)
    other = next((p for p in ctl.probes if p.cpu != cpu), None)
    if other is not None and other.late_ms(a, b) == 0.0:    # the loop on a CPU that ran meanwhile
        assert not ctl.explains([hogged], t0, other.cpu)


def test_withheld_by_bursts_and_not_in_a_quiet_window():
    """The p99 rule: bursts that take the CPU at 1 of 20 probe wake-ups make the control probe's own p99
    lateness >= 0.25 ms there; a window as long in which the probe recorded nothing does not."""
    cpu = sorted(os.sched_getaffinity(0))[-1]
    with ControlLoop() as ctl:
        a, b = _hog(cpu, BURST_MS, BURST_PERIOD_MS, BURSTS)
    assert any(p.cpu == cpu for p in ctl.probes), "no control probe started although SCHED_FIFO was granted"
    why = host_withheld(ctl, cpu, (a, b))
    assert why is not None and f"lateness >= {WITHHELD_MS:g} ms" in why, ctl.describe(cpu)
    assert ctl.late_fraction(cpu, (a, b), WITHHELD_MS) >= 0.9 / BURST_PERIOD_MS, ctl.describe(cpu)
    assert host_withheld(ctl, cpu, _quiet_window(ctl, cpu, a, 50_000_000)) is None


def test_cycle_windows_follow_the_skipped_deadlines():
    """Deadlines on the grid, one ahead per cycle and two more after a wake-up 2.3 cycles late (cycle 1 ms)."""
    t0, cyc = 10_000_000_000, 1_000_000
    late = [10_000, 20_000, 300_000, 0, 5_000]          # cycle 2 is the missed one: woke 2.3 ms after its deadline
    res = LoopResult(1e-3, t0_ns=t0, lateness_ns=late, stalls=[Stall((2 * cyc + 2_300_000) / 1e9, 2.3)])
    deadline, wake = cycle_windows(res)
    assert list(deadline - t0) == [0, cyc, 4 * cyc, 5 * cyc, 6 * cyc]
    assert list(wake - deadline) == late
    assert int(wake[2]) == t0 + 2 * cyc + 2_300_000
    res.stalls = [Stall(9.0, 2.3)]                      # a missed deadline the run does not have
    with pytest.raises(AssertionError, match="outside the run"):
        cycle_windows(res)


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


def test_p99_undisturbed_counts_the_late_cycles_no_probe_record_overlaps():
    """200 cycles of 1 ms, three of them 0.2 ms late (1.5 %: the p99 over 100 us).  A control probe on the
    loop's CPU late 0.3 ms inside two of them leaves one (0.5 %): excused; inside one, two are left (1 %, at
    the limit): excused; no record: not."""
    import struct
    t0, cyc = 5_000_000_000, 1_000_000
    late = [0] * 200
    for k in (50, 100, 150):
        late[k] = 200_000
    res = LoopResult(1e-3, t0_ns=t0, lateness_ns=late)

    def control(at: list[int]) -> ControlLoop:
        r, w = os.pipe()
        os.write(w, b"".join(struct.pack("<qq", t0 + k * cyc + 50_000, 300_000) for k in at))
        os.close(w)
        probe = FreezeProbe(1, None, r)     # records read from a pipe, as from a probe's process
        probe.poll()
        os.close(r)
        ctl = ControlLoop()
        ctl.probes = [probe]
        return ctl

    why = p99_undisturbed(control([50, 100]), res, 1, 100.0)
    assert why is not None and "2 of the 3 cycles" in why and "0.50 % of the 200" in why
    assert p99_undisturbed(control([50]), res, 1, 100.0) is not None
    assert p99_undisturbed(control([]), res, 1, 100.0) is None
    assert p99_undisturbed(control([50, 100]), res, 0, 100.0) is None      # no probe on the loop's CPU
