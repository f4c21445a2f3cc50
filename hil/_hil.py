"""HIL helpers: the rig (re-exported from ``_rig.py``), the control loop, and the one timing rule.

The rule, per deadline (docs/executor.md, "HIL: one timing rule"): every deadline the loop skipped
(``LoopResult.skipped``, recorded by ``CyclicLoop``) and every cycle that woke later than ``LATE_BOUND`` (half
a cycle) is an *event* ``[deadline, wake-up]``.  An event is excused only when it overlaps a record of the
control loop's probe on the loop's CPU (a wake-up at least ``WITHHELD_MS`` late of a SCHED_FIFO 99 process
that nothing of the executor can delay); an event without one fails the test, whatever else the host did in
the window.  The p99 lateness (<= 100 us) is excused the same way: the cycles over 100 us that overlap no
probe record must be at most 1 % of the cycles.  A run whose every unmet requirement is excused is an
expected failure naming the per-deadline evidence.  The executor's own attribution of its missed deadlines
(``Stall.cause``: host, cpu, own) is set beside that evidence in every message; where they disagree the
message says so with both counts.

Only the two full-plan timing tests (``test_hil_stream.py``) apply the rule; the functional tests assert
behaviour, with a ride-through (``FREEZE_S``) that a host freeze cannot outlast without being seen.
"""

from __future__ import annotations

import os
import time
from typing import Any

import pytest

from _rig import (FREEZE_S, HAS_VCAN, HIL_DATA, PAPER_TASK, PY, ROOT, SHORT_TASK, SHORT_TIMES,  # noqa: F401
                  SIM_READY_TIMEOUT_S, VM, VM_CYCLE_MS, Rig, assert_controlled_stop, assert_log_complete, cycle_s,
                  drives_silence, vm_silence_excuse, fifo_permitted, full_plan, not_realtime_threads, paper_task,
                  read_log, realtime_thread, rig, rig_heartbeat_timeout_ms, rig_timeouts, short_plan, short_task,
                  sim_factor, socketcan_param, start_drives_process, steal_ms, wait_until_cycling)
from woodctl.bus.host.hostwatch import DEADLINE_PHASE_NS

#: a control-probe record: a wake-up at least this late (ms); 2.5x the p99 requirement and beyond the probe's
#: own p99 wake-up from a sleep on a calm host (about 0.11 ms; docs/results.md section 4)
WITHHELD_MS = 0.25
#: a cycle that woke later than this fraction of a cycle is an event (as a skipped deadline is)
LATE_BOUND = 0.5
#: phase (ns) of the control loop's probes on the 1 ms grid: 0.25 ms after the loop's deadlines
CONTROL_PHASE_NS = DEADLINE_PHASE_NS + 250_000


class ControlLoop:
    """A freeze probe per CPU (:mod:`woodctl.bus.host.hostwatch`) for the duration of a test: the host's stalls.

    Its probes wake every 1 ms at ``CONTROL_PHASE_NS`` on CLOCK_MONOTONIC, 0.25 ms after the deadlines of a
    loop at 1 or 2 ms, at SCHED_FIFO 99 (the executor's loop runs at 80): only the host or the kernel can make
    them late.  Each records every wake-up at least ``WITHHELD_MS`` late.  In the emulated VM it starts none
    (judged by nothing there; one probe took 18.5 % of an emulated CPU, docs/results.md section 4).
    """

    def __enter__(self) -> "ControlLoop":
        import fcntl

        from woodctl.bus.host.hostwatch import PROBE_PERIOD_NS, FreezeProbe
        self.t0 = time.perf_counter_ns()
        self.probes = [] if VM else [
            p for p in (FreezeProbe.start(c, PROBE_PERIOD_NS, CONTROL_PHASE_NS, record_ns=round(WITHHELD_MS * 1e6),
                                          keep=1 << 20) for c in sorted(os.sched_getaffinity(0))) if p is not None]
        for p in self.probes:       # read once at the end: room for every record of a busy test (16 B each)
            try:
                fcntl.fcntl(p.fd, fcntl.F_SETPIPE_SZ, 1 << 20)
            except OSError:
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        self.t1 = time.perf_counter_ns()
        for p in self.probes:
            p.poll()
            p.close()

    def overlap_ms(self, cpu: int | None, a_ns: int, b_ns: int) -> float:
        """Largest record (ms) of the probe on ``cpu`` whose [deadline, wake-up] overlaps [a_ns, b_ns]; 0: none."""
        return max((p.late_ms(a_ns, b_ns) for p in self.probes if p.cpu == cpu), default=0.0)

    def evidence(self, cpu: int | None, deadline_ns: int, wake_ns: int, cycle_ns: int) -> bool:
        """The rule's evidence for the event [deadline, wake-up] (see the module docstring)."""
        from woodctl.bus.host.hostwatch import slowed_before
        return (self.overlap_ms(cpu, deadline_ns, wake_ns) > 0.0
                or any(slowed_before(p, deadline_ns, wake_ns, cycle_ns) > 0.0 for p in self.probes if p.cpu == cpu))

    def on(self, cpu: int | None) -> bool:
        return any(p.cpu == cpu for p in self.probes)

    def describe(self, cpu: int | None = None) -> str:
        recs = [late for p in self.probes if cpu is None or p.cpu == cpu for _t, late in p.stalls]
        slow = [work / base for p in self.probes if cpu is None or p.cpu == cpu for _w, work, base in p.slowed]
        where = "all CPUs" if cpu is None else f"CPU {cpu}"
        return (f"control probe (SCHED_FIFO 99, {where}): {len(recs)} wake-ups >= {WITHHELD_MS:g} ms late, "
                f"largest {max(recs, default=0) / 1e6:.2f} ms; {len(slow)} work samples slowed, "
                f"largest {max(slow, default=0):.0f} x")


