"""The control loop's evidence rule (:meth:`_hil.ControlLoop.explains`) against a real stall of a CPU.

A process spinning at SCHED_FIFO 99 on one CPU stalls that CPU for everything of its priority or lower, as a
host freeze does, for a known interval: the control loop's probe on that CPU must explain a missed deadline
inside it, and must not explain one at a time its probe ran, nor one of a loop on another CPU.  The host
stalls CPUs too, at times of its choosing: the times the negative cases use are picked where the probes
recorded nothing.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from _hil import ControlLoop
from woodctl.bus.hostwatch import Stall

HOG_MS = 6.0
_HOG = """
import os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(os.SCHED_FIFO)))
except OSError:
    print("refused"); sys.exit(0)
time.sleep(0.2)
t0 = time.perf_counter_ns(); t1 = t0 + int(float(sys.argv[2]) * 1e6)
while time.perf_counter_ns() < t1:
    pass
print(t0, time.perf_counter_ns())
"""


def _hog(cpu: int) -> tuple[int, int]:
    out = subprocess.run([sys.executable, "-c", _HOG, str(cpu), str(HOG_MS)], capture_output=True, text=True,
                         check=True, timeout=30).stdout.split()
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
