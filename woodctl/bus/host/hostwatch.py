"""Telling a host freeze from the executor's own stalls.

On a virtual machine the hypervisor can stop one virtual CPU or all of them for milliseconds to tenths
of a second; the loop then wakes late through no fault of its own.  The executor starts one *freeze
probe* per CPU: a separate process (no shared GIL) pinned to that CPU at the highest SCHED_FIFO priority,
sleeping 1 ms at a time and reporting every wake-up at least 0.5 ms late through a pipe; only the host
(or the kernel) can delay it.  On every wake-up the probe also times a fixed piece of work
(``PROBE_WORK_ITERS`` iterations of a Python loop) and reports it when it took ``SLOW_FACTOR`` times the
fastest so far: a host can also *slow* a virtual CPU for milliseconds while its timers fire on time
(measured: docs/results.md, "A slowed CPU"), and only this sample shows it.

A missed deadline of the loop is ``host`` when the probe on the loop's own CPU was late at the same time
(that CPU did not run) or its work was slowed during the cycle before the deadline, ``cpu`` when the
loop's thread waited in the run queue (another task of its priority ran), ``own`` otherwise
(:meth:`HostWatch.attribute`; docs/executor.md).  Without SCHED_FIFO no probe runs and only the steal
time of /proc/stat attributes.  ``python -m woodctl.bus.host.hostwatch CPU [PERIOD_NS PHASE_NS
RECORD_NS WORK_ITERS]`` is the probe (standard library only).
"""

from __future__ import annotations

import gc
import os
import select
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "FreezeProbe",
    "HostWatch",
    "Stall",
    "read_steal_ms",
    "PROBE_PERIOD_NS",
    "PROBE_RECORD_NS",
    "DEADLINE_PHASE_NS",
    "deadline_phase",
    "probe_phase",
]

#: probe period and the lateness from which it reports a wake-up (ns)
PROBE_PERIOD_NS = 1_000_000
PROBE_RECORD_NS = 500_000
#: attribute an event this long after it (the probes have reported by then), ns
ATTRIBUTE_AFTER_NS = 5_000_000
#: iterations of the probe's fixed work per wake-up (about 10-20 us of CPU on this host: 1-2 % of a CPU at 1 kHz)
PROBE_WORK_ITERS = 100
#: a work sample this many times the fastest one is a slowed CPU ...
SLOW_FACTOR = 3.0
#: ... and at least this much longer than the fastest (ns): a few us of cache misses are not a host slowing it
SLOW_MIN_NS = 30_000
#: a record: deadline ns, lateness ns, work ns, fastest work so far ns (CLOCK_MONOTONIC = perf_counter_ns)
_REC = struct.Struct("<qqqq")
_READY = _REC.pack(0, 0, 0, 0)
_FAILED = _REC.pack(-1, 0, 0, 0)


#: The loop's deadlines sit this far after the grid k x cycle of CLOCK_MONOTONIC: the kernel's scheduler tick
#: fires on multiples of its period on the same clock (4 ms at HZ=250, 1 ms at HZ=1000), and a deadline on a
#: tick waits for its interrupt (in a VM, an exit to the host): docs/results.md section 4.
DEADLINE_PHASE_NS = 500_000


def deadline_phase(cycle_ns: int) -> int:
    """Phase (ns) of the loop's deadlines on the grid ``k * cycle_ns``: off the scheduler tick."""
    return DEADLINE_PHASE_NS % cycle_ns