def cycle_deadlines(loop: Any) -> tuple[Any, Any]:
    """Each cycle's deadline and wake-up (ns, arrays over the run's cycles) of a ``LoopResult``: the grid
    ``t0 + m * cycle`` without the deadlines the loop skipped (``loop.skipped``), plus each cycle's lateness."""
    import numpy as np
    cyc = round(loop.cycle_s * 1e9)
    late = np.asarray(loop.lateness_ns, dtype=np.int64)
    grid = np.ones(late.size + len(loop.skipped), dtype=bool)
    grid[[round((d - loop.t0_ns) / cyc) for d, _ in loop.skipped]] = False
    deadline = loop.t0_ns + np.flatnonzero(grid)[: late.size].astype(np.int64) * cyc
    return deadline, deadline + late


def events(loop: Any, limit_ns: float) -> list[tuple[int, int]]:
    """[deadline, wake-up] (ns) of every skipped deadline and every cycle woken more than ``limit_ns`` late."""
    import numpy as np
    deadline, wake = cycle_deadlines(loop)
    idx = np.flatnonzero(wake - deadline > limit_ns)
    slow = list(zip(deadline[idx].tolist(), wake[idx].tolist(), strict=True))
    return sorted([(d, d + late) for d, late in loop.skipped] + slow)


def _attribution(loop: Any, ctl: ControlLoop, cpu: int | None) -> str:
    """The executor's causes of its missed deadlines beside the control probe's evidence for them."""
    cyc = round(loop.cycle_s * 1e9)
    host = own = agree = 0
    for st in loop.stalls:
        wake = loop.t0_ns + round(st.time_s * 1e9)
        n = max(1, round(st.ms * 1e6) // cyc)
        seen = ctl.evidence(cpu, wake - round(st.ms * 1e6), wake, cyc)
        host += n if st.cause == "host" else 0
        own += 0 if st.cause == "host" else n
        agree += n if seen == (st.cause == "host") else 0
    total = host + own
    if total == agree:
        return f"the executor's attribution ({host} host, {own} own/cpu) agrees with the control probe"
    return (f"DISAGREES: the executor says {host} host, {own} own/cpu of {total} missed deadlines; the control "
            f"probe agrees on {agree}")


def _cpu_before(loop: Any, deadline_ns: int) -> str:
    """The loop's CPU time in the last cycle woken before ``deadline_ns`` (an overrun shows there)."""
    import numpy as np
    if loop.cpu_ns is None or not len(loop.cpu_ns):
        return ""
    _dl, wake = cycle_deadlines(loop)
    k = int(np.searchsorted(wake, deadline_ns)) - 1
    return f", the cycle before {loop.cpu_ns[k] / 1e6:.2f} ms CPU" if 0 <= k < len(loop.cpu_ns) else ""


def judge(loop: Any, ctl: ControlLoop, cpu: int | None, p99_us: float, p99_limit_us: float) -> tuple[list, list, str]:
    """The one rule: (unmet requirements without evidence, unmet with evidence, the figures)."""
    cyc = round(loop.cycle_s * 1e9)
    bound = LATE_BOUND * cyc
    ev = events(loop, bound)
    bare = [(d, w) for d, w in ev if not ctl.evidence(cpu, d, w, cyc)]
    unexcused, excused = [], []
    if ev:
        t = ", ".join(f"{(d - loop.t0_ns) / 1e9:.4f} s (+{(w - d) / 1e6:.2f} ms{_cpu_before(loop, d)})"
                      for d, w in bare[:4])
        what = (f"{len(loop.skipped)} missed deadlines / cycles > {LATE_BOUND:g} cycle late: {len(ev)} events, "
                f"{len(ev) - len(bare)} with a control-probe record on CPU {cpu}")
        (unexcused if bare else excused).append(what + (f"; {len(bare)} do not, e.g. at {t}" if bare else ""))
    if p99_us > p99_limit_us:
        slow = events(loop, p99_limit_us * 1e3)
        alone = sum(1 for d, w in slow if not ctl.evidence(cpu, d, w, cyc))
        n = len(loop.lateness_ns)
        what = (f"p99 {p99_us:.1f} us > {p99_limit_us:g} us: {alone} of the {len(slow)} cycles over it overlap no "
                f"control-probe record ({100 * alone / max(1, n):.2f} % of {n}; the p99 allows 1 %)")
        (unexcused if alone > 0.01 * n else excused).append(what)
    return unexcused, excused, f"{_attribution(loop, ctl, cpu)} | {ctl.describe(cpu)}"


def assert_timing(loop: Any, ctl: ControlLoop, cpu: int | None, p99_us: float, p99_limit_us: float,
                  line: str) -> None:
    """Fail on an unmet requirement without per-deadline evidence; an expected failure when all have it."""
    if not ctl.on(cpu):
        pytest.fail(f"no control probe on the loop's CPU {cpu} (SCHED_FIFO refused?): timing cannot be judged | "
                    f"{line}", pytrace=False)
    unexcused, excused, figures = judge(loop, ctl, cpu, p99_us, p99_limit_us)
    assert not unexcused, f"not met, no host stall at those deadlines: {'; '.join(unexcused)} | {figures} | {line}"
    if excused:
        pytest.xfail(f"{'; '.join(excused)} | {figures} | {line}")