def probe_phase(cycle_ns: int) -> int:
    """Phase (ns) of the executor's freeze probes: half a cycle after the deadlines, when the loop sleeps."""
    return (deadline_phase(cycle_ns) + cycle_ns // 2) % cycle_ns


def grid_time(now_ns: int, period_ns: int, phase_ns: int = 0) -> int:
    """The first time after ``now_ns`` on the grid ``k * period_ns + phase_ns`` (CLOCK_MONOTONIC)."""
    return ((now_ns - phase_ns) // period_ns + 1) * period_ns + phase_ns


def _work(n: int) -> int:
    s = 0
    for i in range(n):
        s += i
    return s


def is_slowed(work_ns: int, base_ns: int) -> bool:
    """True when a work sample of ``work_ns`` shows a slowed CPU against the fastest, ``base_ns``."""
    return base_ns > 0 and work_ns >= SLOW_FACTOR * base_ns and work_ns - base_ns >= SLOW_MIN_NS


def probe_main(
    cpu: int,
    period_ns: int = PROBE_PERIOD_NS,
    phase_ns: int = 0,
    record_ns: int = PROBE_RECORD_NS,
    work_iters: int = PROBE_WORK_ITERS,
) -> None:
    """The probe process: wake on the grid ``k * period + phase`` on ``cpu``; report on stdout every wake-up
    at least ``record_ns`` late and every wake-up whose fixed work (``work_iters``) was slowed (:func:`is_slowed`).

    The executor's loop keeps its deadlines on the grid ``k * cycle``; its probes wake half a cycle later,
    when the loop sleeps, so that a probe never delays a deadline.
    """
    out = sys.stdout.fileno()
    try:
        os.sched_setaffinity(0, {cpu})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(os.SCHED_FIFO)))
    except (OSError, AttributeError):
        os.write(out, _FAILED)
        return
    gc.disable()
    os.write(out, _READY)
    perf, sleep, pack = time.perf_counter_ns, time.sleep, _REC.pack
    t = grid_time(perf(), period_ns, phase_ns)
    base = 1 << 62
    while True:
        rem = t - perf()
        if rem > 0:
            sleep(rem * 1e-9)
        now = perf()
        late = now - t
        _work(work_iters)
        work = perf() - now
        base = min(base, work)
        if late >= record_ns or is_slowed(work, base):
            try:
                os.write(out, pack(t, late, work, base))
            except BlockingIOError:
                pass  # the executor stopped reading: drop
            except OSError:
                return  # the executor is gone
        t = grid_time(now, period_ns, phase_ns) if late >= period_ns else t + period_ns


class FreezeProbe:
    """One probe process on ``cpu``; :meth:`poll` collects its late wake-ups (``stalls``: deadline_ns, late_ns)
    and its slowed work samples (``slowed``: wake-up ns, work ns, fastest work ns)."""

    def __init__(
        self,
        cpu: int,
        proc: subprocess.Popen,
        fd: int,
        keep: int = 4096,
        period_ns: int = PROBE_PERIOD_NS,
        record_ns: int = PROBE_RECORD_NS,
    ):
        self.cpu = cpu
        self.record_ns = record_ns
        self.keep = keep
        self.period_ns = period_ns
        self.proc = proc
        self.fd = fd
        os.set_blocking(self.fd, False)
        self.stalls: list[tuple[int, int]] = []
        self.slowed: list[tuple[int, int, int]] = []
        self._buf = b""

    @classmethod
    def start(
        cls,
        cpu: int,
        period_ns: int = PROBE_PERIOD_NS,
        phase_ns: int = 0,
        timeout_s: float = 5.0,
        record_ns: int = PROBE_RECORD_NS,
        keep: int = 4096,
    ) -> FreezeProbe | None:
        """Start a probe on ``cpu`` waking on ``k * period_ns + phase_ns`` and reporting wake-ups at least
        ``record_ns`` late; :meth:`poll` keeps the last ``keep`` of them (about half when more come).  None when
        SCHED_FIFO or the CPU is refused (or it does not start)."""
        args = [str(cpu), str(period_ns), str(phase_ns), str(record_ns), str(PROBE_WORK_ITERS)]
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "woodctl.bus.host.hostwatch", *args],
                stdout=subprocess.PIPE,
                stdin=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        except OSError:
            return None
        assert proc.stdout is not None
        fd = proc.stdout.fileno()
        r, _, _ = select.select([fd], [], [], timeout_s)
        first = os.read(fd, _REC.size) if r else b""
        if first != _READY:
            proc.kill()
            proc.wait()
            return None
        return cls(cpu, proc, fd, keep, period_ns, record_ns)

    def poll(self) -> None:
        """Read every record waiting in the pipe (non-blocking)."""
        while True:
            try:
                chunk = os.read(self.fd, 4096)
            except BlockingIOError:
                return
            except OSError:
                return
            if not chunk:
                return
            data = self._buf + chunk
            n = len(data) // _REC.size * _REC.size
            for t, late, work, base in _REC.iter_unpack(data[:n]):
                slow = is_slowed(work, base)
                if late >= self.record_ns or not slow:
                    self.stalls.append((t, late))
                if slow:
                    self.slowed.append((t + late, work, base))
            self._buf = data[n:]
            for recs in (self.stalls, self.slowed):
                if len(recs) > self.keep:
                    del recs[: -(self.keep // 2)]

    def late_ms(self, a_ns: int, b_ns: int, min_ns: int = 0) -> float:
        """Largest probe stall (ms) of at least ``min_ns`` whose interval [deadline, deadline + late] overlaps
        [a_ns, b_ns]; 0 when none."""
        worst = 0
        for t, late in self.stalls:
            if t <= b_ns and t + late >= a_ns and late > worst and late >= min_ns:
                worst = late
        return worst / 1e6

    def slow_factor(self, a_ns: int, b_ns: int) -> float:
        """Largest slowing (work / fastest work) of a slowed sample whose [wake-up, + work] overlaps [a_ns, b_ns];
        0 when none."""
        worst = 0.0
        for w, work, base in self.slowed:
            if w <= b_ns and w + work >= a_ns:
                worst = max(worst, work / base)
        return worst

    def close(self) -> None:
        """Stop the probe process."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def read_wait_ns() -> int:
    """Run-queue wait of the calling thread so far (``/proc/thread-self/schedstat``), ns; 0 where unknown."""
    try:
        with open("/proc/thread-self/schedstat") as f:
            return int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return 0


def read_steal_ms() -> list[float]:
    """Steal time per CPU from /proc/stat (ms, 10 ms resolution); [] where unknown."""
    try:
        with open("/proc/stat") as f:
            lines = f.readlines()
        hz = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError):
        return []
    out = []
    for ln in lines:
        if ln.startswith("cpu") and ln[3:4].isdigit():
            parts = ln.split()
            out.append(int(parts[8]) * 1000.0 / hz if len(parts) > 8 else 0.0)
    return out


@dataclass
class Stall:
    """A missed deadline of the loop and what the host did meanwhile."""

    time_s: float  # loop wake-up, s since the first deadline
    ms: float  # how late the loop woke
    cause: str = "?"  # "host" or "own" (see the module docstring)
    cpus: int = 0  # CPUs whose probe stalled at the same time
    steal_ms: float = 0.0  # steal time of the loop's CPU around it (10 ms resolution)
    probe_ms: float = 0.0  # the loop CPU's probe stall overlapping it
    wait_ms: float = 0.0  # the loop thread's run-queue wait around it (its CPU ran something else)
    slowed: float = 0.0  # the loop CPU's probe work took this many times its fastest in the cycle before (0: not)

    def describe(self) -> str:
        """``host freeze of 120 ms (2 CPUs, steal 0 ms)`` or ``stall in this process ...``."""
        if self.cause == "host" and self.slowed > 0.0 and self.probe_ms < 0.5 * self.ms:
            return (
                f"host slowed its CPU: {self.ms:.1f} ms late, the freeze probe's fixed work took {self.slowed:.0f} x "
                f"its fastest meanwhile (steal {self.steal_ms:.0f} ms)"
            )
        if self.cause == "host":
            return (
                f"host freeze of {self.ms:.0f} ms ({self.cpus} CPU{'s' if self.cpus != 1 else ''} stalled, "
                f"steal {self.steal_ms:.0f} ms)"
            )
        if self.cause == "cpu":
            return (
                f"stall of {self.ms:.0f} ms: its CPU ran another task at the loop's priority or higher "
                f"(run-queue wait {self.wait_ms:.0f} ms)"
            )
        if self.cause == "own":
            if self.probe_ms > 0.0:  # the host took the CPU for less than half of it (slices: docs/executor.md)
                return (
                    f"stall of {self.ms:.1f} ms in this process (its CPU ran, but the host also took it from the "
                    f"freeze probe for {self.probe_ms:.1f} ms meanwhile; steal {self.steal_ms:.0f} ms)"
                )
            return f"stall of {self.ms:.0f} ms in this process (its CPU ran; steal {self.steal_ms:.0f} ms)"
        return f"stall of {self.ms:.0f} ms (no freeze probe ran; steal {self.steal_ms:.0f} ms)"


def slowed_before(probe: FreezeProbe, deadline_ns: int, wake_ns: int, cycle_ns: int) -> float:
    """The slowing (x its fastest) that explains a deadline missed until ``wake_ns``; 0 when none does.

    A slowed sample explains a miss when it lies in the cycle before the deadline (the cycle whose work
    overran) and the miss is at most that many cycles long: a CPU slowed 20 x stretches a cycle's work 20 x,
    not a stall of 60 cycles (docs/executor.md, "A slowed CPU").
    """
    f = probe.slow_factor(deadline_ns - cycle_ns, deadline_ns)
    return f if f > 0.0 and wake_ns - deadline_ns <= f * cycle_ns else 0.0


class HostWatch:
    """Collects the loop's missed deadlines and attributes them (see the module docstring).

    Parameters
    ----------
    loop_cpu : int or None
        The CPU the loop is pinned to.
    probes : sequence of FreezeProbe
        Running probes (any CPUs); may be empty.
    t0_ns : int
        Time origin of ``Stall.time_s``.
    """

    def __init__(self, loop_cpu: int | None, probes: Sequence[FreezeProbe] = (), t0_ns: int = 0):
        self.loop_cpu = loop_cpu
        self.probes = list(probes)
        self.t0_ns = t0_ns
        self.stalls: list[Stall] = []
        self._pending: list[tuple[Stall, int, int, list[float]]] = []
        self._steal = read_steal_ms()
        self._steal_ns = time.perf_counter_ns()
        self._wait = read_wait_ns()

    def event(self, deadline_ns: int, wake_ns: int) -> Stall:
        """A missed deadline (rare; allocates; called on the loop's thread): attributed a few ms later."""
        st = Stall((wake_ns - self.t0_ns) / 1e9, (wake_ns - deadline_ns) / 1e6)
        wait = read_wait_ns()
        st.wait_ms = max(0, wait - self._wait) / 1e6
        self._wait = wait
        self.stalls.append(st)
        self._pending.append((st, deadline_ns, wake_ns, self._steal))
        return st

    def tick(self, now_ns: int) -> None:
        """Off the deadline, every ~100 ms and after events: read the probes, attribute due events."""
        if self._pending and now_ns - self._pending[0][2] >= ATTRIBUTE_AFTER_NS:
            self._attribute_due(now_ns)
        elif now_ns - self._steal_ns >= 100_000_000:
            self._steal, self._steal_ns = read_steal_ms(), now_ns
            self._wait = read_wait_ns()
            for p in self.probes:
                p.poll()

    def finish(self) -> None:
        """Attribute every pending event (end of the run)."""
        self._attribute_due(None)

    def _attribute_due(self, now_ns: int | None) -> None:
        for p in self.probes:
            p.poll()
        steal_now = read_steal_ms()
        keep = []
        for st, dl, wake, steal0 in self._pending:
            if now_ns is not None and now_ns - wake < ATTRIBUTE_AFTER_NS:
                keep.append((st, dl, wake, steal0))
                continue
            self.attribute(st, dl, wake, steal0, steal_now)
        self._pending = keep
        self._steal, self._steal_ns = steal_now, time.perf_counter_ns()

    def attribute(self, st: Stall, dl: int, wake: int, steal0: Sequence[float], steal1: Sequence[float]) -> None:
        """Fill ``st.cause``, ``cpus``, ``steal_ms`` and ``probe_ms`` from the probes and the steal time."""
        cpu = self.loop_cpu
        if cpu is not None and cpu < len(steal0) and cpu < len(steal1):
            st.steal_ms = steal1[cpu] - steal0[cpu]
        half = 0.5 * st.ms
        late = {p.cpu: p.late_ms(dl, wake) for p in self.probes}
        st.cpus = sum(1 for v in late.values() if v >= half)
        st.probe_ms = late.get(cpu, 0.0) if cpu is not None else 0.0
        # the cycle before the deadline ran slow when the probe's work was slowed in it
        st.slowed = max((slowed_before(p, dl, wake, p.period_ns) for p in self.probes if p.cpu == cpu), default=0.0)
        if cpu is not None and cpu in late:
            host = st.probe_ms >= half or st.slowed > 0.0
            st.cause = "host" if host else ("cpu" if st.wait_ms >= half else "own")
        else:
            st.cause = "host" if st.steal_ms >= half or st.cpus > 0 else "unknown"

    def host_freezes(self) -> list[dict]:
        """The report's ``host_freezes``: ``[{time_s, ms, steal_ms, cpus}]``."""
        return [
            {"time_s": round(s.time_s, 6), "ms": round(s.ms, 3), "steal_ms": round(s.steal_ms, 1), "cpus": s.cpus}
            for s in self.stalls
            if s.cause == "host"
        ]

    def close(self) -> None:
        """Stop the probes."""
        for p in self.probes:
            p.close()


if __name__ == "__main__":
    probe_main(*(int(a) for a in sys.argv[1:6]))
